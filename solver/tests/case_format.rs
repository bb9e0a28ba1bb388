//! The case format as a new user meets it: structured overrides (`--set`, `set=`), single-node
//! selectors, displacement components outside `dofs`, DR loads in iterations, curve names as
//! written, `constant` with a `duration`, open rigid-body modes, scene typos, and the documented
//! and versioned `summary.json`.

use std::path::{Path, PathBuf};
use std::process::Command;

use tled::case::{load_str, load_str_with, Override};

/// A uniaxial block: bottom fixed, top pulled along z.
const BLOCK: &str = r#"
name = "block"
[mesh]
type = "box"
size = [0.1, 0.1, 0.2]
cells = [2, 2, 4]
[materials.soft]
model = "neo_hookean"
youngs_modulus = 3000.0
poisson_ratio = 0.45
density = 1000.0
[[element_sets]]
name = "body"
material = "soft"
formulation = "hex8_ui"
[node_sets.bottom]
plane = { axis = "z", value = 0.0 }
[node_sets.top]
plane = { axis = "z", value = 0.2 }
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
[scenes.stiff]
description = "twice as stiff"
materials.soft.youngs_modulus = 6000.0
"#;

fn file() -> PathBuf {
    PathBuf::from("/virtual/case.toml")
}

fn set(s: &str) -> Override {
    Override::parse(s).unwrap()
}

fn err_with(text: &str, scene: Option<&str>, overrides: &[Override]) -> String {
    match load_str_with(text, &file(), scene, overrides) {
        Ok(_) => panic!("expected an error for {overrides:?} on:\n{text}"),
        Err(e) => {
            let s = e.to_string();
            assert!(s.contains("/virtual/case.toml"), "message does not name the file: {s}");
            s
        }
    }
}

fn err_of(text: &str) -> String {
    err_with(text, None, &[])
}

fn youngs(c: &tled::case::Case) -> f64 {
    c.element_sets[0].material.elastic.youngs_modulus
}

// ---- structured overrides ----

#[test]
fn override_parses_toml_values_and_bare_strings() {
    assert_eq!(set("solver.tolerance=1e-7").value, tled::case::overrides::toml::Value::Float(1e-7));
    assert_eq!(set("mesh.cells = [2, 2, 20]").value.as_array().unwrap().len(), 3);
    assert_eq!(set("solver.type=dr").value, tled::case::overrides::toml::Value::String("dr".into()));
    assert_eq!(set("solver.allow_unstable_dt=true").value, tled::case::overrides::toml::Value::Boolean(true));
    assert!(Override::parse("solver.tolerance").is_err());
    assert!(Override::parse("solver..tolerance=1").is_err());
}

#[test]
fn override_applies_on_top_of_the_scene() {
    let base = load_str(BLOCK, &file(), None).unwrap();
    let scene = load_str(BLOCK, &file(), Some("stiff")).unwrap();
    assert_eq!((youngs(&base), youngs(&scene)), (3000.0, 6000.0));
    let over = set("materials.soft.youngs_modulus=3e5");
    let c = load_str_with(BLOCK, &file(), Some("stiff"), &[over.clone()]).unwrap();
    assert_eq!(youngs(&c), 3e5);
    let c = load_str_with(BLOCK, &file(), None, &[over, set("mesh.cells=[1, 1, 2]")]).unwrap();
    assert_eq!((youngs(&c), c.model.num_elements()), (3e5, 2));
    // an array element by index
    let c = load_str_with(BLOCK, &file(), None, &[set("element_sets.0.formulation=hex8_full")]).unwrap();
    assert_eq!(c.element_sets[0].formulation.name(), "hex8_full");
}

#[test]
fn bad_override_names_the_key_and_the_value() {
    // wrong type
    let e = err_with(BLOCK, None, &[set("solver.end_time=abc")]);
    assert!(e.contains("solver.end_time") && e.contains("abc"), "{e}");
    // out of range: the validation of the file, naming the override
    let e = err_with(BLOCK, Some("stiff"), &[set("materials.soft.poisson_ratio=0.7")]);
    assert!(e.contains("materials.soft.poisson_ratio") && e.contains("0.7") && e.contains("override"), "{e}");
    // unknown key, with a hint
    let e = err_with(BLOCK, None, &[set("materials.soft.youngs_modulu=1")]);
    assert!(e.contains("youngs_modulu") && e.contains("override") && e.contains("did you mean"), "{e}");
    // through a value that is not a table, and an index out of range
    let e = err_with(BLOCK, None, &[set("solver.type.x=1")]);
    assert!(e.contains("solver.type.x=1") && e.contains("not a table"), "{e}");
    let e = err_with(BLOCK, None, &[set("element_sets.3.name=x")]);
    assert!(e.contains("element_sets.3.name") && e.contains("list of 1"), "{e}");
}

