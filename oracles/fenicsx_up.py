#!/usr/bin/env python3
"""Static reference ("oracle") solution of a `tled mesh` problem with mixed u-p finite elements.

    .venv/bin/python oracles/fenicsx_up.py PROBLEM_DIR --element q1p0|q2q1|p2p1 \
        [--increments N] [--stability] [--contact-penalty K --al-updates N] --out OUT_DIR

Solves the quasi-static boundary value problem of the Rust TLED solver (no inertia, no body force,
prescribed displacements only) with FEniCSx (dolfinx 0.5.2), a two-field displacement-pressure
formulation, Newton's method, MUMPS LU and adaptive load increments. oracles/README.md documents
the formulation, the contract and the choices made.

Formulation (Total Lagrangian, reference configuration X):
    F = I + Grad u,  C = F^T F,  J = det F
    neo-Hookean, decoupled, perturbed Lagrangian (mu = E/(2(1+nu)), kappa = E/(3(1-2nu))):
        Psi(u, p) = mu/2 (J^(-2/3) tr C - 3) + p (J - 1) - p^2 / (2 kappa)
    Stationarity in p gives J - 1 - p/kappa = 0, i.e. p = kappa (J - 1): eliminating p pointwise
    gives back the solver's Psi = mu/2 (J^(-2/3) tr C - 3) + kappa/2 (J - 1)^2, so p is the
    volumetric (Kirchhoff-like, tension positive) pressure, sigma_vol = p I.
    St Venant-Kirchhoff (E = (C - I)/2):  Psi_svk(u) = lambda/2 (tr E)^2 + mu tr(E^2), written in the
    same mixed form so that p means the same thing in every material:
        Psi(u, p) = Psi_svk(u) - kappa/2 (J - 1)^2 + p (J - 1) - p^2 / (2 kappa)
    (eliminating p gives Psi_svk exactly).
    Total potential Pi(u, p) = sum over element sets of the integral of Psi over their cells; the
    residual is its Gateaux derivative, R = dPi/d(u, p)[v, q], and the tangent dR/d(u, p).

Elements: q1p0 = Q1 displacement / DG0 pressure on hexahedra (the mean-dilatation element);
q2q1 = Q2/Q1 Taylor-Hood on hexahedra (the higher-order reference); p2p1 = P2/P1 Taylor-Hood on
tetrahedra (P1/P0 is not inf-sup stable).

Contact: a problem whose mesh.json has a `contact` block (a rigid ellipsoid) gets frictionless
contact by a nodal-quadrature penalty with augmented-Lagrangian updates (section 7).
"""
from __future__ import annotations

import os
import sys


def _reexec_with_dolfinx():
    """dolfinx 0.5.2 lives in Debian's /usr/bin/python3; run under the repo venv if started elsewhere."""
    try:
        import dolfinx  # noqa: F401
        return
    except ImportError:
        pass
    here = os.path.dirname(os.path.abspath(__file__))
    for py in (os.path.join(here, "..", ".venv", "bin", "python"), "/usr/bin/python3"):
        py = os.path.abspath(py)
        if os.path.exists(py) and os.path.realpath(py) != os.path.realpath(sys.executable) \
                and not os.environ.get("ORACLE_REEXEC"):
            os.environ["ORACLE_REEXEC"] = "1"
            os.execv(py, [py] + sys.argv)
    sys.exit("fenicsx_up: dolfinx not importable; run scripts/setup_oracle_env.sh and use .venv/bin/python")


if __name__ == "__main__":
    _reexec_with_dolfinx()

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402

import numpy as np  # noqa: E402
import ufl  # noqa: E402
from mpi4py import MPI  # noqa: E402
from petsc4py import PETSc  # noqa: E402

import dolfinx  # noqa: E402
import dolfinx.fem  # noqa: E402
import dolfinx.fem.petsc  # noqa: E402
import dolfinx.mesh  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from problem_io import (Problem, ProblemError, atomic_write_bytes, atomic_write_json,  # noqa: E402
                        atomic_write_npy, ellipsoid_gap, lame_from_E_nu, read_problem, write_vtu)


import warnings  # noqa: E402
warnings.filterwarnings("ignore", message="Number of integration points per cell is")   # ffcx, for Q2


class OracleError(RuntimeError):
    """The oracle could not produce a trustworthy solution (message says why)."""


def log(msg: str) -> None:
    if MPI.COMM_WORLD.rank == 0:        # under mpirun, rank 0 speaks for all
        print(f"[fenicsx_up] {msg}", file=sys.stderr, flush=True)


# ==============================================================================================
# MPI: `mpirun -n N python oracles/fenicsx_up.py ...` distributes the mesh (dolfinx's graph
# partitioner), assembles and solves in parallel (MUMPS is MPI-parallel) and gathers the results
# on rank 0, which alone writes them. Every rank reads the (small) problem files; the maps of
# section 2 hold each rank's local (owned + ghost) entities; norms and sums are reduced over the
# ranks, so every decision (convergence, halving) is the same on all of them.
# ==============================================================================================

def gnorm(a: np.ndarray, comm=MPI.COMM_WORLD) -> float:
    """The 2-norm of a vector distributed over the ranks (each passing its owned entries)."""
    return float(np.sqrt(comm.allreduce(float(np.dot(a, a)), op=MPI.SUM)))


def gather_by_index(n: int, idx: np.ndarray, vals: np.ndarray, what: str, comm=MPI.COMM_WORLD) -> np.ndarray:
    """Assemble an input-ordered array of n rows from each rank's (input index, value) pairs (ghost
    duplicates carry the same value); every rank gets the whole array."""
    parts = comm.allgather((np.asarray(idx, dtype=np.int64), np.asarray(vals)))
    shape = (n,) + np.asarray(vals).shape[1:]
    out = np.full(shape, np.nan)
    seen = np.zeros(n, dtype=bool)
    for i, v in parts:
        out[i] = v
        seen[i] = True
    if not seen.all():
        raise OracleError(f"internal: {what}: {np.count_nonzero(~seen)} of {n} entries on no rank")
    return out


# ==============================================================================================
# 1. Elements and quadrature
#
# Quadrature degree: the integrands (J^(-2/3), products of gradients) are not polynomial, so no
# rule is exact; the degree is chosen so that raising it further changes the column case's top
# reaction by <~ 1e-5 relative (measured, table in oracles/README.md), i.e. quadrature error is far
# below the discretisation error the oracle is used to measure. On hexahedra dolfinx/basix use
# Gauss-Jacobi tensor rules with (degree + 2) // 2 points per direction:
#   q1p0: degree 4 -> 3x3x3 points (the linearised Q1 stiffness needs 2x2x2; 2x2x2 is 1e-4 off
#         the converged reaction, 3x3x3 3e-7). The DG0 pressure makes the volumetric constraint
#         the cell mean of J.
#   q2q1: degree 8 -> 5x5x5 points (the linearised Q2 stiffness needs 3x3x3; in tension 4x4x4 is
#         already within 5e-7, but the compressed column, a nearly singular state, moves by 3e-4
#         from degree 6 to 8 and by 1e-5 from 8 to 10).
#   p2p1: degree 4 on tetrahedra (the linearised P2 stiffness needs degree 2).
# ==============================================================================================

