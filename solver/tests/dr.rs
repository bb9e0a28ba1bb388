//! Dynamic relaxation tests: convergence to the static solution within the requested ε (closed
//! form, and a run with ε 1000× tighter), adaptive against fixed A0, the fictitious-mass bound
//! Am against the true maximum eigenvalue (undeformed and deformed), the termination estimate
//! against the true error, the not-converged status, the watchdog, thread determinism, and the
//! DR fields of case files.

use crate::common::*;

use tled::integrator::dr::{self, A0Mode, DrParams, DrResult, FictitiousMass};
use tled::integrator::Status;
use tled::mesh::generate::box_hex8;
use tled::model::{Constraints, Curve, Model};

fn max_diff(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter().flatten().zip(b.iter().flatten()).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// A 0.05 × 0.05 × 0.1 m block of 3 × 3 × 6 hex8, bottom fixed, top moved 10 mm sideways (x)
/// and held in y, z: bending and shear, a non-homogeneous field.
fn bending_block(nu: f64) -> Model {
    let (a, h) = (0.05, 0.1);
    let mesh = box_hex8([0.0; 3], [a, a, h], [3, 3, 6]);
    let mut cons = Constraints::default();
    let mut top = Vec::new();
    let mut bottom = Vec::new();
    for (i, x) in mesh.nodes.iter().enumerate() {
        if x[2].abs() < 1e-12 {
            for d in 0..3 {
                cons.push(i, d, 0.0, Curve::Constant);
            }
            bottom.push(i);
        } else if (x[2] - h).abs() < 1e-12 {
            cons.push(i, 0, 0.01, Curve::Smooth345 { duration: 1.0 });
            cons.push(i, 1, 0.0, Curve::Constant);
            cons.push(i, 2, 0.0, Curve::Constant);
            top.push(i);
        }
    }
    let loaded = vec![
        tled::model::LoadedSet { name: "bottom".into(), nodes: bottom },
        tled::model::LoadedSet { name: "top".into(), nodes: top },
    ];
    hex_model(&mesh, neo(brain(nu)), 0.075, cons, loaded)
}

fn params(tolerance: f64) -> DrParams {
    DrParams { tolerance, load_iterations: 200, ..Default::default() }
}

fn solve(model: &Model, p: &DrParams) -> DrResult {
    let r = dr::run(model, p, None).expect("DR run");
    assert_eq!(
        r.status,
        Status::Converged,
        "not converged: {} iterations, estimate {:e}",
        r.iterations,
        r.error_estimate
    );
    r
}

#[test]
fn uniaxial_stretch_converges_to_closed_form_within_tolerance() {
    for (stretch, nu, eps) in [(1.2, 0.49, 1e-7), (0.8, 0.45, 1e-6)] {
        let l = 0.1;
        let (mesh, cons, loaded) = roller_block(2, l, stretch, 1.0);
        let e = brain(nu);
        let model = hex_model(&mesh, neo(e), 0.075, cons, loaded);
        let mut calls = 0;
        let mut cb = |_: f64, _: &str| calls += 1;
        let r = dr::run(&model, &params(eps), Some(&mut cb)).unwrap();
        assert!(r.converged());
        assert!(calls > 0);
        let (lt, p11) = uniaxial_neo_hookean(e.mu(), e.kappa(), stretch);
        let exact: Vec<[f64; 3]> =
            mesh.nodes.iter().map(|x| [(stretch - 1.0) * x[0], (lt - 1.0) * x[1], (lt - 1.0) * x[2]]).collect();
        let err = max_diff(&r.u, &exact);
        eprintln!(
            "uniaxial λ1={stretch} ν={nu}: {} iterations, true error {err:.3e} m, estimate {:.3e} m, ε {eps:e}",
            r.iterations, r.error_estimate
        );
        assert!(err <= 2.0 * eps, "λ1={stretch}: true error {err:e} > 2ε = {:e}", 2.0 * eps);
        let fx = r.reactions[0][0];
        assert!((fx - p11 * l * l).abs() < 1e-3 * (p11 * l * l).abs(), "F_x {fx:e} vs {:e}", p11 * l * l);
    }
}

#[test]
fn bending_block_matches_a_1000_times_tighter_run() {
    let model = bending_block(0.49);
    let eps = 1e-6;
    let reference = solve(&model, &params(eps / 1000.0));
    let r = solve(&model, &params(eps));
    let err = max_diff(&r.u, &reference.u);
    eprintln!(
        "bending: {} iterations (reference {}), true error {err:.3e} m, estimate {:.3e} m, ε {eps:e}",
        r.iterations, reference.iterations, r.error_estimate
    );
    assert!(err <= 2.0 * eps, "true error {err:e} > 2ε");
    // The two runs agree on the reactions (equilibrium: top and bottom balance).
    let (rt, rb) = (reference.reactions[1], reference.reactions[0]);
    assert!((rt[0] + rb[0]).abs() < 1e-6 * rt[0].abs(), "top {rt:?} bottom {rb:?}");
    assert!(r.history.len() >= 3 && r.history.iter().all(|s| s.a0 > 0.0 && s.a0 < r.am && s.rho < 1.0));
}

#[test]
fn termination_estimate_is_within_a_small_factor_of_the_true_error() {
    // The estimate at termination against the true error ‖u* − u‖∞ (u* from ε = 1e-11 m).
    let model = bending_block(0.45);
    let exact = solve(&model, &params(1e-12)).u;
    let mut ratios = Vec::new();
    for eps in [1e-6, 1e-7, 1e-8, 1e-9] {
        let r = solve(&model, &params(eps));
        let err = max_diff(&r.u, &exact);
        let ratio = r.error_estimate / err;
        eprintln!(
            "ε = {eps:.0e}: {} iterations, estimate {:.3e}, true {err:.3e}, estimate/true = {ratio:.2}",
            r.iterations, r.error_estimate
        );
        assert!(err <= 2.0 * eps, "ε = {eps:e}: true error {err:e}");
        ratios.push(ratio);
    }
    for r in &ratios {
        assert!(*r > 1.0 / 3.0 && *r < 3.0, "estimate/true error ratios {ratios:?}");
    }
}

#[test]
fn adaptive_needs_fewer_iterations_than_fixed_with_a_poor_a0() {
    let model = bending_block(0.49);
    let eps = 1e-6;
    let reference = solve(&model, &params(eps / 1000.0));
    let adaptive = solve(&model, &params(eps));
    let mut line =
        format!("adaptive: {} iterations (A0 = {:.3e}, Am = {:.3e})", adaptive.iterations, adaptive.a0, adaptive.am);
    for factor in [10.0, 0.1] {
        let fixed = solve(&model, &DrParams { a0: A0Mode::Fixed(factor * adaptive.a0), ..params(eps) });
        let err = max_diff(&fixed.u, &reference.u);
        line += &format!("; fixed A0 × {factor}: {} iterations, true error {err:.2e}", fixed.iterations);
        assert!(
            fixed.iterations > adaptive.iterations * 3 / 2,
            "fixed A0 × {factor}: {} iterations vs adaptive {}",
            fixed.iterations,
            adaptive.iterations
        );
        // A fair race: the fixed run also ends within the tolerance.
        assert!(err <= 2.0 * eps, "fixed A0 × {factor}: true error {err:e}");
    }
    eprintln!("{line}");
}

#[test]
fn am_bounds_the_true_maximum_eigenvalue_undeformed_and_deformed() {
    let mut mesh = box_hex8([0.0; 3], [0.06, 0.06, 0.06], [3, 3, 3]);
    distort_interior(&mut mesh, 0.02, 0.2, 9);
    for (nu, kappa) in [(0.49, 0.075), (0.3, 0.1)] {
        let model = hex_model(&mesh, neo(brain(nu)), kappa, Constraints::default(), vec![]);
        let u0 = vec![[0.0; 3]; model.num_nodes()];
        let mut fm = FictitiousMass::new(&model, &u0, 1.0).unwrap();
        let with_mass = |m: &[f64]| {
            let mut mm = model.clone();
            mm.mass = m.to_vec();
            mm
        };
        let lam0 = max_eigenvalue(&with_mass(&fm.mass), &u0);
        eprintln!("ν={nu}: undeformed λ_max/Am = {:.3}", lam0 / fm.am);
        assert!(lam0 <= fm.am, "undeformed: λ_max {lam0:e} > Am {:e}", fm.am);
        // No element is lighter than its physical mass.
        assert!(fm.mass.iter().zip(&model.mass).all(|(f, p)| *f >= *p * (1.0 - 1e-12)));
        // Deformed: 50 % isochoric compression along z, a shear, and a random perturbation.
        let mut rng = Lcg(3);
        let (c, s) = (0.5f64, 0.2);
        let lat = 1.0 / c.sqrt();
        let u: Vec<[f64; 3]> = mesh
            .nodes
            .iter()
            .map(|x| {
                let y = [lat * x[0] + s * x[2], lat * x[1], c * x[2]];
                [y[0] - x[0] + 5e-4 * rng.next(), y[1] - x[1] + 5e-4 * rng.next(), y[2] - x[2] + 5e-4 * rng.next()]
            })
            .collect();
        let lam_ref_mass = max_eigenvalue(&with_mass(&fm.mass), &u);
        let raised = fm.recheck(&model, &u);
        let lam = max_eigenvalue(&with_mass(&fm.mass), &u);
        eprintln!(
            "ν={nu}: deformed λ_max/Am = {:.3} with the reference masses, {:.3} after the re-check ({raised} of {} elements raised)",
            lam_ref_mass / fm.am,
            lam / fm.am,
            model.num_elements()
        );
        assert!(raised > 0, "the compression must raise element bounds");
        assert!(lam <= fm.am, "deformed: λ_max {lam:e} > Am {:e}", fm.am);
        // Without the re-check the reference masses would not bound this state.
        assert!(lam_ref_mass > fm.am, "expected the deformed state to exceed the reference bound");
    }
}

#[test]
fn current_bound_at_rest_is_close_to_the_flanagan_belytschko_bound() {
    let mesh = box_hex8([0.0; 3], [0.04, 0.06, 0.1], [2, 2, 2]);
    let model = hex_model(&mesh, neo(brain(0.49)), 0.075, Constraints::default(), vec![]);
    let b = &model.blocks[0];
    let (mut fb, mut cur) = (vec![0.0; b.len()], vec![0.0; b.len()]);
    b.eigenvalue_bound_coefficients(&mut fb);
    assert!(b.current_eigenvalue_bound_coefficients(&vec![[0.0; 3]; model.num_nodes()], &mut cur));
    for (f, c) in fb.iter().zip(&cur) {
        assert!(c <= f && *c > 0.9 * f, "tangent bound {c:e} vs Flanagan–Belytschko {f:e}");
    }
}

/// hex8_ui's bound keeps its reference-configuration part (the eigenbasis of W, the hourglass
/// term) from the first re-check: later re-checks at other states, and the first state again,
/// give what a fresh model gives there, bit for bit.
#[test]
fn current_bound_constants_are_kept_and_do_not_depend_on_the_state() {
    let mesh = box_hex8([0.0; 3], [0.04, 0.06, 0.1], [2, 2, 3]);
    let model = || hex_model(&mesh, neo(brain(0.49)), 0.075, Constraints::default(), vec![]);
    let (m, fresh) = (model(), model());
    let n = m.num_nodes();
    let rest = vec![[0.0; 3]; n];
    // a non-affine state: axial compression growing with height, and a twist
    let squeezed: Vec<[f64; 3]> = mesh
        .nodes
        .iter()
        .map(|x| [0.2 * x[0] * x[2] / 0.1, -0.3 * x[2] * x[0] / 0.04, -0.25 * x[2] * x[2] / 0.1])
        .collect();
    let bounds = |model: &Model, u: &[[f64; 3]]| {
        let mut k = vec![0.0; model.blocks[0].len()];
        assert!(model.blocks[0].current_eigenvalue_bound_coefficients(u, &mut k));
        k.iter().map(|v| v.to_bits()).collect::<Vec<u64>>()
    };
    let first = bounds(&m, &rest);
    let deformed = bounds(&m, &squeezed);
    assert_eq!(bounds(&m, &rest), first, "the rest state's bound changed after a re-check elsewhere");
    assert_eq!(bounds(&fresh, &squeezed), deformed, "a fresh model's bound differs");
    let grew = deformed.iter().zip(&first).filter(|(d, f)| f64::from_bits(**d) > f64::from_bits(**f)).count();
    assert!(grew > 0, "the compressed state should raise some element bounds");
}

#[test]
fn large_compression_raises_masses_and_converges() {
    // 30 % compression of a nearly incompressible block: elements stiffen and flatten.
    let l = 0.05;
    let mesh = box_hex8([0.0; 3], [l, l, l], [3, 3, 3]);
    let mut cons = Constraints::default();
    for (i, x) in mesh.nodes.iter().enumerate() {
        if x[2].abs() < 1e-12 {
            for d in 0..3 {
                cons.push(i, d, 0.0, Curve::Constant);
            }
        } else if (x[2] - l).abs() < 1e-12 {
            cons.push(i, 2, -0.3 * l, Curve::Smooth345 { duration: 1.0 });
        }
    }
    let model = hex_model(&mesh, neo(brain(0.49)), 0.075, cons, vec![]);
    let r = solve(&model, &params(1e-7));
    eprintln!(
        "compression: {} iterations, {} element raises, fictitious/physical mass {:.2}",
        r.iterations,
        r.mass.element_raises,
        r.mass.fictitious / r.mass.physical
    );
    assert!(r.mass.element_raises > 0);
    assert_eq!(r.mass.global_raises, 0);
}

#[test]
fn under_estimated_bound_is_caught_by_the_watchdog() {
    // Every element bound × 0.2: Am is too low and the plain iteration would diverge.
    let model = bending_block(0.49);
    let eps = 1e-6;
    let reference = solve(&model, &params(eps / 1000.0));
    let r = solve(&model, &DrParams { bound_factor: 0.2, ..params(eps) });
    let err = max_diff(&r.u, &reference.u);
    eprintln!(
        "watchdog: {} doublings, {} iterations, true error {err:.2e}, mass ratio {:.2}",
        r.mass.global_raises,
        r.iterations,
        r.mass.fictitious / r.mass.physical
    );
    assert!(r.mass.global_raises >= 1);
    assert!(err <= 2.0 * eps, "true error {err:e}");
}

#[test]
fn iteration_limit_is_reported_as_not_converged() {
    let model = bending_block(0.49);
    let r = dr::run(&model, &DrParams { max_iterations: 300, ..params(1e-12) }, None).unwrap();
    assert_eq!(r.status, Status::NotConverged);
    assert!(!r.converged());
    assert_eq!(r.iterations, 300);
    assert!(r.error_estimate > 1e-12 && r.error_estimate.is_finite());
}

const DR_CASE: &str = r#"
name = "drblock"
[mesh]
type = "box"
size = [0.05, 0.05, 0.1]
cells = [2, 2, 4]
[materials.soft]
model = "neo_hookean"
youngs_modulus = 3000.0
poisson_ratio = 0.49
density = 1000.0
[[element_sets]]
name = "body"
material = "soft"
formulation = "hex8_ui"
[node_sets.bottom]
plane = { axis = "z", value = 0.0 }
[node_sets.top]
plane = { axis = "z", value = 0.1 }
[boundary.fix]
type = "fixed"
set = "bottom"
[boundary.push]
type = "displacement"
set = "top"
value = [0.01, 0.0, -0.005]
duration = 1.0
[solver]
type = "dr"
tolerance = 1e-6
load_iterations = 100
"#;

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("tled-dr-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn dr_case_runs_and_writes_summary_and_history() {
    let dir = temp_dir("ok");
    let case = tled::case::load_str(DR_CASE, &dir.join("case.toml"), None).unwrap();
    assert_eq!(case.dr.tolerance, 1e-6);
    assert_eq!(case.dr.load_iterations, 100);
    assert_eq!(case.dr.refresh_every, DrParams::default().refresh_every);
    let out = dir.join("out");
    let (r, summary) = tled::run::run_dr_case(&case, &out, None).unwrap();
    assert!(r.converged());
    assert_eq!(summary["status"], "converged");
    assert_eq!(summary["solver"], "dr");
    assert!(summary["reaction_forces"]["top"].is_array() && summary["reaction_forces"]["bottom"].is_array());
    assert!(out.join("result.vtu").exists() && !out.join("not_converged.vtu").exists());
    let csv = std::fs::read_to_string(out.join("dr_history.csv")).unwrap();
    let mut lines = csv.lines();
    assert!(lines.next().unwrap().starts_with("iteration,A0,rho,error_estimate,max_du"));
    let rows: Vec<&str> = lines.collect();
    assert!(rows.len() >= r.iterations / case.dr.refresh_every);
    assert!(rows.last().unwrap().starts_with(&format!("{},", r.iterations)));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn not_converged_case_is_marked_and_the_cli_exits_non_zero() {
    let dir = temp_dir("nc");
    let text = DR_CASE.replace("tolerance = 1e-6", "tolerance = 1e-12\nmax_iterations = 200");
    let file = dir.join("case.toml");
    std::fs::write(&file, &text).unwrap();
    let case = tled::case::load(&file, None).unwrap();
    let out = dir.join("lib");
    let (r, summary) = tled::run::run_dr_case(&case, &out, None).unwrap();
    assert_eq!(r.status, Status::NotConverged);
    assert_eq!(summary["status"], "not_converged");
    assert_eq!(summary["converged"], false);
    assert!(summary["warning"].as_str().unwrap().contains("NOT CONVERGED"));
    assert!(!out.join("result.vtu").exists() && out.join("not_converged.vtu").exists());
    // The command line: exit status 5, and it says so.
    let cli = std::process::Command::new(env!("CARGO_BIN_EXE_tled"))
        .args(["run", file.to_str().unwrap(), "--out", dir.join("cli").to_str().unwrap(), "--threads", "1"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&cli.stderr);
    assert_eq!(cli.status.code(), Some(5), "{stderr}");
    assert!(stderr.contains("NOT CONVERGED"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn dr_fields_are_validated_and_kept_apart_from_tled() {
    let file = std::path::PathBuf::from("/virtual/case.toml");
    let err = |text: String| match tled::case::load_str(&text, &file, None) {
        Ok(_) => panic!("expected an error for:\n{text}"),
        Err(e) => e.to_string(),
    };
    let e = err(DR_CASE.replace("tolerance = 1e-6", "tolerance = -1e-6"));
    assert!(e.contains("/virtual/case.toml") && e.contains("solver.tolerance = -0.000001"), "{e}");
    let e = err(DR_CASE.replace("load_iterations = 100", "load_iterations = 100\nrefresh_every = 5\nzeta = 1.0"));
    assert!(e.contains("solver.refresh_every = 5") && e.contains("solver.zeta = 1"), "{e}");
    let e = err(DR_CASE.replace("load_iterations = 100", "load_iterations = 100\nend_time = 1.0"));
    assert!(e.contains("solver.end_time is a TLED field"), "{e}");
    let e = err(DR_CASE.replace("type = \"dr\"", "type = \"tled\""));
    assert!(
        e.contains("solver.end_time [s] is required") && e.contains("solver.tolerance is a dynamic-relaxation field"),
        "{e}"
    );
    let e = err(DR_CASE.replace("load_iterations = 100", "load_iterations = 100\nmax_iterations = 50"));
    assert!(e.contains("solver.load_iterations = 100 must be below"), "{e}");
    // A fixed A0 above Am is refused when the case is loaded (tled check), naming the field.
    let e = err(DR_CASE.replace("load_iterations = 100", "load_iterations = 100\na0 = 1e12"));
    assert!(e.contains("solver.a0") && e.contains("Am"), "{e}");
}

#[test]
fn same_result_bit_for_bit_on_1_and_2_threads() {
    let model = sheared_cube_model(1.0);
    let p = DrParams { max_iterations: 400, load_iterations: 150, refresh_every: 50, ..Default::default() };
    let go = |t: usize| {
        rayon::ThreadPoolBuilder::new().num_threads(t).build().unwrap().install(|| dr::run(&model, &p, None).unwrap())
    };
    let (a, b) = (go(1), go(2));
    assert_eq!(a.iterations, b.iterations);
    for (x, y) in a.u.iter().flatten().zip(b.u.iter().flatten()) {
        assert_eq!(x.to_bits(), y.to_bits());
    }
    assert_eq!(a.history.len(), b.history.len());
    for (x, y) in a.history.iter().zip(&b.history) {
        assert_eq!((x.a0.to_bits(), x.error_estimate.to_bits()), (y.a0.to_bits(), y.error_estimate.to_bits()));
    }
}

#[test]
fn inverting_load_stops_with_a_diagnosis() {
    // One corner node pushed through the block in a single iteration: the one-point J of its
    // element, 1 + u·∂h/∂X = 1 − 0.15 × 10, is negative.
    let mesh = box_hex8([0.0; 3], [0.1, 0.1, 0.1], [4, 4, 4]);
    let mut cons = Constraints::default();
    for (i, x) in mesh.nodes.iter().enumerate() {
        if x[2].abs() < 1e-12 {
            for d in 0..3 {
                cons.push(i, d, 0.0, Curve::Constant);
            }
        } else if x.iter().all(|&v| (v - 0.1).abs() < 1e-12) {
            cons.push(i, 2, -0.15, Curve::Smooth345 { duration: 1.0 });
        }
    }
    let model = hex_model(&mesh, neo(brain(0.49)), 0.075, cons, vec![]);
    let e = dr::run(&model, &DrParams { load_iterations: 1, ..Default::default() }, None).unwrap_err();
    assert!(e.mentions("DR stopped at iteration") && e.mentions("likely cause"), "{e}");
    assert!(e.mentions("solver.load_iterations"), "{e}");
}
