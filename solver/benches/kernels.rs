//! Micro-benchmarks of the per-element force kernels (`cargo bench -p tled --bench kernels`):
//! one element pass of each formulation on a 12³ block (tets: 6 per hex), on one thread.
//! Items are elements, so divan's throughput is elements per second.

use tled::element::Formulation;

fn main() {
    divan::main();
}

const NAMES: [&str; 5] = ["hex8_ui", "hex8_full", "tet4", "tet4_anp", "tet4_ianp"];

#[divan::bench(args = NAMES)]
fn element_pass(bencher: divan::Bencher, name: &str) {
    let (_, formulation) = *Formulation::ALL.iter().find(|(n, _)| *n == name).expect("known formulation");
    let model = tled::bench::formulation_model(formulation, 12);
    let u: Vec<[f64; 3]> =
        model.nodes.iter().map(|x| [0.01 * x[2] * x[1], -0.005 * x[0], -0.02 * x[2] * x[2]]).collect();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("thread pool");
    let mut ws = model.workspace();
    if !model.averages.is_empty() {
        model.nodal_averages_into(&u, &mut ws.average_values, &mut ws.average_nodal);
    }
    let nodal = ws.average_nodal.first().cloned().unwrap_or_default();
    let block = &model.blocks[0];
    bencher
        .counter(divan::counter::ItemsCount::new(block.len()))
        .bench_local(|| pool.install(|| block.forces_into(&u, &nodal, &mut ws.slots, &mut ws.chunk_checks[0])));
}
