"""The column case against its oracle (FEniCSx Q1/P0 on the same mesh), end to end through the
CLI: `tled mesh` → oracle → `tled run` → nodal comparison.

Threshold for the tension scene (the primary accuracy check): max relative nodal error below 1.5 %.
Why: the reference reports 1.4 % for this case against a hybrid u–p element; we measure 1.29 %
(reports/column.md). The difference is discretisation (one-point hex with hourglass control vs
Q1/P0), deterministic, so a regression that moves it by a tenth of its size fails this test.
"""
from pathlib import Path

import numpy as np
import pytest

from scripts import harness as H

CASE = H.ROOT / "cases" / "column" / "case.toml"


@pytest.fixture(scope="module")
def tension(tmp_path_factory):
    d = tmp_path_factory.mktemp("column_tension")
    H.export_mesh(CASE, "tension", d)
    oracle = H.run_oracle(d, "q1p0")
    run = H.run_solver(CASE, "tension", d / "tled")
    assert run["ok"], run["stderr"]
    return d, oracle, run


def test_tension_max_relative_error_below_1_5_percent(tension):
    d, oracle, run = tension
    e = H.nodal_errors(run["u"], oracle["u"], H.imposed_magnitude(d))
    assert H.imposed_magnitude(d) == pytest.approx(np.hypot(0.5, 0.3))
    assert e["max_rel"] < 0.015, e
    assert e["mean_rel"] < 0.006, e


def test_tension_reaction_force_within_3_percent_of_oracle(tension):
    _, oracle, run = tension
    r = np.array(run["summary"]["reaction_forces"]["top"])
    ro = np.array(oracle["reaction_forces"]["top"])
    assert np.linalg.norm(r - ro) < 0.03 * np.linalg.norm(ro), (r, ro)
    # equilibrium: the bottom reaction balances the top one at rest
    rb = np.array(run["summary"]["reaction_forces"]["bottom"])
    assert np.linalg.norm(r + rb) < 1e-6 * np.linalg.norm(r)


def test_without_hourglass_control_the_column_visibly_hourglasses(tension):
    d, oracle, run = tension
    nohg = H.run_solver(CASE, "tension_nohg", d / "tled_nohg")
    assert nohg["ok"], nohg["stderr"]
    e_hg = H.nodal_errors(run["u"], oracle["u"], 1.0)["max_m"]
    e_nohg = H.nodal_errors(nohg["u"], oracle["u"], 1.0)["max_m"]
    assert e_nohg > 5 * e_hg, (e_nohg, e_hg)
    # the zig-zag: out-of-plane displacement that the symmetric problem does not have
    assert np.abs(nohg["u"][:, 1]).max() > 0.02
    assert nohg["summary"]["hourglass_energy_share"] == 0.0
    assert 0 < run["summary"]["hourglass_energy_share"] < 0.1


def test_damped_tled_scene_reaches_the_dr_state_at_rest(tension, tmp_path):
    """The base case runs adaptive DR; scene `tled` (damped dynamics to rest) must end in the same
    static state: max nodal difference below 1e-5 of the imposed 0.58 m (measured: about 1e-6 of
    it), and at rest (KE/SE below 1e-8)."""
    d, _, run = tension
    assert run["summary"]["solver"] == "dr" and run["summary"]["converged"]
    tled = H.run_solver(CASE, "tled", tmp_path / "tled")
    assert tled["ok"], tled["stderr"]
    s = tled["summary"]
    assert s["solver"] == "tled" and s["final_kinetic_energy"] < 1e-8 * s["final_strain_energy"], s
    diff = np.linalg.norm(tled["u"] - run["u"], axis=1).max()
    assert diff < 1e-5 * H.imposed_magnitude(d), diff
