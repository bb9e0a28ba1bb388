"""The elements side by side, shared by the case reports (report_column.py, report_ellipsoid.py,
report_skull_contact.py, report_cylinder.py): which formulations, how each is run on a case, its
cost, and each target of the element comparison shown as met or with the measured distance to it.

A formulation is run on a case's scene by overrides (``element_sets.<i>.formulation``, the
harness's ``overrides`` / ``tled run --set``); no case file is written. Every element runs with
the case's solver settings. One exception, the same for every element and case: a DR run that the
solver stops during loading with its own hint (``set solver.load_iterations = N``), or that ends
unconverged at its iteration limit, is run again with the load ramp the hint names (or 4× the
case's), up to twice, as the studies do (scripts/study.py); the table says so, with the first
attempt's diagnosis.

Cost: the run's own ns per element-step (TLED) or per element-iteration (DR, one force
evaluation each) and its iterations; and, measured side by side in one process, ``tled bench``'s
TLED-step and DR-iteration figures on an n³ block (:func:`kernel_bench`), from which the ratio
to the base element is taken.
"""
from __future__ import annotations

import json
import re
import subprocess
import tempfile
from pathlib import Path

from scripts import harness as H
from scripts import report_common as R

HEX = ["hex8_ui", "hex8_ps", "hex8_full"]
TETS = ["tet4", "tet4_anp", "tet4_ianp", "tet4_vanp"]
LABEL = {"hex8_ui": "hex8_ui, κ_HG 0.075 (the reference's)", "hex8_ps": "hex8_ps (assumed-strain stabilisation, no parameter)",
         "hex8_full": "hex8_full (Hexa)", "tet4": "Tet4", "tet4_anp": "ANP", "tet4_ianp": "IANP", "tet4_vanp": "VANP (tet4_vanp)"}
COST_TARGET = 1.5  # the new element's cost per element-step, relative to hex8_ui
# where hex8_ps misses a target on the cube-sphere meshes: what is known of the reason
# (scripts/study_hex8_ps_distortion.py measures it)
PS_REASON = ("on the ellipsoid indentation, measured: the hex8_ps and Q1/P0 discretisations of the mesh differ already "
             "in the linear regime, in proportion to the load; not the cells' distortion, nor the large deformation "
             "(reports/hex8_ps_distortion.md)")
LOAD_HINT = re.compile(r"solver\.load_iterations = (\d+)")


def formulation_overrides(formulation: str, n_sets: int = 1) -> dict:
    """Overrides that give every element set of a case the formulation."""
    return {f"element_sets.{i}.formulation": formulation for i in range(n_sets)}


def status(run: dict) -> str:
    """converged (TLED: ran to its end), not converged (DR iteration limit) or stopped (a diagnosis)."""
    if run.get("not_converged"):
        return "not converged"
    return "converged" if run.get("ok") else "stopped"


def diagnosis(run: dict) -> str:
    f = run.get("failure") or {}
    d = f.get("diagnosis") if isinstance(f, dict) else None
    return " ".join(d) if d else (run.get("stderr") or "").strip()


def retry_overrides(run: dict, case_load_iterations: int | None) -> dict | None:
    """The longer load ramp to try after a failed DR run (module docs), or None."""
    if run.get("ok"):
        return None
    m = LOAD_HINT.search(diagnosis(run))
    if m:
        return {"solver.load_iterations": int(m.group(1))}
    s = run.get("summary") or {}
    if run.get("not_converged") and s.get("solver") == "dr":
        return {"solver.load_iterations": 4 * int(s.get("load_iterations") or case_load_iterations or 500)}
    return None


def run(case_toml: Path, scene: str | None, out_dir: Path, overrides: dict | None = None, retries: int = 2, **kw) -> dict:
    """harness.run_solver, with up to ``retries`` retries of the module docs (default two); the
    first attempt's status and diagnosis are kept under "first_attempt", everything the retries
    added under "retry_overrides"."""
    H.log(f"elements: tled run {case_toml.parent.name}/{scene} {overrides or ''}")
    r = H.run_solver(case_toml, scene, out_dir, overrides=overrides, **kw)
    first, added = None, {}
    for _ in range(retries):
        extra = retry_overrides(r, None)
        if extra is None:
            break
        first = first or {"status": status(r), "diagnosis": diagnosis(r)[:400], "retry_overrides": extra}
        added.update(extra)
        H.log(f"elements: {case_toml.parent.name}/{scene} {status(r)}; again with {extra}")
        r = H.run_solver(case_toml, scene, out_dir, overrides={**(overrides or {}), **added}, **kw)
    if first is not None:
        r["first_attempt"], r["retry_overrides"] = first, added
    return r


