"""Study runner: independent solver and oracle runs dispatched through Dask's distributed scheduler.

A study is a list of jobs; each job is a plain dict (JSON-serialisable, so it travels to any
worker):

    {"kind": "tled", "case": "column", "variant": "n4_ui", "set": {"mesh.cells": [4, 4, 40]},
     "threads": 1}
    {"kind": "oracle", "case": "column", "variant": "n4", "set": {...}, "element": "q1p0",
     "extra": ["--increments", "10"]}

``set`` holds overrides of the case (dotted key paths into the case file, ``tled run --set``; the
bindings' ``set=``), applied on top of ``scene`` (an existing scene) if the job names one; no case
file is written. A job's problem directory is ``runs/study/<case>/<variant>/`` (``mesh.vtu`` +
``mesh.json`` from ``tled mesh``).

CPU time: a job records the CPU time (user + system) it cost (getrusage of the worker process and
its children: the solver runs in-process through the bindings, the oracle as a subprocess), in
``cpu.json`` beside the cached result; on a shared machine it is the cost of the run
on one core, whatever the load (wall times grow with the load). A job with "timed" (default true)
whose cached result has no ``cpu.json`` (made by another script) is run again to measure it; a job
with "timed": false (e.g. a reference solve) takes any cached result.

A solver run that stops with a diagnosis naming a longer load ramp ("set solver.load_iterations =
N") is run again with it, up to twice (element_table.retry_overrides): the study measures the
configuration a user gets by following the solver's own advice. Its "retry_overrides" say what was
added; its CPU time is the whole cost, the stopped attempts included ("failed_attempt_cpu_seconds").

Caching: oracle results through harness.run_oracle (runs/oracle_cache, keyed by the hash of the
oracle's inputs and code). Solver runs in ``runs/study_cache/<key>/``, keyed by the SHA-256 of the
tled binary, the case text, the scene, the overrides, the mesh files they name and the thread count: a
rebuilt solver or a changed case reruns, an unchanged one is read back (with the wall time and
date of the run that made it, recorded in its summary).

Engine: ``run_jobs(jobs)`` submits ``execute(job)`` for every job to a dask.distributed Client.
The scheduler is the one at ``$TLEDBENCH_DASK_SCHEDULER`` (e.g. ``tcp://head:8786``: a cluster,
unchanged code; its workers must see this repository at the same path, i.e. a shared file system,
and have the same environment) or else a LocalCluster started here with ``n_workers`` worker
processes of one thread each (default ``$TLEDBENCH_STUDY_WORKERS`` or the number of logical CPUs).
Timing studies pass n_workers=1 so that runs never overlap and each wall time is one run alone
(on a 2-core machine two concurrent runs would share the cores and inflate each other's times).

CLI (a smoke test of the engine), from the repository root: ``.venv/bin/python -m scripts.study --workers 2 column:n2:q1p0 ...``
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import resource
import shutil
import sys
import time
from pathlib import Path

from scripts import element_table as ET
from scripts import harness as H
from scripts import report_common as R

STUDY_RUNS = H.RUNS / "study"
SOLVER_CACHE = H.RUNS / "study_cache"
SCHEDULER_ENV = "TLEDBENCH_DASK_SCHEDULER"
WORKERS_ENV = "TLEDBENCH_STUDY_WORKERS"


def case_path(case: str) -> Path:
    return H.ROOT / "cases" / case / "case.toml"


def variant(job: dict) -> tuple[str | None, dict]:
    """(scene, overrides) of a job."""
    return job.get("scene"), dict(job.get("set") or {})


def variant_id(job: dict) -> str:
    """What a job's problem depends on besides the case file: its scene and overrides, as text."""
    scene, overrides = variant(job)
    return json.dumps({"scene": scene, "set": overrides}, sort_keys=True)


def problem_dir(job: dict) -> Path:
    return STUDY_RUNS / job["case"] / job["variant"]


def _tled_binary_hash() -> str:
    st = H.TLED.stat()
    memo = SOLVER_CACHE / ".binary_hash.json"
    try:
        m = json.loads(memo.read_text())
        if m["mtime"] == st.st_mtime and m["size"] == st.st_size:
            return m["sha256"]
    except (OSError, ValueError, KeyError):
        pass
    h = hashlib.sha256(H.TLED.read_bytes()).hexdigest()
    SOLVER_CACHE.mkdir(parents=True, exist_ok=True)
    R.write_json_atomic(memo, {"mtime": st.st_mtime, "size": st.st_size, "sha256": h})
    return h


