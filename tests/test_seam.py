"""The scenario seam: user parts through swarm_env.make, the episode object, info["cost"]."""

import dataclasses

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import swarm_env
from swarm_env.config import EnvConfig
from swarm_env.events import ContactEvents, Events
from swarm_env.layouts import RandomForestSpec
from swarm_env.scenario import CONTACT_TOLERANCE
from swarm_env.seam import Observation, Reward

SMALL_SPEC = RandomForestSpec(n_trees=(5, 12), radius=(0.3, 0.6))


class SpeedAndGap:
    """A user's observation: own speed, and the free gap to the nearest tree (2 numbers)."""

    def space(self, env):
        return gymnasium.spaces.Box(0.0, np.inf, (2,), np.float32)

    def __call__(self, env, events):
        speed = np.linalg.norm(env.velocities, axis=1)
        gap = env.sensing().tree_gaps[:, 0] - env.config.agent_radius
        return np.stack([speed, np.maximum(gap, 0.0)], axis=1).astype(np.float32)


class PaidForSpeed:
    """A user's reward: the step's distance along +x, minus 2 per contact."""

    def __call__(self, env, events):
        start = events.start.positions
        return (env.positions[:, 0] - start[:, 0]) - 2.0 * events.cost


def _random_actions(env, rng):
    return rng.uniform(-1, 1, (env.n_agents, 2)).astype(np.float32)


def test_a_custom_observation_and_reward_plug_in_through_make():
    env = swarm_env.make(
        "forest_v1", n_agents=30, forest_spec=SMALL_SPEC, max_steps=25,
        observation=SpeedAndGap(), reward=PaidForSpeed(),
    )  # fmt: skip
    assert env.observation_space("agent_0").shape == (2,)
    obs, _ = env.reset_arrays(seed=3)
    rng = np.random.default_rng(0)
    trees = env.forest.trees
    centres = np.array([t.center for t in trees])
    radii = np.array([t.radius for t in trees])
    for _ in range(25):
        before = env.positions.copy()
        obs, rewards, term, trunc, info = env.step_arrays(_random_actions(env, rng))
        after = env.positions
        # Independently: brute-force gaps to every tree, the speed from the world.
        gaps = np.linalg.norm(after[:, None] - centres[None], axis=2) - radii - 0.05
        np.testing.assert_allclose(obs[:, 1], np.maximum(gaps.min(axis=1), 0), atol=1e-5)
        np.testing.assert_allclose(obs[:, 0], np.linalg.norm(env.velocities, axis=1), rtol=1e-6)
        np.testing.assert_allclose(rewards, after[:, 0] - before[:, 0] - 2.0 * info["cost"])
        if term or trunc:
            break
    assert trunc


def test_custom_parts_pass_pettingzoos_api_test():
    env = swarm_env.make(
        "forest_v0", n_agents=6, max_steps=20, observation=SpeedAndGap(), reward=PaidForSpeed()
    )
    parallel_api_test(env, num_cycles=20)


def test_the_built_in_parts_meet_their_protocols():
    config = EnvConfig()
    assert isinstance(config.observation, Observation)
    assert isinstance(config.reward, Reward)
    v1 = swarm_env.env_spec("forest_v1").entry_point.defaults
    assert isinstance(v1["observation"], Observation)


@pytest.mark.parametrize("name", ["observation", "reward", "events"])
def test_a_part_that_is_not_one_is_refused_by_name(name):
    with pytest.raises(ValueError, match=f"^{name} must be a swarm_env.seam"):
        swarm_env.make("forest_v0", n_agents=3, **{name: 3.0})


def test_an_observation_whose_space_moves_with_the_layout_is_refused_at_reset():
    class TreeCount(SpeedAndGap):
        def space(self, env):
            return gymnasium.spaces.Box(0.0, 1.0, (len(env.forest.trees),), np.float32)

    env = swarm_env.make("forest_v1", n_agents=5, forest_spec=SMALL_SPEC, observation=TreeCount())
    with pytest.raises(ValueError, match="another space on the layout"):
        for seed in range(20):  # some layout has another tree count than the placeholder
            env.reset(seed=seed)


def test_forest_v0_takes_random_layouts_and_forest_v1_takes_v0s_arguments():
    v0 = swarm_env.make("forest_v0", n_agents=10, forest="random", forest_spec=SMALL_SPEC)
    layouts = set()
    for seed in range(3):
        obs, _ = v0.reset_arrays(seed=seed)
        assert all(v0.observation_space("agent_0").contains(o) for o in obs)
        layouts.add(v0.forest.name)
    assert len(layouts) == 3
    v1 = swarm_env.make(
        "forest_v1", n_agents=30, forest="forest-i", start="learned", retime_speed=0.5
    )
    v1.reset(seed=0)
    assert v1.config.start == "learned" and v1.config.retime_speed == 0.5
    plain = swarm_env.make("forest_v1", n_agents=30, forest="forest-i")
    plain.reset(seed=0)
    # Re-timed for half the speed: the plan takes about twice as many control periods.
    assert v1.trajectory.means.shape[0] > 1.5 * plain.trajectory.means.shape[0]


