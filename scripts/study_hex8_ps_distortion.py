"""Is cell distortion why hex8_ps misses its targets on the cube-sphere ellipsoid?

hex8_ps (one-point hex with physical hourglass stabilisation) meets its column target (0.15 % of
the imposed displacement against Q1/P0 on the same regular mesh) and misses on the ellipsoid
(0.61 / 0.082 mm max / mean against 0.6 / 0.025 mm), whose cube-sphere cells are far from
parallelepipeds. The stabilisation's assumed strain is exact on parallelepipeds; this study
measures what distortion does to it:

1. Controlled: the column (tension scene, 3 × 3 × 30 cubes) with its nodes moved at random by up
   to a·h (h = 1/30 m the cell edge; each coordinate, uniform in [−a h, a h], seeded; nodes on a
   boundary plane move only within it), a = 0, 0.1, 0.2, 0.3. On each mesh hex8_ps, hex8_ui
   (κ_HG 0.075) and hex8_full run by DR against the FEniCSx Q1/P0 oracle on the same mesh.
2. Observed: on the ellipsoid's reference mesh, each cell's distortion against the hex8_ps error
   at its nodes (rank correlation, and the error in the most and the least distorted tenth).
3. The load: the ellipsoid's indentation (20 mm) scaled by s = 0.05, 0.25, 1 (the DR tolerance
   with it), hex8_ps against Q1/P0 each time: a miss that comes from the large deformation
   shrinks faster than the load.

Distortion of a cell: |X0ᵀΓ| / V0^(1/3), the size of the cell's reference coordinates along the
four hourglass vectors Γ relative to its size: 0 for a parallelepiped, whatever its shape.

Writes reports/hex8_ps_distortion.md and .json. Run: .venv/bin/python -m scripts.study_hex8_ps_distortion
"""
from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np

from scripts import element_table as ET
from scripts import harness as H
from scripts import report_common as R

COLUMN = H.ROOT / "cases" / "column" / "case.toml"
ELLIPSOID = H.ROOT / "cases" / "ellipsoid" / "case.toml"
OUT = H.RUNS / "hex8_ps_distortion"
AMPLITUDES = [0.0, 0.1, 0.2, 0.3]
FORMULATIONS = ["hex8_ps", "hex8_ui", "hex8_full"]
SEED = 20261218
LOAD_SCALES = [0.05, 0.25, 1.0]
INDENT = 0.02  # m, the ellipsoid case's indentation
# Γ of the hex8 nodes in VTK order (ξ, η, ζ = ±1): [ηζ, ξζ, ξη, ξηζ]
NAT = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], float)
GAMMA = np.stack([NAT[:, 1] * NAT[:, 2], NAT[:, 0] * NAT[:, 2], NAT[:, 0] * NAT[:, 1], NAT[:, 0] * NAT[:, 1] * NAT[:, 2]], axis=1)


def hexes(mesh) -> np.ndarray:
    return np.concatenate([c.data for c in mesh.cells if c.type == "hexahedron"])


