"""Reading and writing the problem-directory contract shared with the Rust `tled mesh` command.

A problem directory holds
  mesh.vtu   ASCII VTU: Float64 points, VTK hexahedra (type 12, VTK node order) or tetrahedra
             (type 10); point data UInt8 `set_<name>` (1 = node in set <name>); cell data Int32
             `block` (element-set index).
  mesh.json  case/scene names, element sets with their materials, node sets (0-based indices in
             VTU point order), boundary conditions and the loaded sets whose reactions are reported.

This module only depends on numpy, json and meshio, so the test generators can use it without
dolfinx. See oracles/README.md for the full contract.
"""
from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field

import numpy as np

VTK_HEX, VTK_TET = 12, 10
MESHIO_NAME = {VTK_HEX: "hexahedron", VTK_TET: "tetra"}
MATERIAL_MODELS = ("neo_hookean", "svk")


class ProblemError(ValueError):
    """An input that breaks the contract (message says what and where)."""


@dataclass
class Problem:
    points: np.ndarray            # (num_nodes, 3) float64
    cells: np.ndarray             # (num_cells, nodes_per_cell) int64, VTK node order
    cell_type: str                # "hexahedron" | "tetra"
    block: np.ndarray             # (num_cells,) int32 element-set index of each cell
    element_sets: list            # [{"name", "index", "formulation", "material": {...}}]
    node_sets: dict               # name -> np.ndarray of node indices (sorted, unique)
    boundary_conditions: list     # [{"kind", "set", "dofs", "value"?, "curve"?}]
    loaded_sets: list             # names of sets whose reaction forces are reported
    meta: dict = field(default_factory=dict)   # the whole mesh.json (case, scene, ...)
    contact: "ContactSpec | None" = None       # the `contact` block, validated (None: no contact)

    @property
    def num_nodes(self) -> int:
        return self.points.shape[0]

    @property
    def num_cells(self) -> int:
        return self.cells.shape[0]


# ----------------------------------------------------------------------------------------------
# materials

def lame_from_E_nu(E: float, nu: float) -> tuple[float, float, float]:
    """(mu, lambda, kappa) of an isotropic material: mu = E/(2(1+nu)), lambda = E nu/((1+nu)(1-2nu)),
    kappa = E/(3(1-2nu))."""
    mu = E / (2.0 * (1.0 + nu))
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    kappa = E / (3.0 * (1.0 - 2.0 * nu))
    return mu, lam, kappa


def validate_material(mat: dict, where: str) -> None:
    model = mat.get("model")
    if model not in MATERIAL_MODELS:
        raise ProblemError(f"{where}: material model {model!r} not supported by the oracle "
                           f"(supported: {', '.join(MATERIAL_MODELS)})")
    for key in ("E", "nu"):
        if key not in mat:
            raise ProblemError(f"{where}: material lacks {key!r}")
    E, nu = float(mat["E"]), float(mat["nu"])
    if not E > 0.0:
        raise ProblemError(f"{where}: E must be > 0 (got {E})")
    if not -1.0 < nu < 0.5:
        raise ProblemError(f"{where}: nu must be in (-1, 0.5) (got {nu})")
    if "rho" in mat and not float(mat["rho"]) > 0.0:
        raise ProblemError(f"{where}: rho must be > 0 (got {mat['rho']})")


# ----------------------------------------------------------------------------------------------
# reading

