"""The ellipsoid-in-skull contact case by TLED dynamic relaxation against its oracle (FEniCSx Q1/P0
with frictionless contact on the analytic skull, same mesh), on the coarse scene (275 hex8) so
that the oracle is cheap enough for CI (about 40 s of oracle, under a second of DR per run).

Thresholds are the measured coarse-scene figures (2026-12-12, reports/skull_contact.md has the
same figures for every mesh) plus about 25 %:
- κ_HG = 0.075 (the spec's value, the case's): 8.75 mm max, 1.96 mm mean nodal difference, patch
  reaction 6.96 N against the oracle's 3.90 N (the hourglass control over-stiffens this coarse
  mesh, as on the indentation case);
- κ_HG = 0.005: 1.91 mm max, 0.18 mm mean, reaction 3.81 N (2.4 % below the oracle);
- both: 76 nodes in contact, the oracle's 76.
A DR run without contact enforcement (the brain translating through the skull: the solver before
contact was wired) differs from this oracle by 29.4 mm max, 25.0 mm mean, so every threshold can
fail.
"""
import json

import numpy as np
import pytest

from scripts import harness as H

CASE = H.ROOT / "cases" / "skull_contact" / "case.toml"

pytestmark = pytest.mark.skipif(not CASE.exists(), reason="cases/skull_contact/case.toml not present (branch contact)")

LIMITS = {"case": (11.0, 2.5), "soft": (2.4, 0.23)}   # max, mean [mm]


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    d = tmp_path_factory.mktemp("skull_coarse")
    H.export_mesh(CASE, "coarse", d)
    from scripts.report_skull_contact import oracle as contact_oracle   # the report's settings (k = 1e7 Pa/m, AL), same cache entry
    oracle = contact_oracle(d)
    runs = {}
    for name, overrides in (("case", None), ("soft", {"solver.hourglass_kappa": 0.005})):
        r = H.run_solver(CASE, "coarse", d / name, overrides=overrides)
        assert r["ok"], r.get("failure") or r["stderr"]
        assert r["summary"]["status"] == "converged"
        runs[name] = r
    return d, oracle, runs


@pytest.mark.parametrize("name", ["case", "soft"])
def test_coarse_dr_against_contact_oracle(coarse, name):
    _, oracle, runs = coarse
    d = np.linalg.norm(runs[name]["u"] - oracle["u"], axis=1) * 1e3
    max_mm, mean_mm = LIMITS[name]
    assert d.max() < max_mm, d.max()
    assert d.mean() < mean_mm, d.mean()
    c = runs[name]["summary"]["contact"]
    assert abs(c["nodes_touching_final"] - oracle["contact"]["nodes_in_contact"]) <= 4, (c, oracle["contact"])


def test_soft_hourglass_reaction_matches_oracle(coarse):
    _, oracle, runs = coarse
    rt = np.array(runs["soft"]["summary"]["reaction_forces"]["patch"])
    ro = np.array(oracle["reaction_forces"]["patch"])
    assert abs(rt[2] - ro[2]) < 0.04 * abs(ro[2]), (rt, ro)


def test_oracle_contact_is_converged_and_balanced(coarse):
    d, oracle, _ = coarse
    c = oracle["contact"]
    prob = json.loads((d / "mesh.json").read_text())
    assert c["nodes_in_contact"] > 0
    assert c["max_penetration_m"] < 1e-6            # AL: penetration of the analytic skull < 1 µm
    # the patch is the only other support: its reaction balances the contact force
    patch = prob["loaded_sets"][0]
    F, R = np.array(c["contact_force_resultant_N"]), np.array(oracle["reaction_forces"][patch])
    assert np.abs(F + R).max() < 1e-6 * np.abs(F).max()


def test_tled_nodes_stay_inside_the_analytic_skull(coarse):
    """TLED nodes are projected onto the triangulated skull, whose triangles lie inside the
    analytic ellipsoid: no node may be further out than the tolerance, and the contact nodes lie
    within the chord error of the analytic surface (measured 0.0002-0.0085 mm; chord error 0.012)."""
    d, _, runs = coarse
    import meshio
    from scripts.report_skull_contact import gap
    prob = json.loads((d / "mesh.json").read_text())
    X = meshio.read(d / "mesh.vtu").points
    slave = np.array(prob["node_sets"][prob["contact"]["slave_set"]])
    chord = prob["contact"]["master"]["max_chord_error"]
    for r in runs.values():
        phi = gap(X[slave] + r["u"][slave], prob["contact"])
        assert phi.min() > -10 * prob["contact"]["tolerance"], phi.min()
        touching = phi < chord + prob["contact"]["tolerance"]
        assert touching.sum() >= 0.9 * r["summary"]["contact"]["nodes_touching_final"]
