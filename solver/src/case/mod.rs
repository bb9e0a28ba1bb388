//! Case files: parse (TOML → typed schema), validate (every problem, each naming the file, the
//! field and the value), then build the mesh and the [`Model`]. The solver never sees an
//! unchecked value.

pub mod schema;

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use schema::*;

use crate::element::{Block, Formulation, MaterialLaw, MaterialSpec as ElementMaterial};
use crate::error::{Collector, Diagnostic, Error, Result};
use crate::integrator::dr::{A0Mode, DrParams};
use crate::integrator::tled::{TimeStep, TledParams};
use crate::material::{Elastic, NeoHookean, StVenantKirchhoff};
use crate::mesh::{self, Mesh};
use crate::model::{Constraints, Curve, LoadedSet, Model};

/// A resolved element set: its cells (block index, cell index in the mesh block) and material.
#[derive(Debug, Clone)]
pub struct ElementSet {
    pub name: String,
    pub formulation: Formulation,
    pub material_name: String,
    pub material: ElementMaterial,
    pub model: MaterialModel,
    /// Connectivity of its cells.
    pub conn: Vec<usize>,
}

/// A validated, built case.
#[derive(Debug, Clone)]
pub struct Case {
    pub path: PathBuf,
    pub name: String,
    pub scene: Option<String>,
    pub description: String,
    pub mesh: Mesh,
    pub element_sets: Vec<ElementSet>,
    pub node_sets: BTreeMap<String, Vec<usize>>,
    pub spec: CaseFile,
    pub model: Model,
    pub tled: TledParams,
    /// Dynamic-relaxation parameters (defaults unless `solver.type = "dr"`).
    pub dr: DrParams,
}

/// Edit distance with adjacent transpositions counted as one edit (optimal string alignment), for
/// "did you mean" hints: `hex8_iu` is one edit from `hex8_ui`, two from `hex8_ps`.
fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().collect();
    let b: Vec<char> = b.chars().collect();
    let mut prev2: Vec<usize> = Vec::new();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, &ca) in a.iter().enumerate() {
        let mut cur = vec![i + 1];
        for (j, &cb) in b.iter().enumerate() {
            let mut d = (prev[j] + usize::from(ca != cb)).min(prev[j + 1] + 1).min(cur[j] + 1);
            if i > 0 && j > 0 && ca == b[j - 1] && a[i - 1] == cb {
                d = d.min(prev2[j - 1] + 1);
            }
            cur.push(d);
        }
        prev2 = std::mem::replace(&mut prev, cur);
    }
    prev[b.len()]
}

/// The closest candidate to `word`, if it is close enough to be a likely misspelling.
pub fn did_you_mean<'a>(word: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<String> {
    candidates
        .into_iter()
        .map(|c| (edit_distance(word, c), c))
        .filter(|(d, c)| *d <= 2.max(c.len() / 3))
        .min()
        .map(|(_, c)| format!("did you mean `{c}`?"))
}

/// Add a "did you mean" hint to serde's "unknown field `x`, expected one of `a`, `b`" (or
/// "unknown variant") messages.
fn hint_for_serde_message(msg: &str) -> Option<String> {
    let start =
        msg.find("unknown field `").map(|i| i + 15).or_else(|| msg.find("unknown variant `").map(|i| i + 17))?;
    let rest = &msg[start..];
    let word = &rest[..rest.find('`')?];
    let expected = &msg[msg.find("expected")?..];
    let candidates: Vec<&str> = expected.split('`').skip(1).step_by(2).collect();
    did_you_mean(word, candidates)
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].bytes().filter(|&b| b == b'\n').count() + 1
}

/// Deep-merge `over` into `base` (tables merge, everything else replaces).
fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

fn deserialize_case(text: &str, file: &Path, scene: Option<&str>) -> Result<CaseFile> {
    let report = |path: String, msg: String, line: Option<usize>| {
        let hint = hint_for_serde_message(&msg);
        let mut loc = if path.is_empty() || path == "." { String::new() } else { path };
        if let Some(l) = line {
            loc = if loc.is_empty() { format!("line {l}") } else { format!("line {l}, field {loc}") };
        }
        if let Some(s) = scene {
            loc = format!("scene '{s}': {loc}");
        }
        let mut d = Diagnostic::new(msg).in_file(file);
        if !loc.is_empty() {
            d = d.at(loc);
        }
        if let Some(h) = hint {
            d = d.hint(h);
        }
        Error::one(d)
    };
    let first_line = |m: &str| {
        m.lines().find(|l| !l.trim().is_empty() && !l.starts_with("TOML parse error")).unwrap_or(m).trim().to_string()
    };
    match scene {
        None => {
            let de = toml::Deserializer::parse(text).map_err(|e| {
                let line = e.span().map(|s| line_of(text, s.start));
                report(String::new(), e.message().trim().to_string(), line)
            })?;
            serde_path_to_error::deserialize(de).map_err(|e| {
                let line = e.inner().span().map(|s| line_of(text, s.start));
                report(e.path().to_string(), first_line(e.inner().message()), line)
            })
        }
        Some(name) => {
            let mut table: toml::Table = toml::from_str(text).map_err(|e| {
                let line = e.span().map(|s| line_of(text, s.start));
                report(String::new(), e.message().trim().to_string(), line)
            })?;
            let scenes = table.get("scenes").and_then(|s| s.as_table()).cloned().unwrap_or_default();
            let Some(over) = scenes.get(name).and_then(|s| s.as_table()) else {
                let names: Vec<&str> = scenes.keys().map(|s| s.as_str()).collect();
                let mut d = Diagnostic::new(format!(
                    "no scene named '{name}' (scenes: {})",
                    if names.is_empty() { "none".into() } else { names.join(", ") }
                ))
                .in_file(file)
                .at("scenes");
                if let Some(h) = did_you_mean(name, names.iter().copied()) {
                    d = d.hint(h);
                }
                return Err(d.into());
            };
            let mut over = over.clone();
            let scene_description = over.remove("description");
            // `replace = ["solver"]`: these top-level tables are replaced by the scene's, not
            // merged (e.g. a scene that switches the solver type drops the other solver's keys).
            if let Some(replace) = over.remove("replace") {
                let names: Vec<String> = match replace {
                    toml::Value::Array(a) => a.iter().filter_map(|v| v.as_str().map(str::to_string)).collect(),
                    other => {
                        return Err(Diagnostic::new(format!("replace = {other} must be a list of table names"))
                            .in_file(file)
                            .at(format!("scenes.{name}.replace"))
                            .into())
                    }
                };
                for n in names {
                    table.remove(&n);
                }
            }
            merge(&mut table, &over);
            if let Some(d) = scene_description {
                let base = table.get("description").and_then(|v| v.as_str()).unwrap_or("").to_string();
                let sd = d.as_str().unwrap_or("").to_string();
                table.insert(
                    "description".into(),
                    toml::Value::String(if base.is_empty() { sd } else { format!("{base} Scene: {sd}") }),
                );
            }
            let merged = toml::to_string(&table).map_err(|e| Error::msg(e.to_string()))?;
            let de =
                toml::Deserializer::parse(&merged).map_err(|e| report(String::new(), e.message().to_string(), None))?;
            serde_path_to_error::deserialize(de)
                .map_err(|e| report(e.path().to_string(), first_line(e.inner().message()), None))
        }
    }
}

