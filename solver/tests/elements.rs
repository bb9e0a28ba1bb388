//! Consistency tests of the element formulations beyond hex8_ui: tet4, tet4_anp,
//! tet4_ianp, hex8_full and hex8_ps. Patch tests on distorted meshes, rigid rotation, finite differences
//! of the energy, ANP ≡ IANP on one material, locking, mixed hex/tet meshes, the critical time
//! step against a power iteration, the homogeneous uniaxial stretch, and case files.

use crate::common::*;

use nalgebra::{Matrix3, Rotation3, Vector3};
use tled::element::tet4::Tet4Pre;
use tled::element::{Block, Formulation};
use tled::integrator::tled::{run, TledParams};
use tled::mesh::generate::{box_hex8, hex_to_tet};
use tled::mesh::FileIds;
use tled::mesh::{CellKind, Mesh};
use tled::model::{Constraints, Curve, LoadedSet, Model};

const NEW: [Formulation; 5] =
    [Formulation::Hex8Full, Formulation::Hex8Ps, Formulation::Tet4, Formulation::Tet4Anp, Formulation::Tet4Ianp];

/// A box of `n` hex cells (split into tets for tet formulations), interior nodes moved randomly
/// by up to `distort` × the cell size.
fn mesh_for(f: Formulation, size: [f64; 3], n: [usize; 3], distort: f64, seed: u64) -> Mesh {
    let mut m = box_hex8([0.0; 3], size, n);
    if distort > 0.0 {
        let h = (0..3).map(|d| size[d] / n[d] as f64).fold(f64::INFINITY, f64::min);
        distort_interior(&mut m, h, distort, seed);
    }
    match f.cell_kind() {
        CellKind::Hex8 => m,
        CellKind::Tet4 => hex_to_tet(&m),
    }
}

fn max_abs(f: &[[f64; 3]]) -> f64 {
    f.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max)
}

fn linear_field(a: &Matrix3<f64>, b: [f64; 3], x: &[f64; 3]) -> [f64; 3] {
    let v = a * Vector3::new(x[0], x[1], x[2]);
    [v[0] + b[0], v[1] + b[1], v[2] + b[2]]
}

/// A smooth non-homogeneous field plus a little noise: exercises every term of the kernels.
fn wavy_field(mesh: &Mesh, amplitude: f64, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = Lcg(seed);
    mesh.nodes
        .iter()
        .map(|x| {
            let s = [(9.0 * x[1]).sin(), (7.0 * x[2]).cos(), (11.0 * x[0]).sin()];
            std::array::from_fn(|d| amplitude * (0.3 * x[(d + 1) % 3] * 10.0 * s[d] + 0.2 * rng.next()))
        })
        .collect()
}

#[test]
fn hex_to_tet_is_positive_and_conforming() {
    let n = 3;
    let mut hex = box_hex8([0.0; 3], [0.1, 0.2, 0.3], [n, n, n]);
    distort_interior(&mut hex, 0.1 / 3.0, 0.15, 9);
    let tet = hex_to_tet(&hex);
    let b = &tet.blocks[0];
    assert_eq!(b.kind, CellKind::Tet4);
    assert_eq!(b.len(), 6 * n * n * n);
    let mut volume = 0.0;
    let mut faces = std::collections::HashMap::new();
    for ci in 0..b.len() {
        let c = b.cell(ci);
        let x: [[f64; 3]; 4] = std::array::from_fn(|a| tet.nodes[c[a]]);
        let p = Tet4Pre::new(&x).expect("positively oriented tet");
        volume += p.v0;
        for skip in 0..4 {
            let mut f: Vec<usize> = (0..4).filter(|&a| a != skip).map(|a| c[a]).collect();
            f.sort_unstable();
            *faces.entry(f).or_insert(0) += 1;
        }
    }
    // The box boundary is not distorted: the volumes add up to the box exactly.
    assert!((volume - 0.1 * 0.2 * 0.3).abs() < 1e-14, "volume {volume}");
    // Conforming: every triangle is shared by two tets except the 2 per boundary quad.
    assert!(faces.values().all(|&k| k == 1 || k == 2));
    let boundary = faces.values().filter(|&&k| k == 1).count();
    assert_eq!(boundary, 2 * 6 * n * n);
}

