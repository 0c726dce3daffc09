"""Experiment B, Table I end to end: 300 agents cross Forest-I and Forest-II.

Usage::

    snmm-swarm table-i [--json PATH] [--figures DIR] [--quick] [--seed S] [--n-agents N]
        [--nominal-start] [--quiet]

For both forests (``swarm_env.FORESTS``) and the three planners (``planners.PLANNERS``:
SNMM-DI, SNMM-APF, GMM-APF) the environment places the agents, fits the start mixture to
their positions and plans from it at reset (the paper's learned start, ``start="learned"``
of :mod:`swarm_env.learned_start`; ``--nominal-start`` plans from the forest's own start
mixture instead). The planner's iterates give Table I's Step and Time, and the paper's
microscopic controller (:class:`agents.PotentialFieldPolicy`) drives 300 agents along the
re-timed plan until the env's success test holds (95% of the agents within 3 standard
deviations of the goal) or ``max_steps`` runs out. Path Length is mean ± std over agents of
the distance each travelled.

What the columns mean, read from the paper: Time is the time to obtain the planned
densities, so SNMM-DI's includes the normalisers c_i of every iterate
(``normalizers=True`` of :func:`planners.plan_displacement_interpolation`) and the APF
planners' excludes their per-iterate diagnostics. Success is the paper's: its one failure is
a planner stuck in a local minimum, so a run succeeds only if the plan converged (reached
the goal within its step budget) *and* the swarm reached the goal (the env's test); both
are columns of their own.

The table is printed beside the paper's, and for every run a snapshot figure (agents and
planned density at four times, as the paper's Figs. 4-8) is written to
``DIR/<forest>_<planner>.png`` (default ``results/experiment_b``). ``--quick`` runs only
Forest-I with SNMM-DI (what ``snmm-swarm demo --quick`` runs; ``make demo`` runs all six).

Our Time is wall-clock seconds of our Python planners, the paper's minutes of MATLAB:
compare ratios between planners, not absolute values.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation import DEFAULT_ENV, make_env, run_episode
from planners import PLANNERS
from snmm_swarm.output import save_figure, write_json
from swarm_env import FORESTS

__all__ = [
    "DEFAULT_FIGURES",
    "N_AGENTS",
    "PAPER",
    "PLANNER_KWARGS",
    "add_arguments",
    "cells",
    "command",
    "format_table",
    "run",
    "run_cell",
    "snapshot_figure",
]

N_AGENTS = 300
DEFAULT_FIGURES = Path("results") / "experiment_b"

#: Planner arguments for Table I: SNMM-DI computes its densities' normalisers while timed.
PLANNER_KWARGS = {"snmm-di": {"normalizers": True}}

#: Table I of the paper: (Step, Time in min, Length mean, Length std, Success).
PAPER = {
    ("forest-i", "snmm-di"): (859, 1.55, 19.75, 0.92, True),
    ("forest-i", "snmm-apf"): (1211, 54.69, 27.17, 1.74, True),
    ("forest-i", "gmm-apf"): (2667, 64.25, 33.46, 2.58, True),
    ("forest-ii", "snmm-di"): (859, 1.55, 22.68, 1.25, True),
    ("forest-ii", "snmm-apf"): (1611, 57.18, 30.15, 1.56, True),
    ("forest-ii", "gmm-apf"): (3000, 22.35, 18.07, 3.34, False),
}


def snapshot_figure(
    forest: Any, snapshots: list, title: str, path: Path, control_period: float
) -> None:
    """Agents and the planned density at four times, side by side, written to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle as CirclePatch

    grid = forest.occupancy.quadrature(0.2)
    (x0, y0), (x1, y1) = forest.bounds
    picks = snapshots if len(snapshots) <= 4 else [snapshots[i] for i in (0, 1, 2, -1)]
    fig, axes = plt.subplots(1, len(picks), figsize=(3.3 * len(picks), 2.6), squeeze=False)
    for ax, (t, positions, planned) in zip(axes[0], picks, strict=True):
        if planned is not None:
            density = planned.density_on_grid(grid)
            ax.imshow(
                density,
                origin="lower",
                extent=(x0, x1, y0, y1),
                cmap="Blues",
                vmin=0.0,
                vmax=float(density.max()) or 1.0,
            )
        for tree in forest.trees:
            ax.add_patch(CirclePatch(tree.center, tree.radius, color="0.25", lw=0))
        ax.scatter(positions[:, 0], positions[:, 1], s=1.5, c="crimson", lw=0)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"t = {t * control_period:.1f} s", fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=80)
    plt.close(fig)


