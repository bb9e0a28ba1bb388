//! Case files: parse (TOML → typed schema), validate (every problem, each naming the file, the
//! field and the value), then build the mesh and the [`Model`]. The solver never sees an
//! unchecked value.

mod boundary;
mod contact;
mod element_sets;
mod hints;
pub mod limits;
mod materials;
mod mesh_input;
mod node_sets;
mod output;
pub mod overrides;
mod scenes;
pub mod schema;
mod solver;

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use schema::*;

pub use overrides::Override;
pub use schema::{CurveKind, MaterialModel, SolverKind};

pub use boundary::open_rigid_modes;
pub use contact::contact_json;
pub use hints::did_you_mean;
pub use output::OutputSettings;

// Shared by the section validators (they `use super::*`).
use contact::build_contact;
use hints::{hint_for_serde_message, in_range, line_of};
use mesh_input::{check_duplicate_cells, read_mesh};
use scenes::{annotate, deserialize_case};

use crate::element::{Block, Formulation, MaterialLaw, MaterialSpec as ElementMaterial};
use crate::error::{Collector, Diagnostic, Error, Result};
use crate::integrator::dr::{A0Mode, DrParams};
use crate::integrator::newton::NewtonParams;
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
    /// The mesh file's id of each cell (empty for generated meshes).
    pub ids: Vec<u64>,
}

/// A validated boundary condition, as the problem description (`mesh.json`) reports it.
#[derive(Debug, Clone)]
pub struct BoundaryCondition {
    pub name: String,
    pub set: String,
    /// The prescribed DOFs (0 = x, 1 = y, 2 = z).
    pub dofs: Vec<usize>,
    /// A prescribed displacement; None: fixed (u = 0).
    pub displacement: Option<PrescribedDisplacement>,
}

/// `type = "displacement"`: the final value and its curve, as given.
#[derive(Debug, Clone)]
pub struct PrescribedDisplacement {
    pub value: [f64; 3],
    pub curve: CurveKind,
    pub duration: Option<f64>,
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
    /// The boundary conditions as given (by name), for the problem description.
    pub boundary: Vec<BoundaryCondition>,
    /// Which solver the case asks for (`solver.type`).
    pub solver: SolverKind,
    /// κ_HG of the hex8_ui element sets (`solver.hourglass_kappa`).
    pub hourglass_kappa: f64,
    pub model: Model,
    pub tled: TledParams,
    /// Dynamic-relaxation parameters (defaults unless `solver.type = "dr"`).
    pub dr: DrParams,
    /// Newton parameters (defaults unless `solver.type = "newton"`).
    pub newton: NewtonParams,
    /// Encoding of the result files and the TLED time series (`[output]`).
    pub output: OutputSettings,
    /// What validation found suspicious but not wrong (printed by `tled check` and `tled run`).
    pub warnings: Vec<String>,
    /// The overrides applied (`key=value`, as given), for the summary.
    pub overrides: Vec<String>,
}

/// Names of the scenes a case file defines.
pub fn scene_names(path: &Path) -> Result<Vec<String>> {
    scene_names_str(&read_text(path)?, path)
}

/// As [`scene_names`], from the case file's text.
pub fn scene_names_str(text: &str, path: &Path) -> Result<Vec<String>> {
    let spec = deserialize_case(text, path, None, &[])?;
    Ok(spec.scenes.keys().cloned().collect())
}

/// The case file's text (at most [`limits::MAX_CASE_FILE_BYTES`]).
pub fn read_text(path: &Path) -> Result<String> {
    limits::read_case_file(path)
}

/// Load, validate and build a case (optionally one of its scenes).
pub fn load(path: &Path, scene: Option<&str>) -> Result<Case> {
    load_with(path, scene, &[])
}

/// As [`load`], with `overrides` applied on top of the scene merge.
pub fn load_with(path: &Path, scene: Option<&str>, overrides: &[Override]) -> Result<Case> {
    let text = read_text(path)?;
    load_str_with(&text, path, scene, overrides)
}

/// As [`load`], from text (`path` names the file in messages and resolves relative mesh paths).
pub fn load_str(text: &str, path: &Path, scene: Option<&str>) -> Result<Case> {
    load_str_with(text, path, scene, &[])
}

/// As [`load_with`], from text.
pub fn load_str_with(text: &str, path: &Path, scene: Option<&str>, overrides: &[Override]) -> Result<Case> {
    let spec = deserialize_case(text, path, scene, overrides)?;
    let mut case = build(spec, path, scene).map_err(|e| in_scene(annotate(e, overrides), path, scene))?;
    case.overrides = overrides.iter().map(Override::display).collect();
    Ok(case)
}

