"""scripts/report_error_vs_time.py: the speed-up at equal error on a small synthetic table."""
from scripts import report_error_vs_time as R


def pt(config, oracle, err, sec, level=0):
    return {"config": config, "oracle": oracle, "error_rms_m": err, "seconds": sec, "level": level}


def test_speedup_takes_the_fastest_solver_run_at_equal_or_lower_error_worst_over_the_oracle_runs():
    pts = [
        pt("Q1", True, 1e-3, 10.0, 0), pt("Q1", True, 1e-4, 40.0, 1), pt("Q1", True, 1e-6, 400.0, 2),
        pt("DR", False, 2e-3, 0.1, 0),  # less accurate than every oracle run: never used
        pt("DR", False, 9e-4, 2.0, 1),  # reaches 1e-3 (5×)
        pt("DR", False, 1e-3, 1.0, 2),  # equal error counts, and is faster: 10×
        pt("Hexa", False, 5e-5, 8.0, 1),  # reaches 1e-4: 5×
        pt("TLED", False, 1e-4, 20.0, 1),  # reaches 1e-4 but slower than Hexa
    ]
    sp = R.speedup_at_equal_error(pts)
    assert sp["oracle_runs"] == 3
    rows = sp["rows"]
    assert [r["oracle"]["error_rms_m"] for r in rows] == [1e-3, 1e-4, 1e-6]
    assert rows[0]["solver"]["config"] == "DR" and rows[0]["solver"]["level"] == 2 and rows[0]["speedup"] == 10.0
    assert rows[1]["solver"]["config"] == "Hexa" and rows[1]["speedup"] == 5.0
    assert rows[2]["solver"] is None and rows[2]["speedup"] is None
    assert sp["worst"] == 5.0
    assert sp["unreached"] == [rows[2]["oracle"]] and sp["unreached"][0]["level"] == 2
    text = "\n".join(R.speedup_markdown(sp))
    assert "worst **5×**" in text and "**1 of 3**" in text and "unreached" in text


def test_no_solver_run_reaching_any_oracle_accuracy_has_no_worst():
    sp = R.speedup_at_equal_error([pt("Q1", True, 1e-5, 3.0), pt("DR", False, 1e-4, 0.1)])
    assert sp["worst"] is None and len(sp["unreached"]) == 1
    assert "none reached" in "\n".join(R.speedup_markdown(sp))
