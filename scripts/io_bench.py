#!/usr/bin/env python3
"""Result-file cost on a 205,379-element model (a 59 × 59 × 59 hex8 box): for each output.format,
the time `tled run` spends after its time loop (writing result.vtu, energy.csv and summary.json:
total_seconds − wall_seconds of summary.json), the file size, and the time to read the file back
with `tled check` (a case that loads it as its mesh) and with meshio. Writes a Markdown table to
stdout. Usage: scripts/io_bench.py [work_dir]"""
import json
import sys
import tempfile
import time
from pathlib import Path

import harness as H

N = 59
CASE = f"""
[mesh]
type = "box"
origin = [0.0, 0.0, 0.0]
size = [0.1, 0.1, 0.1]
cells = [{N}, {N}, {N}]

[materials.tissue]
model = "neo_hookean"
youngs_modulus = 3000.0
poisson_ratio = 0.45
density = 1000.0

[[element_sets]]
name = "block"
material = "tissue"
formulation = "hex8_ui"

[node_sets.bottom]
plane = {{ axis = "z", value = 0.0 }}

[boundary.fix]
type = "fixed"
set = "bottom"

[solver]
end_time = 1e-5

[output]
format = "{{fmt}}"
"""

READ_CASE = CASE.split("[mesh]")[0] + '[mesh]\ntype = "file"\npath = "{path}"\n' + CASE.split("cells = ")[1].split("\n", 1)[1]


def main() -> None:
    import meshio

    work = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp())
    rows = []
    for fmt in ["ascii", "binary", "zlib"]:
        d = work / fmt
        d.mkdir(parents=True, exist_ok=True)
        case = d / "case.toml"
        case.write_text(CASE.replace("{fmt}", fmt))
        p = H.tled_cmd("run", str(case), "--out", str(d / "out"), "--threads", "1")
        assert p.returncode == 0, p.stderr
        s = json.loads((d / "out" / "summary.json").read_text())
        vtu = d / "out" / "result.vtu"
        read_case = d / "read.toml"
        read_case.write_text(READ_CASE.replace("{path}", str(vtu)).replace("{fmt}", fmt))
        t0 = time.perf_counter()
        p = H.tled_cmd("check", str(read_case))
        t_check = time.perf_counter() - t0
        assert p.returncode == 0, p.stderr
        t0 = time.perf_counter()
        meshio.read(vtu)
        t_meshio = time.perf_counter() - t0
        rows.append((fmt, s["elements"], s["total_seconds"] - s["wall_seconds"], vtu.stat().st_size, t_check, t_meshio))
    print("| format | elements | write (s, after the loop) | size (MB) | `tled check` (s) | meshio read (s) |")
    print("|---|---|---|---|---|---|")
    for fmt, ne, tw, size, tc, tm in rows:
        print(f"| {fmt} | {ne} | {tw:.2f} | {size / 1e6:.1f} | {tc:.2f} | {tm:.2f} |")


if __name__ == "__main__":
    main()