// ---- node selectors ----

#[test]
fn one_node_by_coordinates_with_a_tolerance() {
    let t = BLOCK.replace(
        "[node_sets.top]",
        "[node_sets.corner]\nnearest = [0.1, 0.1, 0.2]\n[node_sets.near]\nnearest = [0.051, 0.049, 0.1]\ntolerance = 0.002\n[node_sets.top]",
    );
    let c = load_str(&t, &file(), None).unwrap();
    let corner = &c.node_sets["corner"];
    assert_eq!(corner.len(), 1);
    assert_eq!(c.mesh.nodes[corner[0]], [0.1, 0.1, 0.2]);
    assert_eq!(c.mesh.nodes[c.node_sets["near"][0]], [0.05, 0.05, 0.1]);
    // beyond the tolerance: an error naming the distance and the closest node
    let t = BLOCK.replace("[node_sets.top]", "[node_sets.off]\nnearest = [0.06, 0.05, 0.1]\n[node_sets.top]");
    let e = err_of(&t);
    assert!(e.contains("node_sets.off.nearest") && e.contains("beyond the tolerance"), "{e}");
    let t = BLOCK.replace("[node_sets.top]", "[node_sets.mix]\nnearest = [0.0, 0.0, 0.0]\nids = [0]\n[node_sets.top]");
    assert!(err_of(&t).contains("not combined"));
}

#[test]
fn nodes_by_id_list() {
    let t = BLOCK.replace("[node_sets.top]", "[node_sets.two]\nids = [0, 44]\n[node_sets.top]");
    let c = load_str(&t, &file(), None).unwrap();
    assert_eq!(c.node_sets["two"], [0, 44]);
    assert_eq!(c.mesh.nodes[44], [0.1, 0.1, 0.2]);
    let t = BLOCK.replace("[node_sets.top]", "[node_sets.two]\nids = [0, 45]\n[node_sets.top]");
    let e = err_of(&t);
    assert!(e.contains("node_sets.two.ids") && e.contains("[45]") && e.contains("0 .. 44"), "{e}");
}

// ---- boundary conditions ----

#[test]
fn value_component_outside_dofs_is_an_error() {
    let t = BLOCK.replace("value = [0.0, 0.0, 0.01]", "value = [0.02, 0.0, 0.01]\ndofs = [\"z\"]");
    let e = err_of(&t);
    assert!(e.contains("boundary.pull.value") && e.contains("non-zero x component"), "{e}");
    // a zero component outside dofs is fine
    let t = BLOCK.replace("value = [0.0, 0.0, 0.01]", "value = [0.0, 0.0, 0.01]\ndofs = [\"z\"]");
    load_str(&t, &file(), None).unwrap();
}

#[test]
fn curves_are_named_as_written_and_dr_loads_need_no_duration() {
    let no_duration = BLOCK.replace("duration = 1.0\n", "");
    let e = err_of(&no_duration);
    assert!(e.contains("curve = \"smooth345\" needs a duration") && !e.contains("Smooth345"), "{e}");
    assert!(e.contains("load_iterations"), "the message says how DR takes the load: {e}");
    // under DR the load is given in iterations: no duration needed, the ramp spans load_iterations
    let dr = no_duration.replace("type = \"tled\"\nend_time = 1.0", "type = \"dr\"\nload_iterations = 50");
    let c = load_str(&dr, &file(), None).unwrap();
    assert_eq!(c.dr.load_iterations, 50);
    assert!(c.model.constraints.curve.iter().any(|c| c.duration() > 0.0), "the pull is ramped");
    let r = tled::integrator::dr::run(&c.model, &c.dr, None).unwrap();
    assert!(r.converged() && r.load_iterations == 50, "{} load iterations", r.load_iterations);
}

#[test]
fn constant_curve_with_a_duration_is_an_error() {
    let t = BLOCK.replace("duration = 1.0\n", "curve = \"constant\"\nduration = 1.0\n");
    let e = err_of(&t);
    assert!(e.contains("boundary.pull.duration") && e.contains("constant"), "{e}");
    // under DR a constant non-zero displacement is warned about (the whole load at once)
    let dr = BLOCK
        .replace("duration = 1.0\n", "curve = \"constant\"\n")
        .replace("type = \"tled\"\nend_time = 1.0", "type = \"dr\"");
    let c = load_str(&dr, &file(), None).unwrap();
    assert!(
        c.warnings.iter().any(|w| w.contains("boundary.pull") && w.contains("first iteration")),
        "{:?}",
        c.warnings
    );
}

