//! Check-time limits: what a run would stop on before its first step is an input error of the
//! case (so `tled check` reports it, exit status 2, naming the field): coordinates that are not
//! finite (after `mesh.scale`), generated meshes too large for memory, nodes no element uses, a
//! time step above the stable limit, a step count beyond reason, a fixed DR `a0` outside (0, Am); and, when a run starts and in
//! `tled check`, contact slave nodes that start inside the master ([`initial_contact`]).

use std::path::Path;

use crate::case::schema::{CaseFile, SolverKind};
use crate::error::{Collector, Diagnostic, Result};
use crate::integrator::dr::{A0Mode, DrParams};
use crate::integrator::tled::{TimeStep, TledParams};
use crate::model::Model;

/// Most files a TLED time series (`output.every`) may write: `result_NNNN.vtu` has four digits.
pub const MAX_SERIES_FRAMES: usize = 9_999;

/// Most element-steps (elements × steps) a TLED run may ask for: at 10 ns per element-step,
/// about four months of one core. A larger figure is a unit error (a density in g/cm³, a
/// modulus in Pa meant as kPa ...), not a plan.
pub const MAX_ELEMENT_STEPS: f64 = 1e15;

/// Largest case file read [bytes]: a case file is a page of TOML; a bigger "case file" is a
/// wrong path (`/dev/zero`, a mesh) and is not read to the end of memory.
pub const MAX_CASE_FILE_BYTES: u64 = 4 << 20;

/// Read a case file: UTF-8, at most [`MAX_CASE_FILE_BYTES`] (read once, so `/dev/stdin` works).
pub fn read_case_file(path: &Path) -> Result<String> {
    use std::io::Read;
    let err = |msg: String| crate::error::Error::one(Diagnostic::new(msg).in_file(path));
    let file = std::fs::File::open(path).map_err(|e| err(format!("cannot read the case file: {e}")))?;
    let mut bytes = Vec::new();
    file.take(MAX_CASE_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| err(format!("cannot read the case file: {e}")))?;
    if bytes.len() as u64 > MAX_CASE_FILE_BYTES {
        return Err(err(format!(
            "the case file is larger than {} MiB: not a case file (a case file is TOML text; meshes are separate files)",
            MAX_CASE_FILE_BYTES >> 20
        )));
    }
    String::from_utf8(bytes).map_err(|e| err(format!("cannot read the case file: not UTF-8 text ({e})")))
}

/// Most cells a generated mesh may have (the box generator's cap, applied to the ellipsoid).
pub const MAX_GENERATED_CELLS: usize = 20_000_000;

/// Memory a model needs per hex8 element, about [bytes]: connectivity, shape-function
/// derivatives, the per-element state and scratch of the solvers and the output fields.
pub const BYTES_PER_ELEMENT: f64 = 600.0;

/// The ellipsoid generator's cell count n³ + 6 n² m, refused above [`MAX_GENERATED_CELLS`]
/// before anything is allocated, with the memory estimate.
pub fn ellipsoid_cells(n_core: usize, n_shell: usize, file: &Path) -> Option<Diagnostic> {
    let (n, m) = (n_core as f64, n_shell as f64);
    let cells = n * n * n + 6.0 * n * n * m;
    (cells > MAX_GENERATED_CELLS as f64).then(|| {
        Diagnostic::new(format!(
            "mesh.n_core = {n_core}, mesh.n_shell = {n_shell} give {cells:.3e} cells (n_core³ + 6 n_core² n_shell), more than {:.0e}; the model would need about {:.0} GB",
            MAX_GENERATED_CELLS as f64,
            cells * BYTES_PER_ELEMENT / 1e9
        ))
        .in_file(file)
        .at("mesh.n_core")
    })
}

/// A file mesh's coordinates after `mesh.scale`: every one must be finite.
pub fn scaled_coordinates(mesh: &crate::mesh::Mesh, scale: f64, file: &Path) -> Option<Diagnostic> {
    let (i, x) = mesh.nodes.iter().enumerate().find(|(_, x)| x.iter().any(|v| !v.is_finite()))?;
    Some(
        Diagnostic::new(format!(
            "mesh.scale = {scale:e}: {} has the coordinates {x:?} after scaling, not finite",
            mesh.node_label(i)
        ))
        .in_file(file)
        .at("mesh.scale"),
    )
}

/// Validate the built model against what its run needs before the first step.
pub fn check(model: &Model, spec: &CaseFile, tled: &TledParams, dr: &DrParams, file: &Path) -> Result<()> {
    let mut c = Collector::default();
    if let Some(i) = model.mass.iter().position(|&m| !(m > 0.0)) {
        let unused = model.mass.iter().filter(|&&m| !(m > 0.0)).count();
        c.push(
            Diagnostic::new(format!(
                "{unused} node(s) belong to no element ({} at {:?} is the first): they have no mass",
                model.node_label(i),
                model.nodes[i]
            ))
            .in_file(file)
            .at("mesh")
            .hint("remove the unused nodes (geometry points of a Gmsh file: export only the volume's nodes, or `Mesh.SaveAll = 0`)"),
        );
    }
    match spec.solver.kind {
        SolverKind::Tled => check_tled(model, tled, spec.output.every, file, &mut c),
        SolverKind::Dr => check_dr(model, dr, file, &mut c),
        SolverKind::Newton => check_newton(model, file, &mut c),
    }
    c.finish()
}