#[test]
fn patch_test_distorted_meshes_constant_strain_and_zero_interior_force() {
    let a = Matrix3::new(0.05, 0.02, -0.01, 0.01, -0.03, 0.04, 0.02, 0.01, 0.06);
    let j_exact = (Matrix3::identity() + a).determinant();
    for f in NEW {
        let amount = if f.cell_kind() == CellKind::Hex8 { 0.3 } else { 0.2 };
        let mesh = mesh_for(f, [0.1, 0.1, 0.1], [4, 4, 4], amount, 7);
        for material in [neo(brain(0.49)), svk(brain(0.3))] {
            let model = single_model(&mesh, f, material, Constraints::default(), vec![]);
            let u: Vec<[f64; 3]> = mesh.nodes.iter().map(|x| linear_field(&a, [0.001, -0.002, 0.003], x)).collect();
            let force = forces(&model, &u);
            let (j, _) = model.element_fields(&u);
            for je in &j {
                assert!((je - j_exact).abs() < 1e-12, "{}: J = {je}, exact {j_exact}", f.name());
            }
            let (lo, hi) = mesh.bounds();
            let scale = max_abs(&force);
            assert!(scale > 0.0);
            let worst = mesh
                .nodes
                .iter()
                .zip(&force)
                .filter(|(x, _)| !is_boundary(x, lo, hi))
                .map(|(_, fi)| fi.iter().map(|c| c.abs()).fold(0.0, f64::max))
                .fold(0.0, f64::max);
            assert!(worst < 1e-10 * scale, "{}: interior residual {worst:e} vs {scale:e}", f.name());
        }
    }
}

#[test]
fn rigid_rotation_gives_zero_stress_and_force() {
    let e = brain(0.49);
    // Scale: the nodal force of a 1 % strain on cells of 0.025 m.
    let typical = e.youngs_modulus * 0.01 * 0.025 * 0.025;
    for f in NEW {
        let mesh = mesh_for(f, [0.1, 0.1, 0.1], [4, 4, 4], 0.2, 3);
        let model = single_model(&mesh, f, neo(e), Constraints::default(), vec![]);
        for r in [
            Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
            Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
            Rotation3::from_euler_angles(0.3, -1.1, 2.0),
        ] {
            let u: Vec<[f64; 3]> = mesh
                .nodes
                .iter()
                .map(|x| {
                    let y = r * Vector3::new(x[0], x[1], x[2]);
                    [y[0] - x[0] + 0.5, y[1] - x[1], y[2] - x[2] - 0.2]
                })
                .collect();
            let fmax = max_abs(&forces(&model, &u));
            assert!(fmax < 1e-9 * typical, "{}: rotation force {fmax:e}", f.name());
            let (j, vm) = model.element_fields(&u);
            for (je, s) in j.iter().zip(&vm) {
                assert!((je - 1.0).abs() < 1e-12);
                assert!(s.abs() < 1e-9 * e.youngs_modulus, "{}: von Mises {s:e}", f.name());
            }
            assert!(model.energies(&u).strain.abs() < 1e-12 * typical * 0.025);
        }
    }
}

/// Central differences of the total energy against the internal force: per DOF and along
/// random directions.
fn check_force_is_energy_gradient(model: &Model, u: &[[f64; 3]], what: &str) {
    let f = forces(model, u);
    let fmax = max_abs(&f);
    let h = 1e-7;
    let energy = |du: &dyn Fn(usize, usize) -> f64| {
        let v: Vec<[f64; 3]> = u.iter().enumerate().map(|(i, x)| std::array::from_fn(|d| x[d] + du(i, d))).collect();
        model.energies(&v).strain
    };
    let mut worst: f64 = 0.0;
    for i in 0..u.len() {
        for d in 0..3 {
            let fd = (energy(&|k, e| if k == i && e == d { h } else { 0.0 })
                - energy(&|k, e| if k == i && e == d { -h } else { 0.0 }))
                / (2.0 * h);
            worst = worst.max((fd - f[i][d]).abs());
        }
    }
    assert!(worst < 1e-6 * fmax, "{what}: per-DOF |dW/du − f| = {worst:e} vs max |f| = {fmax:e}");
    let mut rng = Lcg(5);
    for _ in 0..3 {
        let dir: Vec<[f64; 3]> = (0..u.len()).map(|_| [rng.next(), rng.next(), rng.next()]).collect();
        let fd = (energy(&|k, e| h * dir[k][e]) - energy(&|k, e| -h * dir[k][e])) / (2.0 * h);
        let an: f64 = f.iter().zip(&dir).map(|(a, b)| a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).sum();
        let norm =
            (f.iter().flatten().map(|v| v * v).sum::<f64>() * dir.iter().flatten().map(|v| v * v).sum::<f64>()).sqrt();
        assert!((fd - an).abs() < 1e-7 * norm, "{what}: directional {fd:e} vs {an:e}");
    }
}

