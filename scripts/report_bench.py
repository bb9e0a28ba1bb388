"""Kernel benchmark (reports/bench.md, reports/bench.json): ``tled bench`` over every formulation
at two sizes on 1 and 2 threads — the force kernel, the averaging and gather passes, the whole
TLED step and a DR iteration, in ns per element-step, with the bytes streamed, the implied
bandwidth and the targets; then the result-file benchmark (the ``bench_io`` example: a 205,379-
element result written and read as ASCII, binary and zlib VTU, reports/bench_io.md), whose table is
appended to bench.md. Run alone on a quiet machine (the main job runs it last, by itself).

    .venv/bin/python -m scripts.run_reports bench
"""
from __future__ import annotations

import os
import subprocess

from scripts import harness as H
from scripts import report_common as R

FORMULATIONS = "hex8_ui,hex8_full,hex8_ps,tet4,tet4_anp,tet4_ianp,tet4_vanp"
# hexes: 27,000 and 205,379 elements; tets (6 per hex): 24,576 and 162,000
CELLS = os.environ.get("BENCH_CELLS", "30,59")
TET_CELLS = os.environ.get("BENCH_TET_CELLS", "16,30")
STEPS = os.environ.get("BENCH_STEPS", "20")
REPEATS = os.environ.get("BENCH_REPEATS", "3")


def main() -> None:
    reports = H.ROOT / "reports"
    cmd = [str(H.TLED), "bench", "--formulation", FORMULATIONS, "--cells", CELLS, "--tet-cells", TET_CELLS,
           "--threads", "1,2", "--steps", STEPS, "--repeats", REPEATS,
           "--json", str(reports / "bench.json"), "--markdown", str(reports / "bench.md")]
    H.log("bench: " + " ".join(cmd[1:]))
    subprocess.run(cmd, check=True, cwd=H.ROOT)
    io = ["cargo", "run", "--release", "-q", "-p", "tled", "--example", "bench_io", "--", "--out", str(reports)]
    H.log("bench: " + " ".join(io))
    subprocess.run(io, check=True, cwd=H.ROOT)
    # bench.md gets the result-file table (bench_io.md without its title), as written
    io_md = (reports / "bench_io.md").read_text().split("\n", 1)[1]
    text = (reports / "bench.md").read_text().rstrip("\n") + "\n\n## Result files: ASCII vs binary vs zlib VTU\n" + io_md
    R.write_text_atomic(reports / "bench.md", text)


if __name__ == "__main__":
    main()
