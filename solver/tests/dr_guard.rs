//! DR must not converge to garbage: a near-incompressible hex8_full cube compressed to half its
//! length on sliding supports (one element represents the homogeneous uniaxial state exactly,
//! so the closed form is the discrete answer). For every `load_iterations` the run either
//! converges to the closed form, or stops with a diagnosis whose fix works; a short A0 refresh
//! window must not give a false "converged".

use crate::common::*;

use tled::integrator::dr::{self, DrParams, DrResult};
use tled::model::Model;

const L: f64 = 0.1;
const STRETCH: f64 = 0.5;
const NU: f64 = 0.499;

/// cases/extreme (0.1 m cube of 4 × 4 × 4 hex8, rollers on x = 0, y = 0, z = 0, the top face
/// moved in z) as hex8_full at ν = 0.499, compressed to half its height by DR.
fn cube() -> Model {
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../cases/extreme/case.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("formulation = \"hex8_ui\"", "formulation = \"hex8_full\"")
        .replace("poisson_ratio = 0.49\n", &format!("poisson_ratio = {NU}\n"));
    let c = tled::case::load_str(&text, &path, Some("dr_50")).unwrap();
    assert_eq!(c.model.blocks[0].material().elastic.poisson_ratio, NU);
    c.model
}

/// max |u − u_exact| of the homogeneous state u = (λt − 1)(X e_x + Y e_y) + (λ − 1) Z e_z.
fn true_error(model: &Model, u: &[[f64; 3]]) -> f64 {
    let e = brain(NU);
    let (lt, _) = uniaxial_neo_hookean(e.mu(), e.kappa(), STRETCH);
    model
        .nodes
        .iter()
        .zip(u)
        .map(|(x, u)| {
            let ex = [(lt - 1.0) * x[0], (lt - 1.0) * x[1], (STRETCH - 1.0) * x[2]];
            (0..3).map(|d| (u[d] - ex[d]).abs()).fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
}

/// The run converged to the closed form: displacements within 10 ε, reaction within 0.1 %.
fn assert_correct(model: &Model, r: &DrResult, tol: f64, what: &str) {
    let e = brain(NU);
    let (_, p_axial) = uniaxial_neo_hookean(e.mu(), e.kappa(), STRETCH);
    let err = true_error(model, &r.u);
    assert!(err <= 10.0 * tol, "{what}: reported converged with true error {err:e} m (ε = {tol:e} m)");
    let exact = p_axial * L * L;
    let top = model.loaded_sets.iter().position(|s| s.name == "top").unwrap();
    let got = r.reactions[top][2];
    assert!((got - exact).abs() <= 1e-3 * exact.abs(), "{what}: reaction {got} N against the closed form {exact} N");
}

/// The fix a DR diagnosis names for `load_iterations`, if any: "solver.load_iterations = N".
fn suggested_load_iterations(msg: &str) -> Option<usize> {
    let key = "solver.load_iterations = ";
    let at = msg.find(key)? + key.len();
    msg[at..].chars().take_while(|c| c.is_ascii_digit()).collect::<String>().parse().ok()
}

fn params(load_iterations: usize) -> DrParams {
    DrParams { tolerance: 1e-10, load_iterations, max_iterations: 400_000, ..Default::default() }
}

/// Stopped with NaN at 1500, 2000, 3000 and 5000 load iterations ("the eigenvalue bound Am was
/// exceeded … report this case": hex8_full had no deformed-state bound re-check). The issue also
/// saw exits "converged" on a folded mesh (negative corner Jacobians while every Gauss-point J
/// stayed ≥ 0.32); the corner check now stops those (`corner_inversion`, unit tests in
/// element/inversion.rs).
#[test]
fn near_incompressible_hex8_full_cube_converges_to_the_closed_form_or_names_a_fix_that_works() {
    let model = cube();
    for load in [1500, 2000, 3000, 5000] {
        let p = params(load);
        match dr::run(&model, &p, None) {
            Ok(r) => {
                assert!(r.converged(), "load_iterations = {load}: not converged after {} iterations", r.iterations);
                assert_correct(&model, &r, p.tolerance, &format!("load_iterations = {load}"));
            }
            Err(e) => {
                let msg = e.to_string();
                assert!(!msg.contains("refine the mesh"), "load_iterations = {load}: {msg}");
                let fix = suggested_load_iterations(&msg)
                    .unwrap_or_else(|| panic!("load_iterations = {load}: the diagnosis names no working fix: {msg}"));
                assert!(fix > load, "{msg}");
                let r = dr::run(&model, &params(fix), None)
                    .unwrap_or_else(|e| panic!("load_iterations = {load}: the suggested {fix} fails too: {e}"));
                assert!(r.converged());
                assert_correct(&model, &r, p.tolerance, &format!("suggested load_iterations = {fix}"));
            }
        }
    }
}

/// With `refresh_every = 10` the quotient can rise above Am (the issue: A0 clamped to Am, estimate
/// 2e-11 m, "converged" at a true error of 8.5e-8 m; here, at 500 load iterations, NaN). A clamped
/// A0 must never end a run as converged; the decision itself is tested in control.rs.
#[test]
fn a_short_refresh_window_never_gives_a_false_convergence() {
    let model = cube();
    let p = DrParams { refresh_every: 10, ..params(500) };
    match dr::run(&model, &p, None) {
        Ok(r) if r.converged() => assert_correct(&model, &r, p.tolerance, "refresh_every = 10"),
        Ok(r) => assert!(r.error_estimate > p.tolerance, "not converged but estimate {:e}", r.error_estimate),
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.contains("refresh_every"), "{msg}");
        }
    }
}