#[test]
fn force_is_the_energy_gradient() {
    // Variational formulations: tet4 and hex8_full always; tet4_anp (and so tet4_ianp, which
    // coincides with it) on a single-material mesh (element::tet4 module docs).
    for f in NEW {
        let mesh = mesh_for(f, [0.1, 0.1, 0.1], [2, 2, 2], 0.2, 11);
        for (name, material) in [("neo-Hookean", neo(brain(0.49))), ("SVK", svk(brain(0.35)))] {
            let model = single_model(&mesh, f, material, Constraints::default(), vec![]);
            let u: Vec<[f64; 3]> = wavy_field(&mesh, 0.004, 2)
                .iter()
                .zip(&mesh.nodes)
                .map(|(w, x)| [w[0] + 0.1 * x[0], w[1] - 0.03 * x[1], w[2] + 0.02 * x[0]])
                .collect();
            check_force_is_energy_gradient(&model, &u, &format!("{} {name}", f.name()));
        }
    }
}

/// A two-layer model (z below/above the middle: brain-like and 10× stiffer, docs/algorithms.md case 2
/// materials) of tets of one averaged formulation.
fn bi_material(mesh: &Mesh, f: Formulation, cons: Constraints) -> Model {
    let soft = neo(tled::material::Elastic { youngs_modulus: 3000.0, poisson_ratio: 0.49, density: 1000.0 });
    let stiff = neo(tled::material::Elastic { youngs_modulus: 30000.0, poisson_ratio: 0.48, density: 1000.0 });
    let zmid = 0.5 * mesh.bounds().1[2];
    let lower = cells_where(mesh, CellKind::Tet4, |c| c[2] < zmid);
    let upper = cells_where(mesh, CellKind::Tet4, |c| c[2] >= zmid);
    sets_model(mesh, &[(f, soft, lower), (f, stiff, upper)], cons, vec![])
}

fn rel_diff(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    let d = a.iter().flatten().zip(b.iter().flatten()).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    d / max_abs(a).max(max_abs(b))
}