def read_problem(problem_dir: str) -> Problem:
    """Read and validate `mesh.json` and the VTU it names."""
    import meshio

    jpath = os.path.join(problem_dir, "mesh.json")
    try:
        with open(jpath) as f:
            meta = json.load(f)
    except FileNotFoundError:
        raise ProblemError(f"{jpath}: not found (a problem directory holds mesh.json + mesh.vtu)")
    except json.JSONDecodeError as e:
        raise ProblemError(f"{jpath}: invalid JSON: {e}")

    vpath = os.path.join(problem_dir, meta.get("mesh", "mesh.vtu"))
    if not os.path.exists(vpath):
        raise ProblemError(f"{vpath}: not found")
    m = meshio.read(vpath)
    points = np.asarray(m.points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ProblemError(f"{vpath}: points must be 3-D")

    kinds = [cb.type for cb in m.cells if len(cb.data)]
    if len(set(kinds)) != 1 or kinds[0] not in ("hexahedron", "tetra"):
        raise ProblemError(f"{vpath}: the oracle needs one cell type, hexahedron (VTK 12) or tetra "
                           f"(VTK 10); found {sorted(set(kinds))} (mixed hex/tet meshes are not "
                           f"supported by dolfinx 0.5)")
    cell_type = kinds[0]
    cells = np.concatenate([np.asarray(cb.data, dtype=np.int64) for cb in m.cells if len(cb.data)])
    if "block" in m.cell_data:
        block = np.concatenate([np.asarray(b).reshape(-1) for b, cb in zip(m.cell_data["block"], m.cells)
                                if len(cb.data)]).astype(np.int32)
    else:
        block = np.zeros(len(cells), dtype=np.int32)

    n = len(points)
    if "num_nodes" in meta and int(meta["num_nodes"]) != n:
        raise ProblemError(f"{jpath}: num_nodes = {meta['num_nodes']} but {vpath} has {n} points")
    if "num_cells" in meta and int(meta["num_cells"]) != len(cells):
        raise ProblemError(f"{jpath}: num_cells = {meta['num_cells']} but {vpath} has {len(cells)} cells")
    if cells.min() < 0 or cells.max() >= n:
        raise ProblemError(f"{vpath}: cell connectivity out of range")

    # element sets
    esets = meta.get("element_sets")
    if not esets:
        raise ProblemError(f"{jpath}: no element_sets")
    by_index = {}
    for es in esets:
        where = f"{jpath}: element set {es.get('name')!r}"
        if "index" not in es:
            raise ProblemError(f"{where}: lacks 'index'")
        validate_material(es.get("material", {}), where)
        by_index[int(es["index"])] = es
    missing = sorted(set(np.unique(block).tolist()) - set(by_index))
    if missing:
        raise ProblemError(f"{vpath}: cells with block index {missing} belong to no element set of {jpath}")

    # node sets: mesh.json is authoritative, point data set_<name> is the fallback and is checked
    node_sets = {}
    for name, idx in (meta.get("node_sets") or {}).items():
        a = np.unique(np.asarray(idx, dtype=np.int64))
        if len(a) and (a.min() < 0 or a.max() >= n):
            raise ProblemError(f"{jpath}: node set {name!r} has indices out of range [0, {n})")
        node_sets[name] = a
    for key, arr in m.point_data.items():
        if not key.startswith("set_"):
            continue
        name = key[4:]
        a = np.flatnonzero(np.asarray(arr).reshape(-1) != 0).astype(np.int64)
        if name in node_sets:
            if not np.array_equal(node_sets[name], a):
                raise ProblemError(f"node set {name!r}: mesh.json lists {len(node_sets[name])} nodes but "
                                   f"point data {key} of {vpath} marks {len(a)} different ones")
        else:
            node_sets[name] = a

    bcs = meta.get("boundary_conditions") or []
    for i, bc in enumerate(bcs):
        where = f"{jpath}: boundary_conditions[{i}]"
        if bc.get("kind") not in ("fixed", "displacement"):
            raise ProblemError(f"{where}: kind {bc.get('kind')!r} (expected 'fixed' or 'displacement')")
        if bc.get("set") not in node_sets:
            raise ProblemError(f"{where}: unknown node set {bc.get('set')!r}")
        dofs = bc.get("dofs", [0, 1, 2])
        if not dofs or any(d not in (0, 1, 2) for d in dofs):
            raise ProblemError(f"{where}: dofs must be a non-empty subset of [0, 1, 2]")
        if bc["kind"] == "displacement":
            val = bc.get("value")
            if val is None or len(val) != 3:
                raise ProblemError(f"{where}: a displacement BC needs 'value' = [ux, uy, uz]")
    loaded = list(meta.get("loaded_sets") or [])
    for name in loaded:
        if name not in node_sets:
            raise ProblemError(f"{jpath}: loaded set {name!r} is not a node set")

    contact = read_contact(meta.get("contact"), node_sets, jpath)

    return Problem(points=points, cells=cells, cell_type=cell_type, block=block,
                   element_sets=list(esets), node_sets=node_sets, boundary_conditions=list(bcs),
                   loaded_sets=loaded, meta=meta, contact=contact)


# ----------------------------------------------------------------------------------------------
# contact against a rigid analytic master surface

CONTACT_MASTERS = ("ellipsoid",)


@dataclass
class ContactSpec:
    """Frictionless contact of the slave nodes against a rigid ellipsoid (the `contact` block).

    side = "inside": the body lies inside the ellipsoid (a brain in its skull), penetration is
    r > 1; "outside": the body lies outside it, penetration is r < 1; r = |(x - c) / a| is the
    ellipsoid's normalised radius. The triangulation fields of the master (divisions,
    num_triangles, max_chord_error) describe the Rust solver's faceted skull; the oracle uses the
    analytic surface and only records them."""
    slave_set: str
    slave_nodes: np.ndarray
    side: str
    center: np.ndarray
    semi_axes: np.ndarray
    tolerance: float
    master: dict                  # the master block as given (for the record)


def read_contact(block, node_sets: dict, jpath: str) -> "ContactSpec | None":
    if block is None:
        return None
    where = f"{jpath}: contact"
    if not isinstance(block, dict):
        raise ProblemError(f"{where}: must be an object (got {type(block).__name__})")
    slave = block.get("slave_set")
    if slave not in node_sets:
        raise ProblemError(f"{where}.slave_set: {slave!r} is not a node set (known: {', '.join(sorted(node_sets))})")
    side = block.get("side", "inside")
    if side not in ("inside", "outside"):
        raise ProblemError(f"{where}.side: {side!r} (expected 'inside' or 'outside')")
    if block.get("open", False):
        raise ProblemError(f"{where}.open: true; the oracle's analytic master is a closed ellipsoid")
    master = block.get("master")
    if not isinstance(master, dict):
        raise ProblemError(f"{where}.master: missing (an object with 'type')")
    mtype = master.get("type")
    if mtype not in CONTACT_MASTERS:
        raise ProblemError(f"{where}.master.type: {mtype!r} is not supported by the oracle (supported: "
                           f"{', '.join(CONTACT_MASTERS)}; a triangulated surface from a file has no analytic gap)")
    try:
        center = np.asarray(master.get("center"), dtype=np.float64).reshape(3)
        axes = np.asarray(master.get("semi_axes"), dtype=np.float64).reshape(3)
    except (TypeError, ValueError):
        raise ProblemError(f"{where}.master: 'center' and 'semi_axes' must be 3 numbers each "
                           f"(got {master.get('center')!r}, {master.get('semi_axes')!r})")
    if not np.all(np.isfinite(center)):
        raise ProblemError(f"{where}.master.center: must be finite (got {center.tolist()})")
    if not np.all(axes > 0) or not np.all(np.isfinite(axes)):
        raise ProblemError(f"{where}.master.semi_axes: must be > 0 (got {axes.tolist()})")
    tol = float(block.get("tolerance", 1e-6))
    if not tol >= 0:
        raise ProblemError(f"{where}.tolerance: must be >= 0 (got {tol})")
    return ContactSpec(slave_set=slave, slave_nodes=node_sets[slave], side=side, center=center, semi_axes=axes,
                       tolerance=tol, master=dict(master))


def ellipsoid_gap(x: np.ndarray, spec: ContactSpec) -> np.ndarray:
    """First-order signed distance to the ellipsoid, phi = s (1 - r) / |grad r| (exact for a
    sphere), s = +1 for a body inside, -1 outside: phi < 0 is a penetration [m]."""
    y = (np.asarray(x) - spec.center) / spec.semi_axes
    r = np.linalg.norm(y, axis=-1)
    grad = np.linalg.norm(y / spec.semi_axes, axis=-1) / r
    s = 1.0 if spec.side == "inside" else -1.0
    return s * (1.0 - r) / grad


# ----------------------------------------------------------------------------------------------
# writing

def atomic_write_bytes(path: str, data: bytes) -> None:
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, prefix="." + os.path.basename(path) + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_json(path: str, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2) + "\n").encode())


