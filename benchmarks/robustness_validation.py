"""Disturbance strengths and closed-loop settings tried on the VALIDATION layouts only.

Usage: ``PYTHONPATH=. python benchmarks/robustness_validation.py --json OUT [--workers 2]
[--layouts 12] [--wind 0.5 0.7 0.85] [--failures 0.3 0.6] [--closed | --closed-only]``.

Runs :func:`agents.robustness.robustness_episode` on the cases of
:data:`agents.robustness.ROBUSTNESS_VALIDATION` (training-seed layouts, episode seed 7;
never the held-out layouts of forest-robustness-v1) for the paper's controller, open loop
and (with ``--closed``) re-planning every 20 periods, and prints per (disturbance,
strength, controller) the success rate, median agent contacts, mean safety rate and mean
fraction of working agents in the goal. This is how :data:`agents.robustness.STRENGTHS`'s
wind was chosen (BENCHMARKS.md).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def _one(job):
    from agents.robustness import robustness_episode

    case, seed, controller = job
    return robustness_episode(case, seed, controller)


def main(argv=None) -> int:
    from agents.robustness import CONTROLLERS, ROBUSTNESS_VALIDATION, RobustnessCase

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", required=True)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--layouts", type=int, default=12)
    p.add_argument("--wind", type=float, nargs="*", default=[])
    p.add_argument("--failures", type=float, nargs="*", default=[])
    p.add_argument("--goal-shift", type=float, nargs="*", default=[])
    p.add_argument("--closed", action="store_true", help="also the closed loop")
    p.add_argument("--closed-only", action="store_true", help="the closed loop alone")
    args = p.parse_args(argv)
    layouts = []
    for case in ROBUSTNESS_VALIDATION.cases:
        if case.layout not in layouts:
            layouts.append(case.layout)
    layouts = layouts[: args.layouts]
    controllers = [CONTROLLERS[0]] + ([CONTROLLERS[1]] if args.closed else [])
    if args.closed_only:
        controllers = [CONTROLLERS[1]]
    jobs = [
        (RobustnessCase(layout, name, strength), seed, controller)
        for name, strengths in (
            ("wind", args.wind),
            ("failures", args.failures),
            ("goal_shift", args.goal_shift),
        )
        for strength in strengths
        for layout in layouts
        for seed in ROBUSTNESS_VALIDATION.episode_seeds
        for controller in controllers
    ]
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=args.workers, mp_context=context) as pool:
        rows = list(pool.map(_one, jobs))
    for row in rows:
        row["suite"] = ROBUSTNESS_VALIDATION.name
    from snmm_swarm.output import write_atomic

    write_atomic(args.json, lambda path: path.write_text(json.dumps(rows, indent=1)))
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["disturbance"], r["strength"], r["controller"]), []).append(r)
    print(
        "| disturbance | strength | controller | episodes | success | agent contacts (median) "
        "| safety rate | working in goal | final W2 |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for (name, strength, label), g in groups.items():
        print(
            f"| {name} | {strength:g} | {label} | {len(g)} | "
            f"{np.mean([r['success'] for r in g]):.2f} | "
            f"{np.median([r['agent_contacts'] for r in g]):.0f} | "
            f"{np.mean([r['safety_rate'] for r in g]):.2f} | "
            f"{np.mean([r['working_in_goal'] for r in g]):.2f} | "
            f"{np.mean([r['final_w2'] for r in g]):.2f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
