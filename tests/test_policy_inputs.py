import numpy as np
import pytest

from agents import Policy, PotentialFieldPolicy, RandomPolicy, SB3Policy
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


@pytest.mark.parametrize("make", [PotentialFieldPolicy, RandomPolicy, lambda env: SB3Policy(None)])
def test_the_three_policies_follow_the_protocol(env, make):
    assert isinstance(make(env), Policy)
    assert not isinstance(object(), Policy)


class _Recorder:
    """Forwards attribute reads to ``target`` and records their names (nested ones too)."""

    def __init__(self, target, nested=()):
        self._target, self._nested, self.seen = target, nested, {}

    def __getattr__(self, name):
        value = getattr(self._target, name)
        if name in self._nested:
            value = self.seen.setdefault(name, _Recorder(value))
        else:
            self.seen.setdefault(name, None)
        return value


def test_potential_field_policy_reads_only_the_documented_env_state():
    real = forest_v0.parallel_env(n_agents=5, forest="forest-i", reference="snmm-di", max_steps=3)
    observations, _ = real.reset(seed=0)
    env = _Recorder(real, nested=("forest", "config"))
    policy = PotentialFieldPolicy(env)
    actions = policy(dict(list(observations.items())[1:]))
    assert list(actions) == real.agents[1:]
    documented = {"trajectory", "plan_index", "forest", "config", "possible_agents"}
    # positions and sensing (the step's) are read from env.observed(): the env itself here
    assert set(env.seen) == documented | {"observed"}
    assert set(env.seen["forest"].seen) == {"trees", "bounds", "occupancy", "goal"}
    assert set(env.seen["config"].seen) == {"agent_radius", "max_speed", "control_period"}


def test_potential_field_policy_reads_positions_and_sensing_of_what_was_observed():
    real = forest_v0.parallel_env(n_agents=5, forest="forest-i", reference="snmm-di", max_steps=3)
    observations, _ = real.reset(seed=0)
    view = _Recorder(real)
    env = _Recorder(real, nested=("forest", "config"))
    env.observed = lambda: view  # what the agents observed: read from it, not from env
    PotentialFieldPolicy(env)(observations)
    assert set(view.seen) == {"positions", "sensing"}
    assert "positions" not in env.seen and "sensing" not in env.seen


@pytest.mark.parametrize("seed", [True, -1, 1.5, "0"])
def test_random_policy_refuses_a_seed_that_is_not_an_integer(env, seed):
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        RandomPolicy(env, seed)


def test_sb3_policy_refuses_a_deterministic_that_is_not_a_bool():
    with pytest.raises(ValueError, match="deterministic must be True or False; got 1"):
        SB3Policy(None, deterministic=1)
