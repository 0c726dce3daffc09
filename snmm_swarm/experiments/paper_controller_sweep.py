"""Sweep of the paper's controller alone: KDE bandwidth, attraction gain, re-timing speed.

Usage::

    snmm-swarm paper-controller-sweep [--forest forest-i] [--reference snmm-di] [--seed 0]
        [--n-agents 300] [--max-steps 500] [--bandwidths H ...] [--gains G ...]
        [--speeds V ...] [--workers 2] [--json PATH] [--figure PATH] [--quiet]

The paper's microscopic controller descends U_MC = g_Att U_Att + g_CA U_CA and gives neither
the attraction gain g_Att nor the KDE bandwidth h; our defaults
(:class:`agents.PotentialFieldConfig`) are tuned for the controller with our two added terms
(mean flow and feed-forward). This sweep runs the paper-only controller (those two terms off,
the ablation's "paper's terms only") for every (h, g_Att, v) of a grid, where v is the speed
the plan is re-timed for (the env's ``retime_speed``; a plan slower than the agents' top
speed lets stragglers catch up), one seeded episode of ``--max-steps`` control periods each.
Each result records the fraction of agents in the goal region at the end (the env's success
test asks for 95%), success, episode steps, path length, tree contacts, the deepest
penetration into a tree and the final W2 distance to the goal.

The best setting (:func:`best`) is a success in the fewest steps if any setting succeeds,
else the setting with the most agents in the goal; ties go to the earlier setting in the
grid. :data:`SWEPT_SETTINGS` is the best setting of the default grid, for the ablation's
"paper's terms only, best swept settings" row. The figure is one heatmap per re-timing
speed (bandwidth by gain, coloured by the fraction in the goal).

The default grid tunes on Forest-I, the paper's experiment, for the paper reproduction
only: the benchmark suite (which includes Forest-I and Forest-II) runs the paper's
controller with its default settings, not these.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from agents import PotentialFieldConfig, PotentialFieldPolicy
from agents.evaluation import DEFAULT_ENV, make_env, resolve_forest, run_episode
from planners import PLANNERS
from snmm_swarm.experiments.sweeps import grid, run_grid
from snmm_swarm.output import save_figure, write_json

__all__ = [
    "BANDWIDTHS",
    "DEFAULT_FIGURE",
    "GAINS",
    "MAX_STEPS",
    "SPEEDS",
    "SWEPT_SETTINGS",
    "add_arguments",
    "best",
    "command",
    "episode",
    "format_table",
    "paper_config",
    "plot",
    "run",
    "run_sweep",
]

#: The default grid: KDE bandwidths h (m), attraction gains g_Att, re-timing speeds v (m/s).
BANDWIDTHS = (0.5, 1.0, 2.0, 3.0, 4.0)
GAINS = (50.0, 200.0, 400.0, 800.0, 1600.0)
SPEEDS = (1.0, 0.8, 0.6)
#: Control periods per episode of the sweep.
MAX_STEPS = 500
DEFAULT_FIGURE = Path("results") / "paper_controller_sweep.png"

#: The best setting of the default grid on Forest-I with SNMM-DI, seed 0, 300 agents
#: (``snmm-swarm paper-controller-sweep``; its result is in README.md).
SWEPT_SETTINGS = {"bandwidth": 3.0, "attraction_gain": 800.0, "retime_speed": 1.0}


def paper_config(bandwidth: float, attraction_gain: float) -> PotentialFieldConfig:
    """The paper-only controller (no mean flow, no feed-forward) with h and g_Att set.

    Every other field keeps :class:`agents.PotentialFieldConfig`'s default.
    """
    return dataclasses.replace(
        PotentialFieldConfig(),
        flow_gain=0.0,
        feedforward_gain=0.0,
        bandwidth=bandwidth,
        attraction_gain=attraction_gain,
    )


def episode(
    setting: dict[str, float],
    *,
    forest: str = "forest-i",
    reference: str = "snmm-di",
    seed: int = 0,
    n_agents: int = 300,
    max_steps: int = MAX_STEPS,
    env_id: str = DEFAULT_ENV,
) -> dict[str, Any]:
    """One seeded episode of the paper-only controller with one setting, in ``env_id``.

    Parameters
    ----------
    setting : dict
        ``bandwidth`` (m), ``attraction_gain`` and ``retime_speed`` (m/s).
    forest, reference : str
        A forest name (:func:`agents.evaluation.resolve_forest`) and a planner name.
    seed, n_agents, max_steps : int

    Returns
    -------
    dict
        ``in_goal`` (fraction of agents in the goal region at the end), ``success``,
        ``episode_steps``, ``length_mean``, ``length_std``, ``tree_contacts``,
        ``max_tree_penetration`` (m), ``final_distance`` (W2 to the goal, m).
    """
    env = make_env(
        forest,
        reference,
        n_agents,
        max_steps,
        env_id=env_id,
        retime_speed=setting["retime_speed"],
    )
    try:
        env.reset(seed=seed)
        policy = PotentialFieldPolicy(
            env, paper_config(setting["bandwidth"], setting["attraction_gain"])
        )
        row, _ = run_episode(env, "baseline", seed, policy=policy, verbose=False)
        in_goal = float(env.in_goal().mean())
    finally:
        env.close()
    keys = (
        "success",
        "episode_steps",
        "length_mean",
        "length_std",
        "tree_contacts",
        "max_tree_penetration",
        "final_distance",
    )
    return {"in_goal": in_goal, **{k: row[k] for k in keys}}


class _Episode:
    """``episode`` with fixed keyword arguments, picklable for the worker processes."""

    def __init__(self, **kwargs: Any) -> None:
        self.kwargs = kwargs

    def __call__(self, setting: dict[str, float]) -> dict[str, Any]:
        return episode(setting, **self.kwargs)


def _score(result: dict[str, Any]) -> tuple[bool, float]:
    if result["success"]:
        return (True, -float(result["episode_steps"]))
    return (False, float(result["in_goal"]))


def best(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The best result: a success in the fewest steps, else the most agents in the goal.

    Ties go to the first in ``results`` (the grid's order).

    Raises
    ------
    ValueError
        If ``results`` is empty.
    """
    if not results:
        raise ValueError("no sweep results to choose from")
    return max(results, key=_score)