#[test]
fn anp_and_ianp_coincide_on_one_material_and_differ_on_two() {
    let mesh = mesh_for(Formulation::Tet4, [0.1, 0.1, 0.1], [4, 4, 4], 0.2, 13);
    let u = wavy_field(&mesh, 0.003, 4);
    let m = neo(brain(0.49));
    let anp = single_model(&mesh, Formulation::Tet4Anp, m, Constraints::default(), vec![]);
    let ianp = single_model(&mesh, Formulation::Tet4Ianp, m, Constraints::default(), vec![]);
    let (fa, fi) = (forces(&anp, &u), forces(&ianp, &u));
    let d = rel_diff(&fa, &fi);
    assert!(d < 1e-12, "one material: ANP vs IANP forces differ by {d:e}");
    let (ea, ei) = (anp.energies(&u).strain, ianp.energies(&u).strain);
    assert!((ea - ei).abs() < 1e-12 * ea, "energies {ea:e} vs {ei:e}");
    // ... and both differ from the locking tet4 (the averaging does something).
    let f4 = forces(&single_model(&mesh, Formulation::Tet4, m, Constraints::default(), vec![]), &u);
    assert!(rel_diff(&fa, &f4) > 1e-2);

    // A short TLED run: bottom fixed, top sheared and pressed.
    let sheared = || {
        let mut cons = Constraints::default();
        for (i, x) in mesh.nodes.iter().enumerate() {
            if x[2].abs() < 1e-12 {
                for d in 0..3 {
                    cons.push(i, d, 0.0, Curve::Constant);
                }
            } else if (x[2] - 0.1).abs() < 1e-12 {
                cons.push(i, 0, 0.01, Curve::Smooth345 { duration: 0.2 });
                cons.push(i, 2, -0.005, Curve::Smooth345 { duration: 0.2 });
            }
        }
        cons
    };
    let go = |model: &Model| {
        run(model, &TledParams { end_time: 0.3, damping: 5.0, ..Default::default() }, None).expect("stable run")
    };
    let ra = go(&single_model(&mesh, Formulation::Tet4Anp, m, sheared(), vec![]));
    let ri = go(&single_model(&mesh, Formulation::Tet4Ianp, m, sheared(), vec![]));
    assert!(ra.steps > 100);
    let d = rel_diff(&ra.u, &ri.u);
    assert!(d < 1e-9, "one material: ANP vs IANP runs differ by {d:e}");

    // Two materials: the averagings differ (volumes vs pressures across the interface).
    let free = || Constraints::default();
    let (fa, fi) = (
        forces(&bi_material(&mesh, Formulation::Tet4Anp, free()), &u),
        forces(&bi_material(&mesh, Formulation::Tet4Ianp, free()), &u),
    );
    let d = rel_diff(&fa, &fi);
    eprintln!("two materials: ANP vs IANP forces differ by {d:.3e} (relative to the largest)");
    assert!(d > 1e-2, "two materials: ANP and IANP forces should differ, got {d:e}");
    // Both run stably (IANP is not variational across materials: the integrator's energy-balance
    // watch must still accept its energy bookkeeping), to different states.
    let ra = go(&bi_material(&mesh, Formulation::Tet4Anp, sheared()));
    let ri = go(&bi_material(&mesh, Formulation::Tet4Ianp, sheared()));
    let d = rel_diff(&ra.u, &ri.u);
    eprintln!("two materials: ANP vs IANP displacements differ by {d:.3e}");
    assert!(d > 1e-4, "two materials: ANP and IANP runs should differ, got {d:e}");
}

/// Quasi-static reaction of a cantilever (0.1 × 0.02 × 0.02 m, clamped at x = 0) whose end face is
/// moved down by `tip` with its x and y free.
fn cantilever_reaction(f: Formulation, nu: f64, tip: f64) -> f64 {
    let (l, t) = (0.1, 0.02);
    let mesh = mesh_for(f, [l, t, t], [10, 2, 2], 0.0, 0);
    let mut cons = Constraints::default();
    let mut end = Vec::new();
    for (i, x) in mesh.nodes.iter().enumerate() {
        if x[0].abs() < 1e-12 {
            for d in 0..3 {
                cons.push(i, d, 0.0, Curve::Constant);
            }
        } else if (x[0] - l).abs() < 1e-12 {
            cons.push(i, 2, -tip, Curve::Smooth345 { duration: 2.0 });
            end.push(i);
        }
    }
    let loaded = vec![LoadedSet { name: "end".into(), nodes: end }];
    let model = single_model(&mesh, f, neo(brain(nu)), cons, loaded);
    // α = 8/s is about critical for the first bending mode of the unlocked beam (≈ 3.5 rad/s).
    let r = run(&model, &TledParams { end_time: 5.0, damping: 8.0, ..Default::default() }, None).unwrap();
    assert!(r.final_energy.kinetic < 1e-6 * r.final_energy.strain, "{}: not at rest", f.name());
    -r.reactions[0][2]
}

