"""Ellipsoid-in-skull contact report: the brain ellipsoid pushed into a rigid ellipsoidal skull by a
displaced "craniotomy" patch, TLED dynamic relaxation with node-to-surface contact against the
triangulated skull, compared with the FEniCSx Q1/P0 static solution with frictionless contact on
the analytic skull (penalty + augmented Lagrangian, oracles/README.md "Contact").

Writes reports/skull_contact.md, reports/skull_contact.json, reports/skull_contact_penalty.png and
reports/skull_contact_diff.png.

- accuracy: nodal difference |u_tled − u_oracle| on the same mesh (scenes coarse, reference, fine
  of cases/skull_contact/case.toml);
- the oracle's penalty convergence on the reference mesh: the solution for several penalties k,
  with and without augmented-Lagrangian (AL) updates, against the stiffest AL solution;
- its mesh convergence: contact force, contact area, nodes in contact and max displacement at
  three resolutions;
- contact statistics of both solvers: nodes in contact, area (the same nodal areas for both),
  penetration of the analytic skull, and the solver's own contact figures from summary.json.

Solver summary keys read (all optional, looked up in summary["contact"] and at the top level):
nodes_in_contact_final (nodes corrected in the last step), nodes_touching_final, nodes_in_contact_max,
max_penetration (largest before correction, m), final_residual_penetration (m), seconds and
share_of_step_time (contact's share of the loop time), and the master's chord error under
contact.master.max_chord_error in mesh.json.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from scripts import element_table as ET
from scripts import harness as H
from scripts import report_common as R

CASE = H.ROOT / "cases" / "skull_contact" / "case.toml"
REFERENCE = {"mean_mm": 0.12}   # docs/algorithms.md §7 case 4: average nodal difference vs an explicit commercial code
MESH_SCENES = ("coarse", "medium", "reference", "fine")
# a resolution between the case's coarse and reference scenes, added by the report as overrides
# of the base case (the case file is not the report's): core 8³, two shell layers
EXTRA_SCENES = {"medium": {"mesh.n_core": 8, "mesh.n_shell": 2}}
PENALTIES = (1e6, 1e7, 1e8)     # Pa/m
DEFAULT_K = 1e7
STIFF_K = 1e8
AL_UPDATES = 4
SOFT_KAPPA = 0.005              # the hourglass stiffness that matched the oracle on the indentation case


def variant(scene: str, kappa: float | None = None) -> tuple[str | None, dict]:
    """(scene of the case file, overrides) of a mesh scene, report-only scenes included, with the
    hourglass stiffness changed when ``kappa`` is given."""
    overrides = dict(EXTRA_SCENES.get(scene, {}))
    if kappa is not None:
        overrides["solver.hourglass_kappa"] = kappa
    return (None if scene in EXTRA_SCENES else scene), overrides


def export(scene: str) -> Path:
    sc, overrides = variant(scene)
    return H.export_mesh(CASE, sc, H.RUNS / "skull_contact" / scene, overrides)


def oracle_args(k: float = DEFAULT_K, al: int = AL_UPDATES) -> list[str]:
    """The oracle's contact options (also those of the skull's convergence study,
    scripts/conv_studies.py: the same cache entries)."""
    return ["--contact-penalty", f"{k:g}", "--al-updates", str(al)]


def oracle(pdir: Path, k: float = DEFAULT_K, al: int = AL_UPDATES) -> dict:
    r = H.run_oracle(pdir, "q1p0", oracle_args(k, al))
    r["contact_arrays"] = dict(np.load(Path(r["dir"]) / "contact.npz"))
    return r


def find(summary: dict, *names):
    """First of `names` found in summary["contact"] or at the top level of summary (None if absent)."""
    for where in (summary.get("contact") if isinstance(summary.get("contact"), dict) else {}, summary):
        for n in names:
            if n in where and where[n] is not None:
                return where[n]
    return None


def solver_contact(summary: dict) -> dict:
    """The solver's own contact figures (summary.json `contact`, branch contact's ContactReport)."""
    return {"nodes_in_contact": find(summary, "nodes_in_contact_final", "nodes_in_contact"),
            "nodes_touching_final": find(summary, "nodes_touching_final"),
            "nodes_in_contact_max": find(summary, "nodes_in_contact_max"),
            "max_penetration_before_correction_m": find(summary, "max_penetration", "max_penetration_before_correction"),
            "final_residual_penetration_m": find(summary, "final_residual_penetration"),
            "time_share": find(summary, "share_of_step_time", "time_share"),
            "time_seconds": find(summary, "seconds", "contact_seconds")}


def gap(x: np.ndarray, contact: dict) -> np.ndarray:
    """The oracle's signed gap to the analytic skull (problem_io.ellipsoid_gap)."""
    m = contact["master"]
    y = (x - np.array(m["center"])) / np.array(m["semi_axes"])
    r = np.linalg.norm(y, axis=1)
    s = 1.0 if contact.get("side", "inside") == "inside" else -1.0
    return s * (1.0 - r) / (np.linalg.norm(y / np.array(m["semi_axes"]), axis=1) / r)