@dataclass(frozen=True)
class ElementChoice:
    name: str
    cell: str               # meshio cell type it needs
    u_degree: int
    p_family: str
    p_degree: int
    quadrature_degree: int


ELEMENTS = {
    "q1p0": ElementChoice("q1p0", "hexahedron", 1, "DG", 0, 4),
    "q2q1": ElementChoice("q2q1", "hexahedron", 2, "Lagrange", 1, 8),
    "p2p1": ElementChoice("p2p1", "tetra", 2, "Lagrange", 1, 4),
}

# VTK hexahedron nodes go round each face; dolfinx's are tensor-product (lexicographic):
# dolfinx local node k is VTK local node VTK_TO_DOLFINX_HEX[k] (the permutation is an involution).
VTK_TO_DOLFINX_HEX = np.array([0, 1, 3, 2, 4, 5, 7, 6])


# ==============================================================================================
# 2. Mesh and the input-order bookkeeping
# ==============================================================================================

@dataclass
class MeshMaps:
    """Maps between the input (VTU) numbering and dolfinx's reordered numbering."""
    node_to_geom: np.ndarray     # input node i -> dolfinx geometry node (-1: not on this rank)
    node_to_vertex: np.ndarray   # input node i -> dolfinx topology vertex (-1: not on this rank)
    cell_to_input: np.ndarray    # dolfinx cell c -> input cell index (this rank's cells, ghosts last)
    block: np.ndarray            # dolfinx cell c -> element-set index
    geom_input: np.ndarray = None  # dolfinx geometry node g -> input node index (this rank's)
    num_input_cells: int = 0       # cells of the whole input mesh


def build_mesh(P: Problem, comm=MPI.COMM_WORLD):
    if P.cell_type == "hexahedron":
        ufl_cell, cells = ufl.hexahedron, P.cells[:, VTK_TO_DOLFINX_HEX]
    else:
        ufl_cell, cells = ufl.tetrahedron, P.cells
    used = np.zeros(P.num_nodes, dtype=bool)
    used[P.cells.ravel()] = True
    if not used.all():
        raise OracleError(f"{np.count_nonzero(~used)} input nodes belong to no cell "
                          f"(first: {np.flatnonzero(~used)[:5].tolist()}); the oracle needs every node in a cell")
    domain = ufl.Mesh(ufl.VectorElement("Lagrange", ufl_cell, 1))
    points = P.points
    if comm.rank != 0:   # rank 0 hands the whole mesh to the partitioner, which distributes it
        cells, points = np.zeros((0, cells.shape[1]), dtype=cells.dtype), np.zeros((0, 3))
    mesh = dolfinx.mesh.create_mesh(comm, cells, points, domain)

    tdim = mesh.topology.dim
    npc = cells.shape[1]
    geom_input = np.asarray(mesh.geometry.input_global_indices, dtype=np.int64)
    node_to_geom = np.full(P.num_nodes, -1, dtype=np.int64)
    node_to_geom[geom_input] = np.arange(len(geom_input))
    mesh.topology.create_connectivity(tdim, 0)
    c2v = mesh.topology.connectivity(tdim, 0).array.reshape(-1, npc)
    gdm = mesh.geometry.dofmap.array.reshape(-1, npc)
    # With a degree-1 coordinate element the cell's geometry nodes and vertices share local order.
    vertex_of_geom = np.empty(len(geom_input), dtype=np.int64)
    vertex_of_geom[gdm.ravel()] = c2v.ravel()
    cell_to_input = np.asarray(mesh.topology.original_cell_index, dtype=np.int64)

    # Sanity checks of the bookkeeping (cheap, and the whole oracle depends on them).
    if not np.array_equal(mesh.geometry.x, P.points[geom_input]):
        raise OracleError("internal: geometry nodes do not match the input points after reordering")
    input_cells_as_vertices = vertex_of_geom[node_to_geom[P.cells[cell_to_input]]]
    if not np.array_equal(np.sort(input_cells_as_vertices, axis=1), np.sort(c2v, axis=1)):
        raise OracleError("internal: cell-vertex map does not match the input cells after reordering")
    node_to_vertex = np.full(P.num_nodes, -1, dtype=np.int64)
    node_to_vertex[geom_input] = vertex_of_geom
    maps = MeshMaps(node_to_geom=node_to_geom, node_to_vertex=node_to_vertex,
                    cell_to_input=cell_to_input, block=P.block[cell_to_input], geom_input=geom_input,
                    num_input_cells=P.num_cells)
    return mesh, maps


# ==============================================================================================
# 3. The energy: Psi first, then residual and tangent by ufl.derivative
# ==============================================================================================

def kinematics(u):
    I = ufl.Identity(3)
    F = I + ufl.grad(u)
    C = F.T * F
    J = ufl.det(F)
    return I, F, C, J


def psi_neo_hookean(u, p, mu, kappa):
    """Decoupled neo-Hookean in perturbed-Lagrangian mixed form."""
    _, _, C, J = kinematics(u)
    return mu / 2 * (J ** (-2.0 / 3.0) * ufl.tr(C) - 3) + p * (J - 1) - p ** 2 / (2 * kappa)


def psi_svk(u, p, mu, lam, kappa):
    """St Venant-Kirchhoff; the volumetric penalty kappa/2 (J-1)^2 is swapped for its mixed form so
    that p = kappa (J - 1) in every material (eliminating p recovers Psi_svk exactly)."""
    I, _, C, J = kinematics(u)
    E = (C - I) / 2
    psi_u = lam / 2 * ufl.tr(E) ** 2 + mu * ufl.tr(E * E)
    return psi_u - kappa / 2 * (J - 1) ** 2 + p * (J - 1) - p ** 2 / (2 * kappa)


@dataclass
class Discretisation:
    mesh: object
    maps: MeshMaps
    element: ElementChoice
    quadrature_degree: int
    W: object                    # mixed space (u, p)
    w: object                    # the unknown (u, p)
    Pi: object                   # UFL total potential
    R: object                    # UFL residual (1-form)
    K: object                    # UFL tangent (2-form)
    R_form: object = None        # compiled forms
    K_form: object = None
    J_expr: object = None        # UFL J, for the minimum-J check
    R_internal_form: object = None   # internal virtual work alone, when R also holds contact terms
    u_dofs: np.ndarray = None    # W dofs of the displacement
    p_dofs: np.ndarray = None    # W dofs of the pressure
    materials: list = field(default_factory=list)


