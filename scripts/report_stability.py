"""Stability on stiff and extreme cases: a sweep of real runs, each classified as

- ``stable``            TLED finished and the answer is right (checks below);
- ``converged``         DR converged and the answer is right;
- ``refused``           the input was rejected before running, with a message naming the field (exit 2);
- ``diagnosed-failure`` the solver stopped with a diagnosis (exit 3 with failure.json, or DR exit 5
                        "not converged" with not_converged.vtu);
- ``diagnosed-warning`` finished, the answer is wrong, and the solver said why: a warning in
                        summary.json (``warnings``) and on stderr (e.g. hourglass-dominated);
- ``stable (warned)`` / ``converged (warned)``: right, but with a warning (a false alarm);
- ``silent-garbage``    finished "ok" without a warning but the answer is wrong: NaN, J ≤ 0 in some element, energy not
                        settled (final KE/SE above ``KE_SE_MAX`` after a damped hold), or an error against the
                        exact answer beyond the stated threshold.

Exact answers: the closed-form homogeneous uniaxial solution of the solver's decoupled neo-Hookean
(block cases, ``cases/extreme``), or the FEniCSx Q1/P0 oracle on the same mesh (column cases,
``cases/column`` and ``cases/stiff``).

Writes reports/stability.md, reports/stability.json and reports/stability.png.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from scripts import harness as H
from scripts import report_common as R

EXTREME = H.ROOT / "cases" / "extreme" / "case.toml"
STIFF = H.ROOT / "cases" / "stiff" / "case.toml"
COLUMN = H.ROOT / "cases" / "column" / "case.toml"
OUT = H.RUNS / "stability"

# Thresholds of the "right answer" checks (stated in the report).
CF_REL_MAX = 0.01      # closed form: relative error of the axial nominal stress and of the lateral strain
ORACLE_REL_MAX = 0.05  # column: max nodal error against Q1/P0 on the same mesh / |imposed| (the reference's figure is 1.4 %)
KE_SE_MAX = 1e-2       # kinetic / strain energy at the end of a damped hold: at rest


# ---------------------------------------------------------------------------------------------
# Closed form: homogeneous uniaxial stress of the decoupled neo-Hookean (solver/src/material.rs)
#   Ψ = μ/2 (J^(−2/3) I1 − 3) + κ/2 (J − 1)²,  principal stretches (λ, s, s), J = λ s², I1 = λ² + 2 s².
#   Principal nominal stress P_i = ∂Ψ/∂λ_i = μ J^(−2/3) (λ_i − I1/(3 λ_i)) + κ J (J − 1) / λ_i.
#   Lateral faces free: P_2(λ, s) = 0 solved for s by Newton; axial P_1 = reaction / A0.
# ---------------------------------------------------------------------------------------------
def nh_principal_pk1(lam: float, s: float, mu: float, kappa: float) -> tuple[float, float]:
    j = lam * s * s
    i1 = lam * lam + 2 * s * s
    a = mu * j ** (-2.0 / 3.0)
    p1 = a * (lam - i1 / (3 * lam)) + kappa * j * (j - 1) / lam
    p2 = a * (s - i1 / (3 * s)) + kappa * j * (j - 1) / s
    return p1, p2


def uniaxial_closed_form(lam: float, youngs: float, nu: float) -> dict:
    """Lateral stretch s and axial nominal (P) and Cauchy (σ) stress for the axial stretch λ."""
    mu = youngs / (2 * (1 + nu))
    kappa = youngs / (3 * (1 - 2 * nu))
    s = lam ** -0.5  # incompressible guess
    for it in range(100):
        g = nh_principal_pk1(lam, s, mu, kappa)[1]
        h = 1e-7 * s
        dg = (nh_principal_pk1(lam, s + h, mu, kappa)[1] - nh_principal_pk1(lam, s - h, mu, kappa)[1]) / (2 * h)
        ds = -g / dg
        s += ds
        if abs(ds) < 1e-15 * s:
            break
    else:
        raise RuntimeError(f"Newton for the lateral stretch did not converge at λ = {lam}")
    p1, p2 = nh_principal_pk1(lam, s, mu, kappa)
    assert abs(p2) < 1e-9 * max(1.0, abs(p1)), p2
    j = lam * s * s
    return {"stretch": lam, "lateral_stretch": s, "J": j, "P_axial": p1, "sigma_axial": p1 * lam / j,
            "newton_iterations": it + 1, "mu": mu, "kappa": kappa}


# ---------------------------------------------------------------------------------------------
# Runs
# ---------------------------------------------------------------------------------------------
def variant_record(case: Path, scene: str | None, overrides: dict | None) -> dict:
    """What a cell ran: the case text, the scene and the overrides."""
    return {"case_text": case.read_text(), "scene": scene, "overrides": overrides or {}}


def reuse(d: Path, variant: dict) -> dict | None:
    """Development only (STABILITY_REUSE=1): the stored result of the same case, scene and
    overrides run by the current binary, instead of a new run."""
    f = d / "run.json"
    if not f.exists() or f.stat().st_mtime < H.TLED.stat().st_mtime:
        return None
    rec = json.loads(f.read_text())
    if rec.get("variant") != variant:
        return None
    out = d / "tled"
    r = {"ok": rec["returncode"] == 0, "stderr": rec["stderr"], "returncode": rec["returncode"],
         "process_seconds": rec["process_seconds"], "reused": True}
    if r["ok"]:
        r["summary"] = json.loads((out / "summary.json").read_text())
        r["u"] = H.read_vtu_points(out / "result.vtu", "displacement")
    elif (out / "not_converged.vtu").exists():
        r["summary"] = json.loads((out / "summary.json").read_text())
        r["u"] = H.read_vtu_points(out / "not_converged.vtu", "displacement")
        r["not_converged"] = True
    else:
        ff = out / "failure.json"
        r["failure"] = json.loads(ff.read_text()) if ff.exists() else {"diagnosis": [rec["stderr"].strip()]}
    return r


def run_cell(case: Path, scene: str | None, tag: str, overrides: dict | None = None, oracle: bool = False) -> dict:
    """One run of ``case`` (its ``scene``, with ``overrides``: dotted key paths into the case file,
    ``tled run --set``), and its oracle on the same mesh if asked. Returns the harness result plus
    the run directory, the mesh directory and the oracle."""
    d = OUT / tag
    orc = None
    if oracle:
        try:
            H.export_mesh(case, scene, d, overrides)
        except RuntimeError as e:  # an input the solver refuses (e.g. Δt above Δt_cr): no oracle
            H.log(f"no oracle for {tag}: {str(e).splitlines()[-1][:200]}")
        else:
            orc = H.run_oracle(d, "q1p0")
    variant = variant_record(case, scene, overrides)
    r = reuse(d, variant) if os.environ.get("STABILITY_REUSE") else None
    if r is None:
        H.log(f"run {tag}")
        r = H.run_solver(case, scene, d / "tled", overrides=overrides)
        R.write_json_atomic(d / "run.json", {"returncode": r["returncode"], "stderr": r["stderr"],
                                             "process_seconds": r["process_seconds"], "variant": variant})
    r["dir"] = d / "tled"
    r["mesh_dir"] = d
    r["oracle"] = orc
    return r


def result_fields(r: dict) -> dict:
    """Min J, NaN check of the result (or not-converged state) file."""
    import meshio

    f = r["dir"] / ("not_converged.vtu" if r.get("not_converged") else "result.vtu")
    m = meshio.read(f)
    j = np.concatenate([np.asarray(c) for c in m.cell_data["J"]])
    return {"min_J": float(np.min(j)), "finite": bool(np.isfinite(m.point_data["displacement"]).all() and np.isfinite(j).all())}


def energy_at(r: dict, t: float) -> dict | None:
    """The energy sample (energy.csv) nearest to time t."""
    f = r["dir"] / "energy.csv"
    if not f.exists():
        return None
    a = np.genfromtxt(f, delimiter=",", names=True)
    a = np.atleast_1d(a)
    i = int(np.argmin(np.abs(a["time"] - t)))
    return {k: float(a[k][i]) for k in a.dtype.names}


def classify(r: dict, errors: list[tuple[str, float, float]], solver: str) -> dict:
    """Outcome of one run. ``errors``: (name, value, threshold) triples of the right-answer checks."""
    cell = {"returncode": r["returncode"], "process_seconds": r["process_seconds"]}
    if r["returncode"] == 2:
        cell.update(outcome="refused", diagnosis=r["stderr"].strip().splitlines()[:3])
        return cell
    if r["returncode"] == 3:
        cell.update(outcome="diagnosed-failure", diagnosis=r["failure"].get("diagnosis", r["failure"]))
        return cell
    if r.get("not_converged"):
        cell.update(outcome="diagnosed-failure", diagnosis=[f"DR not converged (exit 5) after {r['summary'].get('iterations')} iterations"])
        return cell
    if not r["ok"]:
        cell.update(outcome="error", diagnosis=[r["stderr"][-500:]])
        return cell
    s = r["summary"]
    fields = result_fields(r)
    cell.update(fields)
    why = []
    if not fields["finite"]:
        why.append("non-finite values in the result")
    if fields["min_J"] <= 0:
        why.append(f"min J = {fields['min_J']:.3e} ≤ 0")
    if solver == "tled":
        ke, se = s["final_kinetic_energy"], s["final_strain_energy"]
        cell["final_ke_se"] = ke / se if se > 0 else float("inf")
        cell["hourglass_energy_share"] = s["hourglass_energy_share"]
        cell.update(dt=s["dt"], dt_cr=s["dt_cr"], steps=s["steps"], wall_seconds=s["wall_seconds"])
    else:
        cell.update(iterations=s.get("iterations"), wall_seconds=s.get("wall_seconds"))
    for name, v, thr in errors:
        cell[name] = v
        if not (v <= thr):
            why.append(f"{name} = {v:.3g} > {thr:g}")
    if solver != "tled":
        cell["hourglass_energy_share"] = s.get("hourglass_energy_share")
    cell["block_hourglass_shares"] = {b["block"]: b["hourglass_energy_share"] for b in s.get("block_energies", [])}
    cell["threshold_failures"] = why
    cell["warnings"] = s.get("warnings", [])
    if why:
        # wrong: silent unless the solver said why (a warning in summary.json and on stderr)
        cell["outcome"] = "diagnosed-warning" if cell["warnings"] else "silent-garbage"
    else:
        cell["outcome"] = ("stable" if solver == "tled" else "converged") + (" (warned)" if cell["warnings"] else "")
    return cell


def block_cell(tag: str, scene: str | None, overrides: dict | None, strain: float, nu: float = 0.49, solver: str = "tled") -> dict:
    r = run_cell(EXTREME, scene, tag, overrides)
    cf = uniaxial_closed_form(1 - strain, 3000.0, nu)
    errs = []
    out = {"tag": tag, "solver": solver, "strain": strain, "nu": nu, "closed_form": cf}
    if r["ok"] and not r.get("not_converged"):
        import meshio

        m = meshio.read(r["dir"] / "result.vtu")
        x, u = m.points, r["u"]
        side = np.isclose(x[:, 0], x[:, 0].max())
        s_num = float(np.mean(1 + u[side, 0] / x[:, 0].max()))
        # homogeneity: distance of u from the affine field of the closed form
        grad = np.diag([cf["lateral_stretch"] - 1, cf["lateral_stretch"] - 1, cf["stretch"] - 1])
        dev = float(np.abs(u - x @ grad.T).max() / (strain * x[:, 2].max()))
        a0 = (x[:, 0].max() - x[:, 0].min()) * (x[:, 1].max() - x[:, 1].min())
        p_num = r["summary"]["reaction_forces"]["top"][2] / a0
        out.update(P_axial=p_num, lateral_stretch=s_num, affine_deviation_rel=dev)
        errs = [("P_axial_rel_error", abs(p_num - cf["P_axial"]) / abs(cf["P_axial"]), CF_REL_MAX),
                ("lateral_strain_rel_error", abs(s_num - cf["lateral_stretch"]) / abs(cf["lateral_stretch"] - 1), CF_REL_MAX),
                ("affine_deviation_rel", dev, CF_REL_MAX)]
        if solver == "tled":
            errs.append(("final_ke_se", r["summary"]["final_kinetic_energy"] / r["summary"]["final_strain_energy"], KE_SE_MAX))
    out.update(classify(r, errs, solver))
    return out


def column_cell(tag: str, case: Path, scene: str | None, overrides: dict | None, solver: str = "tled",
                at_rest: bool = True, extra: dict | None = None, q2q1: bool = False) -> dict:
    r = run_cell(case, scene, tag, overrides, oracle=True)
    orc = r["oracle"]
    if q2q1 and orc is not None:
        # the higher-order reference: is TLED or Q1/P0 off? (one solve, cached by input hash)
        o2 = H.run_oracle(r["mesh_dir"], "q2q1")
        scale = H.imposed_magnitude(r["mesh_dir"])
        extra = dict(extra or {}, q1p0_vs_q2q1=H.nodal_errors(orc["u"], o2["u"], scale))
        if r["ok"] and not r.get("not_converged"):
            extra["vs_q2q1"] = H.nodal_errors(r["u"], o2["u"], scale)
    out = {"tag": tag, "solver": solver, **(extra or {})}
    errs = []
    if r["ok"] and not r.get("not_converged") and orc is not None:
        scale = H.imposed_magnitude(r["mesh_dir"])
        e = H.nodal_errors(r["u"], orc["u"], scale)
        out["vs_q1p0"] = e
        errs = [("max_rel_error_vs_q1p0", e["max_rel"], ORACLE_REL_MAX)]
        if solver == "tled" and at_rest:
            s = r["summary"]
            errs.append(("final_ke_se", s["final_kinetic_energy"] / s["final_strain_energy"], KE_SE_MAX))
        out["reaction_top_N"] = r["summary"]["reaction_forces"]["top"]
        out["oracle_reaction_top_N"] = orc["reaction_forces"].get("top")
        if "mass_scaling" in r["summary"]:
            out["added_mass_kg"] = r["summary"]["added_mass"]
            out["total_mass_kg"] = r["summary"]["total_mass"]
        ramp = energy_at(r, 10.0)
        if ramp and ramp["strain"] > 0:
            out["ke_se_at_ramp_end"] = ramp["kinetic"] / ramp["strain"]
            out["ramp_end_time"] = ramp["time"]
    out.update(classify(r, errs, solver))
    return out


def sweeps(only: set[str] | None = None) -> dict:
    """All sweeps (or those named in ``only``, for development: STABILITY_ONLY=dt,kappa)."""
    S: dict[str, list] = {}
    # ν: column (TLED and DR) against Q1/P0, and the block at 30 % against the closed form
    S["nu"] = []
    for nu in ("0.45", "0.49", "0.499", "0.4999"):
        t = nu.replace("0.", "0p")
        S["nu"].append(column_cell(f"nu_{t}_column_tled", STIFF, f"nu_{t}", None, extra={"nu": float(nu), "model": "column"},
                                   q2q1=nu == "0.4999"))
        S["nu"].append(column_cell(f"nu_{t}_column_dr", STIFF, f"dr_nu_{t}", None, solver="dr", extra={"nu": float(nu), "model": "column"}))
        S["nu"].append(block_cell(f"nu_{t}_block_tled", None, {"materials.tissue.poisson_ratio": float(nu), "boundary.press_top.value": [0.0, 0.0, -0.03]}, 0.3, float(nu)))
        S["nu"].append(block_cell(f"nu_{t}_block_dr", None, {"materials.tissue.poisson_ratio": float(nu), "boundary.press_top.value": [0.0, 0.0, -0.03],
                                  "solver": {"type": "dr", "tolerance": 1e-7}}, 0.3, float(nu), "dr"))
    # stiffness contrast: bi-material column
    S["contrast"] = []
    for c in (10, 100, 1000):
        S["contrast"].append(column_cell(f"contrast_{c}_tled", STIFF, f"contrast_{c}", None, extra={"contrast": c}, q2q1=c == 100))
        S["contrast"].append(column_cell(f"contrast_{c}_dr", STIFF, f"dr_contrast_{c}", None, solver="dr", extra={"contrast": c}))
    # the fix direction for the hourglass over-stiffening: a lower κ_HG (DR: the same equilibrium as TLED, fast)
    S["nu"].append(column_cell("nu_0p4999_column_dr_kappa0.005", STIFF, None, {"materials.hard.youngs_modulus": 3000.0,
                               "materials.soft.poisson_ratio": 0.4999, "materials.hard.poisson_ratio": 0.4999,
                               "solver": {"type": "dr", "tolerance": 1e-5, "hourglass_kappa": 0.005}}, solver="dr",
                               extra={"nu": 0.4999, "model": "column", "kappa_hg": 0.005}))
    S["contrast"].append(column_cell("contrast_100_dr_kappa0.005", STIFF, None, {"materials.hard.youngs_modulus": 300000.0,
                                     "solver": {"type": "dr", "tolerance": 1e-5, "hourglass_kappa": 0.005}}, solver="dr",
                                     extra={"contrast": 100, "kappa_hg": 0.005}))
    # compression against the closed form
    S["compression"] = []
    for pct in (50, 70, 80):
        S["compression"].append(block_cell(f"compress_{pct}_tled", f"compress_{pct}", None, pct / 100))
        S["compression"].append(block_cell(f"compress_{pct}_dr", f"dr_{pct}", None, pct / 100, solver="dr"))
    # without hourglass control (the zero-energy modes are unstable under compression)
    S["compression"].append(block_cell("compress_50_tled_kappa0", None, {"solver.hourglass_kappa": 0.0}, 0.5) | {"kappa_hg": 0.0})
    S["compression"].append(block_cell("compress_50_dr_kappa0", None, {"solver": {"type": "dr", "tolerance": 1e-7, "hourglass_kappa": 0.0}}, 0.5, solver="dr") | {"kappa_hg": 0.0})
    # TLED at 80 % with a smaller step (the default step blows up as the elements flatten)
    for pct in (70, 80):
        S["compression"].append(block_cell(f"compress_{pct}_tled_dt0.3", None, {"boundary.press_top.value": [0.0, 0.0, -pct / 1000],
                                           "solver.dt_safety": 0.3}, pct / 100) | {"dt_safety": 0.3})
    # Δt / Δt_cr on the column (scene tled: tension by damped TLED, the base case being DR)
    S["dt"] = []
    for f in (0.5, 0.9, 1.0, 1.1, 1.2):
        S["dt"].append(column_cell(f"dt_{f}", COLUMN, "tled", {"solver.dt_safety": f} | ({"solver.allow_unstable_dt": True} if f > 1 else {}),
                                   extra={"dt_factor": f, "allow_unstable_dt": f > 1}))
    S["dt"].append(column_cell("dt_1.2_not_allowed", COLUMN, "tled", {"solver.dt_safety": 1.2}, extra={"dt_factor": 1.2, "allow_unstable_dt": False}))
    S["dt"].append(block_cell("dt_1.2_block", "dt_1p2", None, 0.5))
    # mass scaling on the column
    S["mass_scaling"] = []
    for f in (1, 2, 5, 10):
        S["mass_scaling"].append(column_cell(f"mass_scaling_{f}", COLUMN, "tled", {"solver.mass_scaling": f}, extra={"mass_scaling": f}))
    # hourglass κ on the column
    S["kappa"] = []
    for k in (0, 0.005, 0.02, 0.05, 0.075, 0.1, 0.2, 0.3):
        S["kappa"].append(column_cell(f"kappa_{k}", COLUMN, "tled", {"solver.hourglass_kappa": k}, extra={"kappa_hg": k}))
    # distorted (high aspect ratio) elements: homogeneous block and the column in bending
    S["aspect"] = []
    for ar in (10, 50):
        S["aspect"].append(block_cell(f"aspect_{ar}_block", f"aspect_{ar}", None, 0.3) | {"aspect_ratio": ar})
    S["aspect"].append(column_cell("aspect_10_column", COLUMN, "tled", {"mesh.cells": [3, 3, 3]}, extra={"aspect_ratio": 10, "cells": [3, 3, 3]}))
    S["aspect"].append(column_cell("aspect_50_column", COLUMN, "tled", {"mesh.cells": [15, 15, 3]}, extra={"aspect_ratio": 50, "cells": [15, 15, 3]}))
    return S


def dt_limit_bisection(lo: float = 1.0, hi: float = 4.0, tol: float = 0.01) -> dict:
    """The measured stability limit of the column (scene tled: tension by damped TLED) in units of the solver's
    Δt_cr: the largest dt_safety that runs to the end without a diagnosed blow-up."""
    trials = []

    def stable(f: float) -> bool:
        r = run_cell(COLUMN, "tled", f"dt_bisect_{f:.4f}", {"solver.dt_safety": float(f"{f:.4f}"), "solver.allow_unstable_dt": True})
        trials.append({"dt_factor": f, "returncode": r["returncode"]})
        return r["ok"]

    if not stable(lo):
        return {"trials": trials, "limit": None}
    while stable(hi):
        lo, hi = hi, hi * 2
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return {"trials": trials, "stable_up_to": lo, "unstable_from": hi}


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------
def fmt(v, f=".3g") -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return format(v, f)
    return str(v)


def pct(v) -> str:
    return "—" if v is None else f"{v * 100:.3g} %"


def note(c: dict) -> str:
    if c["outcome"] in ("diagnosed-failure", "refused", "error"):
        d = c.get("diagnosis") or [""]
        d = d if isinstance(d, list) else [str(d)]
        return d[0][:220].replace("|", "/")
    parts = list(c.get("threshold_failures", [])) + [f"warning: {w[:120]}…" for w in c.get("warnings", [])]
    return "; ".join(parts).replace("|", "/")


def markdown(S: dict, bis: dict, meta: dict) -> str:
    L = ["# Stability on stiff and extreme cases\n"]
    L.append(R.generated_by("report_stability.py", meta) + f"), tled {meta['tled_version']}. Every cell is a run of `tled run`; "
             f"run directories under `runs/stability/`.\n")
    L.append("Outcomes: **stable** (TLED finished, answer right), **converged** (DR converged, answer right), **refused** "
             "(input rejected before running, exit 2, message names the field), **diagnosed-failure** (stopped with a "
             "diagnosis: exit 3 + failure.json, or DR exit 5 not converged), **diagnosed-warning** (finished, wrong, and "
             "the solver said why: `warnings` in summary.json and `warning:` on stderr), **stable (warned)** / "
             "**converged (warned)** (right, but warned), **silent-garbage** (finished without a diagnosis but wrong). "
             "\"Right\" means: finite, every element J > 0, and\n")
    L.append(f"- block (`cases/extreme`, homogeneous uniaxial compression): axial nominal stress and lateral strain within "
             f"{CF_REL_MAX*100:g} % of the closed form, displacement within {CF_REL_MAX*100:g} % (of the imposed) of the affine "
             f"closed-form field, TLED final KE/SE < {KE_SE_MAX:g};")
    L.append(f"- column (`cases/column`, `cases/stiff`): max nodal error against FEniCSx Q1/P0 on the same mesh below "
             f"{ORACLE_REL_MAX*100:g} % of the imposed displacement (the reference's own figure is 1.4 %), TLED final "
             f"KE/SE < {KE_SE_MAX:g}.\n")
    L.append("Closed form (decoupled neo-Hookean of `solver/src/material.rs`, Ψ = μ/2 (J^(−2/3) I1 − 3) + κ/2 (J − 1)²): "
             "principal stretches (λ, s, s), P_i = μ J^(−2/3) (λ_i − I1/(3λ_i)) + κ J (J − 1)/λ_i; the lateral stretch s "
             "solves P_2 = 0 (Newton); the axial P_1 is compared with the top reaction / A0.\n")
    counts: dict[str, int] = {}
    for cells in S.values():
        for c in cells:
            counts[c["outcome"]] = counts.get(c["outcome"], 0) + 1
    L.append("**Summary:** " + ", ".join(f"{k}: {v}" for k, v in sorted(counts.items())) + f" ({sum(counts.values())} runs).\n")

    L.append("## ν (Δt_cr shrinks with the bulk modulus)\n")
    L += R.table_head("| model | solver | ν | outcome | Δt_cr [s] | steps / iterations | wall [s] | error | note |")
    for c in S["nu"]:
        model = "column" if "column" in c["tag"] else "block 30 %"
        err = pct(c.get("max_rel_error_vs_q1p0")) + " vs Q1/P0" if model == "column" else (
            f"P {pct(c.get('P_axial_rel_error'))}, s {pct(c.get('lateral_strain_rel_error'))}" if "P_axial_rel_error" in c else "—")
        L.append(f"| {model} | {c['solver']}{' κ_HG ' + str(c['kappa_hg']) if 'kappa_hg' in c else ''} | {c['nu']} | {c['outcome']} | {fmt(c.get('dt_cr'))} | {fmt(c.get('steps', c.get('iterations')))} | "
                 f"{fmt(c.get('wall_seconds'))} | {err} | {note(c)} |")
    L.append("\n## Stiffness contrast (bi-material column, lower half E = 3000 Pa, upper half E × contrast)\n")
    L += R.table_head("| contrast | solver | outcome | Δt_cr [s] | steps / iterations | wall [s] | max error vs Q1/P0 | hourglass share | share, lower / upper block | note |")
    for c in S["contrast"]:
        bs = c.get("block_hourglass_shares") or {}
        L.append(f"| 1:{c['contrast']} | {c['solver']}{' κ_HG ' + str(c['kappa_hg']) if 'kappa_hg' in c else ''} | {c['outcome']} | {fmt(c.get('dt_cr'))} | {fmt(c.get('steps', c.get('iterations')))} | "
                 f"{fmt(c.get('wall_seconds'))} | {pct(c.get('max_rel_error_vs_q1p0'))} | {fmt(c.get('hourglass_energy_share'))} | "
                 f"{' / '.join(fmt(bs[b]) for b in ('lower', 'upper') if b in bs) or '—'} | {note(c)} |")
    L.append("\n## Compression of the block against the closed form\n")
    L += R.table_head("| strain | solver | outcome | λ | s closed form | s solver | P closed form [Pa] | P solver [Pa] | P error | s−1 error | affine dev. | min J | note |")
    for c in S["compression"] + [S["dt"][-1]]:
        cf = c["closed_form"]
        label = {"dt_1.2_block": " (Δt 1.2×)", "compress_50_tled_kappa0": " (κ_HG = 0)", "compress_50_dr_kappa0": " (κ_HG = 0)",
                 "compress_80_tled_dt0.3": " (dt_safety 0.3)",
                 "compress_70_tled_dt0.3": " (dt_safety 0.3)"}.get(c["tag"], "")
        L.append(f"| {c['strain']*100:g} %{label} | {c['solver']} | {c['outcome']} | {cf['stretch']:.2f} | {cf['lateral_stretch']:.6f} | "
                 f"{fmt(c.get('lateral_stretch'), '.6f')} | {cf['P_axial']:.6g} | {fmt(c.get('P_axial'), '.6g')} | {pct(c.get('P_axial_rel_error'))} | "
                 f"{pct(c.get('lateral_strain_rel_error'))} | {pct(c.get('affine_deviation_rel'))} | {fmt(c.get('min_J'), '.4f')} | {note(c)} |")
    L.append("\n## Time step (column, scene `tled`: tension by damped TLED)\n")
    L += R.table_head("| Δt / Δt_cr | allow_unstable_dt | outcome | Δt [s] | steps | max error vs Q1/P0 | final KE/SE | note |")
    for c in S["dt"][:-1]:
        L.append(f"| {c['dt_factor']} | {c['allow_unstable_dt']} | {c['outcome']} | {fmt(c.get('dt'))} | {fmt(c.get('steps'))} | "
                 f"{pct(c.get('max_rel_error_vs_q1p0'))} | {fmt(c.get('final_ke_se'))} | {note(c)} |")
    if bis.get("stable_up_to"):
        L.append(f"\nMeasured limit by bisection (full column runs, damping α = 2 /s): stable up to Δt = {bis['stable_up_to']:.3f} × Δt_cr, "
                 f"diagnosed blow-up from {bis['unstable_from']:.3f} × Δt_cr ({len(bis['trials'])} runs). The solver's Δt_cr (the "
                 f"element eigenvalue bound) is conservative by this factor on this mesh.\n")
    L.append("\n## Mass scaling (column, scene `tled`: tension by damped TLED; selective to f × Δt_cr: on this uniform mesh every mass × f²)\n")
    L += R.table_head("| f (Δt factor) | outcome | Δt [s] | steps | added mass [kg] | added / physical | total mass [kg] | KE/SE at ramp end (t ≈ 10 s) | final KE/SE (t = 40 s) | max error vs Q1/P0 | note |")
    for c in S["mass_scaling"]:
        pm = (c["added_mass_kg"] / (c["total_mass_kg"] - c["added_mass_kg"])) if "added_mass_kg" in c else None
        L.append(f"| {c['mass_scaling']} | {c['outcome']} | {fmt(c.get('dt'))} | {fmt(c.get('steps'))} | {fmt(c.get('added_mass_kg'))} | {pct(pm)} | "
                 f"{fmt(c.get('total_mass_kg'))} | {fmt(c.get('ke_se_at_ramp_end'))} | {fmt(c.get('final_ke_se'))} | "
                 f"{pct(c.get('max_rel_error_vs_q1p0'))} | {note(c)} |")
    L.append("\n## Hourglass control κ_HG (column, scene `tled`: tension by damped TLED)\n")
    L += R.table_head("| κ_HG | outcome | Δt_cr [s] | hourglass energy share | max error vs Q1/P0 | mean error | note |")
    for c in S["kappa"]:
        L.append(f"| {c['kappa_hg']} | {c['outcome']} | {fmt(c.get('dt_cr'))} | {fmt(c.get('hourglass_energy_share'))} | "
                 f"{pct(c.get('max_rel_error_vs_q1p0'))} | {pct((c.get('vs_q1p0') or {}).get('mean_rel'))} | {note(c)} |")
    L.append("\n## Distorted (high aspect ratio) elements\n")
    L += R.table_head("| model | aspect ratio | outcome | Δt_cr [s] | steps | error | note |")
    for c in S["aspect"]:
        if "block" in c["tag"]:
            err = f"P {pct(c.get('P_axial_rel_error'))}, s {pct(c.get('lateral_strain_rel_error'))}" if "P_axial_rel_error" in c else "—"
            model = "block 30 % (2×2×20 / 2×2×100 cells)"
        else:
            err = pct(c.get("max_rel_error_vs_q1p0")) + " vs Q1/P0 (same mesh)"
            model = f"column {c['cells']}"
        L.append(f"| {model} | {c['aspect_ratio']} | {c['outcome']} | {fmt(c.get('dt_cr'))} | {fmt(c.get('steps'))} | {err} | {note(c)} |")
    L.append("\n![stability](stability.png)\n")
    L.append("Top: block compression against the closed form; ν and contrast sweeps on the column (error against "
             "Q1/P0 on the same mesh). Bottom: time step, mass scaling, hourglass control.\n")
    for c in (c for cells in S.values() for c in cells if "vs_q2q1" in c):
        L.append(f"Higher-order check, `{c['tag']}`: against FEniCSx Q2/Q1 on the same mesh the TLED error is "
                 f"{c['vs_q2q1']['max_rel']*100:.2f} % max ({c['vs_q2q1']['mean_rel']*100:.2f} % mean), Q1/P0's own is "
                 f"{c['q1p0_vs_q2q1']['max_rel']*100:.2f} % max.\n")
    L.append("At ν = 0.4999 the hourglass control (stiffness ∝ λ + 2μ, docs/algorithms.md §4) over-stiffens the column as the "
             "bulk modulus grows against μ; κ_HG = 0.005 brings the error against Q1/P0 down (rows κ_HG 0.005 above), "
             "as it does for the 1:100 contrast.\n")
    L.append("## Fixes made in the solver (this sweep)\n")
    L.append("- **Warnings on hourglass-dominated or hourglass-polluted answers** (`integrator::result_warnings`, "
             "`summary.json` `warnings`, `warning:` lines on stderr, TLED and DR). Before, these runs finished \"ok\" "
             "with nothing to tell them from a good one: (1) hourglass control holding more than 10 % of the strain "
             "energy (ν = 0.4999; 80 % compression past the surface instability, where DR converges onto a "
             "mesh-scale branch), (2) a hex8_ui block with κ_HG = 0 whose hourglass modes would hold more than 10 % "
             "of the strain energy at the default κ_HG (the zero-energy modes collapse under compression: the 50 % "
             "block reaches a third of the closed-form stress with TLED, 0.1 % with DR; the column without control "
             "is 11.7 % off). Tests: `solver/tests/stability.rs` (fail before: no warning), "
             "`tests/cases/test_stability.py::test_compression_without_hourglass_control_is_not_silent`.")
    L.append("- **Blow-ups from the deformed mesh's stable step are named** (`integrator::tled::current_critical_dt`, "
             "`deformed_dt_cause`): TLED chooses Δt from the reference configuration; as elements flatten (70–80 % "
             "compression, thin elements compressed across, the mass-scaled column swinging) their stable step "
             "falls below it and the run ends in NaN. It was diagnosed, but as \"excessive local deformation … refine "
             "the mesh\" (which makes it worse); now the diagnosis gives the deformed-mesh bound at the last passed "
             "check and the dt_safety to use. Test: `solver/tests/stability.rs::blow_up_from_the_deformed_mesh_stable_step_is_named`.")
    L.append("- **Per-block hourglass warning** (`integrator::result_warnings`, `BLOCK_HOURGLASS_SHARE_WARN`, "
             "`summary.json` `block_energies`): the 1:100 bi-material column finished 5.4 % off Q1/P0 with the "
             "model's hourglass share at 5 %, under the 10 % limit, and no warning. The stiff upper half holds little "
             "strain energy of its own and half of it is hourglass energy (the soft half bends the interface layer "
             "against the stiff block's κ_HG (λ + 2μ)). A model of several blocks now warns when one block's hourglass "
             "share exceeds 20 % (1:10 22 %, 1:100 49 %, 1:1000 53 %; 1:100 at κ_HG 0.005, 0.46 % off: 10.2 %, no "
             "warning). Test: `solver/tests/stability.rs::a_block_dominated_by_hourglass_energy_is_named_even_when_the_model_share_is_low` "
             "(fails before: no warning).")
    L.append("- **`solver.mass_scaling`** (new, docs/algorithms.md §2): selective mass scaling to the target "
             "f × Δt_cr, added mass in `summary.json`; tests in `solver/tests/stability.rs` and "
             "`tests/cases/test_stability.py`.\n")
    bad = [c for cells in S.values() for c in cells if c["outcome"] in ("silent-garbage", "error")]
    L.append("## Still silent garbage (needs a fix)\n")
    if not bad:
        L.append("None.\n")
    for c in bad:
        L.append(f"- `{c['tag']}`: **{c['outcome']}** — {note(c)}")
    warned = [c for cells in S.values() for c in cells if c["outcome"] == "diagnosed-warning"]
    L.append("\n## Wrong answers that now carry a warning (the formulation limit itself remains)\n")
    for c in warned:
        L.append(f"- `{c['tag']}` — {note(c)}")
    L.append("")
    return "\n".join(L) + "\n"


def plot(S: dict, bis: dict, path: Path) -> None:
    plt = R.pyplot()

    fig, ax = plt.subplots(2, 3, figsize=(16, 9))
    # compression against the closed form
    a = ax[0, 0]
    lam = np.linspace(0.18, 1.0, 200)
    a.plot(1 - lam, [-uniaxial_closed_form(l, 3000.0, 0.49)["P_axial"] for l in lam], "k-", label="closed form, ν = 0.49")
    seen = set()
    for c in S["compression"]:
        if "P_axial" in c:
            right = c["outcome"].startswith(("stable", "converged"))
            key = (c["solver"], right)
            a.plot(c["strain"], -c["P_axial"], "o" if c["solver"] == "tled" else "x", color=("C0" if c["solver"] == "tled" else "C3"),
                   mfc=None if right else "none", ms=8,
                   label=None if key in seen else f"{c['solver'].upper()}" + ("" if right else " (wrong; warned)"))
            seen.add(key)
    a.set_xlabel("engineering strain (compression)")
    a.set_ylabel("−P_axial [Pa]")
    a.set_title("uniaxial compression of the block")
    a.legend()
    # ν
    a = ax[0, 1]
    for solver, mk in (("tled", "o-"), ("dr", "x--")):
        cs = [c for c in S["nu"] if "column" in c["tag"] and c["solver"] == solver and "max_rel_error_vs_q1p0" in c and "kappa_hg" not in c]
        a.semilogx([0.5 - c["nu"] for c in cs], [c["max_rel_error_vs_q1p0"] * 100 for c in cs], mk, label=f"column {solver.upper()}")
    a.set_xlabel("0.5 − ν")
    a.set_ylabel("max error vs Q1/P0 [% of imposed]")
    a.set_title("ν sweep (column)")
    a.legend()
    # contrast
    a = ax[0, 2]
    for solver, mk in (("tled", "o-"), ("dr", "x--")):
        cs = [c for c in S["contrast"] if c["solver"] == solver and "max_rel_error_vs_q1p0" in c and "kappa_hg" not in c]
        a.semilogx([c["contrast"] for c in cs], [c["max_rel_error_vs_q1p0"] * 100 for c in cs], mk, label=solver.upper())
    a.set_xlabel("stiffness contrast")
    a.set_ylabel("max error vs Q1/P0 [%]")
    a.set_title("bi-material column")
    a.legend()
    # Δt
    a = ax[1, 0]
    cs = [c for c in S["dt"] if c["tag"].startswith("dt_") and c.get("allow_unstable_dt", True) is not False or c["tag"] in ("dt_0.5", "dt_0.9", "dt_1.0")]
    cs = [c for c in cs if "dt_factor" in c and c["tag"] != "dt_1.2_not_allowed"]
    for c in cs:
        y = c.get("max_rel_error_vs_q1p0")
        a.plot(c["dt_factor"], (y if y is not None else 1.0) * 100, "C0o" if y is not None else "rX", ms=8)
    a.axhline(ORACLE_REL_MAX * 100, color="gray", ls=":", label="threshold")
    if bis.get("stable_up_to"):
        a.axvline(bis["stable_up_to"], color="C2", ls="--", label=f"measured limit {bis['stable_up_to']:.3f}")
    a.legend()
    a.set_xlim(0.4, max(1.5, (bis.get("unstable_from") or 1.4) + 0.1))
    a.set_xlabel("Δt / Δt_cr")
    a.set_ylabel("max error vs Q1/P0 [%] (red X: stopped)")
    a.set_title("time step (column)")
    # mass scaling
    a = ax[1, 1]
    cs = [c for c in S["mass_scaling"] if "ke_se_at_ramp_end" in c]
    a.loglog([c["mass_scaling"] for c in cs], [c["ke_se_at_ramp_end"] for c in cs], "o-", label="KE/SE at ramp end")
    a.loglog([c["mass_scaling"] for c in cs], [c["max_rel_error_vs_q1p0"] for c in cs], "s--", label="max error vs Q1/P0 (fraction)")
    a.set_xlabel("mass scaling f (Δt × f, mass × f²)")
    a.set_title("mass scaling (column)")
    a.legend()
    # κ
    a = ax[1, 2]
    cs = [c for c in S["kappa"] if "max_rel_error_vs_q1p0" in c]
    k = [max(c["kappa_hg"], 1e-3) for c in cs]
    a.semilogx(k, [c["max_rel_error_vs_q1p0"] * 100 for c in cs], "o-", label="max error vs Q1/P0 [%]")
    a.semilogx(k, [c["hourglass_energy_share"] * 100 for c in cs], "s--", label="hourglass energy share [%]")
    a.set_xlabel("κ_HG (0 plotted at 1e-3)")
    a.set_title("hourglass control (column)")
    a.legend()
    fig.tight_layout()
    R.save_figure(fig, path, dpi=100)


def main() -> dict:
    t0 = time.time()
    S = sweeps()
    bis = dt_limit_bisection()
    tled_version = next((json.loads((c_dir / "summary.json").read_text()).get("tled_version")
                         for c_dir in OUT.glob("*/tled") if (c_dir / "summary.json").exists()), None)
    meta = R.meta(t0, tled_version=tled_version,
                  thresholds={"closed_form_rel": CF_REL_MAX, "oracle_max_rel": ORACLE_REL_MAX, "final_ke_se": KE_SE_MAX})
    findings = R.REPORTS / "stability_findings.md"
    meta["findings"] = findings.read_text() if findings.exists() else ""
    out = {"meta": {k: v for k, v in meta.items() if k != "findings"}, "sweeps": S, "dt_limit_bisection": bis}
    R.write_report("stability", json.loads(json.dumps(out, default=str)), markdown(S, bis, meta))
    plot(S, bis, R.REPORTS / "stability.png")
    H.log("wrote reports/stability.md, stability.json, stability.png")
    return out


if __name__ == "__main__":
    main()
