"""The main job behind ``make demo``: the paper's two experiments at their default settings.

Writes under ``results/``:

- ``experiment_a.json``, ``experiment_a.png``: Experiment A (NLL against N_C);
- ``experiment_b.json``, ``experiment_b/<forest>_<planner>.png``: Table I end to end
  (both forests, the three planners, 300 agents with the paper's controller).

Usage: ``python examples/demo.py [--quick] [--quiet]``; ``--quick`` runs only the Forest-I
SNMM-DI part of Table I.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import experiment_a
import experiment_b

RESULTS = Path("results")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only Forest-I SNMM-DI of Table I")
    parser.add_argument("--quiet", action="store_true", help="no progress lines or bars")
    args = parser.parse_args(argv)
    quiet = ["--quiet"] if args.quiet else []
    RESULTS.mkdir(exist_ok=True)
    print("== Experiment A: NLL against the number of components ==", flush=True)
    outputs = ["--json", str(RESULTS / "experiment_a.json")]
    outputs += ["--figure", str(RESULTS / "experiment_a.png")]
    status = experiment_a.main(outputs)  # its --quiet would hide the table too
    if status != 0:
        return status
    print("\n== Experiment B: Table I, 300 agents through Forest-I and Forest-II ==", flush=True)
    outputs = ["--json", str(RESULTS / "experiment_b.json")]
    outputs += ["--figures", str(RESULTS / "experiment_b")]
    status = experiment_b.main([*outputs, *quiet, *(["--quick"] if args.quick else [])])
    if status == 0:
        print(f"\nresults and figures written under {RESULTS.resolve()}/")
    return status


if __name__ == "__main__":
    raise SystemExit(main())
