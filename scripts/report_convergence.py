"""Mesh-convergence studies of every case: error against h, the observed order, and Richardson-
extrapolated quantities of interest with their estimated discretisation error (GCI).

Writes reports/convergence.md, reports/convergence.json and reports/convergence.png. The runs are
those of scripts/conv_studies.py (levels, references, env vars: see its docstring), dispatched
through the Dask study runner (scripts/study.py) and cached; report_error_vs_time.py reads the same
runs.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from scripts import conv_studies as CS
from scripts import harness as H
from scripts import orders as O
from scripts import report_common as R

LABEL = {"hex8_ui": "DR hex8_ui (κ_HG 0.075)", "hex8_full": "DR Hexa (hex8_full)", "oracle_q1p0": "FEniCSx Q1/P0",
         "oracle_q2q1": "FEniCSx Q2/Q1", "oracle_p2p1": "FEniCSx P2/P1", "hexa": "DR Hexa (hex8_full)", "tet4": "DR Tet4",
         "anp": "DR ANP", "ianp": "DR IANP", "hex8_ui_k0.075": "DR hex8_ui κ_HG 0.075", "hex8_ui_k0.005": "DR hex8_ui κ_HG 0.005",
         "hex8_ps": "DR hex8_ps (physical stabilisation, no κ_HG)",
         "hex8_full_newton": "Newton Hexa (hex8_full)", "hexa_newton": "Newton Hexa (hex8_full)"}


def ref_nodal_spacing(study: dict) -> float:
    """Node spacing of the reference: h for a linear element, h/2 for Q2/Q1."""
    r = study["reference"]
    return r["h_m"] / (2 if r["element"] == "q2q1" else 1)


def fits(study: dict) -> dict:
    out = {}
    hr = ref_nodal_spacing(study)
    for f, rows in CS.sequences(study).items():
        e = {"formulation": f, "levels": [r["level"] for r in rows]}
        usable = [r for r in rows if r["h_m"] > hr * 1.0001 and r["vs_reference"]["rms_m"] > 0]
        e["fit_levels"] = [r["level"] for r in usable]
        for key in ("rms_m", "max_m"):
            if len(usable) >= 2:
                h = [r["h_m"] for r in usable]
                v = [r["vs_reference"][key] for r in usable]
                e[f"vs_reference_{key}"] = {**O.fit_order(h, v), "pairwise": O.pairwise_orders(h, v)}
            same = [r for r in rows if r.get("vs_same_mesh_oracle") and r["vs_same_mesh_oracle"][key] > 0]
            if len(same) >= 2:
                h = [r["h_m"] for r in same]
                v = [r["vs_same_mesh_oracle"][key] for r in same]
                e[f"vs_same_mesh_{key}"] = {**O.fit_order(h, v), "pairwise": O.pairwise_orders(h, v),
                                            "levels": [r["level"] for r in same], "oracle": same[0]["same_mesh_oracle"]}
        qoi = {}
        if len(rows) >= 3:
            h = [r["h_m"] for r in rows]
            if all(r["reaction_N"] for r in rows):
                qoi["reaction_magnitude_N"] = O.richardson(h, [float(np.linalg.norm(r["reaction_N"])) for r in rows])
            qoi["point_value_m"] = O.richardson(h, [r["point_value_m"] for r in rows])
        e["richardson"] = qoi
        out[f] = e
    return out


def plot(data: dict, F: dict, path: Path) -> None:
    plt = R.pyplot()

    cases = list(data)
    fig, axes = plt.subplots(2, len(cases), figsize=(5.6 * len(cases), 9.5), squeeze=False)
    for j, c in enumerate(cases):
        st = data[c]
        ax, axq = axes[0, j], axes[1, j]
        seq = CS.sequences(st)
        for i, (f, rows) in enumerate(seq.items()):
            h = np.array([r["h_m"] for r in rows])
            e = np.array([r["vs_reference"]["rms_m"] for r in rows])
            ok = e > 0
            style = "s--" if f.startswith("oracle") else "o-"
            fo = F[c][f].get("vs_reference_rms_m")
            lab = LABEL.get(f, f) + (f" (p = {fo['order']:.2f})" if fo else "")
            ax.loglog(h[ok], e[ok], style, color=f"C{i}", label=lab, ms=5)
            q = F[c][f]["richardson"].get("point_value_m")
            axq.plot(h, [r["point_value_m"] * 1e3 for r in rows], style, color=f"C{i}", label=LABEL.get(f, f), ms=5)
            if q and q.get("order") is not None:
                axq.errorbar([0], [q["extrapolated"] * 1e3], yerr=[(q["gci_abs"] or 0) * 1e3], fmt="*", color=f"C{i}", ms=10, capsize=3)
        ref = st["reference"]
        axq.axhline(ref["point_value_m"] * 1e3, color="k", lw=0.8, ls=":", label="reference oracle")
        hh = np.array(ax.get_xlim())
        y0 = ax.get_ylim()[0]
        for p in (1, 2):
            ax.loglog(hh, y0 * 3 * (hh / hh[0]) ** p, color="0.7", lw=0.8, ls="-.")
            ax.text(hh[1], y0 * 3 * (hh[1] / hh[0]) ** p, f" h^{p}", color="0.5", fontsize=7)
        ax.set_title(f"{c}: RMS nodal error vs the reference\n({st['reference_note']})", fontsize=9)
        ax.set_xlabel("h = mean cell edge [m]")
        ax.set_ylabel("RMS |u − u_ref| [m]")
        ax.legend(fontsize=7)
        axq.set_title(f"{c}: {st['point_short']} [mm]\n(stars at h = 0: Richardson value ± GCI)", fontsize=9)
        axq.set_xlabel("h [m]")
        axq.set_ylabel("[mm]")
        axq.set_xlim(left=-0.002)
        axq.legend(fontsize=7)
    fig.tight_layout()
    R.save_figure(fig, path, dpi=95)


def markdown(data: dict, F: dict, meta: dict) -> str:
    L = ["# Mesh convergence: error against h, observed orders, Richardson extrapolation\n",
         R.generated_by("report_convergence.py", meta) + ", shared). Runs: `scripts/conv_studies.py` through the Dask study runner "
         "(`scripts/study.py`, a LocalCluster of one worker), cached; the same runs feed `reports/error_vs_time.md`. "
         f"Levels run: {meta['levels']} (env vars in `scripts/conv_studies.py`).\n",
         "**What h is**: the mean length of the unique cell edges of the level's undeformed mesh (hexahedra and tetrahedra "
         "alike). **Errors**: nodal, |u(X_i) − u_ref(X_i)| over all nodes of the level, RMS and max, in m; u_ref is "
         "(a) the *reference*, the finest oracle solve of the case, its vertex values' trilinear interpolant on its hex "
         "mesh (`scripts/meshinterp.py`) evaluated at X_i, or (b) the oracle on the *same mesh* (same nodes; for tet "
         "levels P2/P1 where run). **Observed order** p: least-squares slope of log e against log h over the levels "
         "coarser than the reference's node spacing (the *fit levels*), and between consecutive levels (*pairwise*). "
         "**Richardson**: from the three finest levels of each sequence (Celik et al. 2008, unequal refinement ratios), "
         "the observed order of the quantity itself, the extrapolated value f_ext and the fine-level GCI = "
         "1.25 |f1 − f2| / (r21^p − 1), the estimated discretisation error of the finest level's value (in the unit of f); "
         "*osc.* marks oscillatory convergence, where the estimate is not reliable.\n",
         "DR runs (ellipsoid, skull contact) enter with ε = 1e-7 m, so that the iteration error (≤ 1e-7 m) is far below the "
         "discretisation error. TLED runs end at rest (damped; final KE/SE in the JSON).\n"]
    for c, st in data.items():
        ref = st["reference"]
        L.append(f"## {c}\n")
        L.append(f"Reference: {st['reference_note']} ({ref['nodes']} nodes, h = {ref['h_m']:.4g} m; solve {R.fmt(ref['solve_seconds'], '{:.0f}')} s). "
                 f"h: {st['h_note']}. Quantities of interest: ‖F‖, the magnitude of the reaction resultant on `{st['loaded_set']}` "
                 f"(reference {np.linalg.norm(ref['reaction_N']):.5g} N), and {st['point_name']} (reference {ref['point_value_m'] * 1e3:.5g} mm).\n")
        L += R.table_head("| formulation | level | nodes | h [m] | RMS vs ref [m] | max vs ref [m] | RMS vs same-mesh oracle [m] | max [m] | ‖F‖ [N] | point value [mm] |")
        for f, rows in CS.sequences(st).items():
            for r in rows:
                s = r.get("vs_same_mesh_oracle") or {}
                L.append(f"| {LABEL.get(f, f)} | {r['level']} | {r['nodes']} | {r['h_m']:.4g} | {r['vs_reference']['rms_m']:.3e} | "
                         f"{r['vs_reference']['max_m']:.3e} | {R.fmt(s.get('rms_m'), '{:.3e}')} | {R.fmt(s.get('max_m'), '{:.3e}')} | "
                         f"{np.linalg.norm(r['reaction_N']):.5g} | {r['point_value_m'] * 1e3:.5g} |")
        L.append("\n**Observed orders** (slope of log error against log h):\n")
        L += R.table_head("| formulation | fit levels | p (RMS vs ref) | pairwise | p (max vs ref) | p (RMS vs same-mesh oracle) | pairwise |")
        for f, e in F[c].items():
            a, b, s = e.get("vs_reference_rms_m"), e.get("vs_reference_max_m"), e.get("vs_same_mesh_rms_m")
            L.append(f"| {LABEL.get(f, f)} | {', '.join(e['fit_levels'])} | {R.fmt(a and a['order'], '{:.2f}')} | "
                     f"{', '.join(f'{p:.2f}' for p in a['pairwise']) if a else '—'} | {R.fmt(b and b['order'], '{:.2f}')} | "
                     f"{R.fmt(s and s['order'], '{:.2f}')} | {', '.join(f'{p:.2f}' for p in s['pairwise']) if s else '—'} |")
        L.append("\n**Richardson extrapolation** (three finest levels of each sequence):\n")
        L += R.table_head("| formulation | quantity | finest value | p observed | extrapolated | GCI (est. error of finest) | reference oracle | note |")
        for f, e in F[c].items():
            for q, unit, scale, refv in [("reaction_magnitude_N", "N", 1.0, float(np.linalg.norm(ref["reaction_N"]))),
                                         ("point_value_m", "mm", 1e3, ref["point_value_m"])]:
                r = e["richardson"].get(q)
                if not r:
                    continue
                name = "‖F‖ [N]" if q.startswith("reaction") else "point value [mm]"
                p = r.get("order") or 0
                note = ("osc." if r.get("oscillatory") else "") + (
                    " p < 0.5: not in the asymptotic range" if p < 0.5 else
                    (" p > 4, far above the elements' order: the levels' differences are not asymptotic, the estimate is unreliable"
                     if p > 4 else ("" if r.get("order_iteration_converged", True) else " p iteration not converged")))
                L.append(f"| {LABEL.get(f, f)} | {name} | {r['f'][0] * scale:.5g} | {R.fmt(r.get('order'), '{:.2f}')} | "
                         f"{r['extrapolated'] * scale:.5g} | {R.fmt(r.get('gci_abs') and r['gci_abs'] * scale, '{:.2g}')} "
                         f"({R.fmt(r.get('gci_rel') and r['gci_rel'] * 100, '{:.2g}')} %) | {refv * scale:.5g} | {note} |")
        L.append("")
    L.append("![convergence](convergence.png)\n")
    L.append("Top: RMS nodal error against the reference vs h (log–log; grey: slopes 1 and 2). Bottom: the point quantity "
             "vs h with the Richardson value at h = 0 (± GCI); dotted: the reference oracle's value.\n")
    L.append(meta["notes"])
    return "\n".join(L) + "\n"


def reference_error(st: dict, F: dict) -> dict | None:
    """The reference's own discretisation error, estimated from the same oracle one level coarser:
    its RMS difference from the reference scaled by (h_ref / h)^p, p the oracle's observed order
    (2 when it has none)."""
    f = "oracle_" + st["reference"]["element"]
    rows = [r for r in st["rows"] if r["formulation"] == f and not r["reference"]]
    if not rows:
        return None
    r = min(rows, key=lambda r: r["h_m"])
    fo = F.get(f, {}).get("vs_reference_rms_m")
    p = fo["order"] if fo and fo["order"] > 0.5 else 2.0
    return {"from_level": r["level"], "order": p, "coarser_rms_m": r["vs_reference"]["rms_m"],
            "estimate_rms_m": r["vs_reference"]["rms_m"] * (st["reference"]["h_m"] / r["h_m"]) ** p}


def notes(data: dict, F: dict) -> str:
    out = ["## Notes\n"]
    for c, st in data.items():
        e = reference_error(st, F[c])
        if e:
            out.append(f"- {c}: the reference's own error, estimated from the same oracle at level {e['from_level']} "
                       f"(RMS {e['coarser_rms_m']:.2e} m from the reference) scaled by (h_ref/h)^{e['order']:.2f}: about "
                       f"{e['estimate_rms_m']:.1e} m RMS. Errors against the reference below a few times this are not resolved "
                       "(pairwise orders of the finest levels fall off there).")
        hr = ref_nodal_spacing(st)
        fine = [r for r in st["rows"] if not r["reference"] and r["h_m"] <= hr * 1.0001]
        if fine:
            out.append(f"- {c}: levels at or below the reference's node spacing ({hr:.3g} m) are shown but not fitted: "
                       + ", ".join(sorted({f"{r['formulation']} {r['level']}" for r in fine})) + ".")
    for c, st in data.items():
        seq = CS.sequences(st)
        f0 = next(iter(seq))
        out.append(f"- {c}: nodes in the loaded set `{st['loaded_set']}` per level: "
                   + ", ".join(f"{r['level']} {r['loaded_nodes']}" for r in seq[f0])
                   + ("; on the tet meshes: " + ", ".join(f"{r['level']} {r['loaded_nodes']}" for r in seq["tet4"]) if "tet4" in seq else "")
                   + (f"; the {'caps are the surface nodes beyond |z|' if c == 'ellipsoid' else 'patch is the surface nodes above z'} "
                      "= 0.045 m, so on the coarse meshes the displaced area is set by "
                      "a few nodes and changes with the mesh, not only its resolution: the coarse levels are not a clean "
                      "refinement sequence, and errors and reactions there are not monotone in h." if c in ("ellipsoid", "skull_contact") else "."))
    out.append("- The same-mesh comparison isolates the solver's own formulation error from the discretisation error the oracle "
               "shares with it: a consistent formulation converges to the oracle on the same mesh as h → 0; for Hexa against "
               "Q1/P0 (the same element, mean dilatation) the difference is the end state of a DR run (to its tolerance) "
               "against a static Newton solve.")
    for c, st in data.items():
        retried = [r for r in st["rows"] if r.get("retry_overrides")]
        if retried:
            out.append(f"- {c}: stopped with the case's load ramp and run again as the diagnosis advised (scripts/study.py; "
                       "their CPU time includes the stopped attempt): "
                       + ", ".join(f"{r['formulation']} {r['level']} ({', '.join(f'{k} = {v}' for k, v in r['retry_overrides'].items())})"
                                   for r in retried) + ".")
        for f in st.get("failed", []):
            out.append(f"- {c}: {f['formulation']} at level {f['level']} has no result: {f['diagnosis']}")
    out.append("- Times and the costs of each run: `reports/error_vs_time.md`.")
    return "\n".join(out) + "\n"


def main() -> dict:
    t0 = time.time()
    data = CS.collect()
    F = {c: fits(st) for c, st in data.items()}
    levels = "; ".join(f"{c}: " + ", ".join(dict.fromkeys(r["level"] for r in st["rows"])) for c, st in data.items())
    meta = R.meta(t0, levels=levels)
    meta["notes"] = notes(data, F)
    out = {"meta": meta, "studies": data, "fits": F}
    R.write_report("convergence", out, markdown(data, F, meta))
    plot(data, F, R.REPORTS / "convergence.png")
    H.log("wrote reports/convergence.md, convergence.json, convergence.png")
    return out


if __name__ == "__main__":
    main()
