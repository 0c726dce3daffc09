"""The ``snmm-swarm`` command: one parser, a subcommand per experiment, each a thin layer.

============================  ==================================================================
subcommand                    what it runs
============================  ==================================================================
``plan``                      :func:`snmm_swarm.plan.command`: one planner through a forest
``evaluate``                  :func:`snmm_swarm.evaluate.command` over :mod:`agents.evaluation`
``benchmark``                 :func:`snmm_swarm.benchmark.command` over :mod:`agents.benchmark`
``train``                     :func:`snmm_swarm.train.command`: PPO, stable-baselines3 or RLlib
``experiment-a``              :func:`snmm_swarm.experiments.experiment_a.command`: the paper's Experiment A
``table-i``                   :func:`snmm_swarm.experiments.table_i.command`: the paper's Table I end to end
``ablation``                  :func:`snmm_swarm.experiments.ablation.command`: the controller's terms
``paper-controller-sweep``    :func:`snmm_swarm.experiments.paper_controller_sweep.command`: h, g_Att, speed
``repulsion-sweep``           :func:`snmm_swarm.experiments.repulsion_sweep.command`: GMM-APF's weights
``vlsr``                      :func:`snmm_swarm.experiments.vlsr.command`: 10,000 agents across a forest
``demo``                      :func:`snmm_swarm.experiments.demo.command`: what ``make demo`` runs
============================  ==================================================================

Every error is one line on stderr naming the argument and the value, with exit status 2
and no traceback: numbers are parsed by typed ``type=`` functions
(:mod:`snmm_swarm.arguments`), output paths are checked while the arguments are parsed,
before any work starts, and a ``ValueError`` from the library is routed through the
subcommand's ``error``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from importlib import import_module
from pathlib import Path
from typing import Any, NoReturn

from agents.benchmark import SUITE, SUITES
from agents.evaluation import REFERENCES
from planners import PLANNERS
from snmm_swarm import arguments as types
from snmm_swarm.output import check_output_dir, check_output_file

__all__ = ["PROG", "SUBCOMMANDS", "CommandParser", "build_parser", "main"]

PROG = "snmm-swarm"

#: Subcommand -> the module whose ``command(**options)`` it runs.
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


def _quiet(p: argparse.ArgumentParser, what: str = "no progress lines or bars") -> None:
    p.add_argument("--quiet", action="store_true", help=what)


def _json(p: argparse.ArgumentParser, what: str) -> None:
    """``--json PATH`` (checked before any work, stored as ``json_path``)."""
    p.add_argument("--json", dest="json_path", metavar="PATH", type=types.output_file, help=what)


def _add_plan(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--forest",
        type=types.forest_name,
        default="forest-i",
        help="forest-i, forest-ii, random-SEED, or a forest .json",
    )
    p.add_argument("--planner", choices=list(PLANNERS), default="snmm-di")
    _json(p, "write the summary")
    p.add_argument(
        "--figure",
        type=types.figure_file,
        default=None,
        help="snapshot figure (default results/plan_FOREST_PLANNER.png)",
    )
    p.add_argument("--dpi", type=types.int_at_least(1), default=100, help="figure resolution")
    p.add_argument(
        "--resolution",
        type=types.float_in(0.0, low_open=True),
        default=None,
        help="grid cell size, m (default: the forest's)",
    )
    p.add_argument(
        "--max-steps", type=types.int_at_least(1), default=None, help="APF step budget (3000)"
    )
    _quiet(p, "print nothing, no progress bar")


def _add_evaluate(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--forest",
        type=types.forest_name,
        default="forest-i",
        help="forest-i, forest-ii, random-SEED, or a forest .json",
    )
    p.add_argument("--reference", choices=REFERENCES, default="snmm-di")
    p.add_argument(
        "--policy",
        type=types.policy_name,
        default="baseline",
        help="baseline, random, or a trained policy .zip",
    )
    p.add_argument("--episodes", type=types.int_at_least(1), default=1)
    p.add_argument("--seed", type=types.seed, default=0, help="seed of the first episode")
    p.add_argument("--n-agents", type=types.int_at_least(1), default=300)
    p.add_argument("--max-steps", type=types.int_at_least(1), default=None)
    _json(p, "write the rows")
    p.add_argument("--gif", type=types.gif_file, help="draw the first episode into this .gif")
    _quiet(p)


def _add_benchmark(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--policy",
        type=types.suite_policy,
        default="baseline",
        help="baseline, random, pretrained, a trained policy .zip or an RLlib checkpoint",
    )
    p.add_argument("--n-agents", type=types.int_at_least(1), default=300)
    p.add_argument(
        "--suite",
        choices=SUITES,
        default=SUITE.name,
        help="the held-out suite (default) or the validation suite of training layouts",
    )
    _json(p, "write the results")
    p.add_argument("--workers", type=types.int_at_least(1), default=2, help="worker processes")
    p.add_argument(
        "--ray", action="store_true", help="run the episodes as Ray tasks (the distributed extra)"
    )
    p.add_argument(
        "--address",
        type=types.ray_address,
        default=None,
        help="with --ray: the Ray cluster to join (default: RAY_ADDRESS, else a local Ray)",
    )
    _quiet(p, "no progress bar")


def _add_train(p: argparse.ArgumentParser) -> None:
    from snmm_swarm.train_arguments import add_arguments

    add_arguments(p)


def _add_experiment_a(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=types.seed, default=0, help="seed of the samples and fits")
    _json(p, "write the results")
    p.add_argument("--figure", type=types.figure_file, default="results/experiment_a.png")
    p.add_argument("--dpi", type=types.int_at_least(1), default=100, help="figure resolution")
    p.add_argument(
        "--max-components", type=types.int_at_least(1), default=5, help="fit N_C = 1..this"
    )
    p.add_argument(
        "--no-em",
        dest="algorithm_1",
        action="store_false",
        help="skip the paper's Algorithm 1",
    )
    _quiet(p, "print nothing")


def _add_table_i(p: argparse.ArgumentParser) -> None:
    _json(p, "write the rows")
    p.add_argument(
        "--figures",
        type=types.output_dir,
        default="results/experiment_b",
        help="directory of the snapshot figures",
    )
    p.add_argument("--quick", action="store_true", help="only Forest-I with SNMM-DI")
    p.add_argument("--seed", type=types.seed, default=0)
    p.add_argument("--n-agents", type=types.int_at_least(2), default=300, help="300 in the paper")
    p.add_argument(
        "--nominal-start",
        action="store_true",
        help="plan from the forest's start mixture, not the one fitted to the agents",
    )
    _quiet(p)


def _add_ablation(p: argparse.ArgumentParser) -> None:
    p.add_argument("--forest", type=types.forest_name, default="forest-i")
    p.add_argument("--reference", choices=REFERENCES, default="snmm-di")
    p.add_argument("--seed", type=types.seed, default=0)
    p.add_argument("--n-agents", type=types.int_at_least(1), default=300)
    p.add_argument("--max-steps", type=types.int_at_least(1), default=None)
    _json(p, "write the rows")
    p.add_argument("--figure", type=types.figure_file, default="results/ablation.png")
    _quiet(p)


def _add_paper_controller_sweep(p: argparse.ArgumentParser) -> None:
    from snmm_swarm.experiments.paper_controller_sweep import BANDWIDTHS, GAINS, MAX_STEPS, SPEEDS

    p.add_argument("--forest", type=types.forest_name, default="forest-i")
    p.add_argument("--reference", choices=list(PLANNERS), default="snmm-di")
    p.add_argument("--seed", type=types.seed, default=0)
    p.add_argument("--n-agents", type=types.int_at_least(1), default=300)
    p.add_argument("--max-steps", type=types.int_at_least(1), default=MAX_STEPS)
    positive = types.float_in(0.0, low_open=True)
    p.add_argument(
        "--bandwidths",
        type=positive,
        nargs="+",
        metavar="H",
        help=f"KDE bandwidths, m {BANDWIDTHS}",
    )
    p.add_argument(
        "--gains", type=types.float_in(0.0), nargs="+", metavar="G", help=f"g_Att {GAINS}"
    )
    p.add_argument(
        "--speeds",
        type=types.float_in(0.0, 1.0, low_open=True),
        nargs="+",
        metavar="V",
        help=f"re-timing speeds, m/s, at most the agents' 1 m/s {SPEEDS}",
    )
    p.add_argument("--workers", type=types.int_at_least(1), default=2, help="worker processes")
    _json(p, "write the grid and every result")
    p.add_argument("--figure", type=types.figure_file, default="results/paper_controller_sweep.png")
    _quiet(p, "no progress bar")


def _add_repulsion_sweep(p: argparse.ArgumentParser) -> None:
    from snmm_swarm.experiments.repulsion_sweep import GAMMA_CS, GAMMA_REP, GAMMA_SN

    p.add_argument("--forest", type=types.forest_name, default="forest-ii")
    weight = types.float_in(0.0)
    p.add_argument("--gamma-sn", type=weight, nargs="+", metavar="G", help=f"{GAMMA_SN}")
    p.add_argument("--gamma-cs", type=weight, nargs="+", metavar="G", help=f"{GAMMA_CS}")
    p.add_argument(
        "--gamma-rep",
        type=weight,
        nargs="+",
        metavar="G",
        help=f"the paper's 1; 0 a control {GAMMA_REP}",
    )
    p.add_argument("--eta", type=types.float_in(0.0, 1.0), default=0.05, help="the paper's 0.05")
    p.add_argument("--max-steps", type=types.int_at_least(1), default=3000, help="the paper's 3000")
    p.add_argument("--workers", type=types.int_at_least(1), default=2, help="worker processes")
    _json(p, "write the grid and every result")
    p.add_argument("--figure", type=types.figure_file, default="results/repulsion_sweep.png")
    _quiet(p, "no progress bar")


def _add_vlsr(p: argparse.ArgumentParser) -> None:
    p.add_argument("--n-agents", type=types.int_at_least(2), default=10_000)
    p.add_argument("--seed", type=types.seed, default=0, help="the episode's seed")
    p.add_argument("--forest-seed", type=types.seed, default=0, help="the layout's seed")
    p.add_argument(
        "--max-steps",
        type=types.int_at_least(1),
        default=None,
        help="step budget (default 600 sqrt(n / 300))",
    )
    p.add_argument("--frames", type=types.int_at_least(1), default=40, help="GIF frames at most")
    p.add_argument("--figure", type=types.figure_file, default="results/vlsr.png")
    p.add_argument("--gif", type=types.gif_file, default="results/vlsr.gif")
    p.add_argument("--json", dest="json_path", type=types.output_file, default="results/vlsr.json")
    _quiet(p)


def _add_demo(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--results", type=types.output_dir, default="results", help="where everything goes"
    )
    p.add_argument("--quick", action="store_true", help="only Forest-I SNMM-DI of Table I")
    _quiet(p)


def _check_plan(args: argparse.Namespace) -> None:
    if args.figure is None:
        from snmm_swarm.plan import default_figure

        args.figure = _checked(check_output_file, default_figure(args.forest, args.planner))


def _check_train(args: argparse.Namespace) -> None:
    from snmm_swarm.train_arguments import check_arguments

    check_arguments(args)


def _check_demo(args: argparse.Namespace) -> None:
    from snmm_swarm.experiments.demo import outputs

    for key, path in outputs(args.results).items():
        check = check_output_dir if key.endswith("figures") else check_output_file
        _checked(check, path, "--results")


def _checked(check: Callable[[Path], Path], path: Path, argument: str = "--figure") -> Path:
    try:
        return check(path)
    except ValueError as exc:
        raise ValueError(f"argument {argument}: {exc}") from None


_SETUP: dict[str, tuple[Callable[[argparse.ArgumentParser], None], Callable | None]] = {
    "plan": (_add_plan, _check_plan),
    "evaluate": (_add_evaluate, None),
    "benchmark": (_add_benchmark, None),
    "train": (_add_train, _check_train),
    "experiment-a": (_add_experiment_a, None),
    "table-i": (_add_table_i, None),
    "ablation": (_add_ablation, None),
    "paper-controller-sweep": (_add_paper_controller_sweep, None),
    "repulsion-sweep": (_add_repulsion_sweep, None),
    "vlsr": (_add_vlsr, None),
    "demo": (_add_demo, _check_demo),
}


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
        doc = (import_module(module_name).__doc__ or "").strip()
        summary = doc.splitlines()[0].rstrip(".") if doc else name
        p = sub.add_parser(name, help=summary, description=summary)
        add, _ = _SETUP[name]
        add(p)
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
            _, check = _SETUP[args.command]
            if check is not None:
                check(args)
            options = {k: v for k, v in vars(args).items() if k != "command"}
            import_module(SUBCOMMANDS[args.command]).command(**options)
        except (ValueError, OSError) as exc:
            sub.error(str(exc))
    except SystemExit as exc:  # argparse: --help or --version (0), an error (2)
        return _status(exc.code)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
