"""CI regression baselines: measure a case at a coarse resolution and compare with its stored
baseline (``tests/baselines/<name>.json``).

``scripts/make_baselines.py`` is the only writer of the baselines; ``tests/test_baselines.py``
re-measures every case and fails on the messages of :func:`compare`. A measurement is: the
solver's figures (reaction forces, step or iteration counts, energies, largest displacement), the
nodal error against the case's oracle (``harness.nodal_errors``), and the oracle's identity (the
SHA-256 input hash ``harness.oracle_key``: the oracle's code, the mesh, the physics). Oracles
that are cheap (column, coarse ellipsoid: a few seconds) are re-solved in CI and compared with the
stored solution; the others (cylinder, P2/P1 at 24 k dofs ≈ 100 s) use the stored solution, which
is valid only while the input hash is unchanged: a changed hash fails with "rerun
make_baselines.py".
"""
from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import numpy as np

from scripts import harness as H
from scripts import report_common as R

BASELINES = H.ROOT / "tests" / "baselines"
SCHEMA = 1

CYL = "cases/cylinder/case.toml"
# name → (case file, scene, oracle element, oracle extra arguments, re-solve the oracle in CI)
CASES = {
    "column_tension": ("cases/column/case.toml", "tension", "q1p0", [], True),
    "ellipsoid_coarse": ("cases/ellipsoid/case.toml", "coarse", "q1p0", [], True),
    "cylinder_hexa_coarse": (CYL, "hexa_coarse", "q1p0", ["--increments", "10"], False),
    "cylinder_tet4_coarse": (CYL, "tet4_coarse", "p2p1", ["--increments", "10"], False),
    "cylinder_anp_coarse": (CYL, "anp_coarse", "p2p1", ["--increments", "10"], False),
    "cylinder_ianp_coarse": (CYL, "ianp_coarse", "p2p1", ["--increments", "10"], False),
}

# ---- tolerances (each a relative change from the baseline) ------------------------------------
# The solver is deterministic (every chunk of elements writes only its own slots, the nodal gather
# has a fixed order; no target-cpu=native), so a rerun of unchanged code on any x86-64 machine
# reproduces the baseline to the last bit; the tolerances only leave room for a change of code
# that reorders floating-point sums, and catch anything that changes the physics.
#
# Error against the oracle: may grow by at most 5 %. Reordered sums move the error by ~1e-12
# relative; the smallest change of the method worth noticing (κ_HG 0.075 → 0.05 on the column,
# a DR tolerance 10× looser on the ellipsoid) moves it by > 10 %. A smaller error passes (the
# comparison reports it, so the baseline can be tightened by make_baselines.py).
ERROR_GROWTH = 0.05
# Figures of a TLED run (damped to rest: no chaotic amplification of rounding): 1e-6, six orders
# above reordering noise and far below any physical change.
TLED_FIGURE_REL = 1e-6
# Figures of a DR run: it stops where its error estimate first falls below ε (1e-5 m on a 2 cm
# indentation, 5e-4 relative), so a code change that alters the iteration path legitimately moves
# the answer by up to ~ε/|u|; 2e-3 = 4 × that.
DR_FIGURE_REL = 2e-3
# DR iteration count: the stopping iteration moves with the path too; 5 % (≥ 2 iterations).
DR_ITERATIONS_REL = 0.05
# TLED step count: Δt = dt_safety × Δt_cr depends only on the mesh and the materials: exact.
# Re-solved oracle against the stored oracle solution: Newton stops at a 1e-10 relative residual
# and MUMPS is a direct solver, so a re-solve agrees to ~1e-9 of max |u|; 1e-6 of max |u|.
ORACLE_REL = 1e-6

# the figures compared, per solver type
TLED_FIGURES = ["reaction_forces", "max_abs_displacement", "final_strain_energy", "final_hourglass_energy",
                "final_kinetic_energy", "external_work", "damping_dissipation", "dt", "dt_cr"]
DR_FIGURES = ["reaction_forces", "max_abs_displacement", "final_strain_energy", "final_hourglass_energy"]