def atomic_write_npy(path: str, arr: np.ndarray) -> None:
    import io
    buf = io.BytesIO()
    np.save(buf, arr)
    atomic_write_bytes(path, buf.getvalue())


VTK_TYPE_NAME = {np.dtype(np.float64): "Float64", np.dtype(np.float32): "Float32",
                 np.dtype(np.int64): "Int64", np.dtype(np.int32): "Int32", np.dtype(np.uint8): "UInt8"}
VTK_ID = {"hexahedron": VTK_HEX, "tetra": VTK_TET}


def _xml_array(name, data, ncomp=None):
    data = np.asarray(data)
    t = VTK_TYPE_NAME[data.dtype]
    if ncomp is None:
        ncomp = 1 if data.ndim == 1 else data.shape[1]
    flat = data.reshape(-1)
    if data.dtype.kind == "f":
        body = "\n".join(" ".join(repr(float(v)) for v in flat[i:i + ncomp]) for i in range(0, len(flat), ncomp))
    else:
        body = "\n".join(" ".join(str(int(v)) for v in flat[i:i + 24]) for i in range(0, len(flat), 24))
    return (f'<DataArray type="{t}" Name="{name}" NumberOfComponents="{ncomp}" format="ascii">\n'
            f"{body}\n</DataArray>\n")