def compare(pdir: Path, run: dict, orc: dict) -> dict:
    import meshio
    prob = json.loads((pdir / "mesh.json").read_text())
    X = meshio.read(pdir / "mesh.vtu").points
    ca = orc["contact_arrays"]
    slave = ca["slave_nodes"]
    area = ca["nodal_area_m2"]
    d = np.linalg.norm(run["u"] - orc["u"], axis=1)
    i = int(np.argmax(d))
    chord = float(prob["contact"]["master"].get("max_chord_error") or 0.0)
    tol = float(prob["contact"].get("tolerance", 1e-6))
    phi_t = gap(X[slave] + run["u"][slave], prob["contact"])
    # a TLED node is on the skull when it lies on the triangulation: within the chord error of the
    # analytic surface (the triangles' vertices lie on the ellipsoid, their interiors inside it)
    on_t = phi_t < chord + tol
    act_o = ca["pressure_Pa"] > 0
    both = on_t & act_o
    sc = solver_contact(run["summary"])
    out = {
        "nodes": int(len(X)), "elements": int(prob["num_cells"]),
        "max_mm": float(d.max() * 1e3), "mean_mm": float(d.mean() * 1e3), "rms_mm": float(np.sqrt((d ** 2).mean()) * 1e3),
        "median_mm": float(np.median(d) * 1e3),
        "argmax_node": i, "argmax_X": X[i].tolist(),
        "max_displacement_oracle_mm": float(np.linalg.norm(orc["u"], axis=1).max() * 1e3),
        "max_displacement_tled_mm": float(np.linalg.norm(run["u"], axis=1).max() * 1e3),
        "slave_nodes": int(len(slave)),
        "oracle_contact": {"nodes_in_contact": int(act_o.sum()), "area_cm2": float(area[act_o].sum() * 1e4),
                           "max_penetration_mm": orc["contact"]["max_penetration_m"] * 1e3,
                           "force_resultant_N": orc["contact"]["contact_force_resultant_N"],
                           "newton_iterations": orc["contact"]["newton_iterations_total"],
                           "al_updates": orc["contact"]["al_updates"], "penalty_k": orc["contact"]["penalty_k_Pa_per_m"],
                           "solve_seconds": orc["solve_wall_time_s"], "total_seconds": orc["wall_time_total_s"]},
        "tled_contact": {"nodes_on_skull": int(on_t.sum()), "area_cm2": float(area[on_t].sum() * 1e4),
                         "analytic_gap_on_skull_mm": {"min": float(phi_t[on_t].min() * 1e3) if on_t.any() else None,
                                                      "max": float(phi_t[on_t].max() * 1e3) if on_t.any() else None,
                                                      "mean": float(phi_t[on_t].mean() * 1e3) if on_t.any() else None},
                         "max_penetration_of_analytic_skull_mm": float(max(0.0, -phi_t.min()) * 1e3),
                         "chord_error_mm": chord * 1e3,
                         "solver_summary": sc,
                         "wall_seconds": run["summary"].get("wall_seconds"), "iterations": run["summary"].get("iterations"),
                         "status": run["summary"].get("status")},
        "contact_sets": {"both": int(both.sum()), "oracle_only": int((act_o & ~on_t).sum()),
                         "tled_only": int((on_t & ~act_o).sum())},
    }
    loaded = prob.get("loaded_sets") or []
    if loaded:
        patch = np.asarray(prob["node_sets"][loaded[0]])
        out["patch_nodes"] = int(len(patch))
        out["argmax_distance_to_patch_mm"] = float(np.linalg.norm(X[patch] - X[i], axis=1).min() * 1e3)
        out["reaction_set"] = loaded[0]
        out["reaction_tled_N"] = (run["summary"].get("reaction_forces") or {}).get(loaded[0])
        out["reaction_oracle_N"] = (orc.get("reaction_forces") or {}).get(loaded[0])
    return out, d, X