def git_commit() -> str:
    p = subprocess.run(["git", "-C", str(H.ROOT), "rev-parse", "--short=12", "HEAD"], capture_output=True, text=True)
    return p.stdout.strip() if p.returncode == 0 else "unknown"


def _figures(summary: dict) -> dict:
    keys = DR_FIGURES if summary["solver"] == "dr" else TLED_FIGURES
    out = {k: summary[k] for k in keys if k in summary}
    if summary["solver"] == "dr":
        out["iterations"] = summary["iterations"]
        out["status"] = summary["status"]
    else:
        out["steps"] = summary["steps"]
    return out


def measure(name: str, work: Path, baseline: dict | None = None, resolve: bool | None = None) -> dict:
    """Run the solver on the case and compare it with its oracle. The oracle is re-solved when the
    case says so (or ``resolve``), otherwise taken from ``baseline`` (the stored solution) —
    unless its input hash changed, in which case "oracle" says so and no error is computed."""
    case, scene, element, extra, cheap = CASES[name]
    resolve = cheap if resolve is None else resolve
    case_toml = H.ROOT / case
    d = work / name
    H.export_mesh(case_toml, scene, d)
    t0 = time.perf_counter()
    run = H.run_solver(case_toml, scene, d / "tled")
    wall = time.perf_counter() - t0
    if not run["ok"]:
        raise RuntimeError(f"{name}: the solver did not finish: {run.get('failure') or run['stderr']}")
    key = H.oracle_key(d)
    scale = H.imposed_magnitude(d)
    rec = {"schema": SCHEMA, "name": name, "case": case, "scene": scene, "solver": run["summary"]["solver"],
           "nodes": run["summary"]["nodes"], "elements": run["summary"]["elements"],
           "figures": _figures(run["summary"]), "solver_wall_seconds": wall, "imposed_magnitude_m": scale,
           "oracle": {"element": element, "extra": extra, "input_hash": key, "resolved_in_ci": cheap}}
    if resolve:
        o = H.run_oracle(d, element, extra or None)
        u_ref = np.asarray(o["u"], float)
        rec["oracle"].update({"u": u_ref.tolist(), "reaction_forces": o.get("reaction_forces"),
                              "num_dofs": o.get("num_dofs"), "source": "solved"})
    elif baseline is not None and baseline["oracle"]["input_hash"] == key:
        u_ref = np.asarray(baseline["oracle"]["u"], float)
        rec["oracle"].update({k: baseline["oracle"].get(k) for k in ("u", "reaction_forces", "num_dofs")})
        rec["oracle"]["source"] = "stored"
    else:
        rec["oracle"]["source"] = "stale"
        return rec
    u = np.asarray(run["u"], float)
    rec["_u"], rec["_u_ref"] = u, u_ref  # for tests; not written (keys starting with "_")
    if u_ref.shape != u.shape:
        raise RuntimeError(f"{name}: oracle solution {u_ref.shape} vs solver {u.shape}: not at the same nodes")
    rec["error"] = H.nodal_errors(u, u_ref, scale)
    return rec


def _rel_change(cur, ref) -> float:
    """max |cur − ref| / max |ref| over the components (vectors scaled by their largest entry)."""
    c, r = np.asarray(cur, float).ravel(), np.asarray(ref, float).ravel()
    den = np.abs(r).max()
    return float(np.abs(c - r).max() / den) if den > 0 else float(np.abs(c - r).max())


