//! Averaged-pressure tets across material interfaces: tet4_anp and tet4_ianp
//! are not the gradient of any energy when neighbouring tets have different bulk moduli (their
//! linearised operator is non-symmetric), which is what lets their motion grow again once the
//! transient has decayed; tet4_vanp averages √κ (J − 1) instead and is variational everywhere.

use crate::common::*;

use nalgebra::DMatrix;
use tled::element::Formulation;
use tled::integrator::tled::{run, TledParams};
use tled::mesh::generate::{box_hex8, hex_to_tet};
use tled::mesh::{CellKind, Mesh};
use tled::model::{Constraints, Curve, Model};

const AVERAGED: [Formulation; 3] = [Formulation::Tet4Anp, Formulation::Tet4Ianp, Formulation::Tet4Vanp];

fn tet_mesh(n: usize) -> Mesh {
    let mut m = box_hex8([0.0; 3], [0.1, 0.1, 0.1], [n, n, n]);
    distort_interior(&mut m, 0.1 / n as f64, 0.15, 21);
    hex_to_tet(&m)
}

/// Two layers (z below/above the middle): brain-like and 10× stiffer, as the cylinder case.
fn bi_material(mesh: &Mesh, f: Formulation, cons: Constraints) -> Model {
    let soft = neo(tled::material::Elastic { youngs_modulus: 3000.0, poisson_ratio: 0.49, density: 1000.0 });
    let stiff = neo(tled::material::Elastic { youngs_modulus: 30000.0, poisson_ratio: 0.48, density: 1000.0 });
    let zmid = 0.5 * mesh.bounds().1[2];
    let lower = cells_where(mesh, CellKind::Tet4, |c| c[2] < zmid);
    let upper = cells_where(mesh, CellKind::Tet4, |c| c[2] >= zmid);
    sets_model(mesh, &[(f, soft, lower), (f, stiff, upper)], cons, vec![])
}

fn bottom_fixed(mesh: &Mesh) -> Constraints {
    let mut cons = Constraints::default();
    for (i, x) in mesh.nodes.iter().enumerate() {
        if x[2].abs() < 1e-12 {
            for d in 0..3 {
                cons.push(i, d, 0.0, Curve::Constant);
            }
        }
    }
    cons
}

/// The tangent stiffness at `u` by central differences of the internal forces, on the free DOFs,
/// mass-scaled: M^(−1/2) K M^(−1/2). Returns it and the free DOF list.
fn scaled_tangent(model: &Model, u: &[[f64; 3]]) -> DMatrix<f64> {
    let mask = model.constraints.mask(model.num_nodes());
    let free: Vec<(usize, usize)> =
        (0..model.num_nodes()).flat_map(|i| (0..3).map(move |d| (i, d))).filter(|&(i, d)| !mask[i][d]).collect();
    let h = 1e-7;
    let mut k = DMatrix::zeros(free.len(), free.len());
    for (c, &(i, d)) in free.iter().enumerate() {
        let (mut up, mut um) = (u.to_vec(), u.to_vec());
        up[i][d] += h;
        um[i][d] -= h;
        let (fp, fm) = (forces(model, &up), forces(model, &um));
        for (r, &(j, e)) in free.iter().enumerate() {
            let s = (model.mass[i] * model.mass[j]).sqrt();
            k[(r, c)] = (fp[j][e] - fm[j][e]) / (2.0 * h) / s;
        }
    }
    k
}

fn asymmetry(k: &DMatrix<f64>) -> f64 {
    let kt = k.transpose();
    (k - &kt).abs().max() / k.abs().max()
}

