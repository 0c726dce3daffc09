"""The baseline controller's cost: per step against the env's own step, and its scaling.

Usage: ``python benchmarks/bench_controller.py [--steps 200] [--skip-table]``

1. 300 agents on Forest-II following SNMM-DI, driven by :class:`agents.PotentialFieldPolicy`:
   the policy's time per step against ``env.step``'s in the same run (target <= 2x).
2. The controller alone (``PotentialFieldController.commands``) at 300 and 3,000 agents at the
   same density (positions drawn from one Gaussian whose covariance grows with N, so the
   area per agent is fixed; the env cannot start 3,000 agents in the paper's start region)
   with the same planned density (target: 3,000 agents cost <= 12x 300 agents).
3. The wall time of the whole Table I, ``snmm-swarm table-i`` in a subprocess
   (target < 600 s on this 2-core machine); ``--skip-table`` leaves it out.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np

from agents import PotentialFieldPolicy
from planners import PlannedMixture
from swarm_env import forest_v0
from swarm_env.forests import forest_ii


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
    if not args.skip_table:
        wall = table_i()
        rows.append(("Table I, snmm-swarm table-i (6 runs)", wall, "s"))
        rows.append(("  ratio to the 600 s target (target < 1)", wall / 600.0, "x"))
    width = max(len(r[0]) for r in rows)
    print(f"{'measure':<{width}}  {'value':>9}")
    for name, value, unit in rows:
        print(f"{name:<{width}}  {value:>9.2f} {unit}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