def compare(base: dict, cur: dict) -> tuple[list[str], list[str]]:
    """(failures, notes): every way ``cur`` has drifted from ``base`` beyond the tolerances above,
    each a sentence naming the case, the quantity, both values and the tolerance."""
    n = base["name"]
    fail, note = [], []
    rerun = "rerun `.venv/bin/python -m scripts.make_baselines " + n + "` if the change is intended"
    if cur["oracle"]["input_hash"] != base["oracle"]["input_hash"]:
        fail.append(f"{n}: the oracle's inputs changed (hash {cur['oracle']['input_hash']} ≠ stored "
                    f"{base['oracle']['input_hash']}: mesh, physics or oracle code): the stored oracle result is "
                    f"stale; rerun `.venv/bin/python -m scripts.make_baselines {n}` to re-solve it")
        return fail, note
    if cur["oracle"].get("source") == "solved" and "u" in base["oracle"]:
        ch = _rel_change(cur["oracle"]["u"], base["oracle"]["u"])
        if ch > ORACLE_REL:
            fail.append(f"{n}: the re-solved oracle ({cur['oracle']['element']}) differs from the stored one by "
                        f"{ch:.2e} of max |u| (tolerance {ORACLE_REL:.0e}) with the same inputs: the oracle is not "
                        f"reproducible here; {rerun}")
    for k in ("nodes", "elements"):
        if cur[k] != base[k]:
            fail.append(f"{n}: {k} = {cur[k]} (baseline {base[k]}): the mesh changed; {rerun}")
    e_cur, e_base = cur["error"]["max_m"], base["error"]["max_m"]
    if e_cur > e_base * (1 + ERROR_GROWTH):
        fail.append(f"{n}: max error against {base['oracle']['element']} grew from {e_base:.4e} m to {e_cur:.4e} m "
                    f"({e_cur / e_base:.3f}×, tolerance {1 + ERROR_GROWTH:.2f}×); {rerun}")
    elif e_cur < e_base * (1 - ERROR_GROWTH):
        note.append(f"{n}: max error improved from {e_base:.4e} m to {e_cur:.4e} m; make_baselines.py can tighten it")
    for k in ("rms_m",):
        if cur["error"][k] > base["error"][k] * (1 + ERROR_GROWTH):
            fail.append(f"{n}: {k} error grew from {base['error'][k]:.4e} to {cur['error'][k]:.4e} m "
                        f"(tolerance {1 + ERROR_GROWTH:.2f}×); {rerun}")
    bf, cf = base["figures"], cur["figures"]
    rel = DR_FIGURE_REL if base["solver"] == "dr" else TLED_FIGURE_REL
    for k, ref in bf.items():
        if k not in cf:
            fail.append(f"{n}: figure {k} is missing from the run")
            continue
        v = cf[k]
        if k == "steps" or k == "status":
            if v != ref:
                fail.append(f"{n}: {k} = {v} (baseline {ref}, must be equal); {rerun}")
        elif k == "iterations":
            if abs(v - ref) > max(2, DR_ITERATIONS_REL * ref):
                fail.append(f"{n}: DR iterations = {v} (baseline {ref}, tolerance ±{DR_ITERATIONS_REL:.0%}); {rerun}")
        elif k == "reaction_forces":
            for s, f in ref.items():
                ch = _rel_change(v.get(s, [np.nan] * 3), f)
                if not ch <= rel:
                    fail.append(f"{n}: reaction force on '{s}' = {v.get(s)} N drifted by {ch:.2e} relative from "
                                f"{f} N (tolerance {rel:.0e}); {rerun}")
        else:
            ch = _rel_change(v, ref)
            if not ch <= rel:
                fail.append(f"{n}: {k} = {v} drifted by {ch:.2e} relative from {ref} (tolerance {rel:.0e}); {rerun}")
    return fail, note


def load(name: str) -> dict:
    p = BASELINES / f"{name}.json"
    if not p.exists():
        raise FileNotFoundError(f"{p} is missing: run `.venv/bin/python -m scripts.make_baselines {name}`")
    return json.loads(p.read_text())


def provenance() -> dict:
    return {"generated_by": "scripts/make_baselines.py", "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "git_commit": git_commit(), "machine": R.machine(),
            "tolerances": {"error_growth": ERROR_GROWTH, "tled_figure_rel": TLED_FIGURE_REL,
                           "dr_figure_rel": DR_FIGURE_REL, "dr_iterations_rel": DR_ITERATIONS_REL,
                           "oracle_rel": ORACLE_REL}}
