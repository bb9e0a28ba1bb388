//! Stability features: mass scaling, and the diagnoses that keep stiff and
//! extreme runs from finishing "ok" with a wrong answer.

use crate::common::*;

use std::path::PathBuf;
use tled::case::load_str;
use tled::integrator::tled::{run, TledParams};

const CASE: &str = r#"
[mesh]
type = "box"
size = [0.1, 0.1, 0.1]
cells = [2, 2, 2]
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
[boundary.pull]
type = "displacement"
set = "top"
value = [0.0, 0.0, 0.01]
duration = 1.0
[solver]
type = "tled"
end_time = 3.0
damping = 20.0
"#;

fn file() -> PathBuf {
    PathBuf::from("/virtual/stability.toml")
}

#[test]
fn mass_scaling_multiplies_dt_cr_and_reports_the_added_mass() {
    let base = load_str(CASE, &file(), None).unwrap();
    let scaled =
        load_str(&CASE.replace("damping = 20.0", "damping = 20.0\nmass_scaling = 3.0"), &file(), None).unwrap();
    assert_eq!(scaled.tled.mass_scaling, 3.0);
    let r0 = run(&base.model, &base.tled, None).unwrap();
    let r3 = run(&scaled.model, &scaled.tled, None).unwrap();
    assert!((r3.dt_cr / r0.dt_cr - 3.0).abs() < 1e-12, "{} vs {}", r3.dt_cr, r0.dt_cr);
    assert!((r3.dt / r0.dt - 3.0).abs() < 0.01 * 3.0);
    assert!(r3.steps * 3 <= r0.steps + 3);
    let mass: f64 = base.model.mass.iter().sum();
    assert!((mass - 1.0).abs() < 1e-12, "0.001 m³ of 1000 kg/m³");
    assert!((r3.added_mass - 8.0 * mass).abs() < 1e-12);
    assert_eq!(r0.added_mass, 0.0);
    // a slow ramp: the static answer is unchanged by the fictitious mass
    let f0 = r0.reactions[1][2];
    let f3 = r3.reactions[1][2];
    assert!((f3 - f0).abs() < 1e-3 * f0.abs(), "{f3} vs {f0}");
}

#[test]
fn mass_scaling_is_selective_adding_mass_only_where_the_step_is_short() {
    // two materials, the upper half 100× stiffer: its elements limit Δt by a factor 10
    let text = CASE
        .replace(
            "[[element_sets]]\nname = \"body\"\nmaterial = \"soft\"\nformulation = \"hex8_ui\"",
            "[materials.hard]\nmodel = \"neo_hookean\"\nyoungs_modulus = 300000.0\npoisson_ratio = 0.49\ndensity = 1000.0\n\
             [[element_sets]]\nname = \"lower\"\nmaterial = \"soft\"\nformulation = \"hex8_ui\"\n\
             cells = { box = { min = [-1.0, -1.0, -1.0], max = [1.0, 1.0, 0.05] } }\n\
             [[element_sets]]\nname = \"upper\"\nmaterial = \"hard\"\nformulation = \"hex8_ui\"\n\
             cells = { box = { min = [-1.0, -1.0, 0.05], max = [1.0, 1.0, 1.0] } }",
        )
        .replace("damping = 20.0", "damping = 20.0\nmass_scaling = 4.0");
    let c = load_str(&text, &file(), None).unwrap();
    let (dt0, _) = c.model.critical_dt();
    let (mass, dt) = tled::integrator::tled::scaled_mass(&c.model, 4.0);
    assert!((dt / dt0 - 4.0).abs() < 1e-9, "{dt} vs 4 × {dt0}");
    // the hard half (0.5 kg) × 16, the soft half (0.5 kg, Δt_e 10× the hard one's) unchanged
    let total: f64 = mass.iter().sum();
    assert!((total - (0.5 * 16.0 + 0.5)).abs() < 1e-9, "{total}");
    let bottom_corner = c.model.nodes.iter().position(|x| x.iter().all(|&v| v == 0.0)).unwrap();
    assert_eq!(mass[bottom_corner], c.model.mass[bottom_corner]);
    let r = run(&c.model, &c.tled, None).unwrap();
    assert!((r.added_mass - 7.5).abs() < 1e-9);
}

