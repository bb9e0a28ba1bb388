"""CI regression baselines (tests/baselines/*.json, written only by scripts/make_baselines.py):
each case is re-run and compared (scripts/baselines.py: tolerances and their reasons there); the
cheap oracles are re-solved, the others taken from the baseline if their input hash is unchanged.
The last tests show that an injected regression fails the comparison with a clear message."""
from __future__ import annotations

import copy

import numpy as np
import pytest

from scripts import baselines as B
from scripts import harness as H


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("baselines")


_measured: dict = {}


def measured(name, work):
    if name not in _measured:
        _measured[name] = B.measure(name, work, baseline=B.load(name))
    return _measured[name]


@pytest.mark.parametrize("name", list(B.CASES))
def test_baseline(name, work):
    base = B.load(name)
    cur = measured(name, work)
    fail, notes = B.compare(base, cur)
    for n in notes:
        print(n)
    assert not fail, "\n".join(fail)


def test_injected_regressions_fail(work):
    """The comparison catches a perturbed displacement, a 2× error, a drifted reaction force, a
    changed step (TLED) or iteration (DR) count and a changed oracle input hash, each with a message saying what and how
    to update the baseline."""
    base = B.load("column_tension")
    cur = measured("column_tension", work)
    assert B.compare(base, cur)[0] == []

    # a perturbed displacement field: the solver 10 % further from the oracle everywhere (a
    # regression of the element, say), error recomputed from the perturbed field
    bad = copy.deepcopy({k: v for k, v in cur.items() if not k.startswith("_")})
    u = cur["_u"] + 0.10 * (cur["_u"] - cur["_u_ref"])
    bad["error"] = H.nodal_errors(u, cur["_u_ref"], cur["imposed_magnitude_m"])
    fail, _ = B.compare(base, bad)
    assert any("max error against q1p0 grew" in f and "(1.100×" in f and "scripts.make_baselines column_tension" in f
               for f in fail), fail
    # 3 % further: within the stated 5 % tolerance, passes
    ok = dict(bad, error=H.nodal_errors(cur["_u"] + 0.03 * (cur["_u"] - cur["_u_ref"]), cur["_u_ref"],
                                                cur["imposed_magnitude_m"]))
    assert B.compare(base, ok)[0] == []

    bad = copy.deepcopy(bad)
    bad["error"] = dict(cur["error"], max_m=2 * cur["error"]["max_m"])
    fail, _ = B.compare(base, bad)
    assert any("grew" in f and "2.000×" in f for f in fail), fail

    bad = copy.deepcopy(bad)
    bad["error"] = cur["error"]
    # a drift of 10× the solver type's figure tolerance, and a changed count (TLED: steps, exact;
    # DR: iterations, ±5 %)
    drift = 10 * (B.DR_FIGURE_REL if base["solver"] == "dr" else B.TLED_FIGURE_REL)
    bad["figures"]["reaction_forces"]["top"] = list(np.asarray(base["figures"]["reaction_forces"]["top"]) * (1 + drift))
    if base["solver"] == "dr":
        bad["figures"]["iterations"] = round(1.1 * bad["figures"]["iterations"]) + 3
        count = "DR iterations = "
    else:
        bad["figures"]["steps"] += 1
        count = "steps = "
    fail, _ = B.compare(base, bad)
    assert any("reaction force on 'top'" in f and f"drifted by {drift:.2e}" in f for f in fail), fail
    assert any(count in f for f in fail), fail

    bad = copy.deepcopy(bad)
    bad["oracle"]["input_hash"] = "0" * 16
    fail, _ = B.compare(base, bad)
    assert len(fail) == 1 and "stale" in fail[0] and "rerun `.venv/bin/python -m scripts.make_baselines column_tension`" in fail[0]


def test_stale_stored_oracle_is_detected(work):
    """A stored oracle whose inputs no longer match (here: the baseline's hash altered, as after a
    change of mesh, physics or oracle code) is not used: the measurement marks it stale and the
    comparison fails."""
    base = copy.deepcopy(B.load("cylinder_hexa_coarse"))
    base["oracle"]["input_hash"] = "f" * 16
    rec = B.measure("cylinder_hexa_coarse", work / "stale", baseline=base)
    assert rec["oracle"]["source"] == "stale" and "error" not in rec
    fail, _ = B.compare(base, rec)
    assert fail and "stale" in fail[0]
