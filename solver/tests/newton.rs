//! The static Newton–Krylov solver (`solver.type = "newton"`, integrator/newton.rs): it must solve
//! the same discrete problem as DR (the same element kernels), to its tolerance, and refuse what
//! it cannot solve with a message that names the field.

use crate::common::*;

use tled::integrator::newton::{self, NewtonParams};

const NU: f64 = 0.499;
const STRETCH: f64 = 0.5;
const L: f64 = 0.1;

fn case_text(name: &str) -> (std::path::PathBuf, String) {
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../cases/{name}/case.toml"));
    let text = std::fs::read_to_string(&path).unwrap();
    (path, text)
}

/// cases/extreme's cube (4 × 4 × 4 hex8_full, rollers on three faces, the top moved to half the
/// height) at ν = 0.499: one element represents the homogeneous uniaxial state exactly, so the
/// closed form is the discrete answer. Newton reaches it, displacements within 10 × tolerance
/// and the reaction within 1e-6, from one requested increment (it halves where it must).
#[test]
fn newton_reaches_the_closed_form_of_a_near_incompressible_cube_compressed_to_half_its_height() {
    let (path, text) = case_text("extreme");
    let text = text
        .replace("formulation = \"hex8_ui\"", "formulation = \"hex8_full\"")
        .replace("poisson_ratio = 0.49\n", &format!("poisson_ratio = {NU}\n"));
    let model = tled::case::load_str(&text, &path, Some("dr_50")).unwrap().model;
    let tol = 1e-10;
    let r = newton::run(&model, &NewtonParams { tolerance: tol, ..Default::default() }, None).unwrap();
    assert!(r.converged());
    let e = brain(NU);
    let (lt, p_axial) = uniaxial_neo_hookean(e.mu(), e.kappa(), STRETCH);
    let err = model
        .nodes
        .iter()
        .zip(&r.u)
        .map(|(x, u)| {
            let ex = [(lt - 1.0) * x[0], (lt - 1.0) * x[1], (STRETCH - 1.0) * x[2]];
            (0..3).map(|d| (u[d] - ex[d]).abs()).fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    assert!(err <= 10.0 * tol, "true error {err:e} m against the tolerance {tol:e} m");
    let top = model.loaded_sets.iter().position(|s| s.name == "top").unwrap();
    let exact = p_axial * L * L;
    let got = r.reactions[top][2];
    assert!((got - exact).abs() <= 1e-6 * exact.abs(), "reaction {got} N against the closed form {exact} N");
    assert!(r.tangent_positive_definite, "uniaxial compression of a cube is a stable state");
    assert!(
        r.residual <= 1e-6 * r.reaction_scale,
        "residual {:e} N against reactions {:e} N",
        r.residual,
        r.reaction_scale
    );
}

/// The column's tension scene (hex8_full, 3 × 3 × 30, top moved (0.5, 0, 0.3) m: large rotation)
/// by Newton and by DR: the same equilibrium within DR's tolerance.
#[test]
fn newton_and_dr_reach_the_same_column_equilibrium() {
    let (path, text) = case_text("column");
    let text = text.replace("formulation = \"hex8_ui\"", "formulation = \"hex8_full\"");
    let dr_case = tled::case::load_str_with(
        &text,
        &path,
        None,
        &[tled::case::Override::parse("solver.load_iterations=2000").unwrap()],
    )
    .unwrap();
    let newton_case = tled::case::load_str(&text, &path, Some("newton")).unwrap();
    assert_eq!(newton_case.solver, tled::case::SolverKind::Newton);
    let dr = tled::integrator::dr::run(&dr_case.model, &dr_case.dr, None).unwrap();
    assert!(dr.converged());
    let nt = newton::run(&newton_case.model, &newton_case.newton, None).unwrap();
    let diff = dr.u.iter().zip(&nt.u).flat_map(|(a, b)| (0..3).map(move |d| (a[d] - b[d]).abs())).fold(0.0, f64::max);
    // DR stops at an estimated 1e-7 m, Newton at 1e-7 m: both within a few tolerances.
    assert!(diff < 5.0 * dr_case.dr.tolerance, "Newton and DR differ by {diff:e} m");
    assert!(nt.tangent_positive_definite);
    // The Krylov corrections and the lagged factorisations were used: fewer factorisations
    // than corrections.
    assert!(
        nt.factorisations < nt.iterations,
        "{} factorisations for {} corrections",
        nt.factorisations,
        nt.iterations
    );
}

/// The bi-material cylinder (its base case: hex8_full on the coarse hex mesh, 969 nodes, two
/// materials, half the top face moved) by Newton and by DR: the same equilibrium within DR's
/// tolerance. A bulky mesh (nested-dissection ordering) with a material jump, where the column
/// test is slender (banded ordering) and of one material.
#[test]
fn newton_and_dr_reach_the_same_bi_material_cylinder_equilibrium() {
    let (path, text) = case_text("cylinder");
    let dr_case = tled::case::load_str(&text, &path, None).unwrap();
    let newton_case = tled::case::load_str(&text, &path, Some("newton")).unwrap();
    let dr = tled::integrator::dr::run(&dr_case.model, &dr_case.dr, None).unwrap();
    assert!(dr.converged());
    let nt = newton::run(&newton_case.model, &newton_case.newton, None).unwrap();
    assert!(nt.converged() && nt.tangent_positive_definite);
    let diff = dr.u.iter().zip(&nt.u).flat_map(|(a, b)| (0..3).map(move |d| (a[d] - b[d]).abs())).fold(0.0, f64::max);
    assert!(diff < 5.0 * dr_case.dr.tolerance, "Newton and DR differ by {diff:e} m");
}

/// The smallest and largest eigenvalue of the free-DOF tangent of `model` at `u`, formed densely
/// by central differences of the assembled forces and solved by nalgebra's symmetric eigensolver.
fn tangent_eigenvalue_range(model: &tled::model::Model, u: &[[f64; 3]]) -> (f64, f64) {
    let mask = model.constraints.mask(model.num_nodes());
    let free: Vec<(usize, usize)> =
        (0..model.num_nodes()).flat_map(|i| (0..3).map(move |d| (i, d))).filter(|&(i, d)| !mask[i][d]).collect();
    let n = free.len();
    let mut k = nalgebra::DMatrix::<f64>::zeros(n, n);
    let mut ws = model.workspace();
    let (mut fp, mut fm) = (vec![[0.0; 3]; model.num_nodes()], vec![[0.0; 3]; model.num_nodes()]);
    let h = 1e-7;
    let mut u = u.to_vec();
    for (col, &(i, d)) in free.iter().enumerate() {
        let keep = u[i][d];
        u[i][d] = keep + h;
        model.internal_forces_into(&u, &mut ws, &mut fp);
        u[i][d] = keep - h;
        model.internal_forces_into(&u, &mut ws, &mut fm);
        u[i][d] = keep;
        for (row, &(a, b)) in free.iter().enumerate() {
            k[(row, col)] = (fp[a][b] - fm[a][b]) / (2.0 * h);
        }
    }
    let k = 0.5 * (&k + k.transpose());
    let eig = nalgebra::SymmetricEigen::new(k).eigenvalues;
    (eig.min(), eig.max())
}

/// The stability flag against an independent eigenvalue computation (1,392 free DOFs of the
/// hex8_full column), at two states: Newton's answer to the tension scene (a stable equilibrium)
/// and the column compressed homogeneously to 70 % of its length at constant volume (far past
/// its buckling load: the bending modes have negative stiffness). The flag must say "positive
/// definite" exactly when the smallest eigenvalue is positive; the run reports the flag at its
/// answer, and a summary whose flag is false carries the warning.
#[test]
fn the_stability_flag_agrees_with_the_smallest_eigenvalue_of_the_tangent() {
    let (path, text) = case_text("column");
    let text = text.replace("formulation = \"hex8_ui\"", "formulation = \"hex8_full\"");
    let case = tled::case::load_str(&text, &path, Some("newton")).unwrap();
    let model = &case.model;
    let r = newton::run(model, &case.newton, None).unwrap();
    assert!(r.converged());
    assert_eq!(r.tangent_positive_definite, newton::tangent_positive_definite(model, &r.u));
    let lateral = 1.0 / 0.7f64.sqrt() - 1.0;
    let compressed: Vec<[f64; 3]> =
        model.nodes.iter().map(|x| [lateral * (x[0] - 0.05), lateral * (x[1] - 0.05), -0.3 * x[2]]).collect();
    let mut signs = Vec::new();
    for (what, u) in [("Newton's tension answer", &r.u), ("homogeneous compression to 70 %", &compressed)] {
        let (lo, hi) = tangent_eigenvalue_range(model, u);
        let flag = newton::tangent_positive_definite(model, u);
        eprintln!("{what}: smallest / largest tangent eigenvalue {lo:e} / {hi:e}; flag {flag}");
        assert!(lo.abs() > 1e-6 * hi, "{what}: the smallest eigenvalue {lo:e} is too close to 0 to decide");
        assert_eq!(flag, lo > 0.0, "{what}: flag against λ_min = {lo:e}");
        signs.push(lo > 0.0);
    }
    assert_eq!(signs, [true, false], "one stable and one unstable state");
    for flag in [true, false] {
        let mut rr = r.clone();
        rr.tangent_positive_definite = flag;
        let summary = tled::run::newton_summary_json(&case, &rr, 0.0);
        let warned = summary["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w.as_str().unwrap().contains("not positive definite"));
        assert_eq!(warned, !flag);
        assert_eq!(summary["tangent_positive_definite"].as_bool(), Some(flag));
    }
}

/// What Newton cannot do is refused when the case is loaded, naming the field.
#[test]
fn newton_refuses_dr_fields_and_nodal_averaging_by_name() {
    let (path, text) = case_text("column");
    let err = tled::case::load_str_with(
        &text,
        &path,
        Some("newton"),
        &[tled::case::Override::parse("solver.load_iterations=100").unwrap()],
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("solver.load_iterations") && err.contains("not a Newton field"), "{err}");
    let err =
        tled::case::load_str_with(&text, &path, None, &[tled::case::Override::parse("solver.increments=4").unwrap()])
            .unwrap_err()
            .to_string();
    assert!(err.contains("solver.increments is a Newton field"), "{err}");
    let text = r#"
name = "anp_box"
[mesh]
type = "box"
origin = [0.0, 0.0, 0.0]
size = [0.1, 0.1, 0.1]
cells = [2, 2, 2]
tetrahedra = true
[materials.tissue]
model = "neo_hookean"
youngs_modulus = 3000.0
poisson_ratio = 0.49
density = 1000.0
[[element_sets]]
name = "box"
material = "tissue"
formulation = "tet4_anp"
[node_sets.bottom]
plane = { axis = "z", value = 0.0 }
[node_sets.top]
plane = { axis = "z", value = 0.1 }
[boundary.fix]
type = "fixed"
set = "bottom"
[boundary.pull]
type = "displacement"
set = "top"
value = [0.0, 0.0, 0.01]
[solver]
type = "newton"
"#;
    let err = tled::case::load_str(text, std::path::Path::new("anp_box.toml"), None).unwrap_err().to_string();
    assert!(err.contains("averages its volumetric response"), "{err}");
}
