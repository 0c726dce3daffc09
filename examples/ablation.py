"""Ablation of the microscopic controller: the paper's terms alone, and our two additions.

Usage::

    python examples/ablation.py [--forest forest-i] [--reference snmm-di] [--seed 0]
        [--n-agents 300] [--max-steps 1500] [--json PATH] [--figure PATH] [--quiet]

The paper's controller descends U_MC = g_Att U_Att + g_CA U_CA. Ours adds two terms
(:class:`agents.PotentialFieldConfig`): a mean-flow pull back to the responsible planned
component for agents beyond ``flow_radius`` (``flow_gain``), and a feed-forward of the
plan's component velocities (``feedforward_gain``). This script runs one seeded episode per
combination and prints success, episode steps, the fraction of agents in the goal region
at the end (the env's success test asks for 95%), path length and the final W2 distance to
the goal. The figure shows where the swarm ends under each combination.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from evaluate import make_env, run_episode  # noqa: E402

from agents import PotentialFieldConfig, PotentialFieldPolicy  # noqa: E402
from swarm_env.forest_env import GOAL_REGION_SIGMAS  # noqa: E402
from swarm_env.reference import Regions  # noqa: E402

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
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--forest", default="forest-i")
    parser.add_argument("--reference", default="snmm-di")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-agents", type=int, default=300)
    parser.add_argument("--max-steps", type=int, default=None)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--figure", type=Path, default=DEFAULT_FIGURE)
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    try:
        rows, forest = run(
            args.forest, args.reference, args.seed, args.n_agents, args.max_steps, not args.quiet
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_table(rows))
    plot(rows, forest, args.figure)
    print(f"figure: {args.figure}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        out = [{k: v for k, v in r.items() if k != "final"} for r in rows]
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
