//! Running a case and writing its outputs: TLED (`result.vtu`, `summary.json`, `energy.csv`; with
//! `output.every`, the time series `result_NNNN.vtu` and its index `result.pvd`) or DR
//! (`result.vtu`, `summary.json`, `dr_history.csv`), the `.vtu` files in `output.format`. The set is written into a staging
//! directory while the output directory is locked, and swapped in when complete ([`Staging`]): a
//! run that cannot write an output leaves the previous results untouched (exit status 4); a
//! stopped run's set is `failure.json` alone (status "failed", with the diagnosis), which
//! replaces the previous results. A DR run that reaches its iteration limit is not a result: it writes
//! `not_converged.vtu` (no `result.vtu`) and a `summary.json` with `"status": "not_converged"`.

use std::path::Path;
use std::time::Instant;

use serde_json::json;

use crate::case::Case;
use crate::error::{Error, Result};
use crate::integrator::dr::{self, DrResult};
use crate::integrator::newton::{self, NewtonResult};
use crate::integrator::tled::{self, TledResult};
use crate::io::{atomic_write, write_json};
use crate::mesh::vtu::{write_vtu_as, Field, VtuFormat};

/// Machine description for provenance in outputs.
pub fn machine() -> serde_json::Value {
    let host = std::fs::read_to_string("/etc/hostname").unwrap_or_default().trim().to_string();
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_default();
    json!({
        "hostname": host,
        "cpu": cpu,
        "logical_cpus": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        "os": std::env::consts::OS, "arch": std::env::consts::ARCH,
    })
}

/// Seconds since the Unix epoch and an ISO-8601 UTC timestamp.
pub fn timestamp() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let (days, rem) = (secs / 86400, secs % 86400);
    // civil-from-days (H. Hinnant)
    let z = days as i64 + 719468;
    let era = z.div_euclid(146097);
    let doe = z - era * 146097;
    let yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    format!("{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z", rem / 3600, (rem % 3600) / 60, rem % 60)
}

/// Write the case's mesh (cells in element-set order, `block` = set index, node sets as
/// `set_<name>`) and the resolved problem `<stem>.json` for the oracles.
pub fn write_mesh(case: &Case, vtu_path: &Path) -> Result<()> {
    if vtu_path.extension().is_some_and(|e| e == "json") {
        return Err(Error::one(
            crate::error::Diagnostic::unwritable(
                vtu_path,
                "the mesh would be overwritten by the problem JSON written beside it (same name)",
            )
            .hint("give the mesh a .vtu name; the problem is written to NAME.json"),
        ));
    }
    let mesh = case.model_mesh();
    let blocks: Vec<i32> = mesh.blocks.iter().flat_map(|b| b.tags.iter().copied()).collect();
    let ids: Vec<i32> = (0..mesh.num_nodes() as i32).collect();
    // ASCII: the oracles' readers and a reader's eye take it as it is; meshes are small.
    let point = [("node_id", Field::Int(&ids))];
    write_vtu_as(vtu_path, &mesh, &point, &[("block", Field::Int(&blocks))], VtuFormat::Ascii)
        .map_err(|e| io_err(vtu_path, e))?;
    let json_path = vtu_path.with_extension("json");
    let name = vtu_path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    write_json(&json_path, &case.problem_json(&name)).map_err(|e| io_err(&json_path, e))
}

/// Every output either solver writes under a fixed name (besides the time series, see
/// [`is_series`]): a run's set replaces all of them, so nothing stale remains.
const OUTPUTS: [&str; 7] =
    ["result.vtu", "summary.json", "energy.csv", "failure.json", "dr_history.csv", "not_converged.vtu", "result.pvd"];

/// Name of time-series file `k` (`output.every`).
fn series_name(k: usize) -> String {
    format!("result_{k:04}.vtu")
}

/// Whether `name` is a time-series file (`result_` digits `.vtu`).
fn is_series(name: &str) -> bool {
    name.strip_prefix("result_")
        .and_then(|r| r.strip_suffix(".vtu"))
        .is_some_and(|k| !k.is_empty() && k.bytes().all(|b| b.is_ascii_digit()))
}

/// The time-series files a previous run left in `dir`.
fn series_in(dir: &Path) -> Result<Vec<String>> {
    let entries = std::fs::read_dir(dir).map_err(|e| io_err(dir, e))?;
    let mut names: Vec<String> =
        entries.flatten().filter_map(|e| e.file_name().to_str().map(str::to_string)).filter(|n| is_series(n)).collect();
    names.sort();
    Ok(names)
}

fn io_err(p: &Path, e: std::io::Error) -> Error {
    Error::unwritable(p, e)
}

