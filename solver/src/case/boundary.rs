//! `[boundary]`: the prescribed DOFs, their values and curves; open rigid-body modes.

use super::*;

/// DR: the pseudo duration of a curve given without one: the longest duration given (so that it
/// ends with the others, at iteration `solver.load_iterations`), or 1.
pub(super) fn dr_pseudo_duration(spec: &CaseFile) -> f64 {
    spec.boundary
        .values()
        .filter_map(|b| match b {
            BoundarySpec::Displacement { duration: Some(t), .. } if *t > 0.0 && t.is_finite() => Some(*t),
            _ => None,
        })
        .fold(None, |m: Option<f64>, t| Some(m.map_or(t, |m| m.max(t))))
        .unwrap_or(1.0)
}

/// The rigid-body modes (translations along, rotations about x, y, z) the prescribed DOFs leave
/// free: the null space of Σ r rᵀ over the prescribed DOFs, r the six modes' values at the DOF
/// (rotations about the centroid, scaled by the bounding-box diagonal).
pub fn open_rigid_modes(nodes: &[[f64; 3]], prescribed: impl IntoIterator<Item = (usize, usize)>) -> Vec<String> {
    let n = nodes.len().max(1) as f64;
    let mut c = [0.0; 3];
    for x in nodes {
        for d in 0..3 {
            c[d] += x[d] / n;
        }
    }
    let (lo, hi) = crate::mesh::bounds(nodes);
    let len = (0..3).map(|d| (hi[d] - lo[d]).powi(2)).sum::<f64>().sqrt().max(f64::MIN_POSITIVE);
    let mut a = nalgebra::Matrix6::<f64>::zeros();
    let mut count = 0usize;
    for (node, d) in prescribed {
        let y: [f64; 3] = std::array::from_fn(|k| (nodes[node][k] - c[k]) / len);
        // (e_a × y)_d for a = x, y, z
        let rot = [[0.0, -y[2], y[1]], [y[2], 0.0, -y[0]], [-y[1], y[0], 0.0]];
        let mut r = nalgebra::Vector6::<f64>::zeros();
        r[d] = 1.0;
        for k in 0..3 {
            r[3 + k] = rot[k][d];
        }
        a += r * r.transpose();
        count += 1;
    }
    let eig = nalgebra::SymmetricEigen::new(a);
    let names = [
        "translation along x",
        "translation along y",
        "translation along z",
        "rotation about x",
        "rotation about y",
        "rotation about z",
    ];
    let threshold = 1e-10 * (count.max(1) as f64);
    let mut open = Vec::new();
    for (i, &l) in eig.eigenvalues.iter().enumerate() {
        if l > threshold {
            continue;
        }
        let v = eig.eigenvectors.column(i);
        let parts: Vec<&str> = (0..6).filter(|&k| v[k].abs() > 0.1).map(|k| names[k]).collect();
        open.push(parts.join(" + "));
    }
    open.sort();
    open
}

