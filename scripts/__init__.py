"""The project's scripts as one package: the harness, the case reports and the studies.

Run them from the repository root as modules, e.g. ``.venv/bin/python -m scripts.run_reports``;
they import each other as ``from scripts import harness as H``.
"""
