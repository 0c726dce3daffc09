"""PotentialFieldPolicy (agents.potential_field_policy) driving forest_v0 to the goal."""

import numpy as np
import pytest


def _run(env, seed=0):
    """Run the baseline to the end; return (terminated, deepest tree penetration in m)."""
    from surface_gaps import brute_tree_gaps

    from agents import PotentialFieldPolicy

    obs, _ = env.reset(seed=seed)
    policy = PotentialFieldPolicy(env)
    forest = env.forest
    deepest, terminated = 0.0, False
    while env.agents:
        obs, _, term, _, _ = env.step(policy(obs))
        terminated = terminated or any(term.values())
        if len(forest.trees):
            gap = brute_tree_gaps(env.positions, forest.tree_centers, forest.tree_radii).min()
            deepest = max(deepest, env.config.agent_radius - float(gap))
    return terminated, deepest


def _env(**kwargs):
    from swarm_env import forest_v0

    return forest_v0.parallel_env(**kwargs)


def test_policy_answers_the_live_agents_in_the_action_box():
    from agents import PotentialFieldPolicy

    env = _env(n_agents=20, forest="forest-i", max_steps=5)
    obs, _ = env.reset(seed=0)
    policy = PotentialFieldPolicy(env)
    actions = policy(obs)
    assert list(actions) == env.agents
    space = env.action_space(env.agents[0])
    assert all(space.contains(a) for a in actions.values())
    assert all(np.linalg.norm(a) <= 1 + 1e-6 for a in actions.values())
    with pytest.raises(ValueError, match="unknown agents"):
        policy({"agent_999": obs["agent_0"]})
    with pytest.raises(ValueError, match="dict"):
        policy([obs["agent_0"]])


def test_no_tree_world_reaches_the_goal():
    from swarm_env.forests import Forest

    env = _env(n_agents=100, forest=Forest.from_parameters(trees=[], name="empty"), max_steps=500)
    terminated, _ = _run(env)
    assert terminated  # the env's success test: 95% within 3 sigma of the goal


def test_forest_i_snmm_di_small_swarm_succeeds_without_entering_trees():
    env = _env(n_agents=60, forest="forest-i", reference="snmm-di", max_steps=600)
    terminated, deepest = _run(env)
    assert terminated
    assert deepest < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("forest", ["forest-i", "forest-ii"])
def test_table_i_swarm_of_300_with_snmm_di(forest):
    env = _env(n_agents=300, forest=forest, reference="snmm-di")
    terminated, deepest = _run(env)
    assert terminated
    assert deepest < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("seed", [7301, 7302, 7303])
def test_random_forests_with_snmm_di(seed):
    from swarm_env.forests import random_forest

    env = _env(n_agents=300, forest=random_forest(40, 0.5, seed), reference="snmm-di")
    terminated, deepest = _run(env)
    assert terminated
    assert deepest < 0.01


def test_the_array_path_is_the_dict_path_without_the_dicts():
    """act_arrays with reset_arrays/step_arrays runs the very episode the dicts run."""
    from agents import PotentialFieldPolicy

    dicts = _env(n_agents=40, forest="forest-ii", reference="snmm-di", max_steps=12)
    arrays = _env(n_agents=40, forest="forest-ii", reference="snmm-di", max_steps=12)
    obs, _ = dicts.reset(seed=3)
    obs_arrays, _ = arrays.reset_arrays(seed=3)
    by_dict, by_array = PotentialFieldPolicy(dicts), PotentialFieldPolicy(arrays)
    while dicts.agents:
        actions = by_dict(obs)
        A = by_array.act_arrays(obs_arrays)
        assert A.dtype == np.float32 and A.shape == (40, 2)
        np.testing.assert_array_equal(np.stack([actions[a] for a in dicts.possible_agents]), A)
        obs, *_ = dicts.step(actions)
        obs_arrays, *_ = arrays.step_arrays(A)
        np.testing.assert_array_equal(dicts.positions, arrays.positions)
    assert dicts.t == arrays.t == 12
    with pytest.raises(ValueError, match="one row per agent"):
        by_array.act_arrays(obs_arrays[:5])


