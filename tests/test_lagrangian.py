"""PPO-Lagrangian pieces: the multiplier's update, the shaped reward, the episode costs."""

import gymnasium
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

from snmm_swarm.lagrangian import LagrangeCallback, LagrangeMultiplier, LagrangianReward


class _CostlyChoice(gymnasium.Env):
    """Three steps an episode; action 1 earns reward 1 and costs 1, action 0 earns 0.2."""

    observation_space = gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gymnasium.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        costly = int(action) == 1
        info = {"cost": 1.0 if costly else 0.0}
        return np.zeros(1, np.float32), 1.0 if costly else 0.2, self.t >= 3, False, info


def test_the_multiplier_steps_by_the_cost_above_the_limit_and_stays_in_its_range():
    m = LagrangeMultiplier(cost_limit=2.0, lr=0.5)
    assert m.update(4.0) == pytest.approx(1.0)  # 0 + 0.5 (4 - 2)
    assert m.update(3.0) == pytest.approx(1.5)  # 1 + 0.5 (3 - 2)
    assert m.update(0.0) == pytest.approx(0.5)  # 1.5 + 0.5 (0 - 2)
    assert m.update(0.0) == 0.0  # held at 0
    capped = LagrangeMultiplier(cost_limit=0.0, lr=10.0, upper=3.0)
    assert capped.update(5.0) == 3.0


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [
        ("cost_limit", {"cost_limit": -1.0}),
        ("lr", {"cost_limit": 1.0, "lr": 0.0}),
        ("value", {"cost_limit": 1.0, "value": float("nan")}),
        ("upper", {"cost_limit": 1.0, "upper": 0.0}),
    ],
)
def test_bad_settings_name_the_field(field, kwargs):
    with pytest.raises(ValueError, match=field):
        LagrangeMultiplier(**kwargs)


def test_the_shaped_reward_and_the_episode_costs():
    m = LagrangeMultiplier(cost_limit=0.0, value=0.5)
    venv = LagrangianReward(DummyVecEnv([_CostlyChoice, _CostlyChoice]), m)
    venv.reset()
    total = np.zeros(2)
    for step in range(3):
        actions = np.array([1, step % 2])  # slot 0 always costly; slot 1 costly at step 1
        _, rewards, dones, infos = venv.step(actions)
        raw = np.where(actions == 1, 1.0, 0.2)
        cost = (actions == 1).astype(float)
        np.testing.assert_allclose(rewards, (raw - 0.5 * cost) / 1.5, rtol=1e-6)
        total += cost
    assert dones.all()
    assert [info["episode_cost"] for info in infos] == total.tolist() == [3.0, 1.0]
    assert venv.take_finished() == [3.0, 1.0]
    assert venv.take_finished() == []


def test_a_venv_without_cost_is_refused_naming_it():
    class NoCost(_CostlyChoice):
        def step(self, action):
            obs, r, term, trunc, _ = super().step(action)
            return obs, r, term, trunc, {}

    venv = LagrangianReward(DummyVecEnv([NoCost]), LagrangeMultiplier(cost_limit=1.0))
    venv.reset()
    with pytest.raises(ValueError, match=r"info\['cost'\]"):
        venv.step(np.array([1]))


def test_ppo_with_the_multiplier_learns_to_keep_under_the_limit():
    # Unconstrained, action 1 is better (1 against 0.2); with a limit of 0 the multiplier
    # grows until action 0 is: the trained policy's episode cost falls below where it began.
    m = LagrangeMultiplier(cost_limit=0.0, lr=0.5)
    venv = LagrangianReward(DummyVecEnv([_CostlyChoice] * 4), m)
    callback = LagrangeCallback(venv)
    model = PPO("MlpPolicy", venv, n_steps=24, batch_size=48, n_epochs=4, seed=0, verbose=0)
    model.learn(total_timesteps=96 * 25, callback=callback)
    costs = [cost for _, cost, _ in callback.history]
    assert len(costs) >= 20
    assert max(lam for *_, lam in callback.history) > 0.8  # the multiplier did rise
    assert np.mean(costs[-5:]) < 0.5 * np.mean(costs[:3])  # the policy gave up the cost
