"""Plan a swarm's distribution through a forest with SNMM-DI, SNMM-APF or GMM-APF.

The planners' half of the paper's Experiment B (Table I's Step and Time columns): the start
mixture (two components on the left) is moved to the goal BRF-SN (on the right) through the
trees of Forest-I, Forest-II, a random forest (``random-SEED``: Forest-II's parameters from
another seed) or a forest ``.json`` (any name ``swarm_env.make_forest`` reads). ``snmm-swarm
plan`` prints the number of planner steps, the planning time, whether the goal was reached
and the final distance to the goal (the relative L2 distance ||p - f_goal|| / ||f_goal||
between the densities; 1% counts as reached for the APF planners), and the largest mass the
planned density puts inside trees along the way (zero for the SNMM planners, whose densities
vanish in the trees; GMM-APF's Gaussians do not). It writes four snapshots of the planned
density over the forest, like the paper's snapshot figures.

Usage::

    snmm-swarm plan [--forest forest-i|forest-ii|random-SEED|FILE.json]
        [--planner snmm-di|snmm-apf|gmm-apf] [--resolution M] [--max-steps K] [--json PATH]
        [--figure PATH] [--dpi D] [--quiet]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from planners import APFSettings, DensityTrajectory, get_planner
from snmm_swarm.experiments.table_i import PAPER
from snmm_swarm.output import save_figure, write_json
from swarm_env import Forest, make_forest

__all__ = [
    "add_arguments",
    "command",
    "default_figure",
    "plan",
    "plot",
    "run",
    "snapshot_steps",
    "summary",
]


def plan(
    forest: Forest,
    planner: str,
    *,
    resolution: float | None = None,
    max_steps: int | None = None,
    verbose: bool = True,
) -> DensityTrajectory:
    """Run one registered planner (``planners.PLANNERS``) from the forest's start to its goal.

    ``max_steps`` and ``verbose`` (a progress bar) apply to the APF planners; SNMM-DI takes
    neither.
    """
    fn = get_planner(planner)
    if planner == "snmm-di":
        return fn(forest.start, forest.goal, resolution=resolution)
    budget = {} if max_steps is None else {"max_steps": max_steps}
    settings = APFSettings(resolution=resolution, **budget)
    return fn(forest.start, forest.goal, settings, verbose=verbose)


def summary(forest_name: str, planner: str, traj: DensityTrajectory) -> dict:
    """The JSON record of a plan."""
    return {
        "forest": forest_name,
        "planner": planner,
        "steps": traj.n_steps,
        "planning_seconds": traj.planning_seconds,
        "converged": traj.converged,
        "final_distance": traj.final_distance,
        "max_obstacle_mass": float(traj.obstacle_mass().max()),
    }


def snapshot_steps(traj: DensityTrajectory, n: int = 4) -> list[int]:
    """``n`` iterates evenly spread along the path: equal shares of the means' travel.

    Planner steps are not time (APF moves fast far from the goal and slowly near it), so the
    snapshots are taken where the fastest mean has covered 0, 1/3, 2/3 and all of its path,
    which is where a re-timed trajectory is at equal times.
    """
    if traj.n_steps == 0:
        return [0]
    moves = np.linalg.norm(np.diff(traj.means, axis=0), axis=2).max(axis=1)
    travelled = np.concatenate([[0.0], np.cumsum(moves)])
    targets = np.linspace(0.0, travelled[-1], n)
    picks = np.searchsorted(travelled, targets - 1e-12, side="left")
    return sorted({int(k) for k in np.clip(picks, 0, traj.n_steps)} | {traj.n_steps})


def plot(forest: Forest, traj: DensityTrajectory, title: str, path: Path, dpi: int = 100) -> None:
    """Four snapshots of the planned density over the forest."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle as CirclePatch

    steps = snapshot_steps(traj)
    (x0, y0), (x1, y1) = forest.bounds
    fig, axes = plt.subplots(1, len(steps), figsize=(3.6 * len(steps), 3.0), squeeze=False)
    grids = [traj.density_grid(k) for k in steps]
    vmax = max(float(g.max()) for g in grids)
    for ax, k, grid in zip(axes[0], steps, grids, strict=True):
        ax.imshow(
            grid,
            origin="lower",
            extent=(x0, x1, y0, y1),
            cmap="viridis",
            vmin=0.0,
            vmax=vmax,
            interpolation="nearest",
        )
        for tree in forest.trees:
            ax.add_patch(CirclePatch(tree.center, tree.radius, fill=False, ec="white", lw=0.8))
        ax.plot(*traj.goal_means.T, "r+", ms=8, mew=1.5)
        ax.plot(*traj.means[k].T, "wx", ms=5, mew=1.2)
        ax.set_title(f"step {k}", fontsize=9)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=dpi)
    plt.close(fig)


def default_figure(forest: str, planner: str) -> Path:
    """Where the snapshot figure goes without ``--figure``."""
    return Path("results") / f"plan_{forest}_{planner}.png"


def command(
    *,
    forest: str = "forest-i",
    planner: str = "snmm-di",
    json_path: Path | None = None,
    figure: Path | None = None,
    dpi: int = 100,
    resolution: float | None = None,
    max_steps: int | None = None,
    quiet: bool = False,
) -> dict:
    """``snmm-swarm plan``: plan, write the snapshot figure and the JSON, print the summary.

    Returns
    -------
    dict
        The :func:`summary` record.
    """
    layout = make_forest(forest)
    traj = plan(layout, planner, resolution=resolution, max_steps=max_steps, verbose=not quiet)
    record = summary(forest, planner, traj)
    figure = figure or default_figure(layout.name, planner)
    title = (
        f"{planner.upper()} on {layout.name}: {traj.n_steps} steps, "
        f"{'reached' if traj.converged else 'did not reach'} the goal"
    )
    plot(layout, traj, title, figure, dpi)
    if json_path is not None:
        write_json(json_path, record, indent=2)
    if not quiet:
        paper = PAPER.get((forest, planner))
        print(f"{planner.upper()} on {layout.name}")
        print(f"  Step            {record['steps']}")
        print(f"  Time            {record['planning_seconds']:.2f} s")
        print(f"  converged       {record['converged']}")
        print(f"  final distance  {record['final_distance']:.2e} (relative L2 to the goal density)")
        print(f"  obstacle mass   {record['max_obstacle_mass']:.4f} (largest along the way)")
        if paper is not None:
            print(f"  paper (MATLAB)  Step {paper[0]}, Time {paper[1]} min")
        print(f"figure: {figure}" + (f", json: {json_path}" if json_path else ""))
    return record


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``snmm-swarm plan`` options."""
    from planners import PLANNERS
    from snmm_swarm import arguments as types
    from snmm_swarm.options import add_forest, add_json, add_quiet

    add_forest(p, "forest-i")
    p.add_argument("--planner", choices=list(PLANNERS), default="snmm-di")
    add_json(p, "write the summary")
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
    add_quiet(p, "print nothing, no progress bar")


def run(args: argparse.Namespace) -> dict:
    """``snmm-swarm plan`` from its parsed arguments (the default figure checked first)."""
    from snmm_swarm.options import checked_path, options
    from snmm_swarm.output import check_output_file

    if args.figure is None:
        path = default_figure(args.forest, args.planner)
        args.figure = checked_path(check_output_file, path, "--figure")
    return command(**options(args))
