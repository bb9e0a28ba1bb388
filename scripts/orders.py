"""Observed orders of convergence, Richardson extrapolation and the grid convergence index (GCI).

Conventions (scripts/report_convergence.py, scripts/report_error_vs_time.py):
- h is a length per level, decreasing with refinement; ``mesh_h`` defines the one the reports use:
  the mean length of the unique cell edges of the reference (undeformed) mesh.
- ``fit_order(h, e)``: least-squares slope p of log e against log h (e ≈ C h^p) over all levels,
  with C; ``pairwise_orders(h, e)``: p between consecutive levels, log(e_i/e_j) / log(h_i/h_j).
- ``richardson(h, f)``: the three finest values of a scalar quantity f (any order of the input;
  sorted by h here) give the observed order p (Celik et al. 2008, J. Fluids Eng. 130: 078001,
  fixed-point iteration for non-constant refinement ratios r21 = h2/h1, r32 = h3/h2), the
  extrapolated value f_ext = (r21^p f1 − f2) / (r21^p − 1) and the fine-grid GCI,
  1.25 |f1 − f2| / (r21^p − 1): the estimated discretisation error of f1 (absolute, in f's unit; a
  95 % band in Roache's sense when the levels are in the asymptotic range). Oscillatory convergence
  (f2 − f1 and f3 − f2 of opposite signs) is flagged, and so are differences that grow with
refinement (|f2 − f1| ≥ |f3 − f2|: "diverging", no asymptotic range).
"""
from __future__ import annotations

import math

import numpy as np


def fit_order(h, e) -> dict:
    h, e = np.asarray(h, float), np.asarray(e, float)
    if len(h) < 2 or np.any(h <= 0) or np.any(e <= 0):
        raise ValueError(f"fit_order needs ≥ 2 positive (h, e) pairs, got h={h.tolist()}, e={e.tolist()}")
    A = np.vstack([np.log(h), np.ones_like(h)]).T
    (p, logc), *_ = np.linalg.lstsq(A, np.log(e), rcond=None)
    resid = np.log(e) - A @ np.array([p, logc])
    return {"order": float(p), "C": float(math.exp(logc)), "log_residual_max": float(np.abs(resid).max())}


def pairwise_orders(h, e) -> list[float]:
    """Order between consecutive levels, sorted from coarse to fine."""
    h, e = np.asarray(h, float), np.asarray(e, float)
    o = np.argsort(-h)
    h, e = h[o], e[o]
    return [float(math.log(e[i] / e[i + 1]) / math.log(h[i] / h[i + 1])) for i in range(len(h) - 1)]


def richardson(h, f, safety: float = 1.25, max_iter: int = 200) -> dict:
    """Richardson extrapolation and GCI from the three finest levels (see the module doc)."""
    h, f = np.asarray(h, float), np.asarray(f, float)
    if len(h) < 3:
        raise ValueError(f"richardson needs ≥ 3 levels, got {len(h)}")
    o = np.argsort(h)[:3]
    (h1, h2, h3), (f1, f2, f3) = h[o], f[o]
    r21, r32 = h2 / h1, h3 / h2
    if r21 <= 1 or r32 <= 1:
        raise ValueError(f"richardson needs distinct h, got {h[o].tolist()}")
    e21, e32 = f2 - f1, f3 - f2
    out = {"h": [float(h1), float(h2), float(h3)], "f": [float(f1), float(f2), float(f3)], "r21": float(r21), "r32": float(r32)}
    if e21 == 0 or e32 == 0:
        out.update({"order": None, "extrapolated": float(f1), "gci_abs": 0.0 if e21 == 0 else None,
                    "oscillatory": False, "note": "two levels agree exactly: no order"})
        return out
    s = 1.0 if e32 / e21 > 0 else -1.0
    ratio = abs(e32 / e21)
    p = abs(math.log(ratio)) / math.log(r21)
    converged = False
    for _ in range(max_iter):
        q = math.log((r21**p - s) / (r32**p - s)) if (r21**p - s) > 0 and (r32**p - s) > 0 else 0.0
        p_new = abs(math.log(ratio) + q) / math.log(r21)
        if abs(p_new - p) < 1e-12 * max(1.0, p):
            p, converged = p_new, True
            break
        p = p_new
    f_ext = (r21**p * f1 - f2) / (r21**p - 1)
    gci = safety * abs(f1 - f2) / (r21**p - 1)
    out.update({"order": float(p), "order_iteration_converged": converged, "extrapolated": float(f_ext),
                "gci_abs": float(gci), "gci_rel": float(gci / abs(f1)) if f1 else None,
                "error_estimate_fine": float(abs(f1 - f_ext)), "oscillatory": s < 0,
                "monotone": s > 0 and ratio > 1, "diverging": ratio <= 1})
    return out


def mesh_h(points: np.ndarray, cells: np.ndarray) -> float:
    """Mean length of the unique edges of hex8 (VTK order) or tet4 cells."""
    cells = np.asarray(cells)
    if cells.shape[1] == 8:
        pairs = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]
    elif cells.shape[1] == 4:
        pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    else:
        raise ValueError(f"cells with {cells.shape[1]} nodes")
    e = np.concatenate([cells[:, [a, b]] for a, b in pairs])
    e = np.unique(np.sort(e, axis=1), axis=0)
    return float(np.linalg.norm(points[e[:, 0]] - points[e[:, 1]], axis=1).mean())


def tet_interpolate(points: np.ndarray, cells: np.ndarray, values: np.ndarray, P: np.ndarray, k: int = 16) -> np.ndarray:
    """Linear (P1) interpolant of a nodal field on a tet4 mesh at points P (the containing cell among
    the k with nearest centroids; the least-outside one when none contains the point)."""
    from scipy.spatial import cKDTree

    X, C = np.asarray(points, float), np.asarray(cells)
    P = np.atleast_2d(np.asarray(P, float))
    _, cand = cKDTree(X[C].mean(axis=1)).query(P, k=min(k, len(C)))
    out = np.empty((len(P),) + np.asarray(values).shape[1:])
    for i, p in enumerate(P):
        best, best_o = None, np.inf
        for c in np.atleast_1d(cand[i]):
            V = X[C[c]]
            lam = np.linalg.solve((V[1:] - V[0]).T, p - V[0])
            bary = np.concatenate([[1 - lam.sum()], lam])
            o = -bary.min()
            if o < best_o:
                best, best_o = (c, bary), o
        c, bary = best
        out[i] = bary @ np.asarray(values, float)[C[c]]
    return out