/// Names of the scenes a case file defines.
pub fn scene_names(path: &Path) -> Result<Vec<String>> {
    let text = read_text(path)?;
    let spec = deserialize_case(&text, path, None)?;
    Ok(spec.scenes.keys().cloned().collect())
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path)
        .map_err(|e| Diagnostic::new(format!("cannot read the case file: {e}")).in_file(path).into())
}

/// Load, validate and build a case (optionally one of its scenes).
pub fn load(path: &Path, scene: Option<&str>) -> Result<Case> {
    let text = read_text(path)?;
    load_str(&text, path, scene)
}

/// As [`load`], from text (`path` names the file in messages and resolves relative mesh paths).
pub fn load_str(text: &str, path: &Path, scene: Option<&str>) -> Result<Case> {
    let spec = deserialize_case(text, path, scene)?;
    build(spec, path, scene)
}

fn in_range(c: &mut Collector, file: &Path, field: &str, v: f64, ok: bool, what: &str) {
    if !ok {
        c.push(Diagnostic::new(format!("{field} = {v} is out of range: {what}")).in_file(file).at(field.to_string()));
    }
}

fn read_mesh(spec: &MeshSpec, file: &Path, c: &mut Collector) -> Option<Mesh> {
    match spec {
        MeshSpec::Box { origin, size, cells, tetrahedra } => {
            let mut ok = true;
            for d in 0..3 {
                if !(size[d] > 0.0) || !size[d].is_finite() {
                    c.push(
                        Diagnostic::new(format!("mesh.size[{d}] = {} must be positive", size[d]))
                            .in_file(file)
                            .at("mesh.size"),
                    );
                    ok = false;
                }
                if cells[d] == 0 || cells[d] > 1000 {
                    c.push(
                        Diagnostic::new(format!("mesh.cells[{d}] = {} must be between 1 and 1000", cells[d]))
                            .in_file(file)
                            .at("mesh.cells"),
                    );
                    ok = false;
                }
                if !origin[d].is_finite() {
                    c.push(
                        Diagnostic::new(format!("mesh.origin[{d}] = {} is not finite", origin[d]))
                            .in_file(file)
                            .at("mesh.origin"),
                    );
                    ok = false;
                }
            }
            if cells.iter().product::<usize>() > 20_000_000 {
                c.push(
                    Diagnostic::new(format!("mesh.cells = {cells:?} is more than 20 million cells"))
                        .in_file(file)
                        .at("mesh.cells"),
                );
                ok = false;
            }
            ok.then(|| {
                let m = mesh::generate::box_hex8(*origin, *size, *cells);
                if *tetrahedra {
                    mesh::generate::hex_to_tet(&m)
                } else {
                    m
                }
            })
        }
        MeshSpec::Ellipsoid { semi_axes, n_core, n_shell } => {
            let mut ok = true;
            for (d, a) in semi_axes.iter().enumerate() {
                if !(*a > 0.0 && a.is_finite()) {
                    c.push(
                        Diagnostic::new(format!("mesh.semi_axes[{d}] = {a} must be positive"))
                            .in_file(file)
                            .at("mesh.semi_axes"),
                    );
                    ok = false;
                }
            }
            for (name, v, hi) in [("n_core", *n_core, 200), ("n_shell", *n_shell, 100)] {
                if v == 0 || v > hi {
                    c.push(
                        Diagnostic::new(format!("mesh.{name} = {v} must be between 1 and {hi}"))
                            .in_file(file)
                            .at(format!("mesh.{name}")),
                    );
                    ok = false;
                }
            }
            ok.then(|| mesh::generate::ellipsoid_hex8(*semi_axes, *n_core, *n_shell))
        }
        MeshSpec::File { path, scale } => {
            if !(*scale > 0.0) || !scale.is_finite() {
                c.push(
                    Diagnostic::new(format!("mesh.scale = {scale} must be positive")).in_file(file).at("mesh.scale"),
                );
                return None;
            }
            let full = file.parent().unwrap_or(Path::new(".")).join(path);
            if !full.is_file() {
                c.push(
                    Diagnostic::new(format!("mesh.path = '{path}': no such file ({})", full.display()))
                        .in_file(file)
                        .at("mesh.path"),
                );
                return None;
            }
            let ext = full.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
            let result = match ext.as_str() {
                "msh" => mesh::msh::read_msh(&full),
                "vtu" => mesh::vtu::read_vtu(&full),
                other => Err(Diagnostic::new(format!(
                    "mesh.path = '{path}': unsupported mesh format '.{other}' (use .msh v4 or .vtu)"
                ))
                .in_file(file)
                .at("mesh.path")
                .into()),
            };
            match result {
                Ok(mut m) => {
                    if *scale != 1.0 {
                        for x in &mut m.nodes {
                            for v in x.iter_mut() {
                                *v *= scale;
                            }
                        }
                    }
                    Some(m)
                }
                Err(e) => {
                    c.diagnostics.extend(e.diagnostics);
                    None
                }
            }
        }
    }
}