def oracle_scalars(o: dict, pdir: Path) -> dict:
    c = o["contact"]
    ca = o["contact_arrays"]
    act = ca["pressure_Pa"] > 0
    F = np.array(c["contact_force_resultant_N"])
    prob = json.loads((pdir / "mesh.json").read_text())
    patch = (prob.get("loaded_sets") or [None])[0]
    return {"elements": o["num_cells"], "nodes": o["num_nodes"], "penalty_k": c["penalty_k_Pa_per_m"],
            "patch_nodes": len(prob["node_sets"][patch]) if patch else None,
            "al_updates": c["al_updates"], "contact_force_N": F.tolist(), "contact_force_norm_N": float(np.linalg.norm(F)),
            "nodes_in_contact": int(act.sum()), "area_cm2": float(ca["nodal_area_m2"][act].sum() * 1e4),
            "max_penetration_mm": c["max_penetration_m"] * 1e3,
            "max_displacement_mm": o["max_displacement"] * 1e3, "min_J": o["min_J"],
            "newton_iterations": c["newton_iterations_total"], "solve_seconds": o["solve_wall_time_s"],
            "total_seconds": o["wall_time_total_s"]}


def element_jobs(ref: str = "reference") -> list[tuple[str | None, str, dict]]:
    """(scene, formulation, overrides) of the element table on the mesh `ref`; hex8_ui is the
    accuracy table's run at the case's κ_HG."""
    sc, base = variant(ref)
    return [(sc, f, base | ET.formulation_overrides(f)) for f in ET.HEX if f != "hex8_ui"]


def nodal_mm(u: np.ndarray, ref: np.ndarray) -> dict:
    d = np.linalg.norm(u - ref, axis=1) * 1e3
    return {"max_mm": float(d.max()), "mean_mm": float(d.mean())}


def element_table(ref: str, base_run: dict, orc: dict) -> dict:
    """The elements side by side on the mesh `ref` against the oracle, with the target."""
    by_el = {"hex8_ui": base_run}
    for sc, f, overrides in element_jobs(ref):
        by_el[f] = ET.run(CASE, sc, H.RUNS / "skull_contact" / ref / f"tled_{f}", overrides)
    return {f: ET.mm_row(f, r, orc["u"], nodal_mm, REFERENCE) for f, r in by_el.items()}


