"""scripts/element_table.py (the elements side by side in the case reports) and the reports' pure
functions that use it: targets as met / missed by the measured distance, orderings, the retries
of a failed DR run, the tables; no solver or oracle run."""
import numpy as np

from scripts import element_table as ET
from scripts import report_column as RC
from scripts import report_cylinder as RY


def test_verdict_met_missed_and_not_measured():
    met = ET.verdict(0.53, 0.6, "mm", "{:.2f}")
    assert met["met"] is True and met["text"] == "met (0.53 ≤ 0.60 mm)"
    miss = ET.verdict(2.77, 0.6, "mm", "{:.2f}", why="hourglass control")
    assert miss["met"] is False and abs(miss["distance"] - 2.17) < 1e-12
    assert miss["text"] == "missed by 2.17 mm (2.77 against ≤ 0.60 mm): hourglass control"
    eq = ET.verdict(1.4, 1.4, "%", "{:.2f}")
    assert eq["met"] is True  # the target is inclusive
    none = ET.verdict(None, 1.4, "%", why="the run not converged")
    assert none["met"] is None and none["text"] == "not measured: the run not converged"


def test_ordering_names_the_failing_link():
    vals = {"tet4_ianp": 1.0, "tet4_anp": 1.2, "tet4": 2.0}
    chain = [("tet4_ianp", "<=", "tet4_anp"), ("tet4_anp", "<", "tet4")]
    o = ET.ordering(vals, chain)
    assert o["holds"] is True and o["text"] == "IANP ≤ ANP < Tet4: holds"
    o = ET.ordering({**vals, "tet4_ianp": 1.3}, chain)
    assert o["holds"] is False and "does not hold: IANP 1.3 against ANP 1.2" in o["text"]
    assert [lk["holds"] for lk in o["links"]] == [False, True]
    o = ET.ordering({"tet4_anp": 2.0, "tet4": 2.0, "tet4_ianp": 1.0}, chain)
    assert o["holds"] is False  # strict: ANP equal to Tet4 fails
    assert ET.ordering({"tet4": 1.0}, chain)["holds"] is None


def test_formulation_overrides_every_element_set():
    assert ET.formulation_overrides("hex8_ps") == {"element_sets.0.formulation": "hex8_ps"}
    assert ET.formulation_overrides("tet4_vanp", 2) == {"element_sets.0.formulation": "tet4_vanp",
                                                        "element_sets.1.formulation": "tet4_vanp"}


def test_retry_takes_the_solvers_hint_or_four_times_the_ramp():
    stopped = {"ok": False, "failure": {"diagnosis": [
        "DR stopped at iteration 200 (loading, 40 % applied): element inverted ... (hint: set solver.load_iterations = 2000 (4× the ramp), or ...)"]}}
    assert ET.status(stopped) == "stopped"
    assert ET.retry_overrides(stopped, None) == {"solver.load_iterations": 2000}
    unconverged = {"ok": False, "not_converged": True, "summary": {"solver": "dr", "load_iterations": 500}}
    assert ET.status(unconverged) == "not converged"
    assert ET.retry_overrides(unconverged, None) == {"solver.load_iterations": 2000}
    assert ET.retry_overrides({"ok": True, "summary": {"solver": "dr"}}, None) is None
    other = {"ok": False, "failure": {"diagnosis": ["NaN in the forces"]}}
    assert ET.retry_overrides(other, None) is None
    note = ET.first_attempt_note({"first_attempt": {"status": "stopped", "diagnosis": "element inverted",
                                                    "retry_overrides": {"solver.load_iterations": 2000}}})
    assert "stopped (element inverted)" in note and "solver.load_iterations = 2000" in note
    assert ET.first_attempt_note({}) == ""


def test_cost_reads_dr_iterations_and_tled_steps():
    dr = ET.cost({"summary": {"solver": "dr", "iterations": 10, "steps": None, "ns_per_element_iteration": 700.0, "wall_seconds": 1.0}})
    assert dr["steps"] == 10 and dr["ns_per_element_step"] == 700.0
    tl = ET.cost({"summary": {"solver": "tled", "steps": 99, "ns_per_element_step": 300.0, "wall_seconds": 2.0}})
    assert tl["steps"] == 99 and tl["ns_per_element_step"] == 300.0
    assert ET.cost({"ok": False})["steps"] is None


