//! hex8_ps, the one-point hex8 with physical (assumed-strain) hourglass stabilisation.
//! The generic element checks (patch test on distorted meshes, rigid rotation, finite differences
//! of the energy, homogeneous stretch, conservative Δt_cr) run it in tests/elements.rs; here: the
//! coarse-mesh bending that is its point, against Timoshenko's closed form, and objectivity of the
//! stabilisation in a deformed, rotated state.

use crate::common::*;

use nalgebra::{Rotation3, Vector3};
use tled::element::Formulation;
use tled::integrator::tled::{run, TledParams};
use tled::mesh::generate::box_hex8;
use tled::model::{Constraints, Curve, LoadedSet};

/// Timoshenko's tip deflection of a clamped rectangular cantilever (length l, square section t×t)
/// under an end shear force: δ = F l³/(3EI) + F l/(k G A), with Cowper's shear coefficient
/// k = 10(1+ν)/(12+11ν). Returns the force for the tip deflection `tip`.
fn timoshenko_force(e: f64, nu: f64, l: f64, t: f64, tip: f64) -> f64 {
    let (i, a) = (t.powi(4) / 12.0, t * t);
    let g = e / (2.0 * (1.0 + nu));
    let k = 10.0 * (1.0 + nu) / (12.0 + 11.0 * nu);
    tip / (l.powi(3) / (3.0 * e * i) + l / (k * g * a))
}

/// Reaction of a cantilever l × t × t whose end face is moved down by `tip` (x and y free),
/// meshed with `n` × 1 × 1 elements of `f`, at rest after a damped TLED run. The clamp is the
/// beam theory's: the section at x = 0 stays plane and in place (u_x = u_z = 0) but free to
/// contract sideways (u_y fixed at one node only), so the closed form applies without the 3D
/// boundary layer of a fully fixed face.
fn cantilever_reaction(f: Formulation, nu: f64, n: usize, l: f64, t: f64, tip: f64) -> f64 {
    let mesh = box_hex8([0.0; 3], [l, t, t], [n, 1, 1]);
    let mut cons = Constraints::default();
    let mut end = Vec::new();
    for (i, x) in mesh.nodes.iter().enumerate() {
        if x[0].abs() < 1e-12 {
            cons.push(i, 0, 0.0, Curve::Constant);
            cons.push(i, 2, 0.0, Curve::Constant);
            if x[1].abs() < 1e-12 && x[2].abs() < 1e-12 {
                cons.push(i, 1, 0.0, Curve::Constant);
            }
        } else if (x[0] - l).abs() < 1e-12 {
            cons.push(i, 2, -tip, Curve::Smooth345 { duration: 2.0 });
            end.push(i);
        }
    }
    let loaded = vec![LoadedSet { name: "end".into(), nodes: end }];
    let model = single_model(&mesh, f, neo(brain(nu)), cons, loaded);
    // α = 4/s is about critical for the first bending mode of the unlocked beam (≈ 1.8 rad/s).
    let r = run(&model, &TledParams { end_time: 14.0, damping: 4.0, ..Default::default() }, None).unwrap();
    assert!(r.final_energy.kinetic < 1e-8 * r.final_energy.strain, "{}: not at rest", f.name());
    -r.reactions[0][2]
}

#[test]
fn coarse_cantilever_bends_like_timoshenko_and_the_kappa_element_does_not() {
    // One element through the thickness, four along: L/t = 10, tip deflection L/1000 (small strain).
    let (l, t) = (0.1, 0.01);
    let tip = l * 1e-3;
    for nu in [0.49, 0.499] {
        let reference = timoshenko_force(3000.0, nu, l, t, tip);
        let ratio = |f| cantilever_reaction(f, nu, 4, l, t, tip) / reference;
        let (ps, ui, full) = (ratio(Formulation::Hex8Ps), ratio(Formulation::Hex8Ui), ratio(Formulation::Hex8Full));
        eprintln!("ν = {nu}, 4×1×1 cantilever, reaction / Timoshenko: hex8_ps {ps:.3}, hex8_ui (κ_HG 0.075) {ui:.2}, hex8_full {full:.2}");
        assert!((ps - 1.0).abs() < 0.05, "ν = {nu}: hex8_ps {ps:.3} × Timoshenko");
        assert!(ui > 3.0, "ν = {nu}: hex8_ui with κ-hourglass control should be far too stiff, got {ui:.2}");
    }
}

