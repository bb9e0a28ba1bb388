//! `[materials]`: the material laws.

use super::*;

pub(super) fn material_of(
    name: &str,
    m: &schema::MaterialSpec,
    file: &Path,
    c: &mut Collector,
) -> Option<ElementMaterial> {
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

/// Every `[materials.NAME]`, validated: the element material and its model, by name.
pub(super) fn validate(
    spec: &CaseFile,
    file: &Path,
    c: &mut Collector,
) -> BTreeMap<String, (ElementMaterial, MaterialModel)> {
    let mut materials = BTreeMap::new();
    for (name, m) in &spec.materials {
        if let Some(mat) = material_of(name, m, file, c) {
            materials.insert(name.clone(), (mat, m.model));
        }
    }
    materials
}
