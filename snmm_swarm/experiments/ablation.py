"""Ablation of the microscopic controller: the paper's terms alone, and our two additions.

Usage::

    snmm-swarm ablation [--forest forest-i] [--reference snmm-di] [--seed 0]
        [--n-agents 300] [--max-steps 1500] [--json PATH] [--figure PATH] [--quiet]

The paper's controller descends U_MC = g_Att U_Att + g_CA U_CA. Ours adds two terms
(:class:`agents.PotentialFieldConfig`): a mean-flow pull back to the responsible planned
component for agents beyond ``flow_radius`` (``flow_gain``), and a feed-forward of the
plan's component velocities (``feedforward_gain``). The command runs one seeded episode per
variant (:data:`VARIANTS`) and prints success, episode steps, the fraction of agents in the
goal region at the end (the env's success test asks for 95%), path length and the final W2
distance to the goal. The figure shows where the swarm ends under each variant.

The paper gives neither g_Att nor the KDE bandwidth h, and the defaults are tuned for the
controller with our two terms. So the paper's terms appear twice: with those defaults, and
with the best setting of ``snmm-swarm paper-controller-sweep`` (h, g_Att and the speed the
plan is re-timed for: :data:`snmm_swarm.experiments.paper_controller_sweep.SWEPT_SETTINGS`, swept on
Forest-I with SNMM-DI for the paper reproduction).
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents import PotentialFieldConfig, PotentialFieldPolicy
from agents.evaluation import DEFAULT_ENV, make_env, resolve_reference, run_episode
from snmm_swarm.experiments.paper_controller_sweep import SWEPT_SETTINGS
from snmm_swarm.output import save_figure, write_json
from swarm_env.forest_env import GOAL_REGION_SIGMAS
from swarm_env.reference import Regions

__all__ = [
    "DEFAULT_FIGURE",
    "VARIANTS",
    "Variant",
    "add_arguments",
    "command",
    "config_for",
    "format_table",
    "plot",
    "run",
    "run_variants",
]


@dataclass(frozen=True)
class Variant:
    """One controller of the ablation: its label and what differs from the default.

    Attributes
    ----------
    label : str
    flow_gain, feedforward_gain, bandwidth, attraction_gain : float or None
        :class:`agents.PotentialFieldConfig` fields; None keeps the default.
    retime_speed : float or None
        The speed (m/s) the plan is re-timed for (the env's ``retime_speed``); None: the
        agents' top speed.
    """

    label: str
    flow_gain: float | None = None
    feedforward_gain: float | None = None
    bandwidth: float | None = None
    attraction_gain: float | None = None
    retime_speed: float | None = None

    def config(self) -> PotentialFieldConfig:
        """The default controller configuration with this variant's fields."""
        fields = ("flow_gain", "feedforward_gain", "bandwidth", "attraction_gain")
        changes = {k: getattr(self, k) for k in fields if getattr(self, k) is not None}
        return dataclasses.replace(PotentialFieldConfig(), **changes)


#: The variants, in the table's order.
VARIANTS = (
    Variant("paper's terms only", flow_gain=0.0, feedforward_gain=0.0),
    Variant(
        "paper's terms only, best swept settings",
        flow_gain=0.0,
        feedforward_gain=0.0,
        **SWEPT_SETTINGS,
    ),
    Variant("+ feed-forward", flow_gain=0.0),
    Variant("+ mean flow", feedforward_gain=0.0),
    Variant("+ both (default)"),
)
DEFAULT_FIGURE = Path("results") / "ablation.png"


def config_for(flow_gain: float | None, feedforward_gain: float | None) -> PotentialFieldConfig:
    """The default controller configuration with the given gains (None: the default)."""
    return Variant("", flow_gain=flow_gain, feedforward_gain=feedforward_gain).config()


def run_variants(
    forest: str = "forest-i",
    reference: str = "snmm-di",
    seed: int = 0,
    n_agents: int = 300,
    max_steps: int | None = None,
    verbose: bool = True,
    env_id: str = DEFAULT_ENV,
) -> tuple[list[dict], object]:
    """Run one episode per variant, in the registered env ``env_id``.

    Returns the evaluate harness's rows plus ``variant``, ``in_goal``, the variant's
    settings (``controller``, ``retime_speed``) and ``final`` (positions, shape
    (n_agents, 2)), and the forest.
    """
    env = make_env(forest, reference, n_agents, max_steps, env_id=env_id)
    rows = []
    for variant in VARIANTS:
        run_env = env
        if variant.retime_speed is not None and resolve_reference(reference) is not None:
            run_env = make_env(
                forest,
                reference,
                n_agents,
                max_steps,
                env_id=env_id,
                retime_speed=variant.retime_speed,
            )
        run_env.reset(seed=seed)
        config = variant.config()
        policy = PotentialFieldPolicy(run_env, config)
        row, snapshots = run_episode(run_env, "baseline", seed, policy=policy, verbose=verbose)
        goal = run_env.forest.goal
        regions = Regions(goal.means_, goal.covariances_, GOAL_REGION_SIGMAS)
        final = snapshots[-1][1]
        row.update(
            variant=variant.label,
            in_goal=float(regions.inside(final).mean()),
            controller={
                "bandwidth": config.bandwidth,
                "attraction_gain": config.attraction_gain,
                "flow_gain": config.flow_gain,
                "feedforward_gain": config.feedforward_gain,
            },
            retime_speed=variant.retime_speed,
            final=final,
        )
        rows.append(row)
        if run_env is not env:
            run_env.close()
    return rows, env.forest


def format_table(rows: list[dict]) -> str:
    """The ablation as plain text."""
    width = max(20, *(len(r["variant"]) for r in rows))
    lines = [
        f"{'controller':<{width}} {'success':>7} {'steps':>6} {'in goal':>8} {'length m':>14} "
        f"{'final W2 m':>10}"
    ]
    for r in rows:
        lines.append(
            f"{r['variant']:<{width}} {'yes' if r['success'] else 'no':>7} "
            f"{r['episode_steps']:>6} "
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
    fig, axes = plt.subplots(1, len(rows), figsize=(3.2 * len(rows), 2.9))
    for ax, r in zip(axes, rows, strict=True):
        for tree in forest.trees:
            ax.add_patch(CirclePatch(tree.center, tree.radius, color="0.25"))
        ax.scatter(r["final"][:, 0], r["final"][:, 1], s=1, c="tab:red")
        verdict = "success" if r["success"] else f"{100 * r['in_goal']:.0f}% in goal"
        label = r["variant"].replace(", ", ",\n")
        ax.set_title(f"{label}\n{verdict}, t = {r['episode_steps']}", fontsize=8)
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
    env: str = DEFAULT_ENV,
    quiet: bool = False,
) -> list[dict[str, Any]]:
    """``snmm-swarm ablation``: every variant run, the table printed, figure and JSON written.

    Raises
    ------
    ValueError
        For an unknown name or an episode that cannot start.
    """
    rows, layout = run_variants(forest, reference, seed, n_agents, max_steps, not quiet, env)
    print(format_table(rows))
    plot(rows, layout, figure)
    print(f"figure: {figure}")
    if json_path is not None:
        write_json(json_path, [{k: v for k, v in r.items() if k != "final"} for r in rows])
    return rows


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``snmm-swarm ablation`` options."""
    from agents.evaluation import REFERENCES
    from snmm_swarm import arguments as types
    from snmm_swarm.options import add_env, add_json, add_quiet

    p.add_argument("--forest", type=types.forest_name, default="forest-i")
    p.add_argument("--reference", choices=REFERENCES, default="snmm-di")
    p.add_argument("--seed", type=types.seed, default=0)
    p.add_argument("--n-agents", type=types.agent_count(1), default=300)
    p.add_argument("--max-steps", type=types.int_at_least(1), default=None)
    add_json(p, "write the rows")
    p.add_argument("--figure", type=types.figure_file, default="results/ablation.png")
    add_env(p, DEFAULT_ENV, "the env the agents run in (the paper's: forest_v0)")
    add_quiet(p)


def run(args: argparse.Namespace) -> list[dict[str, Any]]:
    """``snmm-swarm ablation`` from its parsed arguments (the memory checked first)."""
    from snmm_swarm.options import check_swarm_memory, options

    check_swarm_memory(args.n_agents)
    return command(**options(args))
