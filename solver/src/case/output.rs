//! `[output]`: the node sets whose reactions are reported, the encoding of the result files
//! and the TLED time series.

use super::*;

use crate::mesh::vtu::VtuFormat;

/// The validated `[output]` settings of the result files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct OutputSettings {
    /// Encoding of every `.vtu` a run writes (`output.format`; binary by default).
    pub format: VtuFormat,
    /// TLED time series interval [steps] (`output.every`; 0: no series).
    pub every: usize,
}

/// `output.format` and `output.every`: a time series is a TLED output (DR iterations are not
/// a time history), so `output.every` with `solver.type = "dr"` is an error.
pub(super) fn settings(spec: &CaseFile, file: &Path, c: &mut Collector) -> OutputSettings {
    let format = match spec.output.format {
        OutputFormat::Ascii => VtuFormat::Ascii,
        OutputFormat::Binary => VtuFormat::Binary,
        OutputFormat::Zlib => VtuFormat::Zlib,
    };
    let every = spec.output.every;
    if every > 0 && spec.solver.kind.is_static() {
        c.push(
            Diagnostic::new(format!(
                "output.every = {every}: a time series (result_NNNN.vtu, result.pvd) is written by TLED runs; solver.type = \"{}\" writes its final state only",
                spec.solver.kind.name()
            ))
            .in_file(file)
            .at("output.every")
            .hint("remove output.every (or set it to 0) for this case or scene"),
        );
    }
    OutputSettings { format, every }
}

/// The node sets whose reactions are reported (`output.reactions`, default: every set with a
/// boundary condition).
pub(super) fn reactions(
    spec: &CaseFile,
    node_sets: &BTreeMap<String, Vec<usize>>,
    bc_sets: &[String],
    file: &Path,
    c: &mut Collector,
) -> Vec<LoadedSet> {
    let mut reaction_sets = spec.output.reactions.clone().unwrap_or_else(|| {
        let mut v = bc_sets.to_vec();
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
    loaded_sets
}
