"""The ellipsoid-in-skull contact case by TLED dynamic relaxation against its oracle (FEniCSx Q1/P0
with frictionless contact on the analytic skull, same mesh), on the coarse scene so that the
oracle is cheap enough for CI (~275 hex8: about 20 s of oracle and a few seconds of DR).

Thresholds: see MAX_MM / MEAN_MM below (the measured coarse-scene figures plus a margin; the
report, reports/skull_contact.md, has the same figures for every mesh).
"""
import json

import numpy as np
import pytest

import harness as H

CASE = H.ROOT / "cases" / "skull_contact" / "case.toml"

pytestmark = pytest.mark.skipif(not CASE.exists(), reason="cases/skull_contact/case.toml not present (branch contact)")

# Measured on the coarse scene (see the report's accuracy table); thresholds = measured + ~25 %.
# Until measured these are the figure scaled to the coarse mesh and are stated as such in
# the lead's report. A DR run without contact enforcement (the brain translating through the
# skull: the solver before contact was wired) differs from this oracle by 29.4 mm max, 25.0 mm
# mean (measured 2026-12-12), so both thresholds can fail.
MAX_MM = 3.0
MEAN_MM = 0.6


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    d = tmp_path_factory.mktemp("skull_coarse")
    H.export_mesh(CASE, "coarse", d)
    oracle = H.run_oracle(d, "q1p0", ["--contact-penalty", "1e7", "--al-updates", "4"])
    run = H.run_solver(CASE, "coarse", d / "tled")
    assert run["ok"], run.get("failure") or run["stderr"]
    return d, oracle, run


def test_coarse_dr_against_contact_oracle(coarse):
    _, oracle, run = coarse
    d = np.linalg.norm(run["u"] - oracle["u"], axis=1) * 1e3
    assert d.max() < MAX_MM, d.max()
    assert d.mean() < MEAN_MM, d.mean()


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


def test_tled_nodes_stay_outside_the_analytic_skull(coarse):
    """TLED nodes are projected onto the triangulated skull, whose triangles lie inside the
    analytic ellipsoid: no node may be further outside it than the projection tolerance."""
    d, _, run = coarse
    import meshio
    from report_skull_contact import gap
    prob = json.loads((d / "mesh.json").read_text())
    X = meshio.read(d / "mesh.vtu").points
    slave = np.array(prob["node_sets"][prob["contact"]["slave_set"]])
    phi = gap(X[slave] + run["u"][slave], prob["contact"])
    assert phi.min() > -max(1e-5, 10 * prob["contact"].get("tolerance", 1e-6)), phi.min()