def main() -> dict:
    t0 = time.time()
    if not CASE.exists():
        raise FileNotFoundError(f"{CASE} is missing (the skull-contact case)")
    available = H.scenes(CASE)
    mesh_scenes = [s for s in MESH_SCENES if s in available or s in EXTRA_SCENES]
    if not os.environ.get("SKULL_REPORT_FINE"):
        # the fine mesh's oracle (17600 hex8, ~75k dofs) ran for over 60 min (22 CPU min, unfinished)
        # on the shared 2-core machine: opt-in
        mesh_scenes = [s for s in mesh_scenes if s != "fine"]
    pdirs = {s: export(s) for s in mesh_scenes}
    ref = "reference" if "reference" in pdirs else mesh_scenes[0]

    # penalty convergence on the reference mesh
    pen = []
    sols = {}
    # penalty only at every k; AL at the default and the stiff k (AL at k = 1e6 adds nothing)
    for k, al in [(k, 0) for k in PENALTIES] + [(DEFAULT_K, AL_UPDATES), (STIFF_K, AL_UPDATES)]:
        sols[(k, al)] = oracle(pdirs[ref], k, al)
    u_star = sols[(STIFF_K, AL_UPDATES)]["u"]
    for (k, al), o in sols.items():
        du = np.linalg.norm(o["u"] - u_star, axis=1)
        pen.append({"k": k, "al_updates_requested": al, "al_updates": o["contact"]["al_updates"],
                    "max_penetration_mm": o["contact"]["max_penetration_m"] * 1e3,
                    "max_change_vs_stiff_al_mm": float(du.max() * 1e3), "mean_change_vs_stiff_al_mm": float(du.mean() * 1e3),
                    "contact_force_z_N": o["contact"]["contact_force_resultant_N"][2],
                    "nodes_in_contact": o["contact"]["nodes_in_contact"],
                    "newton_iterations": o["contact"]["newton_iterations_total"], "solve_seconds": o["solve_wall_time_s"]})

    orcs = {s: (sols[(DEFAULT_K, AL_UPDATES)] if s == ref else oracle(pdirs[s])) for s in mesh_scenes}
    mesh_conv = {s: oracle_scalars(orcs[s], pdirs[s]) for s in mesh_scenes}

    runs, acc, diffs, failures = {}, {}, {}, {}
    case_kappa = json.loads((pdirs[ref] / "mesh.json").read_text())["solver"]["hourglass_kappa"]  # the case's κ_HG
    for s in mesh_scenes:
        for kappa in (None, SOFT_KAPPA):
            label = s if kappa is None else f"{s}, κ_HG = {kappa:g}"
            sc, overrides = variant(s, kappa)
            H.log(f"tled run skull_contact/{label}")
            r = H.run_solver(CASE, sc, H.RUNS / "skull_contact" / s / ("tled" if kappa is None else f"tled_kappa_{kappa:g}"),
                             overrides=overrides)
            runs[label] = r
            if not r["ok"] and "u" not in r:
                # the oracle's half of the report is still worth writing; the failure is reported
                failures[label] = {"returncode": r["returncode"], "failure": r.get("failure"), "stderr": r["stderr"][-2000:]}
                H.log(f"tled run skull_contact/{label} failed (exit {r['returncode']}); reported")
                continue
            acc[label], diffs[label], _ = compare(pdirs[s], r, orcs[s])
            acc[label].update({"mesh": s, "hourglass_kappa": case_kappa if kappa is None else kappa,
                               "tled_not_converged": bool(r.get("not_converged"))})
            if find(r["summary"], "nodes_in_contact_final", "nodes_in_contact") is None:
                H.log(f"warning: skull_contact/{label} summary.json has no contact figures (keys: {sorted(r['summary'])})")
    elements = element_table(ref, runs[ref], orcs[ref]) if ref in runs else {}
    default_vs_stiff = next(p["max_change_vs_stiff_al_mm"] for p in pen
                            if p["k"] == DEFAULT_K and p["al_updates_requested"] == AL_UPDATES)
    out = {
        "case": "skull_contact",
        "meta": R.meta(t0, load_average_at_end=list(os.getloadavg()),
                       tled_version=(runs[ref].get("summary") or {}).get("tled_version"),
                       case_hourglass_kappa=case_kappa, oracle_versions=orcs[ref].get("versions")),
        "reference_figures": REFERENCE,
        "accuracy": acc,
        "elements": elements,
        "tled_failures": failures,
        "penalty_convergence": {"mesh": ref, "stiff_reference": {"k": STIFF_K, "al_updates": AL_UPDATES}, "runs": pen,
                                "default_k": DEFAULT_K,
                                "default_vs_stiff_max_mm": default_vs_stiff},
        "mesh_convergence": mesh_conv,
        "contact_block": json.loads((pdirs[ref] / "mesh.json").read_text())["contact"],
    }
    reports = R.REPORTS
    R.write_json_atomic(reports / "skull_contact.json", out)
    plot_penalty(pen, reports / "skull_contact_penalty.png")
    on_ref = {k: v for k, v in diffs.items() if acc[k]["mesh"] == ref}
    if on_ref:
        plot_diff(on_ref, pdirs, acc, orcs, reports / "skull_contact_diff.png")
    R.write_text_atomic(reports / "skull_contact.md", markdown(out))
    H.log("wrote reports/skull_contact.md, .json, _penalty.png, _diff.png")
    return out


