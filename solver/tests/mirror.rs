//! `solver.mirror_symmetry` (model::Mirror): DR held on the mirror-symmetric displacement fields.
//! The column compressed past buckling: free DR leaves the symmetric branch for a buckled one
//! (reports/column.md), held DR stays on it, and what it converges to is an equilibrium of the
//! whole, unconstrained problem (the projection adds no force). The pairing and the projection
//! on small node sets, and the case layer's refusals, each naming the field.

use std::path::{Path, PathBuf};
use tled::case::{load_str_with, load_with, Override};
use tled::integrator::{dr, Status};
use tled::model::Mirror;

fn column_toml() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../cases/column/case.toml")
}

fn column(scene: &str, formulation: &str) -> tled::case::Case {
    let set = [Override::parse(&format!("element_sets.0.formulation={formulation}")).unwrap()];
    load_with(&column_toml(), Some(scene), &set).unwrap()
}

/// The largest internal force on a free DOF, relative to the largest on a prescribed one (the
/// reactions): the equilibrium residual of the whole problem.
fn free_residual(case: &tled::case::Case, f_int: &[[f64; 3]]) -> f64 {
    let mask = case.model.constraints.mask(case.model.num_nodes());
    let (mut free, mut held) = (0.0f64, 0.0f64);
    for (f, m) in f_int.iter().zip(&mask) {
        for d in 0..3 {
            if m[d] {
                held = held.max(f[d].abs());
            } else {
                free = free.max(f[d].abs());
            }
        }
    }
    free / held
}

#[test]
fn held_dr_keeps_the_compressed_column_on_the_symmetric_branch_at_an_equilibrium() {
    let free = column("compression", "hex8_ps");
    let mirror = Mirror::new(&free.model.nodes, 1).unwrap();
    assert_eq!((mirror.pairs.len(), mirror.on_plane.len()), (248, 0), "3 × 3 cells: 4 node planes in y");
    let rf = dr::run(&free.model, &free.dr, None).unwrap();
    let rf_asym = mirror.asymmetry(&rf.u);
    eprintln!("free DR: {:?} after {} iterations, mirror asymmetry {rf_asym:.2e} m", rf.status, rf.iterations);
    assert!(rf_asym > 1e-3, "free DR was expected to buckle out of plane: {rf_asym:e} m");

    let held = column("compression_sym", "hex8_ps");
    assert!(held.model.mirror.is_some());
    let rh = dr::run(&held.model, &held.dr, None).unwrap();
    let asym = mirror.asymmetry(&rh.u);
    let res = free_residual(&held, &rh.f_int);
    let umax = rh.u.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    eprintln!(
        "held DR: {:?} after {} iterations, asymmetry {asym:.2e} m, free-DOF residual {res:.2e} of the reactions, max |u| {umax:.3} m",
        rh.status, rh.iterations
    );
    assert_eq!(rh.status, Status::Converged);
    assert!(asym == 0.0, "the held answer is symmetric to the last bit: {asym:e} m");
    // An equilibrium of the whole problem, as tight as a free converged run's (1e-7 m ≈ 2e-7 of
    // the imposed displacement), not of the constrained one only.
    let rf_res = free_residual(&free, &rf.f_int);
    eprintln!("free DR residual {rf_res:.2e}");
    assert!(res < 1e-5 && res < 10.0 * rf_res.max(1e-7), "residual {res:e} (free run: {rf_res:e})");
}

#[test]
fn pairing_projection_and_asymmetry_on_small_node_sets() {
    // A 2 × 1 × 1 grid of points mirrored about x = 1: x = 0 ↔ 2, x = 1 on the plane.
    let nodes: Vec<[f64; 3]> =
        (0..3).flat_map(|i| (0..2).flat_map(move |j| (0..2).map(move |k| [i as f64, j as f64, k as f64]))).collect();
    let m = Mirror::new(&nodes, 0).unwrap();
    assert_eq!((m.pairs.len(), m.on_plane.len(), m.plane), (4, 4, 1.0));
    let mut u: Vec<[f64; 3]> = (0..nodes.len()).map(|i| [0.1 * i as f64, (i as f64).sin(), (i as f64).cos()]).collect();
    assert!(m.asymmetry(&u) > 0.1);
    m.project(&mut u);
    assert_eq!(m.asymmetry(&u), 0.0);
    let once = u.clone();
    m.project(&mut u);
    assert_eq!(u, once, "the projection is idempotent");
    for &[a, b] in &m.pairs {
        let (a, b) = (a as usize, b as usize);
        assert_eq!((u[a][0], u[a][1], u[a][2]), (-u[b][0], u[b][1], u[b][2]));
    }
    // A point without an image is named.
    let mut bad = nodes.clone();
    bad[0][1] = 0.3;
    assert_eq!(Mirror::new(&bad, 0).unwrap_err(), 0);
}

#[test]
fn the_case_layer_refuses_an_asymmetric_load_and_other_solvers_by_field() {
    let text = std::fs::read_to_string(column_toml()).unwrap();
    let path = column_toml();
    let err = |sets: &[&str], scene: Option<&str>| -> String {
        let o: Vec<Override> = sets.iter().map(|s| Override::parse(s).unwrap()).collect();
        load_str_with(&text, &path, scene, &o).err().expect("refused").to_string()
    };
    // The top pulled in y breaks the mirror symmetry about y = 0.05 m.
    let e = err(&["boundary.pull_top.value=[0.5, 0.01, -0.3]"], Some("compression_sym"));
    assert!(
        e.contains("solver.mirror_symmetry") && e.contains("not mirror-symmetric") && e.contains("pull_top"),
        "{e}"
    );
    // TLED and Newton do not hold a symmetry.
    let e = err(&["solver.mirror_symmetry=\"y\""], Some("tled"));
    assert!(e.contains("solver.mirror_symmetry") && e.contains("dynamic-relaxation"), "{e}");
    let e = err(&["solver.mirror_symmetry=\"y\""], Some("newton"));
    assert!(e.contains("solver.mirror_symmetry") && e.contains("Newton"), "{e}");
    // The load is symmetric about y = 0.05 m but not about the mid-plane of x.
    let e = err(&["solver.mirror_symmetry=\"x\""], Some("compression"));
    assert!(e.contains("not mirror-symmetric"), "{e}");
}