#[test]
fn tet4_locks_and_the_averaged_and_hexa_elements_do_not() {
    let tip = 0.002;
    let r: Vec<(Formulation, f64)> =
        [Formulation::Tet4, Formulation::Tet4Anp, Formulation::Tet4Ianp, Formulation::Hex8Full]
            .into_iter()
            .map(|f| (f, cantilever_reaction(f, 0.499, tip)))
            .collect();
    // Euler–Bernoulli for a tip displacement: F = 3 E I δ / L³ (E/(1−ν²)-free: a narrow beam).
    let (e, t, l) = (3000.0, 0.02f64, 0.1f64);
    let euler = 3.0 * e * t.powi(4) / 12.0 * tip / l.powi(3);
    for (f, v) in &r {
        eprintln!("ν = 0.499 cantilever: {:>9} reaction {v:.4e} N ({:.2} × Euler–Bernoulli)", f.name(), v / euler);
    }
    let tet4 = r[0].1;
    for (f, v) in &r[1..] {
        assert!(*v > 0.0);
        assert!(tet4 > 3.0 * v, "tet4 ({tet4:.3e} N) should be much stiffer than {} ({v:.3e} N)", f.name());
        // The averaged tets are still stiff in bending with two elements through the thickness
        // (Bonet & Burton's element is not a bending element) but far from locked.
        assert!(*v < 3.0 * euler, "{}: {v:.3e} N vs Euler–Bernoulli {euler:.3e} N", f.name());
    }
    let hexa = r[3].1;
    assert!((hexa / euler - 1.0).abs() < 0.15, "hex8_full {hexa:.3e} N vs Euler–Bernoulli {euler:.3e} N");
    // The compressible contrast: at ν = 0.3 tet4 is only as stiff as the mesh's bending makes it.
    let tet4_compressible = cantilever_reaction(Formulation::Tet4, 0.3, tip)
        / (3.0 * brain(0.3).youngs_modulus * t.powi(4) / 12.0 * tip / l.powi(3));
    eprintln!("ν = 0.3 cantilever: tet4 {tet4_compressible:.2} × Euler–Bernoulli");
    assert!(tet4 / euler > 4.0 * tet4_compressible, "the ν = 0.499 stiffening of tet4 is volumetric locking");
}

#[test]
fn mixed_hex_tet_mesh_reproduces_the_homogeneous_stretch() {
    let l = 0.1;
    let base = box_hex8([0.0; 3], [l, l, l], [2, 2, 2]);
    let e = brain(0.49);
    // A hex face against two tet faces is not conforming (element::tet4 module docs): a uniform
    // traction t gives nodal forces tA/4 on the quad's side and tA/3 (diagonal ends) or tA/6 on
    // the triangles' side. Across an interface normal to the stretch the homogeneous state
    // therefore leaves P11 A/12 at the interface nodes on the box's edges (a free DOF there).
    let normal_to_load = split_where(&base, |c| c[0] > 0.5 * l);
    let (lt, p11) = uniaxial_neo_hookean(e.mu(), e.kappa(), 1.2);
    let u: Vec<[f64; 3]> = base.nodes.iter().map(|x| [0.2 * x[0], (lt - 1.0) * x[1], (lt - 1.0) * x[2]]).collect();
    let hexes = cells_where(&normal_to_load, CellKind::Hex8, |_| true);
    let tets = cells_where(&normal_to_load, CellKind::Tet4, |_| true);
    let model = sets_model(
        &normal_to_load,
        &[(Formulation::Hex8Full, neo(e), hexes), (Formulation::Tet4Anp, neo(e), tets)],
        Constraints::default(),
        vec![],
    );
    let f = forces(&model, &u);
    let edge = base.nodes.iter().position(|x| (x[0] - 0.05).abs() < 1e-12 && x[1] == 0.0 && x[2] == 0.0).unwrap();
    let expected = p11 * 0.05 * 0.05 / 12.0;
    assert!(
        (f[edge][0] + expected).abs() < 1e-9 * expected,
        "interface residual {:e} vs −P11 A/12 = {:e}",
        f[edge][0],
        -expected
    );
    // Interfaces parallel to the stretch carry no traction: the homogeneous state is exact.
    let mesh = split_where(&base, |c| c[1] > 0.5 * l);
    assert_eq!(mesh.blocks.len(), 2);
    for (hex, tet) in [(Formulation::Hex8Full, Formulation::Tet4Ianp), (Formulation::Hex8Ui, Formulation::Tet4Anp)] {
        for stretch in [1.2, 0.8] {
            let (cons, loaded) = roller_conditions(&mesh, l, stretch, 1.0);
            let hexes = cells_where(&mesh, CellKind::Hex8, |_| true);
            let tets = cells_where(&mesh, CellKind::Tet4, |_| true);
            let model = sets_model(&mesh, &[(hex, neo(e), hexes), (tet, neo(e), tets)], cons, loaded);
            let r = run(&model, &TledParams { end_time: 5.0, damping: 20.0, ..Default::default() }, None).unwrap();
            let (lt, p11) = uniaxial_neo_hookean(e.mu(), e.kappa(), stretch);
            for (x, u) in mesh.nodes.iter().zip(&r.u) {
                let exact = [(stretch - 1.0) * x[0], (lt - 1.0) * x[1], (lt - 1.0) * x[2]];
                for d in 0..3 {
                    assert!(
                        (u[d] - exact[d]).abs() < 1e-6 * l * (lt - 1.0).abs(),
                        "{}+{} λ={stretch}: u {u:?} vs {exact:?} at {x:?}",
                        hex.name(),
                        tet.name()
                    );
                }
            }
            let fx = r.reactions[0][0];
            assert!((fx - p11 * l * l).abs() < 1e-5 * (p11 * l * l).abs(), "F_x {fx:e} vs {:e}", p11 * l * l);
        }
    }
}