def discretise(P: Problem, element: str, quadrature_degree: int | None = None) -> Discretisation:
    if element not in ELEMENTS:
        raise OracleError(f"unknown element {element!r} (choose from {', '.join(ELEMENTS)})")
    el = ELEMENTS[element]
    if P.cell_type != el.cell:
        hint = "use q1p0 or q2q1 for hexahedra" if P.cell_type == "hexahedron" else \
            "use p2p1 for tetrahedra (P1/P0 is not inf-sup stable)"
        raise OracleError(f"element {element} needs {el.cell} cells but the mesh has {P.cell_type}: {hint}")
    qdeg = quadrature_degree or el.quadrature_degree
    mesh, maps = build_mesh(P)
    cell = mesh.ufl_cell()

    Ve = ufl.VectorElement("Lagrange", cell, el.u_degree)
    Qe = ufl.FiniteElement(el.p_family, cell, el.p_degree)
    W = dolfinx.fem.FunctionSpace(mesh, ufl.MixedElement([Ve, Qe]))
    w = dolfinx.fem.Function(W, name="u_p")
    u, p = ufl.split(w)

    # Materials per cell from the `block` cell data: one integration subdomain per element set.
    ncell = mesh.topology.index_map(3).size_local
    tags = dolfinx.mesh.meshtags(mesh, 3, np.arange(ncell, dtype=np.int32), maps.block[:ncell].astype(np.int32))
    dx = ufl.Measure("dx", domain=mesh, subdomain_data=tags, metadata={"quadrature_degree": qdeg})

    Pi = 0
    materials = []
    for es in P.element_sets:
        idx = int(es["index"])
        ncells_set = mesh.comm.allreduce(int(np.count_nonzero(maps.block[:ncell] == idx)), op=MPI.SUM)
        if ncells_set == 0:
            continue
        m = es["material"]
        mu_, lam_, kappa_ = lame_from_E_nu(float(m["E"]), float(m["nu"]))
        mu = dolfinx.fem.Constant(mesh, PETSc.ScalarType(mu_))
        kappa = dolfinx.fem.Constant(mesh, PETSc.ScalarType(kappa_))
        if m["model"] == "neo_hookean":
            psi = psi_neo_hookean(u, p, mu, kappa)
        else:
            lam = dolfinx.fem.Constant(mesh, PETSc.ScalarType(lam_))
            psi = psi_svk(u, p, mu, lam, kappa)
        Pi = Pi + psi * dx(idx)
        materials.append({"set": es.get("name"), "index": idx, "model": m["model"], "E": float(m["E"]),
                          "nu": float(m["nu"]), "mu": mu_, "kappa": kappa_, "lambda": lam_,
                          "cells": ncells_set})

    R = ufl.derivative(Pi, w, ufl.TestFunction(W))          # internal virtual work (and constraint)
    K = ufl.derivative(R, w, ufl.TrialFunction(W))          # consistent tangent
    d = Discretisation(mesh=mesh, maps=maps, element=el, quadrature_degree=qdeg, W=W, w=w, Pi=Pi, R=R, K=K,
                       materials=materials)
    d.R_form = dolfinx.fem.form(R)
    d.K_form = dolfinx.fem.form(K)
    d.J_expr = ufl.det(ufl.Identity(3) + ufl.grad(u))
    d.u_dofs = np.sort(W.sub(0).collapse()[1]).astype(np.int64)
    d.p_dofs = np.sort(W.sub(1).collapse()[1]).astype(np.int64)
    return d


# ==============================================================================================
# 4. Node sets -> dofs, located topologically
#
# Q1: a node is a vertex, its dofs are the vertex dofs. Q2/P2: also the edge/face dofs of the
# exterior facets all of whose vertices are in the set, and of the exterior edges with both ends in
# the set (so a loaded face is constrained, mid-side nodes included; an interior edge or facet
# whose vertices happen to lie on the surface is not). BC sets are surface sets in every case. Geometric location is not used: on mixed and
# P2 spaces it picks the wrong dofs.
# ==============================================================================================

def set_entities(d: Discretisation, nodes: np.ndarray) -> dict:
    mesh = d.mesh
    verts = d.maps.node_to_vertex[nodes]
    verts = np.unique(verts[verts >= 0]).astype(np.int32)   # this rank's vertices of the set
    ents = {0: verts}
    if d.element.u_degree >= 2:
        im0 = mesh.topology.index_map(0)
        inset = np.zeros(im0.size_local + im0.num_ghosts, dtype=bool)
        inset[verts] = True
        mesh.topology.create_connectivity(2, 3)
        ext_f = np.asarray(dolfinx.mesh.exterior_facet_indices(mesh.topology), dtype=np.int32)
        mesh.topology.create_connectivity(2, 0)
        f2v = mesh.topology.connectivity(2, 0)
        nvf = len(f2v.links(0))
        nf = len(f2v.offsets) - 1
        facets = ext_f[inset[f2v.array.reshape(nf, nvf)[ext_f]].all(axis=1)]
        mesh.topology.create_connectivity(2, 1)
        mesh.topology.create_connectivity(1, 0)
        f2e, e2v = mesh.topology.connectivity(2, 1), mesh.topology.connectivity(1, 0)
        nvf_e = len(f2e.links(0))
        ext_edges = np.unique(f2e.array.reshape(nf, nvf_e)[ext_f])
        ne = len(e2v.offsets) - 1
        edges = ext_edges[inset[e2v.array.reshape(ne, 2)[ext_edges]].all(axis=1)]
        ents[2], ents[1] = facets.astype(np.int32), edges.astype(np.int32)
    return ents


def locate_set_dofs(d: Discretisation, nodes: np.ndarray, comp: int):
    """(W dofs, collapsed-space dofs) of displacement component `comp` on the node set."""
    Wc = d.W.sub(0).sub(comp)
    Vc, _ = Wc.collapse()
    # every rank calls locate_dofs_topological for every dimension (it communicates), empty or not
    pairs = [dolfinx.fem.locate_dofs_topological((Wc, Vc), dim, e) for dim, e in set_entities(d, nodes).items()]
    pairs = [(a, b) for a, b in pairs if len(a)]   # each: [W dofs, collapsed-space dofs]
    if not pairs:
        return np.zeros(0, dtype=np.int32), np.zeros(0, dtype=np.int32), Vc
    both = np.unique(np.concatenate([np.stack([np.asarray(a), np.asarray(b)], axis=1) for a, b in pairs]), axis=0)
    return both[:, 0].astype(np.int32), both[:, 1].astype(np.int32), Vc


@dataclass
class BC:
    name: str
    comp: int
    target: float                # final prescribed value
    g: object                    # Function on the collapsed component space
    dofs_W: np.ndarray
    bc: object                   # dolfinx DirichletBC


def make_bcs(d: Discretisation, P: Problem) -> list:
    out = []
    prescribed = {}                      # W dof -> (final value, BC set) to catch conflicts
    for spec in P.boundary_conditions:
        nodes = P.node_sets[spec["set"]]
        for comp in spec.get("dofs", [0, 1, 2]):
            target = 0.0 if spec["kind"] == "fixed" else float(spec["value"][comp])
            dW, dV, Vc = locate_set_dofs(d, nodes, comp)
            for dof in dW.tolist():
                prev = prescribed.setdefault(dof, (target, spec["set"]))
                if prev[0] != target:
                    raise OracleError(f"conflicting boundary conditions: component {comp} of a node in sets "
                                      f"{prev[1]!r} and {spec['set']!r} is prescribed {prev[0]} and {target}")
            g = dolfinx.fem.Function(Vc)
            bc = dolfinx.fem.dirichletbc(g, [dW, dV], d.W.sub(0).sub(comp))
            out.append(BC(spec["set"], comp, target, g, dW, bc))
    return out


def set_load_factor(bcs: list, t: float) -> None:
    for b in bcs:
        b.g.x.array[:] = t * b.target


# ==============================================================================================
# 5. Newton with MUMPS LU, adaptive load increments
# ==============================================================================================

