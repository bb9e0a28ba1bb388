//! `[node_sets]`: nodes by plane, box, mesh set, id list or nearest point.

use super::*;

pub(super) fn select_nodes(
    name: &str,
    s: &NodeSetSpec,
    mesh: &Mesh,
    file: &Path,
    c: &mut Collector,
) -> Option<Vec<usize>> {
    let field = format!("node_sets.{name}");
    if s.plane.is_none() && s.bbox.is_none() && s.mesh_set.is_none() && s.ids.is_none() && s.nearest.is_none() {
        c.push(
            Diagnostic::new("a node set needs at least one of `plane`, `box`, `mesh_set`, `ids`, `nearest`")
                .in_file(file)
                .at(field),
        );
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
    if let Some(p) = s.nearest {
        return nearest_node(&field, p, tol, s, mesh, file, c).map(|n| vec![n]);
    }
    let mut keep: Vec<bool> = vec![true; mesh.num_nodes()];
    if let Some(ids) = &s.ids {
        let n = mesh.num_nodes();
        let bad: Vec<usize> = ids.iter().copied().filter(|&i| i >= n).collect();
        if !bad.is_empty() || ids.is_empty() {
            c.push(
                Diagnostic::new(if ids.is_empty() {
                    "ids = [] selects no node".to_string()
                } else {
                    format!("ids = {bad:?}: no such node (the mesh has nodes 0 .. {})", n.saturating_sub(1))
                })
                .in_file(file)
                .at(format!("{field}.ids")),
            );
            return None;
        }
        let mut member = vec![false; n];
        for &i in ids {
            member[i] = true;
        }
        for (k, m) in keep.iter_mut().zip(member) {
            *k &= m;
        }
    }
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

/// `nearest = [x, y, z]`: the node closest to the point, which must lie within `tol` of it.
pub(super) fn nearest_node(
    field: &str,
    p: [f64; 3],
    tol: f64,
    s: &NodeSetSpec,
    mesh: &Mesh,
    file: &Path,
    c: &mut Collector,
) -> Option<usize> {
    if s.plane.is_some() || s.bbox.is_some() || s.mesh_set.is_some() || s.ids.is_some() {
        c.push(
            Diagnostic::new("`nearest` selects one node and is not combined with `plane`, `box`, `mesh_set` or `ids`")
                .in_file(file)
                .at(format!("{field}.nearest")),
        );
        return None;
    }
    if p.iter().any(|x| !x.is_finite()) {
        c.push(Diagnostic::new(format!("nearest = {p:?} is not finite")).in_file(file).at(format!("{field}.nearest")));
        return None;
    }
    let dist = |x: &[f64; 3]| (0..3).map(|d| (x[d] - p[d]).powi(2)).sum::<f64>().sqrt();
    let (best, d) = mesh.nodes.iter().enumerate().map(|(i, x)| (i, dist(x))).min_by(|a, b| a.1.total_cmp(&b.1))?;
    if d > tol {
        c.push(
            Diagnostic::new(format!(
                "nearest = {p:?}: the closest node, {best} at {:?}, is {d:.3e} m away, beyond the tolerance {tol:.3e} m",
                mesh.nodes[best]
            ))
            .in_file(file)
            .at(format!("{field}.nearest"))
            .hint("give the node's coordinates, or a larger tolerance"),
        );
        return None;
    }
    Some(best)
}

/// Every `[node_sets.NAME]`, resolved on the mesh.
pub(super) fn validate(spec: &CaseFile, mesh: &Mesh, file: &Path, c: &mut Collector) -> BTreeMap<String, Vec<usize>> {
    let mut node_sets = BTreeMap::new();
    for (name, ns) in &spec.node_sets {
        if let Some(nodes) = select_nodes(name, ns, mesh, file, c) {
            node_sets.insert(name.clone(), nodes);
        }
    }
    node_sets
}
