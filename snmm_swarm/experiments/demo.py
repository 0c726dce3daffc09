"""The job behind make demo: the paper's two experiments at their default settings.

``snmm-swarm demo [--results DIR] [--quick] [--quiet]`` writes under ``DIR`` (default
``results``):

- ``experiment_a.json``, ``experiment_a.png``: Experiment A (NLL against N_C);
- ``experiment_b.json``, ``experiment_b/<forest>_<planner>.png``: Table I end to end
  (both forests, the three planners, 300 agents with the paper's controller).

``--quick`` runs only the Forest-I SNMM-DI part of Table I; ``--quiet`` hides the progress
lines and bars (the tables are printed either way).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from snmm_swarm.experiments import experiment_a, table_i

__all__ = ["DEFAULT_RESULTS", "add_arguments", "command", "outputs", "run"]

DEFAULT_RESULTS = Path("results")


def outputs(results: Path) -> dict[str, Path]:
    """The files and directory the demo writes under ``results``."""
    return {
        "experiment_a_json": results / "experiment_a.json",
        "experiment_a_figure": results / "experiment_a.png",
        "table_i_json": results / "experiment_b.json",
        "table_i_figures": results / "experiment_b",
    }


def command(*, results: Path = DEFAULT_RESULTS, quick: bool = False, quiet: bool = False) -> None:
    """``snmm-swarm demo``: Experiment A, then Table I, all results under ``results``."""
    paths = outputs(results)
    print("== Experiment A: NLL against the number of components ==", flush=True)
    # Experiment A's quiet mode would hide its table too, so it always reports.
    experiment_a.command(json_path=paths["experiment_a_json"], figure=paths["experiment_a_figure"])
    print("\n== Experiment B: Table I, 300 agents through Forest-I and Forest-II ==", flush=True)
    table_i.command(
        json_path=paths["table_i_json"],
        figures=paths["table_i_figures"],
        quick=quick,
        quiet=quiet,
    )
    print(f"\nresults and figures written under {results.resolve()}/")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``snmm-swarm demo`` options."""
    from snmm_swarm import arguments as types
    from snmm_swarm.options import add_quiet

    p.add_argument(
        "--results", type=types.output_dir, default="results", help="where everything goes"
    )
    p.add_argument("--quick", action="store_true", help="only Forest-I SNMM-DI of Table I")
    add_quiet(p)


def run(args: argparse.Namespace) -> None:
    """``snmm-swarm demo`` from its parsed arguments (every output under --results checked)."""
    from snmm_swarm.options import checked_path, options
    from snmm_swarm.output import check_output_dir, check_output_file

    for key, path in outputs(args.results).items():
        check = check_output_dir if key.endswith("figures") else check_output_file
        checked_path(check, path, "--results")
    command(**options(args))