def cost(run: dict) -> dict:
    """The run's cost figures from its summary (None where it has none)."""
    s = run.get("summary") or {}
    dr = s.get("solver") == "dr"
    return {"solver": s.get("solver"), "steps": s.get("iterations") if dr else s.get("steps"),
            "wall_seconds": s.get("wall_seconds"), "threads": s.get("threads"),
            "ns_per_element_step": s.get("ns_per_element_iteration") if dr else s.get("ns_per_element_step")}


def verdict(value: float | None, target: float, unit: str = "", fmt: str = "{:.3g}", why: str = "") -> dict:
    """A target `value ≤ target`: met, or missed with the measured distance; `why` is the reason
    given when it is missed or not measured."""
    f = fmt.format
    u = f" {unit}" if unit else ""
    if value is None:
        return {"met": None, "value": None, "target": target, "distance": None,
                "text": "not measured" + (f": {why}" if why else "")}
    met = value <= target
    text = (f"met ({f(value)} ≤ {f(target)}{u})" if met
            else f"missed by {f(value - target)}{u} ({f(value)} against ≤ {f(target)}{u})" + (f": {why}" if why else ""))
    return {"met": bool(met), "value": value, "target": target, "distance": value - target, "text": text}


def ordering(values: dict[str, float | None], chain: list[tuple[str, str, str]]) -> dict:
    """A chain of comparisons such as [("tet4_ianp", "<=", "tet4_anp"), ("tet4_anp", "<", "tet4")]:
    holds or not, and which link fails."""
    ops = {"<=": lambda a, b: a <= b, "<": lambda a, b: a < b}
    links = []
    for a, op, b in chain:
        va, vb = values.get(a), values.get(b)
        ok = None if va is None or vb is None else bool(ops[op](va, vb))
        links.append({"a": a, "op": op, "b": b, "holds": ok, "a_value": va, "b_value": vb})
    held = [lk["holds"] for lk in links]
    holds = None if None in held else all(held)
    text = " ".join([LABEL.get(chain[0][0], chain[0][0])] + [f"{op.replace('<=', '≤')} {LABEL.get(b, b)}" for _, op, b in chain])
    failed = [lk for lk in links if lk["holds"] is False]
    word = "not measured" if holds is None else ("holds" if holds else "does not hold: " + "; ".join(
        f"{LABEL.get(lk['a'], lk['a'])} {lk['a_value']:.3g} against {LABEL.get(lk['b'], lk['b'])} {lk['b_value']:.3g}" for lk in failed))
    return {"holds": holds, "links": links, "text": f"{text}: {word}"}


def kernel_bench(formulations: list[str], cells: int = 16, steps: int = 50, repeats: int = 3) -> dict:
    """``tled bench`` of the formulations on one n³ block, one thread, interleaved in one process:
    ns per element-step of the TLED step and of the DR iteration, and the ratio to the first
    formulation. {"error": ...} if the bench could not run."""
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "bench.json"
        try:
            p = H.tled_cmd("bench", "--formulation", ",".join(formulations), "--cells", str(cells), "--threads", "1",
                           "--steps", str(steps), "--repeats", str(repeats), "--json", str(out))
        except (OSError, subprocess.SubprocessError) as e:
            return {"error": str(e)}
        if p.returncode != 0 or not out.exists():
            return {"error": p.stderr.strip()[-400:]}
        b = json.loads(out.read_text())
    rows = {r["formulation"]: {"tled_step_ns": r.get("tled_step_ns_per_element_step"), "dr_iteration_ns": r.get("dr_iteration_ns_per_element_step"),
                               "elements": r.get("elements")} for r in b["rows"]}
    base = rows.get(formulations[0], {})
    for r in rows.values():
        for k in ("tled_step_ns", "dr_iteration_ns"):
            r[k.replace("_ns", "_ratio")] = r[k] / base[k] if r.get(k) and base.get(k) else None
    return {"cells": cells, "steps": steps, "repeats": repeats, "statistic": b.get("statistic"),
            "load_average_1min": b.get("load_average_1min"), "date": b.get("date"), "rows": rows, "base": formulations[0]}