def run_with(u, ok=True, share=0.0, ns=100.0):
    return {"ok": ok, "u": u, "summary": {"solver": "dr", "iterations": 5, "ns_per_element_iteration": ns, "wall_seconds": 0.5,
                                          "hourglass_energy_share": share}}


def test_mm_rows_and_table_give_the_targets_and_the_reason():
    ref = np.zeros((4, 3))
    u_ui = ref.copy()
    u_ui[0, 2] = 2.77e-3  # 2.77 mm at one node, mean 0.6925 mm
    u_ps = ref.copy()
    u_ps[1, 0] = 0.4e-3

    def vs(u, r):
        d = np.linalg.norm(u - r, axis=1) * 1e3
        return {"max_mm": float(d.max()), "mean_mm": float(d.mean())}

    targets = {"max_mm": 0.6, "mean_mm": 0.025}
    t = {"hex8_ui": ET.mm_row("hex8_ui", run_with(u_ui, share=0.15), ref, vs, targets),
         "hex8_ps": ET.mm_row("hex8_ps", run_with(u_ps, ns=130.0), ref, vs, targets),
         "hex8_full": ET.mm_row("hex8_full", {"ok": False, "stderr": "", "failure": {"diagnosis": ["element inverted"]}}, ref, vs, targets)}
    assert t["hex8_ui"]["targets"]["max_mm"]["met"] is False
    assert "hourglass control holds 15%" in t["hex8_ui"]["targets"]["max_mm"]["text"]
    assert t["hex8_ps"]["targets"]["max_mm"]["met"] is True and t["hex8_ps"]["targets"]["mean_mm"]["met"] is False
    assert t["hex8_ps"]["targets"]["mean_mm"]["text"].endswith(ET.PS_REASON)
    assert t["hex8_full"]["targets"]["max_mm"]["met"] is None and "stopped" in t["hex8_full"]["targets"]["max_mm"]["text"]
    text = "\n".join(ET.mm_markdown(t, targets))
    lines = [ln for ln in text.splitlines() if ln.startswith("|")]
    assert len({ln.count("|") for ln in lines}) == 1  # every row has the header's columns
    assert "| 1.30 |" in text  # hex8_ps's ns per element-iteration against hex8_ui's
    assert "element inverted" in text


def test_bench_markdown_evaluates_the_cost_target_on_the_larger_ratio():
    bench = {"cells": 16, "steps": 50, "repeats": 3, "base": "hex8_ui", "load_average_1min": {"before": 2.0, "after": 2.1},
             "rows": {"hex8_ui": {"tled_step_ns": 700.0, "dr_iteration_ns": 700.0, "tled_step_ratio": 1.0, "dr_iteration_ratio": 1.0},
                      "hex8_ps": {"tled_step_ns": 840.0, "dr_iteration_ns": 1120.0, "tled_step_ratio": 1.2, "dr_iteration_ratio": 1.6}}}
    text = "\n".join(ET.bench_markdown(bench, target_of="hex8_ps"))
    assert "missed by 0.10 × (1.60 against ≤ 1.50 ×)" in text
    bench["rows"]["hex8_ps"]["dr_iteration_ratio"] = 1.3
    assert "met (1.30 ≤ 1.50 ×)" in "\n".join(ET.bench_markdown(bench, target_of="hex8_ps"))
    assert "failed" in "\n".join(ET.bench_markdown({"error": "no binary"}))


