"""The env's ``shield`` option: the executed velocities are the shield's projection.

Checked against :func:`swarm_env.shield.shield_velocities` called directly with the env's
state at the step's start; off, the physics executes the commands as they are.
"""

from __future__ import annotations

import numpy as np
import pytest

import swarm_env
from swarm_env.actions import velocity_array
from swarm_env.shield import ShieldConfig, shield_velocities


def _spy(env) -> list[np.ndarray]:
    """Record the velocities every ``env.world.step`` receives."""
    executed: list[np.ndarray] = []
    step = env.world.step

    def recording(velocities):
        executed.append(np.array(velocities, copy=True))
        return step(velocities)

    env.world.step = recording
    return executed


@pytest.mark.parametrize("env_id", ["forest_v0", "forest_v1"])
def test_executed_velocities_are_the_shield_s_projection(env_id):
    config = ShieldConfig()
    env = swarm_env.make(env_id, n_agents=60, forest="forest-ii", shield=config)
    env.reset_arrays(seed=5)
    executed = _spy(env)
    rng = np.random.default_rng(0)
    cfg = env.config
    changed = 0
    for _ in range(12):
        actions = rng.uniform(-1.0, 1.0, size=(cfg.n_agents, 2)).astype(np.float32)
        u = velocity_array(actions, cfg.n_agents, cfg.max_speed)
        expected, _ = shield_velocities(
            u,
            env.positions,
            env.velocities,
            env.sensing(),
            env.forest.bounds,
            agent_radius=cfg.agent_radius,
            control_period=cfg.control_period,
            max_speed=cfg.max_speed,
            config=config,
        )
        env.step_arrays(actions)
        np.testing.assert_array_equal(executed[-1], expected)
        changed += int((expected != u).any(axis=1).sum())
    assert changed > 0  # the shield acted, so the check compared projected rows


def test_without_the_shield_the_commands_are_executed_as_they_are():
    env = swarm_env.make("forest_v1", n_agents=40, forest="forest-ii")
    assert env.config.shield is None
    env.reset_arrays(seed=5)
    executed = _spy(env)
    actions = np.random.default_rng(1).uniform(-1.0, 1.0, size=(40, 2)).astype(np.float32)
    env.step_arrays(actions)
    np.testing.assert_array_equal(executed[-1], velocity_array(actions, 40, 1.0))


def test_the_dict_step_is_shielded_too():
    config = ShieldConfig(gain=1.0)
    on = swarm_env.make("forest_v0", n_agents=40, forest="forest-ii", shield=config)
    twin = swarm_env.make("forest_v0", n_agents=40, forest="forest-ii", shield=config)
    on.reset(seed=2)
    twin.reset_arrays(seed=2)
    actions = np.random.default_rng(3).uniform(-1.0, 1.0, size=(40, 2)).astype(np.float32)
    observations, *_ = on.step({a: actions[i] for i, a in enumerate(on.possible_agents)})
    arrays, *_ = twin.step_arrays(actions)
    np.testing.assert_array_equal(np.stack([observations[a] for a in on.possible_agents]), arrays)
    np.testing.assert_array_equal(on.positions, twin.positions)
    off = swarm_env.make("forest_v0", n_agents=40, forest="forest-ii")
    off.reset_arrays(seed=2)
    off.step_arrays(actions)
    assert not np.array_equal(off.positions, on.positions)  # the shield changed the step


def test_a_bad_shield_is_refused_naming_the_field():
    with pytest.raises(ValueError, match="shield must be"):
        swarm_env.make("forest_v0", n_agents=10, shield="on")


def test_under_sensing_noise_the_shield_sees_what_the_agents_observed():
    from swarm_env.disturbances import SensingNoiseConfig
    from swarm_env.shield import env_scene

    env = swarm_env.make(
        "forest_v0", n_agents=20, forest="forest-ii", sensing_noise=SensingNoiseConfig(0.1)
    )
    env.reset_arrays(seed=0)
    env.step_arrays(np.zeros((20, 2), np.float32))
    scene = env_scene(env)
    view = env.observed()
    assert scene["positions"] is view.positions and scene["sensed"] is view.sensing()
    assert np.abs(view.positions - env.positions).max() > 0.05
    np.testing.assert_array_equal(scene["velocities"], env.velocities)  # noise on positions only