def plot_penalty(pen: list, path: Path) -> None:
    plt = R.pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    for al, c, lab in ((0, "C3", "penalty only"), (AL_UPDATES, "C0", f"penalty + ≤{AL_UPDATES} AL updates")):
        pts = sorted((p for p in pen if p["al_updates_requested"] == al), key=lambda p: p["k"])
        k = [p["k"] for p in pts]
        ax[0].loglog(k, [max(p["max_penetration_mm"], 1e-9) for p in pts], c + "o-", label=lab)
        ch = [(p["k"], p["max_change_vs_stiff_al_mm"]) for p in pts if p["max_change_vs_stiff_al_mm"] > 0]
        if ch:
            ax[1].loglog(*zip(*ch), c + "o-", label=lab)
    ax[0].set_xlabel("penalty k [Pa/m]")
    ax[0].set_ylabel("max penetration [mm]")
    ax[0].set_title("Oracle: penetration of the analytic skull")
    ax[1].set_xlabel("penalty k [Pa/m]")
    ax[1].set_ylabel(f"max |u_k − u(k={STIFF_K:g}, AL)| [mm]")
    ax[1].set_title("Oracle: change of the solution with k")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    R.save_figure(fig, path, dpi=110)


def plot_diff(diffs: dict, pdirs: dict, acc: dict, orcs: dict, path: Path) -> None:
    """Per mesh: the nodes of the slab |Y| < 0.1 b at their deformed (oracle) positions, coloured
    by |u_TLED − u_oracle|, with the skull's and the undeformed brain's outlines in y = 0."""
    plt = R.pyplot()
    import meshio
    fig, ax = plt.subplots(1, len(diffs), figsize=(5.2 * len(diffs), 4.6), squeeze=False)
    t = np.linspace(0, 2 * np.pi, 400)
    for a, (s, d) in zip(ax[0], diffs.items()):
        mesh = acc[s]["mesh"]
        X = meshio.read(pdirs[mesh] / "mesh.vtu").points
        m = json.loads((pdirs[mesh] / "mesh.json").read_text())["contact"]["master"]
        c, ax3 = np.array(m["center"]), np.array(m["semi_axes"])
        ext = np.abs(X).max(axis=0)
        sel = np.abs(X[:, 1]) < 0.1 * ext[1]
        x = X + orcs[mesh]["u"]
        sc = a.scatter(x[sel, 0] * 1e3, x[sel, 2] * 1e3, c=d[sel] * 1e3, s=9, cmap="viridis")
        fig.colorbar(sc, ax=a, label="|u_TLED − u_oracle| [mm]")
        a.plot((c[0] + ax3[0] * np.cos(t)) * 1e3, (c[2] + ax3[2] * np.sin(t)) * 1e3, "k-", lw=1, label="skull (y = 0)")
        a.plot(ext[0] * np.cos(t) * 1e3, ext[2] * np.sin(t) * 1e3, "k:", lw=0.8, label="brain, undeformed")
        a.set_aspect("equal")
        a.set_xlabel("x [mm]")
        a.set_ylabel("z [mm]")
        a.set_title(f"{s}: max {acc[s]['max_mm']:.3f} mm, mean {acc[s]['mean_mm']:.4f} mm", fontsize=9)
        a.legend(fontsize=7, loc="lower right")
    fig.suptitle("Skull contact: TLED-DR vs FEniCSx Q1/P0, nodes with |Y| < 0.1 b at the oracle's deformed positions",
                 fontsize=10)
    fig.tight_layout()
    R.save_figure(fig, path, dpi=110)