/// A run's outputs, written into a staging directory `OUT/.staging-PID` while `OUT` is locked
/// (an exclusive lock on the directory itself: a second run into `OUT` meanwhile is refused) and
/// swapped in by [`Staging::commit`] only when the whole set is written: a run that fails to
/// write an output (disk full, ...) leaves the previous results untouched. Dropped without a
/// commit, the staging directory is removed. A killed run's staging directory and temporary
/// files are removed by the next run into `OUT`.
struct Staging {
    out: std::path::PathBuf,
    stage: std::path::PathBuf,
    _lock: std::fs::File,
}

impl Staging {
    fn begin(out_dir: &Path) -> Result<Staging> {
        crate::io::check_dir_target(out_dir).map_err(|e| io_err(out_dir, e))?;
        std::fs::create_dir_all(out_dir).map_err(|e| io_err(out_dir, e))?;
        let lock = std::fs::File::open(out_dir).map_err(|e| io_err(out_dir, e))?;
        match lock.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                return Err(Error::one(
                    crate::error::Diagnostic::unwritable(out_dir, "another tled run is writing into this directory")
                        .hint("wait for it to finish or choose another --out"),
                ))
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(io_err(out_dir, e)),
        }
        crate::io::remove_dead_temporaries(out_dir, None);
        let stage = out_dir.join(format!(".staging-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&stage);
        std::fs::create_dir(&stage).map_err(|e| io_err(&stage, e))?;
        Ok(Staging { out: out_dir.to_path_buf(), stage, _lock: lock })
    }

    /// Where output `name` is written before the swap.
    fn path(&self, name: &str) -> std::path::PathBuf {
        self.stage.join(name)
    }

    /// Swap the staged set in: the previous set's marker (`summary.json` / `failure.json`) goes
    /// first, so a reader never sees an old marker beside new files; then the staged files, the
    /// previous outputs that are not in this set are removed (the fixed names and any time
    /// series), and this set's marker (`marker`) comes last. `series` names the staged
    /// time-series files that belong to the set (a failed run passes none: frames staged before
    /// the failure are dropped with the staging directory). Renames within one directory tree:
    /// nothing here can run out of space.
    fn commit(self, marker: &str, series: &[String]) -> Result<()> {
        let staged: Vec<&str> =
            OUTPUTS.into_iter().filter(|n| self.path(n).is_file()).chain(series.iter().map(String::as_str)).collect();
        let old_series = series_in(&self.out)?;
        // The fixed names, this set's series and the previous one's, each once (sorted).
        let targets: std::collections::BTreeSet<&str> =
            OUTPUTS.into_iter().chain(staged.iter().copied()).chain(old_series.iter().map(String::as_str)).collect();
        let staged_set: std::collections::HashSet<&str> = staged.iter().copied().collect();
        // Every target must be a regular file or absent before anything is touched.
        for name in &targets {
            let p = self.out.join(name);
            crate::io::check_file_target(&p).map_err(|e| io_err(&p, e))?;
        }
        for m in ["summary.json", "failure.json"] {
            remove_output(&self.out.join(m))?;
        }
        for name in staged.iter().filter(|&&n| n != marker) {
            std::fs::rename(self.path(name), self.out.join(name)).map_err(|e| io_err(&self.out.join(name), e))?;
        }
        for name in targets.iter().filter(|n| !staged_set.contains(*n)) {
            remove_output(&self.out.join(name))?;
        }
        let m = self.out.join(marker);
        std::fs::rename(self.path(marker), &m).map_err(|e| io_err(&m, e))
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.stage);
    }
}

/// Remove a previous output (refusing to touch anything that is not a regular file).
fn remove_output(p: &Path) -> Result<()> {
    crate::io::check_file_target(p).map_err(|e| io_err(p, e))?;
    match std::fs::remove_file(p) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(io_err(p, e)),
        _ => Ok(()),
    }
}

/// A stopped run writes only `failure.json` (status "failed", the diagnosis) and returns its
/// error; the failure replaces the previous results (they are not this case's results any more).
/// If `failure.json` cannot be written, the previous results stay and the error says why.
fn write_failure(case: &Case, stage: Staging, solver: &str, mut e: Error) -> Error {
    // Errors that name a case field (e.g. solver.a0 against Am) belong to the case file.
    for d in &mut e.diagnostics {
        if d.file.is_none() && d.location.as_deref().is_some_and(|l| l.starts_with("solver.")) {
            d.file = Some(case.path.clone());
        }
    }
    let failure = json!({
        "status": if crate::interrupt::requested() { "interrupted" } else { "failed" },
        "solver": solver,
        "case": case.name, "scene": case.scene,
        "diagnosis": e.diagnostics.iter().map(|d| d.to_string()).collect::<Vec<_>>(),
        "note": "no result was written: the run was stopped (see the diagnosis)",
        "date": timestamp(),
    });
    let p = stage.path("failure.json");
    let written = write_json(&p, &failure)
        .map_err(|w| io_err(&stage.out.join("failure.json"), w))
        .and_then(|()| stage.commit("failure.json", &[]));
    if let Err(w) = written {
        e.diagnostics.extend(w.diagnostics);
    }
    e
}

