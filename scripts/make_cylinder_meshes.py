#!/usr/bin/env python3
"""Meshes of the bi-material cylinder (docs/algorithms.md §7, case 2), reproducibly.

Cylinder: diameter 0.1 m, height 0.2 m, axis z, base at z = 0. Four sections of 0.05 m along the
height, alternating material 1 and material 2 from the bottom (tag 1, 2, 1, 2; cell data `tag`).

- Hex meshes (numpy, no gmsh): an O-grid ("butterfly") cross-section — an n × n centre square
  (half-width SQUARE_FRAC · R) and four ring blocks of n × m quadrilaterals mapping the square's
  sides onto the circle — extruded in `layers` layers. Reference size: n = 10, m = 5, 40 layers:
  300 quads / 321 nodes per section, 13161 nodes / 12000 hexahedra.
- Tet meshes (gmsh OCC): the cylinder fragmented by the section planes z = 0.05, 0.10, 0.15 and by
  the plane x = 0 (so the displaced half of the top face, x ≥ 0, has its edge on mesh nodes, as in
  the hex mesh), meshed with one characteristic length, single-threaded Delaunay, fixed seed.

Written as ASCII VTU (VTK node order, positive Jacobians, Int32 cell data `tag`) to
cases/cylinder/meshes/. The case file selects the node sets geometrically (planes and boxes).

Deterministic: the same script, numpy and gmsh version write byte-identical files.
Usage (from the repository root): .venv/bin/python -m scripts.make_cylinder_meshes [--only NAME ...] [--missing] [--list]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "cases" / "cylinder" / "meshes"

RADIUS = 0.05
HEIGHT = 0.2
SECTIONS = [1, 2, 1, 2]  # material tag of each section, bottom to top (equal heights)
SQUARE_FRAC = 0.55  # half-width of the O-grid's centre square / R

# name -> parameters. Hex: n (centre square cells per side), m (ring cells radially), layers.
# Tet: lc (gmsh characteristic length, m).
HEX = {
    "hex_coarse": dict(n=4, m=2, layers=16),  # 48 quads / 57 nodes, 16 layers: 969 nodes, 768 cells
    "hex_medium": dict(n=6, m=3, layers=24),  # 108 quads / 121 nodes, 24 layers: 3025 nodes, 2592 cells
    "hex": dict(n=10, m=5, layers=40),  # reference size: 300 quads / 321 nodes, 40 layers: 13161 nodes, 12000 cells
}
TET = {
    "tet_coarse": dict(lc=0.0125),  # 1157 nodes, 4788 cells
    "tet_medium": dict(lc=0.0085),  # 2918 nodes, 13529 cells
    "tet": dict(lc=0.0051),  # 11145 nodes, 57601 cells (reference: 11153 / 60030); 2.3 MB
}


# ----------------------------------------------------------------------------------- hexahedra
def butterfly(n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Cross-section: points (P × 2) and quads (Q × 4, counter-clockwise)."""
    R, s = RADIUS, SQUARE_FRAC * RADIUS
    pts: list[tuple[float, float]] = []
    index: dict[tuple[int, int], int] = {}

    def node(p: tuple[float, float]) -> int:
        k = (round(p[0] * 1e9), round(p[1] * 1e9))
        if k not in index:
            index[k] = len(pts)
            pts.append(p)
        return index[k]

    quads = []
    t = np.linspace(-1.0, 1.0, n + 1)
    # centre square
    ids = [[node((s * t[i], s * t[j])) for j in range(n + 1)] for i in range(n + 1)]
    for i in range(n):
        for j in range(n):
            quads.append([ids[i][j], ids[i + 1][j], ids[i + 1][j + 1], ids[i][j + 1]])
    # four ring blocks: side k of the square (outward normal at angle k·90°) to the arc ±45°
    for k in range(4):
        c, sn = np.cos(k * np.pi / 2), np.sin(k * np.pi / 2)
        rot = np.array([[c, -sn], [sn, c]])
        grid = []
        for a in range(n + 1):  # along the side, counter-clockwise
            inner = rot @ np.array([s, s * t[a]])
            phi = np.pi / 4 * t[a]
            outer = rot @ np.array([R * np.cos(phi), R * np.sin(phi)])
            grid.append([node(tuple(inner + (outer - inner) * b / m)) for b in range(m + 1)])
        for a in range(n):
            for b in range(m):
                # (radial, tangential) is counter-clockwise
                quads.append([grid[a][b], grid[a][b + 1], grid[a + 1][b + 1], grid[a + 1][b]])
    P = np.array(pts)
    Q = np.array(quads, dtype=np.int64)
    # orientation check: every quad counter-clockwise
    x, y = P[Q, 0], P[Q, 1]
    area2 = np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)
    assert (area2 > 0).all(), "a quadrilateral is clockwise"
    return P, Q


