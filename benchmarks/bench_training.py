"""PPO training throughput: swarm_env.vec_env.SwarmVecEnv against the SuperSuit route, same run.

Usage: ``python benchmarks/bench_training.py [--n-agents 300] [--rollouts 3] [--repeats 2]
[--forest forest-ii] [--reference snmm-di] [--shipped] [--quick] [--json PATH]``.

``--shipped`` measures the shipped policy's training settings instead (the README's
``snmm-swarm train`` command): forest_v1 with a random layout per reset, ``n_agents`` split
into copies of 100 agents (``--n-envs``), ``n_steps`` 128, ``batch_size`` 12800, 4 epochs,
2 x 64; the SuperSuit route stacks the same copies with ``concat_vec_envs_v1``.

Both routes train the same stable-baselines3 PPO on forest_v0 with ``n_agents`` agents, one
slot per agent:

- **SwarmVecEnv**: ``SwarmVecEnv([ForestEnv(...)])``, arrays end to end;
- **SuperSuit**: ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1(..., 1,
  num_cpus=0, base_class="stable_baselines3")`` + ``VecMonitor`` (what ``snmm-swarm
  train`` used before issue 9).

PPO settings, identical for both: ``MlpPolicy`` (2 x 64 tanh, SB3's default), ``n_steps``
64 per slot (a rollout is ``64 n_agents`` agent-steps), ``batch_size`` 4800, ``n_epochs`` 4,
learning rate 3e-4, gamma 0.99, CPU, torch's default threads unless ``--torch-threads``.
Episodes last ``max_steps`` 400 control periods.

Each measurement is ``model.learn`` for ``rollouts`` rollouts after one warm-up rollout,
timed by a PPO subclass: **env** is the time inside the VecEnv's ``step`` (and resets),
**policy** is ``collect_rollouts`` minus env (forward passes, tensor conversion, the
rollout buffer, SB3's bootstrap of time limits), **updates** is ``train()``. End to end is
agent-steps divided by (collect_rollouts + train). Measurements of the two routes
alternate ``repeats`` times so that other load on the machine hits both alike; the table
gives the totals over the repeats.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

N_STEPS = 64
BATCH_SIZE = 4800
N_EPOCHS = 4


SHIPPED_N_STEPS = 128
SHIPPED_BATCH_SIZE = 12800
SHIPPED_COPY_AGENTS = 100


def _module(kwargs):
    from importlib import import_module

    return import_module(f"swarm_env.{kwargs.pop('env', 'forest_v0')}")


def _swarm_vec_env(kwargs, seed, copies=1):
    from swarm_env.vec_env import SwarmVecEnv

    kwargs = dict(kwargs)
    module = _module(kwargs)
    vec = SwarmVecEnv([module.parallel_env(**kwargs) for _ in range(copies)])
    vec.seed(seed)
    return vec


def _supersuit_vec_env(kwargs, seed, copies=1):
    import supersuit as ss
    from stable_baselines3.common.vec_env import VecMonitor

    kwargs = dict(kwargs)
    vec = ss.pettingzoo_env_to_vec_env_v1(_module(kwargs).parallel_env(**kwargs))
    vec = ss.concat_vec_envs_v1(vec, copies, num_cpus=0, base_class="stable_baselines3")
    vec.venv.reset(seed=seed)
    return VecMonitor(vec)


ROUTES = {"SwarmVecEnv": _swarm_vec_env, "SuperSuit": _supersuit_vec_env}


class _Clock:
    """Accumulates the seconds spent in a VecEnv's step and reset."""

    def __init__(self, vec):
        self.seconds = 0.0
        step, reset = vec.step, vec.reset

        def timed_step(actions):
            t0 = time.perf_counter()
            out = step(actions)
            self.seconds += time.perf_counter() - t0
            return out

        def timed_reset():
            t0 = time.perf_counter()
            out = reset()
            self.seconds += time.perf_counter() - t0
            return out

        vec.step, vec.reset = timed_step, timed_reset


def _timed_ppo():
    from stable_baselines3 import PPO

    class TimedPPO(PPO):
        rollout_seconds = 0.0
        train_seconds = 0.0

        def collect_rollouts(self, *args, **kwargs):
            t0 = time.perf_counter()
            out = super().collect_rollouts(*args, **kwargs)
            self.rollout_seconds += time.perf_counter() - t0
            return out

        def train(self):
            t0 = time.perf_counter()
            super().train()
            self.train_seconds += time.perf_counter() - t0

    return TimedPPO


