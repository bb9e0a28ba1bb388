//! `tled bench`: ns per element-step of each formulation's force kernel, of the per-step passes
//! around it (nodal averaging, per-node gather), of the whole TLED step and of a DR iteration, on
//! structured blocks (tets: each hex split into 6), for several thread counts side by side in one
//! run; and `tled bench --backend gpu`, the CPU against the GPU backend.

use std::time::Instant;

use serde_json::json;

use crate::element::{Block, Formulation, MaterialLaw, MaterialSpec};
use crate::integrator::tled::{self, TimeStep, TledParams};
use crate::material::{Elastic, NeoHookean};
use crate::mesh::generate::{box_hex8, hex_to_tet};
use crate::model::{Constraints, Curve, Model};

/// Largest `--cells` (n³ hexes; 6 n³ tets): 128³ = 2.1 M hexes, 12.6 M tets, about 3 GB.
pub const MAX_CELLS: usize = 128;
/// Largest `--steps` and `--repeats` (the DR run preallocates its history per iteration).
pub const MAX_STEPS: usize = 1_000_000;
pub const MAX_REPEATS: usize = 1000;

/// What `tled bench` measures: formulations × block sizes × thread counts.
#[derive(Debug, Clone)]
pub struct BenchConfig {
    pub formulations: Vec<Formulation>,
    /// Cells per edge of each block (n³ hexes).
    pub cells: Vec<usize>,
    /// Cells per edge for the tet formulations (6 n³ tets); empty: `cells`.
    pub tet_cells: Vec<usize>,
    pub steps: usize,
    pub threads: Vec<usize>,
    pub repeats: usize,
}

impl BenchConfig {
    /// Check every setting before any work, naming the flag and the value.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.formulations.is_empty() {
            return Err("--formulation: no formulation given".into());
        }
        if self.cells.is_empty() {
            return Err("--cells: no size given".into());
        }
        for (flag, sizes) in [("--cells", &self.cells), ("--tet-cells", &self.tet_cells)] {
            for &n in sizes {
                if n == 0 || n > MAX_CELLS {
                    return Err(format!(
                        "{flag} {n}: must be between 1 and {MAX_CELLS} (n³ hexes; 6 n³ tets for the tet formulations)"
                    ));
                }
            }
        }
        if self.steps == 0 || self.steps > MAX_STEPS {
            return Err(format!("--steps {}: must be between 1 and {MAX_STEPS}", self.steps));
        }
        if self.repeats == 0 || self.repeats > MAX_REPEATS {
            return Err(format!("--repeats {}: must be between 1 and {MAX_REPEATS}", self.repeats));
        }
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        if self.threads.is_empty() {
            return Err("--threads: no thread count given".into());
        }
        for &t in &self.threads {
            if t == 0 || t > 4 * cores {
                return Err(format!("--threads {t}: must be between 1 and {} (4 × the {cores} cores)", 4 * cores));
            }
        }
        Ok(())
    }
}

/// Parse a comma-separated list of formulation names, naming an unknown one.
pub fn parse_formulations(names: &[String]) -> std::result::Result<Vec<Formulation>, String> {
    names
        .iter()
        .map(|n| {
            Formulation::ALL.iter().find(|(name, _)| name == n).map(|&(_, f)| f).ok_or_else(|| {
                let known: Vec<&str> = Formulation::ALL.iter().map(|(name, _)| *name).collect();
                format!("--formulation {n}: unknown formulation (known: {})", known.join(", "))
            })
        })
        .collect()
}

/// A block of n³ hex8 (0.1 m cube of brain-like tissue), bottom fixed, top pushed down 1 cm.
pub fn block_model(n: usize) -> Model {
    formulation_model(Formulation::Hex8Ui, n)
}

