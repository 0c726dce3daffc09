"""navground's ORCA and HL behaviours as policies: the preferred velocity, avoidance, errors."""

import builtins

import numpy as np
import pytest

import swarm_env
from agents.navground_policy import NavgroundConfig, NavgroundPolicy

pytest.importorskip("navground")


def _env(n_agents=30, **kwargs):
    kwargs.setdefault("forest", "forest-ii")
    kwargs.setdefault("reference", "snmm-di")
    return swarm_env.make("forest_v0", n_agents=n_agents, **kwargs)


@pytest.mark.parametrize("behavior", ["orca", "hl"])
def test_commands_are_finite_and_in_the_action_box(behavior):
    env = _env()
    observations, _ = env.reset_arrays(seed=0)
    policy = NavgroundPolicy(env, NavgroundConfig(behavior=behavior))
    for _ in range(5):
        actions = policy.act_arrays(observations)
        assert actions.shape == (30, 2) and actions.dtype == np.float32
        assert np.isfinite(actions).all()
        assert (np.linalg.norm(actions, axis=1) <= 1 + 1e-6).all()
        observations, *_ = env.step_arrays(actions)
    as_dict = policy(env.reset(seed=1)[0])
    assert set(as_dict) == set(env.possible_agents)


def test_orca_keeps_the_preferred_velocity_when_nothing_is_near():
    # Two agents 6 m apart (seed 0) with no trees: nothing within ORCA's 2 m horizon, so
    # its command is its target velocity: the paper's attraction alone, saturated at top
    # speed (computed here by the controller, not by navground).
    env = swarm_env.make(
        "forest_v0", n_agents=2, forest=swarm_env.random_forest(0, 0.5, 0), reference="snmm-di"
    )
    env.reset_arrays(seed=0)
    assert np.linalg.norm(env.positions[0] - env.positions[1]) > 5.0
    policy = NavgroundPolicy(env)
    preferred = policy.preferred_velocities() / env.config.max_speed
    assert np.linalg.norm(preferred, axis=1).min() > 0.1
    np.testing.assert_allclose(policy.act_arrays(), preferred, atol=1e-5)


def _head_on(avoid: bool) -> float:
    """Two agents told to drive at each other at top speed: the smallest gap in 40 steps."""
    env = swarm_env.make("forest_v0", n_agents=2, forest=swarm_env.random_forest(0, 0.5, 0))
    env.reset_arrays(seed=3)  # 2.6 m apart
    policy = NavgroundPolicy(env)

    def at_each_other():
        d = env.positions[::-1] - env.positions
        return d / np.linalg.norm(d, axis=1, keepdims=True) * env.config.max_speed

    policy.preferred_velocities = at_each_other
    gaps = []
    for _ in range(40):
        actions = policy.act_arrays() if avoid else at_each_other().astype(np.float32)
        env.step_arrays(actions)
        gaps.append(np.linalg.norm(env.positions[0] - env.positions[1]) - 0.1)
    return min(gaps)


def test_orca_stops_two_agents_on_a_head_on_course_short_of_touching():
    assert _head_on(avoid=False) < 1e-3  # the preferred velocities alone collide
    assert _head_on(avoid=True) > 1e-3


def test_a_missing_navground_is_one_line_naming_the_extra(monkeypatch):
    real = builtins.__import__

    def no_navground(name, *args, **kwargs):
        if name.startswith("navground"):
            raise ImportError(name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_navground)
    env = _env(n_agents=3)
    with pytest.raises(ValueError, match=r"snmm-swarm\[orca\]"):
        NavgroundPolicy(env)


@pytest.mark.parametrize(
    ("field", "value"),
    [("behavior", "rvo"), ("horizon", 0.0), ("n_trees", -1), ("safety_margin", float("nan"))],
)
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        NavgroundConfig(**{field: value})


def test_under_sensing_noise_orca_acts_on_what_the_agents_observed():
    from swarm_env.disturbances import SensingNoiseConfig

    noisy, plain = _env(sensing_noise=SensingNoiseConfig(0.1)), _env()
    noisy.reset_arrays(seed=0)
    plain.reset_arrays(seed=0)
    np.testing.assert_array_equal(noisy.positions, plain.positions)  # the same true start
    a = NavgroundPolicy(noisy).act_arrays()
    b = NavgroundPolicy(plain).act_arrays()
    assert np.abs(a - b).max() > 1e-3  # the noise reaches ORCA's commands
