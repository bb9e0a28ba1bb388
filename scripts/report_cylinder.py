"""Bi-material cylinder report (docs/algorithms.md §7, case 2): Tet4, ANP and IANP against Hexa
(hex8_full) and against the FEniCSx u-p oracles (Q1/P0 on the hex mesh, P2/P1 on a tet mesh).

Writes reports/cylinder.md, reports/cylinder.json and reports/cylinder.png.

Mesh levels (scenes of cases/cylinder/case.toml): "coarse", "medium", "reference" (the
reference's sizes). Which run: env CYLINDER_LEVELS (comma-separated, default "coarse,medium,reference");
the P2/P1 oracle (the costly one) only on CYLINDER_P2P1_LEVELS (default "coarse").

Errors are taken at the tet mesh's surface nodes: d_i = |u_tet(X_i) − u_ref(X_i)|, where u_ref is
Hexa's (or Q1/P0's) trilinear interpolant on the hex mesh of the same level, evaluated at X_i
(scripts/meshinterp.py: each point located in the hex mesh by Newton inversion of the trilinear
map in the nearest cells; the tet nodes on the curved surface lie up to the chord sagitta outside
the faceted hex surface, where the nearest cell's interpolant is extended), or the P2/P1 vertex
value at the same node.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from scripts import element_table as ET
from scripts import harness as H
from scripts import meshinterp as MI
from scripts import report_common as R

CASE = H.ROOT / "cases" / "cylinder" / "case.toml"
LEVELS = {
    "coarse": {"hexa": "hexa_coarse", "tet4": "tet4_coarse", "anp": "anp_coarse", "ianp": "ianp_coarse"},
    "medium": {"hexa": "hexa_medium", "tet4": "tet4_medium", "anp": "anp_medium", "ianp": "ianp_medium"},
    "reference": {"hexa": "hexa", "tet4": "tet4", "anp": "anp", "ianp": "ianp"},
}
# damped TLED to rest (Hexa on the level's hex mesh) beside the DR default: the dynamic comparison
TLED_SCENES = {"coarse": "tled", "medium": "tled_medium"}
# the variational averaged-volume tet (tet4_vanp): the Tet4 scene of each level with its formulation overridden
for _lv in LEVELS.values():
    _lv["vanp"] = _lv["tet4"]
OVERRIDES = {"vanp": ET.formulation_overrides("tet4_vanp", 2)}
TETS = ["tet4", "anp", "ianp", "vanp"]
FORMULATION = {"hexa": "hex8_full", "tet4": "tet4", "anp": "tet4_anp", "ianp": "tet4_ianp", "vanp": "tet4_vanp"}
LABEL = {"hexa": "Hexa", "tet4": "Tet4", "anp": "ANP", "ianp": "IANP", "vanp": "VANP"}
TARGET_MAX_MM = 1.5  # IANP or its fixed variant (VANP) against Hexa at the reference size
ORDER_CHAINS = [[("ianp", "<=", "anp"), ("anp", "<", "tet4")], [("vanp", "<=", "anp"), ("anp", "<", "tet4")]]
REFERENCE_MAX_MM = {"tet4": 3.8, "anp": 2.3, "ianp": 1.5}  # docs/algorithms.md §7 case 2, vs Hexa
ORACLE_EXTRA = ["--increments", "10"]
LOADED = "top_half"
INTERFACES = [0.05, 0.10, 0.15]  # section planes z [m]
BAND = 0.0125  # m: "near an interface" = within one coarse layer of a section plane


def env_list(name: str, default: str) -> list[str]:
    return [s.strip() for s in os.environ.get(name, default).split(",") if s.strip()]


def read_mesh(d: Path) -> tuple[np.ndarray, np.ndarray]:
    import meshio

    m = meshio.read(d / "mesh.vtu")
    c = m.cells[0].data
    return np.asarray(m.points, float), np.asarray(c)


def reuse(scene: str, out: Path, formulation: str | None = None) -> dict | None:
    """A complete earlier run of the scene (summary.json newer than the case file and the mesh, and
    of `formulation` when given), or None."""
    import re

    summary = out / "summary.json"
    if not summary.exists():
        return None
    mesh = re.search(r'mesh\.path = "([^"]+)"', CASE.read_text().split(f"[scenes.{scene}]", 1)[1].split("[scenes.", 1)[0])
    mesh_file = CASE.parent / (mesh.group(1) if mesh else "meshes/hex_coarse.vtu")
    if summary.stat().st_mtime < max(CASE.stat().st_mtime, mesh_file.stat().st_mtime):
        return None
    if formulation and any(es.get("formulation") != formulation for es in json.loads(summary.read_text()).get("element_sets", [])):
        return None
    H.log(f"cylinder/{scene}: reusing the complete run in {out}")
    return {"ok": True, "summary": json.loads(summary.read_text()), "u": H.read_vtu_points(out / "result.vtu", "displacement"),
            "reused": True}


def solve_level(level: str, p2p1: bool, partial: bool = False) -> dict:
    """Run (or reuse) the level's four scenes and its oracles. partial: only reuse complete runs and
    cached oracle results, skipping what is missing (a level too costly for the main job)."""
    out = {}
    for el, scene in LEVELS[level].items():
        d = H.RUNS / "cylinder" / scene
        rd = d / ("tled" if el not in OVERRIDES else f"tled_{el}")
        run = reuse(scene, rd, FORMULATION[el]) if (partial or os.environ.get("CYLINDER_REUSE_RUNS") == "1") else None
        if run is None:
            if partial:
                H.log(f"cylinder/{scene}: no complete run, skipped (partial level)")
                continue
            H.export_mesh(CASE, scene, d)
            H.log(f"tled run cylinder/{scene}")
            run = H.run_solver(CASE, scene, rd, overrides=OVERRIDES.get(el))
            if not run["ok"] and el not in OVERRIDES:
                raise RuntimeError(f"cylinder/{scene} stopped: {run['failure']}")
            if not run["ok"]:  # the element table reports it
                H.log(f"cylinder/{scene} {el}: {ET.status(run)}: {ET.diagnosis(run)[:300]}")
                out[el] = {"scene": scene, "failed": run}
                continue
        else:
            H.export_mesh(CASE, scene, d)
        X, C = read_mesh(d)
        r = {"scene": scene, "dir": d, "run": run, "X": X, "C": C}
        if el in OVERRIDES:
            r["overrides"] = OVERRIDES[el]
        oracle = {"hexa": "q1p0", "tet4": "p2p1" if p2p1 else None}.get(el)
        if oracle:
            cached = (H.RUNS / "oracle_cache" / H.oracle_key(d) / "-".join([oracle, *(a.strip("-") for a in ORACLE_EXTRA)]) / "result.json").exists()
            if cached or not partial:
                r["oracle"] = H.run_oracle(d, oracle, ORACLE_EXTRA)
        out[el] = r
    if level in TLED_SCENES and not partial:
        scene = TLED_SCENES[level]
        d = H.RUNS / "cylinder" / scene
        H.export_mesh(CASE, scene, d)
        H.log(f"tled run cylinder/{scene}")
        run = H.run_solver(CASE, scene, d / "tled")
        if not run["ok"]:
            raise RuntimeError(f"cylinder/{scene} stopped: {run['failure']}")
        out["tled"] = {"scene": scene, "dir": d, "run": run}
    return out


def run_figures(s: dict) -> dict:
    """Cost and end-state figures of a run, DR (the default) or TLED (scene `tled`)."""
    dr = s["solver"] == "dr"
    return {"solver": s["solver"], "wall_seconds": s["wall_seconds"], "steps": s["iterations"] if dr else s["steps"],
            "dt": s.get("dt"), "dt_cr": s.get("dt_cr"),
            "ns_per_element_step": s["ns_per_element_iteration"] if dr else s["ns_per_element_step"],
            "final_ke_over_se": None if dr else s["final_kinetic_energy"] / s["final_strain_energy"],
            "final_error_estimate_m": s.get("final_error_estimate"), "date": s.get("date")}


def mm_errors(u: np.ndarray, ref: np.ndarray, X: np.ndarray | None = None) -> dict:
    d = np.linalg.norm(u - ref, axis=1) * 1e3
    out = {"max_mm": float(d.max()), "mean_mm": float(d.mean()), "rms_mm": float(np.sqrt((d**2).mean()))}
    if X is not None:
        out["max_at_m"] = [float(c) for c in X[int(np.argmax(d))]]
    return out


def figures(res: dict) -> dict:
    hexa = res["hexa"]
    tet = next(res[el] for el in TETS if el in res and "failed" not in res[el])
    surf = MI.surface_nodes(tet["C"])
    Xs = tet["X"][surf]
    interp = MI.HexInterpolant(hexa["X"], hexa["C"])
    u_hexa, outside = interp(hexa["run"]["u"], Xs)
    u_q1p0 = interp(hexa["oracle"]["u"], Xs)[0] if "oracle" in hexa else None
    p2p1 = res.get("tet4", {}).get("oracle")
    hsurf = MI.surface_nodes(hexa["C"])
    near = np.min(np.abs(Xs[:, 2][:, None] - np.array(INTERFACES)[None, :]), axis=1) <= BAND
    row = {
        "meshes": {"hex": {"nodes": len(hexa["X"]), "cells": len(hexa["C"])},
                   "tet": {"nodes": len(tet["X"]), "cells": len(tet["C"]), "surface_nodes": int(len(surf))}},
        "interpolation_outside_max": float(outside.max()),
        "surface_nodes_near_interfaces": int(near.sum()),
        "imposed_magnitude_m": H.imposed_magnitude(hexa["dir"]),
        "elements": {},
        "oracles": {},
    }
    if u_q1p0 is not None:
        row["hexa_vs_q1p0_surface"] = mm_errors(hexa["run"]["u"][hsurf], hexa["oracle"]["u"][hsurf])
        row["hexa_vs_q1p0_all"] = mm_errors(hexa["run"]["u"], hexa["oracle"]["u"])
    if p2p1 is not None:
        row["q1p0_vs_p2p1_surface"] = mm_errors(u_q1p0, p2p1["u"][surf])
        row["hexa_vs_p2p1_surface"] = mm_errors(u_hexa, p2p1["u"][surf])
    for name, o in [("q1p0", hexa.get("oracle")), ("p2p1", p2p1)]:
        if o is not None:
            row["oracles"][name] = {"reaction_N": o["reaction_forces"].get(LOADED), "solve_seconds": o.get("solve_wall_time_s"),
                                    "wall_seconds": o.get("wall_time_total_s"), "num_dofs": o.get("num_dofs"),
                                    "increments": o.get("increments"), "converged": o.get("converged")}
    for el in ["hexa", *TETS]:
        if el not in res:
            continue
        r = res[el]
        if "failed" in r:
            row.setdefault("failed", {})[el] = {"status": ET.status(r["failed"]), "diagnosis": ET.diagnosis(r["failed"])[:300]}
            continue
        s = r["run"]["summary"]
        e = {"scene": r["scene"], "reaction_N": s["reaction_forces"][LOADED], "reaction_bottom_N": s["reaction_forces"]["bottom"],
             **run_figures(s)}
        if el in TETS:
            u = r["run"]["u"][surf]
            e["vs_hexa"] = mm_errors(u, u_hexa, Xs)
            e["vs_hexa_near_interfaces"] = mm_errors(u[near], u_hexa[near])
            if u_q1p0 is not None:
                e["vs_q1p0"] = mm_errors(u, u_q1p0)
                e["vs_q1p0_near_interfaces"] = mm_errors(u[near], u_q1p0[near])
            if p2p1 is not None:
                e["vs_p2p1"] = mm_errors(u, p2p1["u"][surf])
        row["elements"][el] = e
    if "anp" in res and "ianp" in res:
        # far from the interfaces (z < 0.03 m) ANP and IANP are the same element: their difference there bounds what
        # is left of a late oscillation in either run
        far = res["anp"]["X"][:, 2] < 0.03
        row["anp_vs_ianp_far_from_interfaces_max_mm"] = float(
            np.linalg.norm(res["anp"]["run"]["u"][far] - res["ianp"]["run"]["u"][far], axis=1).max() * 1e3)
    if "tled" in res:
        t = res["tled"]
        row["tled_hexa"] = {"scene": t["scene"], **run_figures(t["run"]["summary"]),
                            "vs_dr_max_mm": float(np.linalg.norm(t["run"]["u"] - hexa["run"]["u"], axis=1).max() * 1e3)}
    return row


def plot(rows: dict, path: Path) -> None:
    plt = R.pyplot()

    levels = list(rows)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    w = 0.8 / len(levels)
    x = np.arange(len(TETS))
    nan = {"max_mm": np.nan, "mean_mm": np.nan}
    for i, lv in enumerate(levels):
        E = rows[lv]["elements"]
        for ax, key in zip(axes[:2], ["vs_hexa", "vs_q1p0"]):
            ax.bar(x + i * w, [E.get(el, {}).get(key, nan)["max_mm"] for el in TETS], w, label=f"{lv} max")
            ax.bar(x + i * w, [E.get(el, {}).get(key, nan)["mean_mm"] for el in TETS], w * 0.5, color="k", alpha=0.5)
    axes[0].plot(x + 0.4 - w / 2, [REFERENCE_MAX_MM.get(el, np.nan) for el in TETS], "r*", ms=12, label="reference (max)")
    for ax, t in zip(axes[:2], ["vs Hexa", "vs FEniCSx Q1/P0"]):
        ax.set_xticks(x + 0.4 - w / 2, [LABEL[el] for el in TETS])
        ax.set_ylabel("surface-node difference [mm] (bars: max; dark: mean)")
        ax.set_title(f"Tet elements {t}")
        ax.legend(fontsize=8)
    names = ["hexa", *TETS]
    for i, lv in enumerate(levels):
        r = rows[lv]
        fz = [r["elements"][el]["reaction_N"][2] if el in r["elements"] else np.nan for el in names]
        axes[2].plot(range(len(names)), fz, "o-", color=f"C{i}", label=f"{lv}: solver")
        if "q1p0" in r["oracles"]:
            axes[2].axhline(r["oracles"]["q1p0"]["reaction_N"][2], ls="--", color=f"C{i}", lw=1, label=f"{lv}: Q1/P0")
        if "p2p1" in r["oracles"]:
            axes[2].axhline(r["oracles"]["p2p1"]["reaction_N"][2], ls=":", color=f"C{i}", lw=1, label=f"{lv}: P2/P1")
    axes[2].set_xticks(range(len(names)), [LABEL[el] for el in names])
    axes[2].set_ylabel("reaction F_z on the displaced half face [N]")
    axes[2].set_title("Reaction force, z")
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    R.save_figure(fig, path, dpi=100)


def element_targets(r: dict, level: str) -> dict:
    """The cylinder's targets on one level: IANP and VANP ≤ 1.5 mm max against Hexa (at the reference
    size), and the ordering near the interfaces (max and mean) of ORDER_CHAINS."""
    E = r["elements"]
    out = {"max_vs_hexa": {}, "ordering_near_interfaces": {}}
    for el in ("ianp", "vanp"):
        v = E.get(el, {}).get("vs_hexa")
        why = "" if v is not None else (r.get("failed", {}).get(el, {}).get("status") or "not run")
        t = ET.verdict(v and v["max_mm"], TARGET_MAX_MM, "mm", "{:.2f}", why=why)
        if level != "reference":
            t["text"] += " (the target is for the reference size)"
        out["max_vs_hexa"][el] = t
    for stat in ("max_mm", "mean_mm"):
        vals = {FORMULATION[el]: E[el]["vs_hexa_near_interfaces"][stat] for el in TETS if el in E}
        out["ordering_near_interfaces"][stat] = [
            ET.ordering(vals, [(FORMULATION[a], op, FORMULATION[b]) for a, op, b in chain]) for chain in ORDER_CHAINS]
    return out


def element_markdown(rows: dict, bench: dict | None) -> list[str]:
    L = ["## Elements side by side\n",
         "Tet4, ANP, IANP and VANP (`tet4_vanp`, the variational averaged-volume tet: each level's Tet4 scene with "
         "`element_sets.<i>.formulation` overridden) on the same tet mesh, DR with the case's settings, against Hexa on the "
         f"hex mesh of the level (surface nodes; near the interfaces: within {BAND * 1e3:.1f} mm of a section plane). Targets: "
         f"IANP or VANP ≤ {TARGET_MAX_MM} mm max against Hexa at the reference size; IANP ≤ ANP < Tet4 near the interfaces.\n",
         "| level | element | vs Hexa max [mm] | mean [mm] | near the interfaces max [mm] | mean [mm] | target ≤ 1.5 mm max | "
         "DR iterations | wall [s] | ns/element-iteration |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for lv, r in rows.items():
        T = element_targets(r, lv)
        r["element_targets"] = T
        for el in TETS:
            e = r["elements"].get(el)
            tgt = T["max_vs_hexa"][el]["text"] if el in T["max_vs_hexa"] else "—"
            if e is None:
                f = r.get("failed", {}).get(el)
                L.append(f"| {lv} | {LABEL[el]} | {f['status'] + ': ' + f['diagnosis'][:160] if f else 'not run'} | | | | {tgt} | | | |")
                continue
            a, b = e["vs_hexa"], e["vs_hexa_near_interfaces"]
            L.append(f"| {lv} | {LABEL[el]} | {a['max_mm']:.2f} | {a['mean_mm']:.3f} | {b['max_mm']:.2f} | {b['mean_mm']:.3f} | {tgt} | "
                     f"{e['steps']} | {e['wall_seconds']:.1f} | {e['ns_per_element_step']:.0f} |")
    L.append("")
    for lv, r in rows.items():
        o = r["element_targets"]["ordering_near_interfaces"]
        L.append(f"- {lv}, near the interfaces: max — " + "; ".join(x["text"] for x in o["max_mm"])
                 + "; mean — " + "; ".join(x["text"] for x in o["mean_mm"]) + ".")
    L.append("\nRun wall times: the report's own DR runs, one after the other on a shared machine; the like-for-like cost "
             "is the benchmark below (Tet4 as the base).\n")
    if bench is not None:
        L.extend(ET.bench_markdown(bench))
    return L


def markdown(rows: dict, meta: dict, bench: dict | None = None) -> str:
    L = ["# Bi-material cylinder: Tet4, ANP, IANP against Hexa and the FEniCSx u–p oracles\n",
         R.generated_by("report_cylinder.py", meta) + f", shared). tled {meta['tled_version']}; oracle {meta['oracle_versions']}. "
         f"Levels: {', '.join(meta['levels'])} (env CYLINDER_LEVELS; the main job's default is coarse, medium, reference)"
         + (f"; taken from runs made beforehand: {', '.join(meta['partial_levels'])}" if meta.get("partial_levels") else "") + ".\n",
         "Case `cases/cylinder/case.toml`: diameter 0.1 m, height 0.2 m, four 0.05 m sections alternating from the bottom "
         "material 1 (E = 3000 Pa, ν = 0.49) and material 2 (E = 30000 Pa, ν = 0.48), neo-Hookean, ρ = 1000 kg/m³. Lower "
         "face fixed; the half x ≥ 0 of the upper face displaced (0, 0.01, −0.02) m (2 cm down, 1 cm sideways along the cut "
         "x = 0; the other half free) with the 3-4-5 curve over 0.5 s, held to 1.5 s with mass-proportional damping "
         "α = 50 /s (final KE/SE in the run-time table; why 50, see the case file: ANP/IANP are unstable across the interfaces with 20 /s). Meshes from `scripts/make_cylinder_meshes.py`: hex O-grid "
         "(butterfly) cross-section extruded; tets by gmsh (Delaunay), conforming at the section planes and the cut x = 0.\n",
         "Errors: |u_tet(X_i) − u_ref(X_i)| at the tet mesh's surface nodes, in mm. u_ref = Hexa's (or Q1/P0's) trilinear "
         "interpolant on the hex mesh of the same level at X_i, located by Newton inversion of the trilinear map in the "
         "nearest hex cells (`scripts/meshinterp.py`); tet nodes on the curved surface lie up to the chord's sagitta outside "
         "the faceted hex surface, where the nearest cell's interpolant is extended (max overshoot in natural coordinates "
         "below). P2/P1 is on the tet mesh itself (vertex values, no interpolation). Levels: "
         + ", ".join(f"{lv} (hex {r['meshes']['hex']['nodes']} nodes / {r['meshes']['hex']['cells']} cells, tet "
                     f"{r['meshes']['tet']['nodes']} / {r['meshes']['tet']['cells']})" for lv, r in rows.items()) + ".\n"]
    L.append("## Surface-node difference [mm]\n")
    L += R.table_head("| level | element | vs Hexa max | mean | reference (vs Hexa, max) | vs Q1/P0 max | mean | vs P2/P1 max | mean |")

    def mm(e, key):
        v = e.get(key) if e else None
        return "— | —" if v is None else f"{v['max_mm']:.2f} | {v['mean_mm']:.3f}"

    for lv, r in rows.items():
        for el in TETS:
            e = r["elements"].get(el)
            if e is None:
                L.append(f"| {lv} | {LABEL[el]} | not run | | {REFERENCE_MAX_MM.get(el, '—')} | | | | |")
                continue
            L.append(f"| {lv} | {LABEL[el]} | {mm(e, 'vs_hexa')} | {REFERENCE_MAX_MM.get(el, '—')} | {mm(e, 'vs_q1p0')} | {mm(e, 'vs_p2p1')} |")
        L.append(f"| {lv} | Hexa | — | — | — | {mm(r, 'hexa_vs_q1p0_surface')} | {mm(r, 'hexa_vs_p2p1_surface')} |")
        if "q1p0_vs_p2p1_surface" in r:
            L.append(f"| {lv} | Q1/P0 oracle | — | — | — | — | — | {mm(r, 'q1p0_vs_p2p1_surface')} |")
    L.append("\n### Near the material interfaces\n")
    L.append(f"Surface nodes within {BAND * 1e3:.1f} mm of a section plane z = 0.05, 0.10, 0.15 m (where ANP and IANP differ: "
             "away from the interfaces both average over one material and coincide).\n")
    L += R.table_head("| level | element | nodes | vs Hexa max | mean | vs Q1/P0 max | mean |")
    for lv, r in rows.items():
        for el in TETS:
            e = r["elements"].get(el)
            if e is not None:
                L.append(f"| {lv} | {LABEL[el]} | {r['surface_nodes_near_interfaces']} | {mm(e, 'vs_hexa_near_interfaces')} | "
                         f"{mm(e, 'vs_q1p0_near_interfaces')} |")
    L.append("\nWhere the max against Hexa is (X, Y, Z of the surface node, mm): " + "; ".join(
        f"{lv} " + ", ".join(f"{LABEL[el]} ({', '.join(f'{c * 1e3:.0f}' for c in r['elements'][el]['vs_hexa']['max_at_m'])})"
                             for el in TETS if el in r["elements"]) for lv, r in rows.items()) + ". "
             "The overall max lies near the clamped base in the bottom soft section, away from every interface, where "
             "ANP and IANP are the same element (one material) and tie. Near the interfaces (table above), IANP against "
             "ANP: " + "; ".join(
                 f"{lv} mean {'lower' if r['elements']['ianp']['vs_hexa_near_interfaces']['mean_mm'] < r['elements']['anp']['vs_hexa_near_interfaces']['mean_mm'] else 'not lower'}, "
                 f"max {'lower' if r['elements']['ianp']['vs_hexa_near_interfaces']['max_mm'] < r['elements']['anp']['vs_hexa_near_interfaces']['max_mm'] else 'not lower'}"
                 for lv, r in rows.items() if "ianp" in r["elements"] and "anp" in r["elements"]) + ".\n")
    L.append("\nHexa vs Q1/P0 is at the hex surface nodes (same mesh). Interpolation overshoot (max over the tet surface "
             "nodes of max|ξ| − 1): " + ", ".join(f"{lv} {r['interpolation_outside_max']:.2f}" for lv, r in rows.items()) + ".\n")
    L.extend(element_markdown(rows, bench))
    L.append("## Reaction force on the displaced half face [N] (Fx, Fy, Fz)\n")
    L += R.table_head("| level | " + " | ".join(LABEL[el] for el in ["hexa", *TETS]) + " | Q1/P0 (hex mesh) | P2/P1 (tet mesh) |")
    for lv, r in rows.items():
        E, O = r["elements"], r["oracles"]
        L.append(f"| {lv} | " + " | ".join(R.vec(E[el]["reaction_N"]) if el in E else "not run" for el in ["hexa", *TETS]) + " | "
                 f"{R.vec(O.get('q1p0', {}).get('reaction_N'))} | {R.vec(O.get('p2p1', {}).get('reaction_N'))} |")
    rel = []
    for lv, r in rows.items():
        E = r["elements"]
        fh = np.array(E["hexa"]["reaction_N"])
        rel.append(f"{lv}: " + ", ".join(f"{LABEL[el]} {np.linalg.norm(np.array(E[el]['reaction_N']) - fh) / np.linalg.norm(fh) * 100:.1f} %"
                                         for el in TETS if el in E))
    L.append("\nRelative to Hexa, |F − F_Hexa| / |F_Hexa|: " + "; ".join(rel) + ". The reference found IANP's reactions closest to Hexa.\n")
    L.append("## Run time\n")
    L += R.table_head("| level | element | solver | steps / iterations | Δt [s] | wall [s] | ns/element-step | final KE/SE (TLED) or error estimate [m] (DR) |")
    for lv, r in rows.items():
        runs = [(LABEL[el], r["elements"].get(el)) for el in ["hexa", *TETS]]
        if "tled_hexa" in r:
            runs.append(("Hexa", r["tled_hexa"]))
        for name, e in runs:
            if e is None:
                L.append(f"| {lv} | {name} | not run | | | | | |")
                continue
            dt = "—" if e["dt"] is None else f"{e['dt']:.3e}"
            end = e["final_error_estimate_m"] if e["final_ke_over_se"] is None else e["final_ke_over_se"]
            L.append(f"| {lv} | {name} | {e['solver'].upper()} | {e['steps']} | {dt} | {e['wall_seconds']:.1f} | {e['ns_per_element_step']:.0f} | {end:.1e} |")
        for name, o in r["oracles"].items():
            L.append(f"| {lv} | oracle {name} ({o['num_dofs']} dofs, {o['increments']} increments) | | | | {o['solve_seconds']:.1f} (solve), "
                     f"{o['wall_seconds']:.1f} (total) | | |")
    for lv, r in rows.items():
        if "tled_hexa" in r:
            L.append(f"\n{lv}: Hexa by damped TLED (scene `{r['tled_hexa']['scene']}`) against the DR default on the same mesh: "
                     f"max nodal difference {r['tled_hexa']['vs_dr_max_mm']:.2e} mm.")
    L.append("\nDR (the case's default) iterates to the static state (error estimate below 1e-7 m); TLED's wall time is the "
             "dynamic run to rest (0.5 s loading + 1 s hold); the oracle's is static Newton "
             "(MUMPS LU, serial). Same main-job run, same machine (2 cores shared with other jobs: times are indicative).\n")
    L.append("## Notes\n")
    L.append("- Damping: with α = 20 /s, ANP and IANP were not stable across the material interfaces: once the transient "
             "had decayed (KE ≈ 1e-10 J at t ≈ 1 s) the kinetic energy grew again, about e^28 per second on the medium mesh "
             "(KE/SE = 2.4e-3 at 1.5 s), and IANP at the reference size stopped with a NaN at t = 1.03 s. Halving Δt left the "
             "growth unchanged (not a time-step instability); Hexa and Tet4 decayed. Both averaged tets are not variational "
             "across materials (their stiffness is not symmetric there; solver/src/element/tet4.rs), which allows a growing "
             "oscillation. α = 50 /s damps it on the coarse and medium meshes; the static end state does not depend on α.")
    unrest = [f"{lv} {LABEL[el]} ({e['final_ke_over_se']:.1e})" for lv, r in rows.items() for el, e in r["elements"].items()
              if e["final_ke_over_se"] is not None and e["final_ke_over_se"] > 1e-7]
    if unrest:
        L.append("- Not fully at rest at the end (final KE/SE > 1e-7): " + ", ".join(unrest) + ". Where that is ANP/IANP, the "
                 "growth described above has resumed late in the hold (the kinetic energy passes a minimum and rises again) "
                 "even at α = 50 /s. Its size in the displacements: far from the interfaces (z < 0.03 m) ANP and IANP are the same "
                 "element, and there they differ by at most " + ", ".join(
                     f"{lv} {r['anp_vs_ianp_far_from_interfaces_max_mm']:.3f} mm" for lv, r in rows.items()
                     if "anp_vs_ianp_far_from_interfaces_max_mm" in r) + " (all nodes).")
    L.append("- Oracles: Q1/P0 on each hex mesh; P2/P1 only on the levels in CYLINDER_P2P1_LEVELS (the coarse tet mesh: "
             "24488 dofs, about 100 s here; the medium one would be about 66000 dofs). The reference level costs about 15 min "
             "of TLED (four runs) and 4 min of Q1/P0 (51483 dofs) on this machine; the main job runs it by default, "
             "as it is the benchmark's own mesh size; a level listed as partial uses only the runs and oracle results made and cached beforehand.")
    L.append("- Reactions: the displaced half face borders the free half along the cut x = 0, a line where the prescribed "
             "displacement jumps, so the stress is singular there and the reaction converges slowly with the mesh and "
             "depends on the element (e.g. P2/P1 on the coarse tet mesh against Q1/P0 on the coarse hex mesh above). "
             "Compare elements on the same level; the displacement errors are the primary figures.")
    for lv, r in rows.items():
        missing = [LABEL[el] for el in ["hexa", *TETS] if el not in r["elements"]]
        if missing or lv in meta.get("partial_levels", []):
            L.append(f"- Level {lv}: runs made before this report (CYLINDER_PARTIAL_LEVELS); not run: {', '.join(missing) or 'none'}"
                     + ("" if r["oracles"] else "; no oracle at this level") + ".")
    L.append("")
    L.append("\n![cylinder](cylinder.png)\n")
    return "\n".join(L) + "\n"


def main() -> dict:
    t0 = time.time()
    levels = env_list("CYLINDER_LEVELS", "coarse,medium,reference")
    p2p1_levels = env_list("CYLINDER_P2P1_LEVELS", "coarse")
    partial_levels = env_list("CYLINDER_PARTIAL_LEVELS", "")
    rows, any_oracle, tled_version = {}, None, None
    for lv in levels:
        res = solve_level(lv, lv in p2p1_levels, partial=lv in partial_levels)
        if "hexa" not in res or not any(el in res for el in TETS):
            H.log(f"cylinder level {lv}: Hexa or every tet run missing, level left out")
            continue
        rows[lv] = figures(res)
        any_oracle = any_oracle or res["hexa"].get("oracle")
        tled_version = tled_version or res["hexa"]["run"]["summary"].get("tled_version")
    meta = R.meta(t0, tled_version=tled_version, oracle_versions=any_oracle.get("versions", {}) if any_oracle else {},
                  reference_max_mm_vs_hexa=REFERENCE_MAX_MM, levels=levels, p2p1_levels=p2p1_levels, partial_levels=partial_levels)
    bench = ET.kernel_bench(ET.TETS)
    text = markdown(rows, meta, bench)  # adds each level's element_targets
    out = {"case": "cylinder", "meta": meta, "levels": rows, "element_bench": bench}
    R.write_report("cylinder", out, text)
    plot(rows, R.REPORTS / "cylinder.png")
    H.log("wrote reports/cylinder.md, cylinder.json, cylinder.png")
    return out


if __name__ == "__main__":
    main()