#[test]
fn stabilisation_is_objective_in_a_deformed_state() {
    // A distorted 2×2×2 block with a non-affine (hourglass-exciting) deformation, then the same
    // deformed state rotated rigidly: energy unchanged, forces rotated.
    let mut mesh = box_hex8([0.0; 3], [0.1, 0.1, 0.1], [2, 2, 2]);
    distort_interior(&mut mesh, 0.05, 0.2, 4);
    let model = single_model(&mesh, Formulation::Hex8Ps, neo(brain(0.49)), Constraints::default(), vec![]);
    let mut rng = Lcg(17);
    let u: Vec<[f64; 3]> = mesh
        .nodes
        .iter()
        .map(|x| {
            let bend = 0.3 * x[0] * x[2] * 10.0;
            [
                bend + 0.002 * rng.next(),
                0.002 * rng.next() - 0.05 * x[1],
                -0.5 * x[0] * x[0] * 10.0 + 0.002 * rng.next(),
            ]
        })
        .collect();
    let r = Rotation3::from_euler_angles(0.7, -0.4, 1.9);
    let ur: Vec<[f64; 3]> = mesh
        .nodes
        .iter()
        .zip(&u)
        .map(|(x, d)| {
            let y = r * Vector3::new(x[0] + d[0], x[1] + d[1], x[2] + d[2]);
            [y[0] - x[0], y[1] - x[1], y[2] - x[2]]
        })
        .collect();
    let (w, wr) = (model.energies(&u).strain, model.energies(&ur).strain);
    assert!(w > 0.0 && (w - wr).abs() < 1e-10 * w, "energy {w:e} vs rotated {wr:e}");
    let (f, fr) = (forces(&model, &u), forces(&model, &ur));
    let fmax = f.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
    for (a, b) in f.iter().zip(&fr) {
        let ra = r * Vector3::new(a[0], a[1], a[2]);
        for d in 0..3 {
            assert!((ra[d] - b[d]).abs() < 1e-9 * fmax, "rotated force {b:?} vs R f {ra:?}");
        }
    }
}

/// DR on the column's `tension_ps` scene at 3 × 3 × 30 (the case's own load ramp): the bound
/// re-check follows hex8_ps's one-point kinematics (its centre's F). With the 2×2×2 Gauss points
/// of hex8_full it saw the hourglass modes' strains, raised element densities at every refresh
/// and never converged (40,000 iterations, the two supports' reactions off balance by 140 N).
#[test]
fn column_by_dynamic_relaxation_converges_and_balances() {
    use tled::case::Override;
    use tled::integrator::{dr, Status};
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../cases/column/case.toml");
    let set = [Override::parse("mesh.cells=[3,3,30]").unwrap()];
    let case = tled::case::load_with(&path, Some("tension_ps"), &set).unwrap();
    let params = dr::DrParams { max_iterations: 40_000, ..case.dr.clone() };
    let r = dr::run(&case.model, &params, None).unwrap();
    assert_eq!(r.status, Status::Converged, "{} iterations", r.iterations);
    // Global equilibrium: the reactions of the two supports cancel (no other load).
    let names: Vec<&str> = case.model.loaded_sets.iter().map(|s| s.name.as_str()).collect();
    let (b, t) = (names.iter().position(|&n| n == "bottom").unwrap(), names.iter().position(|&n| n == "top").unwrap());
    let scale = (0..3).map(|d| r.reactions[t][d].abs()).fold(0.0, f64::max);
    for d in 0..3 {
        let sum = r.reactions[b][d] + r.reactions[t][d];
        assert!(sum.abs() <= 1e-3 * scale, "reaction sum {sum} N in direction {d} (scale {scale} N)");
    }
}
