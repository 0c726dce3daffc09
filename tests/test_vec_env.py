"""SwarmVecEnv (swarm_env.vec_env) and ForestEnv's array step, checked against the dict env."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from swarm_env.forest_env import ForestEnv
from swarm_env.vec_env import SwarmVecEnv, make_vec_env

N = 5  # agents per copy: every copy then has the same observation space


def _env(**kwargs) -> ForestEnv:
    kwargs.setdefault("n_agents", N)
    return ForestEnv(**kwargs)


def _actions(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32)


# -- ForestEnv.step_arrays ------------------------------------------------------------------


def test_step_arrays_is_the_dict_step_bit_for_bit():
    a, b = _env(max_steps=6), _env(max_steps=6)
    obs_d, info_d = a.reset(seed=4)
    obs_a, info_a = b.reset_arrays(seed=4)
    np.testing.assert_array_equal(np.stack([obs_d[x] for x in a.possible_agents]), obs_a)
    assert [info_d[x]["path_length"] for x in a.possible_agents] == info_a["path_length"].tolist()
    rng = np.random.default_rng(0)
    for _ in range(6):
        act = _actions(rng, N)
        o, r, te, tr, inf = a.step({x: act[i] for i, x in enumerate(a.possible_agents)})
        o2, r2, te2, tr2, inf2 = b.step_arrays(act)
        np.testing.assert_array_equal(np.stack([o[x] for x in a.possible_agents]), o2)
        assert [r[x] for x in a.possible_agents] == r2.tolist()
        assert set(te.values()) == {te2} and set(tr.values()) == {tr2}
        for key in ("tree_contacts", "agent_contacts", "path_length", "in_goal"):
            assert [inf[x][key] for x in a.possible_agents] == inf2[key].tolist()
        assert r2.shape == (N,) and o2.shape == (N, a.observation_space("agent_0").shape[0])
    assert tr2 and not te2 and a.agents == [] and b.agents == []
    with pytest.raises(ValueError, match="ended"):
        b.step_arrays(act)


@pytest.mark.parametrize(
    "bad",
    [
        np.full((N, 2), np.nan),
        np.zeros((N + 1, 2)),
        np.zeros((N, 3)),
        np.zeros((N, 2), dtype=bool),
        [["a", "b"]] * N,
    ],
)
def test_step_arrays_refuses_bad_actions_and_leaves_the_env_unchanged(bad):
    env = _env()
    env.reset_arrays(seed=1)
    before = env.positions.copy()
    with pytest.raises(ValueError, match="actions"):
        env.step_arrays(bad)
    assert env.t == 0
    np.testing.assert_array_equal(env.positions, before)


# -- the VecEnv ------------------------------------------------------------------------------


def test_time_limit_truncates_every_slot_with_the_episodes_infos():
    """Copy 0 ends at step 3, copy 1 at 5; compared with dict envs stepped alongside."""
    limits = (3, 5)
    vec = SwarmVecEnv([_env(max_steps=m) for m in limits])
    refs = [_env(max_steps=m) for m in limits]
    vec.seed(10)
    obs = vec.reset()
    for j, ref in enumerate(refs):
        o, _ = ref.reset(seed=10 + j)
        np.testing.assert_array_equal(obs[j * N : (j + 1) * N], np.stack(list(o.values())))
    assert vec.reset_infos[0]["path_length"] == 0.0
    rng = np.random.default_rng(2)
    returns = np.zeros(2 * N)
    for t in range(1, 6):
        act = _actions(rng, 2 * N)
        obs, rew, done, infos = vec.step(act)
        assert len(infos) == 2 * N and rew.dtype == np.float32
        for j, ref in enumerate(refs):
            slots = range(j * N, (j + 1) * N)
            o, r, te, tr, inf = ref.step(
                {a: act[j * N + i] for i, a in enumerate(ref.possible_agents)}
            )
            returns[j * N : (j + 1) * N] += [r[a] for a in ref.possible_agents]
            ends = t == limits[j]
            assert done[list(slots)].tolist() == [ends] * N
            if not ends:
                assert all("terminal_observation" not in infos[i] for i in slots)
                continue
            assert all(tr.values()) and not any(te.values())
            fresh, _ = ref.reset()  # the copy's stream continues, unseeded
            for i, a in zip(slots, ref.possible_agents, strict=True):
                assert infos[i]["TimeLimit.truncated"] is True
                assert infos[i]["is_success"] is False
                np.testing.assert_array_equal(infos[i]["terminal_observation"], o[a])
                np.testing.assert_array_equal(obs[i], fresh[a])
                for key in ("path_length", "tree_contacts", "agent_contacts", "in_goal"):
                    assert infos[i][key] == inf[a][key]
                assert infos[i]["path_length"] > 0.0  # the episode's, not the reset's 0
                assert infos[i]["episode"]["l"] == limits[j]
                assert infos[i]["episode"]["r"] == round(float(returns[i]), 6)
                assert vec.reset_infos[i]["path_length"] == 0.0
            returns[list(slots)] = 0.0


def test_success_is_not_truncated_even_at_the_time_limit():
    # success_fraction 0: the swarm succeeds on the first step, which is also the limit.
    vec = SwarmVecEnv([_env(max_steps=1, success_fraction=0.0), _env(max_steps=1)])
    vec.seed(0)
    vec.reset()
    _, _, done, infos = vec.step(np.zeros((2 * N, 2), np.float32))
    assert done.all()
    assert [info["TimeLimit.truncated"] for info in infos] == [False] * N + [True] * N
    assert [info["is_success"] for info in infos] == [True] * N + [False] * N
    assert all(info["terminal_observation"].shape == vec.observation_space.shape for info in infos)


def _bootstraps(envs, n_steps: int, rollouts: int) -> int:
    """How often PPO's collect_rollouts bootstraps a terminal value (batch-1 value calls)."""
    from stable_baselines3 import PPO

    vec = SwarmVecEnv(envs)
    model = PPO("MlpPolicy", vec, n_steps=n_steps, batch_size=vec.num_envs * n_steps, seed=0)
    calls = []
    predict = model.policy.predict_values

    def counting(obs):
        calls.append(obs.shape[0])
        return predict(obs)

    model.policy.predict_values = counting
    model.learn(total_timesteps=rollouts * n_steps * vec.num_envs)
    assert model.num_timesteps == rollouts * n_steps * vec.num_envs
    return sum(1 for c in calls if c == 1)