class Newton:
    """Full Newton on R(w) = 0 with Dirichlet rows imposed as in dolfinx's NonlinearProblem
    (lifting), so the first iteration of an increment is the tangent predictor. Converged when both
    the displacement rows and the pressure rows of the free residual fall below
    rtol * (their size at the start of the increment) + atol, atol = 1e-14 of natural scales
    (E_max L^2 for forces, the bounding-box volume for the constraint rows)."""

    def __init__(self, d: Discretisation, bcs: list, rtol=1e-10, max_it=25, force_scale=1.0, vol_scale=1.0):
        self.d, self.bcs, self.rtol, self.max_it = d, bcs, rtol, max_it
        self.atol_u, self.atol_p = 1e-14 * force_scale, 1e-14 * vol_scale
        self.A = dolfinx.fem.petsc.create_matrix(d.K_form)
        self.b = dolfinx.fem.petsc.create_vector(d.R_form)
        self.dw = self.A.createVecRight()
        self.ksp = PETSc.KSP().create(d.mesh.comm)
        self.ksp.setOperators(self.A)
        prefix = f"oracle_newton_{id(self)}_"
        self.ksp.setOptionsPrefix(prefix)
        opts = PETSc.Options()
        opts[prefix + "ksp_type"] = "preonly"
        opts[prefix + "pc_type"] = "lu"
        opts[prefix + "pc_factor_mat_solver_type"] = "mumps"
        self.ksp.setFromOptions()
        n = d.W.dofmap.index_map.size_local * d.W.dofmap.index_map_bs
        # masks over this rank's owned rows (located dofs may include ghosts: index >= n)
        bc_mask = np.zeros(n, dtype=bool)
        for b in bcs:
            bc_mask[b.dofs_W[b.dofs_W < n]] = True
        self.bc_mask = bc_mask
        self.u_free = np.zeros(n, dtype=bool)
        self.u_free[d.u_dofs[d.u_dofs < n]] = True
        self.u_free &= ~bc_mask
        self.p_rows = np.zeros(n, dtype=bool)
        self.p_rows[d.p_dofs[d.p_dofs < n]] = True

    def residual(self):
        d, b, x = self.d, self.b, self.d.w.vector
        bcs = [bb.bc for bb in self.bcs]
        with b.localForm() as bl:
            bl.set(0.0)
        dolfinx.fem.petsc.assemble_vector(b, d.R_form)
        dolfinx.fem.petsc.apply_lifting(b, [d.K_form], bcs=[bcs], x0=[x], scale=-1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        dolfinx.fem.petsc.set_bc(b, bcs, x, -1.0)
        a = b.array
        return gnorm(a[self.u_free]), gnorm(a[self.p_rows]), gnorm(a[self.bc_mask])

    def solve(self, verbose=False):
        d = self.d
        hist = []
        r0u = r0p = None
        for it in range(self.max_it + 1):
            ru, rp, rbc = self.residual()
            hist.append((ru, rp))
            if not (np.isfinite(ru) and np.isfinite(rp)):
                return False, it, hist, "residual not finite (inverted element?)"
            if it == 0:
                r0u, r0p = ru, rp
            if verbose:
                log(f"    it {it:2d}: |R_u| {ru:.3e}  |R_p| {rp:.3e}  |bc| {rbc:.1e}")
            if rbc == 0.0 and ru <= self.rtol * r0u + self.atol_u and rp <= self.rtol * r0p + self.atol_p:
                return True, it, hist, "converged"
            tol_u, tol_p = self.rtol * r0u + self.atol_u, self.rtol * r0p + self.atol_p
            if it >= 3 and rbc == 0.0 and ru <= 1e3 * tol_u and rp <= 1e3 * tol_p and ru > 0.5 * hist[-2][0]:
                # quadratic convergence has stopped within 1e3 of the tolerance: round-off floor
                log(f"    note: residual stagnates at {ru:.2e} (tolerance {tol_u:.2e}): accepted as round-off")
                return True, it, hist, "converged (round-off floor)"
            if it > 0 and ru > 1e8 * max(r0u, self.atol_u):
                return False, it, hist, "diverging"
            if it == self.max_it:
                break
            self.A.zeroEntries()
            dolfinx.fem.petsc.assemble_matrix(self.A, d.K_form, bcs=[bb.bc for bb in self.bcs])
            self.A.assemble()
            self.ksp.solve(self.b, self.dw)
            reason = self.ksp.getConvergedReason()
            if reason < 0:
                return False, it, hist, f"linear solve failed (KSP reason {reason})"
            d.w.vector.axpy(-1.0, self.dw)
            d.w.x.scatter_forward()
        return False, self.max_it, hist, f"no convergence in {self.max_it} iterations"


def solve_static(d: Discretisation, bcs: list, increments=20, rtol=1e-10, max_it=25, max_halvings=8,
                 verbose=False, force_scale=1.0, vol_scale=1.0):
    """Load factor t from 0 to 1 in `increments` equal steps, each halved on failure (and grown
    back after two successes); raises OracleError after `max_halvings` halvings of one step."""
    newton = Newton(d, bcs, rtol=rtol, max_it=max_it, force_scale=force_scale, vol_scale=vol_scale)
    dt0 = 1.0 / increments
    t, dt, level, streak = 0.0, dt0, 0, 0
    steps = []
    t_start = time.perf_counter()
    while t < 1.0 - 1e-12:
        t_new = min(1.0, t + dt)
        if 1.0 - t_new < 1e-9:
            t_new = 1.0
        saved = d.w.x.array.copy()
        set_load_factor(bcs, t_new)
        tic = time.perf_counter()
        ok, its, hist, why = newton.solve(verbose=verbose)
        if ok:
            steps.append({"t": t_new, "dt": t_new - t, "newton_iterations": its,
                          "residual_u": [float(h[0]) for h in hist], "wall_s": time.perf_counter() - tic})
            log(f"increment {len(steps):3d}  t = {t_new:.6f}  dt = {t_new - t:.3e}: {its} Newton iterations, "
                f"|R_u| {hist[0][0]:.2e} -> {hist[-1][0]:.2e}")
            t = t_new
            streak += 1
            if level > 0 and streak >= 2:
                level -= 1
                dt = dt0 / 2 ** level
                streak = 0
        else:
            d.w.x.array[:] = saved
            d.w.x.scatter_forward()
            level += 1
            streak = 0
            log(f"increment t = {t_new:.6f} failed ({why}); halving dt to {dt0 / 2 ** level:.3e}")
            if level > max_halvings:
                raise OracleError(f"Newton failed at load factor {t_new:.6f} after {max_halvings} halvings of "
                                  f"the increment (last: {why}); the problem may be past a limit point or "
                                  f"elements inverted; try more --increments")
            dt = dt0 / 2 ** level
    return steps, time.perf_counter() - t_start


# ==============================================================================================
# 6. Post-processing: displacements at the input nodes, reactions, J, stability
# ==============================================================================================

def geometry_vertex_dofs(d: Discretisation, V) -> np.ndarray:
    """Dof (block) index of each of this rank's geometry nodes (owned and ghost), in geometry
    order, in a collapsed Lagrange space V. The first dofs of a Lagrange cell are its vertex dofs,
    in the vertex order of the geometry."""
    gdm = d.mesh.geometry.dofmap.array.reshape(d.maps.cell_to_input.size, -1)
    nv = gdm.shape[1]
    vdm = V.dofmap.list.array.reshape(gdm.shape[0], -1)
    dof_of_geom = np.empty(d.mesh.geometry.x.shape[0], dtype=np.int64)
    dof_of_geom[gdm.ravel()] = vdm[:, :nv].ravel()
    xd = V.tabulate_dof_coordinates()[dof_of_geom]
    if not np.allclose(xd, d.mesh.geometry.x, rtol=0, atol=1e-12 * max(1.0, np.abs(xd).max(initial=0.0))):
        raise OracleError("internal: vertex dofs do not sit at the input nodes")
    return dof_of_geom


def node_dofs(d: Discretisation, V) -> np.ndarray:
    """Dof (block) index of each input node in a collapsed Lagrange space V, input order (one
    process: the contact terms use it; under MPI they are refused before this is reached)."""
    if d.mesh.comm.size > 1:
        raise OracleError("internal: node_dofs needs the whole mesh on one process")
    return geometry_vertex_dofs(d, V)[d.maps.node_to_geom]


def vertex_values(d: Discretisation, f) -> np.ndarray:
    """Values of a collapsed (vector or scalar) Lagrange Function at the input nodes, input order
    (gathered from every rank)."""
    V = f.function_space
    vals = f.x.array.reshape(-1, V.dofmap.index_map_bs)[geometry_vertex_dofs(d, V)]
    n = d.maps.node_to_geom.size
    return gather_by_index(n, d.maps.geom_input, vals, "vertex values").squeeze()


def displacement_at_nodes(d: Discretisation) -> np.ndarray:
    return vertex_values(d, d.w.sub(0).collapse())


def pressure_output(d: Discretisation):
    """('cell', values in input cell order) for DG0, ('point', values at input nodes) otherwise."""
    ph = d.w.sub(1).collapse()
    if d.element.p_degree == 0:
        dm = ph.function_space.dofmap.list.array
        return "cell", gather_by_index(d.maps.num_input_cells, d.maps.cell_to_input, ph.x.array[dm],
                                       "cell pressures")
    return "point", vertex_values(d, ph)


def reaction_forces(d: Discretisation, P: Problem) -> dict:
    """Resultant internal force on each loaded set: the residual of the internal virtual work,
    assembled without boundary conditions, summed over the set's displacement dofs (for Q2/P2 the
    vertex, edge and face dofs of its facets). Sign: at equilibrium the internal force balances the
    support, so this is the force the supports apply to the body; for a stretched body it points
    along the stretch."""
    b = dolfinx.fem.petsc.assemble_vector(d.R_form if d.R_internal_form is None else d.R_internal_form)
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    r = b.array.copy()          # this rank's owned rows
    out = {}
    comm = d.mesh.comm
    for name in P.loaded_sets:
        nodes = P.node_sets[name]
        sums = []
        for c in range(3):
            dofs = locate_set_dofs(d, nodes, c)[0]
            sums.append(comm.allreduce(float(r[dofs[dofs < r.size]].sum()), op=MPI.SUM))
        out[name] = sums
    return out


def min_jacobian(d: Discretisation) -> float:
    """min J over the cells' vertices and centres (reference points), a check of no inversion."""
    import basix
    ct = basix.CellType.hexahedron if d.element.cell == "hexahedron" else basix.CellType.tetrahedron
    X = basix.geometry(ct)
    X = np.vstack([X, X.mean(axis=0)])
    expr = dolfinx.fem.Expression(d.J_expr, X)
    vals = expr.eval(np.arange(d.mesh.topology.index_map(3).size_local, dtype=np.int32))
    return float(d.mesh.comm.allreduce(float(np.min(vals, initial=np.inf)), op=MPI.MIN))


def stability(d: Discretisation, bcs: list, max_dofs=6000) -> dict:
    """Smallest eigenvalues of the tangent at the solution, constrained dofs removed and the
    pressure condensed: S = K_uu - K_up K_pp^-1 K_pu (K_pp is diagonal for DG0 pressure). Also the
    inertia of the full (u, p) tangent from a MUMPS LDL^T factorisation (Sylvester: the number of
    negative eigenvalues of S = negatives of the saddle matrix - pressure dofs) as a cross-check."""
    import scipy.sparse as sp
    if d.mesh.comm.size > 1:
        raise OracleError("--stability runs in serial only (it condenses the whole tangent on one process); "
                          "run it without mpirun")
    A = dolfinx.fem.petsc.assemble_matrix(d.K_form)
    A.assemble()
    ia, ja, va = A.getValuesCSR()
    n = A.getSize()[0]
    K = sp.csr_matrix((va, ja, ia), shape=(n, n))
    constrained = np.unique(np.concatenate([b.dofs_W for b in bcs])) if bcs else np.array([], dtype=np.int64)
    uf = np.setdiff1d(d.u_dofs, constrained)
    pd = d.p_dofs
    res = {"n_free_displacement_dofs": int(len(uf)), "n_pressure_dofs": int(len(pd)),
           "units": "N/m (condensed displacement stiffness)"}
    if len(uf) > max_dofs:
        msg = (f"dense eigen-analysis refused: {len(uf)} free displacement dofs > {max_dofs} "
               f"(raise --max-stability-dofs, or use q1p0 / a coarser mesh); only the inertia is reported")
        log("stability: " + msg)
        res.update({"min_eigenvalue": None, "stable": None, "n_negative": None, "dense_eigenvalues": msg})
    else:
        Kuu = K[uf][:, uf].toarray()
        Kup = K[uf][:, pd].toarray()
        Kpu = K[pd][:, uf].toarray()
        Kpp = K[pd][:, pd]
        if d.element.p_degree == 0:
            S = Kuu - Kup @ (Kpu / Kpp.diagonal()[:, None])
        else:
            S = Kuu - Kup @ np.linalg.solve(Kpp.toarray(), Kpu)
        asym = float(np.linalg.norm(S - S.T) / max(np.linalg.norm(S), 1e-300))
        import scipy.linalg
        S = (S + S.T) / 2
        ev = scipy.linalg.eigvalsh(S)
        tol = 1e-10 * np.abs(ev).max()
        n_neg = int(np.sum(ev < -tol))
        # the lowest modes, and how much of each is y-displacement (out-of-plane buckling of the
        # column shows as a y fraction near 1; modes in the x-z plane have y fraction near 0)
        k = min(len(ev), max(6, n_neg + 2))
        _, vecs = scipy.linalg.eigh(S, subset_by_index=[0, k - 1])
        is_y = np.isin(uf, np.asarray(d.W.sub(0).sub(1).collapse()[1]))
        yfrac = (vecs[is_y] ** 2).sum(axis=0) / (vecs ** 2).sum(axis=0)
        res.update({"min_eigenvalue": float(ev[0]), "smallest_eigenvalues": [float(e) for e in ev[:k]],
                    "smallest_modes_y_fraction": [float(f) for f in yfrac],
                    "max_eigenvalue": float(ev[-1]), "stable": bool(ev[0] > tol),
                    "n_negative": n_neg, "relative_asymmetry": asym})
    # Cross-check by inertia of the saddle-point tangent (MUMPS LDL^T).
    try:
        keep = np.setdiff1d(np.arange(n), constrained).astype(np.int32)
        isk = PETSc.IS().createGeneral(keep, comm=d.mesh.comm)
        Ak = A.createSubMatrix(isk, isk)
        Ak.setOption(PETSc.Mat.Option.SYMMETRIC, True)
        ksp = PETSc.KSP().create(d.mesh.comm)
        ksp.setOperators(Ak)
        ksp.setType("preonly")
        prefix = f"oracle_inertia_{id(ksp)}_"
        ksp.setOptionsPrefix(prefix)
        opts = PETSc.Options()
        opts[prefix + "mat_mumps_icntl_24"] = 1     # null-pivot detection, needed for the inertia
        pc = ksp.getPC()
        pc.setType("cholesky")
        pc.setFactorSolverType("mumps")
        ksp.setFromOptions()
        pc.setUp()
        nneg, nzero, npos = pc.getFactorMatrix().getInertia()
        res["inertia_saddle"] = {"negative": int(nneg), "zero": int(nzero), "positive": int(npos)}
        res["n_negative_by_inertia"] = int(nneg) - int(len(pd))
        if res["stable"] is None:
            res["stable"] = bool(res["n_negative_by_inertia"] == 0 and nzero == 0)
    except Exception as e:  # pragma: no cover - diagnostic only
        res["inertia_saddle"] = f"unavailable: {e}"
    return res



# ==============================================================================================
# 7. Frictionless contact against a rigid analytic ellipsoid: penalty + augmented Lagrangian
#
# Gap: phi(x) = s (1 - r(x)) / |grad r(x)|, r = |(x - c) / a| the ellipsoid's normalised radius at
# the current position x = X + u, s = +1 for a body inside the ellipsoid (a brain in its skull),
# -1 outside; phi < 0 is a penetration. It is a first-order signed distance: exact for a sphere,
# and on an ellipsoid its zero set is the surface exactly and its error grows with phi^2 (only
# its sign and zero matter at a converged contact).
# Energy added to Pi (frictionless, so a potential exists):
#     Pi_c = int_(boundary) chi / (2k) <lam - k phi>_+^2 dA          (lam = 0: k/2 <-phi>_+^2)
# chi = 1 at the slave nodes (0 elsewhere), lam >= 0 the augmented-Lagrangian multiplier (contact
# pressure, a P1 field), k the penalty [Pa/m], over the slave surface (boundary facets all of whose
# vertices are slave nodes). The integral uses a NODAL quadrature rule on the
# boundary facets (points at the facet's vertices, weights = facet reference area / vertices),
# so the constraint is sampled at the surface nodes, exactly like the node-to-surface contact of
# the Rust solver; Gauss points on flat faces would see the chord sag between nodes (penetration
# of the facet interior while the nodes are outside), which stalls the contact and makes the
# contact area depend on k. Augmented Lagrangian (Uzawa) updates at the final load: lam <-
# <lam - k phi>_+ at the nodes, then Newton again, until the largest penetration is below
# `al_tol` or `al_updates` updates were made.
# ==============================================================================================

def nodal_facet_measure(mesh, facets=None):
    """ds with the custom nodal rule: the facet's vertices, equal weights summing to its
    reference area; restricted to `facets` (exterior facet indices, tagged 1) when given."""
    # tuples, not arrays: UFL hashes the metadata into the form signature
    if mesh.topology.cell_type == dolfinx.mesh.CellType.hexahedron:
        pts, wts = ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)), (0.25,) * 4
    else:
        pts, wts = ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0)), (1.0 / 6.0,) * 3
    md = {"quadrature_rule": "custom", "quadrature_points": pts, "quadrature_weights": wts, "quadrature_degree": 1}
    if facets is None:
        return ufl.Measure("ds", domain=mesh, metadata=md)
    facets = np.asarray(facets, dtype=np.int32)
    tags = dolfinx.mesh.meshtags(mesh, 2, facets, np.ones(len(facets), dtype=np.int32))
    return ufl.Measure("ds", domain=mesh, subdomain_data=tags, metadata=md)(1)