/// The n³ block for `formulation` (hexes, or each hex split into 6 tets), bottom fixed, top
/// pushed down 1 cm, neo-Hookean ν = 0.49, κ_HG = 0.075 for hex8_ui.
pub fn formulation_model(formulation: Formulation, n: usize) -> Model {
    let hexes = box_hex8([0.0; 3], [0.1, 0.1, 0.1], [n, n, n]);
    let mesh = match formulation.cell_kind() {
        crate::mesh::CellKind::Hex8 => hexes,
        crate::mesh::CellKind::Tet4 => hex_to_tet(&hexes),
    };
    let elastic = Elastic { youngs_modulus: 3000.0, poisson_ratio: 0.49, density: 1000.0 };
    let material = MaterialSpec { law: MaterialLaw::NeoHookean(NeoHookean::from_elastic(&elastic)), elastic };
    let block = Block::from_mesh(formulation, "block", &mesh, material, 0.075).expect("valid block");
    let mut cons = Constraints::default();
    for (i, x) in mesh.nodes.iter().enumerate() {
        if x[2] == 0.0 {
            for d in 0..3 {
                cons.push(i, d, 0.0, Curve::Constant);
            }
        } else if (x[2] - 0.1).abs() < 1e-12 {
            cons.push(i, 2, -0.01, Curve::Smooth345 { duration: 1.0 });
        }
    }
    Model::new(mesh.nodes, vec![block], cons, vec![])
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Median over `repeats` of the ns per element of `steps` calls of `f`.
fn time_ns(repeats: usize, steps: usize, elements: usize, mut f: impl FnMut()) -> f64 {
    let mut samples = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let t0 = Instant::now();
        for _ in 0..steps {
            f();
        }
        samples.push(t0.elapsed().as_secs_f64() * 1e9 / (steps * elements) as f64);
    }
    median(samples)
}

/// Bytes a whole step streams per element, estimated from the layout: the force pass reads the
/// connectivity and precomputed data and writes one 3-vector slot per element node; the gather
/// reads the slots and the incidence list and writes f; the integrator reads and writes about
/// five 3-vectors and one scalar per node (u, u_prev, f, the constraints' masks, mass). The
/// gathered u is counted once per node (it is reused from cache across the element's neighbours).
fn bytes_per_element_step(model: &Model) -> (f64, f64) {
    let b = &model.blocks[0];
    let ne = model.num_elements() as f64;
    let nn = model.num_nodes() as f64;
    let slots = 24.0 * b.nodes_per_element() as f64;
    let kernel = b.bytes_per_element() as f64 + slots + 24.0 * nn / ne;
    let per_node = 5.0 * 24.0 + 8.0;
    let step = kernel + slots + 4.0 * b.nodes_per_element() as f64 + per_node * nn / ne;
    (kernel, step)
}

