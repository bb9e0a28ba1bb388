"""The mesh-refinement and solver-tolerance studies shared by report_convergence.py and
report_error_vs_time.py: which runs (jobs for scripts/study.py), and the errors, quantities of
interest and wall times measured on them. Both reports call ``collect()``; every run is cached
(study.py), so the second report re-reads what the first ran.

What "h" is: the mean length of the unique cell edges of the level's undeformed mesh
(orders.mesh_h), the same definition for hexahedra and tetrahedra.

Errors: nodal, d_i = |u(X_i) − u_ref(X_i)| over all nodes of the level's mesh, max and RMS, in m.
u_ref is (a) the converged reference, the finest oracle solve of the case (its vertex values'
trilinear interpolant on its hex mesh, scripts/meshinterp.py, evaluated at X_i), or (b) the oracle
on the same mesh (same nodes: no interpolation; for tet levels P2/P1 vertex values, where run).

Levels (defaults = what the main job runs; env vars add the costly ones; $CONV_CASES restricts the
cases, default column,cylinder,ellipsoid,skull_contact):
- column (DR, the case's default, scene tension): n × n × 10n hex8; hex8_ui (κ_HG 0.075) on n in
  $CONV_COLUMN_LEVELS (default 2,3,4,6), hex8_full (Hexa) on $CONV_COLUMN_FULL_LEVELS (default
  1,2,3,4,6: n = 6 is the level that reaches the finest Q1/P0 oracle run's error, about 11 s on one
  thread since the Gauss-point-vectorised kernel), hex8_ps (the physically
  stabilised one-point hex, no κ_HG) on $CONV_COLUMN_PS_LEVELS (default 2,3,4,6), all by DR;
  oracles Q1/P0 on every
  level, Q2/Q1 (quadrature degree 4) on $CONV_COLUMN_Q2Q1_LEVELS (default 1,2,3); reference Q2/Q1 on
  n = $CONV_COLUMN_REF (default 6: its nodes are 1/120 m apart, finer than every solver level; about
  110 s of serial oracle. The former default n = 4, 1/80 m, was too coarse to measure the finest
  levels: against it Q1/P0 on n = 6 had an RMS error of 5.0e-4 m where against n = 6 it has
  3.3e-4 m, converging at order 1.8 from n = 4, and Q2/Q1 on n = 3, of its own family, looked
  better than it is: 2.5e-4 m against 4.1e-4 m).
- ellipsoid (DR): (n_core, n_shell) in $CONV_ELLIPSOID_LEVELS (default 3/1,5/1,7/1,10/2,15/3), hex8_ui
  with κ_HG 0.075 (the case's) and 0.005, and hex8_ps on $CONV_ELLIPSOID_PS_LEVELS (default: the same
  levels; the case's DR settings), DR tolerance ε in 1e-4, 1e-5, 1e-6, 1e-7 m (the
  ε = 1e-7 runs are the convergence study's); oracles Q1/P0 on every level, Q2/Q1 (degree 6) on
  $CONV_ELLIPSOID_Q2Q1_LEVELS (default 3/1,5/1,7/1; 10/2 would be about 60000 dofs); reference
  Q1/P0 on $CONV_ELLIPSOID_REF (default 20/4, finer than every solver level; about 10 min of
  serial oracle on this machine when it is quiet. A reference equal to a solver level gives that
  level only its same-mesh error and leaves it out of the order fits).
- cylinder (DR, the case's default): levels in $CONV_CYLINDER_LEVELS (default xcoarse,coarse,medium,fine; also
  reference) with Hexa (hex8_full) on the hex mesh and Tet4, ANP, IANP on the tet mesh of the
  level; oracles Q1/P0 on each hex mesh, P2/P1 on the tet meshes in $CONV_CYLINDER_P2P1_LEVELS
  (default xcoarse,coarse); reference Q1/P0 on the reference hex mesh (13161 nodes). xcoarse and
  fine meshes are made here with scripts/make_cylinder_meshes.py's generators into runs/study/meshes.

- skull_contact (DR with node-to-surface contact against the triangulated skull): (n_core,
  n_shell) in $CONV_SKULL_LEVELS (default 3/1,5/1,7/1,10/2: 81 to 2200 hex8; 10/2 is the case's
  reference mesh), hex8_ui with κ_HG 0.075 (the case's) and 0.005, hex8_ps and hex8_full, DR
  tolerance ε in 1e-5, 1e-7 m (1e-7 m is the case's); oracles Q1/P0 with frictionless contact
  on the analytic skull (penalty and augmented Lagrangian as report_skull_contact.py, so the
  5/1 and 10/2 solves are that report's cache entries too) on every level; reference the same
  oracle on $CONV_SKULL_REF (default 15/3, 7425 hex8, finer than every solver level; about 2 min
  of serial oracle. 20/4 ran for over 60 min unfinished, report_skull_contact.py).

References are solved with fewer load increments than the timed oracle runs (REF_INC): they are
not timed, and Newton converges every increment to rtol 1e-10, so the path does not change the
answer: the ellipsoid's 20/4 reference with 10, 5 and 2 increments agreed to 7e-18 m (38, 20
and 9 Newton iterations; 312, 136 and 61 s), the column's Q2/Q1 on n = 6 with 10 and 2 to
2.5e-12 m of 0.58 m (32 and 9 iterations; 127 and 27 s). The cylinder's reference is also the
cylinder report's oracle on its reference mesh, timed there: it keeps that report's increments.
With contact, the skull's 15/3 reference with 20 (the oracle's default) and 10 increments agreed
to 5e-17 m (67 and 37 Newton iterations; 127 and 77 s).

Timing: every job runs with one worker (one run at a time) and the solver with one thread, the
oracle serial (OMP_NUM_THREADS=1, one MPI rank): per-core costs, compared like for like.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from scripts import harness as H
from scripts import meshinterp as MI
from scripts import orders as O
from scripts import report_skull_contact as SK
from scripts import study as S

THREADS = 1
EPS = [1e-4, 1e-5, 1e-6, 1e-7]
ORACLE_INC = ["--increments", "10"]
CYL_ORACLE = ["--increments", "10"]  # as report_cylinder.py: the same cache entries
REF_INC = ["--increments", "2"]  # the untimed references (module docs)
REF_INC_SKULL = ["--increments", "10"]  # with contact: half the oracle's default 20


def env_list(name: str, default: str) -> list[str]:
    return [s.strip() for s in os.environ.get(name, default).split(",") if s.strip()]


def cube_sphere_levels(name: str, default: str) -> list[tuple[int, int]]:
    """Cube-sphere levels "n_core/n_shell,..." from $name (else `default`)."""
    return [tuple(int(v) for v in s.split("/")) for s in env_list(name, default)]


def cube_sphere_mesh(lv: tuple[int, int]) -> dict:
    """The case overrides of a cube-sphere level (the ellipsoid and the skull)."""
    return {"mesh.n_core": lv[0], "mesh.n_shell": lv[1]}


CUBE_SPHERE_H_NOTE = "the mean edge of the cube-sphere cells"


# ----------------------------------------------------------------------------------- job lists
def column_jobs() -> dict:
    ui = [int(n) for n in env_list("CONV_COLUMN_LEVELS", "2,3,4,6")]
    full = [int(n) for n in env_list("CONV_COLUMN_FULL_LEVELS", "1,2,3,4,6")]
    q2 = [int(n) for n in env_list("CONV_COLUMN_Q2Q1_LEVELS", "1,2,3")]
    ps = [int(n) for n in env_list("CONV_COLUMN_PS_LEVELS", "2,3,4,6")]
    ref = int(os.environ.get("CONV_COLUMN_REF", "6"))
    mesh = lambda n: {"mesh.cells": [n, n, 10 * n]}  # noqa: E731
    newton = [int(n) for n in env_list("CONV_COLUMN_NEWTON_LEVELS", "1,2,3,4,6")]
    full_sets = {"element_sets": [{"name": "column", "material": "tissue", "formulation": "hex8_full"}]}
    form = {"hex8_ui": ({}, ui),
            "hex8_full": (full_sets, full),
            "hex8_ps": ({"element_sets.0.formulation": "hex8_ps"}, ps),
            "hex8_full_newton": (full_sets, newton)}
    # configurations run from a named scene instead of the base case
    scene: dict[str, str] = {"hex8_full_newton": "newton"}
    q2quad = ["--quadrature-degree", "4"]
    q2opt = ORACLE_INC + q2quad
    jobs = []
    for n in sorted(set(ui) | set(full) | set(ps) | set(newton)):
        jobs.append({"kind": "oracle", "case": "column", "variant": f"n{n}", "set": mesh(n), "element": "q1p0",
                     "extra": ORACLE_INC, "level": n, "formulation": "oracle_q1p0"})
        for f, (body, levels) in form.items():
            if n in levels:
                jobs.append({"kind": "tled", "case": "column", "variant": f"n{n}_{f}", "set": mesh(n) | body,
                             "threads": THREADS, "level": n, "formulation": f, **({"scene": scene[f]} if f in scene else {})})
        if n in q2 and n != ref:
            jobs.append({"kind": "oracle", "case": "column", "variant": f"n{n}", "set": mesh(n), "element": "q2q1",
                         "extra": q2opt, "level": n, "formulation": "oracle_q2q1"})
    jobs.append({"kind": "oracle", "case": "column", "variant": f"n{ref}", "set": mesh(ref), "element": "q2q1",
                 "extra": REF_INC + q2quad, "level": ref, "formulation": "oracle_q2q1", "reference": True, "timed": False})
    return {"case": "column", "levels": sorted(set(ui) | set(full) | set(ps) | set(newton)), "jobs": jobs, "loaded": "top", "point": [0.0, 0.0, 0.5],
            "point_comp": 0, "point_short": "u_x(0, 0, 0.5)", "point_name": "u_x at the side node X = (0, 0, 0.5) m (mid-height, on the side line x = y = 0)",
            "h_note": "the cell edge 0.1/n = 1/(10n) m (cubes)", "reference_note": f"Q2/Q1 (quadrature degree 4) on {ref} × {ref} × {10 * ref}"}


def ellipsoid_jobs() -> dict:
    levels = cube_sphere_levels("CONV_ELLIPSOID_LEVELS", "3/1,5/1,7/1,10/2,15/3")
    ps = cube_sphere_levels("CONV_ELLIPSOID_PS_LEVELS", ",".join(f"{a}/{b}" for a, b in levels))
    (ref,) = cube_sphere_levels("CONV_ELLIPSOID_REF", "20/4")
    mesh = cube_sphere_mesh
    jobs = []
    for lv in levels:
        tag = f"c{lv[0]}s{lv[1]}"
        for kappa in (0.075, 0.005):
            for eps in EPS:
                jobs.append({"kind": "tled", "case": "ellipsoid", "variant": f"{tag}_k{kappa:g}_e{eps:g}",
                             "set": mesh(lv) | {"solver.hourglass_kappa": kappa, "solver.tolerance": eps},
                             "threads": THREADS, "level": lv, "formulation": f"hex8_ui_k{kappa:g}", "eps": eps})
        if lv in ps:
            for eps in EPS:
                jobs.append({"kind": "tled", "case": "ellipsoid", "variant": f"{tag}_ps_e{eps:g}",
                             "set": mesh(lv) | {"element_sets.0.formulation": "hex8_ps", "solver.tolerance": eps},
                             "threads": THREADS, "level": lv, "formulation": "hex8_ps", "eps": eps})
        if lv != ref:
            jobs.append({"kind": "oracle", "case": "ellipsoid", "variant": tag, "set": mesh(lv), "element": "q1p0",
                         "extra": ORACLE_INC, "level": lv, "formulation": "oracle_q1p0"})
    q2 = cube_sphere_levels("CONV_ELLIPSOID_Q2Q1_LEVELS", "3/1,5/1,7/1")
    for lv in q2:
        if lv in levels and lv != ref:
            jobs.append({"kind": "oracle", "case": "ellipsoid", "variant": f"c{lv[0]}s{lv[1]}", "set": mesh(lv), "element": "q2q1",
                         "extra": ORACLE_INC + ["--quadrature-degree", "6"], "level": lv, "formulation": "oracle_q2q1"})
    jobs.append({"kind": "oracle", "case": "ellipsoid", "variant": f"c{ref[0]}s{ref[1]}", "set": mesh(ref), "element": "q1p0",
                 "extra": REF_INC, "level": ref, "formulation": "oracle_q1p0", "reference": True, "timed": False})
    return {"case": "ellipsoid", "levels": levels, "jobs": jobs, "loaded": "top", "point": [0.06, 0.0, 0.0], "point_comp": 0, "point_short": "u_x(0.06, 0, 0)",
            "point_name": "u_x at X = (0.06, 0, 0) m, on the long axis 15 mm inside the surface: the lateral bulge (the FE field's "
                          "interpolant there; the centre's u_z is −10 mm by symmetry on every mesh, no test)",
            "h_note": CUBE_SPHERE_H_NOTE, "reference_note": f"Q1/P0 on n_core = {ref[0]}, n_shell = {ref[1]}"}


SKULL_EPS = [1e-5, 1e-7]
SKULL_FORMS = {"hex8_ui_k0.075": {"solver.hourglass_kappa": 0.075}, "hex8_ui_k0.005": {"solver.hourglass_kappa": 0.005},
               "hex8_ps": {"element_sets.0.formulation": "hex8_ps"}, "hex8_full": {"element_sets.0.formulation": "hex8_full"}}


def skull_contact_jobs() -> dict:
    levels = cube_sphere_levels("CONV_SKULL_LEVELS", "3/1,5/1,7/1,10/2")
    (ref,) = cube_sphere_levels("CONV_SKULL_REF", "15/3")
    mesh = cube_sphere_mesh
    orc = SK.oracle_args()  # as report_skull_contact.py: the same cache entries
    jobs = []
    for lv in levels:
        tag = f"c{lv[0]}s{lv[1]}"
        for f, body in SKULL_FORMS.items():
            for eps in SKULL_EPS:
                jobs.append({"kind": "tled", "case": "skull_contact", "variant": f"{tag}_{f}_e{eps:g}",
                             "set": mesh(lv) | body | {"solver.tolerance": eps},
                             "threads": THREADS, "level": lv, "formulation": f, "eps": eps})
        if lv != ref:
            jobs.append({"kind": "oracle", "case": "skull_contact", "variant": tag, "set": mesh(lv), "element": "q1p0",
                         "extra": orc, "level": lv, "formulation": "oracle_q1p0"})
    jobs.append({"kind": "oracle", "case": "skull_contact", "variant": f"c{ref[0]}s{ref[1]}", "set": mesh(ref), "element": "q1p0",
                 "extra": orc + REF_INC_SKULL, "level": ref, "formulation": "oracle_q1p0", "reference": True, "timed": False})
    return {"case": "skull_contact", "levels": levels, "jobs": jobs, "loaded": "patch", "point": [0.0, 0.0, 0.0], "point_comp": 2,
            "point_short": "u_z(0, 0, 0)",
            "point_name": "u_z at the centre X = (0, 0, 0): how far the brain travels down the 15 mm gap and is squeezed on the skull floor",
            "h_note": CUBE_SPHERE_H_NOTE,
            "reference_note": f"Q1/P0 with frictionless contact (penalty 1e7 Pa/m, augmented Lagrangian) on n_core = {ref[0]}, n_shell = {ref[1]}"}


CYL_HEX_EXTRA = {"xcoarse": dict(n=2, m=1, layers=8), "fine": dict(n=8, m=4, layers=32)}
CYL_TET_EXTRA = {"xcoarse": dict(lc=0.025), "fine": dict(lc=0.0065)}
CYL_SCENES = {"coarse": "_coarse", "medium": "_medium", "reference": ""}
CYL_FORMS = {"hexa": "hex8_full", "tet4": "tet4", "anp": "tet4_anp", "ianp": "tet4_ianp"}


def cylinder_mesh(kind: str, level: str) -> Path:
    from scripts import make_cylinder_meshes as M

    p = S.STUDY_RUNS / "meshes" / f"cyl_{kind}_{level}.vtu"
    if not p.exists():
        if kind == "hex":
            X, C, T = M.hex_mesh(**CYL_HEX_EXTRA[level])
        else:
            X, C, T = M.tet_mesh(**CYL_TET_EXTRA[level])
        assert M.check(X, C) > 0, f"{p}: non-positive Jacobian"
        M.write_vtu(p, X, C, T)
    return p


def cylinder_jobs() -> dict:
    levels = env_list("CONV_CYLINDER_LEVELS", "xcoarse,coarse,medium,fine")
    p2 = env_list("CONV_CYLINDER_P2P1_LEVELS", "xcoarse,coarse")
    newton = env_list("CONV_CYLINDER_NEWTON_LEVELS", ",".join(levels))
    jobs = []
    for lv in levels + (["reference"] if "reference" not in levels else []):
        solve = lv in levels
        for el, f in CYL_FORMS.items():
            if lv in CYL_SCENES:
                base = {"scene": el + CYL_SCENES[lv], "variant": el + CYL_SCENES[lv]}
            else:
                mp = cylinder_mesh("hex" if el == "hexa" else "tet", lv)
                body = {"mesh.path": str(mp), "element_sets": [
                    {"name": n, "material": m, "formulation": f, "cells": {"tags": [t]}}
                    for n, m, t in [("material1", "soft", 1), ("material2", "stiff", 2)]]}
                base = {"set": body, "variant": f"{el}_{lv}"}
            common = {"case": "cylinder", "level": lv, **base}
            if solve:
                jobs.append({"kind": "tled", "threads": THREADS, "formulation": el, **common})
            if el == "hexa" and solve and lv in newton:
                mp = H.ROOT / "cases" / "cylinder" / "meshes" / f"hex_{lv}.vtu" if lv in ("coarse", "medium") else cylinder_mesh("hex", lv)
                jobs.append({"kind": "tled", "threads": THREADS, "formulation": "hexa_newton", "case": "cylinder", "level": lv,
                             "scene": "newton", "set": {"mesh.path": str(mp)}, "variant": f"hexa_newton_{lv}"})
            if el == "hexa":
                jobs.append({"kind": "oracle", "element": "q1p0", "extra": CYL_ORACLE, "formulation": "oracle_q1p0",
                             "reference": lv == "reference", "timed": lv != "reference", **common})
            if el == "tet4" and lv in p2 and solve:
                jobs.append({"kind": "oracle", "element": "p2p1", "extra": CYL_ORACLE, "formulation": "oracle_p2p1", **common})
    return {"case": "cylinder", "levels": levels, "jobs": jobs, "loaded": "top_half", "point": [0.0, 0.0, 0.125], "point_comp": 2, "point_short": "u_z(0, 0, 0.125)",
            "point_name": "u_z on the axis at X = (0, 0, 0.125) m (inside the third section)",
            "h_note": "the mean cell edge (hex and tet meshes alike)", "reference_note": "Q1/P0 on the reference hex mesh (13161 nodes, 12000 cells)"}


STUDIES = {"column": column_jobs, "cylinder": cylinder_jobs, "ellipsoid": ellipsoid_jobs, "skull_contact": skull_contact_jobs}
SUBMIT_FIRST = ("skull_contact",)


# ----------------------------------------------------------------------------------- analysis
def read_mesh(d: Path) -> tuple[np.ndarray, np.ndarray]:
    import meshio

    m = meshio.read(Path(d) / "mesh.vtu")
    return np.asarray(m.points, float), np.asarray(m.cells[0].data)


def interp_at(X: np.ndarray, C: np.ndarray, u: np.ndarray, P: np.ndarray) -> np.ndarray:
    if C.shape[1] == 8:
        return MI.HexInterpolant(X, C)(u, np.atleast_2d(P))[0]
    return O.tet_interpolate(X, C, u, np.atleast_2d(P))


def errors(u: np.ndarray, ref: np.ndarray) -> dict:
    d = np.linalg.norm(u - ref, axis=1)
    return {"max_m": float(d.max()), "rms_m": float(np.sqrt((d**2).mean())), "mean_m": float(d.mean())}


def run_time(r: dict) -> dict:
    if r["job"]["kind"] == "tled":
        s = r["summary"]
        return {"wall_seconds": s["wall_seconds"], "cpu_seconds": r.get("cpu_seconds"), "process_seconds": r.get("process_seconds"),
                "date": s.get("date"), "steps": s.get("steps"), "iterations": s.get("iterations"),
                "threads": r["job"].get("threads")}
    return {"wall_seconds": r.get("solve_wall_time_s"), "cpu_seconds": r.get("cpu_seconds"), "process_seconds": r.get("wall_time_total_s"),
            "newton_iterations": r.get("newton_iterations_total"), "num_dofs": r.get("num_dofs"), "increments": r.get("increments")}


def reaction(r: dict, loaded: str) -> list[float] | None:
    f = (r["summary"]["reaction_forces"] if r["job"]["kind"] == "tled" else r.get("reaction_forces", {})).get(loaded)
    return None if f is None else [float(c) for c in f]


def collect(cases: list[str] | None = None, n_workers: int = 1) -> dict:
    """Run (or read back) every study's jobs through the Dask engine, one worker, and measure."""
    cases = cases or env_list("CONV_CASES", ",".join(STUDIES))
    specs = {c: STUDIES[c]() for c in cases}
    # Submitted in SUBMIT_FIRST order: the skull's oracle solves, timed here, are then in the cache
    # before report_skull_contact.py (in a chain beside this one, run_reports.py) asks for two of
    # them; the other way round this study would solve them again to time them.
    order = sorted(specs, key=lambda c: c not in SUBMIT_FIRST)
    all_jobs = [j for c in order for j in specs[c]["jobs"]]
    H.log(f"studies: {len(all_jobs)} jobs ({', '.join(c + ' ' + str(len(specs[c]['jobs'])) for c in order)})")
    results = S.run_jobs(all_jobs, n_workers=n_workers)
    res: dict[str, list] = {}
    k = 0
    for c in order:
        res[c] = results[k:k + len(specs[c]["jobs"])]
        k += len(specs[c]["jobs"])
    return {c: analyse(specs[c], res[c]) for c in specs}


