"""Main job: every benchmark case against its oracles, writing reports/."""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import report_column  # noqa: E402
import report_ellipsoid  # noqa: E402
import report_cylinder  # noqa: E402
import report_skull_contact  # noqa: E402

REPORTS = {"column": report_column.main, "ellipsoid": report_ellipsoid.main, "cylinder": report_cylinder.main,
           "skull_contact": report_skull_contact.main}

if __name__ == "__main__":
    wanted = sys.argv[1:] or list(REPORTS)
    for name in wanted:
        if name not in REPORTS:
            sys.exit(f"unknown report '{name}' (known: {', '.join(REPORTS)})")
        REPORTS[name]()
