"""The bi-material cylinder (docs/algorithms.md §7, case 2) on the coarse meshes, end to end through the
CLI: `tled mesh` → `tled run` for Hexa, Tet4, ANP, IANP → comparison at the tet mesh's surface
nodes (Hexa's trilinear interpolant, scripts/meshinterp.py), and the FEniCSx Q1/P0 oracle on the
coarse hex mesh.

What is asserted, and why:
- the reference's finding, error ordering IANP ≤ ANP ≤ Tet4 against Hexa, and the same ordering
  against the Q1/P0 oracle (interpolated the same way): strictly for the mean surface-node
  difference and for the max and mean over the surface nodes near the material interfaces
  (within 12.5 mm of z = 0.05, 0.10, 0.15 m, where ANP and IANP differ). The max over all surface
  nodes lies near the clamped base in the bottom soft section, away from any interface, where ANP
  and IANP are the same element (one material): there they tie (coarse 3.24 vs 3.26 mm, medium
  2.22 vs 2.22 mm, reports/cylinder.md), so only IANP ≤ 1.02 · ANP < Tet4 is asserted for it;
- Hexa agrees with Q1/P0 on its own mesh far better than any tet does (same discretisation up to
  the mean-dilatation detail and the dynamic run to rest);
- each run (adaptive DR, the case's default) converges, and ends in equilibrium (bottom reaction
  balances the displaced face's to 1e-3); the damped-TLED scene `tled` reaches the same static
  state as DR on the same mesh (max nodal difference below 1e-3 of max |u|: what TLED has left is
  the slow creep of the overdamped lowest mode) and ends at rest (KE/SE < 1e-6).
Figures at this level are in reports/cylinder.md (level "coarse").
"""
import numpy as np
import pytest

from scripts import harness as H
from scripts import meshinterp as MI

CASE = H.ROOT / "cases" / "cylinder" / "case.toml"
SCENES = {"hexa": "hexa_coarse", "tet4": "tet4_coarse", "anp": "anp_coarse", "ianp": "ianp_coarse"}


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    import meshio

    base = tmp_path_factory.mktemp("cylinder_coarse")
    out = {}
    for el, scene in SCENES.items():
        d = base / scene
        H.export_mesh(CASE, scene, d)
        run = H.run_solver(CASE, scene, d / "tled")
        assert run["ok"], run["stderr"]
        m = meshio.read(d / "mesh.vtu")
        out[el] = {"dir": d, "run": run, "X": np.asarray(m.points), "C": np.asarray(m.cells[0].data)}
    out["hexa"]["oracle"] = H.run_oracle(out["hexa"]["dir"], "q1p0", ["--increments", "10"])
    tet = out["tet4"]
    surf = MI.surface_nodes(tet["C"])
    interp = MI.HexInterpolant(out["hexa"]["X"], out["hexa"]["C"])
    out["surf"] = surf
    out["u_hexa"], _ = interp(out["hexa"]["run"]["u"], tet["X"][surf])
    out["u_q1p0"], _ = interp(out["hexa"]["oracle"]["u"], tet["X"][surf])
    return out


def errors(coarse, ref_key):
    """{element: (max, mean, max near interfaces, mean near interfaces)} in mm."""
    surf = coarse["surf"]
    z = coarse["tet4"]["X"][surf, 2]
    near = np.min(np.abs(z[:, None] - np.array([0.05, 0.10, 0.15])[None, :]), axis=1) <= 0.0125
    out = {}
    for el in ("tet4", "anp", "ianp"):
        d = np.linalg.norm(coarse[el]["run"]["u"][surf] - coarse[ref_key], axis=1) * 1e3
        out[el] = (d.max(), d.mean(), d[near].max(), d[near].mean())
    return out


def assert_ordering(e):
    for k in (1, 2, 3):  # mean; max and mean near the interfaces
        assert e["ianp"][k] < e["anp"][k] < e["tet4"][k], (k, e)
    assert e["ianp"][0] <= 1.02 * e["anp"][0] and e["anp"][0] < e["tet4"][0], e


