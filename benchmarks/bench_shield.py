"""The safety shield (swarm_env.shield): its cost per step, and what it does to episodes.

Usage::

    python benchmarks/bench_shield.py cost [--steps N]
    python benchmarks/bench_shield.py episodes --suite held-out|validation [--layouts 9,16,19]
        [--policies baseline,pretrained] [--margin M] [--agent-margin M] [--gain G]
        [--max-steps N] [--which both|on|off] [--out rows.jsonl]

``cost``: 300 agents on Forest-II and 10,000 on ``swarm_env.scaled_forest(10000)``, random
commands: ``env.step_arrays`` and the shield (``agents.shielded.shield_env_actions``: the
constraints from ``env.sensing()`` and the exact projection) timed in alternating blocks,
each figure the median block of CPU time in this thread (``time.thread_time``: what the
call computes, not the time it waits for a core on a loaded machine), reported as a ratio to
env.step of the same run. Beside it,
the same constraint sets solved by Dykstra's cyclic projections (the iterative alternative,
vectorised) for a few sweep counts: time and the largest distance from the exact answer.

``episodes``: one episode (the suite's first episode seed) per layout and policy, with and
without the shield: steps, success, tree contacts, agent contacts (agent-steps), final W2,
and the share of agent-steps whose command the shield changed. Layout indices are into
``agents.benchmark.SUITE`` (held-out: only to judge) or ``VALIDATION_SUITE`` (to tune
margin and gain). One row per episode is printed and appended to ``--out`` as JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time

import numpy as np

from agents.shielded import Shielded, shield_env_actions
from swarm_env import forest_v0, scaled_forest
from swarm_env.shield import ShieldConfig, shield_velocities


def _env(n_agents: int, forest):
    env = forest_v0.parallel_env(n_agents=n_agents, forest=forest, max_steps=100_000)
    env.reset_arrays(seed=0)
    return env


def _dykstra(u, a, b, V, sweeps):
    """Dykstra's cyclic projections onto the half-planes and the disc, all rows at once."""
    n, K = b.shape
    x = u.copy()
    p = np.zeros((n, K + 1, 2))
    finite = np.isfinite(b)
    bf = np.where(finite, b, -1e9)
    for _ in range(sweeps):
        for k in range(K + 1):
            y = x + p[:, k]
            if k < K:
                excess = np.maximum(bf[:, k] - np.sum(a[:, k] * y, axis=1), 0.0)
                z = y + excess[:, None] * a[:, k]
            else:
                norm = np.sqrt(np.sum(y * y, axis=1))
                z = y * np.minimum(1.0, V / np.maximum(norm, 1e-300))[:, None]
            p[:, k] = y - z
            x = z
    return x


def cost(steps: int, blocks: int) -> None:
    cases = [(300, "forest-ii"), (10_000, scaled_forest(10_000))]
    config = ShieldConfig()
    for n, forest in cases:
        env = _env(n, forest)
        rng = np.random.default_rng(1)
        t_env, t_shield, changed = [], [], []
        for _ in range(blocks):
            A = rng.uniform(-1, 1, size=(steps, n, 2)).astype(np.float32)
            t0 = time.thread_time()
            for i in range(steps):
                env.step_arrays(A[i])
            t_env.append((time.thread_time() - t0) / steps)
            t0 = time.thread_time()
            for i in range(steps):
                _, c = shield_env_actions(env, A[i], config)
            t_shield.append((time.thread_time() - t0) / steps)
            changed.append(c.mean())
        e, s = statistics.median(t_env), statistics.median(t_shield)
        print(
            f"{n:>6} agents: env.step {e * 1e3:8.2f} ms, shield {s * 1e3:7.2f} ms "
            f"({s / e:.3f}x env.step), commands changed {np.mean(changed):.1%}"
        )
        _compare_dykstra(env, rng.uniform(-1, 1, size=(n, 2)), config)