def solver_key(job: dict) -> str:
    text = case_path(job["case"]).read_text()
    h = hashlib.sha256()
    h.update(_tled_binary_hash().encode())
    h.update(text.encode())
    h.update(variant_id(job).encode())
    h.update(str(job.get("threads")).encode())
    paths = set(re.findall(r'path = "([^"]+)"', text))
    if "mesh.path" in (job.get("set") or {}):
        paths.add(str(job["set"]["mesh.path"]))
    for rel in sorted(paths):
        f = case_path(job["case"]).parent / rel
        if f.exists():
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def export(job: dict) -> Path:
    d = problem_dir(job)
    sha = hashlib.sha256((case_path(job["case"]).read_text() + variant_id(job)).encode()).hexdigest()
    if (d / "mesh.json").exists() and (d / ".variant_sha").exists() and (d / ".variant_sha").read_text() == sha:
        return d
    scene, overrides = variant(job)
    H.export_mesh(case_path(job["case"]), scene, d, overrides)
    R.write_text_atomic(d / ".variant_sha", sha)
    return d


# How cpu_seconds is measured; a cached solver run timed another way is run again. The solver
# runs in the worker process itself when the bindings are installed (harness.run_solver), so the
# children's CPU time alone read 0 s for every in-process run: the clock counts both.
CPU_CLOCK = "self+children"


def _cpu() -> float:
    """User + system CPU time of this process (all its threads) and of its finished children. A
    worker runs one job at a time (studies time with one worker), so a difference around a job is
    that job's cost, whether it ran in-process (bindings) or as a subprocess (CLI, oracle)."""
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def _timed_with_this_clock(cpu_json: Path) -> bool:
    return cpu_json.exists() and json.loads(cpu_json.read_text()).get("cpu_clock") == CPU_CLOCK


def _run_tled(job: dict) -> dict:
    key = solver_key(job)
    out = SOLVER_CACHE / key
    timed = _timed_with_this_clock(out / "cpu.json") or not job.get("timed", True)
    if timed and (out / "summary.json").exists() and ((out / "result.vtu").exists() or (out / "not_converged.vtu").exists()):
        H.log(f"study {job['case']}/{job['variant']}: cached solver run {out}")
        res = {"ok": True, "summary": json.loads((out / "summary.json").read_text()), "cached": True}
        if (out / "cpu.json").exists():
            res["retry_overrides"] = json.loads((out / "cpu.json").read_text()).get("retry_overrides")
        vtu = out / "result.vtu"
        if not vtu.exists():
            vtu, res["not_converged"] = out / "not_converged.vtu", True
        res["u"] = H.read_vtu_points(vtu, "displacement")
        if (out / "cpu.json").exists():
            res.update({k: v for k, v in json.loads((out / "cpu.json").read_text()).items() if k.endswith("seconds")})
    else:
        scene, overrides = variant(job)
        tmp = SOLVER_CACHE / f".{key}.tmp-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        H.log(f"study {job['case']}/{job['variant']}: tled run ({job.get('threads') or 'all'} threads)")
        c0 = _cpu()
        res = H.run_solver(case_path(job["case"]), scene, tmp, threads=job.get("threads"), overrides=overrides)
        retry, failed_cpu = {}, 0.0
        for _ in range(2):
            extra = ET.retry_overrides(res, None) if "summary" not in res else None
            if extra is None:
                break
            H.log(f"study {job['case']}/{job['variant']}: stopped ({ET.diagnosis(res)[:120]}); again with {extra}")
            failed_cpu = _cpu() - c0
            retry.update(extra)
            shutil.rmtree(tmp, ignore_errors=True)
            res = H.run_solver(case_path(job["case"]), scene, tmp, threads=job.get("threads"), overrides={**(overrides or {}), **retry})
        res["cpu_seconds"] = _cpu() - c0
        res["retry_overrides"] = retry or None
        if "summary" in res:
            R.write_json_atomic(tmp / "cpu.json", {"cpu_seconds": res["cpu_seconds"], "cpu_clock": CPU_CLOCK,
                                                   "retry_overrides": retry or None, "failed_attempt_cpu_seconds": failed_cpu,
                                                   "process_seconds": res["process_seconds"],
                                                   "loadavg": os.getloadavg()[0], "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")})
            shutil.rmtree(out, ignore_errors=True)
            os.replace(tmp, out)
        res["cached"] = False
    res["run_dir"] = str(out)
    res["key"] = key
    return res


