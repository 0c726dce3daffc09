"""The reward PPO trains on (forest_v0, forest_v1): the change of distance to the moving plan."""

import numpy as np
import pytest

from swarm_env import RewardWeights, forest_v0, forest_v1
from swarm_env.forest_env import (
    AGENT_CONTACT_PENALTY,
    GOAL_REGION_SIGMAS,
    SUCCESS_BONUS,
    TREE_CONTACT_PENALTY,
)


def _outside(X, means, covariances, sigmas):
    """min_i max(0, m_i(x) - s) * det(Σ_i)^(1/4), by a plain loop over components."""
    best = np.full(X.shape[0], np.inf)
    for mu, cov in zip(means, covariances, strict=True):
        d = X - mu
        m = np.sqrt(np.sum(d * np.linalg.solve(cov, d.T).T, axis=1))
        best = np.minimum(best, np.maximum(m - sigmas, 0.0) * np.linalg.det(cov) ** 0.25)
    return best


def _drive(env, steps, rng):
    """Commands toward +x with noise; yields (positions before, step results) each step."""
    for _ in range(steps):
        if not env.agents:
            return
        actions = {a: np.clip(rng.normal([0.8, 0.0], 0.5), -1, 1) for a in env.agents}
        before = np.array(env.unwrapped.positions)
        t = env.unwrapped.t
        yield t, before, env.step(actions)


def _check_progress_reward(env, steps, sigmas=GOAL_REGION_SIGMAS, lead=0):
    """Each step's rewards against a plain recomputation; returns the summed |D change|.

    The progress term from :func:`_outside` on the arrays of the plan in force during the
    step (the goal's without a reference), ``lead`` steps ahead of its index (its last at
    most; no lead for the goal), regions of ``sigmas``; the contact terms from the infos.
    """
    env.reset(seed=3)
    base = env.unwrapped
    goal = base.forest.goal
    v_dt = base.config.max_speed * base.config.control_period
    rng = np.random.default_rng(0)
    contacts = np.zeros((base.config.n_agents, 2))
    checked, moved = 0, 0.0
    for _ in range(steps):
        traj, k = base.trajectory, base.plan_index()  # the plan in force during the step
        before = np.array(base.positions)
        actions = {a: np.clip(rng.normal([0.8, 0.0], 0.5), -1, 1) for a in env.agents}
        _, rewards, terms, _, infos = env.step(actions)
        if traj is None:
            targets = [(goal.means_, goal.covariances_)] * 2
        else:
            last = len(traj.means) - 1
            k0, k1 = min(k + lead, last), min(k + 1 + lead, last)
            targets = [
                (traj.means[k0], traj.covariances[k0]),
                (traj.means[k1], traj.covariances[k1]),
            ]
        d0 = _outside(before, *targets[0], sigmas)
        d1 = _outside(base.positions, *targets[1], sigmas)
        now = np.array([[infos[a]["tree_contacts"], infos[a]["agent_contacts"]] for a in infos])
        touch, contacts = now - contacts, now
        expected = (
            np.clip((d0 - d1) / v_dt, -1, 1)
            - TREE_CONTACT_PENALTY * touch[:, 0]
            - AGENT_CONTACT_PENALTY * touch[:, 1]
            + SUCCESS_BONUS * any(terms.values())
        )
        got = np.array([rewards[a] for a in base.possible_agents])
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
        checked += 1
        moved += np.abs(d0 - d1).sum()
        if not env.agents:
            break
    assert checked == steps
    return moved


def test_training_reward_is_the_change_of_distance_to_the_moving_plan():
    # PPO trains on the env's own reward: check it against a plain recomputation while the
    # plan moves (an agent that trails the plan must not be paid for it).
    env = forest_v0.parallel_env(n_agents=8, forest="forest-i", reference="snmm-di", max_steps=60)
    _check_progress_reward(env, 60)


@pytest.mark.parametrize(
    ("sigmas", "lead", "kwargs"),
    [
        (1.5, 0, {}),
        (None, 7, {}),
        (2.0, 12, {}),
        (None, 10_000, {}),  # beyond the plan's end: its last step throughout
        (1.5, 9, {"reference": None}),  # the goal: no lead
        (2.0, 5, {"replan_every": 15}),  # the plan in force, re-planned twice
    ],
)
def test_the_progress_region_and_lead_against_a_plain_recomputation(sigmas, lead, kwargs):
    # progress_sigmas and progress_lead move the target the progress term measures from:
    # the plan's components lead steps ahead (its last at most), their regions of sigmas
    # Mahalanobis units.
    weights = RewardWeights(progress_sigmas=sigmas, progress_lead=lead)
    config = {"forest": "forest-i", "reference": "snmm-di", **kwargs}
    env = forest_v1.parallel_env(n_agents=8, max_steps=40, reward_weights=weights, **config)
    s = GOAL_REGION_SIGMAS if sigmas is None else sigmas
    assert _check_progress_reward(env, 40, s, lead) > 0  # the progress term was not always 0
    if "replan_every" in kwargs:
        assert env.unwrapped.plan_index() < env.unwrapped.t  # a re-plan came into force


