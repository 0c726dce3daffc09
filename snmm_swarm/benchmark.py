"""Run a controller on the held-out benchmark suite and print its summary.

Usage::

    snmm-swarm benchmark --policy baseline|random|orca|hl|pretrained|PATH [--trust-pickle]
        [--shield] [--n-agents N] [--suite forest-suite-v1|forest-validation-v1] [--json PATH]
        [--workers N] [--torch-threads N] [--quiet] [--ray [--address HOST:PORT]]

Every episode of :data:`agents.benchmark.SUITE` (``forest-suite-v1``: Forest-I, Forest-II
and 22 random forests from held-out layout seeds, episode seeds 10**9 and 10**9 + 1,
forest_v1 with an SNMM-DI reference and its default ``max_steps``) runs in ``--workers``
processes with a progress bar over episodes. The table gives, for each metric, its value
over the episodes (success rate: the fraction of episodes; the others: the median over
episodes), the interquartile range of the per-layout values and their minimum and maximum
(:func:`agents.suite_summary.summarise`). ``--policy`` is ``baseline`` (the paper's controller),
``random``, ``orca`` or ``hl`` (navground's behaviours, the ``orca`` extra:
:class:`agents.navground_policy.NavgroundPolicy`), ``pretrained`` (the policy shipped in the
package), the path of a policy file, a stable-baselines3 zip or an RLlib checkpoint directory
(``snmm-swarm train --engine rllib``); a foreign file that unpickles loads only with
``--trust-pickle``. The suite fixes its env (``forest-suite-v1`` is defined on forest_v1; a
policy file trained on a variant of it, such as ``forest_residual_v1``, runs in that
variant), so this command takes no ``--env``. With ``--json PATH`` the suite, the settings,
the summary and every row are written (atomically).

``--shield``: the policy wears the safety shield in every episode (:class:`agents.Shielded`,
``swarm_env.shield.ShieldConfig()``); the rows and the summary name it ``POLICY+shield``.
``--torch-threads N``: torch's threads in each worker running a torch policy; by default the
rule of :mod:`agents.torch_threads`, ``max(1, cores // workers)`` (1 a worker with the
default 2 workers on 2 cores), set at each worker's start (Ray tasks: 1, one CPU a task).

``--ray`` runs the episodes as Ray tasks instead of ``--workers`` processes, one CPU each,
on the cluster at ``--address`` (else ``RAY_ADDRESS``, else a local Ray): the rows are the
same, episode for episode (``agents.benchmark.run_suite``). Needs the distributed extra.

``--suite forest-validation-v1`` (:data:`agents.benchmark.VALIDATION_SUITE`) runs 12
training-range layouts instead: tune rewards and settings there, and judge once on the
held-out suite.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from agents.benchmark import (
    SUITE,
    SUITE_ENV,
    SUITES,
    BenchmarkSuite,
    check_policy,
    run_suite,
)
from agents.evaluation import SHIELD_SUFFIX
from agents.suite_summary import METRICS, summarise
from snmm_swarm.output import write_json
from swarm_env.shield import ShieldConfig

#: The robustness suite's name (agents.robustness.ROBUSTNESS_SUITE), run by its own runner.
ROBUSTNESS = "forest-robustness-v1"

__all__ = ["add_arguments", "command", "format_summary", "report", "run"]

_LABELS = {
    "success_rate": "success rate",
    "episode_steps": "episode steps",
    "path_length": "path length m",
    "tree_contacts": "tree contacts",
    "agent_contacts": "agent contacts",
    "final_w2": "final W2 m",
    "safety_rate": "safety rate",
}


def format_summary(summary: dict[str, Any]) -> str:
    """A fixed-width table of :func:`agents.suite_summary.summarise`'s output."""
    head = f"{'metric':<15} {'value':>10} {'layout IQR':>21} {'layout min..max':>21}"
    lines = [head, "-" * len(head)]
    for metric in METRICS:
        m = summary[metric]
        iqr = f"{m['layout_q25']:.2f}..{m['layout_q75']:.2f}"
        span = f"{m['layout_min']:.2f}..{m['layout_max']:.2f}"
        lines.append(f"{_LABELS[metric]:<15} {m['value']:>10.2f} {iqr:>21} {span:>21}")
    lines.append(f"({summary['episodes']} episodes on {summary['layouts']} layouts)")
    return "\n".join(lines)