def section_tags(zc: np.ndarray) -> np.ndarray:
    k = np.clip((zc / HEIGHT * len(SECTIONS)).astype(int), 0, len(SECTIONS) - 1)
    return np.array(SECTIONS, dtype=np.int32)[k]


def hex_mesh(n: int, m: int, layers: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    assert layers % len(SECTIONS) == 0, "section interfaces must lie on layer boundaries"
    P, Q = butterfly(n, m)
    z = np.linspace(0.0, HEIGHT, layers + 1)
    npl = len(P)
    X = np.column_stack([np.tile(P, (layers + 1, 1)), np.repeat(z, npl)])
    cells = np.concatenate([np.hstack([Q + k * npl, Q + (k + 1) * npl]) for k in range(layers)])
    tags = section_tags(X[cells, 2].mean(axis=1))
    return X, cells, tags


# ---------------------------------------------------------------------------------- tetrahedra
def tet_mesh(lc: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    import gmsh

    gmsh.initialize(["-noenv"], readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.option.setNumber("Mesh.RandomSeed", 1)
        gmsh.option.setNumber("Mesh.Algorithm", 6)  # Frontal-Delaunay (surfaces)
        gmsh.option.setNumber("Mesh.Algorithm3D", 1)  # Delaunay
        gmsh.option.setNumber("Mesh.MeshSizeMin", lc)
        gmsh.option.setNumber("Mesh.MeshSizeMax", lc)
        gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
        gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
        gmsh.option.setNumber("Mesh.Optimize", 1)
        gmsh.model.add("cylinder")
        occ = gmsh.model.occ
        cyl = occ.addCylinder(0, 0, 0, 0, 0, HEIGHT, RADIUS)
        big = 4 * RADIUS
        cutters = [(2, occ.addRectangle(-big / 2, -big / 2, HEIGHT * k / len(SECTIONS), big, big)) for k in range(1, len(SECTIONS))]
        half = occ.addRectangle(-big / 2, 0, -0.1 * HEIGHT, big, 1.2 * HEIGHT)  # in the x–y plane: rotate to x = 0
        occ.rotate([(2, half)], 0, 0, 0, 0, 1, 0, -np.pi / 2)  # now the plane x = 0 (y, z spans)
        occ.translate([(2, half)], 0, -big / 2, 0)
        occ.fragment([(3, cyl)], cutters + [(2, half)])
        occ.synchronize()
        # drop the cutter surfaces' parts outside the cylinder
        vols = gmsh.model.getEntities(3)
        keep = set()
        for v in vols:
            for d, t in gmsh.model.getBoundary([v], oriented=False):
                keep.add(t)
        extra = [(2, t) for _, t in gmsh.model.getEntities(2) if t not in keep]
        if extra:
            gmsh.model.removeEntities(extra, recursive=True)
        groups: dict[int, list[int]] = {}
        for _, v in gmsh.model.getEntities(3):
            zc = gmsh.model.occ.getCenterOfMass(3, v)[2]
            groups.setdefault(int(section_tags(np.array([zc]))[0]), []).append(v)
        for tag, vs in sorted(groups.items()):
            gmsh.model.addPhysicalGroup(3, sorted(vs), tag)
            gmsh.model.setPhysicalName(3, tag, f"material{tag}")
        gmsh.model.mesh.generate(3)
        ntags, coords, _ = gmsh.model.mesh.getNodes()
        X = coords.reshape(-1, 3)
        pos = {int(t): i for i, t in enumerate(ntags)}
        cells, tags = [], []
        for tag, vs in sorted(groups.items()):
            for v in vs:
                types, _, enodes = gmsh.model.mesh.getElements(3, v)
                for ty, en in zip(types, enodes):
                    assert ty == 4, f"unexpected element type {ty}"
                    c = np.array([pos[int(t)] for t in en], dtype=np.int64).reshape(-1, 4)
                    cells.append(c)
                    tags.append(np.full(len(c), tag, dtype=np.int32))
        cells = np.concatenate(cells)
        tags = np.concatenate(tags)
    finally:
        gmsh.finalize()
    # keep only nodes used by tets, renumbered in first-use order (deterministic)
    used, inv = np.unique(cells.ravel(), return_inverse=True)
    X = X[used]
    cells = inv.reshape(-1, 4)
    # positive orientation
    a, b, c, d = (X[cells[:, i]] for i in range(4))
    vol = np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a)
    flip = vol < 0
    cells[flip, 2], cells[flip, 3] = cells[flip, 3].copy(), cells[flip, 2].copy()
    return X, cells, tags


# ------------------------------------------------------------------------------------- output
def write_vtu(path: Path, X: np.ndarray, cells: np.ndarray, tags: np.ndarray) -> None:
    vtk_type = {8: 12, 4: 10}[cells.shape[1]]
    L = ['<?xml version="1.0"?>',
         '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64">',
         "  <UnstructuredGrid>", f'    <Piece NumberOfPoints="{len(X)}" NumberOfCells="{len(cells)}">',
         "      <CellData>", '        <DataArray type="Int32" Name="tag" format="ascii">',
         "\n".join(" ".join(str(int(t)) for t in tags[i:i + 40]) for i in range(0, len(tags), 40)),
         "        </DataArray>", "      </CellData>", "      <Points>",
         '        <DataArray type="Float64" NumberOfComponents="3" format="ascii">']
    L += ["%.10g %.10g %.10g" % tuple(p + 0.0) for p in X]
    L += ["        </DataArray>", "      </Points>", "      <Cells>", '        <DataArray type="Int64" Name="connectivity" format="ascii">']
    L += [" ".join(map(str, c)) for c in cells]
    L += ["        </DataArray>", '        <DataArray type="Int64" Name="offsets" format="ascii">']
    off = np.arange(1, len(cells) + 1) * cells.shape[1]
    L += [" ".join(map(str, off[i:i + 20])) for i in range(0, len(off), 20)]
    L += ["        </DataArray>", '        <DataArray type="UInt8" Name="types" format="ascii">']
    L += [" ".join([str(vtk_type)] * min(40, len(cells) - i)) for i in range(0, len(cells), 40)]
    L += ["        </DataArray>", "      </Cells>", "    </Piece>", "  </UnstructuredGrid>", "</VTKFile>", ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("\n".join(L))
    tmp.replace(path)


def check(X: np.ndarray, cells: np.ndarray) -> float:
    """Smallest Jacobian determinant (hex: at the 8 corners; tet: 6 V)."""
    if cells.shape[1] == 4:
        a, b, c, d = (X[cells[:, i]] for i in range(4))
        return float(np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a).min())
    # VTK hex corners: neighbours of corner k along the three local axes
    nb = [(1, 3, 4), (2, 0, 5), (3, 1, 6), (0, 2, 7), (7, 5, 0), (4, 6, 1), (5, 7, 2), (6, 4, 3)]
    dmin = np.inf
    for k, (i, j, l) in enumerate(nb):
        p = X[cells[:, k]]
        e1, e2, e3 = X[cells[:, i]] - p, X[cells[:, j]] - p, X[cells[:, l]] - p
        det = np.einsum("ij,ij->i", np.cross(e1, e2), e3)
        dmin = min(dmin, float(det.min()))
    return dmin


def build(name: str) -> Path:
    if name in HEX:
        X, cells, tags = hex_mesh(**HEX[name])
    else:
        X, cells, tags = tet_mesh(**TET[name])
    j = check(X, cells)
    assert j > 0, f"{name}: non-positive Jacobian {j}"
    path = OUT / f"{name}.vtu"
    write_vtu(path, X, cells, tags)
    counts = {int(t): int((tags == t).sum()) for t in np.unique(tags)}
    print(f"{path.relative_to(ROOT)}: {len(X)} nodes, {len(cells)} cells, cells per tag {counts}, "
          f"min corner det {j:.3e}, {path.stat().st_size / 1e6:.2f} MB", flush=True)
    return path


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="*", help="mesh names (default: all)")
    ap.add_argument("--missing", action="store_true", help="only build meshes whose file is missing")
    ap.add_argument("--list", action="store_true")
    a = ap.parse_args(argv)
    names = a.only or [*HEX, *TET]
    if a.list:
        print(" ".join(names))
        return
    for name in names:
        if name not in HEX and name not in TET:
            sys.exit(f"unknown mesh '{name}' (known: {', '.join([*HEX, *TET])})")
        if a.missing and (OUT / f"{name}.vtu").exists():
            continue
        build(name)


if __name__ == "__main__":
    main(sys.argv[1:])
