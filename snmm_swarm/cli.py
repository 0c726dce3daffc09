"""The ``snmm-swarm`` command: one parser, a subcommand per module, each a thin layer.

============================  ==================================================================
subcommand                    module (its ``add_arguments``, ``run`` and ``command``)
============================  ==================================================================
``plan``                      :mod:`snmm_swarm.plan`: one planner through a forest
``evaluate``                  :mod:`snmm_swarm.evaluate` over :mod:`agents.evaluation`
``benchmark``                 :mod:`snmm_swarm.benchmark` over :mod:`agents.benchmark`
``train``                     :mod:`snmm_swarm.train`: PPO, stable-baselines3 or RLlib
``experiment-a``              :mod:`snmm_swarm.experiments.experiment_a`: Experiment A
``table-i``                   :mod:`snmm_swarm.experiments.table_i`: Table I end to end
``ablation``                  :mod:`snmm_swarm.experiments.ablation`: the controller's terms
``paper-controller-sweep``    :mod:`snmm_swarm.experiments.paper_controller_sweep`: h, g_Att
``repulsion-sweep``           :mod:`snmm_swarm.experiments.repulsion_sweep`: GMM-APF's weights
``vlsr``                      :mod:`snmm_swarm.experiments.vlsr`: 10,000 agents, one forest
``demo``                      :mod:`snmm_swarm.experiments.demo`: what ``make demo`` runs
============================  ==================================================================

Each subcommand's module owns its arguments: ``add_arguments(parser)`` fills the
subcommand's parser and ``run(args)`` checks what spans options and calls the module's
``command(**options)``. This module only builds the parsers from :data:`SUBCOMMANDS` and
dispatches. Every error is one line on stderr naming the argument and the value, with exit
status 2 and no traceback: numbers are parsed by typed ``type=`` functions
(:mod:`snmm_swarm.arguments`), output paths are checked while the arguments are parsed,
before any work starts, and a ``ValueError`` (or ``OSError``) from the library is routed
through the subcommand's ``error``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from importlib import import_module
from typing import Any, NoReturn

__all__ = ["PROG", "SUBCOMMANDS", "CommandParser", "build_parser", "main"]

PROG = "snmm-swarm"

#: Subcommand -> the module whose ``add_arguments(parser)`` and ``run(args)`` it uses.
SUBCOMMANDS = {
    "plan": "snmm_swarm.plan",
    "evaluate": "snmm_swarm.evaluate",
    "benchmark": "snmm_swarm.benchmark",
    "train": "snmm_swarm.train",
    "experiment-a": "snmm_swarm.experiments.experiment_a",
    "table-i": "snmm_swarm.experiments.table_i",
    "ablation": "snmm_swarm.experiments.ablation",
    "paper-controller-sweep": "snmm_swarm.experiments.paper_controller_sweep",
    "repulsion-sweep": "snmm_swarm.experiments.repulsion_sweep",
    "vlsr": "snmm_swarm.experiments.vlsr",
    "demo": "snmm_swarm.experiments.demo",
    "convert-policy": "snmm_swarm.convert_policy",
}


class CommandParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line: ``prog: error: message``, exit 2.

    argparse's own ``error`` prints the usage first; here ``--help`` shows it instead.
    ``subcommands`` maps each subcommand's name to its parser (filled by
    :func:`build_parser`).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.subcommands: dict[str, argparse.ArgumentParser] = {}

    def error(self, message: str) -> NoReturn:
        """Print ``prog: error: message`` on one line to stderr and exit with status 2."""
        text = " ".join(str(message).split())
        self.exit(2, f"{self.prog}: error: {text}\n")


def build_parser() -> CommandParser:
    """The ``snmm-swarm`` parser with every subcommand of :data:`SUBCOMMANDS`."""
    parser = CommandParser(
        prog=PROG,
        description=(
            "Skew-normal mixture models, obstacle-aware swarm path planners and the forest_v0 "
            "environment: the paper's experiments from the command line."
        ),
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="SUBCOMMAND", required=True)
    for name, module_name in SUBCOMMANDS.items():
        module = import_module(module_name)
        doc = (module.__doc__ or "").strip()
        summary = doc.splitlines()[0].rstrip(".") if doc else name
        p = sub.add_parser(name, help=summary, description=summary)
        module.add_arguments(p)
        parser.subcommands[name] = p
    return parser


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("snmm-swarm")
    except PackageNotFoundError:
        return "(not installed)"


def _status(code: Any) -> int:
    if code is None:
        return 0
    return code if isinstance(code, int) else 1


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``snmm-swarm`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status.

    0 on success (and for ``--help``), 2 for any error, reported on one line of stderr.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(None if argv is None else list(argv))
        sub = parser.subcommands[args.command]
        try:
            import_module(SUBCOMMANDS[args.command]).run(args)
        except (ValueError, OSError) as exc:
            sub.error(str(exc))
    except SystemExit as exc:  # argparse: --help or --version (0), an error (2)
        return _status(exc.code)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
