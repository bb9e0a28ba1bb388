"""The Python bindings (package ``tled``, solver/python): numpy round trip, errors as exceptions
with the CLI's messages, an array-built model equal to the case-file model bit for bit, the GIL
released during a solve, and the harness giving the same result in-process and through the CLI."""
from __future__ import annotations

import json
import os
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

tled = pytest.importorskip("tled", reason="Python bindings not installed: run scripts/setup.sh")

from scripts import harness as H  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
COLUMN = ROOT / "cases" / "column" / "case.toml"
ELLIPSOID = ROOT / "cases" / "ellipsoid" / "case.toml"

# The column case (cases/column/case.toml, scene `tled`: damped TLED) restated as plain data for from_arrays.
COLUMN_MATERIAL = {"model": "neo_hookean", "youngs_modulus": 3000.0, "poisson_ratio": 0.49, "density": 1000.0}
COLUMN_BOUNDARY = {
    "fix_bottom": {"type": "fixed", "set": "bottom"},
    "pull_top": {"type": "displacement", "set": "top", "value": [0.5, 0.0, 0.3], "curve": "smooth345", "duration": 10.0},
}
COLUMN_SOLVER = {"type": "tled", "end_time": 40.0, "dt_safety": 0.9, "damping": 2.0, "hourglass_kappa": 0.075}


def column_from_arrays(model: "tled.Model", **over) -> "tled.Model":
    es = model.element_sets[0]
    args = dict(
        nodes=model.nodes,
        element_sets=[{"name": "column", "conn": es["conn"], "formulation": "hex8_ui", "material": "tissue"}],
        materials={"tissue": COLUMN_MATERIAL},
        node_sets=model.node_sets,
        boundary=COLUMN_BOUNDARY,
        solver=COLUMN_SOLVER,
        output={"reactions": ["top", "bottom"]},
        name="column",
    )
    args.update(over)
    return tled.from_arrays(**args)


@pytest.fixture(scope="module")
def column():
    return tled.load(COLUMN, "tled")


@pytest.fixture(scope="module")
def column_run(column):
    return column.run(threads=2)


def test_numpy_round_trip(column):
    nodes = column.nodes
    assert nodes.shape == (496, 3) and nodes.dtype == np.float64
    [es] = column.element_sets
    assert es["conn"].shape == (270, 8) and es["conn"].dtype == np.int64
    assert es["formulation"] == "hex8_ui" and es["material"] == "tissue" and es["poisson_ratio"] == 0.49
    sets = column.node_sets
    assert sorted(sets) == ["bottom", "side_line", "top"]
    assert np.all(nodes[sets["top"], 2] == 1.0) and len(sets["top"]) == 16
    # arrays → model → arrays: unchanged
    back = column_from_arrays(column)
    assert np.array_equal(back.nodes, nodes)
    assert np.array_equal(back.element_sets[0]["conn"], es["conn"])
    assert all(np.array_equal(back.node_sets[k], v) for k, v in sets.items())
    # non-contiguous and int32 / float32 inputs are accepted (converted)
    again = column_from_arrays(column, nodes=np.asfortranarray(nodes.astype(np.float64)))
    assert np.array_equal(again.nodes, nodes)


def test_results_are_numpy(column, column_run):
    r = column_run
    assert r.status == "completed" and r.converged
    assert r.u.shape == (496, 3) and r.f_int.shape == (496, 3)
    assert r.J.shape == (270,) and r.von_mises.shape == (270,)
    assert set(r.reactions) == {"top", "bottom"} and r.reactions["top"].shape == (3,)
    # the summary is summary.json's content
    assert r.summary["status"] == "completed" and r.summary["nodes"] == 496 and r.summary["steps"] > 1000
    assert r.summary["reaction_forces"]["top"] == list(r.reactions["top"])
    assert list(r.history) == ["step", "time", "kinetic", "strain", "hourglass", "external_work",
                               "damping_dissipation"]
    assert r.history["time"][-1] == pytest.approx(40.0, rel=1e-3)
    # the imposed displacement is reached on the top face
    top = column.node_sets["top"]
    assert np.allclose(r.u[top], [0.5, 0.0, 0.3], atol=1e-12)


def test_array_model_equals_case_file_model_bit_for_bit(column, column_run):
    r2 = column_from_arrays(column).run(threads=2)
    assert np.array_equal(r2.u, column_run.u)
    assert np.array_equal(r2.f_int, column_run.f_int)
    assert np.array_equal(r2.J, column_run.J) and np.array_equal(r2.von_mises, column_run.von_mises)
    for k in ("top", "bottom"):
        assert np.array_equal(r2.reactions[k], column_run.reactions[k])
    assert r2.summary["steps"] == column_run.summary["steps"] and r2.summary["dt"] == column_run.summary["dt"]
    assert np.array_equal(r2.history["kinetic"], column_run.history["kinetic"])


