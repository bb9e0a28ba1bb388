#!/usr/bin/env bash
# Set up the environment of the FEniCSx u-p oracle (oracles/fenicsx_up.py).
#
# Idempotent: installs only what is missing, so a second run is a fast no-op.
#   - Debian 12 packages: FEniCSx dolfinx 0.5.2 (python3-dolfinx, for /usr/bin/python3),
#     gmsh, meshio, matplotlib, pytest, venv, OpenBLAS (pthread); mesa-vulkan-drivers and
#     libvulkan1 (lavapipe, the CPU Vulkan adapter the GPU backend tests run on).
#   - BLAS/LAPACK alternative -> OpenBLAS pthread (MUMPS, via PETSc, links libblas.so.3 /
#     liblapack.so.3 through the alternatives system; the reference BLAS is far slower).
#   - venv <repo>/.venv made with /usr/bin/python3 --system-site-packages, so dolfinx, petsc4py,
#     scipy, meshio and pytest from Debian are visible in it; pip installs only what is missing
#     (scikit-fem; dask[distributed], the task engine of scripts/study.py).
# Run as root (or with sudo available) on a fresh Debian 12 machine:
#   bash scripts/setup_oracle_env.sh
set -euo pipefail

REPO_ROOT="$(cd "$(dirname "$0")/.." && pwd)"
VENV="$REPO_ROOT/.venv"
SYSPY=/usr/bin/python3
APT_PKGS=(python3-dolfinx python3-venv libopenblas0-pthread python3-gmsh python3-meshio python3-vtk9
          python3-matplotlib python3-pytest python3-scipy
          mesa-vulkan-drivers libvulkan1)  # the last two: lavapipe, the CPU Vulkan adapter of the GPU tests
PIP_PKGS=(scikit-fem "dask[distributed]")

log() { echo "[setup_oracle_env] $*"; }

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null 2>&1; then SUDO="sudo"; else
        log "not root and no sudo: cannot install system packages"; fi
fi

# 1. Debian packages -------------------------------------------------------------------------
missing=()
for p in "${APT_PKGS[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$p")
    fi
done
if [ ${#missing[@]} -gt 0 ]; then
    log "installing Debian packages: ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    $SUDO apt-get update
    # with recommends: the FFCx JIT needs the C toolchain and the Python headers they pull in
    $SUDO apt-get install -y "${missing[@]}"
else
    log "Debian packages present: ${APT_PKGS[*]}"
fi

# 2. BLAS / LAPACK alternatives -> OpenBLAS pthread ------------------------------------------
ARCH="$(dpkg-architecture -qDEB_HOST_MULTIARCH 2>/dev/null || echo x86_64-linux-gnu)"
for lib in libblas.so.3 liblapack.so.3; do
    name="$lib-$ARCH"
    target="/usr/lib/$ARCH/openblas-pthread/$lib"
    if [ ! -e "$target" ]; then
        log "warning: $target not found; leaving $name as it is"
        continue
    fi
    current="$(update-alternatives --query "$name" 2>/dev/null | sed -n 's/^Value: //p')"
    if [ "$current" != "$target" ]; then
        log "selecting $target for $name (was: ${current:-unset})"
        $SUDO update-alternatives --set "$name" "$target"
    else
        log "$name already -> OpenBLAS pthread"
    fi
done

# 3. venv with the system site packages --------------------------------------------------------
if [ ! -x "$VENV/bin/python" ]; then
    log "creating venv $VENV (from $SYSPY, --system-site-packages)"
    "$SYSPY" -m venv --system-site-packages "$VENV"
else
    log "venv $VENV exists"
fi

# 4. pip packages, only those missing ----------------------------------------------------------
for p in "${PIP_PKGS[@]}"; do
    mod="${p//-/_}"; [ "$p" = "scikit-fem" ] && mod="skfem"
    [ "$p" = "dask[distributed]" ] && mod="distributed"
    if "$VENV/bin/python" -c "import $mod" >/dev/null 2>&1; then
        log "python package $p present"
    else
        log "pip installing $p into $VENV"
        "$VENV/bin/python" -m pip install --disable-pip-version-check -q "$p"
    fi
done

# 5. report ---------------------------------------------------------------------------------------
"$VENV/bin/python" - <<'EOF'
import dolfinx, petsc4py, sys
from petsc4py import PETSc
v = PETSc.Sys.getVersion()
print(f"[setup_oracle_env] ok: python {sys.version.split()[0]}, dolfinx {dolfinx.__version__}, "
      f"petsc {v[0]}.{v[1]}.{v[2]}")
EOF
