"""forest_v1's reset with a new random layout against a reset on a fixed one, same run.

Usage: ``python benchmarks/bench_reset.py [--n-agents 100] [--resets 20] [--quick]``.

A reset of ``forest_v1.parallel_env(forest="random")`` draws a training layout from the env's
generator, builds it (trees, tree index, pymunk space), plans the SNMM-DI reference for it
and re-times it, then samples the agents. Three figures, each against a reference measured
in this run:

1. **random layout** reset with ``reference="snmm-di"``, in seconds and in env steps (the
   same env's mean ``step`` time with random actions);
2. **fixed layout** reset (Forest-II: the plan comes from the cache after the first reset);
3. **SNMM-APF** on a fixed layout: the first reset (the plan) against later ones (cached).

Blocks of the measured resets alternate with the references so that other load on the
machine hits both alike; each figure is the median over its resets.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from swarm_env import forest_v1


def _reset_times(env, seeds):
    times = []
    for seed in seeds:
        t0 = time.perf_counter()
        env.reset(seed=int(seed))
        times.append(time.perf_counter() - t0)
    return times


def _step_time(env, steps, rng):
    env.reset(seed=0)
    total = 0.0
    for _ in range(steps):
        actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        t0 = time.perf_counter()
        env.step(actions)
        total += time.perf_counter() - t0
    return total / steps


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-agents", type=int, default=100)
    parser.add_argument("--resets", type=int, default=20)
    parser.add_argument("--quick", action="store_true", help="4 resets")
    args = parser.parse_args(argv)
    if args.quick:
        args.resets = 4
    from swarm_env.reference import clear_cache

    n = args.n_agents
    random_env = forest_v1.parallel_env(n_agents=n, forest="random", reference="snmm-di")
    fixed_env = forest_v1.parallel_env(n_agents=n, forest="forest-ii", reference="snmm-di")
    apf_env = forest_v1.parallel_env(n_agents=n, forest="forest-ii", reference="snmm-apf")
    rng = np.random.default_rng(0)
    random_times, fixed_times = [], []
    fixed_env.reset(seed=0)  # the plan enters the cache
    for block in range(args.resets):
        random_times += _reset_times(random_env, [1000 + block])
        fixed_times += _reset_times(fixed_env, [2000 + block])
    step = _step_time(fixed_env, 50, rng)
    clear_cache()
    apf_first = _reset_times(apf_env, [0])[0]
    apf_cached = statistics.median(_reset_times(apf_env, range(1, 1 + max(3, args.resets // 4))))
    med_random = statistics.median(random_times)
    med_fixed = statistics.median(fixed_times)
    print(
        f"forest_v1 reset, {n} agents; medians over {args.resets} resets; step {step * 1e3:.1f} ms"
    )
    print("| reset | seconds | env steps | ratio |")
    print("|---|---|---|---|")
    print(
        f"| random layout, SNMM-DI | {med_random:.3f} | {med_random / step:.1f} | "
        f"{med_random / med_fixed:.2f}x fixed |"
    )
    print(
        f"| fixed layout (Forest-II), SNMM-DI, cached plan | {med_fixed:.3f} | "
        f"{med_fixed / step:.1f} | 1 |"
    )
    print(
        f"| fixed layout, SNMM-APF, first (plans) | {apf_first:.3f} | {apf_first / step:.1f} | "
        f"{apf_first / apf_cached:.1f}x cached |"
    )
    print(
        f"| fixed layout, SNMM-APF, cached plan | {apf_cached:.3f} | {apf_cached / step:.1f} | "
        f"{apf_cached / med_fixed:.2f}x SNMM-DI cached |"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