def test_column_verdict_needs_convergence_and_the_symmetric_branch():
    e = {"status": "converged", "vs_q1p0": {"max_rel": 0.0214}, "out_of_plane_m": 1e-15, "hourglass_energy_share": 0.44}
    v = RC.element_verdict("compression", e)
    assert v["met"] is False and "missed by 0.74 %" in v["text"] and "hourglass control holds 44%" in v["text"]
    v = RC.element_verdict("compression", {**e, "out_of_plane_m": 0.1})
    assert v["met"] is None and "buckled branch" in v["text"]
    v = RC.element_verdict("tension", {**e, "out_of_plane_m": 0.1, "vs_q1p0": {"max_rel": 0.0015}, "hourglass_energy_share": 0.0})
    assert v["met"] is True  # tension has no branch condition
    assert RC.element_verdict("tension", {"status": "not converged"})["met"] is None
    jobs = RC.element_jobs()
    # hex8_ui of tension and compression is solve_all's own run; compression_sym (held symmetric)
    # runs every element, against the compression scene's oracles
    assert {(s, f) for s, f, _ in jobs} == ({(s, f) for s in ("tension", "compression") for f in ("hex8_ps", "hex8_full")}
                                            | {("compression_sym", f) for f in ("hex8_ui", "hex8_ps", "hex8_full")})
    assert RC.ORACLE_SCENE["compression_sym"] == "compression" and RC.TLED_FALLBACK["compression_sym"] is None


def test_cylinder_targets_and_orderings_near_the_interfaces():
    def el(mx, near_max, near_mean):
        return {"vs_hexa": {"max_mm": mx, "mean_mm": mx / 10}, "vs_hexa_near_interfaces": {"max_mm": near_max, "mean_mm": near_mean}}

    r = {"elements": {"tet4": el(2.25, 2.0, 0.5), "anp": el(1.69, 1.5, 0.4), "ianp": el(1.69, 1.4, 0.45), "vanp": el(1.2, 1.1, 0.3)}}
    T = RY.element_targets(r, "reference")
    assert T["max_vs_hexa"]["ianp"]["met"] is False and "missed by 0.19 mm" in T["max_vs_hexa"]["ianp"]["text"]
    assert T["max_vs_hexa"]["vanp"]["met"] is True
    o = T["ordering_near_interfaces"]
    assert [x["holds"] for x in o["max_mm"]] == [True, True]
    assert [x["holds"] for x in o["mean_mm"]] == [False, True]  # IANP's mean above ANP's
    t2 = RY.element_targets({"elements": {k: v for k, v in r["elements"].items() if k != "vanp"},
                             "failed": {"vanp": {"status": "not converged"}}}, "coarse")
    assert t2["max_vs_hexa"]["vanp"]["met"] is None and "not converged" in t2["max_vs_hexa"]["vanp"]["text"]
    assert "(the target is for the reference size)" in t2["max_vs_hexa"]["ianp"]["text"]
    assert all(lv["vanp"] == lv["tet4"] for lv in RY.LEVELS.values())
    assert RY.OVERRIDES["vanp"] == {"element_sets.0.formulation": "tet4_vanp", "element_sets.1.formulation": "tet4_vanp"}


def test_cylinder_element_table_rows_and_a_failed_vanp():
    def el(mx):
        return {"vs_hexa": {"max_mm": mx, "mean_mm": mx / 10}, "vs_hexa_near_interfaces": {"max_mm": mx, "mean_mm": mx / 5},
                "steps": 4000, "wall_seconds": 8.0, "ns_per_element_step": 400.0}

    rows = {"coarse": {"elements": {"tet4": el(2.2), "anp": el(1.7), "ianp": el(1.6)},
                       "failed": {"vanp": {"status": "not converged", "diagnosis": "iteration limit"}}},
            "reference": {"elements": {"tet4": el(2.25), "anp": el(1.69), "ianp": el(1.69), "vanp": el(1.4)}}}
    text = "\n".join(RY.element_markdown(rows, None))
    table = [ln for ln in text.splitlines() if ln.startswith("|")]
    assert len(table) == 2 + 8 and len({ln.count("|") for ln in table}) == 1
    assert "not converged: iteration limit" in text and "met (1.40 ≤ 1.50 mm)" in text
    assert "IANP ≤ ANP < Tet4: does not hold: IANP 1.69 against ANP 1.69" not in text  # ≤ holds on equality
    assert rows["reference"]["element_targets"]["ordering_near_interfaces"]["max_mm"][0]["holds"] is True