@pytest.mark.parametrize("env_id", ["forest_v0", "forest_v1"])
def test_every_config_field_is_an_argument_of_every_version(env_id):
    fields = [f.name for f in dataclasses.fields(EnvConfig)]
    assert list(swarm_env.env_spec(env_id).arguments()) == fields


def test_the_episode_holds_the_running_state():
    env = swarm_env.make("forest_v0", n_agents=8, max_steps=5)
    env.reset(seed=0)
    first = env.episode
    rng = np.random.default_rng(1)
    for _ in range(3):
        *_, info = env.step_arrays(_random_actions(env, rng))
    assert env.episode is first and env.t == first.t == 3
    np.testing.assert_array_equal(info["path_length"], first.path_length)
    env.reset(seed=0)
    assert env.episode is not first and env.t == 0 and not env.episode.path_length.any()


def _brute_force_contacts(env):
    P = env.positions
    r = env.config.agent_radius
    trees = env.forest.trees
    centres = np.array([t.center for t in trees])
    radii = np.array([t.radius for t in trees])
    tree_gap = (np.linalg.norm(P[:, None] - centres[None], axis=2) - radii).min(axis=1)
    d = np.linalg.norm(P[:, None] - P[None], axis=2)
    np.fill_diagonal(d, np.inf)
    return tree_gap <= r + CONTACT_TOLERANCE, d.min(axis=1) <= 2 * r + CONTACT_TOLERANCE


@pytest.mark.parametrize("env_id", ["forest_v0", "forest_v1"])
def test_cost_is_the_steps_contact_increments(env_id):
    """info["cost"] = this step's increments of tree_contacts + agent_contacts, and both
    agree with a brute-force contact test (all pairs, all trees)."""
    env = swarm_env.make(env_id, n_agents=150, forest="forest-ii", max_steps=120)
    _, info = env.reset_arrays(seed=2)
    np.testing.assert_array_equal(info["cost"], np.zeros(150))
    rng = np.random.default_rng(2)
    total = info["tree_contacts"] + info["agent_contacts"]
    seen = 0.0
    for _ in range(120):
        # Crowd the swarm: everyone pushes right, with noise, so that contacts happen.
        A = np.clip(_random_actions(env, rng) * 0.5 + [0.8, 0.0], -1, 1).astype(np.float32)
        _, _, term, trunc, info = env.step_arrays(A)
        now = info["tree_contacts"] + info["agent_contacts"]
        assert info["cost"].dtype == np.float64
        np.testing.assert_array_equal(info["cost"], now - total)
        tree, agent = _brute_force_contacts(env)
        np.testing.assert_array_equal(info["cost"], tree.astype(float) + agent)
        seen += info["cost"].sum()
        total = now
        if term or trunc:
            break
    assert seen > 0  # the test saw contacts


def test_cost_reaches_the_per_agent_dicts():
    env = swarm_env.make("forest_v0", n_agents=4, max_steps=3)
    _, infos = env.reset(seed=0)
    assert all(i["cost"] == 0.0 for i in infos.values())
    *_, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert set(infos["agent_0"]) == {"tree_contacts", "agent_contacts", "path_length",
                                     "in_goal", "cost"}  # fmt: skip


def test_a_custom_event_detector_feeds_counters_cost_and_reward():
    @dataclasses.dataclass(frozen=True)
    class TreesOnly(ContactEvents):
        def __call__(self, env, start=None):
            e = super().__call__(env, start)
            return Events(e.touching_tree, np.zeros_like(e.touching_agent), e.in_goal,
                          e.success, start)  # fmt: skip

    def run(**parts):
        env = swarm_env.make("forest_v0", n_agents=150, forest="forest-ii", max_steps=40,
                             **parts)  # fmt: skip
        env.reset_arrays(seed=0)
        rng = np.random.default_rng(0)
        costs, rewards = 0.0, 0.0
        for _ in range(40):
            A = np.clip(_random_actions(env, rng) * 0.5 + [0.8, 0.0], -1, 1)
            _, r, _, _, info = env.step_arrays(A.astype(np.float32))
            costs, rewards = costs + info["cost"], rewards + r
        return info, costs, rewards

    default, _, default_reward = run()
    info, cost, reward = run(events=TreesOnly())
    assert default["agent_contacts"].any()  # the same episode has agent contacts ...
    assert not info["agent_contacts"].any()  # ... which this detector does not report
    np.testing.assert_array_equal(info["tree_contacts"], default["tree_contacts"])
    np.testing.assert_array_equal(cost, info["tree_contacts"])
    # The reward read the same events: 0.1 per agent contact less taken.
    np.testing.assert_allclose(reward - default_reward, 0.1 * default["agent_contacts"])
