"""Generate the CI regression baselines tests/baselines/<name>.json (the only way they change).

    .venv/bin/python -m scripts.make_baselines            # every case in baselines.CASES
    .venv/bin/python -m scripts.make_baselines column_tension ellipsoid_coarse

Each case is run at its coarse resolution, its oracle solved (through the harness' cache keyed by
the oracle's input hash), and the figures, the error against the oracle, the oracle's input hash
and its solution written. tests/test_baselines.py compares fresh runs with these files.
"""
from __future__ import annotations

import sys

from scripts import baselines as B
from scripts import harness as H
from scripts import report_common as R


def main(names: list[str]) -> None:
    for n in names:
        if n not in B.CASES:
            sys.exit(f"unknown baseline '{n}' (known: {', '.join(B.CASES)})")
    B.BASELINES.mkdir(parents=True, exist_ok=True)
    for n in names:
        H.log(f"baseline {n}")
        rec = B.measure(n, H.RUNS / "baselines", resolve=True)
        rec = {k: v for k, v in rec.items() if not k.startswith("_")}
        rec.update(B.provenance())
        R.write_json_atomic(B.BASELINES / f"{n}.json", rec)
        e = rec["error"]
        H.log(f"wrote tests/baselines/{n}.json: max error {e['max_m']:.4e} m vs {rec['oracle']['element']}, "
              f"oracle hash {rec['oracle']['input_hash']}")


if __name__ == "__main__":
    main(sys.argv[1:] or list(B.CASES))