/// The prescribed DOFs of every `[boundary.NAME]`, validated: the constraints, which condition
/// owns each (node, DOF), and the node sets that carry a condition.
pub(super) fn validate(
    spec: &CaseFile,
    node_sets: &BTreeMap<String, Vec<usize>>,
    file: &Path,
    c: &mut Collector,
) -> (Constraints, BTreeMap<(usize, usize), String>, Vec<String>) {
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
                let dropped: Vec<&str> = (0..3)
                    .filter(|&d| value[d] != 0.0 && !dofs.iter().any(|a| a.index() == d))
                    .map(|d| ["x", "y", "z"][d])
                    .collect();
                if !dropped.is_empty() {
                    c.push(
                        Diagnostic::new(format!(
                            "value = {value:?} has a non-zero {} component, but dofs = {:?} leaves it free",
                            dropped.join(", "),
                            dofs.iter().map(|a| ["x", "y", "z"][a.index()]).collect::<Vec<_>>()
                        ))
                        .in_file(file)
                        .at(format!("{field}.value"))
                        .hint("add the component to dofs, or set it to 0"),
                    );
                }
                let dr = spec.solver.kind.is_static();
                let curve = match (curve, duration) {
                    (CurveKind::Constant, None) => Some(Curve::Constant),
                    (CurveKind::Constant, Some(t)) => {
                        c.push(
                            Diagnostic::new(format!(
                                "duration = {t} with curve = \"constant\": a constant curve applies the whole value from the start and has no duration"
                            ))
                            .in_file(file)
                            .at(format!("{field}.duration"))
                            .hint("to ramp the load, use curve = \"smooth345\" or \"linear\"; else remove duration"),
                        );
                        None
                    }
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
                    // DR: the load is given in iterations (solver.load_iterations); a curve
                    // without a duration spans all of them (see `dr_pseudo_duration`).
                    (k, None) if dr => Some(match k {
                        CurveKind::Smooth345 => Curve::Smooth345 { duration: dr_pseudo_duration(spec) },
                        _ => Curve::Linear { duration: dr_pseudo_duration(spec) },
                    }),
                    (_, None) => {
                        c.push(
                            Diagnostic::new(format!("curve = \"{}\" needs a duration [s]", curve.name()))
                                .in_file(file)
                                .at(format!("{field}.duration"))
                                .hint("under solver.type = \"dr\" the load is given in iterations (solver.load_iterations) instead"),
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
    (constraints, owner, bc_sets)
}

/// The boundary conditions as given, by name (for the problem description).
pub(super) fn resolved(spec: &CaseFile) -> Vec<BoundaryCondition> {
    spec.boundary
        .iter()
        .map(|(name, bc)| match bc {
            BoundarySpec::Fixed { set, dofs } => BoundaryCondition {
                name: name.clone(),
                set: set.clone(),
                dofs: dofs.iter().map(|a| a.index()).collect(),
                displacement: None,
            },
            BoundarySpec::Displacement { set, value, dofs, curve, duration } => BoundaryCondition {
                name: name.clone(),
                set: set.clone(),
                dofs: dofs.iter().map(|a| a.index()).collect(),
                displacement: Some(PrescribedDisplacement { value: *value, curve: *curve, duration: *duration }),
            },
        })
        .collect()
}

/// What is suspicious but not wrong: rigid-body modes the prescribed DOFs leave free (only when
/// the case is otherwise valid, `valid`), a constant displacement under DR.
pub(super) fn warnings(
    spec: &CaseFile,
    mesh: &Mesh,
    owner: &BTreeMap<(usize, usize), String>,
    file: &Path,
    valid: bool,
) -> Vec<String> {
    // Rigid-body modes left open by the boundary conditions.
    let mut warnings = Vec::new();
    let open = open_rigid_modes(&mesh.nodes, owner.keys().copied());
    if !open.is_empty() && valid {
        let held = if spec.contact.is_some() { " unless the contact holds it" } else { "" };
        warnings.push(format!(
            "{}: the boundary conditions leave {} rigid-body mode{} free ({}): the body can move without strain{held}",
            file.display(),
            open.len(),
            if open.len() == 1 { "" } else { "s" },
            open.join("; ")
        ));
    }
    for (bname, bc) in &spec.boundary {
        if let BoundarySpec::Displacement { curve: CurveKind::Constant, value, .. } = bc {
            if spec.solver.kind == SolverKind::Dr && value.iter().any(|v| *v != 0.0) {
                warnings.push(format!(
                    "{}: boundary.{bname}: curve = \"constant\" under dynamic relaxation applies the whole displacement at the first iteration (smooth345 or linear ramp it over solver.load_iterations)",
                    file.display()
                ));
            }
        }
    }
    warnings
}

/// `solver.mirror_symmetry`: the mirror pairing of the mesh's nodes, checked against the
/// prescribed displacements (each one's image must carry the mirrored value on the same curve:
/// u_n → −u_n across the plane, the other components equal) and against contact (not
/// supported together). Errors name the node, its coordinates and the condition.
pub(super) fn mirror(
    spec: &CaseFile,
    mesh: &Mesh,
    constraints: &Constraints,
    owner: &BTreeMap<(usize, usize), String>,
    file: &Path,
    c: &mut Collector,
) -> Option<crate::model::Mirror> {
    let axis = spec.solver.mirror_symmetry?;
    let (n, name) = (axis.index(), ["x", "y", "z"][axis.index()]);
    let field = "solver.mirror_symmetry";
    if spec.contact.is_some() {
        c.push(
            Diagnostic::new(format!("{field} = \"{name}\" is not supported together with [contact]"))
                .in_file(file)
                .at(field)
                .hint("remove solver.mirror_symmetry"),
        );
        return None;
    }
    let m = match crate::model::Mirror::new(&mesh.nodes, n) {
        Ok(m) => m,
        Err(a) => {
            let x = mesh.nodes[a];
            let (lo, hi) = mesh.bounds();
            c.push(
                Diagnostic::new(format!(
                    "{field} = \"{name}\": {} at ({:.6e}, {:.6e}, {:.6e}) m has no mirror image about the mesh's mid-plane {name} = {:.6e} m: the mesh is not mirror-symmetric",
                    mesh.node_label(a), x[0], x[1], x[2], 0.5 * (lo[n] + hi[n])
                ))
                .in_file(file)
                .at(field)
                .hint("remove solver.mirror_symmetry, or use a mesh that is its own mirror image"),
            );
            return None;
        }
    };
    let given: BTreeMap<(usize, usize), (f64, crate::model::Curve)> = (0..constraints.len())
        .map(|k| {
            ((constraints.node[k] as usize, constraints.dof[k] as usize), (constraints.value[k], constraints.curve[k]))
        })
        .collect();
    for (&(a, d), &(v, curve)) in &given {
        let b = m.image[a] as usize;
        let want = if d == n { -v } else { v };
        let ok = match given.get(&(b, d)) {
            Some(&(w, cw)) => w == want && cw == curve,
            None => false,
        };
        if !ok {
            let bc = owner.get(&(a, d)).map(String::as_str).unwrap_or("?");
            c.push(
                Diagnostic::new(format!(
                    "{field} = \"{name}\": boundary.{bc} prescribes u_{c} = {v:e} m at {}, but its mirror image ({}) does not carry u_{c} = {want:e} m on the same curve: the load is not mirror-symmetric",
                    mesh.node_label(a),
                    mesh.node_label(b),
                    c = ["x", "y", "z"][d]
                ))
                .in_file(file)
                .at(field)
                .hint("remove solver.mirror_symmetry, or make the prescribed displacements mirror-symmetric"),
            );
            return None;
        }
    }
    Some(m)
}
