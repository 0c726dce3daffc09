"""The baseline controller's cost: per step against the env's own step, and its scaling.

Usage: ``python benchmarks/bench_controller.py [--steps 200] [--skip-table] [--skip-trees]
[--skip-scale] [--scale-agents 300 3000 10000]``

1. 300 agents on Forest-II following SNMM-DI, driven by :class:`agents.PotentialFieldPolicy`:
   the policy's time per step against ``env.step``'s in the same run (target <= 2x).
2. The controller alone (``PotentialFieldController.commands``) at 300 and 3,000 agents at the
   same density (positions drawn from one Gaussian whose covariance grows with N, so the
   area per agent is fixed; the env cannot start 3,000 agents in the paper's start region)
   with the same planned density (target: 3,000 agents cost <= 12x 300 agents).
3. Many trees: the controller on a 500-tree forest (Forest-II's density of trees on a
   workspace sqrt(10) wider and taller), 300 and 3,000 agents, with its spatial index of tree
   surfaces against the same controller whose index is swapped for a scan of every tree from
   every agent (what the controller did before the index); blocks of the two alternate in
   one run, so load hits both alike. Both give the same commands (checked here).
4. Scale (issue 10): the controller on the scaled forests of ``snmm-swarm vlsr``
   (``swarm_env.scaled_forest``, seed 0 as vlsr's: Forest-II's densities of trees and
   agents) at 300, 3,000 and 10,000 agents, at the env's start positions with the SNMM-DI
   plan of the reset, through the array path (``PotentialFieldPolicy.act_arrays``), against the same
   controller with the attraction on the whole workspace grid (the KDE, its filters and the
   planned density with its normalisers over every cell: the step before issue 10), blocks
   alternating in one run. Reported per agent-step (target: 10,000 agents within 1.3x of
   300) with the gradient agreement of the two.
5. The wall time of the whole Table I, ``snmm-swarm table-i`` in a subprocess
   (target < 600 s on this 2-core machine); ``--skip-table`` leaves it out.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import time

import numpy as np

from agents import PotentialFieldController, PotentialFieldPolicy, attraction_gradient
from planners import PlannedMixture
from swarm_env import forest_v0, random_forest, scaled_forest
from swarm_env.forests import FOREST_II_MIN_GAP, FOREST_II_RADIUS, FOREST_II_SEED, forest_ii


class TreeScan:
    """The reference: the nearest tree surface by measuring every tree from every agent."""

    def __init__(self, centers: np.ndarray, radii: np.ndarray) -> None:
        self.centers, self.radii = centers, radii

    def nearest(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        diff = X[:, None, :] - self.centers[None, :, :]
        dist = np.sqrt(np.einsum("ntd,ntd->nt", diff, diff))
        k = np.argmin(dist - self.radii[None, :], axis=1)
        rows = np.arange(X.shape[0])
        d = dist[rows, k]
        return d - self.radii[k], diff[rows, k] / np.maximum(d, 1e-12)[:, None]


def in_env(steps: int) -> tuple[float, float]:
    """Median seconds per step of the policy and of env.step, 300 agents, Forest-II."""
    env = forest_v0.parallel_env(n_agents=300, forest="forest-ii", reference="snmm-di")
    obs, _ = env.reset(seed=0)
    policy = PotentialFieldPolicy(env)
    t_policy, t_env = [], []
    while env.agents and len(t_env) < steps:
        a = time.perf_counter()
        actions = policy(obs)
        b = time.perf_counter()
        obs, *_ = env.step(actions)
        c = time.perf_counter()
        t_policy.append(b - a)
        t_env.append(c - b)
    return float(np.median(t_policy)), float(np.median(t_env))


def alone(n_agents: int, repeats: int) -> float:
    """Median seconds of one controller call for n agents at a fixed density."""
    forest = forest_ii()
    env = forest_v0.parallel_env(n_agents=10, forest=forest)
    env.reset(seed=0)
    controller = PotentialFieldPolicy(env).controller
    rng = np.random.default_rng(1)
    scale = np.sqrt(n_agents / 300.0)
    cov = np.array([[1.0, 0.0], [0.0, 2.0]]) * scale**2
    X = rng.multivariate_normal([15.0, 10.0], cov, size=n_agents)
    X = np.clip(X, 0.1, [29.9, 19.9])
    planned = PlannedMixture([1.0], [[15.0, 10.0]], cov[None], skewed=True)
    controller.commands(X, planned)  # warm the grid caches
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        controller.commands(X, planned)
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def many_trees(n_agents: int, repeats: int, blocks: int = 7) -> dict[str, float]:
    """Median seconds of a controller call and of its nearest-surface search, index and scan."""
    forest = random_forest(
        500, FOREST_II_RADIUS, FOREST_II_SEED, min_gap=FOREST_II_MIN_GAP, scale=math.sqrt(10.0)
    )
    env = forest_v0.parallel_env(n_agents=10, forest=forest)
    env.reset(seed=0)
    controller = PotentialFieldPolicy(env).controller
    (x0, y0), (x1, y1) = forest.bounds
    rng = np.random.default_rng(1)
    X = np.empty((0, 2))
    while X.shape[0] < n_agents:  # uniform over the forest's middle, outside the trees
        P = rng.uniform(
            [x0 + 0.2 * (x1 - x0), y0 + 1.0], [x1 - 0.2 * (x1 - x0), y1 - 1.0], (n_agents, 2)
        )
        gap = np.min(
            np.hypot(*(P[:, None, :] - forest.tree_centers[None]).transpose(2, 0, 1))
            - forest.tree_radii,
            axis=1,
        )
        X = np.vstack([X, P[gap > 0.1]])[:n_agents]
    cov = np.array([[10.0, 0.0], [0.0, 20.0]])
    planned = PlannedMixture([1.0], [[0.5 * (x0 + x1), 0.5 * (y0 + y1)]], cov[None], skewed=True)
    index, scan = controller.trees, TreeScan(forest.tree_centers, forest.tree_radii)
    controller.trees = scan
    reference = controller.commands(X, planned)
    controller.trees = index
    if not np.array_equal(controller.commands(X, planned), reference):
        raise RuntimeError("the index and the scan give different commands")
    times: dict[str, list[float]] = {
        k: [] for k in ("index", "scan", "index_surfaces", "scan_surfaces")
    }
    for _ in range(blocks):
        for name, trees in (("index", index), ("scan", scan)):
            controller.trees = trees
            t = time.perf_counter()
            for _ in range(repeats):
                controller.commands(X, planned)
            times[name].append((time.perf_counter() - t) / repeats)
            t = time.perf_counter()
            for _ in range(repeats):
                controller._surfaces(X)  # the two nearest-surface searches of a step
            times[f"{name}_surfaces"].append((time.perf_counter() - t) / repeats)
    controller.trees = index
    out = {k: float(np.median(v)) for k, v in times.items()}
    out["n_trees"] = len(forest.trees)
    return out


class WholeGrid(PotentialFieldController):
    """The reference: the attraction computed over every cell of the workspace grid."""

    def _attraction_gradient(self, X: np.ndarray, reference: PlannedMixture) -> np.ndarray:
        planned = reference.density_on_grid(self.grid)
        return attraction_gradient(X, planned, self.grid, self.config.bandwidth)[0]


def scale(n_agents: int, repeats: int, blocks: int = 5) -> dict[str, float]:
    """Median seconds per controller step on the scaled forest, windowed and whole-grid."""
    env = forest_v0.parallel_env(
        n_agents=n_agents, forest=scaled_forest(n_agents, 0), reference="snmm-di"
    )
    observations, _ = env.reset_arrays(seed=0)
    policy = PotentialFieldPolicy(env)
    cfg = env.config
    whole = WholeGrid(
        env.forest.trees,
        env.forest.bounds,
        cfg.agent_radius,
        cfg.max_speed,
        cfg.control_period,
        occupancy=env.forest.occupancy,
    )
    X, reference = env.positions, policy.reference()
    fast = policy.controller._attraction_gradient(X, reference)
    slow = whole._attraction_gradient(X, reference)
    agreement = float(np.max(np.abs(fast - slow)) / np.max(np.abs(slow)))
    times: dict[str, list[float]] = {"window": [], "whole": []}
    for _ in range(blocks):
        t = time.perf_counter()
        for _ in range(repeats):
            policy.act_arrays(observations)
        times["window"].append((time.perf_counter() - t) / repeats)
        t = time.perf_counter()
        for _ in range(repeats):
            whole.commands(X, reference)
        times["whole"].append((time.perf_counter() - t) / repeats)
    out = {k: float(np.median(v)) for k, v in times.items()}
    out["agreement"] = agreement
    out["cells"] = float(np.prod(policy.controller.grid.shape))
    return out


def table_i() -> float:
    """Wall seconds of the whole Table I run (its figures go to results/experiment_b)."""
    t = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "snmm_swarm", "table-i", "--quiet"],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return time.perf_counter() - t


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--skip-table", action="store_true")
    parser.add_argument("--skip-trees", action="store_true")
    parser.add_argument("--skip-scale", action="store_true")
    parser.add_argument("--scale-agents", type=int, nargs="+", default=[300, 3000, 10000])
    args = parser.parse_args(argv)

    policy, env_step = in_env(args.steps)
    c300 = alone(300, args.repeats)
    c3000 = alone(3000, args.repeats)
    rows = [
        ("policy step, 300 agents, Forest-II, SNMM-DI", policy * 1e3, "ms"),
        ("env.step, same run", env_step * 1e3, "ms"),
        ("  ratio policy / env.step (target <= 2)", policy / env_step, "x"),
        ("controller alone, 300 agents", c300 * 1e3, "ms"),
        ("controller alone, 3000 agents, same density", c3000 * 1e3, "ms"),
        ("  ratio 3000 / 300 (target <= 12)", c3000 / c300, "x"),
    ]
    if not args.skip_trees:
        for n, repeats in ((300, 10), (3000, 3)):
            t = many_trees(n, repeats)
            head = f"controller, {t['n_trees']:.0f} trees, {n} agents"
            rows.append((f"{head}, tree index", t["index"] * 1e3, "ms"))
            rows.append((f"{head}, scan of every tree", t["scan"] * 1e3, "ms"))
            rows.append(("  ratio scan / index", t["scan"] / t["index"], "x"))
            rows.append(("  nearest surfaces alone, index", t["index_surfaces"] * 1e3, "ms"))
            rows.append(("  nearest surfaces alone, scan", t["scan_surfaces"] * 1e3, "ms"))
            ratio = t["scan_surfaces"] / t["index_surfaces"]
            rows.append(("  ratio scan / index, nearest surfaces", ratio, "x"))
    if not args.skip_scale:
        per_agent = {}
        for n in args.scale_agents:
            t = scale(n, repeats=max(2, 3000 // n))
            per_agent[n] = t["window"] / n
            head = f"controller, scaled forest, {n} agents ({t['cells']:.0f} cells)"
            rows.append((f"{head}, near the agents", t["window"] * 1e3, "ms"))
            rows.append((f"{head}, whole grid", t["whole"] * 1e3, "ms"))
            rows.append(("  per agent-step, near the agents", per_agent[n] * 1e6, "us"))
            rows.append(("  ratio whole / near", t["whole"] / t["window"], "x"))
            rows.append(("  max gradient difference / max gradient", t["agreement"], ""))
        small, large = min(per_agent), max(per_agent)
        if large != small:
            ratio = per_agent[large] / per_agent[small]
            rows.append((f"  per agent-step {large} / {small} (target <= 1.3)", ratio, "x"))
    if not args.skip_table:
        wall = table_i()
        rows.append(("Table I, snmm-swarm table-i (6 runs)", wall, "s"))
        rows.append(("  ratio to the 600 s target (target < 1)", wall / 600.0, "x"))
    width = max(len(r[0]) for r in rows)
    print(f"{'measure':<{width}}  {'value':>9}")
    for name, value, unit in rows:
        text = f"{value:>9.2e}" if 0 < abs(value) < 0.01 else f"{value:>9.2f}"
        print(f"{name:<{width}}  {text} {unit}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