def test_sb3_bootstraps_every_truncated_slot_and_no_success():
    # 3 rollouts of 8 steps = 24 steps: copy 0 (limit 5) ends 4 times, copy 1 (limit 7) 3
    # times, 5 slots each; the success copy ends every step and never bootstraps.
    assert _bootstraps([_env(max_steps=5), _env(max_steps=7)], 8, 3) == (4 + 3) * N
    assert _bootstraps([_env(max_steps=5, success_fraction=0.0)], 8, 3) == 0


def test_ep_info_buffer_without_vec_monitor():
    from stable_baselines3 import PPO

    vec = SwarmVecEnv([_env(max_steps=4)])
    model = PPO("MlpPolicy", vec, n_steps=8, batch_size=8 * N, seed=0)
    model.learn(total_timesteps=8 * N)
    assert len(model.ep_info_buffer) == 2 * N
    assert {info["l"] for info in model.ep_info_buffer} == {4}


ROLLOUT = """
import hashlib, numpy as np
from swarm_env.forest_env import ForestEnv
from swarm_env.vec_env import SwarmVecEnv, make_vec_env
vec = SwarmVecEnv([lambda: ForestEnv(n_agents=5, max_steps=3) for _ in range(2)])
vec.seed(7)
h = hashlib.sha256(vec.reset().tobytes())
rng = np.random.default_rng(1)
for _ in range(8):
    o, r, d, infos = vec.step(rng.uniform(-1, 1, (10, 2)).astype(np.float32))
    for a in (o, r, d):
        h.update(a.tobytes())
    for info in infos:
        if "terminal_observation" in info:
            h.update(info["terminal_observation"].tobytes())
print(h.hexdigest())
"""


def _rollout_here() -> str:
    ns: dict = {}
    exec(
        compile(ROLLOUT.replace("print(h.hexdigest())", "digest = h.hexdigest()"), "r", "exec"), ns
    )
    return ns["digest"]


def test_same_seed_same_rollout_bit_for_bit():
    assert _rollout_here() == _rollout_here()