#[test]
fn open_rigid_body_modes_are_warned() {
    let c = load_str(BLOCK, &file(), None).unwrap();
    assert!(c.warnings.is_empty(), "{:?}", c.warnings);
    // bottom held along z only, top pulled along z only: x, y and the rotation about z are free
    let t = BLOCK
        .replace("type = \"fixed\"\nset = \"bottom\"", "type = \"fixed\"\nset = \"bottom\"\ndofs = [\"z\"]")
        .replace("value = [0.0, 0.0, 0.01]", "value = [0.0, 0.0, 0.01]\ndofs = [\"z\"]");
    let c = load_str(&t, &file(), None).unwrap();
    assert_eq!(c.warnings.len(), 1, "{:?}", c.warnings);
    let w = &c.warnings[0];
    assert!(w.contains("3 rigid-body modes"), "{w}");
    for m in ["translation along x", "translation along y", "rotation about z"] {
        assert!(w.contains(m), "{w}");
    }
    // the open modes of a closed-form case: one node fixed in all DOFs leaves the 3 rotations
    let nodes = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let open = tled::case::open_rigid_modes(&nodes, (0..3).map(|d| (0, d)));
    assert_eq!(open.len(), 3, "{open:?}");
    assert!(open.iter().all(|m| m.contains("rotation")), "{open:?}");
    let all: Vec<(usize, usize)> = (0..4).flat_map(|n| (0..3).map(move |d| (n, d))).collect();
    assert!(tled::case::open_rigid_modes(&nodes, all).is_empty());
}

// ---- scenes ----

#[test]
fn a_typo_in_any_scene_is_an_error_for_every_load() {
    let t = format!("{BLOCK}\n[scenes.other]\ndescription_typo = \"x\"\n");
    for scene in [None, Some("stiff")] {
        let e = err_with(&t, scene, &[]);
        assert!(e.contains("scene 'other'") && e.contains("description_typo"), "{e}");
    }
    assert!(tled::case::load_str(BLOCK, &file(), None).is_ok());
}

#[test]
fn a_bad_value_set_by_a_scene_names_the_scene() {
    let t = format!("{BLOCK}\n[scenes.loose]\nsolver.tolerance = -1.0\n");
    let e = err_with(&t, Some("loose"), &[]);
    assert!(e.contains("scene 'loose'") && e.contains("solver.tolerance"), "{e}");
    // the base case (no scene) is fine and names no scene
    assert!(tled::case::load_str(&t, &file(), None).is_ok());
}

#[test]
fn an_echoed_megabyte_key_is_shortened() {
    let key = "a".repeat(1 << 20);
    let e = err_with(BLOCK, None, &[set(&format!("{key}.b=1"))]);
    assert!(e.len() < 2000, "{} bytes: {}", e.len(), &e[..300]);
    assert!(e.contains(&format!("({} characters)", 1 << 20)), "{e}");
}

// ---- the command line ----

fn tled() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tled"))
}

fn write_case(dir: &Path, text: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join("case.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn scratch(name: &str) -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("case_format_{name}"))
}

#[test]
fn cli_set_on_run_check_and_mesh() {
    let dir = scratch("cli_set");
    let case = write_case(&dir, &BLOCK.replace("end_time = 1.0", "end_time = 0.01"));
    let out = dir.join("run");
    let st = tled()
        .args(["run", case.to_str().unwrap(), "--out", out.to_str().unwrap(), "--scene", "stiff"])
        .args(["--set", "materials.soft.youngs_modulus=12000", "--set", "solver.end_time=0.02"])
        .output()
        .unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["end_time"], 0.02);
    assert_eq!(summary["overrides"][0], "materials.soft.youngs_modulus=12000");
    let mesh = dir.join("mesh.vtu");
    let st = tled()
        .args([
            "mesh",
            case.to_str().unwrap(),
            "--out",
            mesh.to_str().unwrap(),
            "--set",
            "materials.soft.youngs_modulus=12000",
        ])
        .output()
        .unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let problem: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(mesh.with_extension("json")).unwrap()).unwrap();
    assert_eq!(problem["element_sets"][0]["material"]["E"], 12000.0);
    // a bad override: exit status 2, naming the key and the value, for check as for run
    let st = tled().args(["check", case.to_str().unwrap(), "--set", "solver.end_time=-1"]).output().unwrap();
    let err = String::from_utf8_lossy(&st.stderr);
    assert_eq!(st.status.code(), Some(2), "{err}");
    assert!(err.contains("solver.end_time") && err.contains("-1"), "{err}");
    let st =
        tled().args(["run", case.to_str().unwrap(), "--out", out.to_str().unwrap(), "--set", "oops"]).output().unwrap();
    assert_eq!(st.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&st.stderr).contains("KEY.PATH=VALUE"));
}

