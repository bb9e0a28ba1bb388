#!/usr/bin/env bash
# The test command (README): installs what is missing, then runs the Rust tests (optimised test
# profile) and the Python tests of the oracles and the harness.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
bash scripts/setup.sh
# The GPU parity tests (solver/tests/gpu.rs) must find an adapter (lavapipe) in CI, not skip.
export TLED_REQUIRE_GPU=1
echo "[test] Rust tests"
# The test build needs about 1.4 GB beside the release build (a CI machine once ran out of disk
# linking, which shows as a linker "Bus error"): say so before, not after, a failed link.
avail_kb="$(df -Pk . | awk 'NR == 2 {print $4}')"
echo "[test] free disk before the test build: $((avail_kb / 1024)) MB"
if [ "$avail_kb" -lt 2500000 ]; then
  echo "[test] warning: under 2.5 GB free; the Rust test build may run out of disk" >&2
fi
# the bindings crate (solver/python) builds for the interpreter setup.sh built them for (no pyo3 rebuild)
export PYO3_PYTHON="$root/.venv/bin/python"
if cargo nextest --version >/dev/null 2>&1; then
  cargo nextest run --workspace --no-fail-fast
else
  cargo test --workspace --no-fail-fast
fi
echo "[test] Python tests (oracles, harness, case-vs-oracle checks)"
# The oracle tests skip without dolfinx, the mesh interoperability tests (tests/io) without gmsh or
# VTK; CI must not pass by skipping them.
.venv/bin/python -c "import dolfinx, meshio, matplotlib, gmsh, vtk" || { echo "dolfinx/meshio/matplotlib/gmsh/vtk not importable from .venv"; exit 1; }
.venv/bin/python -m pytest -q tests
