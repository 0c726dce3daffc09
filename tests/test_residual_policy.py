"""The residual policy: the paper's command at initialisation, a bounded learned correction."""

import gymnasium
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

from agents.residual_policy import ResidualActorCriticPolicy

OBS = gymnasium.spaces.Box(-1.0, 1.0, (10,), np.float32)
ACT = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)


class _Follow(gymnasium.Env):
    """Observations hold a 'command' at 4:6; the reward is for acting 0.3 beside it in x."""

    observation_space, action_space = OBS, ACT

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def _obs(self):
        self.o = self.np_random.uniform(-0.5, 0.5, 10).astype(np.float32)
        return self.o

    def step(self, action):
        self.t += 1
        target = self.o[4:6] + np.array([0.3, 0.0], np.float32)
        reward = -float(np.sum((np.asarray(action) - target) ** 2))
        return self._obs(), reward, False, self.t >= 16, {}


def _policy(**kwargs):
    return ResidualActorCriticPolicy(OBS, ACT, lambda _: 3e-4, command_index=4, **kwargs)


def test_at_initialisation_the_action_is_the_observed_command_bit_for_bit():
    policy = _policy()
    obs = np.random.default_rng(0).uniform(-1, 1, (64, 10)).astype(np.float32)
    actions, _ = policy.predict(obs, deterministic=True)
    np.testing.assert_array_equal(actions, obs[:, 4:6])
    model = PPO(
        ResidualActorCriticPolicy,
        DummyVecEnv([_Follow]),
        seed=1,
        n_steps=32,
        policy_kwargs={"command_index": 4},
    )
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], obs[:, 4:6])


def test_the_correction_is_bounded_by_max_correction():
    policy = _policy(max_correction=0.2)
    with torch.no_grad():
        policy.action_net.bias.fill_(50.0)  # saturate the tanh
        policy.action_net.weight[1].fill_(-50.0)  # and push y the other way
    obs = np.random.default_rng(1).uniform(-0.5, 0.5, (32, 10)).astype(np.float32)
    actions, _ = policy.predict(obs, deterministic=True)
    correction = actions - obs[:, 4:6]
    np.testing.assert_allclose(correction[:, 0], 0.2, atol=1e-5)
    assert (np.abs(correction[:, 1]) <= 0.2 + 1e-6).all()


def test_ppo_learns_a_correction_from_the_paper_command():
    env = DummyVecEnv([_Follow] * 4)
    model = PPO(
        ResidualActorCriticPolicy,
        env,
        seed=0,
        n_steps=64,
        batch_size=64,
        learning_rate=3e-3,
        policy_kwargs={"command_index": 4, "max_correction": 0.5},
    )
    obs = np.random.default_rng(2).uniform(-0.5, 0.5, (256, 10)).astype(np.float32)
    before = model.predict(obs, deterministic=True)[0] - obs[:, 4:6]
    model.learn(4096)
    after = model.predict(obs, deterministic=True)[0] - obs[:, 4:6]
    assert np.abs(before).max() == 0.0
    # learned the +0.3 offset in x: about halfway or more (seen 0.30-0.40), bounded by 0.5
    assert 0.15 < np.median(after[:, 0]) < 0.5
    assert np.abs(after).max() <= 0.5 + 1e-6


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"command_index": 9}, "command_index"),
        ({"command_index": 4, "max_correction": 0.0}, "max_correction"),
        ({"command_index": 4, "use_sde": True}, "use_sde"),
    ],
)
def test_bad_settings_name_the_argument(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ResidualActorCriticPolicy(OBS, ACT, lambda _: 3e-4, **kwargs)
