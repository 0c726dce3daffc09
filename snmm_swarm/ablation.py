"""Ablation of the microscopic controller: the paper's terms alone, and our two additions.

Usage::

    snmm-swarm ablation [--forest forest-i] [--reference snmm-di] [--seed 0]
        [--n-agents 300] [--max-steps 1500] [--json PATH] [--figure PATH] [--quiet]

The paper's controller descends U_MC = g_Att U_Att + g_CA U_CA. Ours adds two terms
(:class:`agents.PotentialFieldConfig`): a mean-flow pull back to the responsible planned
component for agents beyond ``flow_radius`` (``flow_gain``), and a feed-forward of the
plan's component velocities (``feedforward_gain``). The command runs one seeded episode per
combination and prints success, episode steps, the fraction of agents in the goal region
at the end (the env's success test asks for 95%), path length and the final W2 distance to
the goal. The figure shows where the swarm ends under each combination.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from agents import PotentialFieldConfig, PotentialFieldPolicy
from agents.evaluation import make_env, run_episode
from snmm_swarm.output import save_figure, write_json
from swarm_env.forest_env import GOAL_REGION_SIGMAS
from swarm_env.reference import Regions

__all__ = ["DEFAULT_FIGURE", "VARIANTS", "command", "config_for", "format_table", "plot", "run"]

#: The combinations: (label, flow_gain, feedforward_gain); None keeps the default gain.
VARIANTS = (
    ("paper's terms only", 0.0, 0.0),
    ("+ feed-forward", 0.0, None),
    ("+ mean flow", None, 0.0),
    ("+ both (default)", None, None),
)
DEFAULT_FIGURE = Path("results") / "ablation.png"


def config_for(flow_gain: float | None, feedforward_gain: float | None) -> PotentialFieldConfig:
    """The default controller configuration with the given gains (None: the default)."""
    changes = {}
    if flow_gain is not None:
        changes["flow_gain"] = flow_gain
    if feedforward_gain is not None:
        changes["feedforward_gain"] = feedforward_gain
    return dataclasses.replace(PotentialFieldConfig(), **changes)


def run(
    forest: str = "forest-i",
    reference: str = "snmm-di",
    seed: int = 0,
    n_agents: int = 300,
    max_steps: int | None = None,
    verbose: bool = True,
) -> tuple[list[dict], object]:
    """Run one episode per variant.

    Returns the evaluate harness's rows plus ``variant``, ``in_goal`` and ``final``
    (positions, shape (n_agents, 2)), and the forest.
    """
    env = make_env(forest, reference, n_agents=n_agents, max_steps=max_steps)
    rows = []
    for label, flow, feedforward in VARIANTS:
        env.reset(seed=seed)
        policy = PotentialFieldPolicy(env, config_for(flow, feedforward))
        row, snapshots = run_episode(env, "baseline", seed, policy=policy, verbose=verbose)
        goal = env.forest.goal
        regions = Regions(goal.means_, goal.covariances_, GOAL_REGION_SIGMAS)
        final = snapshots[-1][1]
        row.update(variant=label, in_goal=float(regions.inside(final).mean()), final=final)
        rows.append(row)
    return rows, env.forest


def format_table(rows: list[dict]) -> str:
    """The ablation as plain text."""
    lines = [
        f"{'controller':<20} {'success':>7} {'steps':>6} {'in goal':>8} {'length m':>14} "
        f"{'final W2 m':>10}"
    ]
    for r in rows:
        lines.append(
            f"{r['variant']:<20} {'yes' if r['success'] else 'no':>7} {r['episode_steps']:>6} "
            f"{100 * r['in_goal']:>7.0f}% {r['length_mean']:>7.2f} ± {r['length_std']:<4.2f} "
            f"{r['final_distance']:>10.2f}"
        )
    return "\n".join(lines)


def plot(rows: list[dict], forest, path: Path) -> None:
    """Final agent positions under each variant, one panel each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle as CirclePatch

    (x0, y0), (x1, y1) = forest.bounds
    fig, axes = plt.subplots(1, len(rows), figsize=(3.2 * len(rows), 2.6))
    for ax, r in zip(axes, rows, strict=True):
        for tree in forest.trees:
            ax.add_patch(CirclePatch(tree.center, tree.radius, color="0.25"))
        ax.scatter(r["final"][:, 0], r["final"][:, 1], s=1, c="tab:red")
        verdict = "success" if r["success"] else f"{100 * r['in_goal']:.0f}% in goal"
        ax.set_title(f"{r['variant']}\n{verdict}, t = {r['episode_steps']}", fontsize=8)
        ax.set(xlim=(x0, x1), ylim=(y0, y1), aspect="equal", xticks=[], yticks=[])
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)


def command(
    *,
    forest: str = "forest-i",
    reference: str = "snmm-di",
    seed: int = 0,
    n_agents: int = 300,
    max_steps: int | None = None,
    json_path: Path | None = None,
    figure: Path = DEFAULT_FIGURE,
    quiet: bool = False,
) -> list[dict[str, Any]]:
    """``snmm-swarm ablation``: every variant run, the table printed, figure and JSON written.

    Raises
    ------
    ValueError
        For an unknown name or an episode that cannot start.
    """
    rows, layout = run(forest, reference, seed, n_agents, max_steps, not quiet)
    print(format_table(rows))
    plot(rows, layout, figure)
    print(f"figure: {figure}")
    if json_path is not None:
        write_json(json_path, [{k: v for k, v in r.items() if k != "final"} for r in rows])
    return rows
