"""Env copies in worker processes (swarm_env.vec_workers): the in-process rollout, bit for bit."""

from __future__ import annotations

import functools

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from swarm_env.forest_env import ForestEnv
from swarm_env.vec_env import SwarmVecEnv, make_vec_env
from swarm_env.vec_workers import split_copies

N = 6


def _rollout(vec: SwarmVecEnv, steps: int, seed: int = 7) -> list[np.ndarray]:
    """Observations, rewards, dones and the episode ends' infos of ``steps`` random steps."""
    rng = np.random.default_rng(0)
    vec.seed(seed)
    out = [vec.reset()]
    for _ in range(steps):
        obs, rewards, dones, infos = vec.step(rng.uniform(-1, 1, (vec.num_envs, 2)))
        ends = [
            (i, info["episode"]["r"], info["episode"]["l"], info["terminal_observation"].sum())
            for i, info in enumerate(infos)
            if "episode" in info
        ]
        out += [obs, rewards, dones, np.asarray(ends, dtype=float).ravel()]
        out += [vec.step_info[key] for key in sorted(vec.step_info)]
    return out


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_workers_give_the_in_process_rollout_bit_for_bit(workers):
    config = {"n_agents": N, "forest": "random", "max_steps": 9, "reference": "snmm-di"}
    here = make_vec_env("forest_v1", 3, **config)
    there = make_vec_env("forest_v1", 3, workers=workers, **config)
    try:
        assert there.envs is None and there.workers == workers
        assert there.observation_space == here.observation_space
        a, b = _rollout(here, 20), _rollout(there, 20)  # two episode ends on every copy
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)
        assert there.get_attr("n_agents") == [N] * there.num_envs
        there.set_attr("marker", 5, indices=[N])  # copy 1 only
        assert there.get_attr("marker", indices=[N, 2 * N - 1]) == [5, 5]
        states = there.env_method("state", indices=[0, N])
        np.testing.assert_array_equal(states[0], here.env_method("state", indices=[0])[0])
    finally:
        here.close()
        there.close()


def test_a_refused_argument_is_one_line_before_any_worker_starts():
    with pytest.raises(ValueError, match="n_agents"):
        make_vec_env("forest_v1", 2, workers=2, n_agents=0)


def test_bad_actions_step_no_copy_and_the_workers_stay_usable():
    vec = make_vec_env("forest_v0", 2, workers=2, n_agents=N, max_steps=5)
    try:
        vec.seed(1)
        vec.reset()
        bad = np.zeros((vec.num_envs, 2))
        bad[N + 1] = np.nan
        with pytest.raises(ValueError, match="finite"):
            vec.step(bad)
        assert vec.get_attr("episode")[0].t == 0  # nothing stepped
        vec.step(np.zeros((vec.num_envs, 2)))
        assert [e.t for e in vec.get_attr("episode", indices=[0, N])] == [1, 1]
    finally:
        vec.close()


def test_a_copy_error_in_a_worker_is_its_one_line_and_the_worker_lives():
    vec = make_vec_env("forest_v0", 2, workers=2, n_agents=N)
    try:
        vec.reset()
        with pytest.raises(ValueError, match="action"):
            vec.env_method("step_arrays", np.zeros((N + 1, 2)), indices=[N])
        assert vec.get_attr("n_agents", indices=[N]) == [N]
    finally:
        vec.close()


def test_workers_need_factories():
    with pytest.raises(ValueError, match="factories"):
        SwarmVecEnv([ForestEnv(n_agents=N)], workers=1)
    with pytest.raises(ValueError, match="workers"):
        SwarmVecEnv([functools.partial(ForestEnv, n_agents=N)], workers=-1)


def test_split_copies_is_contiguous_even_and_never_empty():
    for n in range(1, 9):
        for w in range(1, 11):
            groups = split_copies(n, w)
            assert [j for g in groups for j in g] == list(range(n))
            sizes = [len(g) for g in groups]
            assert min(sizes) >= 1 and max(sizes) - min(sizes) <= 1
            assert len(groups) == min(n, w)