def distortion(points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """|X0ᵀΓ| / V^(1/3) per cell (module docs); V from the centre Jacobian (8 det J0)."""
    x = points[cells]  # (cells, 8, 3)
    xg = np.einsum("cai,ak->cik", x, GAMMA) / 8.0
    dxi = NAT / 8.0
    j0 = np.einsum("cai,ak->cik", x, dxi)
    vol = 8.0 * np.linalg.det(j0)
    return np.linalg.norm(xg.reshape(len(cells), -1), axis=1) / np.cbrt(vol)


def centre_strain(points: np.ndarray, cells: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The Green strain E at the cell centre per cell (cells × 3 × 3), for displacements u."""
    x, ue = points[cells], u[cells]
    j0 = np.einsum("cai,ak->cik", x, NAT / 8.0)
    b = np.einsum("ak,ckj->caj", NAT / 8.0, np.linalg.inv(j0))  # b_a = J0⁻ᵀ ∂h_a/∂ξ
    f = np.eye(3) + np.einsum("cai,caj->cij", ue, b)
    return 0.5 * (np.einsum("cki,ckj->cij", f, f) - np.eye(3))


def fro(a: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a.reshape(len(a), -1), axis=1)


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    rank = lambda v: np.argsort(np.argsort(v))
    return float(np.corrcoef(rank(a), rank(b))[0, 1])


def run(case: Path, scene: str, out: Path, formulation: str) -> dict:
    """element_table.run (up to two retries on the load ramp the diagnosis names); "overrides"
    holds what the final run had."""
    overrides = ET.formulation_overrides(formulation)
    r = ET.run(case, scene, out, overrides)
    r["overrides"] = {**overrides, **(r.get("retry_overrides") or {})}
    return r


def perturbed_case(a: float) -> Path:
    """The column case on its mesh with the nodes moved by up to a·h (module docs)."""
    import meshio

    d = OUT / f"column_a{a:g}"
    base = H.export_mesh(COLUMN, "tension", d / "base")
    m = meshio.read(base / "mesh.vtu")
    p = m.points.copy()
    lo, hi = p.min(axis=0), p.max(axis=0)
    h = 1.0 / 30.0
    rng = np.random.default_rng(SEED)
    move = rng.uniform(-a * h, a * h, size=p.shape)
    on_plane = (np.abs(p - lo) < 1e-9) | (np.abs(p - hi) < 1e-9)
    p += np.where(on_plane, 0.0, move)
    m.points = p
    meshio.write(d / "mesh.vtu", m, binary=True)
    text = COLUMN.read_text()
    start, end = text.index("[mesh]"), text.index("[materials.tissue]")
    (d / "case.toml").write_text(text[:start] + '[mesh]\ntype = "file"\npath = "mesh.vtu"\n\n' + text[end:])
    return d / "case.toml"


def column_study() -> list[dict]:
    import meshio

    rows = []
    for a in AMPLITUDES:
        case = perturbed_case(a)
        pdir = H.export_mesh(case, "tension", case.parent / "problem")
        q1 = H.run_oracle(pdir, "q1p0")
        scale = H.imposed_magnitude(pdir)
        m = meshio.read(pdir / "mesh.vtu")
        dist = distortion(m.points, hexes(m))
        row = {"amplitude": a, "distortion_mean": float(dist.mean()), "distortion_max": float(dist.max()),
               "oracle_seconds": q1.get("solve_seconds"), "runs": {}}
        for f in FORMULATIONS:
            r = run(case, "tension", case.parent / f, f)
            entry = {"status": ET.status(r), "overrides": r["overrides"], **ET.cost(r)}
            if "u" in r:
                entry.update(H.nodal_errors(r["u"], q1["u"], scale))
            else:
                entry["diagnosis"] = ET.diagnosis(r)[:300]
            row["runs"][f] = entry
        rows.append(row)
    return rows


def ellipsoid_study() -> dict:
    import meshio

    pdir = H.export_mesh(ELLIPSOID, "reference", OUT / "ellipsoid" / "problem")
    q1 = H.run_oracle(pdir, "q1p0")
    r = run(ELLIPSOID, "reference", OUT / "ellipsoid" / "hex8_ps", "hex8_ps")
    if "u" not in r:
        return {"status": ET.status(r), "diagnosis": ET.diagnosis(r)[:300]}
    m = meshio.read(pdir / "mesh.vtu")
    cells = hexes(m)
    dist = distortion(m.points, cells)
    err = np.linalg.norm(r["u"] - q1["u"], axis=1)
    cell_err = err[cells].mean(axis=1)
    rho = spearman(dist, cell_err)
    e_ref = centre_strain(m.points, cells, q1["u"])
    strain = fro(e_ref)
    # the local error: the strain at the centre against the oracle's (a displacement error is
    # carried through the whole body; the strain error is where the element errs)
    strain_err = fro(centre_strain(m.points, cells, r["u"]) - e_ref)
    order = np.argsort(dist)
    by_strain = np.argsort(strain)
    tenth = max(1, len(cells) // 10)
    worst = np.unique(cells[np.argmax(cell_err)])
    return {"cells": int(len(cells)), "distortion_mean": float(dist.mean()), "distortion_max": float(dist.max()),
            "spearman_distortion_vs_cell_error": rho,
            "spearman_strain_vs_cell_error": spearman(strain, cell_err),
            "spearman_distortion_vs_strain_error": spearman(dist, strain_err),
            "spearman_strain_vs_strain_error": spearman(strain, strain_err),
            "strain_error_mean": float(strain_err.mean()), "strain_error_max": float(strain_err.max()),
            "strain_error_mean_least_distorted_tenth": float(strain_err[order[:tenth]].mean()),
            "strain_error_mean_most_distorted_tenth": float(strain_err[order[-tenth:]].mean()),
            "strain_error_mean_least_strained_tenth": float(strain_err[by_strain[:tenth]].mean()),
            "strain_error_mean_most_strained_tenth": float(strain_err[by_strain[-tenth:]].mean()),
            "strain_max": float(strain.max()), "strain_mean": float(strain.mean()),
            "cell_error_mean_mm_least_strained_tenth": float(cell_err[by_strain[:tenth]].mean() * 1e3),
            "cell_error_mean_mm_most_strained_tenth": float(cell_err[by_strain[-tenth:]].mean() * 1e3),
            "strain_quantile_of_the_worst_cell": float((strain < strain[np.argmax(cell_err)]).mean()),
            "cell_error_mean_mm_least_distorted_tenth": float(cell_err[order[:tenth]].mean() * 1e3),
            "cell_error_mean_mm_most_distorted_tenth": float(cell_err[order[-tenth:]].mean() * 1e3),
            "distortion_of_the_worst_cell": float(dist[np.argmax(cell_err)]),
            "distortion_quantile_of_the_worst_cell": float((dist < dist[np.argmax(cell_err)]).mean()),
            "worst_cell_nodes": worst.tolist(),
            "max_mm": float(err.max() * 1e3), "mean_mm": float(err.mean() * 1e3), **ET.cost(r)}


def provenance(meta: dict) -> str:
    m = meta["machine"]
    return (f"Generated by `scripts/study_hex8_ps_distortion.py` (a study, not part of the main job) on {meta['date']} on "
            f"{m['hostname']} ({m['cpu']}, {m['logical_cpus']} logical CPUs), commit {meta['commit']}, in {meta['report_seconds']:.0f} s.")


def load_study() -> list[dict]:
    rows = []
    for s in LOAD_SCALES:
        over = {"boundary.indent_top.value": [0.0, 0.0, -INDENT * s], "solver.tolerance": 1e-5 * s}
        pdir = H.export_mesh(ELLIPSOID, "reference", OUT / f"ellipsoid_s{s:g}" / "problem", over)
        q1 = H.run_oracle(pdir, "q1p0")
        r = ET.run(ELLIPSOID, "reference", OUT / f"ellipsoid_s{s:g}" / "hex8_ps", {**ET.formulation_overrides("hex8_ps"), **over})
        row = {"scale": s, "indentation_mm": INDENT * s * 1e3, "status": ET.status(r)}
        if "u" in r:
            d = np.linalg.norm(r["u"] - q1["u"], axis=1)
            row.update({"max_mm": float(d.max() * 1e3), "mean_mm": float(d.mean() * 1e3),
                        "max_rel": float(d.max() / (INDENT * s)), "mean_rel": float(d.mean() / (INDENT * s))})
        rows.append(row)
    return rows


def markdown(res: dict) -> str:
    out = ["# hex8_ps on distorted cells: is distortion why it misses on the ellipsoid?", "",
           provenance(res["meta"]), "",
           (__doc__ or "").split("\n\n", 1)[1].split("\nWrites")[0].strip(), "",
           "## 1. The column with its nodes moved (tension, DR, against Q1/P0 on the same mesh)", "",
           "Max nodal |u − u_Q1/P0| relative to the imposed 0.58 m (the column target: ≤ 1.4 %); distortion mean / max over the cells.", ""]
    out += R.table_head("| a (× h) | distortion mean / max | hex8_ps | hex8_ui (κ 0.075) | hex8_full | hex8_ps iterations |")
    for row in res["column"]:
        cell = lambda f: (f"{row['runs'][f]['max_rel'] * 100:.3f} %" if "max_rel" in row["runs"][f] else row["runs"][f]["status"])
        out.append(f"| {row['amplitude']:g} | {row['distortion_mean']:.3f} / {row['distortion_max']:.3f} | {cell('hex8_ps')} | "
                   f"{cell('hex8_ui')} | {cell('hex8_full')} | {row['runs']['hex8_ps'].get('steps')} |")
    e = res["ellipsoid"]
    out += ["", "## 2. The ellipsoid's reference mesh (hex8_ps against Q1/P0 on the same mesh)", ""]
    if "spearman_distortion_vs_cell_error" in e:
        out += [f"{e['cells']} cells, distortion mean {e['distortion_mean']:.3f}, max {e['distortion_max']:.3f}; "
                f"hex8_ps max / mean {e['max_mm']:.3f} / {e['mean_mm']:.3f} mm.", "",
                f"- rank correlation (Spearman) of a cell's distortion with the mean error at its nodes: {e['spearman_distortion_vs_cell_error']:.2f}",
                f"- mean cell error in the least distorted tenth of the cells: {e['cell_error_mean_mm_least_distorted_tenth']:.3f} mm; "
                f"in the most distorted tenth: {e['cell_error_mean_mm_most_distorted_tenth']:.3f} mm",
                f"- the cell with the largest error has distortion {e['distortion_of_the_worst_cell']:.3f} "
                f"(more distorted than {e['distortion_quantile_of_the_worst_cell'] * 100:.0f} % of the cells)",
                f"- against the strain instead (|E| at the cell centre, from the oracle's displacements; mean {e['strain_mean']:.3f}, "
                f"max {e['strain_max']:.3f}): rank correlation {e['spearman_strain_vs_cell_error']:.2f}; mean cell error in the least "
                f"strained tenth {e['cell_error_mean_mm_least_strained_tenth']:.3f} mm, in the most strained tenth "
                f"{e['cell_error_mean_mm_most_strained_tenth']:.3f} mm; the worst cell is more strained than "
                f"{e['strain_quantile_of_the_worst_cell'] * 100:.0f} % of the cells",
                f"- the local error, |E_hex8_ps − E_Q1/P0| at the cell centre (mean {e['strain_error_mean']:.2e}, max {e['strain_error_max']:.2e}): "
                f"rank correlation with the distortion {e['spearman_distortion_vs_strain_error']:.2f} (mean {e['strain_error_mean_least_distorted_tenth']:.2e} "
                f"in the least, {e['strain_error_mean_most_distorted_tenth']:.2e} in the most distorted tenth), with the strain "
                f"{e['spearman_strain_vs_strain_error']:.2f} ({e['strain_error_mean_least_strained_tenth']:.2e} in the least, "
                f"{e['strain_error_mean_most_strained_tenth']:.2e} in the most strained tenth)"]
    else:
        out.append(f"hex8_ps did not finish: {e['status']}: {e.get('diagnosis', '')}")
    out += ["", "## 3. The load (the ellipsoid, hex8_ps against Q1/P0, indentation scaled)", ""]
    out += R.table_head("| s | indentation [mm] | max [mm] | mean [mm] | max / indentation | mean / indentation |")
    for row in res["load"]:
        if "max_mm" in row:
            out.append(f"| {row['scale']:g} | {row['indentation_mm']:.1f} | {row['max_mm']:.4f} | {row['mean_mm']:.4f} | "
                       f"{row['max_rel'] * 100:.3f} % | {row['mean_rel'] * 100:.3f} % |")
        else:
            out.append(f"| {row['scale']:g} | {row['indentation_mm']:.1f} | {row['status']} | | | |")
    out += ["", "## Reading", "", res["reading"], ""]
    return "\n".join(out)


def reading(res: dict) -> str:
    col = res["column"]
    ps = [r["runs"]["hex8_ps"].get("max_rel") for r in col]
    if None in ps:
        return "Not every hex8_ps run finished; see the table."
    e = res["ellipsoid"]
    if "spearman_distortion_vs_cell_error" not in e:
        return "The ellipsoid run did not finish; see above."
    ell_max = e["distortion_max"]
    within = [r for r in col if r["distortion_max"] >= ell_max] or col[-1:]
    r0 = within[0]
    rho_d, rho_s = e["spearman_distortion_vs_strain_error"], e["spearman_strain_vs_strain_error"]
    column = (f"On the column, cells as distorted as the ellipsoid's worst (max {ell_max:.3f}; a = {r0['amplitude']:g} gives max "
              f"{r0['distortion_max']:.3f}) change the hex8_ps error against Q1/P0 from {ps[0] * 100:.3f} % to "
              f"{r0['runs']['hex8_ps']['max_rel'] * 100:.3f} % of the imposed displacement ({r0['runs']['hex8_ps']['max_rel'] / ps[0]:.2f}×). ")
    ellipsoid = (f"On the ellipsoid the local (strain) error has a rank correlation of {rho_d:.2f} with the distortion and "
                 f"{rho_s:.2f} with the strain; the displacement error at a cell's nodes {e['spearman_distortion_vs_cell_error']:.2f} "
                 f"and {e['spearman_strain_vs_cell_error']:.2f}. ")
    if abs(rho_d) < 0.3 and r0["runs"]["hex8_ps"]["max_rel"] / ps[0] < 2.0:
        verdict = "Cell distortion does not explain why hex8_ps misses on the ellipsoid."
    elif rho_d >= 0.5:
        verdict = "The local error follows the distortion: distortion is a likely cause of the miss."
    else:
        verdict = "The evidence on distortion is mixed."
    if rho_s >= 0.4:
        verdict += (f" The local error grows with the strain ({e['strain_error_mean_most_strained_tenth'] / e['strain_error_mean_least_strained_tenth']:.1f}× "
                    "larger in the most strained tenth of the cells than in the least).")
    load = [r for r in res["load"] if "mean_rel" in r]
    if len(load) == len(res["load"]) and len(load) >= 2:
        small, full = load[0], load[-1]
        ratio = full["mean_rel"] / small["mean_rel"]
        verdict += (f" Against the load: the mean error is {small['mean_rel'] * 100:.3f} % of a {small['indentation_mm']:.0f} mm "
                    f"indentation and {full['mean_rel'] * 100:.3f} % of the full {full['indentation_mm']:.0f} mm ({ratio:.1f}×), ")
        if ratio >= 2.0:
            verdict += ("so most of the miss comes with the large deformation: the part of the element that does not follow "
                        "it (the stabilisation's stiffness, built in the reference configuration) is what to test next.")
        else:
            verdict += ("so the miss is there at small deformation too, in proportion to the load: it is the difference "
                        "between the hex8_ps and the Q1/P0 discretisations of this mesh in the linear regime (a fixed "
                        "relative difference, which is why the local error grows with the strain), not a large-deformation "
                        "or a distortion effect. What reduces it is a finer mesh (reports/convergence.md has hex8_ps by "
                        "level) or a stabilisation whose bending is closer to the fully integrated element's.")
    return column + ellipsoid + verdict


def main() -> dict:
    t0 = time.time()
    res = {"column": column_study(), "ellipsoid": ellipsoid_study(), "load": load_study()}
    res["reading"] = reading(res)
    commit = subprocess.run(["git", "-C", str(H.ROOT), "rev-parse", "--short=12", "HEAD"], capture_output=True, text=True).stdout.strip()
    res["meta"] = R.meta(t0, commit=commit or "unknown", seed=SEED, amplitudes=AMPLITUDES)
    R.write_report("hex8_ps_distortion", res, markdown(res))
    return res


if __name__ == "__main__":
    main()
