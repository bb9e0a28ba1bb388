//! `[contact]`: the slave set and the rigid master surface.

use super::*;

/// Validate `[contact]` and pre-analyse its master surface (every problem names the field).
pub(super) fn build_contact(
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
            let m = mesh::read_by_extension(&full).unwrap_or_else(|why| {
                Err(Diagnostic::new(format!("file = '{name}': {why}")).in_file(file).at("contact.master.file").into())
            });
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
    contact.resolve_initial_penetration = cs.resolve_initial_penetration;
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
