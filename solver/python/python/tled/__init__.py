"""Python bindings of the ``tled`` solver (TLED explicit dynamics and dynamic relaxation).

The native module is ``tled._native`` (Rust, pyo3, built by maturin from ``solver/python``); this
package is its documented API::

    import tled
    model = tled.load("cases/column/case.toml", scene="tension")      # a case file (+ scene)
    res = model.run()                          # in memory; run(out=DIR) also writes the CLI's files
    res.u, res.reactions["top"], res.J, res.von_mises, res.summary["steps"], res.history["kinetic"]

    model = tled.from_arrays(nodes, element_sets=[{"name": "brain", "conn": conn,
                             "formulation": "hex8_ui", "material": {"model": "neo_hookean",
                             "youngs_modulus": 3000.0, "poisson_ratio": 0.49, "density": 1000.0}}],
                             node_sets={"bottom": ids, "top": ids2},
                             boundary={"fix": {"type": "fixed", "set": "bottom"}, ...},
                             solver={"type": "dr", "tolerance": 1e-6})

``boundary``, ``solver`` and ``output`` take the case file's fields (``cases/README.md``) as
dicts. Every invalid input and every run stopped by the solver's checks raises
:class:`TledError` (a ``ValueError``) with the CLI's message; ``err.diagnostics`` lists the
problems (file, location, message, hint) and ``err.exit_status`` is the CLI's exit status
(2 invalid input, 3 run stopped). A dynamic-relaxation run that reaches its iteration limit is
not an exception: its ``status`` is ``"not_converged"`` (the CLI's exit status 5).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from os import PathLike
from typing import Any, Mapping, Sequence

import numpy as np

from . import _native
from ._native import TledError

__all__ = ["TledError", "Model", "Result", "load", "from_arrays", "scenes", "BACKENDS", "__version__"]
__version__ = _native.__version__

#: Backends a run accepts: "cpu" (f64, rayon threads) and "gpu" (f32 wgpu compute shaders, on
#: any adapter wgpu finds; what it cannot run, and a missing adapter, raise TledError with
#: exit_status 2, as ``tled run --backend gpu`` refuses them).
BACKENDS = ("cpu", "gpu")


@dataclass
class Result:
    """A finished run: ``status`` "completed" (TLED), "converged" or "not_converged" (DR)."""

    status: str
    u: np.ndarray  #: nodal displacement (N, 3) [m]
    f_int: np.ndarray  #: nodal internal force (N, 3) [N]
    reactions: dict[str, np.ndarray]  #: reaction resultant (3,) [N] per loaded node set
    J: np.ndarray  #: per-element volume ratio (E,), model element order
    von_mises: np.ndarray  #: per-element von Mises (Cauchy) stress (E,) [Pa]
    summary: dict[str, Any]  #: the content of summary.json
    history: dict[str, np.ndarray] = field(default_factory=dict)  #: energy.csv / dr_history.csv columns

    @property
    def converged(self) -> bool:
        return self.status in ("completed", "converged")


class Model:
    """A validated case (from a case file or from arrays), ready to run."""

    def __init__(self, native: "_native.Case"):
        self._case = native

    name = property(lambda self: self._case.name)
    scene = property(lambda self: self._case.scene)
    label = property(lambda self: self._case.label)
    solver_type = property(lambda self: self._case.solver_type, doc='"tled" or "dr"')
    num_nodes = property(lambda self: self._case.num_nodes)
    num_elements = property(lambda self: self._case.num_elements)

    @property
    def nodes(self) -> np.ndarray:
        return self._case.nodes()

    @property
    def element_sets(self) -> list[dict]:
        return self._case.element_sets()

    @property
    def node_sets(self) -> dict[str, np.ndarray]:
        return self._case.node_sets()

    def problem(self, mesh_file: str = "mesh.vtu") -> dict:
        """The resolved problem the oracles read (``tled mesh``'s mesh.json)."""
        return json.loads(self._case.problem_json(mesh_file))

    def write_mesh(self, path: str | PathLike) -> None:
        """``tled mesh``: the mesh (.vtu) and the resolved problem (.json beside it)."""
        self._case.write_mesh(str(path))

    def run(self, out: str | PathLike | None = None, threads: int | None = None, backend: str = "cpu") -> Result:
        """Run the case's solver with the GIL released. ``out``: also write the CLI's outputs
        there (``tled run --out``). ``threads``: worker threads (default all cores).
        ``backend``: one of BACKENDS (``tled run --backend``); the summary names it."""
        d = self._case.run(None if out is None else str(out), threads, backend)
        hist = d["history"]
        return Result(
            status=d["status"], u=d["u"], f_int=d["f_int"], reactions=dict(d["reactions"]), J=d["J"],
            von_mises=d["von_mises"], summary=json.loads(d["summary"]),
            history={c: hist[:, i] for i, c in enumerate(d["history_columns"])},
        )

    def __repr__(self) -> str:
        return f"<tled.Model {self.label}: {self.num_nodes} nodes, {self.num_elements} elements, {self.solver_type}>"


def load(path: str | PathLike, scene: str | None = None, set: Mapping[str, Any] | None = None) -> Model:
    """Load and validate a case file (optionally one of its scenes). ``set`` overrides values on
    top of the scene: ``{"materials.hard.youngs_modulus": 3e5, "mesh.cells": [2, 2, 20]}``, the
    keys dotted paths into the case file, validated like the file (``tled run --set``)."""
    return Model(_native.load_case(str(path), scene, None if set is None else dict(set)))


def scenes(path: str | PathLike) -> list[str]:
    """The scene names of a case file."""
    return list(_native.scene_names(str(path)))


def from_arrays(
    nodes: np.ndarray,
    element_sets: Sequence[Mapping[str, Any]],
    node_sets: Mapping[str, Sequence[int]],
    boundary: Mapping[str, Mapping[str, Any]],
    solver: Mapping[str, Any],
    materials: Mapping[str, Mapping[str, Any]] | None = None,
    output: Mapping[str, Any] | None = None,
    name: str = "model",
    description: str = "",
) -> Model:
    """A model from numpy arrays.

    - ``nodes``: (N, 3) coordinates [m];
    - ``element_sets``: dicts with ``name``, ``conn`` ((E, 8) hex8 or (E, 4) tet4 node indices,
      0-based), ``formulation`` (hex8_ui, hex8_full, tet4, tet4_anp, tet4_ianp) and ``material``
      (a name in ``materials`` or a dict of the case file's material fields);
    - ``node_sets``: name → node indices; ``boundary``, ``solver``, ``output``: the case file's
      tables as dicts. Validation and messages are the case file's (``label`` = "<arrays NAME>").
    """
    label = f"<arrays {name}>"
    for arg, value in (("node_sets", node_sets), ("boundary", boundary), ("solver", solver)):
        _require_mapping(value, arg, label)
    for arg, value in (("materials", materials), ("output", output)):
        if value is not None:
            _require_mapping(value, arg, label)
    for bname, b in boundary.items():
        _require_mapping(b, f"boundary.{bname}", label)
    for mname, m in (materials or {}).items():
        _require_mapping(m, f"materials.{mname}", label)
    if isinstance(element_sets, (str, bytes, Mapping)) or not isinstance(element_sets, Sequence):
        raise TypeError(f"{label}: element_sets must be a list of dicts, not {type(element_sets).__name__}")
    mats = {k: dict(v) for k, v in (materials or {}).items()}
    sets, blocks = [], []
    for i, es in enumerate(element_sets):
        _require_mapping(es, f"element_sets[{i}]", label)
        es = dict(es)
        unknown = set(es) - {"name", "conn", "formulation", "material"}
        if unknown or "conn" not in es:
            raise TledError(f"<arrays {name}>: element_sets[{i}]: needs conn, formulation, material (and name); "
                            f"unknown keys: {sorted(unknown)}")
        set_name = str(es.get("name", f"set{i}"))
        mat = es.get("material")
        if isinstance(mat, Mapping):
            mat_name = set_name
            if mat_name in mats:
                raise TledError(f"<arrays {name}>: element_sets[{i}].material: an inline material is named after its "
                                f"set ('{set_name}'), which `materials` already defines")
            mats[mat_name] = dict(mat)
        else:
            mat_name = mat
        sets.append({"name": set_name, "material": mat_name, "formulation": es.get("formulation"),
                     "cells": {"tags": [i]}})
        blocks.append(_indices(es["conn"], f"element_sets[{i}].conn", label))
    spec = {
        "name": name, "description": description, "materials": mats, "element_sets": sets,
        "node_sets": {k: {"mesh_set": k} for k in node_sets},
        "boundary": {k: dict(v) for k, v in boundary.items()}, "solver": dict(solver),
    }
    if output is not None:
        spec["output"] = dict(output)
    ns = {k: _indices(v, f"node_sets.{k}", label).reshape(-1) for k, v in node_sets.items()}
    try:
        _check_finite(spec, "", label)
        spec_json = json.dumps(spec, default=_json_scalar, allow_nan=False)
    except RecursionError:
        raise TypeError(f"{label}: the case tables contain themselves (a circular reference)") from None
    native = _native.case_from_arrays(_coordinates(nodes, label), blocks, ns, spec_json, label)
    return Model(native)


def _require_mapping(value: Any, what: str, label: str) -> None:
    if not isinstance(value, Mapping):
        raise TypeError(f"{label}: {what} must be a dict (a case-file table), not {type(value).__name__}")


def _numeric(a: Any, what: str, label: str) -> np.ndarray:
    """``a`` as an array of real numbers (TypeError for complex, text, objects, booleans)."""
    try:
        arr = np.asarray(a)
    except (ValueError, TypeError) as e:
        raise TypeError(f"{label}: {what} is not an array of numbers ({e})") from None
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{label}: {what} must hold real numbers; got dtype {arr.dtype}")
    return arr


def _coordinates(nodes: Any, label: str) -> np.ndarray:
    return np.ascontiguousarray(_numeric(nodes, "nodes", label), dtype=np.float64)


def _indices(a: Any, what: str, label: str) -> np.ndarray:
    """Node indices as int64: integer arrays as they are; a float array only if every value is
    a whole number (a fractional index is a ValueError, never truncated)."""
    arr = _numeric(a, what, label)
    if arr.dtype.kind == "f":
        bad = ~np.isfinite(arr) | (arr != np.round(arr))
        if bad.any():
            k = np.argwhere(bad)[0]
            raise ValueError(f"{label}: {what}[{', '.join(map(str, k))}] = {arr[tuple(k)]!r} is not a whole "
                             f"number: node indices are integers")
    return np.ascontiguousarray(arr, dtype=np.int64)


def _check_finite(obj: Any, path: str, label: str) -> None:
    """Name a NaN or infinite number in the case tables (JSON has none)."""
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            _check_finite(v, f"{path}.{k}" if path else str(k), label)
    elif isinstance(obj, (list, tuple, np.ndarray)):
        for i, v in enumerate(obj):
            _check_finite(v, f"{path}[{i}]", label)
    elif isinstance(obj, (float, np.floating)) and not np.isfinite(obj):
        raise ValueError(f"{label}: {path} = {float(obj)} is not a finite number")


def _json_scalar(x: Any) -> Any:
    """numpy scalars and arrays in the case tables, as JSON numbers and lists."""
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"{type(x).__name__} is not a case-file value (numbers, strings, booleans, lists, dicts)")
