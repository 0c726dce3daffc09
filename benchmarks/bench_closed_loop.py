"""The average step time of a closed-loop env beside the open loop's, same run.

Usage: ``PYTHONPATH=. python benchmarks/bench_closed_loop.py [--agents 300] [--steps 100]
[--rounds 2] [--every 10 20 50]``.

forest_v0 on Forest-II with SNMM-DI, ``--agents`` agents driven by the paper's controller
(``agents.PotentialFieldPolicy``) for ``--steps`` control periods after a seeded reset; the
time is the process CPU time of ``policy + env.step_arrays`` over the whole run divided by
the steps, so a re-plan's cost (fit, plan, re-time, the new plan's normalisers) is spread
over the steps as in an episode. The envs run in alternation, ``--rounds`` times; the table
gives the median per setting and its ratio to open loop (``replan_every=0``) of the same run.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time


def _run(n_agents: int, steps: int, every: int) -> float:
    import swarm_env
    from agents import PotentialFieldPolicy

    env = swarm_env.make(
        "forest_v0",
        n_agents=n_agents,
        forest="forest-ii",
        reference="snmm-di",
        replan_every=every,
    )
    env.reset_arrays(seed=0)
    policy = PotentialFieldPolicy(env)
    t0 = time.process_time()
    for _ in range(steps):
        env.step_arrays(policy.act_arrays())
    return (time.process_time() - t0) / steps


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", type=int, default=300)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--every", type=int, nargs="+", default=[10, 20, 50])
    args = p.parse_args()
    settings = [0, *args.every]
    times: dict[int, list[float]] = {k: [] for k in settings}
    _run(args.agents, 5, 0)  # the reset plan into the cache, imports warm
    for _ in range(args.rounds):
        for k in settings:
            times[k].append(_run(args.agents, args.steps, k))
    base = statistics.median(times[0])
    print(f"load average {os.getloadavg()[0]:.1f}; {args.agents} agents, {args.steps} steps")
    print("| replan_every | step ms (CPU) | vs open loop | rounds |")
    print("|---|---|---|---|")
    for k in settings:
        m = statistics.median(times[k])
        rounds = ", ".join(f"{1000 * x:.1f}" for x in times[k])
        print(f"| {k} | {1000 * m:.1f} | {m / base:.2f}x | {rounds} |")


if __name__ == "__main__":
    main()
