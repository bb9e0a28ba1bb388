//! The `tled` command line: run a case, export its mesh for the oracles, check it, benchmark.
//! Exit status: 0 success, 2 invalid input (all problems listed), 3 the run was stopped by a
//! diagnosis (nothing written that could be mistaken for a result), 4 an output could not be written,
//! 5 a dynamic-relaxation run reached its iteration limit without converging (its outputs say
//! "not_converged").

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Parser)]
#[command(name = "tled", version, about = "Total Lagrangian explicit dynamics for soft tissue")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a case: writes DIR/result.vtu, DIR/summary.json and DIR/energy.csv (TLED) or
    /// DIR/dr_history.csv (DR); the solver is the case's `solver.type`.
    Run {
        case: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// A scene (named variant) of the case.
        #[arg(long)]
        scene: Option<String>,
        /// Override one value of the case after the scene merge: KEY.PATH=VALUE (a TOML value,
        /// e.g. materials.hard.youngs_modulus=3e5, mesh.cells=[2,2,20], solver.type=dr);
        /// repeatable. Validated like the file.
        #[arg(long = "set", value_name = "KEY.PATH=VALUE", value_parser = parse_override)]
        set: Vec<tled::case::Override>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Where the iterations run: cpu (f64) or gpu (f32 compute shaders via wgpu; cases using
        /// a feature it lacks are refused with exit status 2).
        #[arg(long, value_enum, default_value_t = tled::run::Backend::Cpu)]
        backend: tled::run::Backend,
    },
    /// Write the case's mesh and node sets (FILE.vtu) and the resolved problem (FILE.json).
    Mesh {
        case: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        scene: Option<String>,
        /// Override one value of the case after the scene merge: KEY.PATH=VALUE (a TOML value,
        /// e.g. materials.hard.youngs_modulus=3e5, mesh.cells=[2,2,20], solver.type=dr);
        /// repeatable. Validated like the file.
        #[arg(long = "set", value_name = "KEY.PATH=VALUE", value_parser = parse_override)]
        set: Vec<tled::case::Override>,
    },
    /// Validate a case (and every scene) without running it.
    Check {
        case: PathBuf,
        /// Override one value of the case and of every scene: KEY.PATH=VALUE (a TOML value,
        /// e.g. materials.hard.youngs_modulus=3e5, mesh.cells=[2,2,20], solver.type=dr);
        /// repeatable. Validated like the file.
        #[arg(long = "set", value_name = "KEY.PATH=VALUE", value_parser = parse_override)]
        set: Vec<tled::case::Override>,
    },
    /// List a case's scenes.
    Scenes { case: PathBuf },
    /// Benchmark the element kernels, the per-step passes, the whole TLED step and a DR
    /// iteration on n³ blocks (tets: 6 per hex), for each formulation, size and thread count.
    Bench {
        /// Formulations (comma-separated): hex8_ui, hex8_full, hex8_ps, tet4, tet4_anp, tet4_ianp, tet4_vanp.
        #[arg(long, value_delimiter = ',', default_value = "hex8_ui")]
        formulation: Vec<String>,
        /// Cells per edge of each block (comma-separated sizes; --backend gpu uses the first).
        #[arg(long, value_delimiter = ',', default_value = "30")]
        cells: Vec<usize>,
        /// Cells per edge for the tet formulations (6 n³ tets; comma-separated); default: --cells.
        #[arg(long, value_delimiter = ',')]
        tet_cells: Vec<usize>,
        #[arg(long, default_value_t = 100)]
        steps: usize,
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Also write the table as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Also write the table as Markdown here.
        #[arg(long)]
        markdown: Option<PathBuf>,
        /// gpu: time the solver loop of each --case and of the block on the CPU and the GPU
        /// backend side by side (ms per iteration, ns per element-step).
        #[arg(long, value_enum, default_value_t = tled::run::Backend::Cpu)]
        backend: tled::run::Backend,
        /// Cases for --backend gpu (comma-separated case files).
        #[arg(long, value_delimiter = ',')]
        cases: Vec<PathBuf>,
    },
}

fn parse_override(s: &str) -> Result<tled::case::Override, String> {
    tled::case::Override::parse(s)
        .map_err(|e| e.diagnostics.iter().map(|d| d.message.clone()).collect::<Vec<_>>().join("; "))
}

fn fail(e: &tled::error::Error, code: u8) -> ExitCode {
    eprintln!("{e}");
    ExitCode::from(code)
}

