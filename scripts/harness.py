"""Harness: run the solver and the oracles on a case, compare them, cache oracle results.

Conventions (fixed by the column slice; every later case follows them):
- run directories live under ``runs/<case>/<scene>/``: ``mesh.vtu`` + ``mesh.json`` (from
  ``tled mesh``), ``tled/`` (``tled run`` output), and oracle results in a cache
  ``runs/oracle_cache/<hash>/<element>/`` keyed by the SHA-256 of the oracle's inputs (mesh,
  materials, node sets, boundary conditions), so scenes that differ only in solver settings share
  one oracle solve and a stale stored result is detected;
- errors are computed at the solver's nodes: d_i = |u_solver(X_i) - u_oracle(X_i)|;
  "relative" errors divide by the imposed displacement magnitude.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RUNS = ROOT / "runs"
TLED = ROOT / "target" / "release" / "tled"


def _bindings():
    """The Python bindings (package ``tled``, built by scripts/setup.sh from solver/python), or
    None: then the harness runs the CLI. ``TLED_HARNESS_CLI=1`` forces the CLI."""
    if os.environ.get("TLED_HARNESS_CLI") == "1":
        return None
    try:
        import tled  # noqa: PLC0415
    except ImportError:
        return None
    return tled


BINDINGS = _bindings()


def log(msg: str) -> None:
    print(f"[harness {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def tled_cmd(*args: str) -> subprocess.CompletedProcess:
    if not TLED.exists():
        raise FileNotFoundError(f"{TLED} is missing: run scripts/setup.sh (cargo build --release)")
    return subprocess.run([str(TLED), *args], capture_output=True, text=True)


def scenes(case_toml: Path) -> list[str]:
    p = tled_cmd("scenes", str(case_toml))
    if p.returncode != 0:
        raise RuntimeError(p.stderr)
    return p.stdout.split()


def toml_literal(v) -> str:
    """A Python value (bool, int, float, str, list, dict) as a TOML value, for ``--set``."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float, str)):
        return json.dumps(v)  # numbers as repr (exact), strings with TOML-compatible escapes
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(str(k))} = {toml_literal(x)}" for k, x in v.items()) + " }"
    return "[" + ", ".join(toml_literal(x) for x in v) + "]"


def set_args(overrides: dict | None) -> list[str]:
    """``--set key=value`` arguments of ``tled run/mesh/check`` for the overrides (a dict of dotted
    key paths into the case file: ``{"solver.dt_safety": 0.5}``)."""
    return [a for k, v in (overrides or {}).items() for a in ("--set", f"{k}={toml_literal(v)}")]


