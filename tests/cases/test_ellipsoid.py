"""The ellipsoid indentation by adaptive DR against its oracle (FEniCSx Q1/P0 on the same mesh),
on the coarse mesh (275 hex8) so that the oracle is cheap enough for CI.

Thresholds are the measured figures (reports/ellipsoid.md, coarse mesh) plus about 25 %:
- κ_HG = 0.075 (the spec's value, the case's base): 3.8 mm max nodal difference; the hourglass
  control, whose stiffness scales with λ + 2μ ≈ 52 μ at ν = 0.49, makes the model too stiff;
- κ_HG = 0.005: 0.62 mm max, 0.11 mm mean, top reaction within 1 % of the oracle's.
"""
import numpy as np
import pytest

from scripts import harness as H

CASE = H.ROOT / "cases" / "ellipsoid" / "case.toml"


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    d = tmp_path_factory.mktemp("ellipsoid_coarse")
    H.export_mesh(CASE, "coarse", d)
    oracle = H.run_oracle(d, "q1p0")
    runs = {}
    for scene in ("coarse", "coarse_kappa_0p005"):
        r = H.run_solver(CASE, scene, d / scene)
        assert r["ok"], r["stderr"]
        assert r["summary"]["status"] == "converged"
        runs[scene] = r
    return oracle, runs


def diff(run, oracle):
    return np.linalg.norm(run["u"] - oracle["u"], axis=1)


def test_coarse_dr_against_q1p0_oracle_spec_kappa(coarse):
    oracle, runs = coarse
    d = diff(runs["coarse"], oracle)
    assert d.max() < 4.8e-3, d.max()
    assert d.mean() < 1.45e-3, d.mean()


def test_coarse_dr_against_q1p0_oracle_soft_hourglass_control(coarse):
    oracle, runs = coarse
    r = runs["coarse_kappa_0p005"]
    d = diff(r, oracle)
    assert d.max() < 0.8e-3, d.max()
    assert d.mean() < 0.14e-3, d.mean()
    top = np.array(r["summary"]["reaction_forces"]["top"])
    ro = np.array(oracle["reaction_forces"]["top"])
    assert abs(top[2] - ro[2]) < 0.03 * abs(ro[2]), (top, ro)
    # softer hourglass control is closer to the u–p solution here
    assert d.max() < 0.5 * diff(runs["coarse"], oracle).max()


def test_reactions_balance_and_estimate_is_below_tolerance(coarse):
    _, runs = coarse
    for r in runs.values():
        s = r["summary"]
        top, bottom = np.array(s["reaction_forces"]["top"]), np.array(s["reaction_forces"]["bottom"])
        # free-node residual of a DR state converged to ε in displacement: ~0.1 % of the reaction
        assert np.linalg.norm(top + bottom) < 5e-3 * np.linalg.norm(top)
        assert s["final_error_estimate"] < s["tolerance"]
