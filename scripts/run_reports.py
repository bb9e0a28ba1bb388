"""Main job: every benchmark case against its oracles, writing reports/."""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import report_column  # noqa: E402
import report_ellipsoid  # noqa: E402
import report_cylinder  # noqa: E402
import report_stability  # noqa: E402
import report_convergence  # noqa: E402
import report_error_vs_time  # noqa: E402
import report_skull_contact  # noqa: E402
import report_index  # noqa: E402

REPORTS = {"column": report_column.main, "ellipsoid": report_ellipsoid.main, "cylinder": report_cylinder.main,
           "skull_contact": report_skull_contact.main, "stability": report_stability.main}
# mesh-convergence and error-vs-time studies (one set of cached runs, scripts/conv_studies.py)
REPORTS.update({"convergence": report_convergence.main, "error_vs_time": report_error_vs_time.main})

if __name__ == "__main__":
    wanted = sys.argv[1:] or list(REPORTS)
    for name in wanted:
        if name not in REPORTS:
            sys.exit(f"unknown report '{name}' (known: {', '.join(REPORTS)})")
        REPORTS[name]()
    # Last, whatever ran: reports/index.md links every report and plot now in reports/.
    report_index.main()