def export_mesh(case_toml: Path, scene: str | None, out_dir: Path, overrides: dict | None = None) -> Path:
    """``tled mesh``: the mesh and the resolved problem the oracles read (of the case with
    ``overrides`` applied, as :func:`run_solver`)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    args = ["mesh", str(case_toml), "--out", str(out_dir / "mesh.vtu")]
    if scene:
        args += ["--scene", scene]
    args += set_args(overrides)
    p = tled_cmd(*args)
    if p.returncode != 0:
        raise RuntimeError(f"tled mesh failed:\n{p.stderr}")
    return out_dir


def read_vtu_points(path: Path, field: str) -> np.ndarray:
    import meshio

    m = meshio.read(path)
    return np.asarray(m.point_data[field], dtype=float)


def run_solver_inprocess(case_toml: Path, scene: str | None, out_dir: Path, threads: int | None = None,
                         overrides: dict | None = None) -> dict:
    """As :func:`run_solver` through the Python bindings (same outputs written to ``out_dir``, the
    arrays taken from memory instead of result.vtu). "stderr" holds the error message, if any;
    "returncode" is the CLI's exit status for the same outcome; "result" the bindings' Result."""
    tled = BINDINGS
    t0 = time.perf_counter()
    try:
        model = tled.load(case_toml, scene, set=overrides)
        r = model.run(out=out_dir, threads=threads)
    except tled.TledError as e:
        res = {"ok": False, "stderr": str(e), "returncode": e.exit_status, "process_seconds": time.perf_counter() - t0,
               "bindings": True}
        f = out_dir / "failure.json"
        res["failure"] = json.loads(f.read_text()) if e.exit_status == 3 and f.exists() else {"diagnosis": [str(e)]}
        return res
    converged = r.status != "not_converged"
    res = {"ok": converged, "stderr": "", "returncode": 0 if converged else 5,
           "process_seconds": time.perf_counter() - t0, "bindings": True,
           "summary": r.summary, "u": np.asarray(r.u, dtype=float), "result": r}
    if not converged:
        res["not_converged"] = True
        res["stderr"] = r.summary.get("warning") or "not converged"
    return res


def run_solver(case_toml: Path, scene: str | None, out_dir: Path, threads: int | None = None,
               overrides: dict | None = None, cli: bool | None = None) -> dict:
    """``tled run``. Returns {"summary", "u" (N×3), "ok", "stderr"}; on a stopped run ok=False and
    the diagnosis is in "failure". ``overrides``: values changed on top of the scene, dotted key
    paths into the case file (``{"solver.max_iterations": 400}``; ``tled run --set``, the bindings'
    ``set=``). In-process through the bindings when they are importable (``cli=True`` or
    ``TLED_HARNESS_CLI=1``: the CLI in a subprocess)."""
    if BINDINGS is not None and not cli:
        return run_solver_inprocess(case_toml, scene, out_dir, threads, overrides)
    args = ["run", str(case_toml), "--out", str(out_dir)]
    if scene:
        args += ["--scene", scene]
    args += set_args(overrides)
    if threads:
        args += ["--threads", str(threads)]
    t0 = time.perf_counter()
    p = tled_cmd(*args)
    wall = time.perf_counter() - t0
    res = {"ok": p.returncode == 0, "stderr": p.stderr, "returncode": p.returncode, "process_seconds": wall}
    if p.returncode == 0:
        res["summary"] = json.loads((out_dir / "summary.json").read_text())
        res["u"] = read_vtu_points(out_dir / "result.vtu", "displacement")
    elif (out_dir / "summary.json").exists() and (out_dir / "not_converged.vtu").exists():
        # DR stopped by its iteration limit: a marked, non-final state (exit status 5)
        res["summary"] = json.loads((out_dir / "summary.json").read_text())
        res["u"] = read_vtu_points(out_dir / "not_converged.vtu", "displacement")
        res["not_converged"] = True
    else:
        f = out_dir / "failure.json"
        res["failure"] = json.loads(f.read_text()) if f.exists() else {"diagnosis": [p.stderr.strip()]}
    return res


def mesh_content_digest(path: Path) -> bytes:
    """SHA-256 of a mesh file's content as meshio reads it (points, cell blocks, cell data), not of
    its bytes: the same mesh written as ASCII or binary VTU, compressed or not, hashes the same."""
    import meshio
    import numpy as np

    m = meshio.read(path)
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(m.points, dtype=np.float64).tobytes())
    for block in m.cells:
        h.update(block.type.encode())
        h.update(np.ascontiguousarray(block.data, dtype=np.int64).tobytes())
    for name in sorted(m.cell_data):
        h.update(name.encode())
        for arr in m.cell_data[name]:
            h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
    return h.digest()


def oracle_key(problem_dir: Path) -> str:
    """Hash of what the oracle solution depends on: the oracle's code, the mesh (its content:
    [`mesh_content_digest`]) and the physics in mesh.json (not the solver settings: scenes that differ only there share one solve)."""
    prob = json.loads((problem_dir / "mesh.json").read_text())
    physics = {k: prob[k] for k in ("element_sets", "node_sets", "boundary_conditions", "loaded_sets")}
    if prob.get("contact") is not None:
        # master surface, slave set, side, tolerance; not the description of the Rust solver's
        # triangulation of an analytic master (the oracle uses the analytic surface)
        c = json.loads(json.dumps(prob["contact"]))
        if c.get("master", {}).get("type") == "ellipsoid":
            for k in ("divisions", "num_triangles", "max_chord_error"):
                c["master"].pop(k, None)
        physics["contact"] = c
    for es in physics["element_sets"]:
        es.pop("formulation", None)  # the oracle uses its own element
    h = hashlib.sha256()
    # the oracle's own code: a changed oracle invalidates its stored results
    for src in sorted((ROOT / "oracles").glob("*.py")):
        h.update(src.read_bytes())
    h.update(mesh_content_digest(problem_dir / "mesh.vtu"))
    h.update(json.dumps(physics, sort_keys=True).encode())
    return h.hexdigest()[:16]


def oracle_ranks() -> int:
    """MPI ranks for oracle solves: ``TLED_ORACLE_RANKS`` (default 1: serial, no mpirun)."""
    v = os.environ.get("TLED_ORACLE_RANKS", "1")
    try:
        n = int(v)
    except ValueError:
        raise ValueError(f"TLED_ORACLE_RANKS = {v!r} is not an integer") from None
    if n < 1:
        raise ValueError(f"TLED_ORACLE_RANKS = {n} must be >= 1")
    return n


def oracle_cmd(problem_dir: Path, element: str, out: Path, extra: list[str] | None = None,
               ranks: int | None = None) -> tuple[list[str], dict]:
    """The oracle's command line and environment; with ranks > 1 under ``mpirun -n ranks`` (dolfinx
    distributes the mesh, rank 0 gathers and writes the result, the same as serial within the
    solver tolerance: tests/oracle/test_mpi.py)."""
    ranks = oracle_ranks() if ranks is None else ranks
    cmd = [sys.executable, str(ROOT / "oracles" / "fenicsx_up.py"), str(problem_dir), "--element", element,
           "--out", str(out)] + list(extra or [])
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    if ranks > 1:
        # Open MPI (Debian's): more ranks than cores allowed; CI runs as root
        cmd = ["mpirun", "-n", str(ranks), "--oversubscribe"] + cmd
        env.update({"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1", "OMPI_MCA_rmaps_base_oversubscribe": "1"})
    return cmd, env


def run_oracle(problem_dir: Path, element: str, extra: list[str] | None = None, force: bool = False,
               ranks: int | None = None) -> dict:
    """Solve with the FEniCSx u-p oracle (cached by input hash). Returns result.json plus "u".
    ``ranks`` (default ``TLED_ORACLE_RANKS``, 1) > 1 solves under mpirun; the cache key does not
    include it (the result is the same)."""
    key = oracle_key(problem_dir)
    tag = element + ("-" + "-".join(a.strip("-") for a in extra) if extra else "")
    out = RUNS / "oracle_cache" / key / tag
    out.parent.mkdir(parents=True, exist_ok=True)
    # one solve per cache entry even when reports run side by side (run_reports.py --parallel):
    # the second process waits on the lock and then reads the first one's result
    solved = False
    with open(out.parent / f".{tag}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if force or not (out / "result.json").exists():
            solved = True
            log(f"oracle {element} on {problem_dir} -> {out}")
            cmd, env = oracle_cmd(problem_dir, element, out, extra, ranks)
            p = subprocess.run(cmd, capture_output=True, text=True, env=env)
            if p.returncode != 0:
                raise RuntimeError(f"oracle failed ({' '.join(cmd)}):\n{p.stderr[-4000:]}")
        else:
            log(f"oracle {element}: cached result {out}")
    res = json.loads((out / "result.json").read_text())
    res["u"] = np.load(out / "displacement.npy")
    res["dir"] = str(out)
    res["input_hash"] = key
    # whether this call solved (False: the cache held the result, or another process solved it
    # while this one waited on the lock): a caller that times the solve must know which
    res["solved_here"] = solved
    return res


def imposed_magnitude(problem_dir: Path) -> float:
    prob = json.loads((problem_dir / "mesh.json").read_text())
    mags = [np.linalg.norm([bc["value"][d] for d in bc["dofs"]]) for bc in prob["boundary_conditions"] if bc["kind"] == "displacement"]
    return float(max(mags)) if mags else 1.0


def nodal_errors(u: np.ndarray, u_ref: np.ndarray, scale: float) -> dict:
    """Max, mean and RMS of |u - u_ref| over the nodes [m], and relative to ``scale``."""
    d = np.linalg.norm(u - u_ref, axis=1)
    i = int(np.argmax(d))
    return {
        "max_m": float(d.max()), "mean_m": float(d.mean()), "rms_m": float(np.sqrt((d**2).mean())),
        "max_rel": float(d.max() / scale), "mean_rel": float(d.mean() / scale), "rms_rel": float(np.sqrt((d**2).mean()) / scale),
        "argmax_node": i,
    }