def bench_markdown(bench: dict, target_of: str | None = None, target: float = COST_TARGET) -> list[str]:
    """The bench as a table, with the cost target of `target_of` (ratio of its TLED step and DR
    iteration to the base formulation)."""
    if "error" in bench:
        return [f"Kernel benchmark: `tled bench` failed ({bench['error']}).\n"]
    la = bench.get("load_average_1min") or {}
    L = [f"Cost side by side: `tled bench --cells {bench['cells']} --threads 1` ({bench['cells']}³ block, median of "
         f"{bench['repeats']} × {bench['steps']} steps, one process, the formulations interleaved; 1-min load average "
         f"{la.get('before', '—')} before, {la.get('after', '—')} after: the machine is shared, so compare the ratios).\n",
         *R.table_head(f"| element | TLED step [ns/element-step] | × {LABEL.get(bench['base'], bench['base'])} | DR iteration [ns/element-iteration] | × |")]
    for f, r in bench["rows"].items():
        L.append(f"| {LABEL.get(f, f)} | {R.fmt(r['tled_step_ns'], '{:.0f}')} | {R.fmt(r['tled_step_ratio'], '{:.2f}')} | "
                 f"{R.fmt(r['dr_iteration_ns'], '{:.0f}')} | {R.fmt(r['dr_iteration_ratio'], '{:.2f}')} |")
    if target_of and target_of in bench["rows"]:
        r = bench["rows"][target_of]
        worst = max((v for v in (r["tled_step_ratio"], r["dr_iteration_ratio"]) if v is not None), default=None)
        v = verdict(worst, target, "×", "{:.2f}", why="the stabilisation's per-element work")
        L.append(f"\nTarget: {LABEL.get(target_of, target_of)} ≤ {target:g}× {LABEL.get(bench['base'], bench['base'])} per element-step "
                 f"(the larger of the two ratios): **{v['text']}**.\n")
    else:
        L.append("")
    return L


def mm_row(f: str, r: dict, ref_u, vs_oracle, targets: dict) -> dict:
    """One row of a hex case's element table in mm (ellipsoid, skull): the errors `vs_oracle(u, ref_u)`
    returns (a dict with max_mm and mean_mm), the cost, and the targets {key: value in mm}."""
    e = {"formulation": f, "status": status(r), **cost(r), "first_attempt": r.get("first_attempt")}
    why = "" if e["status"] == "converged" else f"the run {e['status']}"
    if "u" in r:
        e["vs_q1p0"] = vs_oracle(r["u"], ref_u)
        e["hourglass_energy_share"] = r["summary"].get("hourglass_energy_share")
        share = e["hourglass_energy_share"] or 0.0
        if share > 0.05 and not why:
            why = f"the hourglass control holds {share:.0%} of the strain energy (κ_HG (λ + 2μ) ≈ 52 μ κ_HG at ν = 0.49)"
        elif f == "hex8_ps" and not why:
            why = PS_REASON
    else:
        e["diagnosis"] = diagnosis(r)[:300]
    ok = "vs_q1p0" in e and e["status"] == "converged"
    e["targets"] = {k: verdict(e["vs_q1p0"][k] if ok else None, t, "mm", "{:.3g}", why=why) for k, t in targets.items()}
    return e


def mm_markdown(table: dict, targets: dict, oracle_name: str = "Q1/P0") -> list[str]:
    """The table of :func:`mm_row` rows."""
    names = {"max_mm": "max", "mean_mm": "mean"}
    tcols = [f"target {names[k]} ≤ {t:g} mm" for k, t in targets.items()]
    L = R.table_head(f"| element | status | vs {oracle_name} max [mm] | mean [mm] | " + " | ".join(tcols) + " | iterations | wall [s] | "
                     "ns/element-iteration | × hex8_ui | note |")
    base = (table.get("hex8_ui") or {}).get("ns_per_element_step")
    for f, e in table.items():
        v = e.get("vs_q1p0")
        ns = e.get("ns_per_element_step")
        ratio = ns / base if ns and base else None
        note = "; ".join(x for x in (first_attempt_note(e), e.get("diagnosis", "")) if x)
        L.append(f"| {LABEL[f]} | {e['status']} | {R.fmt(v and v['max_mm'], '{:.3f}')} | {R.fmt(v and v['mean_mm'], '{:.4f}')} | "
                 + " | ".join(e["targets"][k]["text"] for k in targets) + f" | {R.fmt(e['steps'], '{}')} | "
                 f"{R.fmt(e['wall_seconds'], '{:.2f}')} | {R.fmt(ns, '{:.0f}')} | {R.fmt(ratio, '{:.2f}')} | {note} |")
    L.append("\n× hex8_ui: the runs' own ns per element-iteration (one after the other on a shared machine); the benchmark "
             "side by side is in `reports/column.md`.\n")
    return L


def first_attempt_note(run: dict) -> str:
    """The table cell text of a retried run (module docs), or ""."""
    fa = run.get("first_attempt")
    if not fa:
        return ""
    ov = ", ".join(f"{k} = {v}" for k, v in fa["retry_overrides"].items())
    return f"with the case's settings {fa['status']} ({fa['diagnosis'][:160]}); this row: {ov}"