@pytest.mark.slow
def test_same_seed_same_rollout_bit_for_bit_across_processes():
    other = subprocess.run(
        [sys.executable, "-c", ROLLOUT], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert len(other) == 64
    assert _rollout_here() == other


def test_copy_j_resets_with_seed_plus_j_and_seeds_are_used_once():
    vec = SwarmVecEnv([_env, _env, _env])
    assert vec.seed(20)[::N] == [20, 21, 22]
    first = vec.reset()
    for j in range(3):
        ref, _ = _env().reset_arrays(seed=20 + j)
        np.testing.assert_array_equal(first[j * N : (j + 1) * N], ref)
    assert vec._seeds == [None] * 3 * N
    assert not np.array_equal(vec.reset(), first)  # no seed: each stream continues


def test_attributes_and_methods_map_slots_to_copies():
    envs = [_env(max_steps=3), _env(max_steps=4)]
    vec = SwarmVecEnv(envs)
    assert vec.num_envs == 2 * N and vec.offsets.tolist() == [0, N, 2 * N]
    assert vec.get_attr("n_agents", [0, N]) == [N, N]
    vec.set_attr("marker", 1, indices=range(N))
    assert getattr(envs[0], "marker", None) == 1 and not hasattr(envs[1], "marker")
    vec.reset()
    calls = vec.env_method("state", indices=[0, 1, N])
    np.testing.assert_array_equal(calls[0], envs[0].state())
    assert calls[0] is calls[1] and calls[2] is not calls[0]
    assert vec.env_is_wrapped(object, indices=[0, 1]) == [False, False]


def test_refuses_mismatched_or_repeated_copies():
    env = _env()
    with pytest.raises(ValueError, match="twice"):
        SwarmVecEnv([env, env])
    with pytest.raises(ValueError, match="observation space"):
        SwarmVecEnv([_env(), _env(n_agents=3)])
    with pytest.raises(ValueError, match="at least one"):
        SwarmVecEnv([])
    vec = SwarmVecEnv([_env()])
    vec.reset()
    with pytest.raises(ValueError, match="one row per slot"):
        vec.step(np.zeros((N + 1, 2), np.float32))


def test_bad_actions_step_no_copy():
    envs = [_env(), _env()]
    vec = SwarmVecEnv(envs)
    vec.reset()
    before = [env.positions.copy() for env in envs]
    bad = np.zeros((2 * N, 2), np.float32)
    bad[-1, 0] = np.nan  # only the last copy's actions are bad
    with pytest.raises(ValueError, match="finite"):
        vec.step(bad)
    assert [env.t for env in envs] == [0, 0]
    for env, P in zip(envs, before, strict=True):
        np.testing.assert_array_equal(env.positions, P)


def test_render_gives_one_frame_per_copy_tiled():
    vec = SwarmVecEnv([_env(render_mode="rgb_array"), _env(render_mode="rgb_array")])
    vec.reset()
    frames = vec.get_images()
    assert len(frames) == 2 and frames[0].ndim == 3
    tiled = vec.render()  # stable-baselines3 tiles 2 frames as 2 rows of 1
    H, W, _ = frames[0].shape
    assert tiled.shape == (2 * H, W, 3)
    vec.close()


# -- make_vec_env: the copies of a registered env, by id -------------------------------------


def test_make_vec_env_stacks_the_registered_envs_copies():
    from swarm_env.forest_env_v1 import ForestEnvV1

    vec = make_vec_env("forest_v1", 2, n_agents=N, forest="forest-ii", max_steps=4)
    by_hand = SwarmVecEnv(
        [ForestEnvV1(n_agents=N, forest="forest-ii", max_steps=4) for _ in range(2)]
    )
    assert all(type(env) is ForestEnvV1 for env in vec.envs)
    assert vec.num_envs == 2 * N
    vec.seed(11)
    by_hand.seed(11)
    np.testing.assert_array_equal(vec.reset(), by_hand.reset())
    vec.close()
    by_hand.close()


@pytest.mark.parametrize(
    ("env_id", "n_envs", "message"),
    [
        ("forest_v9", 1, "unknown env id 'forest_v9'; registered: ['forest_"),
        ("forest_v0", 0, "n_envs"),
    ],
)
def test_make_vec_env_refuses_in_one_line(env_id, n_envs, message):
    with pytest.raises(ValueError) as caught:
        make_vec_env(env_id, n_envs, n_agents=N)
    assert message in str(caught.value) and "\n" not in str(caught.value)