#[test]
fn anp_and_ianp_are_not_variational_across_materials_and_vanp_is() {
    let mesh = tet_mesh(3);
    let mut rng = Lcg(3);
    let u: Vec<[f64; 3]> = mesh
        .nodes
        .iter()
        .map(|x| [0.002 * rng.next(), 0.002 * rng.next(), -0.05 * x[2] + 0.002 * rng.next()])
        .collect();
    for f in AVERAGED {
        let model = bi_material(&mesh, f, bottom_fixed(&mesh));
        let u: Vec<[f64; 3]> =
            u.iter().zip(&mesh.nodes).map(|(v, x)| if x[2].abs() < 1e-12 { [0.0; 3] } else { *v }).collect();
        let (k0, k1) = (scaled_tangent(&model, &vec![[0.0; 3]; mesh.num_nodes()]), scaled_tangent(&model, &u));
        let (a0, a1) = (asymmetry(&k0), asymmetry(&k1));
        // Eigenvalues λ of M⁻¹K (free motion ~ exp(±i√λ t)): complex λ grow while they oscillate.
        let spectrum = |k: &DMatrix<f64>| {
            let eig = k.complex_eigenvalues();
            let largest = eig.iter().map(|z| z.norm()).fold(0.0, f64::max);
            let imag = eig.iter().map(|z| z.im.abs()).fold(0.0, f64::max) / largest;
            let complex = eig.iter().filter(|z| z.im.abs() > 1e-9 * largest).count();
            // The fastest growth of the oscillating (complex) modes, max Im √λ [1/s] (a negative real
            // λ of the deformed state is a static instability, not counted).
            let growth =
                eig.iter().filter(|z| z.im.abs() > 1e-9 * largest).map(|z| z.sqrt().im.abs()).fold(0.0, f64::max);
            (imag, complex, growth)
        };
        let ((i0, n0, g0), (i1, n1, g1)) = (spectrum(&k0), spectrum(&k1));
        eprintln!(
            "{:>9}, two materials: |K − Kᵀ|/|K| = {a0:.2e} at rest, {a1:.2e} deformed; M⁻¹K: {n0} complex eigenvalues at rest (max |Im λ|/|λ|max {i0:.2e}, growth rate up to {g0:.2} /s), {n1} deformed ({i1:.2e}, {g1:.2} /s)",
            f.name()
        );
        let imag = i0.max(i1);
        if f == Formulation::Tet4Vanp {
            assert!(a0 < 1e-6 && a1 < 1e-6, "tet4_vanp should have a symmetric tangent: {a0:e}, {a1:e}");
            assert!(imag < 1e-8, "tet4_vanp: complex eigenvalues ({imag:e})");
        } else {
            assert!(a0 > 1e-3 && a1 > 1e-3, "{}: expected a non-symmetric tangent, got {a0:e}, {a1:e}", f.name());
            assert!(n0 > 0 && n1 > 0, "{}: expected complex eigenvalue pairs", f.name());
        }
    }
}

#[test]
fn vanp_is_the_gradient_of_its_energy_across_materials() {
    let mesh = tet_mesh(2);
    let mut rng = Lcg(8);
    let u: Vec<[f64; 3]> = mesh
        .nodes
        .iter()
        .map(|x| [0.004 * rng.next() + 0.1 * x[0], 0.004 * rng.next(), 0.004 * rng.next() - 0.08 * x[2]])
        .collect();
    for f in AVERAGED {
        let model = bi_material(&mesh, f, Constraints::default());
        let fi = forces(&model, &u);
        let fmax = fi.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
        let h = 1e-7;
        let mut worst: f64 = 0.0;
        for i in 0..u.len() {
            for d in 0..3 {
                let (mut up, mut um) = (u.clone(), u.clone());
                up[i][d] += h;
                um[i][d] -= h;
                let fd = (model.energies(&up).strain - model.energies(&um).strain) / (2.0 * h);
                worst = worst.max((fd - fi[i][d]).abs());
            }
        }
        eprintln!("{:>9}, two materials: max |dW/du − f| / max |f| = {:.2e}", f.name(), worst / fmax);
        if f == Formulation::Tet4Vanp {
            assert!(worst < 1e-6 * fmax, "tet4_vanp: {worst:e} vs {fmax:e}");
        } else {
            assert!(worst > 1e-3 * fmax, "{}: expected no potential across materials", f.name());
        }
    }
}

/// Bottom fixed, top pushed down and sideways by a 3-4-5 ramp of 0.2 s, then held.
fn pushed(mesh: &Mesh) -> Constraints {
    let mut cons = bottom_fixed(mesh);
    for (i, x) in mesh.nodes.iter().enumerate() {
        if (x[2] - 0.1).abs() < 1e-12 {
            cons.push(i, 0, 0.005, Curve::Smooth345 { duration: 0.2 });
            cons.push(i, 2, -0.01, Curve::Smooth345 { duration: 0.2 });
        }
    }
    cons
}

