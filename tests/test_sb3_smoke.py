"""stable-baselines3 PPO runs on forest_v0 through SuperSuit's vector-env wrappers."""

import numpy as np
import pytest

ss = pytest.importorskip("supersuit")
sb3 = pytest.importorskip("stable_baselines3")

from swarm_env import forest_v0  # noqa: E402


def make_vec_env(n_agents=4, max_steps=50):
    env = forest_v0.parallel_env(n_agents=n_agents, forest="forest-i", max_steps=max_steps)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(vec, 1, num_cpus=0, base_class="stable_baselines3")


def test_ppo_runs_a_few_thousand_steps():
    vec = make_vec_env()
    assert vec.num_envs == 4
    # PPO(seed=...) would call vec.seed(), which SuperSuit's ConcatVecEnv lacks (SB3 2.x):
    # seed torch and numpy directly instead.
    sb3.common.utils.set_random_seed(0)
    model = sb3.PPO("MlpPolicy", vec, n_steps=128, batch_size=128, n_epochs=1, device="cpu")
    model.learn(total_timesteps=2048)  # 512 env steps of 4 agents: several episodes
    assert model.num_timesteps >= 2048
    obs = vec.reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (4, 2)
    assert np.all(np.abs(actions) <= 1.0)
    vec.close()


def test_vector_env_resets_after_truncation():
    vec = make_vec_env(n_agents=3, max_steps=5)
    vec.reset()
    dones_seen = 0
    for _ in range(12):
        _, rewards, dones, infos = vec.step(np.zeros((3, 2), dtype=np.float32))
        assert rewards.shape == (3,) and np.all(np.isfinite(rewards))
        if dones.all():
            dones_seen += 1
            assert "terminal_observation" in infos[0]
    assert dones_seen == 2
    vec.close()
