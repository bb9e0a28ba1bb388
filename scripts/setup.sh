#!/usr/bin/env bash
# Installs everything the main job and the tests need, idempotently, on a fresh Debian 12 machine
# (as root): Debian packages (FEniCSx 0.5.2, gmsh, meshio, VTK, matplotlib, OpenBLAS, the Vulkan CPU
# driver for the GPU tests), the oracle venv (.venv, with system site packages), the Rust build.
# A second run is a fast no-op.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"

bash scripts/setup_oracle_env.sh

# Case meshes too large to commit (git-ignored) are generated when missing (gmsh, reproducible).
.venv/bin/python -m scripts.make_cylinder_meshes --missing

echo "[setup] building the solver (release)"
cargo build --release --locked -q -p tled 2>&1 || cargo build --release -q -p tled
echo "[setup] solver: $root/target/release/tled"
# The result-file benchmark of the main job's bench report (an example of the crate): built here,
# with the rest of the software, so that the main job times runs, not compilation (about 2 min).
cargo build --release --locked -q -p tled --example bench_io 2>&1 || cargo build --release -q -p tled --example bench_io

# Python bindings (package `tled`, native module tled._native, solver/python) into .venv:
# maturin builds a wheel, pip installs it. Rebuilt only when the solver's or the bindings' sources
# changed (a stamp keyed by their hash), so a second run is a no-op.
export PYO3_PYTHON="$root/.venv/bin/python"
bindings_hash="$(cat Cargo.lock solver/Cargo.toml $(find solver/src solver/python -type f \( -name '*.rs' -o -name '*.wgsl' -o -name '*.py' -o -name '*.toml' \) | sort) | sha256sum | cut -c1-16)"
stamp="$root/target/wheels/.installed-$bindings_hash"
if [ -f "$stamp" ] && .venv/bin/python -c "import tled" >/dev/null 2>&1; then
  echo "[setup] Python bindings up to date ($bindings_hash)"
else
  .venv/bin/python -c "import maturin" >/dev/null 2>&1 || .venv/bin/python -m pip install --disable-pip-version-check -q "maturin>=1.5,<2"
  echo "[setup] building the Python bindings (maturin, release)"
  rm -f "$root"/target/wheels/tled-*.whl "$root"/target/wheels/.installed-*
  (cd solver/python && "$root/.venv/bin/python" -m maturin build --release -q -i "$root/.venv/bin/python" -o "$root/target/wheels")
  .venv/bin/python -m pip install --disable-pip-version-check -q --no-deps --force-reinstall "$root"/target/wheels/tled-*.whl
  .venv/bin/python -c "import tled; print('[setup] bindings: tled', tled.__version__, tled.__file__)"
  touch "$stamp"
fi