/// A run with contact that stopped (not by a signal) also names the contact settings: a bad
/// contact set-up (the wrong side, a master too close) shows as a blow-up.
fn with_contact_note(case: &Case, mut e: Error) -> Error {
    if let Some(c) = case.model.contact.as_deref() {
        if !crate::interrupt::requested() && !e.diagnostics.iter().any(|d| d.kind == crate::error::Kind::Output) {
            e.diagnostics.push(
                crate::error::Diagnostic::new(format!("the run had {}", c.describe()))
                    .in_file(&case.path)
                    .at("contact")
                    .hint("check contact.side (inside: the body lies inside the closed master) and the initial gap"),
            );
        }
    }
    e
}

/// The reference mesh with the nodal displacement and internal force, per-element J, von Mises
/// stress and element-set index, in the case's `output.format`.
/// With contact, also `contact` (1 at the slave nodes corrected in the last step).
fn write_fields(case: &Case, path: &Path, u: &[[f64; 3]], f_int: &[[f64; 3]], contact: Option<&[u8]>) -> Result<()> {
    write_state(case, path, u, Some(f_int), contact)
}

/// [`write_fields`] with the internal force optional (time-series frames have none).
fn write_state(
    case: &Case,
    path: &Path,
    u: &[[f64; 3]],
    f_int: Option<&[[f64; 3]]>,
    contact: Option<&[u8]>,
) -> Result<()> {
    let (j, vm) = case.model.element_fields(u);
    let mesh = case.model_mesh();
    let blocks: Vec<i32> = mesh.blocks.iter().flat_map(|b| b.tags.iter().copied()).collect();
    let mut point = vec![("displacement", Field::Vector(u))];
    if let Some(f) = f_int {
        point.push(("internal_force", Field::Vector(f)));
    }
    if let Some(flags) = contact {
        point.push(("contact", Field::Byte(flags)));
    }
    let cell = [("J", Field::Scalar(&j)), ("von_mises", Field::Scalar(&vm)), ("block", Field::Int(&blocks))];
    write_vtu_as(path, &mesh, &point, &cell, case.output.format).map_err(|e| io_err(path, e))
}

