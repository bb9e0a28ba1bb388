"""Shared helpers of the oracle tests (run with `.venv/bin/python -m pytest tests/oracle`)."""
import os

import numpy as np
import pytest

dolfinx = pytest.importorskip(
    "dolfinx", reason="dolfinx 0.5.2 not importable: run scripts/setup_oracle_env.sh and use .venv/bin/python")


@pytest.fixture
def solve(tmp_path):
    """solve(problem_dir, element, **kw) -> (result dict, displacement array) via fenicsx_up.run."""
    import fenicsx_up

    def _solve(problem_dir, element, **kw):
        out = os.path.join(tmp_path, f"out_{element}_{len(os.listdir(tmp_path))}")
        kw.setdefault("increments", 4)
        res = fenicsx_up.run(str(problem_dir), element, out, **kw)
        return res, np.load(os.path.join(out, "displacement.npy")), out
    return _solve
