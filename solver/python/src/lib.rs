//! `tled._native`: the Python bindings of the `tled` solver (wrapped by the Python package
//! `tled`, `python/tled/__init__.py`, which is the documented API).
//!
//! - a case is loaded from a case file ([`load_case`]) or built from arrays ([`case_from_arrays`],
//!   through [`tled::case::from_mesh_json`]: the case file's own validation and messages);
//! - [`Case::run`] runs TLED or DR with the GIL released, in memory or writing the CLI's outputs
//!   (`out`), and returns numpy arrays and the summary (`summary.json`'s content, as JSON text);
//! - every error is a `TledError` (a `ValueError`) whose message is the CLI's, with the
//!   diagnostics (file, location, message, hint) and the CLI's exit status as attributes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use tled::case::SolverKind;
use tled::error::{Diagnostic, Error};
use tled::mesh::{CellBlock, CellKind, Mesh};

create_exception!(
    _native,
    TledError,
    PyValueError,
    "An invalid input or a run stopped by the solver's checks; the message is the CLI's. \
     Attributes: diagnostics (list of dicts: file, location, message, hint), exit_status (the \
     CLI's: 2 invalid input, 3 run stopped by a diagnosis, 4 an output could not be written)."
);

/// The CLI's exit statuses, carried by the exception.
const INVALID_INPUT: u8 = 2;
const RUN_STOPPED: u8 = 3;

fn tled_err(py: Python<'_>, e: &Error, exit_status: u8) -> PyErr {
    let err = TledError::new_err(e.to_string());
    let attach = || -> PyResult<()> {
        let diags = PyList::empty(py);
        for d in &e.diagnostics {
            let x = PyDict::new(py);
            x.set_item("file", d.file.as_ref().map(|f| f.display().to_string()))?;
            x.set_item("location", d.location.clone())?;
            x.set_item("message", d.message.clone())?;
            x.set_item("hint", d.hint.clone())?;
            diags.append(x)?;
        }
        let v = err.value(py);
        v.setattr("diagnostics", diags)?;
        v.setattr("exit_status", exit_status)?;
        Ok(())
    };
    match attach() {
        Ok(()) => err,
        Err(other) => other,
    }
}

fn invalid(py: Python<'_>, d: Diagnostic) -> PyErr {
    tled_err(py, &Error::one(d), INVALID_INPUT)
}

fn vec3_array<'py>(py: Python<'py>, v: &[[f64; 3]]) -> Bound<'py, numpy::PyArray2<f64>> {
    let flat: Vec<f64> = v.iter().flatten().copied().collect();
    Array2::from_shape_vec((v.len(), 3), flat).expect("n × 3").into_pyarray(py)
}

/// A validated case, ready to run.
#[pyclass(module = "tled._native", name = "Case", frozen)]
struct PyCase {
    case: tled::case::Case,
}

/// A Python value as a TOML value (bool, int, float, str, and lists and dicts of them).
fn toml_value(v: &Bound<'_, PyAny>) -> Option<tled::case::overrides::toml::Value> {
    use pyo3::types::{PyBool, PyFloat, PyInt, PyString};
    if v.is_instance_of::<PyBool>() {
        return v.extract::<bool>().ok().map(tled::case::overrides::toml::Value::Boolean);
    }
    if v.is_instance_of::<PyInt>() {
        return v.extract::<i64>().ok().map(tled::case::overrides::toml::Value::Integer);
    }
    if v.is_instance_of::<PyFloat>() {
        return v.extract::<f64>().ok().map(tled::case::overrides::toml::Value::Float);
    }
    if v.is_instance_of::<PyString>() {
        return v.extract::<String>().ok().map(tled::case::overrides::toml::Value::String);
    }
    if let Ok(d) = v.downcast::<PyDict>() {
        let mut t = tled::case::overrides::toml::Table::new();
        for (k, x) in d.iter() {
            t.insert(k.extract::<String>().ok()?, toml_value(&x)?);
        }
        return Some(tled::case::overrides::toml::Value::Table(t));
    }
    if let Ok(items) = v.try_iter() {
        return items
            .map(|x| x.ok().and_then(|x| toml_value(&x)))
            .collect::<Option<Vec<_>>>()
            .map(tled::case::overrides::toml::Value::Array);
    }
    // numpy scalars and the like
    v.extract::<f64>().ok().map(tled::case::overrides::toml::Value::Float)
}