def slave_facets(d: Discretisation, nodes: np.ndarray) -> np.ndarray:
    """Exterior facets all of whose vertices are slave nodes: the slave surface. (A facet of the
    sides of a body with one edge on a partial slave set does not belong to it.)"""
    mesh = d.mesh
    inset = np.zeros(mesh.topology.index_map(0).size_local, dtype=bool)
    inset[d.maps.node_to_vertex[nodes]] = True
    mesh.topology.create_connectivity(2, 3)
    ext_f = np.asarray(dolfinx.mesh.exterior_facet_indices(mesh.topology), dtype=np.int32)
    mesh.topology.create_connectivity(2, 0)
    f2v = mesh.topology.connectivity(2, 0)
    nf = mesh.topology.index_map(2).size_local
    return np.sort(ext_f[inset[f2v.array.reshape(nf, len(f2v.links(0)))[ext_f]].all(axis=1)])


class EllipsoidContact:
    """Adds the contact energy to a Discretisation (in place) and keeps what the AL updates and
    the statistics need."""

    def __init__(self, d: Discretisation, P: Problem, penalty: float):
        spec = P.contact
        if d.element.u_degree != 1:
            raise OracleError(f"contact is implemented for Q1 displacements (element q1p0); {d.element.name} has "
                              f"mid-side nodes the nodal contact rule does not sample")
        if not penalty > 0:
            raise OracleError(f"contact penalty must be > 0 (got {penalty})")
        self.spec, self.P, self.k = spec, P, float(penalty)
        mesh = d.mesh
        V1 = dolfinx.fem.FunctionSpace(mesh, ("Lagrange", 1))
        self.V1, self.dofs1 = V1, node_dofs(d, V1)
        self.slave = spec.slave_nodes
        self.chi = dolfinx.fem.Function(V1)
        self.chi.x.array[self.dofs1[self.slave]] = 1.0
        self.lam = dolfinx.fem.Function(V1, name="contact_multiplier")
        kc = dolfinx.fem.Constant(mesh, PETSc.ScalarType(self.k))
        u, _ = ufl.split(d.w)
        x = ufl.SpatialCoordinate(mesh) + u
        c, a = spec.center.tolist(), spec.semi_axes.tolist()
        y = [(x[i] - c[i]) / a[i] for i in range(3)]
        r = ufl.sqrt(sum(yi * yi for yi in y))
        grad_r = ufl.sqrt(sum((y[i] / a[i]) ** 2 for i in range(3))) / r
        s = 1.0 if spec.side == "inside" else -1.0
        phi = s * (1.0 - r) / grad_r
        g = self.lam - kc * phi
        gp = ufl.conditional(ufl.gt(g, 0.0), g, 0.0)
        facets = slave_facets(d, self.slave)
        if len(facets) == 0:
            raise OracleError(f"contact slave set {spec.slave_set!r}: no boundary facet has all its vertices in the "
                              f"set (the slave surface is empty)")
        dsn = nodal_facet_measure(mesh, facets)
        self.num_slave_facets = int(len(facets))
        Pi_c = self.chi * gp ** 2 / (2.0 * kc) * dsn
        # the residual's own test function: with a cold FFCx cache (V1's element compiled in
        # this process) a second ufl.TestFunction(d.W) was taken for a different Argument and
        # UFL refused the sum ("Found different Arguments with same number and part")
        (v,) = d.R.arguments()
        R_c = ufl.derivative(Pi_c, d.w, v)
        d.R_internal_form = d.R_form
        d.Pi = d.Pi + Pi_c
        d.R = d.R + R_c
        d.K = ufl.derivative(d.R, d.w, ufl.TrialFunction(d.W))
        d.R_form = dolfinx.fem.form(d.R)
        d.K_form = dolfinx.fem.form(d.K)
        self.Rc_form = dolfinx.fem.form(R_c)
        # nodal (reference) area of the slave nodes: the same rule on chi * v
        av = dolfinx.fem.petsc.assemble_vector(dolfinx.fem.form(self.chi * ufl.TestFunction(V1) * dsn))
        self.area = av.array[self.dofs1].copy()
        # W dofs of each displacement component at each input node (for the nodal contact forces)
        self.u_dofs_nodes = np.empty((P.num_nodes, 3), dtype=np.int64)
        for comp in range(3):
            Vc, wmap = d.W.sub(0).sub(comp).collapse()
            self.u_dofs_nodes[:, comp] = np.asarray(wmap)[node_dofs(d, Vc)]
        self.d = d

    def state(self) -> dict:
        """Gap, multiplier and contact pressure <lam - k phi>_+ at the slave nodes."""
        u = displacement_at_nodes(self.d)
        phi = ellipsoid_gap(self.P.points[self.slave] + u[self.slave], self.spec)
        lam = self.lam.x.array[self.dofs1[self.slave]].copy()
        return {"u": u, "phi": phi, "lam": lam, "pressure": np.maximum(lam - self.k * phi, 0.0)}

    def augment(self, newton: "Newton", updates: int, al_tol: float, verbose=False) -> list:
        hist = []
        for i in range(updates):
            st = self.state()
            pen = float(max(0.0, -st["phi"].min()))
            if pen <= al_tol:
                break
            self.lam.x.array[self.dofs1[self.slave]] = st["pressure"]
            self.lam.x.scatter_forward()
            tic = time.perf_counter()
            ok, its, h, why = newton.solve(verbose=verbose)
            if not ok:
                raise OracleError(f"augmented-Lagrangian update {i + 1}: Newton failed ({why}); try a smaller "
                                  f"--contact-penalty or more --increments")
            st = self.state()
            hist.append({"update": i + 1, "newton_iterations": its, "wall_s": time.perf_counter() - tic,
                         "max_penetration_before_m": pen, "max_penetration_after_m": float(max(0.0, -st["phi"].min())),
                         "residual_u": [float(x[0]) for x in h]})
            log(f"AL update {i + 1}: {its} Newton iterations, max penetration {pen:.3e} -> "
                f"{hist[-1]['max_penetration_after_m']:.3e} m")
        return hist

    def summary(self) -> tuple[dict, dict]:
        """(result.json 'contact' entry, nodal arrays for contact.npz)."""
        st = self.state()
        phi, pres = st["phi"], st["pressure"]
        b = dolfinx.fem.petsc.assemble_vector(self.Rc_form)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        f_body = -b.array[self.u_dofs_nodes]           # force the master applies to the body, per node
        active = pres > 0.0
        tol = self.spec.tolerance
        pen = np.maximum(-phi, 0.0)
        area = self.area[self.slave]
        spec = self.spec
        out = {
            "master": spec.master, "side": spec.side, "slave_set": spec.slave_set,
            "num_slave_nodes": int(len(self.slave)), "num_slave_facets": self.num_slave_facets,
            "gap": "phi = s (1 - r) / |grad r|, r = |(x - c) / a| (first-order signed distance, exact for a sphere)",
            "quadrature": "nodal: the vertices of each boundary facet",
            "penalty_k_Pa_per_m": self.k,
            "max_penetration_m": float(pen.max()),
            "mean_penetration_active_m": float(pen[active].mean()) if active.any() else 0.0,
            "nodes_in_contact": int(active.sum()),
            "nodes_within_tolerance": int(np.count_nonzero(phi < tol)),
            "tolerance_m": tol,
            "contact_area_reference_m2": float(area[active].sum()),
            "contact_force_resultant_N": f_body.sum(axis=0).tolist(),
            "contact_force_magnitude_sum_N": float(np.linalg.norm(f_body, axis=1).sum()),
            "max_contact_pressure_Pa": float(pres.max()),
            "min_gap_m": float(phi.min()), "max_gap_m": float(phi.max()),
        }
        arrays = {"slave_nodes": self.slave, "gap_m": phi, "pressure_Pa": pres, "multiplier_Pa": st["lam"],
                  "nodal_area_m2": area, "force_N": f_body[self.slave]}
        return out, arrays