fn select_nodes(name: &str, s: &NodeSetSpec, mesh: &Mesh, file: &Path, c: &mut Collector) -> Option<Vec<usize>> {
    let field = format!("node_sets.{name}");
    if s.plane.is_none() && s.bbox.is_none() && s.mesh_set.is_none() {
        c.push(Diagnostic::new("a node set needs at least one of `plane`, `box`, `mesh_set`").in_file(file).at(field));
        return None;
    }
    let (lo, hi) = mesh.bounds();
    let diag = (0..3).map(|d| (hi[d] - lo[d]).powi(2)).sum::<f64>().sqrt();
    let tol = s.tolerance.unwrap_or(1e-6 * diag);
    if !(tol >= 0.0) {
        c.push(
            Diagnostic::new(format!("tolerance = {tol} must be ≥ 0")).in_file(file).at(format!("{field}.tolerance")),
        );
        return None;
    }
    let mut keep: Vec<bool> = vec![true; mesh.num_nodes()];
    if let Some(ms) = &s.mesh_set {
        match mesh.node_sets.get(ms) {
            Some(nodes) => {
                let mut member = vec![false; mesh.num_nodes()];
                for &n in nodes {
                    member[n] = true;
                }
                for (k, m) in keep.iter_mut().zip(member) {
                    *k &= m;
                }
            }
            None => {
                let names: Vec<&str> = mesh.node_sets.keys().map(|s| s.as_str()).collect();
                let mut d = Diagnostic::new(format!(
                    "mesh_set = '{ms}': the mesh has no node set of that name (it has: {})",
                    if names.is_empty() { "none".to_string() } else { names.join(", ") }
                ))
                .in_file(file)
                .at(format!("{field}.mesh_set"));
                if let Some(h) = did_you_mean(ms, names.iter().copied()) {
                    d = d.hint(h);
                }
                c.push(d);
                return None;
            }
        }
    }
    if let Some(p) = &s.plane {
        let a = p.axis.index();
        for (k, x) in keep.iter_mut().zip(&mesh.nodes) {
            *k &= (x[a] - p.value).abs() <= tol;
        }
    }
    if let Some(b) = &s.bbox {
        for (k, x) in keep.iter_mut().zip(&mesh.nodes) {
            *k &= (0..3).all(|d| x[d] >= b.min[d] - tol && x[d] <= b.max[d] + tol);
        }
    }
    let nodes: Vec<usize> = keep.iter().enumerate().filter_map(|(i, &k)| k.then_some(i)).collect();
    if nodes.is_empty() {
        c.push(
            Diagnostic::new(format!(
                "node set '{name}' selects no node (mesh bounds {lo:?} .. {hi:?}, tolerance {tol:.3e} m)"
            ))
            .in_file(file)
            .at(field),
        );
        return None;
    }
    Some(nodes)
}

fn material_of(name: &str, m: &schema::MaterialSpec, file: &Path, c: &mut Collector) -> Option<ElementMaterial> {
    let before = c.diagnostics.len();
    let f = |k: &str| format!("materials.{name}.{k}");
    in_range(
        c,
        file,
        &f("youngs_modulus"),
        m.youngs_modulus,
        m.youngs_modulus > 0.0 && m.youngs_modulus.is_finite(),
        "E must be > 0",
    );
    in_range(
        c,
        file,
        &f("poisson_ratio"),
        m.poisson_ratio,
        m.poisson_ratio > -1.0 && m.poisson_ratio < 0.5,
        "ν must be in (−1, 0.5)",
    );
    in_range(c, file, &f("density"), m.density, m.density > 0.0 && m.density.is_finite(), "ρ must be > 0");
    if c.diagnostics.len() > before {
        return None;
    }
    let elastic = Elastic { youngs_modulus: m.youngs_modulus, poisson_ratio: m.poisson_ratio, density: m.density };
    let law = match m.model {
        MaterialModel::NeoHookean => MaterialLaw::NeoHookean(NeoHookean::from_elastic(&elastic)),
        MaterialModel::Svk => MaterialLaw::StVenantKirchhoff(StVenantKirchhoff::from_elastic(&elastic)),
    };
    Some(ElementMaterial { law, elastic })
}