#[test]
fn homogeneous_uniaxial_stretch_matches_closed_form() {
    let l = 0.1;
    let e = brain(0.49);
    for f in NEW {
        let mesh = mesh_for(f, [l, l, l], [2, 2, 2], 0.0, 0);
        for stretch in [1.2, 0.8] {
            let (cons, loaded) = roller_conditions(&mesh, l, stretch, 1.0);
            let model = single_model(&mesh, f, neo(e), cons, loaded);
            let r = run(&model, &TledParams { end_time: 5.0, damping: 20.0, ..Default::default() }, None).unwrap();
            let (lt, p11) = uniaxial_neo_hookean(e.mu(), e.kappa(), stretch);
            let corner = mesh.nodes.iter().position(|x| x.iter().all(|&v| (v - l).abs() < 1e-12)).unwrap();
            let (uy, uy_exact) = (r.u[corner][1], (lt - 1.0) * l);
            assert!(
                (uy - uy_exact).abs() < 1e-6 * uy_exact.abs(),
                "{} λ={stretch}: u_y {uy:e} vs {uy_exact:e}",
                f.name()
            );
            let (fx, fx_exact) = (r.reactions[0][0], p11 * l * l);
            assert!(
                (fx - fx_exact).abs() < 1e-5 * fx_exact.abs(),
                "{} λ={stretch}: F_x {fx:e} vs {fx_exact:e}",
                f.name()
            );
        }
    }
}