def test_invalid_array_input_names_the_field(column):
    bad = dict(COLUMN_MATERIAL, poisson_ratio=0.6)
    with pytest.raises(tled.TledError) as e:
        column_from_arrays(column, materials={"tissue": bad})
    msg = str(e.value)
    assert "materials.tissue.poisson_ratio" in msg and "0.6" in msg and "<arrays column>" in msg
    assert isinstance(e.value, ValueError) and e.value.exit_status == 2
    assert e.value.diagnostics[0]["location"] == "materials.tissue.poisson_ratio"

    with pytest.raises(tled.TledError, match=r"boundary\.pull_top.*unknown field `valeu`.*did you mean `value`"):
        column_from_arrays(column, boundary={**COLUMN_BOUNDARY, "pull_top": {
            "type": "displacement", "set": "top", "valeu": [0.5, 0, 0.3], "duration": 10.0}})

    conn = column.element_sets[0]["conn"].copy()
    conn[7, 3] = 10_000
    with pytest.raises(tled.TledError, match=r"element_sets\[0\]\.conn.*cell 7 has node index 10000"):
        column_from_arrays(column, element_sets=[{"name": "column", "conn": conn, "formulation": "hex8_ui",
                                                  "material": "tissue"}])
    with pytest.raises(tled.TledError, match=r"element_sets\[0\]\.formulation.*'hex8_uii' is not known.*hex8_ui"):
        column_from_arrays(column, element_sets=[{"name": "column", "conn": conn % 496, "formulation": "hex8_uii",
                                                  "material": "tissue"}])


def test_case_file_error_is_the_cli_message(tmp_path):
    text = COLUMN.read_text().replace("poisson_ratio = 0.49", "poisson_ratio = 0.5").replace(
        "damping = 2.0", "damping = -1.0")
    assert text != COLUMN.read_text()
    bad = tmp_path / "case.toml"  # the column's mesh is a generated box: no relative path to resolve
    bad.write_text(text)
    p = H.tled_cmd("run", str(bad), "--scene", "tled", "--out", str(tmp_path / "out"))
    with pytest.raises(tled.TledError) as e:
        tled.load(bad, "tled")  # the damped-TLED scene: solver.damping is its field
    assert p.returncode == 2 == e.value.exit_status
    assert str(e.value) == p.stderr.strip()
    locs = [d["location"] for d in e.value.diagnostics]
    # the run's scene is named with the field (the value is bad in the case as that scene merges it)
    assert "scene 'tled': materials.tissue.poisson_ratio" in locs and "scene 'tled': solver.damping" in locs, locs


def test_overrides_apply_on_top_of_the_scene(tmp_path):
    """``set=`` as ``tled run --set``: on top of the scene, the same values as the CLI's (the damped
    TLED scene: solver.end_time is its field)."""
    base = tled.load(COLUMN, "tled")
    m = tled.load(COLUMN, "tled", set={"materials.tissue.youngs_modulus": 6000.0, "mesh.cells": [2, 2, 10],
                                           "solver.end_time": 0.5})
    assert (base.num_elements, m.num_elements) == (270, 40)
    assert base.element_sets[0]["youngs_modulus"] == 3000.0 and m.element_sets[0]["youngs_modulus"] == 6000.0
    r = m.run(out=tmp_path / "py")
    p = H.tled_cmd("run", str(COLUMN), "--scene", "tled", "--out", str(tmp_path / "cli"),
                   *H.set_args({"materials.tissue.youngs_modulus": 6000.0, "mesh.cells": [2, 2, 10], "solver.end_time": 0.5}))
    assert p.returncode == 0, p.stderr
    cli = json.loads((tmp_path / "cli" / "summary.json").read_text())
    assert r.summary["overrides"] == cli["overrides"] == ["materials.tissue.youngs_modulus=6000.0", "mesh.cells=[2, 2, 10]",
                                                           "solver.end_time=0.5"]
    assert r.summary["steps"] == cli["steps"] and r.summary["end_time"] == 0.5
    u_cli = H.read_vtu_points(tmp_path / "cli" / "result.vtu", "displacement")
    assert np.abs(np.asarray(r.u) - u_cli).max() <= 1e-12 * np.abs(u_cli).max()


def test_bad_override_names_the_key_and_the_value():
    with pytest.raises(tled.TledError, match=r"solver\.end_time.*abc") as e:
        tled.load(COLUMN, set={"solver.end_time": "abc"})
    assert e.value.exit_status == 2
    with pytest.raises(tled.TledError, match=r"poisson_ratio = 0\.7.*override materials\.tissue\.poisson_ratio=0\.7"):
        tled.load(COLUMN, "tension", set={"materials.tissue.poisson_ratio": 0.7})
    with pytest.raises(tled.TledError, match=r"not a case value"):
        tled.load(COLUMN, set={"solver.end_time": object()})


