"""navground's ORCA and HL as policies: their cost per step against env.step's and the paper's.

Usage: ``python benchmarks/bench_navground.py [--agents 300 1000 3000 10000] [--steps 20]
[--json PATH]``

On the scaled forests of ``snmm-swarm vlsr`` (``swarm_env.scaled_forest``, seed 0: Forest-II's
densities of trees and agents) with the SNMM-DI plan, each of ORCA, HL and the paper's
controller (:class:`agents.PotentialFieldPolicy`) drives ``--steps`` steps from the same reset
through the array path; the table gives each policy's median seconds per step, its ratio to
``env.step``'s (measured in the same loop, so load hits both alike) and its cost per
agent-step relative to the smallest swarm (1.0 = linear). The navground policy's loop is
Python calling navground's C++ core once per agent with the env's k nearest neighbours and
trees, so it should stay linear where navground's own World (all-pairs neighbour search)
turns quadratic.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from agents import PotentialFieldPolicy
from agents.navground_policy import NavgroundConfig, NavgroundPolicy
from swarm_env import make, scaled_forest


def run(policy_name: str, n_agents: int, steps: int) -> tuple[float, float]:
    """Median seconds per step of the policy and of env.step."""
    env = make(
        "forest_v0",
        n_agents=n_agents,
        forest=scaled_forest(n_agents, seed=0),
        reference="snmm-di",
    )
    obs, _ = env.reset_arrays(seed=0)
    if policy_name == "paper":
        policy = PotentialFieldPolicy(env)
    else:
        policy = NavgroundPolicy(env, NavgroundConfig(behavior=policy_name))
    t_policy, t_env = [], []
    for _ in range(steps):
        a = time.perf_counter()
        actions = policy.act_arrays(obs)
        b = time.perf_counter()
        obs, _, terminated, truncated, _ = env.step_arrays(actions)
        c = time.perf_counter()
        t_policy.append(b - a)
        t_env.append(c - b)
        if terminated or truncated:
            break
    return float(np.median(t_policy)), float(np.median(t_env))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[300, 1000, 3000, 10000])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f}")
    rows = []
    for n in args.agents:
        for name in ("orca", "hl", "paper"):
            policy_s, env_s = run(name, n, args.steps)
            rows.append({"agents": n, "policy": name, "policy_s": policy_s, "env_s": env_s})
            print(
                f"{n:>6} {name:>5}: policy {policy_s * 1e3:8.1f} ms, env.step "
                f"{env_s * 1e3:7.1f} ms, ratio {policy_s / env_s:5.2f}",
                flush=True,
            )
    print("\ncost per agent-step relative to the smallest swarm (1.0 = linear):")
    smallest = min(args.agents)
    for name in ("orca", "hl", "paper"):
        base = next(r for r in rows if r["policy"] == name and r["agents"] == smallest)
        per = base["policy_s"] / smallest
        cells = [
            f"{n}: {r['policy_s'] / n / per:.2f}"
            for n in args.agents
            for r in rows
            if r["policy"] == name and r["agents"] == n
        ]
        print(f"  {name:>5}  " + ", ".join(cells))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