/// Name the scene in each diagnostic of the case file `file` (a value that is bad once scene
/// `scene` is merged in), unless it already does.
fn in_scene(mut e: Error, file: &Path, scene: Option<&str>) -> Error {
    let Some(s) = scene else { return e };
    for d in &mut e.diagnostics {
        if d.file.as_deref() != Some(file) || d.location.as_deref().is_some_and(|l| l.starts_with("scene '")) {
            continue;
        }
        d.location = Some(match d.location.take() {
            Some(l) => format!("scene '{s}': {l}"),
            None => format!("scene '{s}'"),
        });
    }
    e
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
    let materials = materials::validate(&spec, file, &mut c);
    let (dr, newton, time_step) = solver::validate(&spec.solver, file, &mut c);
    let Some(mesh) = mesh else {
        // Without a mesh nothing else can be checked.
        c.finish()?;
        unreachable!()
    };
    if mesh.num_cells() == 0 {
        c.push(Diagnostic::new("the mesh has no volume cells (hex8 or tet4)").in_file(file).at("mesh"));
    }
    let element_sets = element_sets::validate(&spec, &mesh, &materials, file, &mut c);
    let mesh_field = match &spec.mesh {
        MeshSpec::File { path, .. } => format!("mesh.path = '{path}'"),
        _ => "mesh".to_string(),
    };
    check_duplicate_cells(&mesh, file, &mesh_field, &mut c);
    let node_sets = node_sets::validate(&spec, &mesh, file, &mut c);
    let (constraints, owner, bc_sets) = boundary::validate(&spec, &node_sets, file, &mut c);
    let loaded_sets = output::reactions(&spec, &node_sets, &bc_sets, file, &mut c);
    let output = output::settings(&spec, file, &mut c);
    let boundary = boundary::resolved(&spec);
    let warnings = boundary::warnings(&spec, &mesh, &owner, file, c.is_empty());
    // Contact.
    let contact =
        spec.contact.as_ref().and_then(|cs| build_contact(cs, &node_sets, &spec, &constraints, &mesh, file, &mut c));
    let mirror = boundary::mirror(&spec, &mesh, &constraints, &owner, file, &mut c);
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
            mesh::FileIds { elements: &es.ids, nodes: &mesh.node_ids },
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
    model.mirror = mirror.map(std::sync::Arc::new);
    if element_sets.iter().all(|es| !es.ids.is_empty()) {
        model.element_ids = element_sets.iter().flat_map(|es| es.ids.iter().copied()).collect();
    }
    model.node_ids = mesh.node_ids.clone();
    let tled = TledParams {
        end_time: spec.solver.end_time.unwrap_or(0.0),
        time_step,
        damping: spec.solver.damping,
        allow_unstable_dt: spec.solver.allow_unstable_dt,
        check_every: spec.solver.check_every,
        history_every: spec.output.history_every,
        mass_scaling: spec.solver.mass_scaling.unwrap_or(1.0),
    };
    limits::check(&model, &spec, &tled, &dr, file)?;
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
        boundary,
        solver: spec.solver.kind,
        hourglass_kappa: spec.solver.hourglass_kappa,
        model,
        tled,
        dr,
        newton,
        output,
        warnings,
        overrides: Vec::new(),
    })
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
                        "model": es.model.name(),
                        "E": es.material.elastic.youngs_modulus, "nu": es.material.elastic.poisson_ratio,
                        "rho": es.material.elastic.density,
                        "mu": es.material.elastic.mu(), "kappa": es.material.elastic.kappa(),
                    }
                })
            })
            .collect();
        let bcs: Vec<_> = self
            .boundary
            .iter()
            .map(|bc| match &bc.displacement {
                None => json!({
                    "name": bc.name, "kind": "fixed", "set": bc.set, "dofs": bc.dofs
                }),
                Some(d) => json!({
                    "name": bc.name, "kind": "displacement", "set": bc.set, "value": d.value,
                    "dofs": bc.dofs, "curve": d.curve.name(), "duration": d.duration,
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
            "solver": {"type": self.solver.name(),
                       "end_time": (self.solver == SolverKind::Tled).then_some(self.tled.end_time),
                       "damping": self.tled.damping,
                       "hourglass_kappa": self.hourglass_kappa},
        });
        if let Some(c) = &self.model.contact {
            v["contact"] = contact_json(c);
        }
        if let Some(m) = &self.model.mirror {
            let axis = ["x", "y", "z"][m.axis];
            v["solver"]["mirror_symmetry"] = json!({
                "axis": axis, "plane_m": m.plane,
                "pairs": m.pairs.len(), "nodes_on_plane": m.on_plane.len(),
            });
        }
        v
    }

    /// The mesh as the model uses it: cells in element-set order, tagged with the set index.
    pub fn model_mesh(&self) -> Mesh {
        let mut m = Mesh { nodes: self.mesh.nodes.clone(), node_sets: self.node_sets.clone(), ..Default::default() };
        for (i, es) in self.element_sets.iter().enumerate() {
            let kind = es.formulation.cell_kind();
            let n = es.conn.len() / kind.nodes_per_cell();
            m.blocks.push(mesh::CellBlock {
                kind,
                conn: es.conn.clone(),
                tags: vec![i as i32; n],
                ids: es.ids.clone(),
            });
        }
        m
    }
}