/// One row: a formulation on an n³ block with `threads` threads.
fn measure(
    model: &Model,
    formulation: Formulation,
    n: usize,
    threads: usize,
    steps: usize,
    repeats: usize,
) -> serde_json::Value {
    let ne = model.num_elements();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("thread pool");
    // A smooth non-trivial displacement field for the pass timings.
    let u: Vec<[f64; 3]> =
        model.nodes.iter().map(|x| [0.01 * x[2] * x[1], -0.005 * x[0], -0.02 * x[2] * x[2]]).collect();
    pool.install(|| {
        let mut ws = model.workspace();
        let mut f = vec![[0.0; 3]; model.num_nodes()];
        let averaged = !model.averages.is_empty();
        let average_ns = averaged.then(|| {
            time_ns(repeats, steps, ne, || model.nodal_averages_into(&u, &mut ws.average_values, &mut ws.average_nodal))
        });
        let b = &model.blocks[0];
        let nodal = if averaged { ws.average_nodal[0].clone() } else { Vec::new() };
        let mut kernel = || {
            std::hint::black_box(b.forces_into(&u, &nodal, &mut ws.slots, &mut ws.chunk_checks[0]));
        };
        let kernel_ns = time_ns(repeats, steps, ne, &mut kernel);
        // The portable (SSE2) build of the same kernel, side by side.
        crate::element::set_wide_vectors(false);
        let kernel_portable_ns = time_ns(repeats, steps, ne, &mut kernel);
        crate::element::set_wide_vectors(true);
        let gather_ns = time_ns(repeats, steps, ne, || model.gather_into(&ws.slots, &mut f));
        let forces_ns = time_ns(repeats, steps, ne, || {
            std::hint::black_box(model.internal_forces_into(&u, &mut ws, &mut f));
        });
        let energy_ns = time_ns(repeats, 1, ne, || {
            std::hint::black_box(model.energies_with(&u, &mut ws));
        });
        let (dt_cr, _) = model.critical_dt();
        let tled_step = || {
            let params = TledParams {
                end_time: 0.9 * dt_cr * steps as f64,
                time_step: TimeStep::Safety(0.9),
                ..Default::default()
            };
            tled::run(model, &params, None).expect("bench run is stable").ns_per_element_step
        };
        crate::element::set_wide_vectors(false);
        let step_portable_ns = median((0..repeats).map(|_| tled_step()).collect());
        crate::element::set_wide_vectors(true);
        let step_ns = median((0..repeats).map(|_| tled_step()).collect());
        let dr_ns = median(
            (0..repeats)
                .map(|_| {
                    // tolerance 0: never converges, so every run does `steps` iterations.
                    let params =
                        crate::integrator::dr::DrParams { max_iterations: steps, tolerance: 0.0, ..Default::default() };
                    let r = crate::integrator::dr::run(model, &params, None).expect("bench DR run is stable");
                    r.wall_seconds * 1e9 / (r.iterations.max(1) as f64 * ne as f64)
                })
                .collect(),
        );
        let (kernel_bytes, step_bytes) = bytes_per_element_step(model);
        json!({
            "formulation": formulation.name(), "cells": n, "elements": ne, "nodes": model.num_nodes(),
            "threads": threads,
            "wide_vectors": crate::element::wide_vectors(),
            "kernel_ns_per_element_step": kernel_ns,
            "kernel_portable_ns_per_element_step": kernel_portable_ns,
            "average_ns_per_element_step": average_ns,
            "gather_ns_per_element_step": gather_ns,
            "internal_forces_ns_per_element_step": forces_ns,
            "energy_ns_per_element": energy_ns,
            "tled_step_ns_per_element_step": step_ns,
            "tled_step_portable_ns_per_element_step": step_portable_ns,
            "dr_iteration_ns_per_element_step": dr_ns,
            "dr_over_tled": dr_ns / step_ns,
            "kernel_bytes_per_element_step": kernel_bytes,
            "step_bytes_per_element_step": step_bytes,
            "kernel_gb_per_s": kernel_bytes / kernel_ns,
            "step_gb_per_s": step_bytes / step_ns,
        })
    })
}

/// Time every formulation × size × thread count (medians of `repeats` samples of `steps` steps
/// each); returns the table as JSON.
pub fn run(cfg: &BenchConfig) -> serde_json::Value {
    let load_before = load_average();
    let mut rows = Vec::new();
    for &f in &cfg.formulations {
        let tets = f.cell_kind() == crate::mesh::CellKind::Tet4 && !cfg.tet_cells.is_empty();
        for &n in if tets { &cfg.tet_cells } else { &cfg.cells } {
            let model = formulation_model(f, n);
            for &t in &cfg.threads {
                rows.push(measure(&model, f, n, t, cfg.steps, cfg.repeats));
            }
        }
    }
    json!({
        "benchmark": "element force kernels, per-step passes, whole TLED step and DR iteration; neo-Hookean, f64",
        "model": "0.1 m cube, n³ hex8 (tets: 6 per hex), bottom fixed, top pushed 1 cm; ν = 0.49, κ_HG = 0.075",
        "steps_per_sample": cfg.steps, "repeats": cfg.repeats, "statistic": "median",
        "machine": crate::run::machine(), "date": crate::run::timestamp(),
        "load_average_1min": {"before": load_before, "after": load_average()},
        "rows": rows,
    })
}

/// The 1-minute load average (Linux), to flag timings taken on a busy machine.
fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg").ok()?.split_whitespace().next()?.parse().ok()
}