def run_sweep(
    *,
    forest: str = "forest-i",
    reference: str = "snmm-di",
    seed: int = 0,
    n_agents: int = 300,
    max_steps: int = MAX_STEPS,
    bandwidths: tuple[float, ...] = BANDWIDTHS,
    gains: tuple[float, ...] = GAINS,
    speeds: tuple[float, ...] = SPEEDS,
    workers: int = 2,
    progress: bool = True,
    env_id: str = DEFAULT_ENV,
) -> list[dict[str, Any]]:
    """Every setting of the grid, one episode each (see :func:`episode`), in grid order.

    The grid is ``bandwidths x gains x speeds``, the speed varying fastest.

    Raises
    ------
    ValueError
        For an unknown forest or planner, an empty or repeated axis, or a value the
        controller or the env refuses (a speed above the agents' top speed, say).
    """
    if reference not in PLANNERS:
        raise ValueError(f"reference must be one of {list(PLANNERS)}; got {reference!r}")
    resolve_forest(forest)  # an unknown forest fails before any worker starts
    settings = grid(bandwidth=bandwidths, attraction_gain=gains, retime_speed=speeds)
    for s in settings:  # a bad value fails here, not in a worker
        paper_config(s["bandwidth"], s["attraction_gain"])
    job = _Episode(
        forest=forest,
        reference=reference,
        seed=seed,
        n_agents=n_agents,
        max_steps=max_steps,
        env_id=env_id,
    )
    return run_grid(job, settings, workers=workers, progress=progress, desc="paper controller")


def format_table(results: list[dict[str, Any]]) -> str:
    """The results as plain text, one line per setting."""
    head = (
        f"{'h m':>5} {'g_Att':>7} {'v m/s':>6} {'in goal':>8} {'success':>7} {'steps':>6} "
        f"{'length m':>14} {'final W2 m':>10}"
    )
    lines = [head, "-" * len(head)]
    for r in results:
        lines.append(
            f"{r['bandwidth']:>5.2f} {r['attraction_gain']:>7.0f} {r['retime_speed']:>6.2f} "
            f"{100 * r['in_goal']:>7.0f}% {'yes' if r['success'] else 'no':>7} "
            f"{r['episode_steps']:>6} {r['length_mean']:>7.2f} ± {r['length_std']:<4.2f} "
            f"{r['final_distance']:>10.2f}"
        )
    return "\n".join(lines)


