//! `[output]`: the node sets whose reactions are reported.

use super::*;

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