#[test]
fn cli_check_warns_of_open_rigid_body_modes() {
    let dir = scratch("cli_rigid");
    let t = BLOCK
        .replace("type = \"fixed\"\nset = \"bottom\"", "type = \"fixed\"\nset = \"bottom\"\ndofs = [\"z\"]")
        .replace("value = [0.0, 0.0, 0.01]", "value = [0.0, 0.0, 0.01]\ndofs = [\"z\"]");
    let case = write_case(&dir, &t);
    let st = tled().args(["check", case.to_str().unwrap()]).output().unwrap();
    let err = String::from_utf8_lossy(&st.stderr);
    assert!(st.status.success(), "{err}");
    assert!(err.contains("warning:") && err.contains("rigid-body mode"), "{err}");
}

// ---- summary.json ----

/// Every top-level key of a TLED and a DR summary is documented in docs/summary.md, whose
/// schema version is the summary's.
#[test]
fn summary_keys_are_documented_and_versioned() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let doc = std::fs::read_to_string(root.join("docs/summary.md")).expect("docs/summary.md");
    let dir = scratch("summary");
    let tled_case = write_case(&dir.join("tled"), &BLOCK.replace("end_time = 1.0", "end_time = 0.01"));
    let dr_case = write_case(
        &dir.join("dr"),
        &BLOCK.replace("type = \"tled\"\nend_time = 1.0", "type = \"dr\"\nload_iterations = 20\ntolerance = 1e-4"),
    );
    for case in [tled_case, dr_case] {
        let out = case.parent().unwrap().join("out");
        let st = tled().args(["run", case.to_str().unwrap(), "--out", out.to_str().unwrap()]).output().unwrap();
        assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
        let version = s["schema_version"].as_u64().expect("summary.json has a schema_version");
        assert!(doc.contains(&format!("schema_version = {version}")), "docs/summary.md documents version {version}");
        for key in s.as_object().unwrap().keys() {
            assert!(doc.contains(&format!("`{key}`")), "summary.json key `{key}` is not in docs/summary.md");
        }
    }
}

// ---- output.format and output.every ----

#[test]
fn output_format_and_every_are_typed_and_validated() {
    use tled::mesh::vtu::VtuFormat;
    let c = load_str(BLOCK, &file(), None).unwrap();
    assert_eq!((c.output.format, c.output.every), (VtuFormat::Binary, 0), "defaults: binary, no series");
    for (v, f) in [("ascii", VtuFormat::Ascii), ("binary", VtuFormat::Binary), ("zlib", VtuFormat::Zlib)] {
        let c = load_str_with(BLOCK, &file(), None, &[set(&format!("output.format={v}"))]).unwrap();
        assert_eq!(c.output.format, f, "{v}");
    }
    let c = load_str_with(BLOCK, &file(), None, &[set("output.every=10")]).unwrap();
    assert_eq!(c.output.every, 10);
    // An unknown format names the field and the value.
    let text = format!("{BLOCK}\n[output]\nformat = \"vtk\"\n");
    let e = err_of(&text);
    assert!(e.contains("output.format") && e.contains("vtk") && e.contains("ascii"), "{e}");
    // A negative interval is not a step count.
    let e = err_of(&format!("{BLOCK}\n[output]\nevery = -1\n"));
    assert!(e.contains("output.every") && e.contains("-1"), "{e}");
}

#[test]
fn a_time_series_is_refused_for_dr_and_capped_for_tled() {
    let dr = BLOCK.replace("type = \"tled\"\nend_time = 1.0", "type = \"dr\"");
    assert_ne!(dr, BLOCK);
    load_str(&dr, &file(), None).unwrap();
    let e = err_with(&dr, None, &[set("output.every=5")]);
    assert!(e.contains("output.every = 5") && e.contains("solver.type = \"dr\""), "{e}");
    // 1 s at Δt = 1e-5 s is 100 000 steps: every step a file is more than the cap.
    let e = err_with(BLOCK, None, &[set("solver.dt=1e-5"), set("output.every=1")]);
    assert!(e.contains("output.every = 1") && e.contains("time-series files"), "{e}");
    assert!(e.contains(&tled::case::limits::MAX_SERIES_FRAMES.to_string()), "{e}");
    let every = 100_000 / tled::case::limits::MAX_SERIES_FRAMES + 1;
    load_str_with(BLOCK, &file(), None, &[set("solver.dt=1e-5"), set(&format!("output.every={every}"))]).unwrap();
}
