"""scripts/study.py: a timed oracle job whose result another process solved while the job waited on
the cache lock (a report running beside the study, `run_reports.py --parallel`) must not take its
own wait for the oracle's CPU time: it solves again, timed. The oracle is replaced by a stub."""
import json
import time

from scripts import harness as H
from scripts import study as S


def burn(seconds):
    t = time.process_time()
    while time.process_time() - t < seconds:
        pass


def run_with(monkeypatch, tmp_path, solved_elsewhere):
    calls = []

    def fake_oracle(d, element, extra=None, force=False):
        calls.append(force)
        out = tmp_path / "oracle_cache" / "k" / element
        out.mkdir(parents=True, exist_ok=True)
        here = force or not solved_elsewhere
        if here:
            burn(0.2)  # the solve: CPU time of this process
        (out / "result.json").write_text(json.dumps({"converged": True}))
        return {"converged": True, "dir": str(out), "solved_here": here}

    monkeypatch.setattr(H, "run_oracle", fake_oracle)
    monkeypatch.setattr(H, "RUNS", tmp_path)
    monkeypatch.setattr(H, "oracle_key", lambda d: "k")
    monkeypatch.setattr(S, "export", lambda job: tmp_path / "problem")
    res = S.execute({"kind": "oracle", "case": "cylinder", "variant": "hexa_coarse", "element": "q1p0"})
    return res, calls


def test_an_oracle_solved_by_another_process_is_solved_again_to_time_it(monkeypatch, tmp_path):
    res, calls = run_with(monkeypatch, tmp_path, solved_elsewhere=True)
    assert calls == [False, True]
    assert res["cpu_seconds"] >= 0.2
    cpu = json.loads((tmp_path / "oracle_cache" / "k" / "q1p0" / "cpu.json").read_text())
    assert cpu["cpu_seconds"] == res["cpu_seconds"]


def test_an_oracle_this_job_solved_is_timed_once(monkeypatch, tmp_path):
    res, calls = run_with(monkeypatch, tmp_path, solved_elsewhere=False)
    assert calls == [False] and res["cpu_seconds"] >= 0.2
