#!/usr/bin/env bash
# The main job (README): every benchmark case against its oracles, writing reports/.
# Run directories (solver and oracle outputs, VTU fields) go to runs/ (not committed).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
bash scripts/setup.sh
.venv/bin/python -m scripts.run_reports "$@"