#[test]
fn critical_time_step_is_conservative() {
    // Free, undeformed meshes: Δt_cr from the element bounds must be ≤ 2/ω_max of the mesh.
    for f in NEW {
        for (nu, distort) in [(0.3, 0.0), (0.49, 0.0), (0.499, 0.0), (0.45, 0.15)] {
            let mesh = mesh_for(f, [0.08, 0.08, 0.08], [4, 4, 4], distort, 5);
            let model = single_model(&mesh, f, neo(brain(nu)), Constraints::default(), vec![]);
            let lam = max_eigenvalue(&model, &vec![[0.0; 3]; mesh.num_nodes()]);
            let dt_exact = 2.0 / lam.sqrt();
            let (dt_cr, _) = model.critical_dt();
            let mut line =
                format!("{:>9} ν={nu} distort={distort}: Δt_cr/(2/ω_max) = {:.3}", f.name(), dt_cr / dt_exact);
            if let Some(b) = model.blocks[0].downcast::<tled::element::tet4::Tet4, tled::material::NeoHookean>() {
                // The spec's smallest altitude 3V/A_max, for comparison.
                let c = brain(nu).wave_speed();
                let alt = (0..b.len()).map(|e| b.smallest_altitude(e)).fold(f64::INFINITY, f64::min) / c;
                line.push_str(&format!(", (3V/A_max)/c / (2/ω_max) = {:.3}", alt / dt_exact));
                if f == Formulation::Tet4 && nu >= 0.49 && distort == 0.0 {
                    // Why element::tet4 does not use it: for the locking tet4 it is unsafe.
                    assert!(alt > dt_exact, "expected the altitude estimate to be unsafe for ν = {nu}");
                }
            }
            eprintln!("{line}");
            assert!(dt_cr <= dt_exact * (1.0 + 1e-6), "{line}");
            // ANP/IANP keep the tet4 bound, which their softer volumetric response undercuts.
            let floor = if matches!(f, Formulation::Tet4Anp | Formulation::Tet4Ianp) { 0.3 } else { 0.4 };
            assert!(dt_cr > floor * dt_exact, "{line}: wastefully small");
        }
    }
    // Across materials (IANP mixes the neighbours' bulk moduli: no proof, checked here).
    for f in [Formulation::Tet4Anp, Formulation::Tet4Ianp] {
        let mesh = mesh_for(f, [0.08, 0.08, 0.08], [4, 4, 4], 0.0, 5);
        let model = bi_material(&mesh, f, Constraints::default());
        let lam = max_eigenvalue(&model, &vec![[0.0; 3]; mesh.num_nodes()]);
        let (dt_cr, _) = model.critical_dt();
        let ratio = dt_cr * lam.sqrt() / 2.0;
        eprintln!("{:>9} two materials: Δt_cr/(2/ω_max) = {ratio:.3}", f.name());
        assert!(ratio <= 1.0 + 1e-6, "{}: Δt_cr not conservative across materials ({ratio:.3})", f.name());
    }
}

#[test]
fn forces_bit_identical_on_1_and_2_threads() {
    // A mixed model large enough for several element chunks and node chunks in every pass.
    let base = box_hex8([0.0; 3], [0.1, 0.1, 0.1], [12, 12, 12]);
    let mesh = split_where(&base, |c| c[0] > 0.05);
    let m = neo(brain(0.49));
    let stiff = neo(tled::material::Elastic { youngs_modulus: 30000.0, poisson_ratio: 0.48, density: 1000.0 });
    let sets = [
        (Formulation::Hex8Full, m, cells_where(&mesh, CellKind::Hex8, |_| true)),
        (Formulation::Tet4Ianp, m, cells_where(&mesh, CellKind::Tet4, |c| c[2] < 0.05)),
        (Formulation::Tet4Ianp, stiff, cells_where(&mesh, CellKind::Tet4, |c| c[2] >= 0.05)),
    ];
    let model = sets_model(&mesh, &sets, Constraints::default(), vec![]);
    assert!(model.blocks[1].num_chunks() > 1 && model.num_nodes() > tled::model::NODE_CHUNK);
    let u = wavy_field(&mesh, 0.002, 8);
    let go = |t: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .unwrap()
            .install(|| (forces(&model, &u), model.energies(&u)))
    };
    let ((f1, e1), (f2, e2)) = (go(1), go(2));
    for (x, y) in f1.iter().flatten().zip(f2.iter().flatten()) {
        assert_eq!(x.to_bits(), y.to_bits());
    }
    assert_eq!(e1.strain.to_bits(), e2.strain.to_bits());
}

#[test]
fn no_averaging_pass_without_averaged_blocks() {
    let hex = box_hex8([0.0; 3], [0.1, 0.1, 0.1], [2, 2, 2]);
    let tet = hex_to_tet(&hex);
    let m = neo(brain(0.45));
    for (mesh, f) in [(&hex, Formulation::Hex8Full), (&hex, Formulation::Hex8Ui), (&tet, Formulation::Tet4)] {
        let model = single_model(mesh, f, m, Constraints::default(), vec![]);
        assert!(model.averages.is_empty() && model.workspace().average_nodal.is_empty(), "{}", f.name());
        assert_eq!(model.blocks[0].formulation(), f);
    }
    // ANP and IANP blocks in one model: two averages, each over its own tets.
    let sets = [
        (Formulation::Tet4Anp, m, cells_where(&tet, CellKind::Tet4, |c| c[0] < 0.05)),
        (Formulation::Tet4Ianp, m, cells_where(&tet, CellKind::Tet4, |c| c[0] >= 0.05)),
    ];
    let model = sets_model(&tet, &sets, Constraints::default(), vec![]);
    assert_eq!(model.averages.len(), 2);
    assert_eq!(model.block_average, vec![Some(0), Some(1)]);
}

