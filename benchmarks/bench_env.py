"""forest_v0 step speed against bare pymunk stepping the same bodies, in the same run.

Usage: ``python benchmarks/bench_env.py [--steps N] [--quick]``.

Three figures, each a ratio to a reference measured in this run:

1. 300 agents on Forest-II with random actions: ``env.step`` (validation, physics,
   observations, rewards, infos) against bare pymunk: the same bodies in the same space
   with each body's velocity set through pymunk's ordinary attribute and the same 20
   sub-steps. Target: at most 3x, and at least 100,000 agent-steps/s.
2. The same with ``reference="snmm-di"`` (the observation then includes the planned
   density's pull).
3. 3,000 agents at the same density (a random forest of 500 trees on a workspace
   sqrt(10) times wider and taller, ``random_forest(..., scale=sqrt(10))``) against the
   300-agent ``env.step``. Target: at most 12x.

Blocks of env steps and bare steps alternate, and each figure is the median block, so that
other load on the machine hits both alike.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from swarm_env import forest_v0, random_forest
from swarm_env.forests import FOREST_II_MIN_GAP, FOREST_II_RADIUS, FOREST_II_SEED


def _actions(env, rng, n_sets):
    sets = []
    for _ in range(n_sets):
        A = rng.uniform(-1, 1, size=(env.n_agents, 2)).astype(np.float32)
        sets.append(dict(zip(env.possible_agents, A, strict=True)))
    return sets


def _time_env(env, actions, steps):
    t0 = time.perf_counter()
    for i in range(steps):
        env.step(actions[i % len(actions)])
    return (time.perf_counter() - t0) / steps


def _time_bare(world, velocities, steps):
    space, bodies, dt, sub = world.space, world.bodies, world._dt, world.substeps
    t0 = time.perf_counter()
    for i in range(steps):
        for body, v in zip(bodies, velocities[i % len(velocities)], strict=True):
            body.velocity = v
        for _ in range(sub):
            space.step(dt)
    return (time.perf_counter() - t0) / steps


def measure(envs, steps, blocks, seed=0):
    """Median seconds per step of env.step and of bare pymunk, for each env.

    The blocks of all envs and their bare references alternate, so that a change in the
    machine's load hits every figure alike.
    """
    setups = []
    for env, n_steps in zip(envs, steps, strict=True):
        rng = np.random.default_rng(seed)
        env.reset(seed=seed)
        actions = _actions(env, rng, 16)
        velocities = []
        for a in actions:  # the env's commands: max_speed * a / max(1, |a|), max_speed = 1
            A = np.stack(list(a.values())).astype(np.float64)
            A /= np.maximum(1.0, np.linalg.norm(A, axis=1, keepdims=True))
            velocities.append([tuple(v) for v in A])
        _time_env(env, actions, 3)  # warm up
        setups.append((env, actions, velocities, n_steps, [], []))
    for _ in range(blocks):
        for env, actions, velocities, n_steps, env_t, bare_t in setups:
            env_t.append(_time_env(env, actions, n_steps))
            bare_t.append(_time_bare(env.world, velocities, n_steps))
    return [(statistics.median(e), statistics.median(b)) for *_, e, b in setups]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50, help="env steps per timed block")
    parser.add_argument("--blocks", type=int, default=7, help="timed blocks per figure")
    parser.add_argument("--quick", action="store_true", help="skip the 3,000-agent run")
    args = parser.parse_args(argv)

    big_steps = 10**9  # no truncation inside the benchmark
    envs = [
        forest_v0.parallel_env(n_agents=300, forest="forest-ii", max_steps=big_steps),
        forest_v0.parallel_env(
            n_agents=300, forest="forest-ii", reference="snmm-di", max_steps=big_steps
        ),
    ]
    steps = [args.steps, args.steps]
    if not args.quick:
        big = random_forest(
            500,
            FOREST_II_RADIUS,
            FOREST_II_SEED,
            min_gap=FOREST_II_MIN_GAP,
            scale=math.sqrt(10.0),
            name="forest-ii-x10",
        )
        envs.append(forest_v0.parallel_env(n_agents=3000, forest=big, max_steps=big_steps))
        steps.append(max(5, args.steps // 10))
    results = measure(envs, steps, args.blocks)
    (e300, b300), (eref, bref) = results[:2]
    rows = [
        ("env.step, 300 agents, Forest-II", e300, 300),
        ("bare pymunk (set velocities + 20 sub-steps)", b300, 300),
        ("env.step, 300 agents, Forest-II, reference snmm-di", eref, 300),
        ("bare pymunk (same bodies as the line above)", bref, 300),
    ]
    e3000 = None
    if not args.quick:
        e3000, b3000 = results[2]
        rows += [
            ("env.step, 3000 agents, same density", e3000, 3000),
            ("bare pymunk, 3000 agents", b3000, 3000),
        ]

    print(f"{'what':52s} {'ms/step':>9s} {'steps/s':>9s} {'agent-steps/s':>14s}")
    for name, sec, n in rows:
        print(f"{name:52s} {sec * 1e3:9.3f} {1 / sec:9.1f} {n / sec:14,.0f}")
    print()
    print(f"env.step / bare pymunk (300 agents):   {e300 / b300:5.2f}x   (target <= 3)")
    print(f"agent-steps/s (300 agents):            {300 / e300:,.0f}   (target >= 100,000)")
    print(f"with reference snmm-di / bare pymunk:  {eref / bref:5.2f}x")
    if e3000 is not None:
        print(f"env.step 3000 / 300 agents:            {e3000 / e300:5.2f}x   (target <= 12)")
        print(f"bare pymunk 3000 / 300 agents:         {b3000 / b300:5.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