/// The project's 2-thread whole-step target for a formulation at about `elements` elements
/// [ns per element-step], and the C++ TLED peer's one-thread f32 figure measured on this machine
/// class (the issue that set the targets), where there is one.
pub fn target_and_peer(formulation: Formulation, elements: usize) -> (Option<f64>, Option<&'static str>) {
    match formulation {
        Formulation::Hex8Ui if elements <= 50_000 => (Some(25.0), Some("295")),
        Formulation::Hex8Ui => (Some(35.0), Some("332–444")),
        Formulation::Hex8Full => (Some(100.0), None),
        Formulation::Tet4 => (Some(10.0), Some("119")),
        Formulation::Tet4Anp | Formulation::Tet4Ianp => (Some(15.0), Some("191")),
        // the new elements: hex8_ps at most 1.5× hex8_ui's cost, tet4_vanp ANP's target
        Formulation::Hex8Ps if elements <= 50_000 => (Some(1.5 * 25.0), None),
        Formulation::Hex8Ps => (Some(1.5 * 35.0), None),
        Formulation::Tet4Vanp => (Some(15.0), None),
    }
}

/// Per formulation and size, the targets that need two rows (1 and 2 threads): the 2-thread
/// TLED step against its target, the 1 → 2 thread speed-up (≥ 1.8) and DR iteration / TLED step
/// (≤ 1.15), each "met" or "missed".
fn target_summary(table: &serde_json::Value) -> String {
    let rows: Vec<&serde_json::Value> = table["rows"].as_array().map(|r| r.iter().collect()).unwrap_or_default();
    let find = |f: &str, n: u64, t: u64| {
        rows.iter()
            .find(|r| r["formulation"] == f && r["cells"].as_u64() == Some(n) && r["threads"].as_u64() == Some(t))
    };
    let verdict = |ok: bool| if ok { "met" } else { "missed" };
    let mut s = String::from(
        "\n## Targets (2 threads)\n\n| formulation | elements | TLED step [ns] | target [ns] | | speed-up 1 → 2 threads (≥ 1.8) | | DR/TLED (≤ 1.15) | |\n| --- | ---: | ---: | ---: | --- | ---: | --- | ---: | --- |\n",
    );
    let mut seen = Vec::new();
    for r in &rows {
        let (Some(f), Some(n)) = (r["formulation"].as_str(), r["cells"].as_u64()) else { continue };
        if seen.contains(&(f, n)) {
            continue;
        }
        seen.push((f, n));
        let Some(two) = find(f, n, 2) else { continue };
        let step2 = two["tled_step_ns_per_element_step"].as_f64().unwrap_or(f64::NAN);
        let elements = two["elements"].as_u64().unwrap_or(0);
        let target = parse_formulations(&[f.to_string()])
            .ok()
            .and_then(|v| v.first().copied())
            .and_then(|form| target_and_peer(form, elements as usize).0);
        let speedup =
            find(f, n, 1).and_then(|one| one["tled_step_ns_per_element_step"].as_f64()).map(|one| one / step2);
        let dr = two["dr_over_tled"].as_f64().unwrap_or(f64::NAN);
        s.push_str(&format!(
            "| {f} | {elements} | {step2:.1} | {} | {} | {} | {} | {dr:.2} | {} |\n",
            target.map_or("–".into(), |t| format!("{t:.1}")),
            target.map_or("–", |t| verdict(step2 <= t)),
            speedup.map_or("–".into(), |x| format!("{x:.2}")),
            speedup.map_or("–", |x| verdict(x >= 1.8)),
            verdict(dr <= 1.15),
        ));
    }
    s
}