def test_stopped_run_raises_with_the_diagnosis(column, tmp_path):
    # Δt 5 × Δt_cr (the estimate is conservative; 1.5× still runs): the run blows up and is stopped by the energy / element checks
    m = column_from_arrays(column, solver={**COLUMN_SOLVER, "dt_safety": 5.0, "allow_unstable_dt": True,
                                           "end_time": 5.0, "damping": 0.0})
    with pytest.raises(tled.TledError) as e:
        m.run(out=tmp_path)
    assert e.value.exit_status == 3
    failure = json.loads((tmp_path / "failure.json").read_text())
    assert failure["status"] == "failed" and failure["diagnosis"] == str(e.value).replace("error: ", "").split("\n")
    assert not (tmp_path / "result.vtu").exists()


def test_backend_argument(column, tmp_path):
    with pytest.raises(ValueError, match="backend = 'tpu'"):
        column.run(backend="tpu")
    # a case the GPU backend does not implement is refused as `tled run --backend gpu` refuses it
    hexa = tled.load(ROOT / "cases" / "cylinder" / "case.toml", "hexa_coarse")
    with pytest.raises(tled.TledError, match="--backend gpu cannot run this case") as e:
        hexa.run(backend="gpu")
    assert e.value.exit_status == 2


def test_gpu_backend_runs_in_process_and_matches_the_cpu(column, tmp_path):
    """backend="gpu": the f32 device solve (lavapipe in CI) against the f64 CPU one, in memory and with out=."""
    short = column_from_arrays(column, solver={**COLUMN_SOLVER, "end_time": 1.0})
    try:
        g = short.run(backend="gpu")
    except tled.TledError as e:
        if "adapter" in str(e) and os.environ.get("TLED_REQUIRE_GPU") != "1":
            pytest.skip(f"no GPU adapter: {e}")
        raise
    c = short.run(threads=2)
    assert g.summary["backend"] == "gpu" and g.summary["precision"] == "f32" and g.summary["gpu_adapter"]
    assert c.summary["backend"] == "cpu"
    assert g.summary["steps"] == c.summary["steps"] > 100
    scale = np.abs(c.u).max()
    assert scale > 1e-3
    assert np.abs(g.u - c.u).max() < 1e-4 * scale, np.abs(g.u - c.u).max() / scale
    w = short.run(out=tmp_path, backend="gpu")
    assert json.loads((tmp_path / "summary.json").read_text())["backend"] == "gpu"
    assert np.array_equal(w.u, g.u)  # the device solve is deterministic (no atomics)


def test_gil_released_during_solve(column):
    """Python code keeps running in the main thread while a solve runs in another thread."""
    done = threading.Event()
    t = threading.Thread(target=lambda: (column.run(threads=1), done.set()))
    ticks = 0
    t.start()
    time.sleep(0.05)
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    t.join()
    # a held GIL would leave the main thread blocked until the solve ends (a few ticks at most)
    assert ticks > 100, f"the main thread ran only {ticks} times during the solve"


def test_dr_through_bindings():
    m = tled.load(ELLIPSOID, "coarse")
    assert m.solver_type == "dr"
    r = m.run(threads=2)
    assert r.status == "converged"
    s = r.summary
    assert s["converged"] and s["iterations"] == int(r.history["iteration"][-1])
    assert r.history["error_estimate"][-1] < s["tolerance"]
    assert s["reaction_forces"]["top"] == list(r.reactions["top"])


def test_harness_in_process_equals_cli(tmp_path):
    """harness.run_solver through the bindings and through the CLI: identical displacements,
    reactions, step counts and energies on the column (scene `tled`, damped TLED)."""
    a = H.run_solver(COLUMN, "tled", tmp_path / "bindings", threads=2)
    b = H.run_solver(COLUMN, "tled", tmp_path / "cli", threads=2, cli=True)
    assert a["ok"] and b["ok"], (a["stderr"], b["stderr"])
    assert a.get("bindings") and not b.get("bindings")
    assert np.array_equal(a["u"], b["u"])  # result.vtu stores shortest round-trip decimals: exact
    sa, sb = a["summary"], b["summary"]
    for k in ("steps", "dt", "dt_cr", "reaction_forces", "final_kinetic_energy", "final_strain_energy",
              "final_hourglass_energy", "external_work", "damping_dissipation", "max_abs_displacement", "nodes",
              "elements", "threads"):
        assert sa[k] == sb[k], k
    # both wrote the CLI's files
    for d in ("bindings", "cli"):
        assert {"result.vtu", "summary.json", "energy.csv"} <= {p.name for p in (tmp_path / d).iterdir()}
    assert (tmp_path / "bindings" / "energy.csv").read_text() == (tmp_path / "cli" / "energy.csv").read_text()
