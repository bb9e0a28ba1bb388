"""Column case report: the solver (adaptive DR, the case's default; hourglass control on and off;
and scene `tled`, damped TLED to rest, the dynamic comparison and its cost) against the FEniCSx
u-p oracles (Q1/P0 on the same mesh, Q2/Q1 as the higher-order reference), both loadings.

Writes reports/column.md, reports/column.json and reports/column.png.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from scripts import element_table as ET
from scripts import harness as H
from scripts import report_common as R

CASE = H.ROOT / "cases" / "column" / "case.toml"
SCENES = ["tension", "tension_nohg", "compression", "compression_nohg", "tled"]
REFERENCE_MAX_REL = 0.014  # the reference's figure (docs/algorithms.md §7, case 1), hourglass control on
# the elements side by side (scripts/element_table.py): each loading's scene once per formulation;
# compression_sym is compression held mirror-symmetric (solver.mirror_symmetry = "y"), against the
# oracles of scene compression (the same problem: Newton from the symmetric start stays symmetric)
ELEMENT_LOADINGS = ["tension", "compression", "compression_sym"]
ORACLE_SCENE = {"compression_sym": "compression"}
# where DR does not reach the static state, the element runs by damped TLED to rest (scene tled, tension;
# compression with the top displacement of the case's scene compression); none for compression_sym
# (TLED does not hold a symmetry)
TLED_FALLBACK = {"tension": {}, "compression": {"boundary.pull_top.value": [0.5, 0.0, -0.3]}, "compression_sym": None}
SYMMETRIC_TOL_M = 1e-6  # out-of-plane part below this: the symmetric branch (the buckled ones have ~0.1 m)


def solve_all() -> dict:
    out = {}
    for scene in SCENES:
        d = H.RUNS / "column" / scene
        H.export_mesh(CASE, scene, d)
        H.log(f"tled run column/{scene}")
        run = H.run_solver(CASE, scene, d / "tled")
        oracles = {}
        for el in ("q1p0", "q2q1"):
            extra = ["--stability"] if (scene.startswith("compression") and el == "q1p0") else None
            oracles[el] = H.run_oracle(d, el, extra)
        out[scene] = {"dir": d, "run": run, "oracles": oracles, "scale": H.imposed_magnitude(d)}
    return out


def element_jobs() -> list[tuple[str, str, dict]]:
    """(loading scene, formulation, overrides) of the element table; hex8_ui is the scene itself
    (the reference's κ_HG), already run by solve_all."""
    return [(scene, f, ET.formulation_overrides(f)) for scene in ELEMENT_LOADINGS for f in ET.HEX
            if f != "hex8_ui" or scene not in res_scenes()]


def res_scenes() -> list[str]:
    """The element loadings whose hex8_ui run is solve_all's own."""
    return [s for s in ELEMENT_LOADINGS if s in SCENES]


def solve_elements(res: dict) -> dict:
    out = {scene: ({"hex8_ui": res[scene]["run"]} if scene in res else {}) for scene in ELEMENT_LOADINGS}
    for scene, f, overrides in element_jobs():
        out[scene][f] = r = ET.run(CASE, scene, H.RUNS / "column" / scene / f"tled_{f}", overrides)
        if ET.status(r) != "converged" and TLED_FALLBACK[scene] is not None:
            out[scene][f + "@tled"] = ET.run(CASE, "tled", H.RUNS / "column" / scene / f"tled_{f}_damped",
                                             overrides | TLED_FALLBACK[scene])
    return out


def element_verdict(scene: str, e: dict) -> dict:
    """The column target (≤ 1.4 % max relative against Q1/P0, compression on the symmetric branch)."""
    if e["status"] != "converged":
        return ET.verdict(None, REFERENCE_MAX_REL * 100, "%", "{:.2f}", why=f"the run {e['status']}")
    if scene.startswith("compression") and e["out_of_plane_m"] > SYMMETRIC_TOL_M:
        return ET.verdict(None, REFERENCE_MAX_REL * 100, "%", "{:.2f}",
                          why=f"ended on a buckled branch (out-of-plane {e['out_of_plane_m']:.1e} m)")
    share = e.get("hourglass_energy_share") or 0.0
    why = (f"the hourglass control holds {share:.0%} of the strain energy (κ_HG (λ + 2μ) ≈ 52 μ κ_HG at ν = 0.49)"
           if share > 0.05 else "")
    return ET.verdict(e["vs_q1p0"]["max_rel"] * 100, REFERENCE_MAX_REL * 100, "%", "{:.2f}", why=why)


def element_figures(res: dict, runs: dict) -> dict:
    table = {}
    for scene, by_el in runs.items():
        base = res[ORACLE_SCENE.get(scene, scene)]
        orc, scale = base["oracles"]["q1p0"], base["scale"]
        for key, run in by_el.items():
            f = key.split("@")[0]
            e = {"loading": scene, "formulation": f, "status": ET.status(run), **ET.cost(run),
                 "first_attempt": run.get("first_attempt")}
            if "u" in run:
                e["vs_q1p0"] = H.nodal_errors(run["u"], orc["u"], scale)
                e["out_of_plane_m"] = mirror_asymmetry(base["dir"], run["u"])
                e["hourglass_energy_share"] = run["summary"].get("hourglass_energy_share")
            else:
                e["diagnosis"] = ET.diagnosis(run)[:300]
            e["target"] = element_verdict(scene, e)
            table[f"{scene}/{key}"] = e
    return table


def element_markdown(table: dict, bench: dict | None) -> list[str]:
    L = ["## Elements side by side\n",
         "Each loading on the reference mesh with every hex formulation (overrides `element_sets.0.formulation`; the case's "
         "DR settings; where DR does not reach the static state, a second row by damped TLED to rest, scene `tled`), against Q1/P0 on the same mesh. Target: ≤ 1.4 % max relative on both signs, compression on the "
         f"symmetric branch (out-of-plane part < {SYMMETRIC_TOL_M:g} m).\n",
         "| loading | element | solver, status | vs Q1/P0 max | mean | target ≤ 1.4 % max | out-of-plane [m] | iterations / steps | wall [s] | "
         "ns/element-step (DR: per iteration) | note |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for e in table.values():
        note = "; ".join(x for x in (ET.first_attempt_note(e), e.get("diagnosis", "")) if x)
        solver = (e.get("solver") or "").upper()
        if "vs_q1p0" in e:
            a = e["vs_q1p0"]
            L.append(f"| {e['loading']} | {ET.LABEL[e['formulation']]} | {solver} {e['status']} | {a['max_rel'] * 100:.2f} % | "
                     f"{a['mean_rel'] * 100:.2f} % | {e['target']['text']} | {e['out_of_plane_m']:.1e} | {R.fmt(e['steps'], '{}')} | "
                     f"{R.fmt(e['wall_seconds'], '{:.2f}')} | {R.fmt(e['ns_per_element_step'], '{:.0f}')} | {note} |")
        else:
            L.append(f"| {e['loading']} | {ET.LABEL[e['formulation']]} | {solver} {e['status']} | — | — | {e['target']['text']} | — | — | — | — | "
                     f"{note} |")
    L.append("\nRun wall times and ns/element-iteration are the report's own runs (one after the other, machine shared); "
             "the like-for-like cost is the benchmark below.\n")
    L.append("hex8_ps: one-point hex8 with the assumed-strain hourglass stabilisation of Belytschko & Bindeman (1993, "
             "ASQBI type): each hourglass mode carries the bending or twisting energy it stands for, from μ, ν and the "
             "element's half-lengths, so there is no κ_HG to tune and no volumetric locking as ν → 0.5 "
             "(`solver/src/element/hex8_ps.rs`). Verified by the Rust tests `solver/tests/elements.rs` (patch tests on "
             "distorted meshes, rigid rotation, finite-difference energy check, homogeneous states) and "
             "`solver/tests/hex8_ps.rs` (a 4 × 1 × 1 cantilever against Timoshenko, where hex8_ui at κ_HG 0.075 is far off; "
             "objectivity in a deformed state).\n")
    if bench is not None:
        L.extend(ET.bench_markdown(bench, target_of="hex8_ps"))
    return L


def side_line(d: Path) -> tuple[np.ndarray, np.ndarray]:
    prob = json.loads((d / "mesh.json").read_text())
    import meshio

    x = meshio.read(d / "mesh.vtu").points
    idx = np.array(prob["node_sets"]["side_line"])
    idx = idx[np.argsort(x[idx, 2])]
    return idx, x


def mirror_asymmetry(d: Path, u: np.ndarray) -> float:
    """Out-of-plane (mirror-asymmetric) part of u_y: max |u_y(x, y, z) + u_y(x, 0.1 − y, z)| / 2.
    Zero on the symmetric branch (the Poisson bulge is mirror-symmetric); the buckled branches
    have it of the order of the deflection."""
    import meshio

    x = meshio.read(d / "mesh.vtu").points
    key = {tuple(np.round(p, 9)): i for i, p in enumerate(x)}
    ymax = x[:, 1].max() + x[:, 1].min()
    mirror = np.array([key[tuple(np.round([p[0], ymax - p[1], p[2]], 9))] for p in x])
    return float(np.abs(u[:, 1] + u[mirror, 1]).max() / 2)


def figures(res: dict) -> dict:
    rows = {}
    for scene, r in res.items():
        run, orc, scale = r["run"], r["oracles"], r["scale"]
        row = {"scene": scene, "imposed_magnitude_m": scale, "solver_ok": run["ok"]}
        for el, o in orc.items():
            row[f"oracle_{el}"] = {
                "reaction_top_N": o["reaction_forces"].get("top"),
                "solve_seconds": o.get("solve_wall_time_s"),
                "newton_iterations_total": o.get("newton_iterations_total"), "increments": o.get("increments"),
                "max_abs_uy_m": float(np.abs(o["u"][:, 1]).max()),
                "out_of_plane_m": mirror_asymmetry(r["dir"], o["u"]),
                "stability": o.get("stability"),
                "converged": o.get("converged"),
            }
        row["q1p0_vs_q2q1"] = H.nodal_errors(orc["q1p0"]["u"], orc["q2q1"]["u"], scale)
        if run["ok"]:
            s = run["summary"]
            row["tled"] = {
                "reaction_top_N": s["reaction_forces"]["top"],
                "reaction_bottom_N": s["reaction_forces"]["bottom"],
                "solver": s["solver"], "wall_seconds": s["wall_seconds"],
                # TLED: time steps; DR: iterations (one force evaluation each, as a TLED step)
                "steps": s["steps"] if s["solver"] == "tled" else s["iterations"],
                "dt": s.get("dt"), "dt_cr": s.get("dt_cr"),
                "ns_per_element_step": s.get("ns_per_element_step", s.get("ns_per_element_iteration")),
                "final_kinetic_energy_J": s.get("final_kinetic_energy"), "final_strain_energy_J": s["final_strain_energy"],
                "final_error_estimate_m": s.get("final_error_estimate"),
                "hourglass_energy_share": s["hourglass_energy_share"],
                "max_abs_uy_m": float(np.abs(run["u"][:, 1]).max()),
                "out_of_plane_m": mirror_asymmetry(r["dir"], run["u"]),
            }
            for el in ("q1p0", "q2q1"):
                row[f"tled_vs_{el}"] = H.nodal_errors(run["u"], orc[el]["u"], scale)
        else:
            row["tled"] = {"failure": run["failure"]}
        rows[scene] = row
    return rows


def plot(res: dict, path: Path) -> None:
    plt = R.pyplot()

    fig, axes = plt.subplots(1, 4, figsize=(16, 6.5), sharey=False)
    for col, (base, label) in enumerate([("tension", "tension, z = +0.3 m"), ("compression", "compression, z = −0.3 m")]):
        idx, x = side_line(res[base]["dir"])
        ax_shape, ax_err = axes[2 * col], axes[2 * col + 1]
        z0 = x[idx, 2]
        for key, style, name in [("q2q1", "k-", "FEniCSx Q2/Q1"), ("q1p0", "C0--", "FEniCSx Q1/P0")]:
            u = res[base]["oracles"][key]["u"]
            ax_shape.plot(x[idx, 0] + u[idx, 0], x[idx, 2] + u[idx, 2], style, label=name, lw=1.5)
        for scene, style, name in [(base, "C2o", "DR, hourglass control"), (base + "_nohg", "C3x", "DR, no hourglass control")]:
            run = res[scene]["run"]
            if run["ok"]:
                u = run["u"]
                ax_shape.plot(x[idx, 0] + u[idx, 0], x[idx, 2] + u[idx, 2], style, label=name, ms=4)
                err = np.linalg.norm(u[idx] - res[base]["oracles"]["q2q1"]["u"][idx], axis=1) / res[base]["scale"] * 100
                ax_err.semilogx(np.maximum(err, 1e-4), z0, style, label=name, ms=4)
            else:
                ax_shape.plot([], [], style, label=name + " (stopped: diagnosis)")
        err = np.linalg.norm(res[base]["oracles"]["q1p0"]["u"][idx] - res[base]["oracles"]["q2q1"]["u"][idx], axis=1) / res[base]["scale"] * 100
        ax_err.semilogx(np.maximum(err, 1e-4), z0, "C0--", label="FEniCSx Q1/P0")
        ax_shape.set_title(f"side line x = y = 0, deformed\n{label}")
        ax_shape.set_xlabel("x + u_x [m]")
        ax_shape.set_ylabel("z + u_z [m]")
        ax_shape.set_aspect("equal", adjustable="datalim")
        ax_shape.legend(fontsize=7)
        ax_err.set_title("|u − u(Q2/Q1)| / |imposed| [%]")
        ax_err.set_xlabel("error [%] (log)")
        ax_err.set_ylabel("reference height Z [m]")
        ax_err.legend(fontsize=7)
    fig.tight_layout()
    R.save_figure(fig, path, dpi=110)


def fmt_f(v, unit="") -> str:
    return "—" if v is None else f"{v:.4g}{unit}"


def markdown(rows: dict, meta: dict, elements: dict | None = None, bench: dict | None = None) -> str:
    L = []
    L.append("# Hourglass column: the solver (DR and damped TLED) against the FEniCSx u–p oracles\n")
    L.append(R.generated_by("report_column.py", meta) + f"). tled {meta['tled_version']}, "
             f"oracle: {meta['oracle_versions']}.\n")
    L.append("Case `cases/column/case.toml`: 0.1 × 0.1 × 1 m, 3 × 3 × 30 hex8 (496 nodes, 270 elements), neo-Hookean "
             "E = 3000 Pa, ν = 0.49, ρ = 1000 kg/m³; bottom fixed; top displaced (0.5, 0, ±0.3) m. Solver: under-integrated hex8, hourglass control "
             "κ_HG = 0.075 (or off); the static state by adaptive dynamic relaxation (DR, to 1e-7 m; the case's default), "
             "and in scene `tled` (tension) by damped TLED: the 3-4-5 curve over 10 s, held to 40 s with mass-proportional "
             "damping α = 2 /s. Oracles: static Newton with load increments, mixed u–p, Q1/P0 on the same mesh "
             "(the hybrid element the reference compared against) and Q2/Q1 (higher order).\n")
    L.append("Errors are nodal: d_i = |u_TLED(X_i) − u_oracle(X_i)| over all 496 nodes, relative to the imposed "
             "displacement magnitude |(0.5, 0, 0.3)| = 0.583 m. The reference reports 1.4 % max relative error "
             "(hourglass control on) against a hybrid u–p element.\n")
    L.append("## Error against the oracles\n")
    L += R.table_head("| scene | solver | vs Q1/P0 max | mean | RMS | vs Q2/Q1 max | mean | RMS | branch: max abs(u_y) [m] |")
    for scene, r in rows.items():
        t = r["tled"]
        if "failure" in t:
            L.append(f"| {scene} | — | stopped: {t['failure']['diagnosis'][0][:160]} | | | | | | |")
            continue
        a, b = r["tled_vs_q1p0"], r["tled_vs_q2q1"]
        L.append(f"| {scene} | {t['solver'].upper()} | {a['max_rel']*100:.2f} % | {a['mean_rel']*100:.2f} % | {a['rms_rel']*100:.2f} % | "
                 f"{b['max_rel']*100:.2f} % | {b['mean_rel']*100:.2f} % | {b['rms_rel']*100:.2f} % | {t['max_abs_uy_m']:.2e} |")
    for scene in ("tension", "compression"):
        if scene in rows:
            q = rows[scene]["q1p0_vs_q2q1"]
            L.append(f"| {scene} | Q1/P0 oracle | — | — | — | {q['max_rel']*100:.2f} % | {q['mean_rel']*100:.2f} % | "
                     f"{q['rms_rel']*100:.2f} % | {rows[scene]['oracle_q1p0']['max_abs_uy_m']:.2e} |")
    L.append(f"\nReference figure: {REFERENCE_MAX_REL*100:.1f} % max relative error, hourglass control on, against a hybrid element.\n")
    if elements:
        L.extend(element_markdown(elements, bench))
    L.append("## Reaction force on the top face [N]\n")
    L += R.table_head("| scene | solver | FEniCSx Q1/P0 | FEniCSx Q2/Q1 |")
    for scene, r in rows.items():
        t = r["tled"]
        L.append(f"| {scene} | {R.vec(t.get('reaction_top_N'))} | {R.vec(r['oracle_q1p0']['reaction_top_N'])} | "
                 f"{R.vec(r['oracle_q2q1']['reaction_top_N'])} |")
    L.append("\n## Run time\n")
    L += R.table_head("| scene | solver | steps / iterations | Δt [s] | Δt_cr [s] | solver wall [s] | ns/element-step | Q1/P0 solve [s] | Q2/Q1 solve [s] | final KE/SE (TLED) or error estimate [m] (DR) | hourglass energy share |")
    for scene, r in rows.items():
        t = r["tled"]
        if "failure" in t:
            L.append(f"| {scene} | stopped | | | | | | {fmt_f(r['oracle_q1p0']['solve_seconds'])} | {fmt_f(r['oracle_q2q1']['solve_seconds'])} | | |")
            continue
        if t["solver"] == "tled":
            end = t["final_kinetic_energy_J"] / t["final_strain_energy_J"] if t["final_strain_energy_J"] else float("nan")
            dt, dt_cr = f"{t['dt']:.3e}", f"{t['dt_cr']:.3e}"
        else:
            end, dt, dt_cr = t["final_error_estimate_m"], "—", "—"
        L.append(f"| {scene} | {t['solver'].upper()} | {t['steps']} | {dt} | {dt_cr} | {t['wall_seconds']:.3f} | {t['ns_per_element_step']:.0f} | "
                 f"{fmt_f(r['oracle_q1p0']['solve_seconds'])} | {fmt_f(r['oracle_q2q1']['solve_seconds'])} | {end:.1e} | {t['hourglass_energy_share']:.2e} |")
    L.append("\nOracle solve times include all load increments and Newton iterations (MUMPS LU); the solver's wall time is its "
             "loop (DR: iterations to the tolerance; TLED: the dynamic run to rest, loading plus hold). Measured in the same main-job run on the same machine.\n")
    L.append("## Which equilibrium branch\n")
    L.append("The compression scene is far past the Euler buckling load (about 1 N): besides the mirror-symmetric "
             "equilibrium that Newton finds from the symmetric start, out-of-plane buckled ones exist. Branch indicator: "
             "the mirror-asymmetric part of u_y, max abs(u_y(x, y, z) + u_y(x, 0.1 − y, z)) / 2 (zero on the symmetric "
             "branch; the Poisson bulge is symmetric). Stability of the oracle's solution: the smallest eigenvalues of "
             "the tangent at the solution, pressure condensed, constrained DOFs removed.\n")
    L += R.table_head("| scene | solver out-of-plane [m] | solver max abs(u_y) [m] | oracle Q1/P0 out-of-plane [m] | oracle tangent: min eigenvalue | negative eigenvalues | oracle branch |")
    for scene, r in rows.items():
        t = r["tled"]
        st = r["oracle_q1p0"].get("stability") or {}
        if "failure" in t:
            L.append(f"| {scene} | stopped | | | | | |")
            continue
        verdict = "stable" if st.get("stable") else ("unstable" if st else "not checked")
        L.append(f"| {scene} | {t['out_of_plane_m']:.1e} | {t['max_abs_uy_m']:.2e} | {r['oracle_q1p0']['out_of_plane_m']:.1e} | "
                 f"{fmt_f(st.get('min_eigenvalue'))} | {st.get('n_negative', '—')} | {verdict} |")
    L.append("")
    L.append("\n![column](column.png)\n")
    L.append("Left pair: tension; right pair: compression. Deformed side line (x = y = 0) and the nodal error along it "
             "against Q2/Q1. Without hourglass control the under-integrated hexes show the zig-zag of hourglass modes.\n")
    return "\n".join(L) + "\n"


def main() -> dict:
    t0 = time.time()
    res = solve_all()
    rows = figures(res)
    elements = element_figures(res, solve_elements(res))
    bench = ET.kernel_bench(ET.HEX)
    any_oracle = next(iter(res.values()))["oracles"]["q1p0"]
    tled_sum = next((r["run"]["summary"] for r in res.values() if r["run"]["ok"]), {})
    meta = R.meta(t0, tled_version=tled_sum.get("tled_version"),
                  oracle_versions=any_oracle.get("versions", any_oracle.get("provenance", {})),
                  reference_max_rel=REFERENCE_MAX_REL)
    out = {"case": "column", "meta": meta, "scenes": rows, "elements": elements, "element_bench": bench}
    R.write_report("column", out, markdown(rows, meta, elements, bench))
    plot(res, R.REPORTS / "column.png")
    H.log("wrote reports/column.md, column.json, column.png")
    return out


if __name__ == "__main__":
    main()
