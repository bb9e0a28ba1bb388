"""The most informative cells of the stability sweep (reports/stability.md), end to end through the
CLI, on the 64-element block of cases/extreme (a second or less each).

Tolerances: the block's homogeneous state is reproduced exactly by the uniform-gradient hex
(measured 7e-14 relative for TLED, 4e-8 for DR to ε = 1e-7 m at 50 %), so 1e-5 leaves room for
round-off and the DR tolerance while a wrong stress, a wrong closed form or a lost homogeneity fails.
"""
import json

import numpy as np
import pytest

from scripts import harness as H
from scripts import report_stability as R

CASE = H.ROOT / "cases" / "extreme" / "case.toml"


def variant(tmp_path, name, overrides, cli=None):
    return H.run_solver(CASE, None, tmp_path / name, overrides=overrides, cli=cli)


def test_closed_form_reduces_to_linear_elasticity_at_small_strain():
    eps = 1e-5
    cf = R.uniaxial_closed_form(1 - eps, 3000.0, 0.45)
    assert cf["P_axial"] == pytest.approx(-3000.0 * eps, rel=1e-3)
    assert cf["lateral_stretch"] - 1 == pytest.approx(0.45 * eps, rel=1e-3)
    # large strain: lateral stress zero and nearly isochoric at ν = 0.49
    cf = R.uniaxial_closed_form(0.5, 3000.0, 0.49)
    assert abs(R.nh_principal_pk1(0.5, cf["lateral_stretch"], cf["mu"], cf["kappa"])[1]) < 1e-9
    assert 0.98 < cf["J"] < 1.0


@pytest.mark.parametrize("scene", ["compress_50", "dr_50"])
def test_50_percent_compression_matches_the_closed_form(tmp_path, scene):
    r = H.run_solver(CASE, scene, tmp_path / scene)
    assert r["ok"], r["stderr"]
    cf = R.uniaxial_closed_form(0.5, 3000.0, 0.49)
    p = r["summary"]["reaction_forces"]["top"][2] / 0.01
    assert p == pytest.approx(cf["P_axial"], rel=1e-5)
    import meshio

    x = meshio.read(tmp_path / scene / "result.vtu").points
    side = np.isclose(x[:, 0], 0.1)
    s = 1 + r["u"][side, 0] / 0.1
    assert np.allclose(s, cf["lateral_stretch"], rtol=1e-5)
    assert r["summary"]["warnings"] == []


def test_dt_above_the_bound_without_allow_unstable_dt_is_refused(tmp_path):
    r = variant(tmp_path, "refused", {"solver.dt_safety": 1.2})
    assert r["returncode"] == 2
    assert "solver.dt_safety" in r["stderr"] and "allow_unstable_dt" in r["stderr"]


def test_a_diverging_run_stops_with_a_diagnosis(tmp_path):
    r = variant(tmp_path, "diverge", {"solver.dt_safety": 3.0, "solver.allow_unstable_dt": True})
    assert r["returncode"] == 3
    f = json.loads((tmp_path / "diverge" / "failure.json").read_text())
    assert f["status"] == "failed"
    assert "time step too large" in " ".join(f["diagnosis"])
    assert not (tmp_path / "diverge" / "result.vtu").exists()


def test_compression_without_hourglass_control_is_not_silent(tmp_path):
    """κ_HG = 0: the zero-energy modes collapse under compression (the reaction is a third of the
    closed form's); the run finishes but must say so."""
    r = variant(tmp_path, "k0", {"solver.hourglass_kappa": 0.0}, cli=True)  # the CLI's stderr is checked
    assert r["ok"], r["stderr"]
    cf = R.uniaxial_closed_form(0.5, 3000.0, 0.49)
    p = r["summary"]["reaction_forces"]["top"][2] / 0.01
    assert abs(p - cf["P_axial"]) > 0.1 * abs(cf["P_axial"])  # wrong...
    assert any("hourglass control off" in w for w in r["summary"]["warnings"])  # ...and said so
    assert "warning: " in r["stderr"]


def test_mass_scaling_reports_added_mass_and_raises_dt(tmp_path):
    r0 = H.run_solver(CASE, "compress_50", tmp_path / "m1")
    r = variant(tmp_path, "m2", {"solver.mass_scaling": 2.0})
    assert r["ok"], r["stderr"]
    s, s0 = r["summary"], r0["summary"]
    assert s["dt_cr"] == pytest.approx(2 * s0["dt_cr"], rel=1e-12)
    assert s["added_mass"] == pytest.approx(3.0, rel=1e-12)  # 1 kg block, masses × 4
    assert s["total_mass"] == pytest.approx(4.0, rel=1e-12)
    assert s0["added_mass"] == 0.0
