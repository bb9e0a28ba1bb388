"""The oracle under MPI (`mpirun -n 2`, through harness.oracle_cmd, i.e. TLED_ORACLE_RANKS=2) gives
the serial solution: same displacements and reactions within the solver tolerance (Newton to a
1e-10 relative residual, MUMPS LU: a parallel factorisation only reorders the arithmetic; measured
difference 2e-16 of max |u| on the column), written once by rank 0."""
import json
import shutil
import subprocess

import numpy as np
import pytest

from scripts import harness as H
from test_bc_mapping import small_column

pytestmark = pytest.mark.filterwarnings("ignore:Number of integration points per cell")

REL = 1e-9  # of max |u| and of max |reaction|: 10x the Newton tolerance


def solve(problem, element, out, ranks):
    cmd, env = H.oracle_cmd(problem, element, out, ["--increments", "4"], ranks=ranks)
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads((out / "result.json").read_text()), np.load(out / "displacement.npy"), p.stderr


@pytest.mark.parametrize("element,tet,half", [("q1p0", False, False), ("p2p1", True, True)])
def test_two_ranks_equal_serial(tmp_path, element, tet, half):
    assert shutil.which("mpirun"), "mpirun not found (Debian: openmpi-bin, installed with python3-dolfinx)"
    small_column(tmp_path / "p", tet=tet, top_nodes="half" if half else None)
    r1, u1, _ = solve(tmp_path / "p", element, tmp_path / "serial", 1)
    r2, u2, log2 = solve(tmp_path / "p", element, tmp_path / "mpi2", 2)
    assert r1["mpi_ranks"] == 1 and r2["mpi_ranks"] == 2
    assert r2["converged"] and r2["num_dofs"] == r1["num_dofs"] and r2["num_nodes"] == r1["num_nodes"]
    assert u2.shape == u1.shape
    assert np.abs(u2 - u1).max() <= REL * np.abs(u1).max()
    for s in ("top", "bottom"):
        f1, f2 = np.array(r1["reaction_forces"][s]), np.array(r2["reaction_forces"][s])
        assert np.abs(f2 - f1).max() <= REL * np.abs(f1).max(), s
    assert r2["min_J"] == pytest.approx(r1["min_J"], rel=1e-9)
    # rank 0 alone logs and writes
    assert log2.count("done:") == 1
    assert sorted(p.name for p in (tmp_path / "mpi2").iterdir()) == ["displacement.npy", "oracle.vtu", "result.json"]


def test_ranks_option(monkeypatch, tmp_path):
    monkeypatch.setenv("TLED_ORACLE_RANKS", "3")
    cmd, env = H.oracle_cmd(tmp_path, "q1p0", tmp_path / "o")
    assert cmd[:3] == ["mpirun", "-n", "3"] and env["OMP_NUM_THREADS"] == "1"
    monkeypatch.setenv("TLED_ORACLE_RANKS", "0")
    with pytest.raises(ValueError, match="TLED_ORACLE_RANKS = 0"):
        H.oracle_cmd(tmp_path, "q1p0", tmp_path / "o")