def test_the_default_progress_region_is_the_target_region_bit_for_bit():
    env = forest_v1.parallel_env(n_agents=20, forest="forest-ii", reference="snmm-di")
    env.reset(seed=1)
    base = env.unwrapped
    for _ in range(5):
        env.step({a: np.array([0.7, 0.2]) for a in env.agents})
        default = base.target_distance()
        np.testing.assert_array_equal(base.target_distance(GOAL_REGION_SIGMAS), default)
        np.testing.assert_array_equal(base.target_distance(None, 0), default)


def test_progress_weights_are_checked():
    with pytest.raises(ValueError, match="progress_sigmas"):
        RewardWeights(progress_sigmas=0.0)
    with pytest.raises(ValueError, match="progress_lead"):
        RewardWeights(progress_lead=-1)
    with pytest.raises(ValueError, match="progress_lead"):
        RewardWeights(progress_lead=2.5)


def test_reward_weights_change_only_the_contact_and_success_terms():
    # The same seed and actions give the same motion; the rewards differ from the default
    # weights' by the weight differences times the contacts the infos count.
    weights = RewardWeights(tree_contact=2.0, agent_contact=0.7, success=5.0)
    runs = []
    for w in (None, weights):
        kwargs = {} if w is None else {"reward_weights": w}
        env = forest_v1.parallel_env(
            n_agents=30, forest="forest-i", reference="snmm-di", max_steps=40, **kwargs
        )
        env.reset(seed=5)
        rng = np.random.default_rng(1)
        runs.append([(res[1], res[4]) for _, _, res in _drive(env, 40, rng)])
    contacts = np.zeros((30, 2))
    touched = 0
    for (r0, infos), (r1, _) in zip(*runs, strict=True):
        now = np.array([[infos[a]["tree_contacts"], infos[a]["agent_contacts"]] for a in infos])
        touch, contacts = now - contacts, now
        touched += touch.sum()
        got = np.array([r1[a] - r0[a] for a in infos])
        expected = -(2.0 - 0.5) * touch[:, 0] - (0.7 - 0.1) * touch[:, 1]
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    assert touched > 0
    with pytest.raises(ValueError, match="tree_contact"):
        RewardWeights(tree_contact=-1.0)
    with pytest.raises(ValueError, match="reward_weights"):
        forest_v1.parallel_env(n_agents=4, forest="forest-i", reward_weights=(1.0, 0.1, 10.0))


def test_the_clearance_term_against_a_plain_loop_over_trees_and_agents():
    # The clearance penalty recomputed by brute force over every tree and agent.
    weights = RewardWeights(clearance=0.8, clearance_margin=0.15)
    runs = []
    for w in (None, weights):
        kwargs = {} if w is None else {"reward_weights": w}
        env = forest_v1.parallel_env(
            n_agents=30, forest="forest-i", reference="snmm-di", max_steps=25, **kwargs
        )
        env.reset(seed=2)
        rng = np.random.default_rng(4)
        runs.append(
            [(res[1], env.unwrapped.positions.copy()) for _, _, res in _drive(env, 25, rng)]
        )
    forest = env.unwrapped.forest
    centres, radii = forest.tree_centers, forest.tree_radii
    r = env.unwrapped.config.agent_radius
    near_any = 0.0
    for (r0, _), (r1, P) in zip(*runs, strict=True):
        expected = np.zeros(len(P))
        for i, p in enumerate(P):
            tree_gap = min(np.hypot(*(p - c)) - R for c, R in zip(centres, radii, strict=True)) - r
            agent_gap = min(np.hypot(*(p - q)) for j, q in enumerate(P) if j != i) - 2 * r
            for gap in (tree_gap, agent_gap):
                expected[i] += min(max(1.0 - gap / 0.15, 0.0), 1.0)
        near_any += expected.sum()
        got = np.array([r0[a] - r1[a] for a in env.unwrapped.possible_agents])
        np.testing.assert_allclose(got, 0.8 * expected, rtol=0, atol=1e-9)
    assert near_any > 0
    with pytest.raises(ValueError, match="clearance_margin"):
        RewardWeights(clearance_margin=0.0)
