"""Main job: every benchmark case against its oracles, writing reports/.

    .venv/bin/python -m scripts.run_reports [REPORT ...] [--parallel N]    (from the repository root)

Without names, every report in REPORTS; reports/index.md is written last in any case.
--parallel N (or $TLED_REPORT_PARALLEL) runs up to N reports side by side, each in its own process
(the kernel benchmark, report "bench", always alone and last)
(default 1: one after the other, so that no run's wall time is inflated by another's; the
error-vs-time study's timings assume that). Reports that share cached runs stay in one chain, in
order (convergence, then error_vs_time); oracle solves needed by two reports are made once
(harness.run_oracle holds a lock per cache entry). Each report's output says when and how it ran.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

from scripts import report_common as R
from scripts import (report_bench, report_column, report_convergence, report_cylinder, report_ellipsoid, report_error_vs_time,
                     report_index, report_skull_contact, report_stability)
from scripts.harness import ROOT

REPORTS = {"column": report_column.main, "ellipsoid": report_ellipsoid.main, "cylinder": report_cylinder.main,
           "skull_contact": report_skull_contact.main, "stability": report_stability.main}
# mesh-convergence and error-vs-time studies (one set of cached runs, scripts/conv_studies.py)
REPORTS.update({"convergence": report_convergence.main, "error_vs_time": report_error_vs_time.main})
# the kernel benchmark: always alone, after the others (a timing of the machine, not of a case)
REPORTS["bench"] = report_bench.main
ALONE = ["bench"]
# side-by-side order: the costliest chains first; a chain's reports run in order in one process
CHAINS = [["convergence", "error_vs_time"], ["stability"], ["cylinder"], ["skull_contact"], ["ellipsoid"], ["column"]]


def run_chain(names: list[str]) -> tuple[list[str], int, float]:
    t0 = time.perf_counter()
    print(f"[main job] start: {', '.join(names)}", flush=True)
    rc = subprocess.call([sys.executable, "-m", "scripts.run_reports", *names, "--no-index"], cwd=ROOT)
    dt = time.perf_counter() - t0
    print(f"[main job] {'done' if rc == 0 else f'FAILED (exit {rc})'}: {', '.join(names)} in {dt / 60:.1f} min", flush=True)
    return names, rc, dt


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("reports", nargs="*", help=f"reports to make (default: all of {', '.join(REPORTS)})")
    ap.add_argument("--parallel", type=int, default=int(os.environ.get("TLED_REPORT_PARALLEL", "1")),
                    help="reports run side by side, each in its own process (default 1)")
    ap.add_argument("--no-index", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    wanted = a.reports or list(REPORTS)
    for name in wanted:
        if name not in REPORTS:
            sys.exit(f"unknown report '{name}' (known: {', '.join(REPORTS)})")
    if a.parallel < 1:
        sys.exit(f"--parallel = {a.parallel} must be >= 1")
    failed = []
    t0 = time.perf_counter()
    cold = not any((ROOT / "runs" / "oracle_cache").glob("*/*/result.json"))
    chain_minutes: dict[str, float] = {}
    if a.parallel == 1:
        for name in wanted:
            t1 = time.perf_counter()
            REPORTS[name]()
            chain_minutes[name] = (time.perf_counter() - t1) / 60
    else:
        side_by_side = [n for n in wanted if n not in ALONE]
        chains = [[n for n in ch if n in side_by_side] for ch in CHAINS]
        chains = [ch for ch in chains if ch] + [[n] for n in side_by_side if not any(n in ch for ch in CHAINS)]
        with ThreadPoolExecutor(max_workers=a.parallel) as pool:
            done = list(pool.map(run_chain, chains))
        done += [run_chain([n]) for n in wanted if n in ALONE]
        failed = [names for names, rc, _ in done if rc != 0]
        chain_minutes = {", ".join(names): dt / 60 for names, _, dt in done}
    if not a.no_index and not failed and set(wanted) == set(REPORTS):
        # a whole main job: its wall time, for the README and reports/index.md
        R.write_json_atomic(R.REPORTS / "main_job.json", {
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "machine": R.machine(), "parallel": a.parallel,
            "wall_minutes": (time.perf_counter() - t0) / 60, "empty_oracle_cache_at_start": cold,
            "minutes_per_chain": chain_minutes})
    if not a.no_index:
        # Last, whatever ran: reports/index.md links every report and plot now in reports/.
        report_index.main()
    if failed:
        print(f"[main job] failed: {'; '.join(', '.join(f) for f in failed)} (see the output above)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