/// The fields that belong to one solver type: TLED needs `end_time` and must not carry DR
/// fields; DR must not carry TLED fields. Returns the validated DR parameters (the defaults of
/// [`DrParams::default`] for the fields not given; defaults for a TLED case).
fn solver_kind_fields(s: &SolverSpec, file: &Path, c: &mut Collector) -> DrParams {
    let mut dr = DrParams::default();
    let dr_fields: [(&str, bool); 7] = [
        ("tolerance", s.tolerance.is_some()),
        ("max_iterations", s.max_iterations.is_some()),
        ("load_iterations", s.load_iterations.is_some()),
        ("refresh_every", s.refresh_every.is_some()),
        ("a0", s.a0.is_some()),
        ("zeta", s.zeta.is_some()),
        ("hold_iterations", s.hold_iterations.is_some()),
    ];
    match s.kind {
        SolverKind::Tled => {
            match s.end_time {
                Some(t) => in_range(c, file, "solver.end_time", t, t > 0.0 && t.is_finite(), "must be > 0 s"),
                None => c.push(
                    Diagnostic::new("solver.end_time [s] is required for type = \"tled\"")
                        .in_file(file)
                        .at("solver.end_time"),
                ),
            }
            for (name, given) in dr_fields {
                if given {
                    c.push(
                        Diagnostic::new(format!(
                            "solver.{name} is a dynamic-relaxation field; this case has type = \"tled\""
                        ))
                        .in_file(file)
                        .at(format!("solver.{name}"))
                        .hint("set solver.type = \"dr\", or remove the field"),
                    );
                }
            }
        }
        SolverKind::Dr => {
            let tled_fields: [(&str, bool); 7] = [
                ("end_time", s.end_time.is_some()),
                ("dt_safety", s.dt_safety.is_some()),
                ("dt", s.dt.is_some()),
                ("damping", s.damping != 0.0),
                ("allow_unstable_dt", s.allow_unstable_dt),
                ("check_every", s.check_every != 100),
                ("mass_scaling", s.mass_scaling.is_some()),
            ];
            for (name, given) in tled_fields {
                if given {
                    c.push(
                        Diagnostic::new(format!(
                            "solver.{name} is a TLED field; type = \"dr\" chooses its own damping and pseudo time step"
                        ))
                        .in_file(file)
                        .at(format!("solver.{name}"))
                        .hint("remove it (DR runs until solver.tolerance is reached or solver.max_iterations)"),
                    );
                }
            }
            if let Some(v) = s.tolerance {
                in_range(c, file, "solver.tolerance", v, v > 0.0 && v <= 1.0, "ε must be in (0, 1] m");
                dr.tolerance = v;
            }
            let mut int_field = |name: &str, v: Option<usize>, lo: usize, hi: usize, target: &mut usize| {
                if let Some(v) = v {
                    if v < lo || v > hi {
                        c.push(
                            Diagnostic::new(format!("solver.{name} = {v} is out of range: must be in [{lo}, {hi}]"))
                                .in_file(file)
                                .at(format!("solver.{name}")),
                        );
                    }
                    *target = v;
                }
            };
            int_field("max_iterations", s.max_iterations, 1, 1_000_000_000, &mut dr.max_iterations);
            int_field("load_iterations", s.load_iterations, 0, 1_000_000_000, &mut dr.load_iterations);
            int_field("refresh_every", s.refresh_every, 10, 100_000, &mut dr.refresh_every);
            int_field("hold_iterations", s.hold_iterations, 1, 1_000_000, &mut dr.hold_iterations);
            if dr.load_iterations >= dr.max_iterations {
                c.push(
                    Diagnostic::new(format!(
                        "solver.load_iterations = {} must be below solver.max_iterations = {}",
                        dr.load_iterations, dr.max_iterations
                    ))
                    .in_file(file)
                    .at("solver.load_iterations"),
                );
            }
            if let Some(z) = s.zeta {
                in_range(c, file, "solver.zeta", z, (0.0..1.0).contains(&z), "ζ must be in [0, 1)");
                dr.zeta = z;
            }
            if let Some(a0) = s.a0 {
                // The upper limit Am depends on the mesh; the run checks it and names the field.
                in_range(c, file, "solver.a0", a0, a0 > 0.0 && a0.is_finite(), "A0 must be > 0 1/s²");
                dr.a0 = A0Mode::Fixed(a0);
            }
        }
    }
    dr
}

fn build(spec: CaseFile, file: &Path, scene: Option<&str>) -> Result<Case> {
    build_with_mesh(spec, file, scene, None)
}

/// A case from an in-memory mesh and a case description in JSON: the case-file schema with
/// `mesh` left out (the mesh is given). Used by the Python bindings (`Model.from_arrays`).
/// Validation is the case file's, every message naming `label` (in place of a file) and the field.
pub fn from_mesh_json(mesh: Mesh, spec_json: &str, label: &Path) -> Result<Case> {
    let mut v: serde_json::Value = serde_json::from_str(spec_json).map_err(|e| {
        Error::one(Diagnostic::new(format!("the case description is not valid JSON: {e}")).in_file(label))
    })?;
    let Some(obj) = v.as_object_mut() else {
        return Err(Diagnostic::new("the case description must be a JSON object").in_file(label).into());
    };
    if obj.contains_key("mesh") {
        return Err(Diagnostic::new("`mesh` is given by the arrays; leave it out of the description")
            .in_file(label)
            .at("mesh")
            .into());
    }
    // A placeholder that satisfies the schema; the given mesh replaces it.
    obj.insert("mesh".into(), serde_json::json!({"type": "file", "path": label.display().to_string()}));
    let spec: CaseFile = serde_path_to_error::deserialize(v).map_err(|e| {
        let msg = e.inner().to_string();
        let mut d = Diagnostic::new(msg.clone()).in_file(label);
        let path = e.path().to_string();
        if !path.is_empty() && path != "." {
            d = d.at(path);
        }
        if let Some(h) = hint_for_serde_message(&msg) {
            d = d.hint(h);
        }
        Error::one(d)
    })?;
    build_with_mesh(spec, label, None, Some(mesh))
}