/// The table as Markdown (reports/bench.md).
pub fn markdown(table: &serde_json::Value) -> String {
    let f = |v: &serde_json::Value| v.as_f64().map_or("–".to_string(), |x| format!("{x:.1}"));
    let m = &table["machine"];
    let mut s = String::new();
    s.push_str("# tled bench\n\n");
    s.push_str(&format!(
        "{}. {}. Machine: {} ({} logical CPUs), {}. Medians of {} samples of {} steps each; ns per element-step.\n\n",
        table["benchmark"].as_str().unwrap_or(""),
        table["model"].as_str().unwrap_or(""),
        m["cpu"].as_str().unwrap_or(""),
        m["logical_cpus"],
        table["date"].as_str().unwrap_or(""),
        table["repeats"],
        table["steps_per_sample"],
    ));
    let load = &table["load_average_1min"];
    if let (Some(a), Some(b)) = (load["before"].as_f64(), load["after"].as_f64()) {
        s.push_str(&format!(
            "1-minute load average {a:.1} before and {b:.1} after the run on {} logical CPUs{}.\n\n",
            m["logical_cpus"],
            if a.max(b) > m["logical_cpus"].as_f64().unwrap_or(1.0) {
                ": the machine was busy with other work, so these timings are inflated and noisy; compare only ratios within a row"
            } else {
                ""
            }
        ));
    }
    s.push_str(
        "Kernel (portable): the same kernel built for the portable x86-64 target (SSE2, the build before \
                the wide-vector dispatch); kernel: the AVX2 build the solver dispatches to where the CPU has it \
                (bit-identical results). ",
    );
    s.push_str("Columns: the force kernel (element pass only), the nodal averaging pass (ANP/IANP), the per-node gather, \
                the whole internal-force evaluation, the whole TLED step (integrator, constraints, energies at the check \
                interval), a DR iteration, and the bytes a step streams per element (estimated from the layout) with the \
                implied bandwidth.\n\n");
    s.push_str("| formulation | cells | elements | threads | kernel (portable) | kernel | averaging | gather | forces | TLED step (portable) | TLED step | DR iteration | DR/TLED | B/element-step | GB/s (step) | target (2 threads) | peer |\n");
    s.push_str("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n");
    for r in table["rows"].as_array().into_iter().flatten() {
        let formulation = parse_formulations(&[r["formulation"].as_str().unwrap_or("").to_string()]).ok();
        let (target, peer) = formulation
            .and_then(|f| f.first().copied())
            .map_or((None, None), |f| target_and_peer(f, r["elements"].as_u64().unwrap_or(0) as usize));
        s.push_str(&format!(
            "| {} | {}³ | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.2} | {:.0} | {:.1} | {} | {} |\n",
            r["formulation"].as_str().unwrap_or(""),
            r["cells"],
            r["elements"],
            r["threads"],
            f(&r["kernel_portable_ns_per_element_step"]),
            f(&r["kernel_ns_per_element_step"]),
            f(&r["average_ns_per_element_step"]),
            f(&r["gather_ns_per_element_step"]),
            f(&r["internal_forces_ns_per_element_step"]),
            f(&r["tled_step_portable_ns_per_element_step"]),
            f(&r["tled_step_ns_per_element_step"]),
            f(&r["dr_iteration_ns_per_element_step"]),
            r["dr_over_tled"].as_f64().unwrap_or(f64::NAN),
            r["step_bytes_per_element_step"].as_f64().unwrap_or(f64::NAN),
            r["step_gb_per_s"].as_f64().unwrap_or(f64::NAN),
            target.map_or("–".to_string(), |t| format!("{t:.0}")),
            peer.unwrap_or("–"),
        ));
    }
    s.push_str(&target_summary(table));
    s
}

/// One `tled bench --backend gpu` row: the same model and iteration count on the CPU (f64, all
/// threads) and on the GPU backend (f32), in the same run.
#[cfg(feature = "gpu")]
fn gpu_row(
    gpu: &crate::gpu::Gpu,
    name: &str,
    model: &Model,
    solver: Solver,
    iterations: usize,
    repeats: usize,
) -> serde_json::Value {
    let ne = model.num_elements();
    if let Some(why) = crate::gpu::unsupported(model) {
        return json!({"case": name, "elements": ne, "nodes": model.num_nodes(), "gpu_refused": why});
    }
    // Returns (ms per iteration, ns per element-iteration) of one run's loop.
    let time = |on_gpu: bool| -> std::result::Result<(f64, f64), String> {
        let (secs, iters) = match &solver {
            Solver::Tled(p) => {
                let (dt0, _, _) = tled::choose_dt(model, p).map_err(|e| e.to_string())?;
                let params = TledParams { end_time: dt0 * iterations as f64, ..p.clone() };
                let r = if on_gpu {
                    crate::gpu::tled_run(gpu, model, &params, None)
                } else {
                    tled::run(model, &params, None)
                }
                .map_err(|e| e.to_string())?;
                (r.wall_seconds, r.steps)
            }
            Solver::Dr(p) => {
                let params = crate::integrator::dr::DrParams { max_iterations: iterations, ..p.clone() };
                let r = if on_gpu {
                    crate::gpu::dr_run(gpu, model, &params, None)
                } else {
                    crate::integrator::dr::run(model, &params, None)
                }
                .map_err(|e| e.to_string())?;
                (r.wall_seconds, r.iterations)
            }
        };
        Ok((secs * 1e3 / iters as f64, secs * 1e9 / (iters as f64 * ne as f64)))
    };
    let mut cpu = Vec::new();
    let mut dev = Vec::new();
    for _ in 0..repeats {
        match (time(false), time(true)) {
            (Ok(c), Ok(g)) => {
                cpu.push(c);
                dev.push(g);
            }
            (Err(e), _) | (_, Err(e)) => return json!({"case": name, "elements": ne, "error": e}),
        }
    }
    let med = |v: &[(f64, f64)], k: usize| median(v.iter().map(|x| if k == 0 { x.0 } else { x.1 }).collect());
    json!({
        "case": name, "solver": match solver { Solver::Tled(_) => "tled", Solver::Dr(_) => "dr" },
        "elements": ne, "nodes": model.num_nodes(), "iterations": iterations,
        "cpu_ms_per_iteration": med(&cpu, 0), "cpu_ns_per_element_step": med(&cpu, 1),
        "gpu_ms_per_iteration": med(&dev, 0), "gpu_ns_per_element_step": med(&dev, 1),
    })
}

