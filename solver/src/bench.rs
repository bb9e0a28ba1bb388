//! `tled bench`: ns per element-step of the hex8 + hourglass + neo-Hookean kernel and of the whole
//! TLED step on a structured block, on several thread counts, side by side in one run.

use std::time::Instant;

use serde_json::json;

use crate::element::{hex8::Hex8UiBlock, Block, MaterialLaw, MaterialSpec};
use crate::integrator::tled::{self, TimeStep, TledParams};
use crate::material::{Elastic, NeoHookean};
use crate::mesh::generate::box_hex8;
use crate::model::{Constraints, Curve, Model};

/// A block of n³ hex8 (0.1 m cube of brain-like tissue), bottom fixed, top pushed down 1 cm.
pub fn block_model(n: usize) -> Model {
    let mesh = box_hex8([0.0; 3], [0.1, 0.1, 0.1], [n, n, n]);
    let elastic = Elastic { youngs_modulus: 3000.0, poisson_ratio: 0.49, density: 1000.0 };
    let material = MaterialSpec { law: MaterialLaw::NeoHookean(NeoHookean::from_elastic(&elastic)), elastic };
    let block = Hex8UiBlock::from_mesh("block", &mesh, material, 0.075).expect("valid block");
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
    Model::new(mesh.nodes, vec![Block::Hex8Ui(block)], cons, vec![])
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Time the kernel and the whole step for each thread count; returns a JSON table.
pub fn run(n: usize, steps: usize, threads: &[usize], repeats: usize) -> serde_json::Value {
    let model = block_model(n);
    let ne = model.num_elements();
    // A smooth non-trivial displacement field for the kernel timing.
    let u: Vec<[f64; 3]> =
        model.nodes.iter().map(|x| [0.01 * x[2] * x[1], -0.005 * x[0], -0.02 * x[2] * x[2]]).collect();
    let mut rows = Vec::new();
    for &t in threads {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(t).build().expect("thread pool");
        let (kernel_ns, kernel_ps_ns, step_ns) = pool.install(|| {
            let mut ws = model.workspace();
            let Block::Hex8Ui(b) = &model.blocks[0] else { unreachable!("block_model builds one hex8_ui block") };
            // The same elements with physical stabilisation (hex8_ps), timed interleaved with hex8_ui.
            let ps = crate::element::hex8_ps::Hex8PsBlock::new("block", &model.nodes, b.conn.clone(), b.material, 0)
                .expect("valid block");
            let (mut kernel, mut kernel_ps) = (Vec::new(), Vec::new());
            for _ in 0..repeats {
                let t0 = Instant::now();
                for _ in 0..steps {
                    std::hint::black_box(b.forces_into(&u, &mut ws.slots, &mut ws.chunk_checks[0]));
                }
                kernel.push(t0.elapsed().as_secs_f64() * 1e9 / (steps * ne) as f64);
                let t0 = Instant::now();
                for _ in 0..steps {
                    std::hint::black_box(ps.forces_into(&u, &mut ws.slots, &mut ws.chunk_checks[0]));
                }
                kernel_ps.push(t0.elapsed().as_secs_f64() * 1e9 / (steps * ne) as f64);
            }
            let mut step = Vec::new();
            let (dt_cr, _) = model.critical_dt();
            for _ in 0..repeats {
                let params = TledParams {
                    end_time: 0.9 * dt_cr * steps as f64,
                    time_step: TimeStep::Safety(0.9),
                    ..Default::default()
                };
                let r = tled::run(&model, &params, None).expect("bench run is stable");
                step.push(r.ns_per_element_step);
            }
            (median(kernel), median(kernel_ps), median(step))
        });
        rows.push(json!({"threads": t, "kernel_ns_per_element_step": kernel_ns,
            "hex8_ps_kernel_ns_per_element_step": kernel_ps_ns, "step_ns_per_element_step": step_ns}));
    }
    json!({
        "benchmark": "hex8_ui + hourglass + neo-Hookean, f64",
        "cells": [n, n, n], "elements": ne, "nodes": model.num_nodes(), "steps_per_sample": steps, "repeats": repeats,
        "statistic": "median",
        "machine": crate::run::machine(), "date": crate::run::timestamp(),
        "rows": rows,
    })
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
        let solver = if case.solver == crate::case::SolverKind::Dr {
            Solver::Dr(case.dr.clone())
        } else {
            Solver::Tled(case.tled.clone())
        };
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
