"""The reward PPO trains on (forest_v0): the change of distance to the moving plan."""

import numpy as np

from swarm_env import forest_v0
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


def test_training_reward_is_the_change_of_distance_to_the_moving_plan():
    # PPO trains on the env's own reward: check it against a plain recomputation while the
    # plan moves (an agent that trails the plan must not be paid for it).
    env = forest_v0.parallel_env(n_agents=8, forest="forest-i", reference="snmm-di", max_steps=60)
    env.reset(seed=3)
    base = env.unwrapped
    traj = base.trajectory
    v_dt = base.config.max_speed * base.config.control_period
    rng = np.random.default_rng(0)
    contacts = np.zeros((8, 2))
    checked = 0
    for t, before, (_, rewards, terms, _, infos) in _drive(env, 60, rng):
        after = base.positions
        k0, k1 = min(t, len(traj.means) - 1), min(t + 1, len(traj.means) - 1)
        d0 = _outside(before, traj.means[k0], traj.covariances[k0], GOAL_REGION_SIGMAS)
        d1 = _outside(after, traj.means[k1], traj.covariances[k1], GOAL_REGION_SIGMAS)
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
    assert checked == 60