#[cfg(feature = "gpu")]
enum Solver {
    Tled(TledParams),
    Dr(crate::integrator::dr::DrParams),
}

/// `tled bench --backend gpu`: for each case (its own solver and parameters) and for the n³
/// block (TLED), ms per iteration and ns per element-step of the solver loop on the CPU and the
/// GPU backend, side by side in one run (medians of `repeats`).
#[cfg(feature = "gpu")]
pub fn run_gpu(
    cases: &[std::path::PathBuf],
    n: usize,
    iterations: usize,
    repeats: usize,
) -> crate::error::Result<serde_json::Value> {
    let gpu = crate::gpu::Gpu::new().map_err(crate::error::Error::msg)?;
    let mut rows = Vec::new();
    for path in cases {
        let case = crate::case::load(path, None)?;
        // A Newton case's loop on the GPU is DR's (Newton runs on the CPU only).
        let solver =
            if case.solver.is_static() { Solver::Dr(case.dr.clone()) } else { Solver::Tled(case.tled.clone()) };
        rows.push(gpu_row(&gpu, &case.label(), &case.model, solver, iterations, repeats));
    }
    let block = block_model(n);
    rows.push(gpu_row(&gpu, &format!("block {n}³"), &block, Solver::Tled(TledParams::default()), iterations, repeats));
    Ok(json!({
        "benchmark": "solver loop, CPU (f64, all threads) vs GPU backend (f32, wgpu)",
        "gpu_adapter": gpu.describe(), "cpu_adapter": gpu.is_cpu(),
        "threads": rayon::current_num_threads(), "repeats": repeats, "statistic": "median",
        "machine": crate::run::machine(), "date": crate::run::timestamp(),
        "rows": rows,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(f: &str, cells: u64, elements: u64, threads: u64, step: f64, dr_over_tled: f64) -> serde_json::Value {
        json!({"formulation": f, "cells": cells, "elements": elements, "threads": threads,
               "tled_step_ns_per_element_step": step, "dr_over_tled": dr_over_tled})
    }

    #[test]
    fn target_summary_compares_the_two_thread_step_speed_up_and_dr_ratio() {
        let table = json!({"rows": [
            row("hex8_ui", 30, 27000, 1, 50.0, 1.0), row("hex8_ui", 30, 27000, 2, 20.0, 1.10),
            row("tet4", 30, 162000, 1, 30.0, 1.0), row("tet4", 30, 162000, 2, 20.0, 1.30),
        ]});
        let s = target_summary(&table);
        assert!(s.contains("| hex8_ui | 27000 | 20.0 | 25.0 | met | 2.50 | met | 1.10 | met |"), "{s}");
        assert!(s.contains("| tet4 | 162000 | 20.0 | 10.0 | missed | 1.50 | missed | 1.30 | missed |"), "{s}");
    }
}
