"""Kernel benchmark (reports/bench.md, reports/bench.json): ``tled bench`` over every formulation
at two sizes on 1 and 2 threads — the force kernel, the averaging and gather passes, the whole
TLED step and a DR iteration, in ns per element-step, with the bytes streamed, the implied
bandwidth and the targets; then the result-file benchmark (the ``bench_io`` example: a 205,379-
element result written and read as ASCII, binary and zlib VTU, reports/bench_io.md), whose table is
appended to bench.md; then the brain-model figure of the speed target (the ellipsoid case at about
30,000 hex8 elements, n_core = 24, n_shell = 5, solved by DR to the case's ε = 1e-5 m on 2 threads:
target < 3 s), appended too and written to reports/bench_brain.json. Run alone on a quiet machine
(the main job runs it last, by itself).

    .venv/bin/python -m scripts.run_reports bench
"""
from __future__ import annotations

import os
import subprocess
import tempfile
import time
from pathlib import Path

from scripts import harness as H
from scripts import report_common as R

FORMULATIONS = "hex8_ui,hex8_full,hex8_ps,tet4,tet4_anp,tet4_ianp,tet4_vanp"
# hexes: 27,000 and 205,379 elements; tets (6 per hex): 24,576 and 162,000
CELLS = os.environ.get("BENCH_CELLS", "30,59")
TET_CELLS = os.environ.get("BENCH_TET_CELLS", "16,30")
STEPS = os.environ.get("BENCH_STEPS", "10")
REPEATS = os.environ.get("BENCH_REPEATS", "3")
# the brain model: the ellipsoid case at about 30,000 hexes (31,104), the case's own DR settings
BRAIN_MESH = {"mesh.n_core": 24, "mesh.n_shell": 5}
BRAIN_FORMULATIONS = ("hex8_ui", "hex8_ps")
BRAIN_TARGET_S = 3.0


def brain_model() -> tuple[dict, str]:
    """The ellipsoid at 31,104 hexes by DR on 2 threads, per formulation: the solve's wall time
    (summary.json's, without mesh generation and output) against the 3 s target."""
    case = H.ROOT / "cases" / "ellipsoid" / "case.toml"
    rows = []
    for f in BRAIN_FORMULATIONS:
        with tempfile.TemporaryDirectory() as tmp:
            H.log(f"bench: brain model, ellipsoid {BRAIN_MESH}, {f}, 2 threads")
            r = H.run_solver(case, None, Path(tmp) / "out", threads=2, cli=True,
                             overrides=BRAIN_MESH | {"element_sets.0.formulation": f})
            if not r["ok"]:
                raise RuntimeError(f"brain model {f}: {r.get('failure')}")
            s = r["summary"]
            rows.append({"formulation": f, "elements": s["elements"], "nodes": s["nodes"], "iterations": s["iterations"],
                         "load_iterations": s["load_iterations"], "tolerance": s["tolerance"], "threads": s["threads"],
                         "solve_seconds": s["wall_seconds"], "process_seconds": r["process_seconds"],
                         "ns_per_element_iteration": s["ns_per_element_iteration"]})
    lines = ["## Brain model: about 30,000 hex8 elements to ε = 1e-5 m on 2 cores",
             "",
             f"The ellipsoid case (`cases/ellipsoid`, DR, its own load ramp and ε) at n_core = {BRAIN_MESH['mesh.n_core']}, "
             f"n_shell = {BRAIN_MESH['mesh.n_shell']}; target: solve in under {BRAIN_TARGET_S:g} s. Solve: the DR loop "
             "(summary.json's wall_seconds); process: the whole `tled run` (mesh generation, set-up, output).",
             "",
             "| formulation | elements | DR iterations (ramp) | solve [s] | process [s] | ns per element-iteration | target met |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        met = "yes" if r["solve_seconds"] < BRAIN_TARGET_S else f"no ({r['solve_seconds'] / BRAIN_TARGET_S:.1f}× the target)"
        lines.append(f"| {r['formulation']} | {r['elements']} | {r['iterations']} ({r['load_iterations']}) | {r['solve_seconds']:.2f} | "
                     f"{r['process_seconds']:.2f} | {r['ns_per_element_iteration']:.0f} | {met} |")
    return {"mesh": BRAIN_MESH, "target_seconds": BRAIN_TARGET_S, "runs": rows}, "\n".join(lines) + "\n"


def main() -> None:
    t0 = time.time()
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
    brain, brain_md = brain_model()
    R.write_json_atomic(reports / "bench_brain.json", {"meta": R.meta(t0), **brain})
    R.write_text_atomic(reports / "bench.md", text.rstrip("\n") + "\n\n" + brain_md)


if __name__ == "__main__":
    main()
