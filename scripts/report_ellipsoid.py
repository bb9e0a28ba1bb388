"""Ellipsoid indentation report: adaptive and fixed-parameter dynamic relaxation (DR) against the
FEniCSx Q1/P0 static solution, the termination estimate against the true error, and the cost of
DR, damped TLED and FEniCSx side by side.

Writes reports/ellipsoid.md, reports/ellipsoid.json and reports/ellipsoid.png.

True DR iteration error at iteration k: |u_k − u_∞|∞ with u_∞ the ε = 1e-7 m run (scene `tight`),
u_k from a run of the same case stopped by its iteration limit at k (status "not_converged",
written to not_converged.vtu): every point of the history is a run.
"""
from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np

from scripts import element_table as ET
from scripts import harness as H
from scripts import report_common as R

CASE = H.ROOT / "cases" / "ellipsoid" / "case.toml"
REFERENCE = {"max_mm": 0.6, "mean_mm": 0.025}  # docs/algorithms.md §7 case 3, against a hybrid-element static solution
ELEMENT_SCENE = "reference"  # the elements side by side: the reference mesh, the case's DR settings
KAPPA_SCENES = [("reference", 0.075), ("kappa_0p02", 0.02), ("kappa_0p005", 0.005)]


def history_csv(d: Path) -> dict:
    rows = list(csv.DictReader(open(d / "dr_history.csv")))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def run_scene(scene: str, sub: str | None = None, **kw) -> dict:
    out = H.RUNS / "ellipsoid" / scene / (sub or "tled")
    H.log(f"tled run ellipsoid/{scene} {sub or ''}")
    return H.run_solver(CASE, scene, out, **kw)


def element_jobs() -> list[tuple[str, str, dict]]:
    """(scene, formulation, overrides) of the element table; hex8_ui is the scene itself (κ_HG 0.075)."""
    return [(ELEMENT_SCENE, f, ET.formulation_overrides(f)) for f in ET.HEX if f != "hex8_ui"]


def element_table(runs: dict, ref_u: np.ndarray, vs_oracle) -> dict:
    """The elements side by side against the Q1/P0 oracle on the same mesh, with the targets."""
    by_el = {"hex8_ui": runs[ELEMENT_SCENE]}
    for scene, f, overrides in element_jobs():
        by_el[f] = ET.run(CASE, scene, H.RUNS / "ellipsoid" / scene / f"tled_{f}", overrides)
    return {f: ET.mm_row(f, r, ref_u, vs_oracle, REFERENCE) for f, r in by_el.items()}


