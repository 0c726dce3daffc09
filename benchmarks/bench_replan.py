"""The cost of one re-plan (fit + plan + re-time) against env.step's, same run.

Usage: ``python benchmarks/bench_replan.py [--sizes 300 1000 10000] [--repeats 3] [--json F]``.

For each swarm size n the env is ``forest_v0`` on ``swarm_env.scaled_forest(n)`` (Forest-II
at 300 agents) with the SNMM-DI reference, driven by the paper's controller
(``agents.PotentialFieldPolicy``) for ``--steps`` control periods; the step time is the mean
of ``env.step_arrays`` alone over the last half of them. At that state:

1. **re-plan**: :func:`swarm_env.replanning.replan` from the agents' positions, warm-started
   from the fit made ``--every`` periods earlier (as in an episode), with every position fitted
   and with a subsample of ``SUBSAMPLE``; fit and plan + re-time apart, the median
   over ``--repeats``;
2. **new field**: what the switch costs the following steps: the new plan's pull and target
   distance at the K step indices after it (its normalisers are summed when first used),
   less the same calls once they are cached (which is what an open loop's cached plan costs);
3. **overhead at K**: ``(re-plan + new field over K steps) / (K step)`` for K = 10, 20, 50:
   what re-planning every K periods adds to the average step time.

Timings share the machine with whatever else runs: each is a ratio to the step time of the
same run, and ``uptime``'s load is printed with them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import time

import numpy as np

KS = (10, 20, 50)
SUBSAMPLE = 1000  # positions the subsampled fits see


def _variants():
    from swarm_env.replanning import ReplanConfig

    return {
        "all points": ReplanConfig(),
        "subsample": ReplanConfig(max_fit_points=SUBSAMPLE),
        "subsample, plan grid 0.2 m": ReplanConfig(max_fit_points=SUBSAMPLE, resolution=0.2),
    }


def _field_cost(field, P, ks):
    t0 = time.perf_counter()
    for k in ks:
        here = field.at(P, k)
        here.pull()
        here.outside_distance()
    return time.perf_counter() - t0


def measure(n: int, steps: int, every: int, repeats: int) -> dict:
    """One size's figures (seconds), see the module docstring."""
    from agents import PotentialFieldPolicy
    from swarm_env import forest_v0, scaled_forest
    from swarm_env.replanning import replan
    from swarm_env.scenario import GOAL_REGION_SIGMAS

    variants = _variants()
    forest = scaled_forest(n)
    env = forest_v0.parallel_env(n_agents=n, forest=forest, reference="snmm-di", max_steps=10_000)
    env.reset_arrays(seed=0)
    policy = PotentialFieldPolicy(env)
    step_times, earlier = [], None
    for t in range(1, steps + 1):
        actions = policy.act_arrays()
        t0 = time.perf_counter()
        env.step_arrays(actions)
        if t > steps // 2:
            step_times.append(time.perf_counter() - t0)
        if t == steps - every:
            earlier = np.array(env.positions)
    step = statistics.mean(step_times)
    P = np.array(env.positions)
    kwargs = dict(reference="snmm-di", max_speed=1.0, dt=env.config.control_period)
    kwargs["sigmas"] = GOAL_REGION_SIGMAS
    occupancy, goal = forest.occupancy, forest.goal
    prev = replan(
        earlier, occupancy, goal, forest.start, steps - every, np.random.default_rng(0), **kwargs
    )
    out: dict = {"n_agents": n, "step_s": step, "load": os.getloadavg()[0]}
    for label, config in variants.items():
        config = dataclasses.replace(config, every=every)
        fits, plans, record = [], [], None
        for r in range(repeats):
            record = replan(
                P,
                occupancy,
                goal,
                prev.fitted,
                steps,
                np.random.default_rng(r),
                config=config,
                **kwargs,
            )
            fits.append(record.fit_seconds)
            plans.append(record.plan_seconds)
        # The switch's cost to the steps after it: the new plan's normalisers, first use.
        ks = range(min(max(KS), record.trajectory.means.shape[0]))
        cold = _field_cost(record.field, P, ks)
        warm = _field_cost(record.field, P, ks)
        field_s = max(cold - warm, 0.0) / len(ks)
        replan_s = statistics.median(fits) + statistics.median(plans)
        out[label] = {
            "fitted": record.n_fitted,
            "fit_s": statistics.median(fits),
            "plan_s": statistics.median(plans),
            "warm": record.warm,
            "fit_iterations": int(record.fitted.n_iter_),
            "replan_s": replan_s,
            "field_per_step_s": field_s,
            "overhead": {str(K): (replan_s + K * field_s) / (K * step) for K in KS},
        }
    return out


def table(rows: list[dict]) -> str:
    """The BENCHMARKS.md table of :func:`measure`'s rows."""
    lines = [
        "| agents | re-plan | points fitted | step ms | fit ms | plan + re-time ms | "
        "new field ms/step | re-plan / step | added at K=10 | K=20 | K=50 | load |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        for label, x in r.items():
            if not isinstance(x, dict):
                continue
            o = x["overhead"]
            lines.append(
                f"| {r['n_agents']:,} | {label} | {x['fitted']:,} | {r['step_s'] * 1e3:.1f} | "
                f"{x['fit_s'] * 1e3:.0f} | {x['plan_s'] * 1e3:.0f} | "
                f"{x['field_per_step_s'] * 1e3:.1f} | {x['replan_s'] / r['step_s']:.1f} | "
                f"{o['10']:+.0%} | {o['20']:+.0%} | {o['50']:+.0%} | {r['load']:.1f} |"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[300, 1000, 10_000])
    parser.add_argument("--steps", type=int, default=120, help="control periods before the re-plan")
    parser.add_argument("--every", type=int, default=20, help="periods between two re-plans")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", default=None, help="also write the figures to this file")
    args = parser.parse_args(argv)
    rows = []
    for n in args.sizes:
        rows.append(measure(n, args.steps, args.every, args.repeats))
        print(json.dumps(rows[-1]), flush=True)
    print(table(rows))
    if args.json:
        from snmm_swarm.output import write_atomic

        write_atomic(args.json, lambda path: path.write_text(json.dumps(rows, indent=1)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