# ==============================================================================================
# 8. Driver
# ==============================================================================================

def versions() -> dict:
    import basix
    import ffcx
    import petsc4py
    v = PETSc.Sys.getVersion()
    out = {"python": platform.python_version(), "dolfinx": dolfinx.__version__, "basix": basix.__version__,
           "ufl": ufl.__version__, "ffcx": ffcx.__version__, "petsc": f"{v[0]}.{v[1]}.{v[2]}",
           "petsc4py": petsc4py.__version__, "numpy": np.__version__}
    try:
        q = subprocess.run(["dpkg-query", "-W", "-f", "${Version}", "libmumps-5.5"], capture_output=True,
                           text=True, timeout=5)
        if q.returncode == 0 and q.stdout:
            out["mumps"] = q.stdout.strip()
    except Exception:
        pass
    return out


def run(problem_dir: str, element: str, out_dir: str, increments: int = 20, quadrature_degree: int | None = None,
        rtol: float = 1e-10, max_it: int = 25, max_halvings: int = 8, do_stability: bool = False,
        verbose: bool = False, max_stability_dofs: int = 6000, contact_penalty: float = 1e7,
        al_updates: int = 4, al_tol: float = 1e-7) -> dict:
    """Solve, write displacement.npy, oracle.vtu and result.json into out_dir, return the result.
    A problem with a `contact` block also gets contact.npz (gap, pressure, forces at the slave
    nodes) and result["contact"]."""
    t0 = time.perf_counter()
    P = read_problem(problem_dir)
    log(f"{problem_dir}: {P.num_nodes} nodes, {P.num_cells} {P.cell_type} cells, element {element}")
    d = discretise(P, element, quadrature_degree)
    bcs = make_bcs(d, P)
    if P.contact is not None and d.mesh.comm.size > 1:
        raise OracleError("the contact oracle runs on one process: run it without mpirun "
                          "(unset TLED_ORACLE_RANKS)")
    contact = EllipsoidContact(d, P, contact_penalty) if P.contact is not None else None
    t_setup = time.perf_counter() - t0
    Emax = max(m["E"] for m in d.materials)
    ext = P.points.max(axis=0) - P.points.min(axis=0)
    L = float(np.linalg.norm(ext))
    ndofs = d.W.dofmap.index_map.size_global * d.W.dofmap.index_map_bs
    comm = d.mesh.comm
    root = comm.rank == 0
    log(f"{ndofs} dofs ({len(d.u_dofs)} u, {len(d.p_dofs)} p), quadrature degree {d.quadrature_degree}, "
        f"{len(bcs)} constrained components, setup {t_setup:.1f} s")

    result = {"problem_dir": os.path.abspath(problem_dir), "case": P.meta.get("case"),
              "scene": P.meta.get("scene"), "element": element,
              "formulation": "mixed u-p, decoupled neo-Hookean Psi = mu/2 (J^(-2/3) tr C - 3) + p (J-1) - p^2/(2 kappa)",
              "quadrature_degree": d.quadrature_degree, "increments_requested": increments,
              "newton": {"rtol": rtol, "max_iterations": max_it, "max_halvings": max_halvings},
              "linear_solver": "MUMPS LU (PETSc ksp preonly, pc lu, pc_factor_mat_solver_type mumps)",
              "num_dofs": ndofs, "num_nodes": P.num_nodes, "num_cells": P.num_cells,
              "materials": d.materials, "versions": versions(), "mpi_ranks": comm.size, "converged": False}
    if root:
        os.makedirs(out_dir, exist_ok=True)
    try:
        steps, t_solve = solve_static(d, bcs, increments=increments, rtol=rtol, max_it=max_it,
                                      max_halvings=max_halvings, verbose=verbose,
                                      force_scale=Emax * L ** 2, vol_scale=float(np.prod(ext)))
        if contact is not None:
            tic = time.perf_counter()
            newton = Newton(d, bcs, rtol=rtol, max_it=max_it, force_scale=Emax * L ** 2, vol_scale=float(np.prod(ext)))
            al_hist = contact.augment(newton, al_updates, al_tol, verbose=verbose)
            t_al = time.perf_counter() - tic
            t_solve += t_al
    except OracleError as e:
        result.update({"error": str(e), "wall_time_total_s": time.perf_counter() - t0})
        if root:
            atomic_write_json(os.path.join(out_dir, "result.json"), result)
        raise

    u = displacement_at_nodes(d)
    result.update({
        "converged": True,
        "increments": len(steps), "load_factors": [s["t"] for s in steps],
        "newton_iterations": [s["newton_iterations"] for s in steps],
        "newton_iterations_total": int(sum(s["newton_iterations"] for s in steps)),
        "residual_history_u": [s["residual_u"] for s in steps],
        "solve_wall_time_s": t_solve, "setup_wall_time_s": t_setup,
        "reaction_forces": reaction_forces(d, P),
        "reaction_sign": "internal-force resultant on the set: the force the supports apply to the body (along the stretch for a pulled face)",
        "min_J": min_jacobian(d),
        "max_abs_uy": float(np.abs(u[:, 1]).max()),
        "mean_uy": float(u[:, 1].mean()),
        "max_displacement": float(np.linalg.norm(u, axis=1).max()),
    })
    if contact is not None:
        cres, carr = contact.summary()
        cres.update({"al_updates_requested": al_updates, "al_tol_m": al_tol, "al_updates": len(al_hist),
                     "al_history": al_hist, "al_wall_time_s": t_al,
                     "newton_iterations_total": result["newton_iterations_total"]
                     + int(sum(h["newton_iterations"] for h in al_hist))})
        result["contact"] = cres
        import io
        buf = io.BytesIO()
        np.savez(buf, **carr)
        atomic_write_bytes(os.path.join(out_dir, "contact.npz"), buf.getvalue())
        log(f"contact: {cres['nodes_in_contact']} of {cres['num_slave_nodes']} slave nodes in contact, max "
            f"penetration {cres['max_penetration_m']:.3e} m, force on the body "
            f"({', '.join(f'{v:.6g}' for v in cres['contact_force_resultant_N'])}) N, area "
            f"{cres['contact_area_reference_m2'] * 1e4:.2f} cm^2 (reference), {len(al_hist)} AL updates")
    if do_stability:
        tic = time.perf_counter()
        result["stability"] = stability(d, bcs, max_dofs=max_stability_dofs)
        result["stability"]["wall_time_s"] = time.perf_counter() - tic
        s = result["stability"]
        log(f"stability: min eigenvalue {s['min_eigenvalue']}, {s['n_negative']} negative "
            f"({s.get('n_negative_by_inertia')} by inertia), stable = {s['stable']}")

    kind, pvals = pressure_output(d)
    pdata = {"displacement": u}
    cdata = {"block": P.block.astype(np.int32)}
    (pdata if kind == "point" else cdata)["pressure"] = pvals
    for name, nodes in P.node_sets.items():
        mark = np.zeros(P.num_nodes, dtype=np.uint8)
        mark[nodes] = 1
        pdata[f"set_{name}"] = mark
    result["wall_time_total_s"] = time.perf_counter() - t0
    if root:   # the gathered results, written once
        atomic_write_npy(os.path.join(out_dir, "displacement.npy"), u)
        write_vtu(os.path.join(out_dir, "oracle.vtu"), P.points, P.cells, P.cell_type, point_data=pdata,
                  cell_data=cdata)
        atomic_write_json(os.path.join(out_dir, "result.json"), result)
    comm.Barrier()
    for name, f in result["reaction_forces"].items():
        log(f"reaction on {name}: ({f[0]:.9g}, {f[1]:.9g}, {f[2]:.9g}) N")
    log(f"done: {len(steps)} increments, {result['newton_iterations_total']} Newton iterations, "
        f"solve {t_solve:.2f} s, total {result['wall_time_total_s']:.2f} s -> {out_dir}")
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("problem_dir", help="directory with mesh.json and mesh.vtu (from `tled mesh`)")
    ap.add_argument("--element", required=True, choices=sorted(ELEMENTS))
    ap.add_argument("--out", required=True, help="output directory (created)")
    ap.add_argument("--increments", type=int, default=20, help="load increments (halved adaptively on failure)")
    ap.add_argument("--quadrature-degree", type=int, default=None,
                    help="override the default (q1p0: 4, q2q1: 8, p2p1: 4)")
    ap.add_argument("--rtol", type=float, default=1e-10, help="Newton relative residual tolerance")
    ap.add_argument("--max-iterations", type=int, default=25)
    ap.add_argument("--max-halvings", type=int, default=8)
    ap.add_argument("--stability", action="store_true",
                    help="eigenvalues of the condensed tangent at the solution (small problems)")
    ap.add_argument("--max-stability-dofs", type=int, default=6000)
    ap.add_argument("--verbose", action="store_true", help="log every Newton iteration")
    ap.add_argument("--contact-penalty", type=float, default=1e7,
                    help="contact penalty k [Pa/m] (problems with a contact block)")
    ap.add_argument("--al-updates", type=int, default=4, help="augmented-Lagrangian updates at the final load (at most)")
    ap.add_argument("--al-tol", type=float, default=1e-7,
                    help="stop the augmented-Lagrangian updates when the largest penetration is below this [m]")
    a = ap.parse_args(argv)
    import logging
    logging.getLogger().setLevel(logging.WARNING)   # silence the JIT compiler's INFO lines
    if a.increments < 1:
        ap.error("--increments must be >= 1")
    try:
        run(a.problem_dir, a.element, a.out, increments=a.increments, quadrature_degree=a.quadrature_degree,
            rtol=a.rtol, max_it=a.max_iterations, max_halvings=a.max_halvings, do_stability=a.stability,
            verbose=a.verbose, max_stability_dofs=a.max_stability_dofs, contact_penalty=a.contact_penalty,
            al_updates=a.al_updates, al_tol=a.al_tol)
    except (ProblemError, OracleError) as e:
        log(f"error: {e}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
