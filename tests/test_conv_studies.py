"""The job lists of the mesh-convergence / error-vs-time studies (scripts/conv_studies.py): what
the main job runs by default, and the cache entries it shares with the reports."""
from __future__ import annotations

import pytest

from scripts import conv_studies as CS
from scripts import report_skull_contact as SK


def level_key(level, element: str = "q1p0"):
    """A comparable resolution of a level's nodes: n for the column (2n for Q2/Q1, whose nodes are
    h/2 apart), (n_core, n_shell) for the ellipsoids."""
    if isinstance(level, (tuple, list)):
        return tuple(level)
    return (level * (2 if element == "q2q1" else 1),)


@pytest.mark.parametrize("case", ["column", "ellipsoid", "skull_contact"])
def test_each_study_has_four_levels_and_one_untimed_reference_finer_than_all_of_them(case):
    spec = CS.STUDIES[case]()
    refs = [j for j in spec["jobs"] if j.get("reference")]
    assert len(refs) == 1, [j["variant"] for j in refs]
    ref = refs[0]
    assert ref["kind"] == "oracle" and ref.get("timed") is False
    solver_levels = {level_key(j["level"]) for j in spec["jobs"] if j["kind"] == "tled"}
    assert len(solver_levels) >= 4, solver_levels
    # a reference on a solver level would leave that level only its same-mesh error
    assert all(level_key(ref["level"], ref["element"]) > lv for lv in solver_levels), (ref["level"], solver_levels)


def test_references_take_fewer_increments_and_timed_oracle_runs_keep_theirs():
    for case in ("column", "ellipsoid"):
        for j in CS.STUDIES[case]()["jobs"]:
            if j["kind"] != "oracle":
                continue
            inc = j["extra"][j["extra"].index("--increments") + 1]
            assert inc == (CS.REF_INC[1] if j.get("reference") else CS.ORACLE_INC[1]), (case, j["variant"], inc)


def test_the_skull_study_solves_the_contact_oracle_with_the_contact_reports_options():
    spec = CS.STUDIES["skull_contact"]()
    oracles = [j for j in spec["jobs"] if j["kind"] == "oracle"]
    # the same options as report_skull_contact.py: its coarse (5/1) and reference (10/2) solves are
    # the same cache entries, solved once
    assert {tuple(j["extra"]) for j in oracles if not j.get("reference")} == {tuple(SK.oracle_args())}
    ref = next(j for j in oracles if j.get("reference"))
    assert ref["extra"][:len(SK.oracle_args())] == SK.oracle_args()
    levels = {tuple(j["level"]) for j in oracles if not j.get("reference")}
    assert {(5, 1), (10, 2)} <= levels
    # every formulation on every level, at every tolerance
    runs = {(j["formulation"], tuple(j["level"]), j["eps"]) for j in spec["jobs"] if j["kind"] == "tled"}
    assert len(runs) == len(CS.SKULL_FORMS) * len(levels) * len(CS.SKULL_EPS)


def test_the_skull_study_is_submitted_first_and_reported_in_the_studies_order(monkeypatch):
    seen = {}

    def fake_run_jobs(jobs, n_workers=None):
        seen["cases"] = list(dict.fromkeys(j["case"] for j in jobs))
        return [{"job": j} for j in jobs]

    monkeypatch.setattr(CS.S, "run_jobs", fake_run_jobs)
    monkeypatch.setattr(CS, "analyse", lambda spec, res: (spec["case"], {r["job"]["case"] for r in res}))
    out = CS.collect(["column", "skull_contact"])
    assert seen["cases"] == ["skull_contact", "column"]
    assert list(out) == ["column", "skull_contact"]
    assert out["column"] == ("column", {"column"}) and out["skull_contact"] == ("skull_contact", {"skull_contact"})