def write_vtu(path: str, points, cells, cell_type: str, point_data=None, cell_data=None) -> None:
    """ASCII VTU with full double precision (repr of each float; meshio 5.0's ASCII writer keeps
    only 12 significant digits), written to a temporary file in the same folder then renamed.
    Array types are those of the contract: Float64 points, Int64 connectivity/offsets, UInt8 types,
    and the numpy dtype of each data array (UInt8 node-set marks, Int32 `block`, Float64 fields).
    meshio reads it back (tests check the round trip)."""
    points = np.asarray(points, dtype=np.float64)
    cells = np.asarray(cells, dtype=np.int64)
    npc = cells.shape[1]
    out = ['<?xml version="1.0"?>\n',
           '<VTKFile type="UnstructuredGrid" version="0.1" byte_order="LittleEndian" header_type="UInt64">\n',
           "<UnstructuredGrid>\n",
           f'<Piece NumberOfPoints="{len(points)}" NumberOfCells="{len(cells)}">\n',
           "<Points>\n", _xml_array("Points", points, 3), "</Points>\n", "<Cells>\n",
           _xml_array("connectivity", cells.reshape(-1)),
           _xml_array("offsets", np.arange(1, len(cells) + 1, dtype=np.int64) * npc),
           _xml_array("types", np.full(len(cells), VTK_ID[cell_type], dtype=np.uint8)), "</Cells>\n"]
    if point_data:
        out.append("<PointData>\n")
        out += [_xml_array(k, v) for k, v in point_data.items()]
        out.append("</PointData>\n")
    if cell_data:
        out.append("<CellData>\n")
        out += [_xml_array(k, v) for k, v in cell_data.items()]
        out.append("</CellData>\n")
    out += ["</Piece>\n", "</UnstructuredGrid>\n", "</VTKFile>\n"]
    atomic_write_bytes(path, "".join(out).encode())


def write_problem(problem_dir: str, points, cells, cell_type: str, element_sets: list, node_sets: dict,
                  boundary_conditions: list, loaded_sets: list, block=None, case: str = "test",
                  scene: str = "test", extra: dict | None = None) -> None:
    """Write a problem directory in the contract's format (what `tled mesh` writes)."""
    os.makedirs(problem_dir, exist_ok=True)
    points = np.asarray(points, dtype=np.float64)
    cells = np.asarray(cells, dtype=np.int64)
    n = len(points)
    if block is None:
        block = np.zeros(len(cells), dtype=np.int32)
    pdata = {}
    for name, idx in node_sets.items():
        mark = np.zeros(n, dtype=np.uint8)
        mark[np.asarray(idx, dtype=np.int64)] = 1
        pdata[f"set_{name}"] = mark
    write_vtu(os.path.join(problem_dir, "mesh.vtu"), points, cells, cell_type, point_data=pdata,
              cell_data={"block": np.asarray(block, dtype=np.int32)})
    meta = {"case": case, "scene": scene, "mesh": "mesh.vtu", "num_nodes": int(n),
            "num_cells": int(len(cells)), "element_sets": element_sets,
            "node_sets": {k: [int(i) for i in np.asarray(v).reshape(-1)] for k, v in node_sets.items()},
            "boundary_conditions": boundary_conditions, "loaded_sets": list(loaded_sets)}
    if extra:
        meta.update(extra)
    atomic_write_json(os.path.join(problem_dir, "mesh.json"), meta)
