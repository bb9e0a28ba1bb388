//! Case files: the shipped cases load, and every malformed input is rejected with a message that
//! names the file, the field (or line) and the value.

use std::path::{Path, PathBuf};

use tled::case::{load, load_str};

const BASE: &str = r#"
name = "t"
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
"#;

fn file() -> PathBuf {
    PathBuf::from("/virtual/case.toml")
}

fn err_of(text: &str) -> String {
    match load_str(text, &file(), None) {
        Ok(_) => panic!("expected an error for:\n{text}"),
        Err(e) => {
            let s = e.to_string();
            assert!(s.contains("/virtual/case.toml"), "message does not name the file: {s}");
            s
        }
    }
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

#[test]
fn column_case_and_its_scenes_load() {
    let path = repo().join("cases/column/case.toml");
    let c = load(&path, None).unwrap();
    assert_eq!((c.model.num_nodes(), c.model.num_elements()), (496, 270));
    assert_eq!(c.node_sets["top"].len(), 16);
    assert_eq!(c.node_sets["side_line"].len(), 31);
    let scenes = tled::case::scene_names(&path).unwrap();
    assert_eq!(
        scenes,
        [
            "compression",
            "compression_nohg",
            "compression_sym",
            "newton",
            "tension",
            "tension_nohg",
            "tension_ps",
            "tled",
            "tled_nohg"
        ]
    );
    let sym = load(&path, Some("compression_sym")).unwrap();
    let m = sym.model.mirror.as_deref().expect("compression_sym holds the mirror symmetry");
    assert_eq!((m.axis, m.pairs.len()), (1, 248));
    assert!((m.plane - 0.05).abs() < 1e-12, "{}", m.plane);
    let comp = load(&path, Some("compression_nohg")).unwrap();
    assert_eq!(comp.hourglass_kappa, 0.0);
    let k = comp.model.constraints.value.iter().cloned().fold(0.0, f64::min);
    assert_eq!(k, -0.3);
    assert!(comp.description.contains("compression"));
}

#[test]
fn base_case_is_valid() {
    let c = load_str(BASE, &file(), None).unwrap();
    assert_eq!(c.model.num_elements(), 16);
    // default reactions: every set with a boundary condition
    let names: Vec<_> = c.model.loaded_sets.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["bottom", "top"]);
}

#[test]
fn misspelt_key_gets_line_and_did_you_mean() {
    let e = err_of(&BASE.replace("youngs_modulus = 3000.0", "youngs_modulos = 3000.0"));
    assert!(e.contains("youngs_modulos") && e.contains("did you mean `youngs_modulus`"), "{e}");
    assert!(e.contains("line 9"), "{e}");
}

#[test]
fn out_of_range_material_values_name_field_and_value() {
    let e = err_of(&BASE.replace("poisson_ratio = 0.45", "poisson_ratio = 0.5"));
    assert!(e.contains("materials.soft.poisson_ratio") && e.contains("0.5"), "{e}");
    let e = err_of(&BASE.replace("youngs_modulus = 3000.0", "youngs_modulus = -1.0"));
    assert!(e.contains("materials.soft.youngs_modulus") && e.contains("-1"), "{e}");
    let e = err_of(&BASE.replace("density = 1000.0", "density = 0.0"));
    assert!(e.contains("materials.soft.density = 0"), "{e}");
}

#[test]
fn all_errors_are_reported_at_once() {
    let text = BASE
        .replace("poisson_ratio = 0.45", "poisson_ratio = 0.7")
        .replace("end_time = 1.0", "end_time = -2.0")
        .replace("value = 0.2 }", "value = 5.0 }");
    let e = load_str(&text, &file(), None).unwrap_err();
    assert!(e.diagnostics.len() >= 3, "{e}");
    assert!(
        e.mentions("poisson_ratio = 0.7") && e.mentions("solver.end_time = -2") && e.mentions("selects no node"),
        "{e}"
    );
}