def report(
    policy: str,
    n_agents: int,
    rows: list[dict[str, Any]],
    summary: dict[str, Any],
    suite: BenchmarkSuite = SUITE,
) -> dict[str, Any]:
    """The JSON document: the suite, its settings, the summary and the rows."""
    return {
        "suite": suite.name,
        "env": SUITE_ENV,
        "reference": rows[0]["reference"] if rows else None,
        "policy": policy,
        "n_agents": n_agents,
        "episode_seeds": list(suite.episode_seeds),
        "layouts": [
            {"name": x.name, "n_trees": x.n_trees, "radius": x.radius, "seed": x.seed}
            for x in suite.layouts
        ],
        "summary": summary,
        "rows": rows,
    }


def command(
    *,
    policy: str = "baseline",
    n_agents: int = 300,
    json_path: Path | None = None,
    workers: int = 2,
    quiet: bool = False,
    suite: str = SUITE.name,
    ray: bool = False,
    address: str | None = None,
    trust_pickle: bool = False,
    shield: bool = False,
    torch_threads: int | None = None,
) -> dict[str, Any]:
    """``snmm-swarm benchmark``: run the suite, print the summary, write the JSON.

    With ``ray`` the episodes run as Ray tasks (``address``: the cluster to join), with the
    same rows as in worker processes.
    """
    if address is not None and not ray:
        raise ValueError("argument --address: only with --ray")
    if suite == ROBUSTNESS:  # its own runner: disturbances x controllers
        from snmm_swarm.robustness import command as robustness

        if ray:
            raise ValueError(f"argument --ray: not with --suite {ROBUSTNESS}")
        return robustness(
            policy=policy,
            n_agents=n_agents,
            json_path=json_path,
            workers=workers,
            quiet=quiet,
            shield=shield,
            torch_threads=torch_threads,
        )
    t0 = time.perf_counter()
    chosen = SUITES[suite]
    config = ShieldConfig() if shield else None
    label = policy + SHIELD_SUFFIX if shield else policy
    if policy not in ("baseline", "random"):
        # a file that does not fit fails before the pool starts
        check_policy(policy, n_agents, trust_pickle=trust_pickle)
    rows = run_suite(
        policy,
        n_agents=n_agents,
        workers=workers,
        progress=not quiet,
        suite=chosen,
        ray=ray,
        address=address,
        trust_pickle=trust_pickle,
        shield=config,
        torch_threads=torch_threads,
    )
    summary = summarise(rows)
    print(f"{chosen.name} ({SUITE_ENV}, {n_agents} agents), policy {label}")
    print(format_summary(summary))
    if not quiet:
        where = "as Ray tasks" if ray else f"with {workers} worker(s)"
        print(f"({time.perf_counter() - t0:.1f} s {where})")
    document = report(label, n_agents, rows, summary, chosen)
    document["shield"] = None if config is None else asdict(config)
    document["torch_threads"] = torch_threads
    if json_path is not None:
        write_json(json_path, document, indent=1)
    return document


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``snmm-swarm benchmark`` options."""
    from snmm_swarm import arguments as types
    from snmm_swarm.options import (
        add_json,
        add_policy,
        add_quiet,
        add_shield,
        add_torch_threads,
    )

    add_policy(p)
    add_shield(p)
    p.add_argument("--n-agents", type=types.agent_count(1), default=300)
    p.add_argument(
        "--suite",
        choices=[*SUITES, ROBUSTNESS],
        default=SUITE.name,
        help="the held-out suite (default), the validation suite of training layouts, or the "
        "robustness suite (disturbances; paper's and learned controller, open and closed loop)",
    )
    add_json(p, "write the results")
    p.add_argument("--workers", type=types.int_at_least(1), default=2, help="worker processes")
    add_torch_threads(p, "--workers")
    p.add_argument(
        "--ray", action="store_true", help="run the episodes as Ray tasks (the distributed extra)"
    )
    p.add_argument(
        "--address",
        type=types.ray_address,
        default=None,
        help="with --ray: the Ray cluster to join (default: RAY_ADDRESS, else a local Ray)",
    )
    add_quiet(p, "no progress bar")


def run(args: argparse.Namespace) -> dict[str, Any]:
    """``snmm-swarm benchmark`` from its parsed arguments (the memory checked first)."""
    from snmm_swarm.limits import pool_processes
    from snmm_swarm.options import check_swarm_memory, options

    if args.ray:  # a task a CPU, wherever the cluster has them: this machine holds one
        processes = 1
    else:
        episodes = len(SUITES[args.suite].episodes()) if args.suite in SUITES else args.workers
        processes = pool_processes(args.workers, episodes)
    check_swarm_memory(args.n_agents, processes=processes, processes_option="--workers")
    return command(**options(args))