def test_error_ordering_against_hexa(coarse):
    e = errors(coarse, "u_hexa")
    assert_ordering(e)
    assert e["tet4"][0] > 1.0, e  # the comparison is not vacuous (coarse: Tet4 about 4 mm)


def test_error_ordering_against_q1p0_oracle(coarse):
    e = errors(coarse, "u_q1p0")
    assert_ordering(e)
    hexa = coarse["hexa"]
    e_hexa = np.linalg.norm(hexa["run"]["u"] - hexa["oracle"]["u"], axis=1).max() * 1e3
    assert e_hexa < 0.1 * e["ianp"][0], (e_hexa, e)  # Hexa ≈ Q1/P0 on its own mesh (coarse: 0.01 mm)


def test_runs_converge_and_end_in_equilibrium(coarse):
    for el in SCENES:
        s = coarse[el]["run"]["summary"]
        assert s["solver"] == "dr" and s["converged"] and s["status"] == "converged", (el, s["status"])
        assert s["final_error_estimate"] < s["tolerance"], (el, s["final_error_estimate"])
        top, bottom = np.array(s["reaction_forces"]["top_half"]), np.array(s["reaction_forces"]["bottom"])
        assert np.linalg.norm(top + bottom) < 1e-3 * np.linalg.norm(top), (el, top, bottom)
        assert top[2] < 0 and top[1] > 0, (el, top)  # pushed down and sideways (+y): the support pulls back


def test_damped_tled_scene_reaches_the_dr_state_at_rest(coarse, tmp_path):
    hexa = coarse["hexa"]
    run = H.run_solver(CASE, "tled", tmp_path / "tled")
    assert run["ok"], run["stderr"]
    s = run["summary"]
    assert s["solver"] == "tled" and s["final_kinetic_energy"] < 1e-6 * s["final_strain_energy"], s["final_kinetic_energy"]
    # the same mesh as the DR base case (hexa_coarse): same nodes, same static state
    d = np.linalg.norm(run["u"] - hexa["run"]["u"], axis=1).max()
    assert d < 1e-3 * np.abs(hexa["run"]["u"]).max(), d
    top, bottom = np.array(s["reaction_forces"]["top_half"]), np.array(s["reaction_forces"]["bottom"])
    # at rest up to the slow creep of the overdamped lowest mode (α = 50 /s): the damping force
    # α m v of what is left (KE/SE ≈ 1e-9, m = 1.57 kg) is about 1e-3 N, 2e-4 of the reaction
    assert np.linalg.norm(top + bottom) < 1e-3 * np.linalg.norm(top), (top, bottom)


def test_hex_interpolant_reproduces_linear_fields_at_the_tet_surface_nodes():
    """The cross-mesh comparison is exact for fields the hex mesh represents exactly (linear ones),
    also at tet nodes on the curved surface slightly outside the faceted hex surface."""
    import meshio

    meshes = H.ROOT / "cases" / "cylinder" / "meshes"
    h, t = meshio.read(meshes / "hex_coarse.vtu"), meshio.read(meshes / "tet_coarse.vtu")
    interp = MI.HexInterpolant(h.points, h.cells[0].data)
    surf = MI.surface_nodes(t.cells[0].data)
    f = lambda p: np.column_stack([2 * p[:, 0] + p[:, 1], p[:, 2] - 0.5 * p[:, 0], 3 * p[:, 0] - p[:, 1] + p[:, 2]])
    v, outside = interp(f(h.points), t.points[surf])
    assert np.abs(v - f(t.points[surf])).max() < 1e-12
    assert 0 < outside.max() < 0.5  # some nodes are outside (curved surface), none far
    # every node of the coarse meshes: 16 × 4 + … — sizes as documented in make_cylinder_meshes.py
    assert (len(h.points), len(h.cells[0].data)) == (969, 768)