#[test]
fn wrong_type_names_the_field() {
    let e = err_of(&BASE.replace("end_time = 1.0", "end_time = \"long\""));
    assert!(e.contains("solver.end_time") || e.contains("end_time"), "{e}");
    assert!(e.contains("line"), "{e}");
}

#[test]
fn unknown_references_get_hints() {
    let e = err_of(&BASE.replace("set = \"bottom\"", "set = \"botom\""));
    assert!(e.contains("boundary.fix.set") && e.contains("did you mean `bottom`"), "{e}");
    let e = err_of(&BASE.replace("material = \"soft\"", "material = \"sotf\""));
    assert!(e.contains("element_sets[0].material") && e.contains("did you mean `soft`"), "{e}");
    let e = err_of(&BASE.replace("formulation = \"hex8_ui\"", "formulation = \"hex8_iu\""));
    assert!(e.contains("formulation") && e.contains("did you mean `hex8_ui`"), "{e}");
}

#[test]
fn dof_with_two_conditions_is_rejected() {
    let text = BASE
        .replace("value = 0.2 }", "value = 0.2 }\n[node_sets.all]\nbox = { min = [-1, -1, -1], max = [1, 1, 1] }")
        + "\n[boundary.extra]\ntype = \"fixed\"\nset = \"all\"\ndofs = [\"x\"]\n";
    let e = err_of(&text);
    assert!(e.contains("constrained by both"), "{e}");
}

#[test]
fn no_boundary_condition_is_rigid_body_motion() {
    let start = BASE.find("[boundary.fix]").unwrap();
    let end = BASE.find("[solver]").unwrap();
    let text = format!("{}{}", &BASE[..start], &BASE[end..]);
    let e = err_of(&text);
    assert!(e.contains("no boundary condition") && e.contains("rigid body"), "{e}");
}

#[test]
fn solver_values_are_checked() {
    let e = err_of(&BASE.replace("end_time = 1.0", "end_time = 1.0\ndt_safety = 1.5"));
    assert!(e.contains("solver.dt_safety = 1.5"), "{e}");
    let e = err_of(&BASE.replace("end_time = 1.0", "end_time = 1.0\nhourglass_kappa = -0.1"));
    assert!(e.contains("solver.hourglass_kappa = -0.1"), "{e}");
    let e = err_of(&BASE.replace("end_time = 1.0", "end_time = 1.0\ndt = 1e-4\ndt_safety = 0.5"));
    assert!(e.contains("not both"), "{e}");
    let e = err_of(&BASE.replace("duration = 1.0", "duration = 0.0"));
    assert!(e.contains("boundary.pull.duration") && e.contains("0"), "{e}");
    // a time step above the stable limit is refused when the case is loaded (tled check)
    let e = err_of(&BASE.replace("end_time = 1.0", "end_time = 1.0\ndt = 0.5"));
    assert!(e.contains("above the stable limit") && e.contains("solver.dt"), "{e}");
}

#[test]
fn unknown_scene_is_named() {
    let text = BASE.to_string() + "\n[scenes.soft_one]\nsolver.damping = -1.0\n";
    let e = load_str(&text, &file(), Some("soft_on")).unwrap_err().to_string();
    assert!(e.contains("no scene named 'soft_on'") && e.contains("did you mean `soft_one`"), "{e}");
    let e = load_str(&text, &file(), Some("soft_one")).unwrap_err().to_string();
    assert!(e.contains("scene 'soft_one'") && e.contains("solver.damping = -1"), "{e}");
}

#[test]
fn mesh_file_problems_are_reported() {
    let e =
        err_of(&BASE.replace(
            "type = \"box\"\nsize = [0.1, 0.1, 0.2]\ncells = [2, 2, 4]",
            "type = \"file\"\npath = \"mesh.obj\"",
        ));
    assert!(e.contains("mesh.path") && e.contains(".obj"), "{e}");
    let e = err_of(&BASE.replace(
        "type = \"box\"\nsize = [0.1, 0.1, 0.2]\ncells = [2, 2, 4]",
        "type = \"file\"\npath = \"missing.msh\"",
    ));
    assert!(e.contains("missing.msh"), "{e}");
}

