"""scripts/report_index.py links every report and plot it finds (glob) and lists the versions."""
from scripts import report_index as RI


def test_index_links_every_report_and_plot(tmp_path, monkeypatch):
    (tmp_path / "alpha.md").write_text("# Alpha study\n\ntext\n")
    (tmp_path / "alpha.png").write_bytes(b"\x89PNG")
    (tmp_path / "beta_new.md").write_text("no heading\n")
    (tmp_path / "gamma.png").write_bytes(b"\x89PNG")
    (tmp_path / "index.md").write_text("# stale index\n")
    monkeypatch.setattr(RI, "REPORTS", tmp_path)
    RI.main()
    text = (tmp_path / "index.md").read_text()
    assert "- [Alpha study](alpha.md) — [alpha.png](alpha.png)" in text
    assert "- [beta_new](beta_new.md)" in text
    assert "![gamma](gamma.png)" in text and "stale index" not in text and "(index.md)" not in text
    for key in ("fenics-dolfinx", "petsc", "scikit-fem", "gmsh", "meshio", "numpy", "python", "rustc", "nalgebra",
                "git commit", "tled (cargo package version)", "logical_cpus"):
        assert f"| {key} |" in text, key


def test_index_states_the_last_whole_main_job(tmp_path, monkeypatch):
    import json

    (tmp_path / "alpha.md").write_text("# Alpha\n")
    monkeypatch.setattr(RI, "REPORTS", tmp_path)
    RI.main()
    assert "last whole main job" not in (tmp_path / "index.md").read_text()
    job = {"date": "2026-12-18 12:00:00 UTC", "machine": {"hostname": "vm", "cpu": "CPU", "logical_cpus": 2}, "parallel": 2,
           "wall_minutes": 29.09, "empty_oracle_cache_at_start": True, "minutes_per_chain": {"convergence, error_vs_time": 20.6, "bench": 6.4}}
    (tmp_path / "main_job.json").write_text(json.dumps(job))
    RI.main()
    text = (tmp_path / "index.md").read_text()
    assert ("The last whole main job (`scripts/run_reports.py`, every report): 29.1 min wall with `--parallel 2`, on "
            "2026-12-18 12:00:00 UTC on vm (CPU, 2 logical CPUs), starting from an empty oracle cache") in text
    assert "convergence, error_vs_time 20.6 min, bench 6.4 min." in text
