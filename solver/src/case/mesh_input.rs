//! `[mesh]`: the mesh (generated or read), checked for duplicate cells.

use super::*;

pub(super) fn read_mesh(spec: &MeshSpec, file: &Path, c: &mut Collector) -> Option<Mesh> {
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
            if let Some(d) = limits::ellipsoid_cells(*n_core, *n_shell, file) {
                c.push(d);
                ok = false;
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
                let what = match std::fs::metadata(&full) {
                    Ok(m) => format!("not a regular file ({})", crate::io::file_type_name(&m)),
                    Err(_) => "no such file".to_string(),
                };
                c.push(
                    Diagnostic::new(format!("mesh.path = '{path}': {what} ({})", full.display()))
                        .in_file(file)
                        .at("mesh.path"),
                );
                return None;
            }
            let result = mesh::read_by_extension(&full).unwrap_or_else(|why| {
                Err(Diagnostic::new(format!("mesh.path = '{path}': {why}")).in_file(file).at("mesh.path").into())
            });
            match result {
                Ok(mut m) => {
                    if *scale != 1.0 {
                        for x in &mut m.nodes {
                            for v in x.iter_mut() {
                                *v *= scale;
                            }
                        }
                    }
                    if let Some(d) = limits::scaled_coordinates(&m, *scale, file) {
                        c.push(d);
                        return None;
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

/// Two cells with the same node set are a meshing error.
pub(super) fn check_duplicate_cells(mesh: &Mesh, file: &Path, field: &str, c: &mut Collector) {
    let mut seen: HashSet<Vec<usize>> = HashSet::new();
    for b in &mesh.blocks {
        for ci in 0..b.len() {
            let mut k = b.cell(ci).to_vec();
            k.sort_unstable();
            if k.windows(2).any(|w| w[0] == w[1]) {
                c.push(
                    Diagnostic::new(format!("{} repeats a node: {:?}", b.cell_label(ci), mesh.file_nodes(b.cell(ci))))
                        .in_file(file)
                        .at(field),
                );
            } else if !seen.insert(k) {
                c.push(
                    Diagnostic::new(format!(
                        "{} duplicates another cell: {:?}",
                        b.cell_label(ci),
                        mesh.file_nodes(b.cell(ci))
                    ))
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