/// `set={"key.path": value}` as overrides.
fn overrides(py: Python<'_>, path: &Path, set: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<tled::case::Override>> {
    let mut out = Vec::new();
    for (k, v) in set.into_iter().flat_map(|d| d.iter()) {
        let key: String = k.extract().map_err(|_| {
            invalid(py, Diagnostic::new(format!("set: the key {k} is not a string")).in_file(path).at("set"))
        })?;
        let Some(value) = toml_value(&v) else {
            return Err(invalid(
                py,
                Diagnostic::new(format!(
                    "set[{key:?}] = {v}: not a case value (bool, int, float, str, or a list or dict of them)"
                ))
                .in_file(path)
                .at(key),
            ));
        };
        if key.is_empty() || key.split('.').any(|p| p.trim().is_empty()) {
            return Err(invalid(
                py,
                Diagnostic::new(format!("set: the key '{key}' is not a dotted path (a.b.c)")).in_file(path).at("set"),
            ));
        }
        out.push(tled::case::Override::new(key, value));
    }
    Ok(out)
}

/// Load and validate a case file (optionally one of its scenes, and with overrides
/// `set = {"key.path": value}` applied on top of it).
#[pyfunction]
#[pyo3(signature = (path, scene=None, set=None))]
fn load_case(
    py: Python<'_>,
    path: PathBuf,
    scene: Option<String>,
    set: Option<&Bound<'_, PyDict>>,
) -> PyResult<PyCase> {
    let set = overrides(py, &path, set)?;
    py.allow_threads(|| tled::case::load_with(&path, scene.as_deref(), &set))
        .map(|case| PyCase { case })
        .map_err(|e| tled_err(py, &e, INVALID_INPUT))
}

/// The scene names of a case file.
#[pyfunction]
fn scene_names(py: Python<'_>, path: PathBuf) -> PyResult<Vec<String>> {
    tled::case::scene_names(&path).map_err(|e| tled_err(py, &e, INVALID_INPUT))
}

/// A case from arrays: `nodes` (N, 3) [m]; `blocks` a list of (E, 8) hex8 or (E, 4) tet4
/// connectivity arrays (0-based node indices), block i holding the cells of element set i;
/// `node_sets` name → node indices; `spec_json` the rest of the case in the case-file schema
/// without `mesh` (element set i must select its cells with `cells = {tags = [i]}` and node
/// sets with `mesh_set`; the Python wrapper writes this). `label` names the model in messages.
#[pyfunction]
fn case_from_arrays(
    py: Python<'_>,
    nodes: PyReadonlyArray2<'_, f64>,
    blocks: Vec<PyReadonlyArray2<'_, i64>>,
    node_sets: BTreeMap<String, PyReadonlyArray1<'_, i64>>,
    spec_json: String,
    label: String,
) -> PyResult<PyCase> {
    let file = PathBuf::from(&label);
    let at = |field: String, msg: String| Diagnostic::new(msg).in_file(&file).at(field);
    let nv = nodes.as_array();
    if nv.ncols() != 3 {
        return Err(invalid(py, at("nodes".into(), format!("nodes has shape {:?}: expected (N, 3)", nv.shape()))));
    }
    let mut mesh = Mesh::default();
    for (i, row) in nv.rows().into_iter().enumerate() {
        let x = [row[0], row[1], row[2]];
        if x.iter().any(|v| !v.is_finite()) {
            return Err(invalid(py, at(format!("nodes[{i}]"), format!("nodes[{i}] = {x:?} is not finite"))));
        }
        mesh.nodes.push(x);
    }
    let n = mesh.nodes.len();
    for (bi, conn) in blocks.iter().enumerate() {
        let field = format!("element_sets[{bi}].conn");
        let cv = conn.as_array();
        let kind = match cv.ncols() {
            8 => CellKind::Hex8,
            4 => CellKind::Tet4,
            k => {
                return Err(invalid(
                    py,
                    at(field, format!("conn has {k} columns: expected 8 (hex8) or 4 (tet4) node indices per cell")),
                ))
            }
        };
        let mut flat = Vec::with_capacity(cv.len());
        for (ci, row) in cv.rows().into_iter().enumerate() {
            for &v in row {
                if v < 0 || v as usize >= n {
                    return Err(invalid(
                        py,
                        at(
                            field.clone(),
                            format!("cell {ci} has node index {v}, outside [0, {n}) (nodes has {n} rows)"),
                        ),
                    ));
                }
                flat.push(v as usize);
            }
        }
        let cells = flat.len() / kind.nodes_per_cell();
        mesh.blocks.push(CellBlock { kind, conn: flat, tags: vec![bi as i32; cells], ids: Vec::new() });
    }
    for (name, ids) in &node_sets {
        let mut v = Vec::with_capacity(ids.len());
        for &i in ids.as_array().iter() {
            if i < 0 || i as usize >= n {
                return Err(invalid(
                    py,
                    at(format!("node_sets.{name}"), format!("node index {i} is outside [0, {n}) (nodes has {n} rows)")),
                ));
            }
            v.push(i as usize);
        }
        v.sort_unstable();
        v.dedup();
        mesh.node_sets.insert(name.clone(), v);
    }
    py.allow_threads(|| tled::case::from_mesh_json(mesh, &spec_json, &file))
        .map(|case| PyCase { case })
        .map_err(|e| tled_err(py, &e, INVALID_INPUT))
}

