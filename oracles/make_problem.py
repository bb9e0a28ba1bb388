"""Small generator of problem directories in the `tled mesh` contract (for tests and checks).

Structured boxes use the same numbering as the Rust generator (solver/src/mesh/generate.rs):
node (i, j, k) has index i + (nx+1)(j + (ny+1) k), cells are numbered x fastest, hex nodes in
VTK order; the tetrahedral variant splits every hex into 6 tets around its 0-6 diagonal.

    python oracles/make_problem.py column --scene tension|compression [--n 3 3 30] [--tet] --out DIR
    python oracles/make_problem.py block --stretch 0.2 --out DIR     (roller uniaxial test block)
    python oracles/make_problem.py contact SRC_DIR [--top -0.04] --out DIR   (skull-contact dev fixture)
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from problem_io import write_problem

TET_SPLIT = np.array([[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6], [0, 5, 1, 6]])


def box_hex(origin, size, n):
    """(points, cells) of a structured n0 x n1 x n2 hex8 box, VTK node order."""
    n0, n1, n2 = n
    nx, ny, nz = n0 + 1, n1 + 1, n2 + 1
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    pts = np.stack([origin[0] + size[0] * i.ravel() / n0,
                    origin[1] + size[1] * j.ravel() / n1,
                    origin[2] + size[2] * k.ravel() / n2], axis=1).astype(np.float64)

    def nid(i, j, k):
        return i + nx * (j + ny * k)
    cells = []
    for kk in range(n2):
        for jj in range(n1):
            for ii in range(n0):
                cells.append([nid(ii, jj, kk), nid(ii + 1, jj, kk), nid(ii + 1, jj + 1, kk), nid(ii, jj + 1, kk),
                              nid(ii, jj, kk + 1), nid(ii + 1, jj, kk + 1), nid(ii + 1, jj + 1, kk + 1),
                              nid(ii, jj + 1, kk + 1)])
    return pts, np.array(cells, dtype=np.int64)


def hex_to_tet(cells):
    return cells[:, TET_SPLIT].reshape(-1, 4)


def nodes_where(points, axis, value, tol=1e-12):
    return np.flatnonzero(np.abs(points[:, axis] - value) <= tol * max(1.0, abs(value)))


def neo_hookean(E, nu, rho=1000.0):
    return {"model": "neo_hookean", "E": float(E), "nu": float(nu), "rho": float(rho)}


def svk(E, nu, rho=1000.0):
    return {"model": "svk", "E": float(E), "nu": float(nu), "rho": float(rho)}


def write_column(out, scene="tension", n=(3, 3, 30), tet=False, E=3000.0, nu=0.49, top=None):
    """The hourglass column: 0.1 x 0.1 x 1 m, bottom z=0 fixed, top z=1 displaced
    (0.5, 0, +0.3) for scene 'tension', (0.5, 0, -0.3) for 'compression'."""
    pts, cells = box_hex((0.0, 0.0, 0.0), (0.1, 0.1, 1.0), n)
    ctype = "hexahedron"
    if tet:
        cells, ctype = hex_to_tet(cells), "tetra"
    if top is None:
        top = [0.5, 0.0, 0.3 if scene == "tension" else -0.3]
    sets = {"bottom": nodes_where(pts, 2, 0.0), "top": nodes_where(pts, 2, 1.0)}
    write_problem(out, pts, cells, ctype,
                  element_sets=[{"name": "tissue", "index": 0,
                                 "formulation": "tet4" if tet else "hex8_hg", "material": neo_hookean(E, nu)}],
                  node_sets=sets,
                  boundary_conditions=[
                      {"kind": "fixed", "set": "bottom", "dofs": [0, 1, 2]},
                      {"kind": "displacement", "set": "top", "dofs": [0, 1, 2], "value": list(map(float, top)),
                       "curve": "smooth345"}],
                  loaded_sets=["top"], case="column", scene=scene)
    return pts, cells


def write_uniaxial_block(out, stretch=0.2, L=0.1, n=(2, 2, 2), material=None, tet=False,
                         perm_nodes=None, perm_cells=None, block=None, element_sets=None):
    """Roller uniaxial test: x=0 face fixed in x, y=0 face in y, z=0 face in z, x=L face
    displaced stretch*L in x (its y, z free). Optional node/cell permutations test the
    input-order bookkeeping."""
    pts, cells = box_hex((0.0, 0.0, 0.0), (L, L, L), n)
    ctype = "hexahedron"
    if tet:
        cells, ctype = hex_to_tet(cells), "tetra"
    if block is None:
        block = np.zeros(len(cells), dtype=np.int32)
    if perm_cells is not None:
        cells, block = cells[perm_cells], np.asarray(block)[perm_cells]
    if perm_nodes is not None:                 # new index of old node a is inv[a]
        inv = np.empty_like(perm_nodes)
        inv[perm_nodes] = np.arange(len(perm_nodes))
        pts, cells = pts[perm_nodes], inv[cells]
    sets = {"x0": nodes_where(pts, 0, 0.0), "y0": nodes_where(pts, 1, 0.0), "z0": nodes_where(pts, 2, 0.0),
            "x1": nodes_where(pts, 0, L)}
    if element_sets is None:
        element_sets = [{"name": "tissue", "index": 0, "formulation": "hex8_hg",
                         "material": material or neo_hookean(3000.0, 0.49)}]
    write_problem(out, pts, cells, ctype, element_sets=element_sets, node_sets=sets,
                  boundary_conditions=[
                      {"kind": "fixed", "set": "x0", "dofs": [0]},
                      {"kind": "fixed", "set": "y0", "dofs": [1]},
                      {"kind": "fixed", "set": "z0", "dofs": [2]},
                      {"kind": "displacement", "set": "x1", "dofs": [0], "value": [stretch * L, 0.0, 0.0],
                       "curve": "smooth345"}],
                  loaded_sets=["x1", "x0"], block=block, case="uniaxial", scene="stretch")
    return pts, cells


HEX_FACES = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]])
TET_FACES = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])


def boundary_faces(cells, cell_type="hexahedron"):
    """Faces (node lists) that belong to exactly one cell."""
    faces = cells[:, HEX_FACES if cell_type == "hexahedron" else TET_FACES].reshape(-1, 4 if cell_type == "hexahedron" else 3)
    key = np.sort(faces, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return faces[cnt[inv.reshape(-1)] == 1]


def boundary_nodes(cells, cell_type="hexahedron"):
    return np.unique(boundary_faces(cells, cell_type))


def ellipsoid_contact_block(center, semi_axes, side="inside", slave_set="surface", tolerance=1e-6):
    """The `contact` block of mesh.json (the agreed interface with the Rust side's `tled mesh`;
    the triangulation fields are absent: the oracle's master is analytic)."""
    return {"slave_set": slave_set, "side": side, "open": False, "tolerance": float(tolerance),
            "master": {"type": "ellipsoid", "center": [float(c) for c in center],
                       "semi_axes": [float(a) for a in semi_axes]}}


def contact_variant(src_dir, out_dir, center=(0.0, 0.0, 0.0), semi_axes=(0.080, 0.065, 0.065), top_value=-0.04,
                    top_set="top", drop_fixed=True, slave_set="surface"):
    """A contact problem from an existing problem directory (e.g. `tled mesh cases/ellipsoid`):
    adds the boundary-node set `surface` and the contact block, drops the fixed supports and sets
    the displacement of `top_set` to (0, 0, top_value). A development/test fixture for the
    oracle's contact (the skull case itself comes from `tled mesh cases/skull_contact`)."""
    import json
    import os
    from problem_io import read_problem
    P = read_problem(str(src_dir))
    meta = json.loads(open(os.path.join(src_dir, "mesh.json")).read())
    sets = {k: v for k, v in P.node_sets.items()}
    sets[slave_set] = boundary_nodes(P.cells, P.cell_type)
    bcs = [bc for bc in meta["boundary_conditions"] if not (drop_fixed and bc["kind"] == "fixed")]
    for bc in bcs:
        if bc["set"] == top_set and bc["kind"] == "displacement":
            bc["value"] = [0.0, 0.0, float(top_value)]
    loaded = [s for s in meta.get("loaded_sets", []) if any(bc["set"] == s for bc in bcs)]
    write_problem(out_dir, P.points, P.cells, P.cell_type, element_sets=meta["element_sets"], node_sets=sets,
                  boundary_conditions=bcs, loaded_sets=loaded, block=P.block, case=meta.get("case", "test") + "_contact",
                  scene=meta.get("scene", "test"), extra={"contact": ellipsoid_contact_block(center, semi_axes,
                                                                                             slave_set=slave_set)})
    return out_dir


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    c = sub.add_parser("column")
    c.add_argument("--scene", choices=["tension", "compression"], default="tension")
    c.add_argument("--n", type=int, nargs=3, default=[3, 3, 30])
    c.add_argument("--tet", action="store_true")
    c.add_argument("--out", required=True)
    b = sub.add_parser("block")
    b.add_argument("--stretch", type=float, default=0.2)
    b.add_argument("--n", type=int, nargs=3, default=[2, 2, 2])
    b.add_argument("--tet", action="store_true")
    b.add_argument("--out", required=True)
    cv = sub.add_parser("contact", help="contact variant of a problem directory (see contact_variant)")
    cv.add_argument("src")
    cv.add_argument("--top", type=float, default=-0.04)
    cv.add_argument("--semi-axes", type=float, nargs=3, default=[0.080, 0.065, 0.065])
    cv.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    if a.what == "column":
        write_column(a.out, a.scene, tuple(a.n), a.tet)
    elif a.what == "contact":
        contact_variant(a.src, a.out, semi_axes=a.semi_axes, top_value=a.top)
    else:
        write_uniaxial_block(a.out, a.stretch, n=tuple(a.n), tet=a.tet)
    print(f"wrote {a.out}/mesh.json, {a.out}/mesh.vtu", file=sys.stderr)


if __name__ == "__main__":
    main()