/// Contact slave nodes that start on the wrong side of the master by more than the tolerance
/// (unless `contact.resolve_initial_penetration`): an input error naming the slave set, the
/// deepest node, where it is and how deep. Checked when a run starts (before the first step)
/// and by `tled check`, not on every load: it needs the master's search structures (about a
/// second for a 50 000-triangle skull), which only a run or a check should pay for.
pub fn initial_contact(case: &crate::case::Case) -> Result<()> {
    let Some(contact) = case.model.contact.as_deref() else {
        return Ok(());
    };
    if contact.resolve_initial_penetration {
        return Ok(());
    }
    let Some(p) = contact.initial_penetration(&case.model.nodes) else { return Ok(()) };
    Err(crate::error::Error::one(
        Diagnostic::new(format!(
            "{} node(s) of the slave set '{}' start inside the master (side = \"{}\") by more than the tolerance {:e} m: the deepest, {} at {:?}, by {:.4e} m",
            p.nodes,
            contact.slave_set,
            contact.side.name(),
            contact.tolerance,
            case.model.node_label(p.node),
            p.position,
            p.depth
        ))
        .in_file(&case.path)
        .at("contact.slave")
        .hint("the first step would snap them onto the master; move the master or the mesh, check contact.side, or set contact.resolve_initial_penetration = true to accept that")
        .input(),
    ))
}

fn check_tled(model: &Model, p: &TledParams, every: usize, file: &Path, c: &mut Collector) {
    let (dt_cr, elem) = model.critical_dt();
    if !(dt_cr > 0.0 && dt_cr.is_finite()) {
        c.push(
            Diagnostic::new(format!(
                "the stable time step Δt_cr = {dt_cr:e} s (set by {}) is not a positive finite number: the density or the stiffness is out of range",
                model.element_label(elem)
            ))
            .in_file(file)
            .at("materials"),
        );
        return;
    }
    if p.end_time <= 0.0 {
        return;
    }
    match crate::integrator::tled::choose_dt(model, p) {
        Err(e) => c.diagnostics.extend(e.diagnostics.into_iter().map(|d| d.in_file(file))),
        Ok((dt, _, _)) => {
            let steps = (p.end_time / dt).ceil();
            let work = steps * model.num_elements().max(1) as f64;
            if !(work <= MAX_ELEMENT_STEPS) {
                let field = match p.time_step {
                    TimeStep::Explicit(_) => "solver.dt",
                    TimeStep::Safety(_) => "solver.end_time",
                };
                c.push(
                    Diagnostic::new(format!(
                        "end_time = {:e} s at Δt = {dt:.4e} s is {steps:.3e} steps × {} elements = {work:.3e} element-steps, more than {MAX_ELEMENT_STEPS:e} (months of computing)",
                        p.end_time,
                        model.num_elements()
                    ))
                    .in_file(file)
                    .at(field)
                    .hint("check the units of end_time, dt, the density and the moduli"),
                );
            }
            let frames = if every > 0 { (steps / every as f64).floor() } else { 0.0 };
            if frames > MAX_SERIES_FRAMES as f64 {
                c.push(
                    Diagnostic::new(format!(
                        "output.every = {every}: {steps:.0} steps would write {frames:.0} time-series files, more than {MAX_SERIES_FRAMES}"
                    ))
                    .in_file(file)
                    .at("output.every")
                    .hint(format!("take output.every ≥ {}", (steps / MAX_SERIES_FRAMES as f64).ceil())),
                );
            }
        }
    }
}

fn check_dr(model: &Model, p: &DrParams, file: &Path, c: &mut Collector) {
    let A0Mode::Fixed(a) = p.a0 else { return };
    // The state of the first iteration (dr::run): the prescribed values at pseudo time 0, or at
    // their end values without a loading phase.
    let (_, load) = crate::integrator::dr::load_schedule(model, p);
    let mut u0 = vec![[0.0; 3]; model.num_nodes()];
    model.constraints.apply(if load == 0 { f64::INFINITY } else { 0.0 }, &mut u0);
    match crate::integrator::dr::FictitiousMass::new(model, &u0, p.bound_factor) {
        Err(e) => c.diagnostics.extend(e.diagnostics.into_iter().map(|d| d.in_file(file))),
        Ok(fm) if !(a > 0.0 && a < fm.am) => c.push(
            Diagnostic::new(format!(
                "a0 = {a:e} 1/s² must lie in (0, Am) with Am = {:e} 1/s² for this mesh and material",
                fm.am
            ))
            .in_file(file)
            .at("solver.a0")
            .hint("run the adaptive variant (no solver.a0) once: its summary reports A0 and Am"),
        ),
        Ok(_) => {}
    }
}

/// Newton assembles element tangents: no contact, no nodal averaging (checked here so that
/// `tled check` says so before a run).
fn check_newton(model: &Model, file: &Path, c: &mut Collector) {
    for d in crate::integrator::newton::unsupported(model) {
        c.push(d.in_file(file).at("solver.type"));
    }
}

/// Most worker threads a run may ask for: four per logical CPU (more only add switching; a
/// figure far beyond it is a typo, and starting it exhausts the system's threads).
pub fn max_threads() -> usize {
    4 * std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// Refuse a thread count of 0 or above [`max_threads`] (`--threads`, `run(threads=...)`).
pub fn check_threads(threads: usize) -> Result<()> {
    let max = max_threads();
    if threads == 0 || threads > max {
        return Err(crate::error::Error::one(
            Diagnostic::new(format!(
                "threads = {threads}: must be between 1 and {max} (4 per logical CPU of this machine)"
            ))
            .at("threads"),
        ));
    }
    Ok(())
}