def test_neighbours_beyond_rho_0_do_not_change_the_commands(monkeypatch):
    """The controller's k-d tree stops at rho_0; an unbounded search gives the same commands."""
    from agents import PotentialFieldPolicy
    from agents import controller as module

    env = _env(n_agents=10, forest="forest-ii", reference="snmm-di")
    env.reset(seed=0)
    policy = PotentialFieldPolicy(env)
    rng = np.random.default_rng(4)
    crowds = [rng.normal([15.0, 10.0], s, size=(300, 2)) for s in (0.3, 1.0, 4.0)]
    crowds = [np.clip(X, 0.06, [29.94, 19.94]) for X in crowds]
    reference = policy.reference()
    bounded = [policy.controller.commands(X, reference) for X in crowds]
    exact = module._nearest_agents
    monkeypatch.setattr(
        module, "_nearest_agents", lambda X, r, fixed, reach, nearest=None: exact(X, r, fixed)
    )
    for X, commands in zip(crowds, bounded, strict=True):
        np.testing.assert_array_equal(policy.controller.commands(X, reference), commands)


def test_the_envs_sensing_gives_the_controllers_own_commands():
    """The env's nearest trees and neighbours (one query a step, shared) stand in for the
    controller's own tree query and bounded k-d tree: the same commands, bit for bit."""
    from agents import PotentialFieldPolicy
    from swarm_env.sensing import sense

    env = _env(n_agents=10, forest="forest-ii", reference="snmm-di")
    env.reset(seed=0)
    policy = PotentialFieldPolicy(env)
    rng = np.random.default_rng(5)
    # Crowds (neighbours within and beyond rho_0), agents against trees and walls.
    centers = np.array([t.center for t in env.forest.trees])
    crowds = [rng.normal([15.0, 10.0], s, size=(300, 2)) for s in (0.2, 1.0, 6.0)]
    crowds.append(centers[rng.integers(len(centers), size=200)] + rng.normal(0, 0.6, (200, 2)))
    crowds = [np.clip(X, 0.06, [29.94, 19.94]) for X in crowds]
    reference = policy.reference()
    for X in crowds:
        own = policy.controller.commands(X, reference)
        shared = policy.controller.commands(X, reference, sense(env.trees, X, env.trees.k, 4))
        np.testing.assert_array_equal(shared, own)
    # In the closed loop the policy reads env.sensing(), formed by the env's own step.
    twin = _env(n_agents=10, forest="forest-ii", reference="snmm-di")
    obs, _ = env.reset_arrays(seed=1)
    twin.reset_arrays(seed=1)
    for _ in range(15):
        A = policy.act_arrays(obs)
        own = policy.controller.commands(twin.positions, policy.reference())
        np.testing.assert_array_equal(A, own)
        obs, *_ = env.step_arrays(A)
        twin.step_arrays(own)


def test_under_sensing_noise_the_controller_acts_on_what_the_agents_observed():
    """The controller's commands are the controller's at the observation's noisy positions
    (its own search, not the env's sensing), and not the ones at the true positions."""
    from agents import PotentialFieldPolicy
    from swarm_env.disturbances import SensingNoiseConfig

    env = _env(n_agents=30, forest="forest-ii", sensing_noise=SensingNoiseConfig(0.1))
    obs, _ = env.reset_arrays(seed=2)
    policy = PotentialFieldPolicy(env)
    for _ in range(6):
        seen = env.observed().positions
        np.testing.assert_array_equal(obs[:, :2], seen.astype(np.float32))  # forest_v0: x, y
        assert np.abs(seen - env.positions).max() > 0.05
        A = policy.act_arrays(obs)
        reference = policy.reference()
        np.testing.assert_allclose(A, policy.controller.commands(seen, reference), atol=1e-6)
        truth = policy.controller.commands(env.positions, reference)
        assert np.abs(A - truth).max() > 1e-3
        obs, *_ = env.step_arrays(A)


def test_without_sensing_noise_the_observed_env_is_the_env():
    env = _env(n_agents=10, forest="forest-ii")
    env.reset_arrays(seed=0)
    assert env.observed() is env
