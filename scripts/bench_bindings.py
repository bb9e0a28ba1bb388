"""Overhead of the harness' two ways to run the solver on the column (cases/column, scene tension):
in-process through the Python bindings against `tled run` in a subprocess (which also parses
result.vtu back). Interleaved repeats, medians; writes reports/bindings_overhead.{md,json}.

    .venv/bin/python -m scripts.bench_bindings [--repeats 5] [--threads 2]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from scripts import harness as H
from scripts import report_common as R

CASE = H.ROOT / "cases" / "column" / "case.toml"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    if H.BINDINGS is None:
        sys.exit("the Python bindings are not importable: run scripts/setup.sh")
    rows = {"bindings (in memory)": [], "bindings (writing outputs)": [], "CLI subprocess + VTU parse": []}
    solve = {k: [] for k in rows}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.repeats):
            t0 = time.perf_counter()
            r = H.BINDINGS.load(CASE, "tension").run(threads=a.threads)
            rows["bindings (in memory)"].append(time.perf_counter() - t0)
            solve["bindings (in memory)"].append(r.summary["wall_seconds"])
            for label, cli in (("bindings (writing outputs)", False), ("CLI subprocess + VTU parse", True)):
                t0 = time.perf_counter()
                res = H.run_solver(CASE, "tension", Path(tmp) / f"{i}-{cli}", threads=a.threads, cli=cli)
                rows[label].append(time.perf_counter() - t0)
                solve[label].append(res["summary"]["wall_seconds"])
    m = R.machine()
    out = {"case": "column/tension", "threads": a.threads, "repeats": a.repeats, "machine": m,
           "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "rows": {k: {"median_total_s": statistics.median(v), "median_solver_wall_s": statistics.median(solve[k]),
                        "median_overhead_s": statistics.median([t - s for t, s in zip(v, solve[k])]),
                        "all_total_s": v} for k, v in rows.items()}}
    L = ["# Harness: Python bindings against the CLI (column, tension)", "",
         f"{out['date']}, {m['hostname']} ({m['cpu']}, {m['logical_cpus']} logical CPUs), {a.threads} solver threads, "
         f"median of {a.repeats} interleaved repeats (`scripts/bench_bindings.py`). Overhead = total − the solver's own "
         "wall time (summary `wall_seconds`): case loading, output writing, process start, VTU parsing.", "",
         *R.table_head("| path | total [s] | solver [s] | overhead [s] |")]
    for k, r in out["rows"].items():
        L.append(f"| {k} | {r['median_total_s']:.3f} | {r['median_solver_wall_s']:.3f} | {r['median_overhead_s']:.3f} |")
    L.append("")
    R.write_report("bindings_overhead", out, "\n".join(L))
    print("\n".join(L))


if __name__ == "__main__":
    main()
