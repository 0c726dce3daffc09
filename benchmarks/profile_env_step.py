"""Where one env step's time goes: cProfile of ``env.step_arrays`` under random actions.

Usage: ``PYTHONPATH=. python benchmarks/profile_env_step.py [--env forest_residual_v1]
[--agents 100] [--steps 200] [--top 25]``.

The env (any registered id; ``forest_residual_v1`` is registered by :mod:`agents`) is reset
with seed 0, stepped 20 times to warm up, then profiled over ``--steps`` steps of uniform
random actions in [-1, 1] (reset with the next seed when an episode ends). Prints the process
CPU time per step without the profiler, then the ``--top`` functions by cumulative time and
the share of the profiled steps each one took. cProfile's own overhead inflates small Python
calls: read the shares, not the milliseconds.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import time


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="forest_residual_v1")
    parser.add_argument("--agents", type=int, default=100)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--top", type=int, default=25)
    args = parser.parse_args(argv)
    for name in ("agents", "steps", "top"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be at least 1; got {getattr(args, name)}")

    import numpy as np

    import agents  # noqa: F401  (registers forest_residual_v1)
    import swarm_env

    env = swarm_env.make(args.env, n_agents=args.agents)
    rng = np.random.default_rng(0)
    seed = 0
    env.reset_arrays(seed=seed)

    def step() -> None:
        nonlocal seed
        actions = rng.uniform(-1.0, 1.0, size=(args.agents, 2)).astype(np.float32)
        _, _, terminated, truncated, _ = env.step_arrays(actions)
        if terminated or truncated:
            seed += 1
            env.reset_arrays(seed=seed)

    for _ in range(20):
        step()
    t0 = time.process_time()
    for _ in range(args.steps):
        step()
    per_step = (time.process_time() - t0) / args.steps
    profile = cProfile.Profile()
    profile.enable()
    for _ in range(args.steps):
        step()
    profile.disable()
    stats = pstats.Stats(profile, stream=io.StringIO())
    total = max(stats.total_tt, 1e-12)
    print(f"{args.env}, {args.agents} agents: {per_step * 1e3:.2f} ms CPU a step (no profiler)")
    print("| function | share of the profiled steps |")
    print("|---|---|")
    rows = sorted(stats.stats.items(), key=lambda item: item[1][3], reverse=True)
    for (path, line, name), (_, _, _, cumulative, _) in rows[: args.top]:
        here = path.startswith(os.getcwd())
        short = os.path.relpath(path) if here else path.split("/site-packages/")[-1]
        print(f"| {short}:{line}({name}) | {cumulative / total:.0%} |")
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
