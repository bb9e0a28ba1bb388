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