/// What a run returns before it becomes Python objects.
struct Outcome {
    status: String,
    u: Vec<[f64; 3]>,
    f_int: Vec<[f64; 3]>,
    reactions: Vec<[f64; 3]>,
    summary: serde_json::Value,
    /// (column names, rows) of energy.csv (TLED) or dr_history.csv (DR).
    history: (Vec<&'static str>, Vec<Vec<f64>>),
}

fn tled_outcome(r: tled::integrator::tled::TledResult, summary: serde_json::Value) -> Outcome {
    let cols = vec!["step", "time", "kinetic", "strain", "hourglass", "external_work", "damping_dissipation"];
    let rows = r
        .history
        .iter()
        .map(|s| vec![s.step as f64, s.time, s.kinetic, s.strain, s.hourglass, s.external_work, s.damping_dissipation])
        .collect();
    Outcome {
        status: "completed".into(),
        u: r.u,
        f_int: r.f_int,
        reactions: r.reactions,
        summary,
        history: (cols, rows),
    }
}

fn dr_outcome(r: tled::integrator::dr::DrResult, summary: serde_json::Value) -> Outcome {
    let cols = vec!["iteration", "A0", "rho", "error_estimate", "max_du", "rayleigh_quotient", "raised_elements"];
    let rows = r
        .history
        .iter()
        .map(|s| {
            vec![
                s.iteration as f64,
                s.a0,
                s.rho,
                s.error_estimate,
                s.max_du,
                s.rayleigh_quotient,
                s.raised_elements as f64,
            ]
        })
        .collect();
    Outcome {
        status: if r.converged() { "converged" } else { "not_converged" }.into(),
        u: r.u,
        f_int: r.f_int,
        reactions: r.reactions,
        summary,
        history: (cols, rows),
    }
}

fn newton_outcome(r: tled::integrator::newton::NewtonResult, summary: serde_json::Value) -> Outcome {
    let cols = vec!["load_factor", "iterations", "factorisations", "error_estimate", "residual"];
    let rows = r
        .increments
        .iter()
        .map(|s| vec![s.load_factor, s.iterations as f64, s.factorisations as f64, s.error_estimate, s.residual])
        .collect();
    Outcome {
        status: "converged".into(),
        u: r.u,
        f_int: r.f_int,
        reactions: r.reactions,
        summary,
        history: (cols, rows),
    }
}

fn solve(
    case: &tled::case::Case,
    out: Option<&Path>,
    gpu: Option<&tled::run::GpuHandle>,
) -> tled::error::Result<Outcome> {
    if case.solver == SolverKind::Newton {
        if gpu.is_some() {
            return Err(tled::error::Error::msg("solver.type = \"newton\" runs on the CPU only: use backend \"cpu\""));
        }
        return match out {
            Some(dir) => tled::run::run_newton_case(case, dir, None).map(|(r, s)| newton_outcome(r, s)),
            None => match tled::run::solve_in_memory(case, None)? {
                tled::run::Solved::Newton(r, s) => Ok(newton_outcome(r, s)),
                _ => unreachable!("a Newton case solves by Newton"),
            },
        };
    }
    let dr = case.solver == SolverKind::Dr;
    match (dr, out) {
        (false, Some(dir)) => tled::run::run_case_backend(case, dir, None, gpu).map(|(r, s)| tled_outcome(r, s)),
        (true, Some(dir)) => tled::run::run_dr_case_backend(case, dir, None, gpu).map(|(r, s)| dr_outcome(r, s)),
        (_, None) => Ok(match tled::run::solve_in_memory(case, gpu)? {
            tled::run::Solved::Tled(r, s) => tled_outcome(r, s),
            tled::run::Solved::Dr(r, s) => dr_outcome(r, s),
            tled::run::Solved::Newton(r, s) => newton_outcome(r, s),
        }),
    }
}

#[pymethods]
impl PyCase {
    /// Case name.
    #[getter]
    fn name(&self) -> String {
        self.case.name.clone()
    }
    #[getter]
    fn scene(&self) -> Option<String> {
        self.case.scene.clone()
    }
    /// "case" or "case/scene".
    #[getter]
    fn label(&self) -> String {
        self.case.label()
    }
    /// "tled", "dr" or "newton".
    #[getter]
    fn solver_type(&self) -> &'static str {
        match self.case.solver {
            SolverKind::Tled => "tled",
            SolverKind::Dr => "dr",
            SolverKind::Newton => "newton",
        }
    }
    #[getter]
    fn num_nodes(&self) -> usize {
        self.case.model.num_nodes()
    }
    #[getter]
    fn num_elements(&self) -> usize {
        self.case.model.num_elements()
    }
    /// Node coordinates (N, 3) [m].
    fn nodes<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray2<f64>> {
        vec3_array(py, &self.case.mesh.nodes)
    }
    /// The element sets in model order: dicts with name, formulation, material (name), model
    /// ("neo_hookean" / "svk"), youngs_modulus, poisson_ratio, density, conn (E, k) int64.
    fn element_sets<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let list = PyList::empty(py);
        for es in &self.case.element_sets {
            let k = es.formulation.cell_kind().nodes_per_cell();
            let conn: Vec<i64> = es.conn.iter().map(|&c| c as i64).collect();
            let d = PyDict::new(py);
            d.set_item("name", &es.name)?;
            d.set_item("formulation", es.formulation.name())?;
            d.set_item("material", &es.material_name)?;
            d.set_item("model", es.model.name())?;
            d.set_item("youngs_modulus", es.material.elastic.youngs_modulus)?;
            d.set_item("poisson_ratio", es.material.elastic.poisson_ratio)?;
            d.set_item("density", es.material.elastic.density)?;
            d.set_item("conn", Array2::from_shape_vec((conn.len() / k, k), conn).expect("E × k").into_pyarray(py))?;
            list.append(d)?;
        }
        Ok(list)
    }
    /// Node sets: name → sorted node indices (int64).
    fn node_sets<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (name, ids) in &self.case.node_sets {
            let v: Vec<i64> = ids.iter().map(|&i| i as i64).collect();
            d.set_item(name, v.into_pyarray(py))?;
        }
        Ok(d)
    }
    /// The resolved problem (what `tled mesh` writes as mesh.json), as JSON text.
    fn problem_json(&self, mesh_file: &str) -> String {
        self.case.problem_json(mesh_file).to_string()
    }
    /// `tled mesh`: write the mesh (.vtu) and the resolved problem (.json next to it).
    fn write_mesh(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.allow_threads(|| tled::run::write_mesh(&self.case, &path)).map_err(|e| tled_err(py, &e, 4))
    }
    /// Run the case's solver (TLED or DR) with the GIL released. `out`: also write the CLI's
    /// outputs there (result.vtu, summary.json, energy.csv / dr_history.csv, or failure.json);
    /// `threads`: worker threads (default: rayon's global pool, all cores). Returns a dict:
    /// status, u, f_int (N, 3), reactions (name → (3,)), J, von_mises (E,), summary (JSON
    /// text), history_columns, history (rows × columns).
    #[pyo3(signature = (out=None, threads=None, backend="cpu"))]
    fn run<'py>(
        &self,
        py: Python<'py>,
        out: Option<PathBuf>,
        threads: Option<usize>,
        backend: &str,
    ) -> PyResult<Bound<'py, PyDict>> {
        let backend = match backend {
            "cpu" => tled::run::Backend::Cpu,
            "gpu" => tled::run::Backend::Gpu,
            other => return Err(PyValueError::new_err(format!("backend = '{other}' is not known (known: cpu, gpu)"))),
        };
        // the CLI's --backend checks: a case the GPU backend cannot run, or no adapter, is bad
        // input (exit status 2 there, TledError with that status here)
        let gpu = py.allow_threads(|| tled::run::open_backend(backend, &self.case)).map_err(|e| tled_err(py, &e, 2))?;
        if let Some(t) = threads {
            tled::case::limits::check_threads(t).map_err(|e| tled_err(py, &e, INVALID_INPUT))?;
        }
        let case = &self.case;
        let gpu = gpu.as_ref();
        let out = out.as_deref();
        // The solve runs on its own thread; this one waits without the GIL and polls for
        // signals: Ctrl-C asks the solver to stop at its next step and raises KeyboardInterrupt
        // once it has (nothing is half-written; the interpreter stays usable).
        let result = std::thread::scope(|scope| -> PyResult<Result<tled::error::Result<Outcome>, String>> {
            let (tx, rx) = std::sync::mpsc::channel();
            scope.spawn(move || {
                let r = match threads {
                    None => Ok(solve(case, out, gpu)),
                    Some(t) => rayon::ThreadPoolBuilder::new()
                        .num_threads(t)
                        .build()
                        .map_err(|e| format!("cannot start {t} threads: {e}"))
                        .map(|pool| pool.install(|| solve(case, out, gpu))),
                };
                let _ = tx.send(r);
            });
            let mut signal: Option<PyErr> = None;
            let mut rx = rx;
            loop {
                // The receiver is Send, not Sync: it travels into the GIL-free closure and back.
                let (got, back) = py.allow_threads(move || (rx.recv_timeout(std::time::Duration::from_millis(50)), rx));
                rx = back;
                match got {
                    Ok(r) => {
                        return match signal {
                            Some(e) => {
                                tled::interrupt::clear();
                                Err(e)
                            }
                            None => Ok(r),
                        }
                    }
                    Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                        if signal.is_none() {
                            if let Err(e) = py.check_signals() {
                                tled::interrupt::request();
                                signal = Some(e);
                            }
                        }
                    }
                    // The solver thread panicked: the scope re-raises its panic.
                    Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                        return Ok(Err("the solver thread panicked".into()))
                    }
                }
            }
        })?;
        let outcome = match result {
            Err(msg) => return Err(PyValueError::new_err(msg)),
            Ok(Err(e)) => return Err(tled_err(py, &e, e.exit_status(RUN_STOPPED))),
            Ok(Ok(o)) => o,
        };
        let (j, vm) = py.allow_threads(|| case.model.element_fields(&outcome.u));
        let d = PyDict::new(py);
        d.set_item("status", &outcome.status)?;
        d.set_item("u", vec3_array(py, &outcome.u))?;
        d.set_item("f_int", vec3_array(py, &outcome.f_int))?;
        let reactions = PyDict::new(py);
        for (s, f) in case.model.loaded_sets.iter().zip(&outcome.reactions) {
            reactions.set_item(&s.name, f.to_vec().into_pyarray(py))?;
        }
        d.set_item("reactions", reactions)?;
        d.set_item("J", j.into_pyarray(py))?;
        d.set_item("von_mises", vm.into_pyarray(py))?;
        d.set_item("summary", outcome.summary.to_string())?;
        let (cols, rows) = outcome.history;
        let nc = cols.len();
        let flat: Vec<f64> = rows.iter().flatten().copied().collect();
        d.set_item("history_columns", cols)?;
        d.set_item("history", Array2::from_shape_vec((rows.len(), nc), flat).expect("rows × cols").into_pyarray(py))?;
        Ok(d)
    }
}

/// The native module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("TledError", m.py().get_type::<TledError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<PyCase>()?;
    m.add_function(wrap_pyfunction!(load_case, m)?)?;
    m.add_function(wrap_pyfunction!(case_from_arrays, m)?)?;
    m.add_function(wrap_pyfunction!(scene_names, m)?)?;
    Ok(())
}
