//! `[[element_sets]]`: which cells use which material and formulation.

use super::*;

/// Every `[[element_sets]]` entry, validated against the mesh: each cell in exactly one set, the
/// formulation matching the cells, the material defined.
pub(super) fn validate(
    spec: &CaseFile,
    mesh: &Mesh,
    materials: &BTreeMap<String, (ElementMaterial, MaterialModel)>,
    file: &Path,
    c: &mut Collector,
) -> Vec<ElementSet> {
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
        let mut ids = Vec::new();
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
                            "{} is in element sets '{}' and '{}'",
                            b.cell_label(ci),
                            spec.element_sets[other].name,
                            es.name
                        ))
                        .in_file(file)
                        .at(format!("{field}.cells")),
                    );
                    break;
                }
                assigned[bi][ci] = Some(si);
                conn.extend_from_slice(b.cell(ci));
                if let Some(&id) = b.ids.get(ci) {
                    ids.push(id);
                }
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
                ids,
            });
        }
    }
    let unassigned: usize = assigned.iter().flatten().filter(|a| a.is_none()).count();
    if unassigned > 0 && c.is_empty() {
        c.push(
            Diagnostic::new(format!("{unassigned} cells belong to no element set")).in_file(file).at("element_sets"),
        );
    }
    element_sets
}
