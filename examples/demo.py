"""The main job behind ``make demo``: the paper's experiments at their default settings.

Writes under ``results/``:

- ``experiment_a.json``, ``experiment_a.png``: Experiment A (NLL against N_C).

Usage: ``python examples/demo.py [--quiet]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import experiment_a

RESULTS = Path("results")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")
    args = parser.parse_args(argv)
    quiet = ["--quiet"] if args.quiet else []
    RESULTS.mkdir(exist_ok=True)
    outputs = ["--json", str(RESULTS / "experiment_a.json")]
    outputs += ["--figure", str(RESULTS / "experiment_a.png")]
    status = experiment_a.main([*outputs, *quiet])
    if status == 0 and not args.quiet:
        print(f"\nresults and figures written under {RESULTS.resolve()}/")
    return status


if __name__ == "__main__":
    raise SystemExit(main())