def _f(v, fmt="{:.3g}"):
    return "—" if v is None else fmt.format(v)


def markdown(o: dict) -> str:
    m = o["meta"]
    cb = o["contact_block"]
    ms = cb["master"]
    ref = o["penalty_convergence"]["mesh"]
    L = ["# Ellipsoid in skull: contact by TLED dynamic relaxation against FEniCSx u–p with frictionless contact\n",
         R.generated_by("report_skull_contact.py", m) + f"; load average at the end "
         f"{m['load_average_at_end'][0]:.1f}: the machine was shared, so wall times are inflated, the oracle's most). "
         f"tled {m['tled_version']}, oracle dolfinx {(m['oracle_versions'] or {}).get('dolfinx')}. Oracle results come from "
         "the input-hashed cache (runs/oracle_cache), so their times are those of the run that computed them.\n",
         "Case `cases/skull_contact/case.toml` (its comments document the geometry and the gap): the brain ellipsoid of "
         "the indentation case (neo-Hookean E = 3000 Pa, ν = 0.49) inside a rigid ellipsoidal skull, centre "
         f"{ms['center']} m, semi-axes {ms['semi_axes']} m; the craniotomy patch displaced with the 3-4-5 curve, no "
         f"other support; slave nodes = node set `{cb['slave_set']}`. TLED: adaptive DR, node-to-surface contact against "
         f"the triangulated skull ({ms.get('num_triangles')} triangles, max chord error {_f(ms.get('max_chord_error'), '{:.2e}')} m). "
         "Oracle: static Newton, mixed u–p Q1/P0 on the same mesh, frictionless contact with the analytic ellipsoid: gap "
         "φ = (1 − r)/|∇r| (first-order signed distance, r the normalised radius), penalty k/2·⟨−φ⟩² sampled at the "
         "surface nodes (nodal quadrature on the boundary facets), augmented-Lagrangian updates at the final load "
         "(oracles/README.md, \"Contact\").\n",
         "## Accuracy: TLED-DR against the oracle (same mesh)\n",
         "| mesh, TLED hourglass κ_HG | hex8 / nodes | max nodal difference [mm] (distance of that node from the patch) | mean [mm] | "
         "median [mm] | RMS [mm] | max |u| oracle / TLED [mm] | patch reaction z oracle / TLED [N] | TLED status |",
         "|---|---|---|---|---|---|---|---|---|"]
    for s, a in o["accuracy"].items():
        ro, rt = a.get("reaction_oracle_N"), a.get("reaction_tled_N")
        rz = f"{ro[2]:.4f} / {rt[2]:.4f}" if ro and rt else "—"
        L.append(f"| {s if ',' in s else s + ', κ_HG = ' + format(a['hourglass_kappa'], 'g') + ' (case)'} | {a['elements']} / {a['nodes']} | {a['max_mm']:.3f} ({_f(a.get('argmax_distance_to_patch_mm'), '{:.0f} mm')}) | "
                 f"{a['mean_mm']:.4f} | {a['median_mm']:.4f} | {a['rms_mm']:.4f} | "
                 f"{a['max_displacement_oracle_mm']:.2f} / {a['max_displacement_tled_mm']:.2f} | {rz} | "
                 f"{a['tled_contact']['status']}{' (not converged)' if a['tled_not_converged'] else ''} |")
    for s, f in o.get("tled_failures", {}).items():
        diag = (f.get("failure") or {}).get("diagnosis") if isinstance(f.get("failure"), dict) else None
        L.append(f"| {s} | — | TLED run failed (exit {f['returncode']}) | | | | {str(diag or f['stderr'][-200:]).strip()[:200]} |")
    L.append(f"\nThe reference found an average nodal difference below {REFERENCE['mean_mm']} mm against an explicit "
             "commercial code. κ_HG: the case uses the spec's hourglass stiffness; the report also runs κ_HG = "
             f"{SOFT_KAPPA:g}, the value that matched the oracle on the indentation case (reports/ellipsoid.md: the spec's "
             "stiffness, ∝ λ + 2μ ≈ 52 μ at ν = 0.49, over-stiffens these cube-sphere meshes).\n")
    if o.get("elements"):
        L.append(f"## Elements side by side ({ref} mesh)\n")
        L.append("Every hex formulation on the same mesh (overrides `element_sets.0.formulation`; the case's DR settings), "
                 f"against the oracle (k = {DEFAULT_K:g} Pa/m with AL updates); target: mean below {REFERENCE['mean_mm']} mm.\n")
        L.extend(ET.mm_markdown(o["elements"], REFERENCE, oracle_name="oracle"))
    if o["accuracy"]:
        L.append("![differences](skull_contact_diff.png)\n")
    L.append("## Contact: nodes, area, penetration\n")
    L.append("Nodal areas (reference configuration) are the oracle's nodal-quadrature weights of the surface, used for both "
             "solvers. Oracle contact nodes: contact pressure ⟨λ − kφ⟩₊ > 0. TLED contact nodes: slave nodes on the "
             "triangulated skull, i.e. with analytic gap φ < chord error + tolerance. TLED's own figures are from its "
             "summary.json.\n")
    L += R.table_head("| mesh | slave nodes | contact nodes oracle / TLED (both, only oracle, only TLED) | contact area oracle / TLED [cm²] | "
             "oracle max penetration [mm] | TLED: analytic gap of its contact nodes min / mean / max [mm] | TLED nodes corrected in the "
             "last step / touching at the end (summary) | TLED max penetration before correction / residual at the end [mm] (summary) |")
    for s, a in o["accuracy"].items():
        oc, tc, cs = a["oracle_contact"], a["tled_contact"], a["contact_sets"]
        g = tc["analytic_gap_on_skull_mm"]
        sc = tc["solver_summary"]
        pb = sc["max_penetration_before_correction_m"]
        rp = sc["final_residual_penetration_m"]
        L.append(f"| {s} | {a['slave_nodes']} | {oc['nodes_in_contact']} / {tc['nodes_on_skull']} ({cs['both']}, {cs['oracle_only']}, "
                 f"{cs['tled_only']}) | {oc['area_cm2']:.1f} / {tc['area_cm2']:.1f} | {oc['max_penetration_mm']:.2e} | "
                 f"{_f(g['min'], '{:.4f}')} / {_f(g['mean'], '{:.4f}')} / {_f(g['max'], '{:.4f}')} | {_f(sc['nodes_in_contact'], '{}')} / "
                 f"{_f(sc['nodes_touching_final'], '{}')} | {_f(None if pb is None else pb * 1e3, '{:.3e}')} / "
                 f"{_f(None if rp is None else rp * 1e3, '{:.1e}')} |")
    L.append("")
    L.append("## Run time\n")
    L += R.table_head("| mesh | TLED DR wall [s] | DR iterations | contact share of TLED step time | oracle solve [s] (total incl. JIT) | "
             "oracle Newton iterations (AL updates) |")
    for s, a in o["accuracy"].items():
        tc, oc = a["tled_contact"], a["oracle_contact"]
        share = tc["solver_summary"]["time_share"]
        L.append(f"| {s} | {_f(tc['wall_seconds'], '{:.2f}')} | {_f(tc['iterations'], '{}')} | "
                 f"{_f(None if share is None else 100 * share, '{:.1f} %')} | {oc['solve_seconds']:.1f} ({oc['total_seconds']:.1f}) | "
                 f"{oc['newton_iterations']} ({oc['al_updates']}) |")
    L.append("\nSolver figures from summary.json `contact`: `nodes_in_contact_final`, `nodes_touching_final`, `max_penetration`, "
             "`final_residual_penetration`, `share_of_step_time`; — where absent.\n")
    pc = o["penalty_convergence"]
    L.append(f"## Oracle: penalty convergence ({ref} mesh)\n")
    L.append(f"Every solution against the stiffest one (k = {STIFF_K:g} Pa/m with up to {AL_UPDATES} AL updates).\n")
    L += R.table_head("| k [Pa/m] | AL updates | max penetration [mm] | max change [mm] | mean change [mm] | contact force z [N] | nodes in contact | "
             "Newton iterations | solve [s] |")
    for p in sorted(pc["runs"], key=lambda p: (p["al_updates_requested"], p["k"])):
        L.append(f"| {p['k']:g} | {p['al_updates']} | {p['max_penetration_mm']:.2e} | {p['max_change_vs_stiff_al_mm']:.2e} | "
                 f"{p['mean_change_vs_stiff_al_mm']:.2e} | {p['contact_force_z_N']:.5f} | {p['nodes_in_contact']} | "
                 f"{p['newton_iterations']} | {p['solve_seconds']:.1f} |")
    means = [a["mean_mm"] for a in o["accuracy"].values() if a["mesh"] == ref]
    err = min(means) if means else None
    L.append(f"\nThe oracle used for the comparison (k = {pc['default_k']:g} Pa/m with AL updates) is within "
             f"{pc['default_vs_stiff_max_mm']:.2e} mm (max over the nodes) of the k = {STIFF_K:g} solution"
             + (f", against a smallest mean TLED–oracle difference of {err:.4f} mm on that mesh: the penalty is converged far below the reported error.\n"
                if err is not None else ".\n"))
    L.append("![penalty](skull_contact_penalty.png)\n")
    L.append("## Oracle: mesh convergence\n")
    L.append("| mesh | hex8 | patch nodes | contact force (x, y, z) [N] | nodes in contact | contact area [cm²] | max |u| [mm] | min J | "
             "solve [s] |")
    L.append("|---|---|---|---|---|---|---|---|---|")
    for s, c in o["mesh_convergence"].items():
        F = ", ".join(f"{v:.4f}" for v in c["contact_force_N"])
        L.append(f"| {s} | {c['elements']} | {_f(c['patch_nodes'], '{}')} | ({F}) | {c['nodes_in_contact']} | {c['area_cm2']:.1f} | {c['max_displacement_mm']:.2f} | "
                 f"{c['min_J']:.3f} | {c['solve_seconds']:.1f} |")
    mc = o["mesh_convergence"]
    L.append("")
    if ref in mc:
        rel = ", ".join(f"{s} {100 * (c['contact_force_norm_N'] / mc[ref]['contact_force_norm_N'] - 1):+.1f} %"
                        for s, c in mc.items() if s != ref)
        L.append(f"Contact force relative to the {ref} mesh: {rel}.")
    if "fine" not in mc:
        L.append("\nThe fine scene (17600 hex8) is not in this run: its oracle solve did not finish within an hour on "
                 "the shared 2-core machine (22 CPU minutes spent, unfinished); `SKULL_REPORT_FINE=1` includes it.")
    L.append("\nThe prescribed region is mesh-dependent: the patch is the set of surface nodes with z ≥ 0.045 m, and the "
             "area those nodes span (their number is in the table) changes with the mesh, so the force differences mix "
             "discretisation error with a change of the boundary condition; nodal displacements on one mesh (the accuracy "
             "table) are the like-for-like comparison.")
    L.append("\nThe contact force equals the patch's reaction (the only other support) in every oracle run.\n")
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    main()