#[test]
fn undamped_vanp_conserves_energy_across_materials() {
    let mesh = tet_mesh(3);
    for f in AVERAGED {
        let model = bi_material(&mesh, f, pushed(&mesh));
        let (dt, _, _) = tled::integrator::tled::choose_dt(&model, &TledParams::default()).unwrap();
        let steps = 100_000.0;
        let params = TledParams { end_time: steps * dt, history_every: 500, ..Default::default() };
        let r = match run(&model, &params, None) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("{:>9}, undamped: stopped: {e}", f.name());
                assert_ne!(f, Formulation::Tet4Vanp);
                continue;
            }
        };
        // Once the load is held the supports do no work: kinetic + strain energy is conserved.
        let held: Vec<(f64, f64, f64)> = r
            .history
            .iter()
            .filter(|s| s.time > 0.2 + 2.0 * dt)
            .map(|s| (s.kinetic + s.strain, s.external_work, s.kinetic))
            .collect();
        let (e0, w0, _) = held[0];
        assert!(held.iter().all(|h| h.1 == w0), "no work after the ramp");
        let drift = held.iter().map(|h| (h.0 - e0).abs()).fold(0.0, f64::max) / e0;
        let ke_max = held.iter().map(|h| h.2).fold(0.0, f64::max);
        eprintln!("{:>9}, undamped, {} steps: max |E − E0| / E0 = {drift:.2e} after the ramp", f.name(), r.steps);
        if f == Formulation::Tet4Vanp {
            assert!(ke_max > 1e-3 * e0, "the block should still vibrate (max KE {ke_max:e} of {e0:e})");
            assert!(drift < 1e-4, "energy drift {drift:e}");
        } else {
            assert!(drift > 1e-2, "{}: expected the non-variational forces to break the energy balance", f.name());
        }
    }
}

#[test]
fn damped_averaged_runs_come_to_rest_without_regrowth() {
    let mesh = tet_mesh(3);
    for f in AVERAGED {
        let model = bi_material(&mesh, f, pushed(&mesh));
        let params = TledParams { end_time: 6.0, damping: 20.0, history_every: 200, ..Default::default() };
        let r = run(&model, &params, None);
        let Ok(r) = r else {
            eprintln!("{:>9}: stopped: {}", f.name(), r.err().unwrap());
            assert_ne!(f, Formulation::Tet4Vanp);
            continue;
        };
        let ratio: Vec<f64> = r.history.iter().map(|s| s.kinetic / s.strain.max(f64::MIN_POSITIVE)).collect();
        let end = *ratio.last().unwrap();
        // The lowest KE/SE after the load is held, and whether it rose by 100× from there.
        let after: Vec<f64> = r.history.iter().zip(&ratio).filter(|(s, _)| s.time > 1.0).map(|(_, q)| *q).collect();
        let (lo_at, lo) =
            after.iter().enumerate().fold((0, f64::INFINITY), |a, (i, &q)| if q < a.1 { (i, q) } else { a });
        let regrowth = after[lo_at..].iter().copied().fold(0.0, f64::max) / lo;
        eprintln!(
            "{:>9}, α = 20/s: KE/SE at the end {end:.2e}, lowest {lo:.2e}, regrowth from there ×{regrowth:.2e}",
            f.name()
        );
        if f == Formulation::Tet4Vanp {
            assert!(end < 1e-8, "tet4_vanp not at rest: KE/SE = {end:e}");
            assert!(regrowth < 100.0, "tet4_vanp: kinetic energy grew again ×{regrowth:e}");
        }
    }
}