/// Outcomes over load_iterations (`cargo nextest run -p tled --test suite --run-ignored all -E 'test(/^dr_guard::.*sweep/)' --no-capture`).
#[test]
#[ignore]
fn sweep() {
    let model = cube();
    for refresh in [100, 10] {
        for load in [500, 1000, 1500, 2000, 3000, 4000, 5000, 8000, 10_000, 12_000] {
            let p = DrParams { refresh_every: refresh, ..params(load) };
            match dr::run(&model, &p, None) {
                Ok(r) => {
                    let top = model.loaded_sets.iter().position(|s| s.name == "top").unwrap();
                    println!(
                        "refresh {refresh} load {load}: {:?} it {} est {:e} true {:e} R {:.3} corner {:?} mass {:?}",
                        r.status,
                        r.iterations,
                        r.error_estimate,
                        true_error(&model, &r.u),
                        r.reactions[top][2],
                        dr::corner_inversion(&model, &r.u).map(|c| c.min_j),
                        r.mass
                    )
                }
                Err(e) => println!("refresh {refresh} load {load}: Err {e}"),
            }
        }
    }
}

/// A hex8_full mesh folded at a corner (an interior node of the compressed cube pushed across
/// the face below it) passes the Gauss-point check of the force evaluation; the corner check
/// DR runs at every refresh and before it reports a result must name the element.
#[test]
fn a_hex8_full_mesh_folded_at_a_corner_is_caught_where_the_gauss_points_miss_it() {
    let model = cube();
    let e = brain(NU);
    let (lt, _) = uniaxial_neo_hookean(e.mu(), e.kappa(), STRETCH);
    let mut u: Vec<[f64; 3]> =
        model.nodes.iter().map(|x| [(lt - 1.0) * x[0], (lt - 1.0) * x[1], (STRETCH - 1.0) * x[2]]).collect();
    assert!(dr::corner_inversion(&model, &u).is_none());
    // node (0.05, 0.05, 0.05) sits at z = 0.025 and the layer below it at 0.0125: push it 1.4
    // layers down
    let i = model.nodes.iter().position(|x| x.iter().all(|&c| (c - 0.05).abs() < 1e-12)).unwrap();
    u[i][2] -= 1.4 * 0.0125;
    let mut ws = model.workspace();
    let mut f = vec![[0.0; 3]; u.len()];
    let check = model.internal_forces_into(&u, &mut ws, &mut f);
    assert!(check.ok() && check.min_j > 0.0, "the Gauss points see it: {check:?}");
    let bad = dr::corner_inversion(&model, &u).expect("the fold is not seen");
    assert!(bad.min_j < 0.0 && bad.finite);
    let msg = dr::diagnose_at(&model, &bad, 100, 0, &Default::default(), Some(&u)).to_string();
    assert!(msg.contains(&format!("element {}", bad.element)) && !msg.contains("refine the mesh"), "{msg}");
}