def lvkey(level) -> str:
    return "/".join(map(str, level)) if isinstance(level, (tuple, list)) else str(level)


def analyse(spec: dict, res: list[dict]) -> dict:
    import hashlib

    ref = next(r for r in res if r["job"].get("reference"))
    XR, CR = read_mesh(ref["problem_dir"])
    ref_interp = MI.HexInterpolant(XR, CR)
    meshes: dict[str, tuple] = {}
    same: dict[tuple, dict] = {}  # (level, cell nodes) -> same-mesh oracle result
    for r in res:
        j = r["job"]
        X, C = meshes.setdefault(r["problem_dir"], read_mesh(r["problem_dir"]))
        if j["kind"] == "oracle" and j["formulation"] in ("oracle_q1p0", "oracle_p2p1"):
            same[(lvkey(j["level"]), C.shape[1])] = r
    P = np.array(spec["point"])
    memo: dict[str, tuple] = {}  # mesh digest -> (reference at its nodes, outside, interpolant of the mesh)
    rows, failed, ref_row = [], [], None
    for r in res:
        j = r["job"]
        X, C = meshes[r["problem_dir"]]
        if "u" not in r:
            # a solver run stopped by a diagnosis: no state to measure; listed under "failed"
            f = r.get("failure") or {}
            failed.append({"formulation": j["formulation"], "level": lvkey(j["level"]), "variant": j["variant"],
                           "diagnosis": " ".join(f.get("diagnosis", []) if isinstance(f, dict) else [])[:400] or (r.get("stderr") or "")[-400:]})
            continue
        u = r["u"]
        dig = hashlib.sha256(X.tobytes() + C.tobytes()).hexdigest()
        if dig not in memo:
            memo[dig] = (*ref_interp(ref["u"], X), MI.HexInterpolant(X, C) if C.shape[1] == 8 else None)
        u_ref, outside, own = memo[dig]
        pv = own(u, P[None, :])[0] if own is not None else O.tet_interpolate(X, C, u, P[None, :])
        row = {"formulation": j["formulation"], "level": lvkey(j["level"]),
               "kind": j["kind"], "eps": j.get("eps"), "reference": bool(j.get("reference")), "variant": j["variant"],
               "h_m": O.mesh_h(X, C), "nodes": int(len(X)), "cells": int(len(C)), "cell_nodes": int(C.shape[1]),
               "vs_reference": errors(u, u_ref), "reference_interp_outside_max": float(outside.max()),
               "reaction_N": reaction(r, spec["loaded"]),
               "loaded_nodes": len(json.loads((Path(r["problem_dir"]) / "mesh.json").read_text())["node_sets"][spec["loaded"]]), "point_value_m": float(pv[0, spec["point_comp"]]),
               "time": {**run_time(r), "loadavg_before": r.get("loadavg_before"), "loadavg_after": r.get("loadavg_after")},
               "cached": r.get("cached"), "ok": r.get("ok", True), "retry_overrides": r.get("retry_overrides"),
               "not_converged": bool(r.get("not_converged"))}
        if j["kind"] == "tled":
            s = r["summary"]
            row["final_ke_over_se"] = (s["final_kinetic_energy"] / s["final_strain_energy"]) \
                if s.get("final_strain_energy") and s.get("final_kinetic_energy") is not None else None
            row["dr_final_error_estimate_m"] = s.get("final_error_estimate")
        o = same.get((row["level"], C.shape[1]))
        if o is not None and o is not r and len(o["u"]) == len(u):
            row["vs_same_mesh_oracle"] = errors(u, o["u"])
            row["same_mesh_oracle"] = o["job"]["formulation"]
        rows.append(row)
        if r is ref:
            ref_row = row
    return {"case": spec["case"], "point_name": spec["point_name"], "point_short": spec["point_short"], "loaded_set": spec["loaded"], "h_note": spec["h_note"],
            "reference_note": spec["reference_note"],
            "reference": {"element": ref["job"]["element"], "level": ref_row["level"], "nodes": int(len(XR)),
                          "cells": int(len(CR)), "h_m": O.mesh_h(XR, CR), "solve_seconds": ref.get("solve_wall_time_s"),
                          "reaction_N": reaction(ref, spec["loaded"]), "point_value_m": ref_row["point_value_m"]},
            "rows": rows, "failed": failed}


def sequences(study: dict, eps: float | None = None) -> dict:
    """formulation -> rows of the convergence sequence (coarse to fine), the reference left out;
    DR rows only at tolerance ``eps`` (default: the tightest)."""
    seq: dict[str, list] = {}
    tight = min((r["eps"] for r in study["rows"] if r["eps"] is not None), default=None)
    for r in study["rows"]:
        if r["reference"] or (r["eps"] is not None and r["eps"] != (eps or tight)):
            continue
        seq.setdefault(r["formulation"], []).append(r)
    for f in seq:
        seq[f].sort(key=lambda r: -r["h_m"])
    return seq