def main() -> dict:
    t0 = time.time()
    res: dict = {"runs": {}, "oracles": {}}
    # meshes + oracles: Q1/P0 on the reference mesh and on the coarse one, Q2/Q1 on the coarse one
    pdir = H.export_mesh(CASE, "reference", H.RUNS / "ellipsoid" / "reference")
    cdir = H.export_mesh(CASE, "coarse", H.RUNS / "ellipsoid" / "coarse")
    q1 = H.run_oracle(pdir, "q1p0")
    q1c = H.run_oracle(cdir, "q1p0")
    q2c = H.run_oracle(cdir, "q2q1", ["--quadrature-degree", "6"])
    runs = {s: run_scene(s) for s in ["reference", "tight", "fixed_a0", "fixed_a0_low", "coarse"] + [k for k, _ in KAPPA_SCENES[1:]]}
    for s, r in runs.items():
        assert r["ok"], f"{s}: {r.get('failure') or r['stderr']}"
    u_inf = runs["tight"]["u"]
    eps = runs["reference"]["summary"]["tolerance"]
    # damped TLED to DR's accuracy: lengthen the run until it is within ε of u_∞
    tled_runs = []
    for end in (0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0):
        r = run_scene("tled", f"tled_end{end:g}", overrides={"solver.end_time": end})
        assert r["ok"], r.get("failure") or r["stderr"]
        err = float(np.abs(r["u"] - u_inf).max())
        tled_runs.append({"end_time": end, "steps": r["summary"]["steps"], "wall_seconds": r["summary"]["wall_seconds"],
                          "error_vs_dr_converged_m": err, "u": r["u"], "summary": r["summary"]})
        if err < eps:
            break
    # true-error history: the same case stopped at k iterations
    hist = {}
    for scene in ("reference", "fixed_a0"):
        total = runs[scene]["summary"]["iterations"]
        first = runs[scene]["summary"]["load_iterations"] + 20  # the limit must lie after the loading phase
        ks = sorted({int(k) for k in np.linspace(first, total, 14)} | {total})
        pts = []
        for k in ks:
            r = run_scene(scene, f"stop_{k}", overrides={"solver.max_iterations": k})
            if "u" not in r:
                raise RuntimeError(f"stopped run at {k} iterations gave no state: {r.get('failure') or r['stderr']}")
            pts.append({"iteration": k, "true_error_m": float(np.abs(r["u"] - u_inf).max()),
                        "error_vs_oracle_max_m": float(np.linalg.norm(r["u"] - q1["u"], axis=1).max())})
        hist[scene] = {"points": pts, "estimate": history_csv(H.RUNS / "ellipsoid" / scene / "tled")}

    x = __import__("meshio").read(pdir / "mesh.vtu").points
    top = np.array(json.loads((pdir / "mesh.json").read_text())["node_sets"]["top"])

    def vs_oracle(u, ref, pts=x):
        d = np.linalg.norm(u - ref, axis=1)
        i = int(np.argmax(d))
        # distance of the worst node from the displaced patch (nearest top-cap node, reference coordinates)
        dist = float(np.linalg.norm(pts[top] - pts[i], axis=1).min()) if pts is x else None
        return {"max_mm": float(d.max() * 1e3), "mean_mm": float(d.mean() * 1e3), "argmax_node": i,
                "argmax_X": pts[i].tolist(), "argmax_distance_to_top_cap_mm": None if dist is None else dist * 1e3}

    elements = element_table(runs, q1["u"], vs_oracle)
    summary = {}
    for scene, kappa in KAPPA_SCENES:
        r = runs[scene]
        s = r["summary"]
        summary[scene] = {"hourglass_kappa": kappa, "vs_q1p0": vs_oracle(r["u"], q1["u"]),
                          "iterations": s["iterations"], "wall_seconds": s["wall_seconds"],
                          "reaction_top_N": s["reaction_forces"]["top"], "hourglass_energy_share": s["hourglass_energy_share"]}
    xc = __import__("meshio").read(cdir / "mesh.vtu").points
    coarse = {"vs_q1p0_coarse": vs_oracle(runs["coarse"]["u"], q1c["u"], xc),
              "q1p0_vs_q2q1_coarse": vs_oracle(q1c["u"], q2c["u"], xc),
              "reaction_top_N": runs["coarse"]["summary"]["reaction_forces"]["top"]}
    dr = {}
    for scene in ("reference", "fixed_a0", "fixed_a0_low", "tight"):
        s = runs[scene]["summary"]
        dr[scene] = {"iterations": s["iterations"], "wall_seconds": s["wall_seconds"], "a0": s.get("a0"), "am": s.get("am"),
                     "rho": s.get("rho"), "final_error_estimate_m": s["final_error_estimate"],
                     "true_error_m": float(np.abs(runs[scene]["u"] - u_inf).max()) if scene != "tight" else None,
                     "tolerance_m": s["tolerance"], "status": s["status"]}
    tled_final = tled_runs[-1]
    out = {
        "case": "ellipsoid",
        "meta": R.meta(t0, tled_version=runs["reference"]["summary"].get("tled_version"), oracle_versions=q1.get("versions")),
        "mesh": {"nodes": runs["reference"]["summary"]["nodes"], "elements": runs["reference"]["summary"]["elements"],
                 "coarse_elements": runs["coarse"]["summary"]["elements"]},
        "reference_figures": REFERENCE,
        "accuracy_vs_q1p0": summary,
        "elements": elements,
        "coarse": coarse,
        "dr": dr,
        "tled": [{k: v for k, v in t.items() if k not in ("u", "summary")} for t in tled_runs],
        "oracle": {"q1p0": {"solve_seconds": q1["solve_wall_time_s"], "newton_iterations": q1["newton_iterations_total"],
                            "reaction_top_N": q1["reaction_forces"]["top"]},
                   "q1p0_coarse": {"solve_seconds": q1c["solve_wall_time_s"], "reaction_top_N": q1c["reaction_forces"]["top"]},
                   "q2q1_coarse": {"solve_seconds": q2c["solve_wall_time_s"], "reaction_top_N": q2c["reaction_forces"]["top"],
                                   "quadrature_degree": q2c["quadrature_degree"]}},
        "history": {s: h["points"] for s, h in hist.items()},
    }
    R.write_report("ellipsoid", out, markdown(out, tled_final))
    plot(hist, eps, R.REPORTS / "ellipsoid.png")
    H.log("wrote reports/ellipsoid.md, ellipsoid.json, ellipsoid.png")
    return out