/// [`build`], with the mesh given instead of read from `spec.mesh` when `given` is `Some`.
fn build_with_mesh(spec: CaseFile, file: &Path, scene: Option<&str>, given: Option<Mesh>) -> Result<Case> {
    let mut c = Collector::default();
    let mesh = match given {
        Some(m) => Some(m),
        None => read_mesh(&spec.mesh, file, &mut c),
    };
    // Materials.
    let mut materials = BTreeMap::new();
    for (name, m) in &spec.materials {
        if let Some(mat) = material_of(name, m, file, &mut c) {
            materials.insert(name.clone(), (mat, m.model));
        }
    }
    // Solver block.
    let s = &spec.solver;
    let dr = solver_kind_fields(s, file, &mut c);
    in_range(&mut c, file, "solver.damping", s.damping, s.damping >= 0.0 && s.damping.is_finite(), "must be ≥ 0");
    in_range(
        &mut c,
        file,
        "solver.hourglass_kappa",
        s.hourglass_kappa,
        s.hourglass_kappa >= 0.0 && s.hourglass_kappa <= 1.0,
        "κ_HG must be in [0, 1]",
    );
    let time_step = match (s.dt_safety, s.dt) {
        (Some(_), Some(_)) => {
            c.push(
                Diagnostic::new("give either solver.dt_safety or solver.dt, not both").in_file(file).at("solver.dt"),
            );
            TimeStep::Safety(0.9)
        }
        (None, Some(dt)) => {
            in_range(&mut c, file, "solver.dt", dt, dt > 0.0 && dt.is_finite(), "must be > 0 s");
            TimeStep::Explicit(dt)
        }
        (safety, None) => {
            let sf = safety.unwrap_or(0.9);
            let ok = sf > 0.0 && (sf <= 1.0 || s.allow_unstable_dt) && sf.is_finite();
            in_range(
                &mut c,
                file,
                "solver.dt_safety",
                sf,
                ok,
                "must be in (0, 1] (above 1 only with allow_unstable_dt)",
            );
            TimeStep::Safety(sf)
        }
    };
    if s.check_every == 0 {
        c.push(Diagnostic::new("solver.check_every = 0 must be ≥ 1").in_file(file).at("solver.check_every"));
    }
    if let Some(f) = s.mass_scaling {
        in_range(&mut c, file, "solver.mass_scaling", f, (1.0..=1000.0).contains(&f), "must be in [1, 1000] (1: off)");
    }
    let Some(mesh) = mesh else {
        // Without a mesh nothing else can be checked.
        c.finish()?;
        unreachable!()
    };
    if mesh.num_cells() == 0 {
        c.push(Diagnostic::new("the mesh has no volume cells (hex8 or tet4)").in_file(file).at("mesh"));
    }
    // Element sets.
    let mut assigned: Vec<Vec<Option<usize>>> = mesh.blocks.iter().map(|b| vec![None; b.len()]).collect();
    let mut element_sets = Vec::new();
    let formulation_names: Vec<&str> = Formulation::ALL.iter().map(|f| f.0).collect();
    for (si, es) in spec.element_sets.iter().enumerate() {
        let field = format!("element_sets[{si}]");
        let Some(&(_, formulation)) = Formulation::ALL.iter().find(|f| f.0 == es.formulation) else {
            let mut d = Diagnostic::new(format!(
                "formulation = '{}' is not known (known: {})",
                es.formulation,
                formulation_names.join(", ")
            ))
            .in_file(file)
            .at(format!("{field}.formulation"));
            if let Some(h) = did_you_mean(&es.formulation, formulation_names.iter().copied()) {
                d = d.hint(h);
            }
            c.push(d);
            continue;
        };
        let material = match materials.get(&es.material) {
            Some(m) => Some(*m),
            None => {
                if !spec.materials.contains_key(&es.material) {
                    let names: Vec<&str> = spec.materials.keys().map(|s| s.as_str()).collect();
                    let mut d = Diagnostic::new(format!(
                        "material = '{}' is not defined in [materials] (defined: {})",
                        es.material,
                        names.join(", ")
                    ))
                    .in_file(file)
                    .at(format!("{field}.material"));
                    if let Some(h) = did_you_mean(&es.material, names.iter().copied()) {
                        d = d.hint(h);
                    }
                    c.push(d);
                }
                None
            }
        };
        let kind = formulation.cell_kind();
        let mut conn = Vec::new();
        for (bi, b) in mesh.blocks.iter().enumerate() {
            for ci in 0..b.len() {
                let selected = match &es.cells {
                    CellSelector::Default | CellSelector::All(_) => true,
                    CellSelector::Select(sel) => {
                        let mut ok = true;
                        if let Some(tags) = &sel.tags {
                            ok &= tags.contains(&b.tags[ci]);
                        }
                        if let Some(tn) = &sel.tag_name {
                            ok &= mesh.tag_names.get(&b.tags[ci]).is_some_and(|n| n == tn);
                        }
                        if let Some(bx) = &sel.bbox {
                            let cell = b.cell(ci);
                            let mut cen = [0.0; 3];
                            for &n in cell {
                                for d in 0..3 {
                                    cen[d] += mesh.nodes[n][d] / cell.len() as f64;
                                }
                            }
                            ok &= (0..3).all(|d| cen[d] >= bx.min[d] && cen[d] <= bx.max[d]);
                        }
                        ok
                    }
                };
                if !selected {
                    continue;
                }
                if b.kind != kind {
                    c.push(
                        Diagnostic::new(format!(
                            "element set '{}' selects {} cells but formulation '{}' needs {} cells",
                            es.name,
                            b.kind.name(),
                            formulation.name(),
                            kind.name()
                        ))
                        .in_file(file)
                        .at(format!("{field}.formulation")),
                    );
                    break;
                }
                if let Some(other) = assigned[bi][ci] {
                    c.push(
                        Diagnostic::new(format!(
                            "cell {ci} is in element sets '{}' and '{}'",
                            spec.element_sets[other].name, es.name
                        ))
                        .in_file(file)
                        .at(format!("{field}.cells")),
                    );
                    break;
                }
                assigned[bi][ci] = Some(si);
                conn.extend_from_slice(b.cell(ci));
            }
        }
        if conn.is_empty() {
            c.push(
                Diagnostic::new(format!("element set '{}' selects no cell", es.name))
                    .in_file(file)
                    .at(format!("{field}.cells")),
            );
            continue;
        }
        if let Some((material, model)) = material {
            element_sets.push(ElementSet {
                name: es.name.clone(),
                formulation,
                material_name: es.material.clone(),
                material,
                model,
                conn,
            });
        }
    }
    let unassigned: usize = assigned.iter().flatten().filter(|a| a.is_none()).count();
    if unassigned > 0 && c.is_empty() {
        c.push(
            Diagnostic::new(format!("{unassigned} cells belong to no element set")).in_file(file).at("element_sets"),
        );
    }
    let mesh_field = match &spec.mesh {
        MeshSpec::File { path, .. } => format!("mesh.path = '{path}'"),
        _ => "mesh".to_string(),
    };
    check_duplicate_cells(&mesh, file, &mesh_field, &mut c);
    // Node sets.
    let mut node_sets = BTreeMap::new();
    for (name, ns) in &spec.node_sets {
        if let Some(nodes) = select_nodes(name, ns, &mesh, file, &mut c) {
            node_sets.insert(name.clone(), nodes);
        }
    }
    // Boundary conditions.
    let mut constraints = Constraints::default();
    let mut owner: BTreeMap<(usize, usize), String> = BTreeMap::new();
    let set_names: Vec<&str> = spec.node_sets.keys().map(|s| s.as_str()).collect();
    let mut bc_sets = Vec::new();
    if spec.boundary.is_empty() {
        c.push(
            Diagnostic::new("the case has no boundary condition: the body would move as a rigid body")
                .in_file(file)
                .at("boundary")
                .hint("add a [boundary.NAME] with type = \"fixed\""),
        );
    }
    for (bname, bc) in &spec.boundary {
        let field = format!("boundary.{bname}");
        let (set, dofs, value, curve) = match bc {
            BoundarySpec::Fixed { set, dofs } => (set, dofs, [0.0; 3], Some(Curve::Constant)),
            BoundarySpec::Displacement { set, value, dofs, curve, duration } => {
                if value.iter().any(|v| !v.is_finite()) {
                    c.push(
                        Diagnostic::new(format!("value = {value:?} is not finite"))
                            .in_file(file)
                            .at(format!("{field}.value")),
                    );
                }
                let curve = match (curve, duration) {
                    (CurveKind::Constant, _) => Some(Curve::Constant),
                    (k, Some(t)) if *t > 0.0 && t.is_finite() => Some(match k {
                        CurveKind::Smooth345 => Curve::Smooth345 { duration: *t },
                        _ => Curve::Linear { duration: *t },
                    }),
                    (_, Some(t)) => {
                        c.push(
                            Diagnostic::new(format!("duration = {t} must be > 0 s"))
                                .in_file(file)
                                .at(format!("{field}.duration")),
                        );
                        None
                    }
                    (_, None) => {
                        c.push(
                            Diagnostic::new(format!("curve '{curve:?}' needs a duration [s]"))
                                .in_file(file)
                                .at(format!("{field}.duration")),
                        );
                        None
                    }
                };
                (set, dofs, *value, curve)
            }
        };
        if dofs.is_empty() {
            c.push(Diagnostic::new("dofs = [] constrains nothing").in_file(file).at(format!("{field}.dofs")));
        }
        let Some(nodes) = node_sets.get(set) else {
            if !spec.node_sets.contains_key(set) {
                let mut d =
                    Diagnostic::new(format!("set = '{set}' is not a node set (defined: {})", set_names.join(", ")))
                        .in_file(file)
                        .at(format!("{field}.set"));
                if let Some(h) = did_you_mean(set, set_names.iter().copied()) {
                    d = d.hint(h);
                }
                c.push(d);
            }
            continue;
        };
        let Some(curve) = curve else { continue };
        bc_sets.push(set.clone());
        for &n in nodes {
            for axis in dofs {
                let d = axis.index();
                if let Some(prev) = owner.get(&(n, d)) {
                    c.push(
                        Diagnostic::new(format!(
                            "node {n} DOF {} is constrained by both '{prev}' and '{bname}'",
                            ["x", "y", "z"][d]
                        ))
                        .in_file(file)
                        .at(field.clone())
                        .hint("a DOF may carry one boundary condition; make the node sets disjoint or drop the DOF from one"),
                    );
                    break;
                }
                owner.insert((n, d), bname.clone());
                constraints.push(n, d, value[d], curve);
            }
        }
    }
    // Reaction output sets.
    let mut reaction_sets = spec.output.reactions.clone().unwrap_or_else(|| {
        let mut v = bc_sets.clone();
        v.dedup();
        v
    });
    reaction_sets.sort();
    reaction_sets.dedup();
    let mut loaded_sets = Vec::new();
    for r in &reaction_sets {
        match node_sets.get(r) {
            Some(nodes) => loaded_sets.push(LoadedSet { name: r.clone(), nodes: nodes.clone() }),
            None if !spec.node_sets.contains_key(r) => c.push(
                Diagnostic::new(format!("output.reactions names '{r}', which is not a node set"))
                    .in_file(file)
                    .at("output.reactions"),
            ),
            None => {}
        }
    }
    // Contact.
    let contact =
        spec.contact.as_ref().and_then(|cs| build_contact(cs, &node_sets, &spec, &constraints, &mesh, file, &mut c));
    c.finish()?;

    // Build the blocks (precomputation may still reject inverted elements).
    let mut blocks = Vec::new();
    let mut first = 0;
    let mut pre_errors = Collector::default();
    for es in &element_sets {
        let result = Block::new(
            es.formulation,
            &es.name,
            &mesh.nodes,
            &es.conn,
            es.material,
            spec.solver.hourglass_kappa,
            first,
        );
        match result {
            Ok(b) => {
                first += b.len();
                blocks.push(b)
            }
            Err(e) => pre_errors.diagnostics.extend(e.diagnostics.into_iter().map(|d| d.in_file(file))),
        }
    }
    pre_errors.finish()?;
    let mut model = Model::new(mesh.nodes.clone(), blocks, constraints, loaded_sets);
    model.contact = contact.map(std::sync::Arc::new);
    let tled = TledParams {
        end_time: spec.solver.end_time.unwrap_or(0.0),
        time_step,
        damping: spec.solver.damping,
        allow_unstable_dt: spec.solver.allow_unstable_dt,
        check_every: spec.solver.check_every,
        history_every: spec.output.history_every,
        mass_scaling: spec.solver.mass_scaling.unwrap_or(1.0),
    };
    let name = spec.name.clone().unwrap_or_else(|| {
        file.canonicalize()
            .ok()
            .and_then(|p| p.parent().and_then(|d| d.file_name()).map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_else(|| "case".into())
    });
    Ok(Case {
        path: file.to_path_buf(),
        name,
        scene: scene.map(str::to_string),
        description: spec.description.clone(),
        mesh,
        element_sets,
        node_sets,
        spec,
        model,
        tled,
        dr,
    })
}

/// Validate `[contact]` and pre-analyse its master surface (every problem names the field).
fn build_contact(
    cs: &ContactSpec,
    node_sets: &BTreeMap<String, Vec<usize>>,
    spec: &CaseFile,
    constraints: &Constraints,
    mesh: &Mesh,
    file: &Path,
    c: &mut Collector,
) -> Option<crate::contact::Contact> {
    use crate::contact::{surface, Contact, MasterSource, MasterSurface, Side};
    let before = c.diagnostics.len();
    let tolerance = cs.tolerance.unwrap_or(DEFAULT_CONTACT_TOLERANCE);
    in_range(c, file, "contact.tolerance", tolerance, tolerance > 0.0 && tolerance.is_finite(), "must be > 0 m");
    let slaves = match node_sets.get(&cs.slave) {
        Some(n) => Some(n.clone()),
        None => {
            if !spec.node_sets.contains_key(&cs.slave) {
                let names: Vec<&str> = spec.node_sets.keys().map(|s| s.as_str()).collect();
                let mut d = Diagnostic::new(format!(
                    "slave = '{}' is not a node set (defined: {})",
                    cs.slave,
                    if names.is_empty() { "none".to_string() } else { names.join(", ") }
                ))
                .in_file(file)
                .at("contact.slave")
                .hint("define it under [node_sets], e.g. mesh_set = \"surface\"");
                if let Some(h) = did_you_mean(&cs.slave, names.iter().copied()) {
                    d = d.hint(h);
                }
                c.push(d);
            }
            None
        }
    };
    let base = file.parent().unwrap_or(Path::new("."));
    let file_of = |name: &str, c: &mut Collector| -> Option<PathBuf> {
        let full = base.join(name);
        if full.is_file() {
            Some(full.canonicalize().unwrap_or(full))
        } else {
            c.push(
                Diagnostic::new(format!("file = '{name}': no such file ({})", full.display()))
                    .in_file(file)
                    .at("contact.master.file"),
            );
            None
        }
    };
    type Built = (Vec<[f64; 3]>, Vec<[usize; 3]>, MasterSource);
    let built: Option<Built> = match &cs.master {
        MasterSpec::Ellipsoid { center, semi_axes, divisions } => {
            let mut ok = true;
            for (d, a) in semi_axes.iter().enumerate() {
                if !(*a > 0.0 && a.is_finite()) {
                    c.push(
                        Diagnostic::new(format!("contact.master.semi_axes[{d}] = {a} must be positive"))
                            .in_file(file)
                            .at("contact.master.semi_axes"),
                    );
                    ok = false;
                }
            }
            if let Some(x) = center.iter().find(|x| !x.is_finite()) {
                c.push(
                    Diagnostic::new(format!("contact.master.center = {center:?}: {x} is not finite"))
                        .in_file(file)
                        .at("contact.master.center"),
                );
                ok = false;
            }
            if *divisions < 4 || *divisions > 1000 {
                c.push(
                    Diagnostic::new(format!(
                        "contact.master.divisions = {divisions} must be between 4 and 1000 (cells along each cube-face edge)"
                    ))
                    .in_file(file)
                    .at("contact.master.divisions"),
                );
                ok = false;
            }
            ok.then(|| {
                let (v, t) = surface::ellipsoid_triangulation(*center, *semi_axes, *divisions);
                (v, t, MasterSource::Ellipsoid { center: *center, semi_axes: *semi_axes, divisions: *divisions })
            })
        }
        MasterSpec::Stl { file: name } => file_of(name, c).and_then(|full| match mesh::stl::read_stl(&full) {
            Ok(s) => Some((s.vertices, s.triangles, MasterSource::Stl { file: full })),
            Err(e) => {
                c.diagnostics.extend(e.diagnostics);
                None
            }
        }),
        MasterSpec::Mesh { file: name } => file_of(name, c).and_then(|full| {
            let ext = full.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
            let m = match ext.as_str() {
                "msh" => mesh::msh::read_msh(&full),
                "vtu" => mesh::vtu::read_vtu(&full),
                other => Err(Diagnostic::new(format!(
                    "file = '{name}': unsupported mesh format '.{other}' (use .msh v4 or .vtu)"
                ))
                .in_file(file)
                .at("contact.master.file")
                .into()),
            };
            match m {
                Ok(m) if m.num_cells() > 0 => {
                    let (v, t) = surface::mesh_boundary(&m);
                    Some((v, t, MasterSource::Mesh { file: full }))
                }
                Ok(_) => {
                    c.push(
                        Diagnostic::new(format!(
                            "file = '{name}': the mesh has no volume cells (hex8 or tet4) whose boundary could be the master; for a surface use type = \"stl\""
                        ))
                        .in_file(file)
                        .at("contact.master.file"),
                    );
                    None
                }
                Err(e) => {
                    c.diagnostics.extend(e.diagnostics);
                    None
                }
            }
        }),
    };
    let (vertices, triangles, source) = built?;
    let master = match MasterSurface::new(vertices, triangles, cs.open) {
        Ok(m) => m,
        Err(msg) => {
            let what = match &cs.master {
                MasterSpec::Ellipsoid { .. } => "the generated ellipsoid".to_string(),
                MasterSpec::Stl { file } | MasterSpec::Mesh { file } => format!("file = '{file}'"),
            };
            let mut d = Diagnostic::new(format!("master surface ({what}): {msg}")).in_file(file).at("contact.master");
            if msg.contains("open") {
                d = d.hint("set contact.open = true if the master is meant to be open (e.g. a rigid plane)");
            }
            c.push(d);
            return None;
        }
    };
    let slaves = slaves?;
    if c.diagnostics.len() > before {
        return None;
    }
    let prescribed = constraints.mask(mesh.num_nodes());
    let side = match cs.side {
        ContactSideSpec::Inside => Side::Inside,
        ContactSideSpec::Outside => Side::Outside,
    };
    let mut contact = Contact::new(master, source, side, tolerance, &cs.slave, &slaves, &prescribed);
    contact.open = cs.open;
    if contact.slaves.is_empty() {
        c.push(
            Diagnostic::new(format!(
                "slave = '{}': all {} nodes of the set have every DOF prescribed, none is left for contact",
                cs.slave, contact.excluded
            ))
            .in_file(file)
            .at("contact.slave"),
        );
        return None;
    }
    Some(contact)
}

/// Two cells with the same node set are a meshing error.
fn check_duplicate_cells(mesh: &Mesh, file: &Path, field: &str, c: &mut Collector) {
    let mut seen: HashSet<Vec<usize>> = HashSet::new();
    for b in &mesh.blocks {
        for ci in 0..b.len() {
            let mut k = b.cell(ci).to_vec();
            k.sort_unstable();
            if k.windows(2).any(|w| w[0] == w[1]) {
                c.push(
                    Diagnostic::new(format!("{} cell {ci} repeats a node: {:?}", b.kind.name(), b.cell(ci)))
                        .in_file(file)
                        .at(field),
                );
            } else if !seen.insert(k) {
                c.push(
                    Diagnostic::new(format!("{} cell {ci} duplicates another cell: {:?}", b.kind.name(), b.cell(ci)))
                        .in_file(file)
                        .at(field),
                );
            }
            if c.diagnostics.len() > 50 {
                return;
            }
        }
    }
}

impl Case {
    /// Label "case" or "case/scene".
    pub fn label(&self) -> String {
        match &self.scene {
            Some(s) => format!("{}/{s}", self.name),
            None => self.name.clone(),
        }
    }

    /// The resolved problem for external solvers (the oracle's input, next to `mesh.vtu`).
    pub fn problem_json(&self, mesh_file: &str) -> serde_json::Value {
        use serde_json::json;
        let sets: Vec<_> = self
            .element_sets
            .iter()
            .enumerate()
            .map(|(i, es)| {
                json!({
                    "name": es.name, "index": i, "formulation": es.formulation.name(),
                    "num_cells": es.conn.len() / es.formulation.cell_kind().nodes_per_cell(),
                    "material": {
                        "name": es.material_name,
                        "model": match es.model { MaterialModel::NeoHookean => "neo_hookean", MaterialModel::Svk => "svk" },
                        "E": es.material.elastic.youngs_modulus, "nu": es.material.elastic.poisson_ratio,
                        "rho": es.material.elastic.density,
                        "mu": es.material.elastic.mu(), "kappa": es.material.elastic.kappa(),
                    }
                })
            })
            .collect();
        let bcs: Vec<_> = self
            .spec
            .boundary
            .iter()
            .map(|(name, bc)| match bc {
                BoundarySpec::Fixed { set, dofs } => json!({
                    "name": name, "kind": "fixed", "set": set, "dofs": dofs.iter().map(|a| a.index()).collect::<Vec<_>>()
                }),
                BoundarySpec::Displacement { set, value, dofs, curve, duration } => json!({
                    "name": name, "kind": "displacement", "set": set, "value": value,
                    "dofs": dofs.iter().map(|a| a.index()).collect::<Vec<_>>(),
                    "curve": format!("{curve:?}").to_lowercase(), "duration": duration,
                }),
            })
            .collect();
        let mut v = json!({
            "case": self.name,
            "scene": self.scene,
            "description": self.description,
            "case_file": self.path.display().to_string(),
            "mesh": mesh_file,
            "num_nodes": self.mesh.num_nodes(),
            "num_cells": self.model.num_elements(),
            "element_sets": sets,
            "node_sets": self.node_sets,
            "boundary_conditions": bcs,
            "loaded_sets": self.model.loaded_sets.iter().map(|s| s.name.clone()).collect::<Vec<_>>(),
            "solver": {"type": match self.spec.solver.kind { SolverKind::Tled => "tled", SolverKind::Dr => "dr" },
                       "end_time": self.spec.solver.end_time, "damping": self.spec.solver.damping,
                       "hourglass_kappa": self.spec.solver.hourglass_kappa},
        });
        if let Some(c) = &self.model.contact {
            v["contact"] = contact_json(c);
        }
        v
    }

    /// The mesh as the model uses it: cells in element-set order, tagged with the set index.
    pub fn model_mesh(&self) -> Mesh {
        let mut m = Mesh { nodes: self.mesh.nodes.clone(), node_sets: self.node_sets.clone(), ..Default::default() };
        for (i, es) in self.element_sets.iter().enumerate() {
            let kind = es.formulation.cell_kind();
            let n = es.conn.len() / kind.nodes_per_cell();
            m.blocks.push(mesh::CellBlock { kind, conn: es.conn.clone(), tags: vec![i as i32; n] });
        }
        m
    }
}

/// The `contact` block of mesh.json (and of summary.json): the slave set, the side, and the
/// master as the oracle needs it (the analytic ellipsoid, or the file).
pub fn contact_json(c: &crate::contact::Contact) -> serde_json::Value {
    use crate::contact::MasterSource;
    use serde_json::json;
    let nt = c.master.triangles.len();
    let master = match &c.source {
        MasterSource::Ellipsoid { center, semi_axes, divisions } => json!({
            "type": "ellipsoid", "center": center, "semi_axes": semi_axes, "divisions": divisions,
            "num_triangles": nt, "max_chord_error": c.max_chord_error(),
        }),
        MasterSource::Stl { file } => json!({"type": "stl", "file": file.display().to_string(), "num_triangles": nt}),
        MasterSource::Mesh { file } => json!({"type": "mesh", "file": file.display().to_string(), "num_triangles": nt}),
        MasterSource::Given => json!({"type": "given", "num_triangles": nt}),
    };
    json!({
        "slave_set": c.slave_set,
        "side": c.side.name(),
        "open": c.open,
        "tolerance": c.tolerance,
        "master": master,
    })
}