#[test]
fn inverted_reference_element_is_named_with_the_reordering_fix() {
    // A VTU with one hex whose node order is mirrored (bottom face clockwise).
    let dir = std::env::temp_dir().join(format!("tled-inverted-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut mesh = tled::mesh::generate::box_hex8([0.0; 3], [0.1, 0.1, 0.1], [2, 1, 1]);
    let c = &mut mesh.blocks[0].conn;
    c.swap(8 + 1, 8 + 3);
    c.swap(8 + 5, 8 + 7);
    tled::mesh::vtu::write_vtu(&dir.join("m.vtu"), &mesh, &[], &[]).unwrap();
    let case = dir.join("case.toml");
    let text = BASE
        .replace("type = \"box\"\nsize = [0.1, 0.1, 0.2]\ncells = [2, 2, 4]", "type = \"file\"\npath = \"m.vtu\"")
        .replace("value = 0.2 }", "value = 0.1 }");
    let e = load_str(&text, &case, None).unwrap_err().to_string();
    assert!(e.contains("element 1") && e.contains("inverted") && e.contains("swap nodes 1↔3 and 5↔7"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

/// A mesh with a duplicated cell or a degenerate (flat) cell is refused, naming the mesh file and
/// the cell. (Cells naming a missing node are refused by the readers: unit tests in mesh/.)
#[test]
fn duplicate_and_degenerate_cells_are_named() {
    let dir = std::env::temp_dir().join(format!("tled-badcells-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let case = dir.join("case.toml");
    let text = BASE
        .replace("type = \"box\"\nsize = [0.1, 0.1, 0.2]\ncells = [2, 2, 4]", "type = \"file\"\npath = \"m.vtu\"")
        .replace("value = 0.2 }", "value = 0.1 }");
    let base = tled::mesh::generate::box_hex8([0.0; 3], [0.1, 0.1, 0.1], [2, 1, 1]);

    // Duplicate: cell 1 repeated as cell 2.
    let mut mesh = base.clone();
    let cell1: Vec<_> = mesh.blocks[0].conn[8..16].to_vec();
    mesh.blocks[0].conn.extend_from_slice(&cell1);
    let tag = mesh.blocks[0].tags[1];
    mesh.blocks[0].tags.push(tag);
    tled::mesh::vtu::write_vtu(&dir.join("m.vtu"), &mesh, &[], &[]).unwrap();
    let e = load_str(&text, &case, None).unwrap_err().to_string();
    assert!(e.contains("m.vtu") && e.contains("cell 2 (0-based) duplicates another cell"), "{e}");

    // Degenerate: the top face of cell 0 collapsed onto its bottom face (zero volume).
    let mut mesh = base;
    let top: Vec<usize> = mesh.blocks[0].conn[4..8].to_vec();
    for (k, &n) in top.iter().enumerate() {
        let below = mesh.blocks[0].conn[k];
        mesh.nodes[n][2] = mesh.nodes[below][2];
    }
    tled::mesh::vtu::write_vtu(&dir.join("m.vtu"), &mesh, &[], &[]).unwrap();
    let e = load_str(&text, &case, None).unwrap_err().to_string();
    assert!(e.contains("element 0") && e.contains("inverted or degenerate"), "{e}");

    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn shipped_cases_all_validate() {
    for entry in std::fs::read_dir(repo().join("cases")).unwrap() {
        let p = entry.unwrap().path().join("case.toml");
        if !p.exists() {
            continue;
        }
        let scenes = tled::case::scene_names(&p).unwrap_or_else(|e| panic!("{e}"));
        load(&p, None).unwrap_or_else(|e| panic!("{e}"));
        for s in scenes {
            load(&p, Some(&s)).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        }
    }
}