def plot(hist: dict, eps: float, path: Path) -> None:
    plt = R.pyplot()

    fig, ax = plt.subplots(1, 1, figsize=(8, 5.5))
    for (scene, label), c in zip([("reference", "adaptive DR"), ("fixed_a0", "fixed-parameter DR (A0 = 10× adaptive)")], ["C0", "C3"]):
        h = hist[scene]
        it = [p["iteration"] for p in h["points"]]
        ax.semilogy(it, [p["true_error_m"] for p in h["points"]], c + "o-", label=f"{label}: true error |u_k − u_∞|∞")
        e = h["estimate"]
        ok = e["error_estimate"] > 0
        ax.semilogy(e["iteration"][ok], e["error_estimate"][ok], c + "--", label=f"{label}: termination estimate")
    ax.axhline(eps, color="k", lw=0.8, ls=":", label=f"ε = {eps:g} m")
    ax.set_xlabel("iteration")
    ax.set_ylabel("error [m]")
    ax.set_title("Ellipsoid indentation: DR convergence (u_∞: the ε = 1e-7 m run)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    R.save_figure(fig, path, dpi=110)


def markdown(o: dict, tled_final: dict) -> str:
    m = o["meta"]
    L = ["# Ellipsoid indentation: dynamic relaxation against the FEniCSx u–p static solution\n",
         R.generated_by("report_ellipsoid.py", m) + f"). tled {m['tled_version']}, oracle dolfinx "
         f"{(m['oracle_versions'] or {}).get('dolfinx')}.\n",
         f"Case `cases/ellipsoid/case.toml`: ellipsoid with semi-axes 0.075 × 0.06 × 0.05 m, structured cube-sphere hex mesh "
         f"({o['mesh']['elements']} hex8, {o['mesh']['nodes']} nodes: the reference's size), neo-Hookean E = 3000 Pa, ν = 0.49; "
         "surface nodes with z ≤ −0.045 m fixed, surface nodes with z ≥ 0.045 m displaced (0, 0, −0.02) m with the 3-4-5 curve "
         "over the first 500 iterations; under-integrated hex8 with hourglass control; adaptive DR to ε = 1e-5 m. Oracle: "
         "static Newton, mixed u–p Q1/P0 on the same mesh.\n",
         "## Accuracy against the Q1/P0 oracle (same mesh)\n",
         *R.table_head("| hourglass κ_HG | max nodal difference [mm] | mean [mm] | where the max is (X, distance to the displaced patch) | top reaction z [N] | hourglass energy share |")]
    q1r = o["oracle"]["q1p0"]["reaction_top_N"][2]
    for scene, a in o["accuracy_vs_q1p0"].items():
        v = a["vs_q1p0"]
        X = ", ".join(f"{c:.3f}" for c in v["argmax_X"])
        L.append(f"| {a['hourglass_kappa']} | {v['max_mm']:.3f} | {v['mean_mm']:.4f} | ({X}) m, {v['argmax_distance_to_top_cap_mm']:.0f} mm | "
                 f"{a['reaction_top_N'][2]:.4f} | {a['hourglass_energy_share']:.3f} |")
    L.append(f"| oracle Q1/P0 | — | — | — | {q1r:.4f} | — |")
    if o.get("elements"):
        L.append("\n## Elements side by side\n")
        L.append("The reference mesh with every hex formulation (overrides `element_sets.0.formulation`; the case's DR "
                 f"settings, ε = 1e-5 m), against Q1/P0 on the same mesh; targets {REFERENCE['max_mm']} mm max and "
                 f"{REFERENCE['mean_mm']} mm mean.\n")
        L.extend(ET.mm_markdown(o["elements"], REFERENCE))
    L.append(f"\nThe reference found {REFERENCE['max_mm']} mm max (at the edge of the displaced area) and {REFERENCE['mean_mm']} mm "
             "mean against a hybrid-element static solution.\n")
    L.append("The hourglass stiffness of docs/algorithms.md §4, k = κ_HG (λ+2μ) V0 Σ(∂h/∂X)²/8, scales with the P-wave modulus, "
             "about 52 μ at ν = 0.49. On this mesh (cube-sphere elements are far from parallelepipeds, so smooth fields have "
             "hourglass content) the spec's κ_HG = 0.075 makes the model too stiff: the hourglass control carries a large share "
             "of the strain energy and the reaction is too high. κ_HG = 0.005 reaches the reference's accuracy. The case keeps "
             "the spec's 0.075 as its base; the κ scenes are in the case file.\n")
    c = o["coarse"]
    L.append(f"Coarse mesh ({o['mesh']['coarse_elements']} hex8): DR vs Q1/P0 {c['vs_q1p0_coarse']['max_mm']:.3f} mm max, "
             f"{c['vs_q1p0_coarse']['mean_mm']:.4f} mm mean; the oracle's own discretisation error there, Q1/P0 vs Q2/Q1 "
             f"(degree {o['oracle']['q2q1_coarse']['quadrature_degree']}): {c['q1p0_vs_q2q1_coarse']['max_mm']:.3f} mm max, "
             f"{c['q1p0_vs_q2q1_coarse']['mean_mm']:.4f} mm mean. (Q2/Q1 on the reference mesh did not fit this main job's time on "
             "2 cores.)\n")
    L.append("## DR: iterations, the termination estimate and the true error\n")
    L += R.table_head("| run | A0 | iterations | wall [s] | estimate at termination [m] | true error at termination [m] | estimate / true |")
    names = {"reference": "adaptive", "fixed_a0": "fixed, A0 = 10× adaptive", "fixed_a0_low": "fixed, A0 = 0.1× adaptive", "tight": "adaptive, ε = 1e-7 m (u_∞)"}
    for scene, d in o["dr"].items():
        te = d["true_error_m"]
        ratio = f"{d['final_error_estimate_m'] / te:.2f}" if te else "—"
        L.append(f"| {names[scene]} | {d['a0']:.4g} | {d['iterations']} | {d['wall_seconds']:.2f} | {d['final_error_estimate_m']:.2e} | "
                 f"{'—' if te is None else f'{te:.2e}'} | {ratio} |")
    L.append("\nTrue error: against the ε = 1e-7 m run. Estimate: ρ∞/(1 − ρ∞)·‖Δu‖∞ with ρ∞ = ρc + 0.2(1 − ρc).\n")
    L.append("## Cost: DR, damped TLED and FEniCSx side by side\n")
    L += R.table_head("| solver | to | work | wall [s] |")
    d = o["dr"]["reference"]
    L.append(f"| adaptive DR | estimate < 1e-5 m | {d['iterations']} iterations | {d['wall_seconds']:.2f} |")
    for t in o["tled"]:
        L.append(f"| damped TLED, α = 25 /s, load 0.5 s, end {t['end_time']:g} s | error vs u_∞ = {t['error_vs_dr_converged_m']:.1e} m | "
                 f"{t['steps']} steps | {t['wall_seconds']:.2f} |")
    L.append(f"| FEniCSx Q1/P0 Newton (20 increments) | Newton rtol 1e-10 | {o['oracle']['q1p0']['newton_iterations']} Newton iterations | "
             f"{o['oracle']['q1p0']['solve_seconds']:.1f} |")
    L.append("\n![ellipsoid](ellipsoid.png)\n")
    L.append("Each point of the true-error curves is a run of the same case stopped by its iteration limit (reported as "
             "not converged); the estimate is the solver's own, from `dr_history.csv`.\n")
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    main()
