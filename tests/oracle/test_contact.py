"""Frictionless contact against an analytic ellipsoid (fenicsx_up with a `contact` block).

Known answer: a 0.1 m cube on rollers (x = 0 face held in x, y = 0 face in y) lies a gap g above a
rigid "plane" (an ellipsoid with semi-axes 1000 × 1000 × 1 m whose pole is the plane z = −g: over
the 0.1 m face it deviates from a plane by c x²/(2a²) = 5e-9 m), and its top face is pushed down
by g + s L (z only). Frictionless contact on the bottom face gives homogeneous uniaxial
compression with stretch 1 − s, shifted down by g: the closed form of test_uniaxial.nh_uniaxial,
the contact pressure P11 (first Piola-Kirchhoff: the nodal rule integrates over the reference
area). The body lies outside the ellipsoid (side "outside"), or inside a flipped one (side
"inside", its lower pole at z = −g).
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from make_problem import box_hex, ellipsoid_contact_block, neo_hookean, nodes_where
from problem_io import ProblemError, read_problem, write_problem
from test_uniaxial import nh_uniaxial

pytestmark = pytest.mark.filterwarnings("ignore:Number of integration points per cell")

L, G, S = 0.1, 0.005, 0.1          # cube size, initial gap, compressive strain
E, NU = 3000.0, 0.45


def plane_master(side):
    if side == "outside":                       # the body above an ellipsoid whose top pole is z = -G
        return (0.0, 0.0, -G - 1.0), (1000.0, 1000.0, 1.0)
    return (0.0, 0.0, 1.0 - G), (1000.0, 1000.0, 1.0)   # inside an ellipsoid whose bottom pole is z = -G


def write_block_on_plane(path, side="outside", top=-(G + S * L), n=(2, 2, 2), gap=G):
    pts, cells = box_hex((0.0, 0.0, 0.0), (L, L, L), n)
    sets = {"x0": nodes_where(pts, 0, 0.0), "y0": nodes_where(pts, 1, 0.0), "top": nodes_where(pts, 2, L),
            "bottom": nodes_where(pts, 2, 0.0)}
    c, a = plane_master(side)
    c = (c[0], c[1], c[2] + G - gap)
    write_problem(path, pts, cells, "hexahedron",
                  element_sets=[{"name": "t", "index": 0, "formulation": "hex8_ui", "material": neo_hookean(E, NU)}],
                  node_sets=sets,
                  boundary_conditions=[{"kind": "fixed", "set": "x0", "dofs": [0]},
                                       {"kind": "fixed", "set": "y0", "dofs": [1]},
                                       {"kind": "displacement", "set": "top", "dofs": [2], "value": [0.0, 0.0, top]}],
                  loaded_sets=["top"], extra={"contact": ellipsoid_contact_block(c, a, side=side, slave_set="bottom")})
    return pts, sets


@pytest.mark.parametrize("side", ["outside", "inside"])
def test_block_on_plane_augmented_lagrangian_is_exact(tmp_path, solve, side):
    pts, sets = write_block_on_plane(tmp_path / "p", side)
    res, u, _ = solve(tmp_path / "p", "q1p0", contact_penalty=1e6, al_updates=8, al_tol=1e-9)
    l2, P11 = nh_uniaxial(1 - S, E, NU)
    c = res["contact"]
    assert c["max_penetration_m"] <= 1e-9
    assert c["nodes_in_contact"] == len(sets["bottom"]) == c["num_slave_nodes"]
    # homogeneous compression, shifted down by the gap: every node to 1e-5 of the compression
    # (the "plane" is an ellipsoid: 5e-9 m sag and 1e-7 rad normal tilt over the face; the
    # penalty-only error would be 3e-4 m)
    exact = pts * (np.array([l2, l2, 1 - S]) - 1) + np.array([0.0, 0.0, -G])
    assert np.abs(u - exact).max() <= 1e-5 * S * L
    # contact force on the body = -P11 A0 (upward), balancing the top reaction
    F = np.array(c["contact_force_resultant_N"])
    assert F[2] == pytest.approx(-P11 * L * L, rel=1e-5)
    assert np.abs(F[:2]).max() < 1e-6 * abs(F[2])
    assert res["reaction_forces"]["top"][2] == pytest.approx(P11 * L * L, rel=1e-5)
    assert c["contact_area_reference_m2"] == pytest.approx(L * L, rel=1e-12)


def test_penalty_penetration_is_pressure_over_k(tmp_path, solve):
    """Without AL updates the penetration is the contact pressure over k (uniform on the face),
    and so shrinks about tenfold when k grows tenfold."""
    write_block_on_plane(tmp_path / "p")
    _, P11 = nh_uniaxial(1 - S, E, NU)
    pens = []
    for k in (1e5, 1e6):
        res, u, _ = solve(tmp_path / "p", "q1p0", contact_penalty=k, al_updates=0)
        c = res["contact"]
        assert c["al_updates"] == 0
        pen = c["max_penetration_m"]
        # the strain is prescribed between the top and the penetrated bottom: P11 at (1 - S + pen/L)
        _, P = nh_uniaxial(1 - S + pen / L, E, NU)
        assert pen * k == pytest.approx(-P, rel=1e-4)
        assert c["mean_penetration_active_m"] == pytest.approx(pen, rel=1e-6)
        pens.append(pen)
    # ~tenfold smaller: less penetration means more compression, hence a higher pressure (0.132 measured)
    assert pens[1] < 0.15 * pens[0]
    assert pens[0] > 1e-4   # the test has teeth: a penetration that is not negligible at k = 1e5


def test_body_that_never_touches(tmp_path, solve):
    """Gap larger than the motion: no contact, zero contact force, and the solution is the one
    without a contact block (a free translation of the roller-supported cube)."""
    write_block_on_plane(tmp_path / "p", top=-0.004, gap=0.01)
    res, u, _ = solve(tmp_path / "p", "q1p0")
    c = res["contact"]
    assert c["nodes_in_contact"] == 0 and c["max_penetration_m"] == 0.0
    assert np.abs(c["contact_force_resultant_N"]).max() == 0.0
    assert c["min_gap_m"] == pytest.approx(0.006, rel=1e-6)
    assert np.abs(u[:, 2] + 0.004).max() < 1e-12 and np.abs(u[:, :2]).max() < 1e-12


def test_contact_block_validation(tmp_path):
    write_block_on_plane(tmp_path / "p")
    path = tmp_path / "p" / "mesh.json"
    meta = json.loads(path.read_text())
    for change, match in [({"slave_set": "nope"}, "slave_set"),
                          ({"side": "above"}, "side"),
                          ({"open": True}, "open"),
                          ({"master": {"type": "stl", "file": "skull.stl"}}, "master.type"),
                          ({"master": {"type": "ellipsoid", "center": [0, 0], "semi_axes": [1, 1, 1]}}, "center"),
                          ({"master": {"type": "ellipsoid", "center": [0, 0, 0], "semi_axes": [1, -1, 1]}}, "semi_axes")]:
        bad = json.loads(json.dumps(meta))
        bad["contact"].update(change)
        path.write_text(json.dumps(bad))
        with pytest.raises(ProblemError, match=match):
            read_problem(str(tmp_path / "p"))


def test_contact_with_a_cold_jit_cache(tmp_path):
    """The CLI with an empty FFCx/dolfinx JIT cache (XDG_CACHE_HOME: a fresh directory), so every
    element and form is compiled in the process: the contact residual must take the internal
    residual's own test function (a second ufl.TestFunction of the mixed space was refused there
    with "Found different Arguments with same number and part"; the first main job on a fresh
    machine failed so). The answer is checked against the closed form, as in the AL test above."""
    pts, sets = write_block_on_plane(tmp_path / "p")
    script = os.path.join(os.path.dirname(__file__), "..", "..", "oracles", "fenicsx_up.py")
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "cache"))
    p = subprocess.run([sys.executable, script, str(tmp_path / "p"), "--element", "q1p0", "--increments", "4",
                        "--contact-penalty", "1e6", "--al-updates", "8", "--al-tol", "1e-9", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=600, env=env)
    assert p.returncode == 0, p.stderr[-3000:]
    assert any((tmp_path / "cache").rglob("*.so")), "the JIT cache was not where XDG_CACHE_HOME points"
    r = json.load(open(tmp_path / "o" / "result.json"))
    u = np.load(tmp_path / "o" / "displacement.npy")
    l2, _ = nh_uniaxial(1 - S, E, NU)
    exact = pts * (np.array([l2, l2, 1 - S]) - 1) + np.array([0.0, 0.0, -G])
    assert r["contact"]["nodes_in_contact"] == len(sets["bottom"])
    assert np.abs(u - exact).max() <= 1e-5 * S * L
