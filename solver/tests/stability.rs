//! Stability features (issue 7, item 4): mass scaling, and the diagnoses that keep stiff and
//! extreme runs from finishing "ok" with a wrong answer.

mod common;
use common::*;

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
    let scaled = load_str(&CASE.replace("damping = 20.0", "damping = 20.0\nmass_scaling = 3.0"), &file(), None).unwrap();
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
        let e = load_str(&text, &file(), None).err().expect("rejected").to_string();
        assert!(e.contains("solver.mass_scaling") && e.contains("/virtual/stability.toml"), "{e}");
    }
    let dr = CASE.replace("type = \"tled\"\nend_time = 3.0\ndamping = 20.0", "type = \"dr\"\nmass_scaling = 2.0");
    let e = load_str(&dr, &file(), None).err().expect("rejected").to_string();
    assert!(e.contains("solver.mass_scaling is a TLED field"), "{e}");
}

#[test]
fn mass_scaling_default_is_off() {
    assert_eq!(TledParams::default().mass_scaling, 1.0);
    let _ = brain(0.49);
}