def _compare_dykstra(env, commands, config) -> None:
    from swarm_env import shield as core

    cfg = env.config
    u = commands * cfg.max_speed / np.maximum(1.0, np.linalg.norm(commands, axis=1))[:, None]
    sensed = env.sensing()
    X, Vn = env.positions, env.velocities
    parts = [
        core.tree_constraints(
            sensed, cfg.agent_radius, cfg.control_period, config.margin, config.gain, 2
        ),
        core.wall_constraints(
            X, env.forest.bounds, cfg.agent_radius, cfg.control_period, config.margin, config.gain
        ),
        core.agent_constraints(
            X,
            Vn,
            sensed,
            cfg.agent_radius,
            cfg.control_period,
            config.agent_margin,
            config.gain,
            2,
        ),
    ]
    a = np.concatenate([p[0] for p in parts], axis=1)
    b = np.concatenate([p[1] for p in parts], axis=1)
    t0 = time.thread_time()
    exact, feasible = core.project(u, a, b, cfg.max_speed)
    t_exact = time.thread_time() - t0
    check, _ = shield_velocities(
        u,
        X,
        Vn,
        sensed,
        env.forest.bounds,
        agent_radius=cfg.agent_radius,
        control_period=cfg.control_period,
        max_speed=cfg.max_speed,
        config=config,
    )
    assert np.array_equal(check, exact)
    rows = feasible  # Dykstra's answer is the projection only where the set is not empty
    for sweeps in (5, 20, 100):
        t0 = time.thread_time()
        d = _dykstra(u, a, b, cfg.max_speed, sweeps)
        t_d = time.thread_time() - t0
        err = np.abs(d[rows] - exact[rows]).max()
        print(
            f"        Dykstra {sweeps:>3} sweeps: {t_d * 1e3:8.2f} ms against exact "
            f"{t_exact * 1e3:.2f} ms, largest error {err:.2e} m/s (feasible rows)"
        )


def episodes(args) -> None:
    from agents.benchmark import EPISODE_SEEDS, SUITE, VALIDATION_SUITE, _make_env
    from agents.evaluation import make_policy, run_episode

    suite = SUITE if args.suite == "held-out" else VALIDATION_SUITE
    seed = suite.episode_seeds[0] if args.suite == "validation" else EPISODE_SEEDS[0]
    config = ShieldConfig(margin=args.margin, agent_margin=args.agent_margin, gain=args.gain)
    for index in (int(i) for i in args.layouts.split(",")):
        layout = suite.layouts[index]
        for name in args.policies.split(","):
            for on in {"both": (False, True), "on": (True,), "off": (False,)}[args.which]:
                env = _make_env(layout.build(), args.n_agents, args.max_steps)
                env.reset(seed=seed)
                policy = make_policy(name, env, seed)
                if on:
                    policy = _Counting(Shielded(policy, env, config))
                t0 = time.perf_counter()
                row, _ = run_episode(env, name, seed, policy=policy, verbose=False)
                row = {
                    "suite": suite.name,
                    "layout": index,
                    "forest": row["forest"],
                    "policy": name,
                    "shield": dataclasses.asdict(config) if on else None,
                    "n_agents": args.n_agents,
                    "episode_steps": row["episode_steps"],
                    "success": row["success"],
                    "tree_contacts": row["tree_contacts"],
                    "agent_contacts": row["agent_contacts"],
                    "final_w2": round(row["final_distance"], 4),
                    "changed_share": None if not on else round(policy.share(), 4),
                    "seconds": round(time.perf_counter() - t0, 1),
                }
                env.close()
                print(json.dumps(row), flush=True)
                if args.out:
                    with open(args.out, "a") as f:
                        f.write(json.dumps(row) + "\n")


class _Counting:
    """A shielded policy that counts the agent-steps whose command the shield changed."""

    def __init__(self, shielded: Shielded) -> None:
        self.shielded = shielded
        self.changed = self.total = 0

    def __call__(self, observations):
        out = self.shielded(observations)
        self.changed += int(self.shielded.last_changed.sum())
        self.total += len(out)
        return out

    def share(self) -> float:
        return self.changed / max(self.total, 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="what", required=True)
    c = sub.add_parser("cost")
    c.add_argument("--steps", type=int, default=10)
    c.add_argument("--blocks", type=int, default=5)
    e = sub.add_parser("episodes")
    e.add_argument("--suite", choices=("held-out", "validation"), required=True)
    e.add_argument("--layouts", default="9,16,19")
    e.add_argument("--policies", default="baseline,pretrained")
    e.add_argument("--n-agents", type=int, default=300)
    e.add_argument("--margin", type=float, default=ShieldConfig.margin)
    e.add_argument("--agent-margin", type=float, default=ShieldConfig.agent_margin)
    e.add_argument("--gain", type=float, default=ShieldConfig.gain)
    e.add_argument("--max-steps", type=int, default=1000)
    e.add_argument("--out", default=None)
    e.add_argument("--which", choices=("both", "on", "off"), default="both")
    args = parser.parse_args()
    if args.what == "cost":
        cost(args.steps, args.blocks)
    else:
        episodes(args)


if __name__ == "__main__":
    main()
