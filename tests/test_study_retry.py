"""scripts/study.py: a solver run that stops with a diagnosis naming a longer load ramp is run again
with it (up to twice), the retry recorded and its CPU time the whole cost; other stops and
converged runs are not retried. The solver is replaced by a stub: no run."""
import json

import numpy as np

from scripts import harness as H
from scripts import study as S


def stopped(n):
    return {"ok": False, "stderr": "", "failure": {"diagnosis": [f"DR stopped ... (hint: set solver.load_iterations = {n} (4× the ramp))"]}}


def converged(out):
    out.mkdir(parents=True, exist_ok=True)
    return {"ok": True, "summary": {"solver": "dr", "wall_seconds": 0.1}, "u": np.zeros((2, 3)), "process_seconds": 0.1}


def run_with(monkeypatch, tmp_path, outcomes):
    calls = []

    def fake(case, scene, out, threads=None, overrides=None):
        calls.append(dict(overrides or {}))
        o = outcomes[len(calls) - 1]
        return converged(out) if o == "ok" else stopped(o)

    monkeypatch.setattr(H, "run_solver", fake)
    monkeypatch.setattr(S, "SOLVER_CACHE", tmp_path)
    monkeypatch.setattr(S, "solver_key", lambda job: "k")
    job = {"kind": "tled", "case": "column", "variant": "n6", "set": {"mesh.cells": [6, 6, 60]}}
    return S._run_tled(job), calls


def test_a_stopped_run_is_run_again_with_the_ramp_its_diagnosis_names(monkeypatch, tmp_path):
    res, calls = run_with(monkeypatch, tmp_path, [2000, "ok"])
    assert res["ok"] and res["retry_overrides"] == {"solver.load_iterations": 2000}
    assert calls[1]["solver.load_iterations"] == 2000 and calls[1]["mesh.cells"] == [6, 6, 60]
    cpu = json.loads((tmp_path / "k" / "cpu.json").read_text())
    assert cpu["retry_overrides"] == {"solver.load_iterations": 2000}
    assert cpu["cpu_seconds"] >= cpu["failed_attempt_cpu_seconds"] >= 0.0


def test_at_most_two_retries_and_none_for_a_converged_run(monkeypatch, tmp_path):
    res, calls = run_with(monkeypatch, tmp_path, [2000, 8000, 32000])
    assert len(calls) == 3 and "summary" not in res
    assert calls[2]["solver.load_iterations"] == 8000
    res, calls = run_with(monkeypatch, tmp_path / "b", ["ok"])
    assert len(calls) == 1 and res["retry_overrides"] is None