/// Exit status of a stopped run: 130 (128 + SIGINT, the shell convention) when a signal
/// interrupted it, 3 for a diagnosed stop.
fn stop_code() -> u8 {
    if tled::interrupt::requested() {
        130
    } else {
        3
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Run { case, out, scene, set, threads, backend } => {
            if let Err(e) = tled::interrupt::install() {
                eprintln!("warning: {e}; Ctrl-C will kill the run without cleaning up");
            }
            if let Some(t) = threads {
                if let Err(e) = tled::case::limits::check_threads(t) {
                    return fail(&e, 2);
                }
                if let Err(e) = rayon::ThreadPoolBuilder::new().num_threads(t).build_global() {
                    eprintln!("error: cannot start {t} threads: {e}");
                    return ExitCode::from(2);
                }
            }
            let case = match tled::case::load_with(&case, scene.as_deref(), &set) {
                Ok(c) => c,
                Err(e) => return fail(&e, 2),
            };
            for w in &case.warnings {
                eprintln!("warning: {w}");
            }
            let gpu = match tled::run::open_backend(backend, &case) {
                Ok(g) => g,
                Err(e) => return fail(&e, 2),
            };
            #[cfg(feature = "gpu")]
            if let Some(g) = &gpu {
                eprintln!("backend: GPU, {} (f32)", g.gpu.describe());
            }
            let dr = case.solver == tled::case::SolverKind::Dr;
            let newton = case.solver == tled::case::SolverKind::Newton;
            eprintln!("{}: {}", case.label(), describe(&case));
            let bar = if std::io::stderr().is_terminal() {
                let b = ProgressBar::new(1000);
                b.set_style(ProgressStyle::with_template("{bar:40} {percent:>3}% {msg} [{elapsed} < {eta}]").unwrap());
                Some(b)
            } else {
                None
            };
            let mut cb = |frac: f64, msg: &str| {
                if let Some(b) = &bar {
                    b.set_position((frac * 1000.0) as u64);
                    b.set_message(msg.to_string());
                }
            };
            if newton {
                let result = tled::run::run_newton_case(&case, &out, Some(&mut cb));
                if let Some(b) = bar {
                    b.finish_and_clear();
                }
                return match result {
                    Ok((r, summary)) => {
                        print_warnings(&summary);
                        print_reactions(&case, &r.reactions);
                        eprintln!(
                            "converged: {} increments, {} Newton iterations, {} factorisations ({} free DOFs), error estimate {:.3e} m < {:.1e} m, {:.2} s; wrote {}",
                            r.increments.len(),
                            r.iterations,
                            r.factorisations,
                            r.free_dofs,
                            r.error_estimate,
                            case.newton.tolerance,
                            r.wall_seconds,
                            out.display()
                        );
                        ExitCode::SUCCESS
                    }
                    Err(e) => fail(&e, e.exit_status(stop_code())),
                };
            }
            if dr {
                let result = tled::run::run_dr_case_backend(&case, &out, Some(&mut cb), gpu.as_ref());
                if let Some(b) = bar {
                    b.finish_and_clear();
                }
                return match result {
                    Ok((r, summary)) => {
                        print_warnings(&summary);
                        print_reactions(&case, &r.reactions);
                        if let Some(c) = &r.contact {
                            eprintln!("{}", c.summary_line());
                        }
                        if r.converged() {
                            eprintln!(
                                "converged: {} iterations, error estimate {:.3e} m < ε = {:.1e} m, A0/Am = {:.3e}, {:.2} s; wrote {}",
                                r.iterations,
                                r.error_estimate,
                                case.dr.tolerance,
                                r.a0 / r.am,
                                r.wall_seconds,
                                out.display()
                            );
                            ExitCode::SUCCESS
                        } else {
                            eprintln!(
                                "error: NOT CONVERGED after {} iterations (solver.max_iterations): error estimate {:.3e} m > ε = {:.1e} m; wrote {}/not_converged.vtu and a summary with status \"not_converged\"",
                                r.iterations,
                                r.error_estimate,
                                case.dr.tolerance,
                                out.display()
                            );
                            ExitCode::from(5)
                        }
                    }
                    Err(e) => fail(&e, e.exit_status(stop_code())),
                };
            }
            let result = tled::run::run_case_backend(&case, &out, Some(&mut cb), gpu.as_ref());
            if let Some(b) = bar {
                b.finish_and_clear();
            }
            match result {
                Ok((r, summary)) => {
                    print_warnings(&summary);
                    eprintln!(
                        "done: {} steps of Δt = {:.4e} s (Δt_cr = {:.4e} s), {:.2} s, {:.1} ns per element-step; wrote {}",
                        r.steps,
                        r.dt,
                        r.dt_cr,
                        r.wall_seconds,
                        r.ns_per_element_step,
                        out.display()
                    );
                    print_reactions(&case, &r.reactions);
                    if let Some(c) = &r.contact {
                        eprintln!("{}", c.summary_line());
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => fail(&e, e.exit_status(stop_code())),
            }
        }
        Command::Mesh { case, out, scene, set } => {
            let case = match tled::case::load_with(&case, scene.as_deref(), &set) {
                Ok(c) => c,
                Err(e) => return fail(&e, 2),
            };
            match tled::run::write_mesh(&case, &out) {
                Ok(()) => {
                    eprintln!("wrote {} and {}", out.display(), out.with_extension("json").display());
                    ExitCode::SUCCESS
                }
                Err(e) => fail(&e, 4),
            }
        }
        Command::Check { case, set } => {
            let mut errors = Vec::new();
            // Read once: the case may be a pipe (/dev/stdin).
            let text = match tled::case::read_text(&case) {
                Ok(t) => t,
                Err(e) => return fail(&e, 2),
            };
            let scenes = match tled::case::scene_names_str(&text, &case) {
                Ok(s) => s,
                Err(e) => return fail(&e, 2),
            };
            for scene in std::iter::once(None).chain(scenes.iter().map(|s| Some(s.as_str()))) {
                let loaded = tled::case::load_str_with(&text, &case, scene, &set)
                    .and_then(|c| tled::case::limits::initial_contact(&c).map(|()| c));
                if let Ok(c) = &loaded {
                    for w in &c.warnings {
                        eprintln!("warning: {}: {w}", c.label());
                    }
                }
                match loaded {
                    Ok(c) if c.solver.is_static() => println!("ok: {} ({})", c.label(), describe(&c)),
                    Ok(c) => {
                        // The run's own Δt (the explicit solver.dt, or dt_safety × Δt_cr; mass
                        // scaling included): the case passed the check, so choose_dt succeeds.
                        let (dt, dt_cr) = match tled::integrator::tled::choose_dt(&c.model, &c.tled) {
                            Ok((dt, dt_cr, _)) => (dt, dt_cr),
                            Err(_) => (f64::NAN, c.model.critical_dt().0),
                        };
                        println!(
                            "ok: {} ({} nodes, {} elements, Δt_cr = {:.4e} s, Δt = {:.4e} s, {} steps)",
                            c.label(),
                            c.model.num_nodes(),
                            c.model.num_elements(),
                            dt_cr,
                            dt,
                            (c.tled.end_time / dt).ceil().max(1.0)
                        );
                    }
                    Err(e) => errors.push(e),
                }
            }
            if errors.is_empty() {
                ExitCode::SUCCESS
            } else {
                for e in &errors {
                    eprintln!("{e}");
                }
                ExitCode::from(2)
            }
        }
        Command::Scenes { case } => match tled::case::scene_names(&case) {
            Ok(s) => {
                for n in s {
                    println!("{n}");
                }
                ExitCode::SUCCESS
            }
            Err(e) => fail(&e, 2),
        },
        Command::Bench { formulation, cells, tet_cells, steps, threads, repeats, json, markdown, backend, cases } => {
            let formulations = match tled::bench::parse_formulations(&formulation) {
                Ok(f) => f,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            let cfg = tled::bench::BenchConfig { formulations, cells, tet_cells, steps, threads, repeats };
            if let Err(e) = cfg.validate() {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
            // Refuse a target that is not a regular file before any work (a device or a FIFO
            // would be replaced by the atomic rename).
            for p in json.iter().chain(&markdown) {
                if let Err(e) = check_output_file(p) {
                    eprintln!("error: {}: {e}", p.display());
                    return ExitCode::from(4);
                }
            }
            if backend == tled::run::Backend::Gpu {
                return bench_gpu(&cases, cfg.cells[0], steps, repeats, json);
            }
            let table = tled::bench::run(&cfg);
            println!("{}", table["benchmark"].as_str().unwrap_or(""));
            println!("median of {repeats} × {steps} steps; ns per element-step");
            println!("formulation | cells | elements | threads | kernel | averaging | gather | forces | TLED step | DR iteration");
            let f = |v: &serde_json::Value| v.as_f64().map_or("-".to_string(), |x| format!("{x:.1}"));
            for r in table["rows"].as_array().into_iter().flatten() {
                println!(
                    "{} | {}³ | {} | {} | {} | {} | {} | {} | {} | {}",
                    r["formulation"].as_str().unwrap_or(""),
                    r["cells"],
                    r["elements"],
                    r["threads"],
                    f(&r["kernel_ns_per_element_step"]),
                    f(&r["average_ns_per_element_step"]),
                    f(&r["gather_ns_per_element_step"]),
                    f(&r["internal_forces_ns_per_element_step"]),
                    f(&r["tled_step_ns_per_element_step"]),
                    f(&r["dr_iteration_ns_per_element_step"]),
                );
            }
            if let Some(p) = json {
                if let Err(e) = tled::io::write_json(&p, &table) {
                    eprintln!("error: {}: {e}", p.display());
                    return ExitCode::from(4);
                }
            }
            if let Some(p) = markdown {
                let text = tled::bench::markdown(&table);
                if let Err(e) = tled::io::atomic_write(&p, |w| w.write_all(text.as_bytes())) {
                    eprintln!("error: {}: {e}", p.display());
                    return ExitCode::from(4);
                }
            }
            ExitCode::SUCCESS
        }
    }
}

/// An output file may be created or replaced only if it is absent or a regular file (following
/// symbolic links: a link to /dev/null is refused too).
fn check_output_file(p: &std::path::Path) -> Result<(), String> {
    match std::fs::metadata(p) {
        Ok(m) if !m.is_file() => Err("not a regular file: refusing to replace it".to_string()),
        _ => Ok(()),
    }
}

/// `tled bench --backend gpu`: the CPU-vs-GPU table.
#[cfg(feature = "gpu")]
fn bench_gpu(cases: &[PathBuf], cells: usize, steps: usize, repeats: usize, json: Option<PathBuf>) -> ExitCode {
    let table = match tled::bench::run_gpu(cases, cells, steps, repeats) {
        Ok(t) => t,
        Err(e) => return fail(&e, 2),
    };
    println!("{}", table["benchmark"].as_str().unwrap_or(""));
    println!(
        "GPU adapter: {}; CPU threads: {}; median of {repeats}",
        table["gpu_adapter"].as_str().unwrap_or(""),
        table["threads"]
    );
    println!("case | solver | elements | iterations | CPU ms/iter | CPU ns/elem-step | GPU ms/iter | GPU ns/elem-step");
    for r in table["rows"].as_array().into_iter().flatten() {
        let f = |k: &str| r[k].as_f64().map_or("-".to_string(), |v| format!("{v:.3}"));
        if let Some(why) = r.get("gpu_refused").or(r.get("error")) {
            println!(
                "{} | - | {} | - | GPU: {}",
                r["case"].as_str().unwrap_or(""),
                r["elements"],
                why.as_str().unwrap_or("")
            );
            continue;
        }
        println!(
            "{} | {} | {} | {} | {} | {} | {} | {}",
            r["case"].as_str().unwrap_or(""),
            r["solver"].as_str().unwrap_or(""),
            r["elements"],
            r["iterations"],
            f("cpu_ms_per_iteration"),
            f("cpu_ns_per_element_step"),
            f("gpu_ms_per_iteration"),
            f("gpu_ns_per_element_step")
        );
    }
    if let Some(p) = json {
        if let Err(e) = tled::io::write_json(&p, &table) {
            eprintln!("error: {}: {e}", p.display());
            return ExitCode::from(4);
        }
    }
    ExitCode::SUCCESS
}

#[cfg(not(feature = "gpu"))]
fn bench_gpu(_: &[PathBuf], _: usize, _: usize, _: usize, _: Option<PathBuf>) -> ExitCode {
    eprintln!("error: --backend gpu: this tled was built without the `gpu` cargo feature");
    ExitCode::from(2)
}

/// A case's size and solver settings, as `tled run` prints them (and `tled check` for the
/// static solvers; for TLED it prints the time step instead).
fn describe(c: &tled::case::Case) -> String {
    let size = format!("{} nodes, {} elements", c.model.num_nodes(), c.model.num_elements());
    match c.solver {
        tled::case::SolverKind::Newton => {
            format!("{size}, static Newton to {:e} m, {} initial increment(s)", c.newton.tolerance, c.newton.increments)
        }
        tled::case::SolverKind::Dr => format!(
            "{size}, dynamic relaxation to ε = {:e} m, at most {} iterations",
            c.dr.tolerance, c.dr.max_iterations
        ),
        tled::case::SolverKind::Tled => format!("{size}, end time {} s", c.tled.end_time),
    }
}

/// The reaction resultant on each reported node set, one line each (stderr).
fn print_reactions(case: &tled::case::Case, reactions: &[[f64; 3]]) {
    for (s, f) in case.model.loaded_sets.iter().zip(reactions) {
        eprintln!("reaction on '{}': ({:.6e}, {:.6e}, {:.6e}) N", s.name, f[0], f[1], f[2]);
    }
}

fn print_warnings(summary: &serde_json::Value) {
    for w in summary["warnings"].as_array().into_iter().flatten() {
        eprintln!("warning: {}", w.as_str().unwrap_or_default());
    }
}