#[test]
fn mass_scaling_out_of_range_or_on_dr_is_rejected_naming_the_field() {
    for bad in ["0.5", "0.0", "2000.0", "nan"] {
        let text = CASE.replace("damping = 20.0", &format!("damping = 20.0\nmass_scaling = {bad}"));
        let Err(e) = load_str(&text, &file(), None) else { panic!("mass_scaling = {bad} accepted") };
        let e = e.to_string();
        assert!(e.contains("solver.mass_scaling") && e.contains("/virtual/stability.toml"), "{e}");
    }
    let dr = CASE.replace("type = \"tled\"\nend_time = 3.0\ndamping = 20.0", "type = \"dr\"\nmass_scaling = 2.0");
    let Err(e) = load_str(&dr, &file(), None) else { panic!("mass_scaling accepted on DR") };
    let e = e.to_string();
    assert!(e.contains("solver.mass_scaling is a TLED field"), "{e}");
}

#[test]
fn mass_scaling_default_is_off() {
    assert_eq!(TledParams::default().mass_scaling, 1.0);
    let _ = brain(0.49);
}

fn repo_case(rel: &str) -> PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().join(rel)
}

/// The column without hourglass control finishes "ok" with an 11.7 % error against Q1/P0
/// (reports/column.md); it must carry a warning that names the cause, and the controlled column
/// must not.
#[test]
fn uncontrolled_hourglass_modes_give_a_warning_in_the_summary() {
    let path = repo_case("cases/column/case.toml");
    let nohg = tled::case::load(&path, Some("tled_nohg")).unwrap();
    let dir = std::env::temp_dir().join(format!("tled-stability-{}", std::process::id()));
    let (r, summary) = tled::run::run_case(&nohg, &dir, None).unwrap();
    let w: Vec<&str> = summary["warnings"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert_eq!(w.len(), 1, "{w:?}");
    assert!(w[0].contains("hourglass control off") && w[0].contains("'column'"), "{w:?}");
    assert_eq!(tled::integrator::result_warnings(&nohg.model, &r.u).len(), 1);
    let hg = tled::case::load(&path, Some("tled")).unwrap();
    let r = run(&hg.model, &hg.tled, None).unwrap();
    assert!(tled::integrator::result_warnings(&hg.model, &r.u).is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Without hourglass control a compressed block collapses into its zero-energy modes (DR converges
/// to a reaction of 0.04 N against the closed form's 35 N); in tension the homogeneous state is
/// stable and has no hourglass content. The first must warn, the second must not.
#[test]
fn hourglass_collapse_without_control_warns_and_a_homogeneous_state_does_not() {
    let path = repo_case("cases/extreme/case.toml");
    let text = std::fs::read_to_string(&path).unwrap()
        + "\n[scenes.k0]\nreplace = [\"solver\"]\nsolver = { type = \"dr\", tolerance = 1e-7, hourglass_kappa = 0.0 }\n\
           [scenes.k0_tension]\nreplace = [\"solver\"]\nboundary.press_top.value = [0.0, 0.0, 0.05]\n\
           solver = { type = \"dr\", tolerance = 1e-7, hourglass_kappa = 0.0 }\n";
    let c = load_str(&text, &path, Some("k0")).unwrap();
    let r = tled::integrator::dr::run(&c.model, &c.dr, None).unwrap();
    assert!(r.converged());
    let top = c.model.loaded_sets.iter().position(|s| s.name == "top").unwrap();
    assert!(r.reactions[top][2].abs() < 10.0, "collapsed: {:?}", r.reactions[top]);
    let w = tled::integrator::result_warnings(&c.model, &r.u);
    assert!(w.len() == 1 && w[0].contains("hourglass control off"), "{w:?}");

    let c = load_str(&text, &path, Some("k0_tension")).unwrap();
    let r = tled::integrator::dr::run(&c.model, &c.dr, None).unwrap();
    assert!(r.converged());
    assert!(tled::integrator::result_warnings(&c.model, &r.u).is_empty());
    let strain = c.model.energies(&r.u).strain;
    let b = &c.model.blocks[0];
    assert_eq!(b.hourglass_kappa(), Some(0.0));
    let e = b.hourglass_energy_at(&r.u, 0.075);
    assert!(e < 1e-6 * strain, "{e} vs {strain}");
}

/// 80 % compression is past the surface instability of the homogeneous state: DR converges
/// onto a mesh-scale (hourglass-dominated) branch, 84 % off the closed-form stress
/// (reports/stability.md). It must not pass silently.
#[test]
fn hourglass_dominated_converged_state_gives_a_warning() {
    let path = repo_case("cases/extreme/case.toml");
    let c = tled::case::load(&path, Some("dr_80")).unwrap();
    let r = tled::integrator::dr::run(&c.model, &c.dr, None).unwrap();
    assert!(r.converged());
    let w = tled::integrator::result_warnings(&c.model, &r.u);
    assert!(w.len() == 1 && w[0].contains("hourglass control holds"), "{w:?}");
    // and 70 % (homogeneous, matches the closed form) has none
    let c = tled::case::load(&path, Some("dr_70")).unwrap();
    let r = tled::integrator::dr::run(&c.model, &c.dr, None).unwrap();
    assert!(tled::integrator::result_warnings(&c.model, &r.u).is_empty());
}

/// The bi-material column at 1:100 converges 5.4 % off Q1/P0 on the same mesh (reports/stability.md)
/// while the model's hourglass share is 5 %, below the 10 % limit: the stiff upper block holds
/// little strain energy of its own, and half of it (49 %) is hourglass energy. The per-block check
/// must name that block; the same column with one material in both blocks (2.6 % each) and the
/// 1:100 column at κ_HG = 0.005 (0.46 % off; 10.2 % in the upper block) must not warn.
#[test]
fn a_block_dominated_by_hourglass_energy_is_named_even_when_the_model_share_is_low() {
    let path = repo_case("cases/stiff/case.toml");
    let text = std::fs::read_to_string(&path).unwrap()
        + "\n[scenes.k005]\nreplace = [\"solver\"]\nmaterials.hard.youngs_modulus = 300000.0\n\
           solver = { type = \"dr\", tolerance = 1e-5, hourglass_kappa = 0.005 }\n";
    for (scene, named) in [("dr_contrast_100", Some("upper")), ("dr_nu_0p49", None), ("k005", None)] {
        let c = load_str(&text, &path, Some(scene)).unwrap();
        let r = tled::integrator::dr::run(&c.model, &c.dr, None).unwrap();
        assert!(r.converged(), "{scene}");
        let total = c.model.energies(&r.u);
        assert!(total.hourglass < tled::integrator::HOURGLASS_SHARE_WARN * total.strain, "{scene}: {total:?}");
        let w = tled::integrator::result_warnings(&c.model, &r.u);
        match named {
            Some(b) => {
                assert!(w.len() == 1 && w[0].contains(&format!("block '{b}'")), "{scene}: {w:?}");
                let parts = c.model.block_energies(&r.u);
                let sum: f64 = parts.iter().map(|e| e.strain).sum();
                assert!(
                    (sum - total.strain).abs() <= 1e-12 * total.strain,
                    "{scene}: blocks {sum} vs model {}",
                    total.strain
                );
            }
            None => assert!(w.is_empty(), "{scene}: {w:?}"),
        }
    }
}

/// 70 % compression at the default Δt: the elements flatten, their stable step falls below the Δt
/// chosen in the reference configuration and the run blows up. The diagnosis must name that (it
/// used to say "excessive local deformation … refine the mesh", which makes it worse), and the
/// deformed-mesh bound must be below the reference one.
#[test]
fn blow_up_from_the_deformed_mesh_stable_step_is_named() {
    let path = repo_case("cases/extreme/case.toml");
    let c = tled::case::load(&path, Some("compress_70")).unwrap();
    let Err(e) = run(&c.model, &c.tled, None) else { panic!("70 % compression at dt_safety 0.9 ran through") };
    let msg = e.to_string();
    assert!(msg.contains("stable limit of the deformed mesh") && msg.contains("lower solver.dt_safety"), "{msg}");
    // the bound itself: a homogeneous 50 % compression of the block halves the height
    let (dt0, _) = c.model.critical_dt();
    let u: Vec<[f64; 3]> = c.model.nodes.iter().map(|x| [0.4 * x[0], 0.4 * x[1], -0.5 * x[2]]).collect();
    let (dt_def, _) = tled::integrator::tled::current_critical_dt(&c.model, &u, 1.0);
    assert!(dt_def < 0.8 * dt0, "{dt_def} vs {dt0}");
    let (dt_same, _) = tled::integrator::tled::current_critical_dt(&c.model, &vec![[0.0; 3]; u.len()], 1.0);
    assert!(dt_same < 1.05 * dt0 && dt_same > 0.5 * dt0, "{dt_same} vs {dt0}");
}
