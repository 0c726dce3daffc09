"""Hash whole episodes step by step, to check that a refactor of the env changes nothing.

Usage: ``python benchmarks/record_episodes.py OUT.json [--compare BEFORE.json] [--steps N]``.

Runs a fixed set of scenarios (forest_v0 and forest_v1, the paper's controller, the shipped
policy, random actions, a 1,000-agent scaled forest) and writes, per scenario, one SHA-256
per step over the observations, rewards, positions, terminations, truncations and infos
(every info key but ``cost``, which the scenario seam adds), plus one over the whole
episode. ``--compare`` loads an earlier file and names the first step at which each scenario
differs. Bit-identity holds on one machine (one BLAS kernel); across machines compare
within a tolerance (``tests/test_recorded_episodes.py``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

import swarm_env
from swarm_env import scaled_forest

#: Info keys left out of the hash (added by the scenario seam, absent before it).
IGNORED_INFO = ("cost",)


def _digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _info_arrays(infos: dict[str, dict[str, Any]], agents: list[str]) -> list[np.ndarray]:
    if not agents:
        return []
    keys = sorted(k for k in infos[agents[0]] if k not in IGNORED_INFO)
    return [np.array([infos[a][k] for a in agents]) for k in keys] + [
        np.frombuffer(",".join(keys).encode(), dtype=np.uint8)
    ]


def _dict_step_digest(env, obs, rewards, term, trunc, infos) -> str:
    agents = list(env.possible_agents)
    live = [a for a in agents if a in obs]
    parts = [np.stack([obs[a] for a in live])] if live else []
    if rewards is not None:
        parts.append(np.array([rewards[a] for a in live], dtype=np.float64))
        parts.append(np.array([term[a] for a in live] + [trunc[a] for a in live]))
    parts.append(env.positions)
    parts += _info_arrays(infos, live)
    return _digest(*parts)


def _array_step_digest(env, obs, rewards, term, trunc, info) -> str:
    parts = [obs, env.positions]
    if rewards is not None:
        parts += [rewards, np.array([term, trunc])]
    parts += [info[k] for k in sorted(info) if k not in IGNORED_INFO]
    parts.append(np.frombuffer(",".join(sorted(set(info) - set(IGNORED_INFO))).encode(), np.uint8))
    return _digest(*parts)


def _run_dict(env, act: Callable[[Any], dict], seed: int, steps: int) -> list[str]:
    obs, infos = env.reset(seed=seed)
    out = [_dict_step_digest(env, obs, None, None, None, infos)]
    for _ in range(steps):
        if not env.agents:
            break
        obs, rewards, term, trunc, infos = env.step(act(obs))
        out.append(_dict_step_digest(env, obs, rewards, term, trunc, infos))
    return out


def _run_arrays(env, act: Callable[[Any], np.ndarray], seed: int, steps: int) -> list[str]:
    obs, info = env.reset_arrays(seed=seed)
    out = [_array_step_digest(env, obs, None, None, None, info)]
    for _ in range(steps):
        obs, rewards, term, trunc, info = env.step_arrays(act(obs))
        out.append(_array_step_digest(env, obs, rewards, term, trunc, info))
        if term or trunc:
            break
    return out


def _random_dict(env, seed):
    rng = np.random.default_rng(seed)

    def act(obs):
        return {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}

    return act


def _random_arrays(env, seed):
    rng = np.random.default_rng(seed)
    return lambda obs: rng.uniform(-1, 1, (env.n_agents, 2)).astype(np.float32)


def _paper(env):
    from agents import PotentialFieldPolicy

    env.reset(seed=0)  # the policy reads the reset env at construction
    return PotentialFieldPolicy(env)


def _pretrained(env):
    from agents import load_policy

    return load_policy("pretrained", env)


def scenarios(steps: int) -> dict[str, Callable[[], list[str]]]:
    """The recorded scenarios, each a thunk returning its per-step digests."""

    def v0_forest_i_paper():
        env = swarm_env.make("forest_v0", n_agents=100, reference="snmm-di", max_steps=steps)
        return _run_dict(env, _paper(env), 0, steps)

    def v0_forest_ii_learned_random():
        env = swarm_env.make(
            "forest_v0", n_agents=60, forest="forest-ii", reference="snmm-di",
            start="learned", max_steps=steps,
        )  # fmt: skip
        return _run_dict(env, _random_dict(env, 1), 1, steps)

    def v0_no_reference_random():
        env = swarm_env.make("forest_v0", n_agents=80, forest="forest-ii", max_steps=steps)
        return _run_dict(env, _random_dict(env, 2), 2, steps)

    def v0_scaled_1000_random():
        env = swarm_env.make(
            "forest_v0", n_agents=1000, forest=scaled_forest(1000), max_steps=steps // 2
        )
        return _run_arrays(env, _random_arrays(env, 3), 3, steps // 2)

    def v1_random_layouts_random():
        env = swarm_env.make("forest_v1", n_agents=60, max_steps=steps // 3)
        out = []
        for episode in range(3):  # a layout per reset
            out += _run_dict(env, _random_dict(env, 10 + episode), 10 + episode, steps // 3)
        return out

    def v1_random_layout_pretrained():
        env = swarm_env.make("forest_v1", n_agents=100, max_steps=steps)
        env.reset(seed=4)
        return _run_dict(env, _pretrained(env), 4, steps)

    def v1_forest_i_arrays_clearance():
        env = swarm_env.make(
            "forest_v1", n_agents=50, forest="forest-i", max_steps=steps,
            reward_weights=swarm_env.RewardWeights(clearance=0.2),
        )  # fmt: skip
        return _run_arrays(env, _random_arrays(env, 5), 5, steps)

    return {f.__name__: f for f in (
        v0_forest_i_paper, v0_forest_ii_learned_random, v0_no_reference_random,
        v0_scaled_1000_random, v1_random_layouts_random, v1_random_layout_pretrained,
        v1_forest_i_arrays_clearance,
    )}  # fmt: skip


def record(steps: int) -> dict[str, Any]:
    """Every scenario's per-step digests and the digest of the whole episode."""
    result = {}
    for name, run in scenarios(steps).items():
        t0 = time.perf_counter()
        digests = run()
        whole = hashlib.sha256("".join(digests).encode()).hexdigest()
        result[name] = {"steps": len(digests) - 1, "episode": whole, "per_step": digests}
        print(f"{name}: {len(digests) - 1} steps, {time.perf_counter() - t0:.1f} s, {whole[:16]}")
    return result


def compare(before: dict[str, Any], after: dict[str, Any]) -> list[str]:
    """One line per scenario that differs, naming its first differing step."""
    lines = []
    for name in sorted(set(before) | set(after)):
        if name not in before or name not in after:
            lines.append(f"{name}: only in one file")
            continue
        b, a = before[name]["per_step"], after[name]["per_step"]
        first = next((i for i, (x, y) in enumerate(zip(b, a, strict=False)) if x != y), None)
        if first is None and len(a) != len(b):
            first = min(len(a), len(b))
        if first is not None:
            lines.append(f"{name}: differs from step {first} on")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("out", help="the JSON file to write")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--compare", help="an earlier JSON file to compare with")
    args = parser.parse_args(argv)
    result = {"steps": args.steps, "scenarios": record(args.steps)}
    from snmm_swarm.output import write_atomic

    text = json.dumps(result, indent=1)
    write_atomic(args.out, lambda tmp: tmp.write_text(text))
    if args.compare:
        with open(args.compare) as f:
            before = json.load(f)
        lines = compare(before["scenarios"], result["scenarios"])
        print("\n".join(lines) if lines else f"all {len(result['scenarios'])} scenarios equal")
        return 1 if lines else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
