"""Reliability of the bindings: Ctrl-C during an in-process run raises KeyboardInterrupt promptly
and leaves the interpreter usable; from_arrays refuses what it used to truncate or misread
(complex nodes, fractional indices, wrong types, NaN values) with TypeError / ValueError naming
the argument; outputs are never written over a device; absurd thread counts are refused."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

tled = pytest.importorskip("tled", reason="Python bindings not installed: run scripts/setup.sh")

ROOT = Path(__file__).resolve().parents[2]
COLUMN = ROOT / "cases" / "column" / "case.toml"
MATERIAL = {"model": "neo_hookean", "youngs_modulus": 3000.0, "poisson_ratio": 0.49, "density": 1000.0}
BOUNDARY = {
    "fix_bottom": {"type": "fixed", "set": "bottom"},
    "pull_top": {"type": "displacement", "set": "top", "value": [0.5, 0.0, 0.3], "curve": "smooth345", "duration": 10.0},
}
SOLVER = {"type": "tled", "end_time": 40.0, "dt_safety": 0.9, "damping": 2.0}


@pytest.fixture(scope="module")
def column():
    return tled.load(COLUMN, "tension")


def from_arrays(column, **over):
    es = column.element_sets[0]
    args = dict(nodes=column.nodes, element_sets=[{"name": "column", "conn": es["conn"], "formulation": "hex8_ui",
                                                   "material": "tissue"}],
                materials={"tissue": MATERIAL}, node_sets=column.node_sets, boundary=BOUNDARY, solver=SOLVER,
                name="column")
    args.update(over)
    return tled.from_arrays(**args)


def conn_set(column, conn):
    return [{"name": "column", "conn": conn, "formulation": "hex8_ui", "material": "tissue"}]


def test_from_arrays_refuses_complex_and_fractional_input(column):
    with pytest.raises(TypeError, match=r"nodes must hold real numbers.*complex"):
        from_arrays(column, nodes=column.nodes.astype(np.complex128))
    conn = column.element_sets[0]["conn"].astype(np.float64)
    conn[3, 2] += 0.5
    with pytest.raises(ValueError, match=r"element_sets\[0\]\.conn\[3, 2\] = .*\.5 is not a whole number"):
        from_arrays(column, element_sets=conn_set(column, conn))
    sets = dict(column.node_sets)
    sets["top"] = sets["top"].astype(np.float64) + 0.25
    with pytest.raises(ValueError, match=r"node_sets\.top\[0\] = .* is not a whole number"):
        from_arrays(column, node_sets=sets)
    with pytest.raises(TypeError, match=r"node_sets\.top must hold real numbers"):
        from_arrays(column, node_sets={**column.node_sets, "top": ["a", "b"]})
    # whole-number floats are exact indices: accepted, the same model
    same = from_arrays(column, element_sets=conn_set(column, column.element_sets[0]["conn"].astype(np.float64)))
    assert np.array_equal(same.element_sets[0]["conn"], column.element_sets[0]["conn"])


def test_from_arrays_wrong_types_are_type_errors(column):
    for over, what in [(dict(boundary=[1, 2]), "boundary must be a dict"),
                       (dict(solver="tled"), "solver must be a dict"),
                       (dict(node_sets=[1]), "node_sets must be a dict"),
                       (dict(element_sets="column"), "element_sets must be a list of dicts"),
                       (dict(element_sets=[5]), r"element_sets\[0\] must be a dict"),
                       (dict(boundary={"fix_bottom": 3}), "boundary.fix_bottom must be a dict"),
                       (dict(solver={**SOLVER, "dt": object()}), "not a case-file value")]:
        with pytest.raises(TypeError, match=what):
            from_arrays(column, **over)
    loop: dict = {"type": "tled"}
    loop["self"] = loop
    with pytest.raises(TypeError, match="contain themselves"):
        from_arrays(column, solver=loop)


def test_from_arrays_names_a_nan_boundary_value(column):
    bad = {**BOUNDARY, "pull_top": {**BOUNDARY["pull_top"], "value": [0.5, float("nan"), 0.3]}}
    with pytest.raises(ValueError, match=r"boundary\.pull_top\.value\[1\] = nan is not a finite number"):
        from_arrays(column, boundary=bad)


def test_write_mesh_refuses_a_device(column, tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(tled.TledError, match="not a regular file") as e:
        column.write_mesh(fifo)
    assert e.value.exit_status == 4 and fifo.is_fifo()
    dev = tmp_path / "null_device"
    try:
        os.mknod(dev, 0o666 | __import__("stat").S_IFCHR, os.makedev(1, 3))
    except PermissionError:
        return
    with pytest.raises(tled.TledError, match="not a regular file"):
        column.write_mesh(dev)
    assert dev.is_char_device()


def test_absurd_thread_count_is_refused(column):
    with pytest.raises(tled.TledError, match="threads = 100000") as e:
        column.run(threads=100000)
    assert e.value.exit_status == 2


def test_ctrl_c_during_a_run_raises_keyboard_interrupt(tmp_path):
    # A child interpreter runs a long column run (4000 s: minutes of work), gets SIGINT once
    # stepping, must raise KeyboardInterrupt within seconds and then run again normally.
    script = textwrap.dedent(f"""
        import sys, time, tled
        text = open({str(COLUMN)!r}).read().replace("end_time = 40.0", "end_time = 4000.0")
        open({str(tmp_path / "long.toml")!r}, "w").write(text)
        m = tled.load({str(tmp_path / "long.toml")!r}, "tled")  # damped TLED (the base case is DR)
        print("start", flush=True)
        t0 = time.monotonic()
        try:
            m.run(threads=1)
            print("finished without interrupt")
            sys.exit(1)
        except KeyboardInterrupt:
            print(f"interrupted after {{time.monotonic() - t0:.2f}} s", flush=True)
        short = tled.load({str(COLUMN)!r}, "tled")
        r = short.run(threads=1)
        print("second run", r.status, flush=True)
    """)
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "start"
    import time
    time.sleep(1.0)
    p.send_signal(signal.SIGINT)
    try:
        out, err = p.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        p.kill()
        raise AssertionError("the run did not stop on SIGINT")
    assert p.returncode == 0, out + err
    assert "interrupted after" in out and "second run completed" in out, out + err
    seconds = float(out.split("interrupted after ")[1].split(" s")[0])
    assert seconds < 30, out