/// The ParaView collection `result.pvd` indexing the time series: (time, file) in order.
fn write_pvd(path: &Path, series: &[(f64, String)]) -> Result<()> {
    atomic_write(path, |w| {
        writeln!(w, "<?xml version=\"1.0\"?>")?;
        writeln!(w, "<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">")?;
        writeln!(w, "  <Collection>")?;
        for (t, file) in series {
            writeln!(w, "    <DataSet timestep=\"{t:e}\" group=\"\" part=\"0\" file=\"{file}\"/>")?;
        }
        writeln!(w, "  </Collection>")?;
        writeln!(w, "</VTKFile>")
    })
    .map_err(|e| io_err(path, e))
}

/// A CSV file: the header line, then one line per row (written atomically).
fn write_csv(path: &Path, header: &str, rows: impl Iterator<Item = String>) -> Result<()> {
    atomic_write(path, |w| {
        writeln!(w, "{header}")?;
        for row in rows {
            writeln!(w, "{row}")?;
        }
        Ok(())
    })
    .map_err(|e| io_err(path, e))
}

/// `summary.json` is written last: its presence marks a complete result.
fn write_summary(p: &Path, summary: &serde_json::Value) -> Result<()> {
    write_json(p, summary).map_err(|e| io_err(p, e))
}

/// Reaction resultants per loaded set, as a JSON object.
fn reactions_json(case: &Case, reactions: &[[f64; 3]]) -> serde_json::Map<String, serde_json::Value> {
    case.model.loaded_sets.iter().zip(reactions).map(|(s, f)| (s.name.clone(), json!(f))).collect()
}

/// Largest |u_d| per component.
fn max_abs(u: &[[f64; 3]]) -> [f64; 3] {
    let mut m = [0.0f64; 3];
    for v in u {
        for d in 0..3 {
            m[d] = m[d].max(v[d].abs());
        }
    }
    m
}

/// Run a case with TLED and write its outputs into `out_dir`.
pub fn run_case(
    case: &Case,
    out_dir: &Path,
    progress: Option<crate::integrator::Progress>,
) -> Result<(TledResult, serde_json::Value)> {
    run_case_with(
        case,
        out_dir,
        |snapshots| tled::run_with_snapshots(&case.model, &case.tled, progress, snapshots),
        backend_json(None),
    )
}

/// [`run_case`] with the solve supplied (CPU or GPU backend); `backend` is merged into the summary.
/// With `output.every = N`, the solve is given a snapshot callback that writes the state every N
/// steps as `result_NNNN.vtu` into the staging directory; `result.pvd` indexes them once the run
/// has completed, and they are swapped in with the rest of the set (a failed run leaves no series).
fn run_case_with(
    case: &Case,
    out_dir: &Path,
    solve: impl FnOnce(Option<tled::Snapshots<'_>>) -> Result<TledResult>,
    backend: serde_json::Value,
) -> Result<(TledResult, serde_json::Value)> {
    crate::case::limits::initial_contact(case)?;
    let stage = Staging::begin(out_dir)?;
    let t0 = Instant::now();
    let every = case.output.every;
    let mut series: Vec<(f64, String)> = Vec::new();
    let mut take = |_step: usize, t: f64, u: &[[f64; 3]]| -> Result<()> {
        let name = series_name(series.len());
        write_state(case, &stage.path(&name), u, None, None)?;
        series.push((t, name));
        Ok(())
    };
    let snapshots = (every > 0).then(|| tled::Snapshots { every, take: &mut take });
    let solved = solve(snapshots);
    let result = match solved {
        Ok(r) => r,
        Err(e) => return Err(write_failure(case, stage, "tled", with_contact_note(case, e))),
    };
    if every > 0 {
        write_pvd(&stage.path("result.pvd"), &series)?;
    }
    let series: Vec<String> = series.into_iter().map(|(_, name)| name).collect();
    let total = t0.elapsed().as_secs_f64();
    let summary = merged_value(summary_json(case, &result, total), backend);
    let flags = result.contact.as_ref().map(|c| &c.flags[..]);
    write_fields(case, &stage.path("result.vtu"), &result.u, &result.f_int, flags)?;
    write_csv(
        &stage.path("energy.csv"),
        "step,time,kinetic,strain,hourglass,external_work,damping_dissipation",
        result.history.iter().map(|s| {
            format!(
                "{},{:e},{:e},{:e},{:e},{:e},{:e}",
                s.step, s.time, s.kinetic, s.strain, s.hourglass, s.external_work, s.damping_dissipation
            )
        }),
    )?;
    write_summary(&stage.path("summary.json"), &summary)?;
    stage.commit("summary.json", &series)?;
    Ok((result, summary))
}

/// The version of `summary.json`'s layout, documented in `docs/summary.md`: raised when a key
/// is renamed, removed or changes meaning (adding a key keeps it).
pub const SUMMARY_SCHEMA_VERSION: u32 = 1;

/// The provenance and model fields every `summary.json` starts with.
fn summary_head(case: &Case, solver: &str) -> serde_json::Map<String, serde_json::Value> {
    let model = &case.model;
    let v = json!({
        "schema_version": SUMMARY_SCHEMA_VERSION,
        "case": case.name,
        "scene": case.scene,
        "overrides": case.overrides,
        "description": case.description,
        "case_file": case.path.display().to_string(),
        "solver": solver,
        "tled_version": env!("CARGO_PKG_VERSION"),
        "date": timestamp(),
        "machine": machine(),
        "threads": rayon::current_num_threads(),
        "nodes": model.num_nodes(),
        "elements": model.num_elements(),
        "element_sets": case.element_sets.iter().map(|s| json!({
            "name": s.name, "formulation": s.formulation.name(), "material": s.material_name,
            "elements": s.conn.len() / s.formulation.cell_kind().nodes_per_cell()})).collect::<Vec<_>>(),
        "hourglass_kappa": case.hourglass_kappa,
    });
    match v {
        serde_json::Value::Object(m) => m,
        _ => unreachable!("json! of an object literal"),
    }
}

/// `head` followed by the fields of each of `parts` (JSON objects).
fn merged(
    mut head: serde_json::Map<String, serde_json::Value>,
    parts: impl IntoIterator<Item = serde_json::Value>,
) -> serde_json::Value {
    for part in parts {
        if let serde_json::Value::Object(r) = part {
            head.extend(r);
        }
    }
    serde_json::Value::Object(head)
}

pub fn summary_json(case: &Case, r: &TledResult, total_seconds: f64) -> serde_json::Value {
    let reactions = reactions_json(case, &r.reactions);
    let max_u = max_abs(&r.u);
    let e = &r.final_energy;
    let tail = json!({
        "status": "completed",
        "damping": case.tled.damping,
        "end_time": case.tled.end_time,
        "dt": r.dt,
        "dt_cr": r.dt_cr,
        "dt_cr_element": r.dt_cr_element,
        "steps": r.steps,
        "wall_seconds": r.wall_seconds,
        "total_seconds": total_seconds,
        "ns_per_element_step": r.ns_per_element_step,
        "reaction_forces": reactions,
        "final_kinetic_energy": e.kinetic,
        "final_strain_energy": e.strain,
        "final_hourglass_energy": e.hourglass,
        "hourglass_energy_share": if e.strain > 0.0 { e.hourglass / e.strain } else { 0.0 },
        "external_work": e.external_work,
        "damping_dissipation": e.damping_dissipation,
        "final_max_velocity": r.max_velocity,
        "max_abs_displacement": max_u,
        "warnings": crate::integrator::result_warnings(&case.model, &r.u),
        "block_energies": block_energies(&case.model, &r.u),
        "mass_scaling": case.tled.mass_scaling,
        "added_mass": r.added_mass,
        "total_mass": case.model.mass.iter().sum::<f64>() + r.added_mass,
    });
    merged(summary_head(case, "tled"), [tail, contact_summary(case, r.contact.as_ref())])
}

/// Run a case with dynamic relaxation and write its outputs into `out_dir`: `result.vtu`
/// (converged) or `not_converged.vtu` (iteration limit reached), `dr_history.csv` (one row per
/// A0 refresh and the last iteration) and `summary.json` (last). The returned result's `status`
/// says which; the CLI exits non-zero when it is not converged.
pub fn run_dr_case(
    case: &Case,
    out_dir: &Path,
    progress: Option<crate::integrator::Progress>,
) -> Result<(DrResult, serde_json::Value)> {
    run_dr_case_with(case, out_dir, || dr::run(&case.model, &case.dr, progress), backend_json(None))
}

/// [`run_dr_case`] with the solve supplied (CPU or GPU backend).
fn run_dr_case_with(
    case: &Case,
    out_dir: &Path,
    solve: impl FnOnce() -> Result<DrResult>,
    backend: serde_json::Value,
) -> Result<(DrResult, serde_json::Value)> {
    crate::case::limits::initial_contact(case)?;
    let stage = Staging::begin(out_dir)?;
    let t0 = Instant::now();
    let result = match solve() {
        Ok(r) => r,
        Err(e) => return Err(write_failure(case, stage, "dr", with_contact_note(case, e))),
    };
    let total = t0.elapsed().as_secs_f64();
    let summary = merged_value(dr_summary_json(case, &result, total), backend);
    let name = if result.converged() { "result.vtu" } else { "not_converged.vtu" };
    let flags = result.contact.as_ref().map(|c| &c.flags[..]);
    write_fields(case, &stage.path(name), &result.u, &result.f_int, flags)?;
    write_csv(
        &stage.path("dr_history.csv"),
        "iteration,A0,rho,error_estimate,max_du,rayleigh_quotient,raised_elements",
        result.history.iter().map(|s| {
            format!(
                "{},{:e},{:e},{:e},{:e},{:e},{}",
                s.iteration, s.a0, s.rho, s.error_estimate, s.max_du, s.rayleigh_quotient, s.raised_elements
            )
        }),
    )?;
    write_summary(&stage.path("summary.json"), &summary)?;
    stage.commit("summary.json", &[])?;
    Ok((result, summary))
}

pub fn dr_summary_json(case: &Case, r: &DrResult, total_seconds: f64) -> serde_json::Value {
    let model = &case.model;
    let reactions = reactions_json(case, &r.reactions);
    let max_u = max_abs(&r.u);
    let en = model.energies(&r.u);
    let converged = r.converged();
    // Three objects merged: one json! of this size exceeds the macro's recursion limit.
    let summary = json!({
        "status": if converged { "converged" } else { "not_converged" },
        "converged": converged,
        "warning": if converged { serde_json::Value::Null } else { json!(format!(
            "NOT CONVERGED: the iteration limit ({}) was reached with the error estimate {:.3e} m above the tolerance {:.3e} m; the displacement (not_converged.vtu) is not the steady state",
            r.iterations, r.error_estimate, case.dr.tolerance)) },
        "warnings": crate::integrator::result_warnings(model, &r.u),
        "block_energies": block_energies(model, &r.u),
        "reaction_forces": reactions,
        "final_strain_energy": en.strain,
        "final_hourglass_energy": en.hourglass,
        "hourglass_energy_share": if en.strain > 0.0 { en.hourglass / en.strain } else { 0.0 },
        "max_abs_displacement": max_u,
    });
    let dr = json!({
        "a0_mode": match case.dr.a0 { dr::A0Mode::Adaptive => "adaptive", dr::A0Mode::Fixed(_) => "fixed" },
        "tolerance": case.dr.tolerance,
        "max_iterations": case.dr.max_iterations,
        "load_iterations": r.load_iterations,
        "refresh_every": case.dr.refresh_every,
        "zeta": case.dr.zeta,
        "hold_iterations": case.dr.hold_iterations,
        "iterations": r.iterations,
        "final_error_estimate": r.error_estimate,
        "final_max_du": r.max_du,
        "am": r.am,
        "a0": r.a0,
        "rho": r.rho,
        "rho_c": r.rho_c,
        "rho_inf": r.rho_inf,
        "physical_mass": r.mass.physical,
        "fictitious_mass": r.mass.fictitious,
        "element_mass_raises": r.mass.element_raises,
        "global_mass_raises": r.mass.global_raises,
        "quotient_mass_raises": r.mass.quotient_raises,
        "wall_seconds": r.wall_seconds,
        "total_seconds": total_seconds,
        "ns_per_element_iteration": r.ns_per_element_iteration,
        "history": r.history,
    });
    merged(summary_head(case, "dr"), [summary, dr, contact_summary(case, r.contact.as_ref())])
}

/// Solve a case's static equilibrium by Newton ([`crate::integrator::newton`]) and write its
/// outputs into `out_dir`: `result.vtu`, `newton_history.csv` (one row per converged load
/// increment) and `summary.json` (last). A failed load path writes `failure.json` instead.
pub fn run_newton_case(
    case: &Case,
    out_dir: &Path,
    progress: Option<crate::integrator::Progress>,
) -> Result<(NewtonResult, serde_json::Value)> {
    let stage = Staging::begin(out_dir)?;
    let t0 = Instant::now();
    let result = match newton::run(&case.model, &case.newton, progress) {
        Ok(r) => r,
        Err(e) => return Err(write_failure(case, stage, "newton", e)),
    };
    let total = t0.elapsed().as_secs_f64();
    let summary = merged_value(newton_summary_json(case, &result, total), backend_json(None));
    write_fields(case, &stage.path("result.vtu"), &result.u, &result.f_int, None)?;
    write_csv(
        &stage.path("newton_history.csv"),
        "increment,load_factor,iterations,factorisations,error_estimate,residual",
        result.increments.iter().enumerate().map(|(i, s)| {
            format!(
                "{},{:e},{},{},{:e},{:e}",
                i + 1,
                s.load_factor,
                s.iterations,
                s.factorisations,
                s.error_estimate,
                s.residual
            )
        }),
    )?;
    write_summary(&stage.path("summary.json"), &summary)?;
    stage.commit("summary.json", &[])?;
    Ok((result, summary))
}

/// The warning of a Newton run whose equilibrium is not stable (see [`newton`]'s module docs).
pub const UNSTABLE_EQUILIBRIUM: &str = "the tangent stiffness at this equilibrium is not positive definite: it is not a minimum of the energy (an unstable branch, e.g. past a buckling load on the symmetric path); DR or damped TLED (solver.type = \"dr\" / \"tled\") relax to a stable state instead";

pub fn newton_summary_json(case: &Case, r: &NewtonResult, total_seconds: f64) -> serde_json::Value {
    let model = &case.model;
    let en = model.energies(&r.u);
    let mut warnings = crate::integrator::result_warnings(model, &r.u);
    if !r.tangent_positive_definite {
        warnings.push(UNSTABLE_EQUILIBRIUM.to_string());
    }
    let summary = json!({
        "status": "converged",
        "converged": true,
        "warning": serde_json::Value::Null,
        "warnings": warnings,
        "block_energies": block_energies(model, &r.u),
        "reaction_forces": reactions_json(case, &r.reactions),
        "final_strain_energy": en.strain,
        "final_hourglass_energy": en.hourglass,
        "hourglass_energy_share": if en.strain > 0.0 { en.hourglass / en.strain } else { 0.0 },
        "max_abs_displacement": max_abs(&r.u),
    });
    let newton = json!({
        "tolerance": case.newton.tolerance,
        "max_iterations": case.newton.max_iterations,
        "increments_requested": case.newton.increments,
        "increments": r.increments.len(),
        "cutbacks": r.cutbacks,
        "iterations": r.iterations,
        "factorisations": r.factorisations,
        "ldlt_factorisations": r.ldlt_factorisations,
        "lu_factorisations": r.lu_factorisations,
        "force_passes": r.force_passes,
        "krylov_iterations": r.krylov_iterations,
        "final_error_estimate": r.error_estimate,
        "final_residual": r.residual,
        "reaction_scale": r.reaction_scale,
        "tangent_positive_definite": r.tangent_positive_definite,
        "free_dofs": r.free_dofs,
        "matrix_nonzeros": r.matrix_nonzeros,
        "wall_seconds": r.wall_seconds,
        "assembly_seconds": r.assembly_seconds,
        "factorisation_seconds": r.factorisation_seconds,
        "total_seconds": total_seconds,
        "history": r.increments,
    });
    merged(summary_head(case, "newton"), [summary, newton])
}

/// Final strain and hourglass energy of each element block (`summary.json` `block_energies`).
fn block_energies(model: &crate::model::Model, u: &[[f64; 3]]) -> serde_json::Value {
    let parts = model.block_energies(u);
    serde_json::Value::Array(
        model
            .blocks
            .iter()
            .zip(parts)
            .map(|(b, e)| {
                json!({
                    "block": b.name(),
                    "strain_energy": e.strain,
                    "hourglass_energy": e.hourglass,
                    "hourglass_energy_share": if e.strain > 0.0 { e.hourglass / e.strain } else { 0.0 },
                })
            })
            .collect(),
    )
}

/// `{"contact": {...}}`: the case's contact block (as in mesh.json) and the run's figures;
/// `{}` without contact.
fn contact_summary(case: &Case, report: Option<&crate::contact::ContactReport>) -> serde_json::Value {
    match (case.model.contact.as_deref(), report) {
        (Some(c), Some(r)) => {
            let mut v = crate::case::contact_json(c);
            if let (serde_json::Value::Object(m), Ok(serde_json::Value::Object(rm))) = (&mut v, serde_json::to_value(r))
            {
                m.extend(rm);
            }
            json!({ "contact": v })
        }
        _ => json!({}),
    }
}

/// `value` (an object) followed by the fields of `extra` (an object).
fn merged_value(value: serde_json::Value, extra: serde_json::Value) -> serde_json::Value {
    match value {
        serde_json::Value::Object(m) => merged(m, [extra]),
        other => other,
    }
}

/// Which backend runs the iterations (`tled run --backend`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Backend {
    /// f64 on the CPU threads (rayon).
    #[default]
    Cpu,
    /// f32 compute shaders through wgpu (solver::gpu), on any adapter wgpu finds.
    Gpu,
}

/// An opened GPU device for [`run_case_backend`] (cannot be built without the `gpu` feature).
pub struct GpuHandle {
    #[cfg(feature = "gpu")]
    pub gpu: crate::gpu::Gpu,
}

/// Summary fields naming the backend (and the adapter).
fn backend_json(gpu: Option<&GpuHandle>) -> serde_json::Value {
    match gpu {
        None => json!({"backend": "cpu", "precision": "f64"}),
        #[cfg(feature = "gpu")]
        Some(g) => json!({"backend": "gpu", "gpu_adapter": g.gpu.describe(), "precision": "f32"}),
        #[cfg(not(feature = "gpu"))]
        Some(_) => unreachable!("a GpuHandle cannot exist without the gpu feature"),
    }
}

/// Open `backend` for `case`: None for the CPU; for the GPU, an error naming the missing feature
/// when the case uses something the GPU backend does not implement, or when no adapter exists
/// (both are invalid input for this backend: exit status 2).
pub fn open_backend(backend: Backend, case: &Case) -> Result<Option<GpuHandle>> {
    match backend {
        Backend::Cpu => Ok(None),
        #[cfg(feature = "gpu")]
        Backend::Gpu => {
            if case.solver == crate::case::SolverKind::Newton {
                return Err(Error::one(
                    crate::error::Diagnostic::new(
                        "--backend gpu cannot run this case: solver.type = \"newton\" (a sparse direct solve) runs on the CPU only",
                    )
                    .in_file(&case.path)
                    .at("solver.type")
                    .hint("run it with --backend cpu, or with solver.type = \"dr\" on the GPU"),
                ));
            }
            if case.output.every > 0 {
                return Err(Error::one(
                    crate::error::Diagnostic::new(format!(
                        "--backend gpu cannot run this case: output.every = {} (a time series) is written by the CPU backend only",
                        case.output.every
                    ))
                    .in_file(&case.path)
                    .at("output.every")
                    .hint("run it with --backend cpu, or without output.every"),
                ));
            }
            if let Some(why) = crate::gpu::unsupported(&case.model) {
                return Err(Error::one(
                    crate::error::Diagnostic::new(format!("--backend gpu cannot run this case: {why}"))
                        .in_file(&case.path)
                        .hint("run it with --backend cpu"),
                ));
            }
            let gpu = crate::gpu::Gpu::new().map_err(Error::msg)?;
            Ok(Some(GpuHandle { gpu }))
        }
        #[cfg(not(feature = "gpu"))]
        Backend::Gpu => {
            let _ = case;
            Err(Error::msg("--backend gpu: this tled was built without the `gpu` cargo feature"))
        }
    }
}

/// [`run_case`] on the chosen backend (None: CPU).
pub fn run_case_backend(
    case: &Case,
    out_dir: &Path,
    progress: Option<crate::integrator::Progress>,
    gpu: Option<&GpuHandle>,
) -> Result<(TledResult, serde_json::Value)> {
    match gpu {
        None => run_case(case, out_dir, progress),
        #[cfg(feature = "gpu")]
        Some(g) => run_case_with(
            case,
            out_dir,
            // open_backend refuses output.every on the GPU: no snapshots are asked for here.
            |_snapshots| crate::gpu::tled_run(&g.gpu, &case.model, &case.tled, progress),
            backend_json(gpu),
        ),
        #[cfg(not(feature = "gpu"))]
        Some(_) => unreachable!("a GpuHandle cannot exist without the gpu feature"),
    }
}

/// The case's solve on the chosen backend (None: CPU) without writing anything: TLED or DR by
/// `solver.type`, and its summary (what `summary.json` would hold, with the backend fields). For
/// callers that keep the results in memory (the Python bindings).
pub fn solve_in_memory(case: &Case, gpu: Option<&GpuHandle>) -> Result<Solved> {
    crate::case::limits::initial_contact(case)?;
    let t0 = std::time::Instant::now();
    if case.solver == crate::case::SolverKind::Newton {
        if gpu.is_some() {
            return Err(Error::msg("solver.type = \"newton\" runs on the CPU only: run it with backend \"cpu\""));
        }
        let r = newton::run(&case.model, &case.newton, None)?;
        let s = merged_value(newton_summary_json(case, &r, t0.elapsed().as_secs_f64()), backend_json(None));
        return Ok(Solved::Newton(r, s));
    }
    if case.solver == crate::case::SolverKind::Dr {
        let r = match gpu {
            None => crate::integrator::dr::run(&case.model, &case.dr, None),
            #[cfg(feature = "gpu")]
            Some(g) => crate::gpu::dr_run(&g.gpu, &case.model, &case.dr, None),
            #[cfg(not(feature = "gpu"))]
            Some(_) => unreachable!("a GpuHandle cannot exist without the gpu feature"),
        }
        .map_err(|e| with_contact_note(case, e))?;
        let s = merged_value(dr_summary_json(case, &r, t0.elapsed().as_secs_f64()), backend_json(gpu));
        Ok(Solved::Dr(r, s))
    } else {
        let r = match gpu {
            None => tled::run(&case.model, &case.tled, None),
            #[cfg(feature = "gpu")]
            Some(g) => crate::gpu::tled_run(&g.gpu, &case.model, &case.tled, None),
            #[cfg(not(feature = "gpu"))]
            Some(_) => unreachable!("a GpuHandle cannot exist without the gpu feature"),
        }
        .map_err(|e| with_contact_note(case, e))?;
        let s = merged_value(summary_json(case, &r, t0.elapsed().as_secs_f64()), backend_json(gpu));
        Ok(Solved::Tled(r, s))
    }
}

/// What [`solve_in_memory`] returns: the solver's result and the summary.
pub enum Solved {
    Tled(TledResult, serde_json::Value),
    Dr(DrResult, serde_json::Value),
    Newton(NewtonResult, serde_json::Value),
}

/// [`run_dr_case`] on the chosen backend (None: CPU).
pub fn run_dr_case_backend(
    case: &Case,
    out_dir: &Path,
    progress: Option<crate::integrator::Progress>,
    gpu: Option<&GpuHandle>,
) -> Result<(DrResult, serde_json::Value)> {
    match gpu {
        None => run_dr_case(case, out_dir, progress),
        #[cfg(feature = "gpu")]
        Some(g) => run_dr_case_with(
            case,
            out_dir,
            || crate::gpu::dr_run(&g.gpu, &case.model, &case.dr, progress),
            backend_json(gpu),
        ),
        #[cfg(not(feature = "gpu"))]
        Some(_) => unreachable!("a GpuHandle cannot exist without the gpu feature"),
    }
}