def execute(job: dict) -> dict:
    """Run one job (on whichever worker it lands). Returns a dict with the result and "job"."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    t0 = time.perf_counter()
    if job["kind"] == "noop":  # the engine's smoke test: no solver involved
        return {"job": job, "ok": True, "pid": os.getpid(), "value": sum(job.get("values", []))}
    if job["kind"] not in ("tled", "oracle"):
        raise ValueError(f"job kind '{job['kind']}' (expected tled, oracle or noop)")
    d = export(job)
    load0 = os.getloadavg()[0]
    if job["kind"] == "tled":
        res = _run_tled(job)
    elif job["kind"] == "oracle":
        # a timed job needs the CPU time of its own solve. When this call did not solve (the cache
        # held the result without a timing, or another process, a report running beside the
        # study, solved it while this job waited on the cache lock: a coarse cylinder oracle once
        # read 0.149 s CPU for 3.5 s wall) and no timing is on record, solve again, timed.
        timed = job.get("timed", True)
        c0 = _cpu()
        res = H.run_oracle(d, job["element"], job.get("extra"))
        if timed and not res["solved_here"] and not (Path(res["dir"]) / "cpu.json").exists():
            H.log(f"study: oracle {job['element']} on {d} has no timing of its own solve; solving again to time it")
            c0 = _cpu()
            res = H.run_oracle(d, job["element"], job.get("extra"), force=True)
        if res["solved_here"] and timed:
            R.write_json_atomic(Path(res["dir"]) / "cpu.json", {"cpu_seconds": _cpu() - c0, "cpu_clock": CPU_CLOCK, "loadavg": os.getloadavg()[0],
                                                                "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")})
        cj = Path(res["dir"]) / "cpu.json"
        if cj.exists():
            res["cpu_seconds"] = json.loads(cj.read_text())["cpu_seconds"]
        res["ok"] = bool(res.get("converged", True))
    else:
        raise ValueError(f"job kind '{job['kind']}' (expected tled, oracle or noop)")
    res["job"] = job
    res["loadavg_before"], res["loadavg_after"] = load0, os.getloadavg()[0]
    res["problem_dir"] = str(d)
    res["job_seconds"] = time.perf_counter() - t0
    res["worker_pid"] = os.getpid()
    return res


def client(n_workers: int | None = None):
    """A dask.distributed Client: the scheduler at $TLEDBENCH_DASK_SCHEDULER, or a LocalCluster."""
    from distributed import Client, LocalCluster

    address = os.environ.get(SCHEDULER_ENV)
    if address:
        H.log(f"study: connecting to the Dask scheduler at {address}")
        return Client(address)
    n = n_workers or int(os.environ.get(WORKERS_ENV, 0)) or os.cpu_count() or 1
    # workers import this module (scripts.study): put the repository root on their path
    os.environ["PYTHONPATH"] = os.pathsep.join([str(H.ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=40)
    H.log(f"study: LocalCluster with {n} worker process(es), 1 thread each")
    return Client(cluster)


def run_jobs(jobs: list[dict], n_workers: int | None = None, c=None) -> list[dict]:
    """Run every job through the Dask scheduler; results in the order of ``jobs``. A failed job
    raises here with its job named."""
    own = c is None
    c = c or client(n_workers)
    try:
        futures = c.map(execute, jobs, pure=False)
        out = []
        for job, fut in zip(jobs, futures):
            try:
                out.append(fut.result())
            except Exception as e:  # noqa: BLE001
                raise RuntimeError(f"study job {job.get('case')}/{job.get('variant')} ({job['kind']}) failed: {e}") from e
        return out
    finally:
        if own:
            cluster = getattr(c, "cluster", None)
            c.close()
            if cluster is not None:
                cluster.close()


def main(argv: list[str]) -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("jobs", nargs="*", help="noop:N (a trivial job), or CASE:SCENE:tled|q1p0|q2q1|p2p1")
    a = ap.parse_args(argv)
    jobs = []
    for s in a.jobs or ["noop:1", "noop:2"]:
        parts = s.split(":")
        if parts[0] == "noop":
            jobs.append({"kind": "noop", "case": "-", "variant": s, "values": [int(parts[1])]})
        else:
            case, scene, what = parts
            job = {"case": case, "variant": scene, "scene": scene}
            job.update({"kind": "tled"} if what == "tled" else {"kind": "oracle", "element": what})
            jobs.append(job)
    for r in run_jobs(jobs, a.workers):
        print(json.dumps({k: v for k, v in r.items() if k in ("job", "ok", "pid", "worker_pid", "value", "job_seconds")}, default=str))


if __name__ == "__main__":
    main(sys.argv[1:])
