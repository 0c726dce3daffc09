import numpy as np
import pytest

from agents import PotentialFieldPolicy, RandomPolicy, SB3Policy
from swarm_env import forest_v0


@pytest.fixture(scope="module")
def env():
    env = forest_v0.parallel_env(n_agents=5, forest="forest-i", max_steps=10)
    env.reset(seed=0)
    return env


@pytest.mark.parametrize("make", [PotentialFieldPolicy, RandomPolicy, lambda env: SB3Policy(None)])
def test_policies_refuse_observations_that_are_not_a_dict(env, make):
    policy = make(env)
    with pytest.raises(ValueError, match="observations must be a dict"):
        policy([np.zeros(23)] * 5)


@pytest.mark.parametrize("make", [PotentialFieldPolicy, RandomPolicy])
def test_policies_act_for_exactly_the_agents_given(env, make):
    observations, _ = env.reset(seed=1)
    some = dict(list(observations.items())[:3])
    actions = make(env)(some)
    assert list(actions) == list(some)
    assert all(
        env.action_space(a).contains(np.asarray(u, dtype=np.float32)) for a, u in actions.items()
    )