/// The whole-stress form of Joldes et al. (2009) / NiftySim on one material: P(F̃),
/// F̃ = (J̃_e/J_e)^(1/3) F_e, J̃_e the mean of the nodal volume ratios; nodal forces.
fn whole_stress_forces(mesh: &Mesh, mat: &tled::material::NeoHookean, u: &[[f64; 3]]) -> Vec<[f64; 3]> {
    use tled::element::tet4::Tet4Pre;
    use tled::material::Material;
    let b = &mesh.blocks[0];
    let cells: Vec<[usize; 4]> = (0..b.len()).map(|c| std::array::from_fn(|a| b.cell(c)[a])).collect();
    let pre: Vec<Tet4Pre> =
        cells.iter().map(|c| Tet4Pre::new(&std::array::from_fn(|a| mesh.nodes[c[a]])).unwrap()).collect();
    let grad_f = |c: &[usize; 4], p: &Tet4Pre| {
        let g = p.gradients();
        let mut f = nalgebra::Matrix3::<f64>::identity();
        for a in 0..4 {
            for i in 0..3 {
                for j in 0..3 {
                    f[(i, j)] += u[c[a]][i] * g[a][j];
                }
            }
        }
        f
    };
    let n = mesh.num_nodes();
    let (mut vj, mut v) = (vec![0.0; n], vec![0.0; n]);
    for (c, p) in cells.iter().zip(&pre) {
        let j = grad_f(c, p).determinant();
        for &a in c {
            vj[a] += p.v0 * j;
            v[a] += p.v0;
        }
    }
    let mut out = vec![[0.0; 3]; n];
    for (c, p) in cells.iter().zip(&pre) {
        let f = grad_f(c, p);
        let jt = c.iter().map(|&a| vj[a] / v[a]).sum::<f64>() / 4.0;
        let pk = mat.pk1(&(f * (jt / f.determinant()).cbrt()));
        for (a, g) in c.iter().zip(p.gradients()) {
            for i in 0..3 {
                out[*a][i] += p.v0 * (pk[(i, 0)] * g[0] + pk[(i, 1)] * g[1] + pk[(i, 2)] * g[2]);
            }
        }
    }
    out
}

#[test]
fn the_whole_stress_form_has_no_potential_even_on_one_material() {
    // Symmetry of the tangent (central differences of the forces) at a deformed state, one
    // material: the pressure-only form (tet4_anp) is the gradient of an energy, P(F̃) is not.
    let mesh = tet_mesh(2);
    let e = brain(0.49);
    let mat = tled::material::NeoHookean::from_elastic(&e);
    let anp = single_model(&mesh, Formulation::Tet4Anp, neo(e), Constraints::default(), vec![]);
    let mut rng = Lcg(12);
    let u: Vec<[f64; 3]> = mesh
        .nodes
        .iter()
        .map(|x| [0.003 * rng.next() + 0.1 * x[1], 0.003 * rng.next(), 0.003 * rng.next() - 0.1 * x[2]])
        .collect();
    let tangent = |force: &dyn Fn(&[[f64; 3]]) -> Vec<[f64; 3]>| {
        let m = 3 * u.len();
        let h = 1e-7;
        let mut k = DMatrix::zeros(m, m);
        for c in 0..m {
            let (mut up, mut um) = (u.clone(), u.clone());
            up[c / 3][c % 3] += h;
            um[c / 3][c % 3] -= h;
            let (fp, fm) = (force(&up), force(&um));
            for r in 0..m {
                k[(r, c)] = (fp[r / 3][r % 3] - fm[r / 3][r % 3]) / (2.0 * h);
            }
        }
        k
    };
    let a_anp = asymmetry(&tangent(&|v| forces(&anp, v)));
    let a_whole = asymmetry(&tangent(&|v| whole_stress_forces(&mesh, &mat, v)));
    // The two forms agree to first order in J̃ − J (module docs of element::tet4).
    let d = {
        let (fa, fw) = (forces(&anp, &u), whole_stress_forces(&mesh, &mat, &u));
        let s = fa.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
        fa.iter().flatten().zip(fw.iter().flatten()).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max) / s
    };
    eprintln!("one material: |K − Kᵀ|/|K| = {a_anp:.2e} (tet4_anp, P̂), {a_whole:.2e} (P(F̃)); forces differ by {d:.2e}");
    assert!(a_anp < 1e-6, "tet4_anp tangent should be symmetric on one material: {a_anp:e}");
    assert!(a_whole > 100.0 * a_anp.max(1e-9), "P(F̃) tangent asymmetry {a_whole:e}");
}