def run_cell(
    forest: str,
    planner: str,
    seed: int,
    figures: Path | None,
    verbose: bool,
    n_agents: int = N_AGENTS,
    start: str = "learned",
    env_id: str = DEFAULT_ENV,
) -> dict[str, Any]:
    """One Table I cell: plan, drive the agents, measure, draw the snapshots.

    The row is :func:`agents.evaluation.run_episode`'s with ``swarm_success`` (the env's
    test), ``plan_converged`` (the planner reached the goal) and ``success`` = both, plus
    ``start``, ``reset_seconds``, ``episode_seconds``, ``reference_steps`` and ``paper``.
    ``env_id`` is the registered env the agents run in (the paper's: forest_v0).
    """
    env = make_env(
        forest,
        planner,
        n_agents,
        env_id=env_id,
        planner_kwargs=PLANNER_KWARGS.get(planner),
        start=start,
    )
    t0 = time.perf_counter()
    env.reset(seed=seed)  # plans (cached for the episode's own reset)
    reset_seconds = time.perf_counter() - t0
    T = env.trajectory.n_steps
    steps = (0, max(1, T // 3), max(2, (2 * T) // 3))
    t1 = time.perf_counter()
    row, snapshots = run_episode(
        env,
        "baseline",
        seed,
        snapshot_steps=steps,
        verbose=verbose,
        forest_label=forest,
        reference_label=planner,
    )
    row["episode_seconds"] = time.perf_counter() - t1
    row["start"] = start
    row["swarm_success"] = row["success"]
    row["plan_converged"] = bool(env.planned_trajectory.converged)
    row["success"] = row["swarm_success"] and row["plan_converged"]
    row["reset_seconds"] = reset_seconds
    row["reference_steps"] = int(T)
    paper = PAPER[(forest, planner)]
    row["paper"] = dict(
        zip(("steps", "minutes", "length_mean", "length_std", "success"), paper, strict=True)
    )
    if figures is not None:
        status = "success" if row["success"] else "no success"
        snapshot_figure(
            env.forest,
            snapshots,
            f"{forest}, {planner}: {status} after {row['episode_steps']} steps",
            figures / f"{forest}_{planner}.png",
            env.config.control_period,
        )
    env.close()
    return row


def format_table(rows: list[dict[str, Any]]) -> str:
    """Our Table I beside the paper's."""
    head = (
        f"{'Forest':<10} {'Approach':<9} | {'Step':>5} {'Time s':>7} {'Length m':>13} "
        f"{'plan':>4} {'swarm':>5} {'Success':>7} {'ep.steps':>8} {'pen.mm':>6} | "
        f"{'Step':>5} {'Time min':>8} {'Length m':>13} {'Success':>7}"
    )
    lines = [f"{'':<20} | {'ours':^63} | {'paper (MATLAB)':^36}", head, "-" * len(head)]
    for r in rows:
        p = r["paper"]
        lines.append(
            f"{r['forest']:<10} {r['reference']:<9} | {r['steps']:>5} "
            f"{r['planning_seconds']:>7.2f} {r['length_mean']:>6.2f} ± {r['length_std']:<4.2f} "
            f"{_yes(r['plan_converged']):>4} {_yes(r['swarm_success']):>5} "
            f"{_yes(r['success']):>7} {r['episode_steps']:>8} "
            f"{1e3 * r['max_tree_penetration']:>6.1f} | {p['steps']:>5} {p['minutes']:>8.2f} "
            f"{p['length_mean']:>6.2f} ± {p['length_std']:<4.2f} "
            f"{_yes(p['success']):>7}"
        )
    lines.append("plan: the planner reached the goal; swarm: the env's test; Success: both")
    return "\n".join(lines)


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"


def cells(quick: bool = False) -> list[tuple[str, str]]:
    """The (forest, planner) cells of Table I: every registered pair, or Forest-I SNMM-DI."""
    if quick:
        return [("forest-i", "snmm-di")]
    return [(f, p) for f in FORESTS for p in PLANNERS]


def command(
    *,
    json_path: Path | None = None,
    figures: Path | None = DEFAULT_FIGURES,
    quick: bool = False,
    seed: int = 0,
    n_agents: int = N_AGENTS,
    nominal_start: bool = False,
    env: str = DEFAULT_ENV,
    quiet: bool = False,
) -> list[dict[str, Any]]:
    """``snmm-swarm table-i``: every cell, the table printed, figures and JSON written.

    ``nominal_start`` plans from the forest's start mixture instead of the learned one;
    ``env`` is the registered env the agents run in.

    Raises
    ------
    ValueError
        If a run cannot start (e.g. more agents than the start region holds).
    """
    t0 = time.perf_counter()
    start = "nominal" if nominal_start else "learned"
    rows = []
    for forest, planner in cells(quick):
        if not quiet:
            print(f"{forest} / {planner} ...", flush=True)
        rows.append(run_cell(forest, planner, seed, figures, not quiet, n_agents, start, env))
    wall = time.perf_counter() - t0
    print(format_table(rows))
    print(f"{start} start; wall time {wall:.1f} s for {len(rows)} run(s); figures in {figures}/")
    if json_path is not None:
        out = {
            "rows": rows,
            "wall_seconds": wall,
            "n_agents": n_agents,
            "seed": seed,
            "start": start,
        }
        write_json(json_path, out, indent=1, default=_jsonable)
    return rows


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``snmm-swarm table-i`` options."""
    from snmm_swarm import arguments as types
    from snmm_swarm.options import add_env, add_json, add_quiet

    add_json(p, "write the rows")
    p.add_argument(
        "--figures",
        type=types.output_dir,
        default="results/experiment_b",
        help="directory of the snapshot figures",
    )
    p.add_argument("--quick", action="store_true", help="only Forest-I with SNMM-DI")
    p.add_argument("--seed", type=types.seed, default=0)
    p.add_argument("--n-agents", type=types.agent_count(2), default=300, help="300 in the paper")
    p.add_argument(
        "--nominal-start",
        action="store_true",
        help="plan from the forest's start mixture, not the one fitted to the agents",
    )
    add_env(p, DEFAULT_ENV, "the env the agents run in (the paper's: forest_v0)")
    add_quiet(p)


def run(args: argparse.Namespace) -> list[dict[str, Any]]:
    """``snmm-swarm table-i`` from its parsed arguments (the memory checked first)."""
    from snmm_swarm.options import check_swarm_memory, options

    check_swarm_memory(args.n_agents)
    return command(**options(args))