fn case_text(formulation: &str, tetrahedra: bool) -> String {
    format!(
        r#"
name = "t"
[mesh]
type = "box"
size = [0.1, 0.1, 0.2]
cells = [2, 2, 4]
tetrahedra = {tetrahedra}
[materials.soft]
model = "neo_hookean"
youngs_modulus = 3000.0
poisson_ratio = 0.49
density = 1000.0
[[element_sets]]
name = "body"
material = "soft"
formulation = "{formulation}"
[node_sets.bottom]
plane = {{ axis = "z", value = 0.0 }}
[node_sets.top]
plane = {{ axis = "z", value = 0.2 }}
[boundary.fix]
type = "fixed"
set = "bottom"
[boundary.pull]
type = "displacement"
set = "top"
value = [0.0, 0.0, 0.01]
duration = 1.0
[solver]
type = "tled"
end_time = 1.0
"#
    )
}

#[test]
fn case_files_select_each_formulation() {
    let file = std::path::Path::new("/virtual/case.toml");
    for (name, f) in Formulation::ALL {
        let tets = f.cell_kind() == CellKind::Tet4;
        let case = tled::case::load_str(&case_text(name, tets), file, None).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(case.model.blocks.len(), 1);
        assert_eq!(case.model.blocks[0].formulation(), f, "{name}");
        assert_eq!(case.model.num_elements(), if tets { 96 } else { 16 });
        assert_eq!(
            case.model.averages.len(),
            usize::from(f.volumetric().is_some_and(|v| v != tled::element::tet4::Volumetric::Element))
        );
        let (dt_cr, _) = case.model.critical_dt();
        assert!(dt_cr > 0.0 && dt_cr.is_finite());
    }
    // Two tet sets with different averagings, selected by box.
    let two = case_text("tet4_anp", true).replace(
        "[node_sets.bottom]",
        "cells = { box = { min = [0.0, 0.0, 0.0], max = [0.1, 0.1, 0.1] } }\n[[element_sets]]\nname = \"upper\"\nmaterial = \"soft\"\nformulation = \"tet4_ianp\"\ncells = { box = { min = [0.0, 0.0, 0.1], max = [0.1, 0.1, 0.2] } }\n[node_sets.bottom]",
    );
    let case = tled::case::load_str(&two, file, None).unwrap_or_else(|e| panic!("{e}"));
    let fs: Vec<Formulation> = case.model.blocks.iter().map(|b| b.formulation()).collect();
    assert_eq!(fs, vec![Formulation::Tet4Anp, Formulation::Tet4Ianp]);
    assert_eq!(case.model.averages.len(), 2);
    // A formulation on the wrong cells, and a misspelt one.
    let e = tled::case::load_str(&case_text("tet4_anp", false), file, None).err().expect("hex cells for a tet");
    assert!(e.mentions("selects hex8 cells but formulation 'tet4_anp' needs tet4 cells"), "{e}");
    assert!(e.mentions("element_sets[0].formulation"), "{e}");
    let e = tled::case::load_str(&case_text("tet4_anq", true), file, None).err().expect("unknown formulation");
    assert!(e.mentions("did you mean `tet4_anp`"), "{e}");
    assert!(e.mentions("hex8_full") && e.mentions("tet4_ianp"), "the known formulations are listed: {e}");
}

#[test]
fn inverted_tet_is_rejected_naming_the_element() {
    let mesh = hex_to_tet(&box_hex8([0.0; 3], [0.1, 0.1, 0.1], [1, 1, 1]));
    let mut conn = mesh.blocks[0].conn.clone();
    conn.swap(4 * 2 + 1, 4 * 2 + 2);
    let e = Block::new(Formulation::Tet4Anp, "body", &mesh.nodes, &conn, neo(brain(0.45)), 0.0, 10, FileIds::default())
        .err()
        .unwrap();
    assert!(e.mentions("element 12 (block 'body'") && e.mentions("swap nodes 1↔2"), "{e}");
}