def measure(route, env_kwargs, rollouts, seed=0, copies=1, n_steps=N_STEPS, batch=BATCH_SIZE):
    """One training run through ``route``; seconds of env, policy, updates and agent-steps."""
    from stable_baselines3.common.utils import set_random_seed

    vec = ROUTES[route](env_kwargs, seed, copies)
    clock = _Clock(vec)
    set_random_seed(seed)
    model = _timed_ppo()(
        "MlpPolicy",
        vec,
        n_steps=n_steps,
        batch_size=batch,
        n_epochs=N_EPOCHS,
        learning_rate=3e-4,
        gamma=0.99,
        device="cpu",
        verbose=0,
    )
    per_rollout = n_steps * vec.num_envs
    model.learn(total_timesteps=per_rollout)  # warm-up: first reset, torch's first passes
    clock.seconds = model.rollout_seconds = model.train_seconds = 0.0
    model.learn(total_timesteps=rollouts * per_rollout, reset_num_timesteps=False)
    vec.close()
    env = clock.seconds
    return {
        "env": env,
        "policy": model.rollout_seconds - env,
        "updates": model.train_seconds,
        "agent_steps": rollouts * per_rollout,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-agents", type=int, default=300)
    parser.add_argument("--rollouts", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--forest", default="forest-ii")
    parser.add_argument("--reference", default="snmm-di")
    parser.add_argument("--max-steps", type=int, default=400)
    parser.add_argument("--torch-threads", type=int, default=None, help="torch.set_num_threads")
    parser.add_argument("--shipped", action="store_true", help="the shipped policy's settings")
    parser.add_argument("--quick", action="store_true", help="1 rollout, 1 repeat")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.quick:
        args.rollouts, args.repeats = 1, 1
    import torch

    if args.torch_threads is not None:
        torch.set_num_threads(args.torch_threads)
    env_kwargs = {
        "n_agents": args.n_agents,
        "forest": args.forest,
        "reference": None if args.reference == "none" else args.reference,
        "max_steps": args.max_steps,
    }
    shape = {"copies": 1, "n_steps": N_STEPS, "batch": BATCH_SIZE}
    if args.shipped:
        if args.n_agents % SHIPPED_COPY_AGENTS:
            parser.error(f"--shipped needs --n-agents a multiple of {SHIPPED_COPY_AGENTS}")
        copies = args.n_agents // SHIPPED_COPY_AGENTS
        env_kwargs |= {"env": "forest_v1", "forest": "random", "n_agents": SHIPPED_COPY_AGENTS}
        shape = {"copies": copies, "n_steps": SHIPPED_N_STEPS, "batch": SHIPPED_BATCH_SIZE}
        args.forest = f"random layouts (forest_v1, {copies} copies of {SHIPPED_COPY_AGENTS})"
    totals = {r: {"env": 0.0, "policy": 0.0, "updates": 0.0, "agent_steps": 0} for r in ROUTES}
    for _ in range(args.repeats):
        for route in ROUTES:
            for key, value in measure(route, env_kwargs, args.rollouts, **shape).items():
                totals[route][key] += value
    print(
        f"PPO MlpPolicy 2x64, n_steps {shape['n_steps']}, batch {shape['batch']}, "
        f"{N_EPOCHS} epochs; {args.n_agents} agents, {args.forest}, reference {args.reference}; "
        f"{args.rollouts} rollouts x {args.repeats} repeats per route; "
        f"torch threads {torch.get_num_threads()}"
    )
    print(
        "| route | agent-steps/s end to end | env [s] | policy [s] | updates [s] "
        "| env alone [agent-steps/s] |"
    )
    print("|---|---|---|---|---|---|")
    rows = []
    for route, t in totals.items():
        total = t["env"] + t["policy"] + t["updates"]
        row = {
            "route": route,
            "agent_steps_per_second": t["agent_steps"] / total,
            "env_agent_steps_per_second": t["agent_steps"] / t["env"],
            **t,
        }
        rows.append(row)
        print(
            f"| {route} | {row['agent_steps_per_second']:,.0f} | {t['env']:.2f} "
            f"({t['env'] / total:.0%}) | {t['policy']:.2f} ({t['policy'] / total:.0%}) | "
            f"{t['updates']:.2f} ({t['updates'] / total:.0%}) | "
            f"{row['env_agent_steps_per_second']:,.0f} |"
        )
    ratio = rows[0]["agent_steps_per_second"] / rows[1]["agent_steps_per_second"]
    print(f"SwarmVecEnv / SuperSuit end to end: {ratio:.2f}x")
    if args.json is not None:
        args.json.write_text(json.dumps({"settings": vars(args) | {"json": None}, "rows": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
