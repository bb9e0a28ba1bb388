"""The scaffolding the reports share, in one place: where they are written, the metadata of a run
(date, machine), figures saved atomically, Markdown table heads and cells, and JSON / Markdown
files written atomically (a reader never sees half a file: each is written to a temporary name in
the same directory and renamed).
"""
from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

from scripts.harness import ROOT

REPORTS = ROOT / "reports"


def machine() -> dict:
    """Host name, CPU model, logical CPUs, Python and OS of the machine a report ran on."""
    cpu = ""
    try:
        cpu = next(l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"hostname": platform.node(), "cpu": cpu, "logical_cpus": os.cpu_count(), "python": platform.python_version(),
            "os": platform.platform()}


def meta(t0: float, **fields) -> dict:
    """A report's "meta": the date and the machine, then ``fields`` in their order, then
    "report_seconds" since ``t0`` (a ``time.time()``)."""
    return {"date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "machine": machine(), **fields,
            "report_seconds": time.time() - t0}


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend (reports run without a display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: Path, dpi: int) -> None:
    """``fig`` as a PNG at ``path`` (written under a temporary name, then renamed), then closed."""
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=dpi)
    tmp.replace(path)
    pyplot().close(fig)


def table_head(header: str) -> list[str]:
    """A Markdown table's header line ``"| a | b |"`` and its rule ``"|---|---|"`` (one cell a column)."""
    return [header, "|" + "---|" * (header.count("|") - 1)]


def fmt(v, f: str = "{:.3g}") -> str:
    """A table cell: ``v`` formatted by ``f``, or "—" where there is no value."""
    return "—" if v is None else f.format(v)


def vec(v) -> str:
    """A table cell of a vector (components to 4 decimals, signed), or "—"."""
    return "—" if v is None else "(" + ", ".join(f"{c:+.4f}" for c in v) + ")"


def write_text_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_json_atomic(path: Path, obj) -> None:
    write_text_atomic(path, json.dumps(obj, indent=2, default=float) + "\n")


def write_report(stem: str, data, text: str) -> None:
    """``reports/<stem>.json`` (``data``) and ``reports/<stem>.md`` (``text``), atomically."""
    REPORTS.mkdir(exist_ok=True)
    write_json_atomic(REPORTS / f"{stem}.json", data)
    write_text_atomic(REPORTS / f"{stem}.md", text)
