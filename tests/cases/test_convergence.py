"""The convergence-study machinery: order fitting, Richardson extrapolation / GCI (scripts/orders.py)
on analytic sequences whose answers are known exactly, the mesh size h, and the study runner
(scripts/study.py) dispatching jobs through a dask.distributed LocalCluster.

Why these values: e = C h^p is fitted exactly (p recovered to 1e-12) whatever C; f = f0 + C h^p on
three levels with unequal ratios must give back p and f0 exactly (Celik et al.'s fixed point),
and the GCI then equals 1.25 |f1 − f0|, since f1 − f_ext is the whole discretisation error. A
sequence of first order must not come out as second order (the tests can fail).
"""
import math

import numpy as np
import pytest

from scripts import orders as O


def test_fit_recovers_second_order_exactly():
    h = np.array([0.1, 0.05, 1 / 30, 0.025])
    e = 3.7 * h**2
    fit = O.fit_order(h, e)
    assert fit["order"] == pytest.approx(2.0, abs=1e-12)
    assert fit["C"] == pytest.approx(3.7, rel=1e-12)
    assert O.pairwise_orders(h, e) == pytest.approx([2.0, 2.0, 2.0], abs=1e-12)


def test_fit_tells_first_from_second_order():
    h = np.array([0.1, 0.05, 0.025])
    fit = O.fit_order(h, 0.2 * h)
    assert fit["order"] == pytest.approx(1.0, abs=1e-12)
    assert abs(fit["order"] - 2.0) > 0.5


def test_fit_rejects_nonpositive_errors():
    with pytest.raises(ValueError, match="positive"):
        O.fit_order([0.1, 0.05], [1e-3, 0.0])


@pytest.mark.parametrize("p", [1.0, 2.0, 1.5])
def test_richardson_unequal_ratios_exact(p):
    h = np.array([0.1, 0.06, 0.025])  # r32 = 1.667, r21 = 2.4: the fixed point is needed
    f0, C = 8.25, -0.9
    f = f0 + C * h**p
    r = O.richardson(h[::-1], f[::-1])  # any input order
    assert r["order"] == pytest.approx(p, rel=1e-9)
    assert r["extrapolated"] == pytest.approx(f0, abs=1e-10)
    f1 = f0 + C * 0.025**p
    assert r["gci_abs"] == pytest.approx(1.25 * abs(f1 - f0), rel=1e-8)
    assert not r["oscillatory"]


def test_richardson_flags_oscillatory_convergence():
    r = O.richardson([0.1, 0.05, 0.025], [1.0, 1.2, 1.1])
    assert r["oscillatory"]


def test_mesh_h_of_unit_cube_and_tets():
    X = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float) * 0.5
    assert O.mesh_h(X, np.arange(8)[None, :]) == pytest.approx(0.5)
    tet = np.array([[0, 1, 3, 4]])  # three edges 0.5, three diagonals 0.5·√2
    assert O.mesh_h(X, tet) == pytest.approx(0.5 * (3 + 3 * math.sqrt(2)) / 6)


def test_tet_interpolation_is_exact_for_linear_fields():
    X = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], float)
    C = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
    u = X @ np.array([[1.0, 2.0, 0.0], [0.5, 0.0, 1.0], [-1.0, 3.0, 2.0]])
    P = np.array([[0.1, 0.2, 0.3], [0.5, 0.5, 0.4]])
    got = O.tet_interpolate(X, C, u, P)
    assert got == pytest.approx(P @ np.array([[1.0, 2.0, 0.0], [0.5, 0.0, 1.0], [-1.0, 3.0, 2.0]]), abs=1e-12)


def test_study_runner_dispatches_through_a_local_cluster():
    from scripts import study as S

    jobs = [{"kind": "noop", "case": "-", "variant": f"j{i}", "values": [i, 10]} for i in range(3)]
    out = S.run_jobs(jobs, n_workers=2)
    assert [r["value"] for r in out] == [10, 11, 12]  # results in job order
    assert all(r["job"]["variant"] == f"j{i}" for i, r in enumerate(out))
    import os

    assert all(r["pid"] != os.getpid() for r in out)  # ran in worker processes, not here


def test_study_runner_names_a_failing_job():
    from scripts import study as S

    with pytest.raises(RuntimeError, match="study job -/bad"):
        S.run_jobs([{"kind": "nonsense", "case": "-", "variant": "bad"}], n_workers=1)


def test_study_timing_counts_an_in_process_solver_run(tmp_path, monkeypatch):
    """A timed solver job records the CPU time of the run whether the solver ran in a child process
    (CLI) or in the worker itself (bindings): the children's clock alone read 0 s for every
    in-process run, which put every solver run at zero cost in reports/error_vs_time.md."""
    from scripts import study as S

    monkeypatch.setattr(S, "SOLVER_CACHE", tmp_path / "cache")
    monkeypatch.setattr(S, "STUDY_RUNS", tmp_path / "study")
    # A run of thousands of iterations (0.65 s here), so that the clocks' resolution and the start-up
    # cost are small beside it on any machine; its length is checked by work done, not by time.
    job = {"kind": "tled", "case": "column", "variant": "timing_n4", "set": {"mesh.cells": [4, 4, 40]}, "threads": 1}
    r = S.execute(job)
    assert r["ok"] and not r["cached"]
    assert r["summary"]["iterations"] > 1000
    wall = r["summary"]["wall_seconds"]
    assert r["cpu_seconds"] >= 0.5 * wall > 0, (r["cpu_seconds"], wall)  # one thread busy through the loop
    again = S.execute(job)
    assert again["cached"] and again["cpu_seconds"] == r["cpu_seconds"]
