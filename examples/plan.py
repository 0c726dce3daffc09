"""Plan a swarm's distribution through a forest with SNMM-DI, SNMM-APF or GMM-APF.

The planners' half of the paper's Experiment B (Table I's Step and Time columns): the start
mixture (two components on the left) is moved to the goal BRF-SN (on the right) through the
trees of Forest-I, Forest-II or a random forest. The script prints the number of planner
steps, the planning time, whether the goal was reached and the final distance to the goal
(the relative L2 distance ||p - f_goal|| / ||f_goal|| between the densities; 1% counts as
reached for the APF planners),
and the largest mass the planned density puts inside trees along the way (zero for the SNMM
planners, whose densities vanish in the trees; GMM-APF's Gaussians do not). It writes four
snapshots of the planned density over the forest, like the paper's snapshot figures.

Usage::

    python examples/plan.py --forest forest-i|forest-ii|random --planner snmm-di|snmm-apf|gmm-apf
        [--seed S] [--json PATH] [--figure PATH] [--quiet]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle as CirclePatch

from planners import (
    DensityTrajectory,
    plan_displacement_interpolation,
    plan_gmm_apf,
    plan_snmm_apf,
)
from swarm_env import Forest, forest_i, forest_ii, random_forest
from swarm_env.forests import FOREST_II_RADIUS, FOREST_II_TREES

FORESTS = ("forest-i", "forest-ii", "random")
PLANNERS = ("snmm-di", "snmm-apf", "gmm-apf")
TITLES = {"snmm-di": "SNMM-DI", "snmm-apf": "SNMM-APF", "gmm-apf": "GMM-APF"}

#: The paper's Table I, planner columns: (Step, Time in minutes, MATLAB).
PAPER_TABLE = {
    ("forest-i", "snmm-di"): (859, 1.55),
    ("forest-i", "snmm-apf"): (1211, 54.69),
    ("forest-i", "gmm-apf"): (2667, 64.25),
    ("forest-ii", "snmm-di"): (859, 1.55),
    ("forest-ii", "snmm-apf"): (1611, 57.18),
    ("forest-ii", "gmm-apf"): (3000, 22.35),
}


def make_forest(name: str, seed: int) -> Forest:
    """Forest-I, Forest-II, or a random forest of Forest-II's density from ``seed``."""
    if name == "forest-i":
        return forest_i()
    if name == "forest-ii":
        return forest_ii()
    return random_forest(FOREST_II_TREES, FOREST_II_RADIUS, seed)


def plan(
    forest: Forest,
    planner: str,
    *,
    resolution: float | None = None,
    max_steps: int | None = None,
    verbose: bool = True,
) -> DensityTrajectory:
    """Run one planner from the forest's start to its goal."""
    kwargs = {} if max_steps is None else {"max_steps": max_steps}
    if planner == "snmm-di":
        return plan_displacement_interpolation(forest.start, forest.goal, resolution=resolution)
    fn = plan_snmm_apf if planner == "snmm-apf" else plan_gmm_apf
    return fn(forest.start, forest.goal, resolution=resolution, verbose=verbose, **kwargs)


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
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Plan from the command line; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--forest", choices=FORESTS, default="forest-i")
    parser.add_argument("--planner", choices=PLANNERS, default="snmm-di")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random forest")
    parser.add_argument("--json", type=Path, default=None, help="write the summary here")
    parser.add_argument("--figure", type=Path, default=None, help="snapshot figure path")
    parser.add_argument("--dpi", type=int, default=100, help="figure resolution")
    parser.add_argument(
        "--resolution", type=float, default=None, help="grid cell size, m (default: the forest's)"
    )
    parser.add_argument("--max-steps", type=int, default=None, help="APF step budget (3000)")
    parser.add_argument("--quiet", action="store_true", help="print nothing, no progress bar")
    args = parser.parse_args(argv)
    if args.resolution is not None and not args.resolution > 0:
        parser.error(f"--resolution must be positive; got {args.resolution}")
    if args.max_steps is not None and args.max_steps < 1:
        parser.error(f"--max-steps must be >= 1; got {args.max_steps}")

    forest = make_forest(args.forest, args.seed)
    traj = plan(
        forest,
        args.planner,
        resolution=args.resolution,
        max_steps=args.max_steps,
        verbose=not args.quiet,
    )
    record = summary(args.forest, args.planner, traj)
    figure = args.figure or Path("results") / f"plan_{args.forest}_{args.planner}.png"
    title = (
        f"{TITLES[args.planner]} on {forest.name}: {traj.n_steps} steps, "
        f"{'reached' if traj.converged else 'did not reach'} the goal"
    )
    plot(forest, traj, title, figure, args.dpi)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(record, indent=2))
    if not args.quiet:
        paper = PAPER_TABLE.get((args.forest, args.planner))
        print(f"{TITLES[args.planner]} on {forest.name}")
        print(f"  Step            {record['steps']}")
        print(f"  Time            {record['planning_seconds']:.2f} s")
        print(f"  converged       {record['converged']}")
        print(f"  final distance  {record['final_distance']:.2e} (relative L2 to the goal density)")
        print(f"  obstacle mass   {record['max_obstacle_mass']:.4f} (largest along the way)")
        if paper is not None:
            print(f"  paper (MATLAB)  Step {paper[0]}, Time {paper[1]} min")
        print(f"figure: {figure}" + (f", json: {args.json}" if args.json else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