def plot(results: list[dict[str, Any]], path: Path, title: str = "") -> None:
    """One heatmap per re-timing speed: bandwidth (rows) by gain (columns), % in the goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    hs = sorted({r["bandwidth"] for r in results})
    gs = sorted({r["attraction_gain"] for r in results})
    vs = sorted({r["retime_speed"] for r in results}, reverse=True)
    top = best(results)
    width = len(vs) * max(2.8, 0.75 * len(gs) + 1.2) + 1.2
    fig, axes = plt.subplots(
        1,
        len(vs),
        figsize=(width, 0.6 * len(hs) + 1.8),
        squeeze=False,
        layout="constrained",
    )
    for ax, v in zip(axes[0], vs, strict=True):
        cells = np.full((len(hs), len(gs)), np.nan)
        for r in results:
            if r["retime_speed"] == v:
                cells[hs.index(r["bandwidth"]), gs.index(r["attraction_gain"])] = r["in_goal"]
        image = ax.imshow(100 * cells, vmin=0, vmax=100, cmap="viridis", origin="lower")
        for (i, j), value in np.ndenumerate(cells):
            r = next(
                x
                for x in results
                if (x["bandwidth"], x["attraction_gain"], x["retime_speed"]) == (hs[i], gs[j], v)
            )
            label = f"{100 * value:.0f}" + ("\n✓" if r["success"] else "")
            weight = "bold" if r is top else "normal"
            color = "black" if value > 0.6 else "white"
            ax.text(j, i, label, ha="center", va="center", fontsize=7, color=color, weight=weight)
        ax.set_xticks(range(len(gs)), [f"{g:g}" for g in gs], fontsize=7)
        ax.set_yticks(range(len(hs)), [f"{h:g}" for h in hs], fontsize=7)
        ax.set_xlabel("attraction gain g_Att", fontsize=8)
        ax.set_ylabel("bandwidth h (m)", fontsize=8)
        ax.set_title(f"re-timed for {v:g} m/s", fontsize=9)
    fig.colorbar(image, ax=axes[0].tolist(), label="% of agents in the goal", shrink=0.8)
    if title:
        fig.suptitle(title, fontsize=9)
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def command(
    *,
    forest: str = "forest-i",
    reference: str = "snmm-di",
    seed: int = 0,
    n_agents: int = 300,
    max_steps: int = MAX_STEPS,
    bandwidths: list[float] | None = None,
    gains: list[float] | None = None,
    speeds: list[float] | None = None,
    workers: int = 2,
    json_path: Path | None = None,
    figure: Path = DEFAULT_FIGURE,
    env: str = DEFAULT_ENV,
    quiet: bool = False,
) -> dict[str, Any]:
    """``snmm-swarm paper-controller-sweep``: the grid run, printed, drawn and written.

    Returns
    -------
    dict
        The JSON document: the settings, ``grid``, ``results`` (in grid order) and ``best``.

    Raises
    ------
    ValueError
        As :func:`run_sweep`.
    """
    axes = {
        "bandwidth": tuple(BANDWIDTHS if bandwidths is None else bandwidths),
        "attraction_gain": tuple(GAINS if gains is None else gains),
        "retime_speed": tuple(SPEEDS if speeds is None else speeds),
    }
    results = run_sweep(
        forest=forest,
        reference=reference,
        seed=seed,
        n_agents=n_agents,
        max_steps=max_steps,
        bandwidths=axes["bandwidth"],
        gains=axes["attraction_gain"],
        speeds=axes["retime_speed"],
        workers=workers,
        progress=not quiet,
        env_id=env,
    )
    top = best(results)
    print(format_table(results))
    print(
        f"best: h = {top['bandwidth']:g} m, g_Att = {top['attraction_gain']:g}, re-timed for "
        f"{top['retime_speed']:g} m/s: {100 * top['in_goal']:.0f}% in the goal, "
        f"{'success' if top['success'] else 'no success'} after {top['episode_steps']} steps"
    )
    title = f"paper's terms only, {forest} / {reference}, seed {seed}, {max_steps} steps"
    plot(results, figure, title)
    print(f"figure: {figure}")
    document = {
        "forest": forest,
        "reference": reference,
        "seed": seed,
        "n_agents": n_agents,
        "max_steps": max_steps,
        "controller_fixed": {
            k: v
            for k, v in dataclasses.asdict(paper_config(1.0, 1.0)).items()
            if k not in ("bandwidth", "attraction_gain")
        },
        "grid": {k: list(v) for k, v in axes.items()},
        "results": results,
        "best": top,
    }
    if json_path is not None:
        write_json(json_path, document, indent=1)
    return document


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``snmm-swarm paper-controller-sweep`` options."""
    from snmm_swarm import arguments as types
    from snmm_swarm.options import add_env, add_json, add_quiet

    p.add_argument("--forest", type=types.forest_name, default="forest-i")
    p.add_argument("--reference", choices=list(PLANNERS), default="snmm-di")
    p.add_argument("--seed", type=types.seed, default=0)
    p.add_argument("--n-agents", type=types.agent_count(1), default=300)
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
    add_json(p, "write the grid and every result")
    p.add_argument("--figure", type=types.figure_file, default="results/paper_controller_sweep.png")
    add_env(p, DEFAULT_ENV, "the env the agents run in (the paper's: forest_v0)")
    add_quiet(p, "no progress bar")


def run(args: argparse.Namespace) -> dict[str, Any]:
    """``snmm-swarm paper-controller-sweep`` from its parsed arguments (memory checked first)."""
    from snmm_swarm.limits import pool_processes
    from snmm_swarm.options import check_swarm_memory, options

    axes = (args.bandwidths or BANDWIDTHS, args.gains or GAINS, args.speeds or SPEEDS)
    runs = len(axes[0]) * len(axes[1]) * len(axes[2])
    check_swarm_memory(
        args.n_agents, processes=pool_processes(args.workers, runs), processes_option="--workers"
    )
    return command(**options(args))
