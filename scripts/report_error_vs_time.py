"""Error against run time for every case (column, cylinder, ellipsoid, skull contact): mesh
resolution × formulation (× DR tolerance ε for the ellipsoid and the skull), the TLED/DR solver
and the FEniCSx oracles on the same axes, with the Pareto front.

Writes reports/error_vs_time.md, reports/error_vs_time.json and reports/error_vs_time.png. Runs:
scripts/conv_studies.py (shared with report_convergence.py, cached), one at a time through the
Dask study runner with one worker; the solver with one thread, the oracle serial.

Error: RMS (and max) nodal |u − u_ref| against the case's reference (the finest oracle solve,
interpolated to the level's nodes; see conv_studies.py). Time (the x axis): the CPU time (user +
system) of the whole process that made the result — `tled run` with one thread, or the serial
oracle (start-up, form compilation from the JIT cache, all load increments and Newton iterations)
— measured by the study runner (getrusage). On this shared 2-core machine the wall time grows with
the other jobs' load; the CPU time is the cost of the run on one core. The solve wall times
(TLED/DR summary "wall_seconds", the oracle's "solve_wall_time_s") are in the tables and the JSON.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from scripts import conv_studies as CS
from scripts import harness as H
from scripts.report_convergence import LABEL
from scripts import report_common as R

METRIC = "rms_m"


def config_name(r: dict) -> str:
    s = LABEL.get(r["formulation"], r["formulation"])
    if r["eps"] is not None:
        s += f", ε = {r['eps']:g} m"
    if r.get("retry_overrides"):
        # stopped with the case's ramp; run again as its diagnosis advised (scripts/study.py)
        s += ", " + ", ".join(f"{k.removeprefix('solver.')} {v}" for k, v in r["retry_overrides"].items())
    return s


def points(study: dict) -> list[dict]:
    """Every run but the reference, and but the runs on the reference's own mesh or finer (their error
    against the reference is a same-mesh difference, not comparable: listed apart)."""
    from scripts.report_convergence import ref_nodal_spacing

    hr = ref_nodal_spacing(study)
    out = []
    for r in study["rows"]:
        if r["reference"] or r["time"]["wall_seconds"] is None or r["h_m"] <= hr * 1.0001:
            continue
        out.append({"config": config_name(r), "formulation": r["formulation"], "eps": r["eps"], "level": r["level"],
                    "h_m": r["h_m"], "nodes": r["nodes"], "oracle": r["kind"] == "oracle",
                    "seconds": float(r["time"]["cpu_seconds"] if r["time"].get("cpu_seconds") is not None else r["time"]["wall_seconds"]),
                    "cpu_measured": r["time"].get("cpu_seconds") is not None, "wall_seconds": float(r["time"]["wall_seconds"]),
                    "error_rms_m": r["vs_reference"]["rms_m"],
                    "error_max_m": r["vs_reference"]["max_m"], "date": r["time"].get("date"), "cached": r.get("cached"),
                    "loadavg_before": r["time"].get("loadavg_before")})
    return out


def pareto(pts: list[dict], key: str = "error_rms_m", gain: float = 0.99) -> list[dict]:
    """Points no faster point matches in error, fastest first; a point joins the front only when it
    improves on the best faster error by at least 1 % (smaller differences are below what the
    reference and the runs resolve)."""
    front, best = [], np.inf
    for p in sorted(pts, key=lambda p: (p["seconds"], p[key])):
        if p[key] < best * gain:
            front.append(p)
            best = p[key]
    return front


def fastest_for(pts: list[dict], target: float, key: str = "error_rms_m") -> dict | None:
    ok = [p for p in pts if p[key] <= target]
    return min(ok, key=lambda p: p["seconds"]) if ok else None


def speedup_at_equal_error(pts: list[dict], key: str = "error_rms_m") -> dict:
    """For each oracle run, the fastest solver run whose error is at most the oracle run's, and the
    speed-up (oracle CPU time / solver CPU time). `worst`: the smallest speed-up over the oracle runs
    some solver run reaches (None if none is reached); `unreached`: the oracle runs whose error no solver
    run reaches (no speed-up for them). Rows in order of decreasing oracle error."""
    solver = [p for p in pts if not p["oracle"]]
    rows, unreached = [], []
    for o in sorted((p for p in pts if p["oracle"]), key=lambda p: (-p[key], p["seconds"])):
        s = fastest_for(solver, o[key], key)
        row = {"oracle": {"config": o["config"], "level": o["level"], "error_rms_m": o[key], "seconds": o["seconds"]},
               "solver": None if s is None else {"config": s["config"], "level": s["level"], "error_rms_m": s[key],
                                                 "seconds": s["seconds"]},
               "speedup": None if s is None else (o["seconds"] / s["seconds"] if s["seconds"] > 0 else float("inf"))}
        rows.append(row)
        if s is None:
            unreached.append(row["oracle"])
    reached = [r["speedup"] for r in rows if r["speedup"] is not None]
    return {"worst": min(reached) if reached else None, "unreached": unreached, "oracle_runs": len(rows), "rows": rows}


def speedup_markdown(sp: dict) -> list[str]:
    """The per-case speed-up table of `speedup_at_equal_error`."""
    worst = "none reached" if sp["worst"] is None else f"{sp['worst']:.3g}×"
    L = [f"**Speed-up at equal error** (for each oracle run the fastest solver run with RMS error ≤ the oracle run's; "
         f"oracle CPU / solver CPU): worst **{worst}**, oracle accuracies no solver run reaches: "
         f"**{len(sp['unreached'])} of {sp['oracle_runs']}**.\n",
         *R.table_head("| oracle run | level | RMS error [m] | CPU [s] | fastest solver run at ≤ that error | level | RMS error [m] | CPU [s] | speed-up |")]
    for r in sp["rows"]:
        o, s = r["oracle"], r["solver"]
        sol = (f"{s['config']} | {s['level']} | {s['error_rms_m']:.3e} | {s['seconds']:.3g} | {r['speedup']:.3g}×"
               if s else "none | — | — | — | unreached")
        L.append(f"| {o['config']} | {o['level']} | {o['error_rms_m']:.3e} | {o['seconds']:.3g} | {sol} |")
    L.append("")
    return L


def targets(pts: list[dict], key: str = "error_rms_m") -> list[float]:
    e = [p[key] for p in pts if p[key] > 0]
    lo, hi = np.floor(np.log10(min(e))), np.ceil(np.log10(max(e)))
    return [float(10**k * m) for k in np.arange(lo, hi) for m in (1, 2, 5) if min(e) <= 10**k * m <= max(e) * 1.0001]


def plot(data: dict, P: dict, path: Path) -> None:
    plt = R.pyplot()

    fig, axes = plt.subplots(1, len(data), figsize=(6.2 * len(data), 5.8), squeeze=False)
    for ax, (c, pts) in zip(axes[0], P.items()):
        configs = list(dict.fromkeys(p["config"] for p in pts))
        for i, cfg in enumerate(configs):
            q = sorted([p for p in pts if p["config"] == cfg], key=lambda p: -p["h_m"])
            style = "s--" if q[0]["oracle"] else "o-"
            ax.loglog([p["seconds"] for p in q], [p["error_rms_m"] for p in q], style, color=f"C{i % 10}", ms=4, lw=1,
                      label=cfg, alpha=0.9)
        fr = pareto(pts)
        ax.loglog([p["seconds"] for p in fr], [p["error_rms_m"] for p in fr], "-", color="k", lw=2.2, alpha=0.35, zorder=0,
                  drawstyle="steps-post", label="Pareto front")
        ax.loglog([p["seconds"] for p in fr], [p["error_rms_m"] for p in fr], "o", mfc="none", mec="k", ms=9)
        ax.set_title(f"{c}: error vs run time\n(reference: {data[c]['reference_note']})", fontsize=9)
        ax.set_xlabel("CPU time of the run [s] (one core, one run at a time)")
        ax.set_ylabel("RMS nodal |u − u_ref| [m]")
        ax.legend(fontsize=6.5, ncol=1 if len(configs) < 8 else 2)
    fig.tight_layout()
    R.save_figure(fig, path, dpi=95)


def markdown(data: dict, P: dict, meta: dict) -> str:
    L = ["# Error against run time\n",
         R.generated_by("report_error_vs_time.py", meta) + f"). Runs: `scripts/conv_studies.py` (levels and env vars there; shared with "
         "`reports/convergence.md`), dispatched through the Dask study runner with **one worker, so one run at a time**; "
         "the TLED/DR solver with one thread (`--threads 1`), the oracle serial (one MPI rank, OMP_NUM_THREADS = 1): per-core "
         "costs, like for like. The machine is shared by other jobs: the 1-min load average at each run is in the JSON "
         f"(2 cores), so wall times are inflated by an unknown, varying factor "
         "and only comparisons within a factor of ~2 are significant. Runs read back from the cache keep the time of the run "
         "that made them (dates in the JSON).\n",
         "Error: RMS nodal |u(X_i) − u_ref(X_i)| over all nodes of the level against the case's reference (the finest oracle "
         "solve, interpolated to the level's nodes). **Time: the CPU time (user + system) of the whole process** that made "
         "the result — `tled run --threads 1` (mesh, time loop or DR iterations, output) or the serial oracle (Python "
         "start-up, forms from the JIT cache, all load increments and Newton iterations with MUMPS LU) — measured by the study "
         "runner with getrusage: on a machine shared with other jobs it is the cost of the run on one core, where the wall "
         "time grows with the load. The solve wall times (solver `wall_seconds`, oracle `solve_wall_time_s`) are listed too. "
         "TLED runs are dynamic runs to rest (damped); DR runs stop at ε; the oracle is static Newton. h: mean cell edge.\n"]
    for c, pts in P.items():
        st = data[c]
        L.append(f"## {c}\n")
        from scripts.report_convergence import ref_nodal_spacing

        apart = [r for r in st["rows"] if not r["reference"] and r["h_m"] <= ref_nodal_spacing(st) * 1.0001]
        L.append(f"Reference: {st['reference_note']}."
                 + (" Runs on the reference's mesh (" + ", ".join(sorted({config_name(r) for r in apart}))
                    + f", level {apart[0]['level']}) are left out: their error against the reference is a same-mesh "
                    "difference (in `reports/convergence.md`)." if apart else "") + "\n")
        L += R.table_head("| configuration | level | nodes | h [m] | CPU [s] | solve wall [s] | RMS error [m] | max error [m] | on the Pareto front |")
        fr = pareto(pts)
        ids = {id(p) for p in fr}
        for p in sorted(pts, key=lambda p: (p["config"], -p["h_m"])):
            cpu = f"{p['seconds']:.3g}" + ("" if p["cpu_measured"] else " (wall: CPU not measured)")
            L.append(f"| {p['config']} | {p['level']} | {p['nodes']} | {p['h_m']:.4g} | {cpu} | {p['wall_seconds']:.3g} | {p['error_rms_m']:.3e} | "
                     f"{p['error_max_m']:.3e} | {'**yes**' if id(p) in ids else ''} |")
        L.append("\n**Pareto front** (fastest first; each point is at least 1 % more accurate than every faster run):\n")
        L += R.table_head("| CPU [s] | RMS error [m] | configuration | level |")
        for p in fr:
            L.append(f"| {p['seconds']:.3g} | {p['error_rms_m']:.3e} | {p['config']} | {p['level']} |")
        L.append("")
        L.extend(speedup_markdown(speedup_at_equal_error(pts)))
        L.append("**Which configuration buys a given accuracy fastest** (the fastest run with RMS error ≤ target):\n")
        L += R.table_head("| target RMS error [m] | fastest configuration | level | CPU [s] | fastest oracle solve reaching it, CPU [s] |")
        for t in targets(pts):
            best = fastest_for(pts, t)
            bo = fastest_for([p for p in pts if p["oracle"]], t)
            bo_s = f"{bo['seconds']:.3g} ({bo['config']} {bo['level']})" if bo else "none"
            L.append(f"| {t:.0e} | {best['config']} | {best['level']} | {best['seconds']:.3g} | {bo_s} |")
        L.append("")
    L.append("![error vs time](error_vs_time.png)\n")
    L.append("Log–log: each line one configuration across mesh levels (coarse → fine); squares and dashed lines: the FEniCSx "
             "oracle; grey band with circles: the Pareto front.\n")
    L.append(meta["notes"])
    return "\n".join(L) + "\n"


def notes(P: dict) -> str:
    import os

    out = ["## Summary\n"]
    if os.environ.get("CONV_RUN_NOTE"):  # how the committed run was made, when it departs from the above
        out.append(f"- This run: {os.environ['CONV_RUN_NOTE']}")
    for c, pts in P.items():
        fr = pareto(pts)
        solver = [p for p in fr if not p["oracle"]]
        out.append(f"- **{c}**: the front has {len(fr)} points, {len(solver)} of them solver runs "
                   f"({', '.join(sorted({p['config'] for p in solver})) or 'none'}); the most accurate run overall: "
                   f"{fr[-1]['config']} at level {fr[-1]['level']} ({fr[-1]['error_rms_m']:.2e} m RMS, {fr[-1]['seconds']:.3g} s).")
        sp = speedup_at_equal_error(pts)
        worst = "no oracle accuracy reached" if sp["worst"] is None else f"{sp['worst']:.3g}×"
        out.append(f"  Speed-up at equal error, worst over the oracle runs: {worst}; oracle accuracies no solver run "
                   f"reaches: {len(sp['unreached'])} of {sp['oracle_runs']}.")
    return "\n".join(out) + "\n"


def main() -> dict:
    t0 = time.time()
    data = CS.collect()
    P = {c: points(st) for c, st in data.items()}
    loads = [p["loadavg_before"] for pts in P.values() for p in pts if p.get("loadavg_before") is not None]
    meta = R.meta(t0, metric=METRIC, loadavg_median=float(np.median(loads)) if loads else float("nan"),
                  total_solve_seconds=float(sum(p["seconds"] for pts in P.values() for p in pts)))
    meta["notes"] = notes(P)
    out = {"meta": meta, "points": P, "pareto": {c: pareto(pts) for c, pts in P.items()},
           "speedup_at_equal_error": {c: speedup_at_equal_error(pts) for c, pts in P.items()},
           "reference": {c: st["reference"] for c, st in data.items()}}
    R.write_report("error_vs_time", out, markdown(data, P, meta))
    plot(data, P, R.REPORTS / "error_vs_time.png")
    H.log("wrote reports/error_vs_time.md, error_vs_time.json, error_vs_time.png")
    return out


if __name__ == "__main__":
    main()
