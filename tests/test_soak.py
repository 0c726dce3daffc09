"""Soak tests (slow): long forest_v1 runs with random layouts, resets and actions.

No NaN in observations or rewards, no agent through the walls, and resident memory that
stays flat once the per-layout caches hold what the run uses.
"""

import gc
import os

import numpy as np
import pytest

from swarm_env import forest_v0, forest_v1

pytestmark = pytest.mark.slow


def _rss_mb() -> float:
    """Resident memory of this process, MB (from /proc/self/statm)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _random_actions(env, rng):
    """Uniform actions in each agent's box, with the box's corners now and then."""
    actions = {}
    for agent in env.agents:
        space = env.action_space(agent)
        a = rng.uniform(space.low, space.high)
        if rng.random() < 0.1:
            a = np.where(rng.random(a.shape) < 0.5, space.low, space.high)
        actions[agent] = a.astype(space.dtype)
    return actions


def _check_step(env, obs, rewards):
    for agent, o in obs.items():
        assert np.isfinite(o).all(), f"non-finite observation for {agent}"
    assert all(np.isfinite(r) for r in rewards.values()), "non-finite reward"
    (x0, y0), (x1, y1) = env.forest.bounds
    P = env.positions
    r = env.config.agent_radius
    assert np.isfinite(P).all()
    # Inside the walls, a body sunk into a wall by at most the contacts' 1 cm (test_world).
    beyond = np.maximum.reduce(
        [x0 + r - P[:, 0], P[:, 0] - (x1 - r), y0 + r - P[:, 1], P[:, 1] - (y1 - r)]
    )
    assert beyond.max() <= 0.01, f"an agent {beyond.max():.3g} m into a wall"


def test_forest_v1_soak_random_layouts_resets_and_actions():
    env = forest_v1.parallel_env(n_agents=30, max_steps=300)
    rng = np.random.default_rng(12)
    layouts = [int(s) for s in rng.integers(2**31, size=6)]  # six random layouts
    steps, resets, rss = 0, 0, []
    for _ in range(3):  # the same layouts three times: the caches fill in the first pass
        for seed in layouts:
            obs, _ = env.reset(seed=seed)
            resets += 1
            _check_step(env, obs, {})
            while env.agents:
                obs, rewards, _, _, _ = env.step(_random_actions(env, rng))
                steps += 1
                _check_step(env, obs, rewards)
                if rng.random() < 1 / 150:  # a reset in mid-episode, unseeded
                    obs, _ = env.reset()
                    resets += 1
                    _check_step(env, obs, {})
        gc.collect()
        rss.append(_rss_mb())
    env.close()
    assert steps > 2000 and resets > 18
    # Passes 2 and 3 run what pass 1 ran (the unseeded mid-episode resets draw new layouts,
    # whose plans the bounded plan cache holds): memory must not climb with the steps.
    assert rss[2] - rss[1] < 40.0, f"RSS after each pass (MB): {rss}"


def test_building_and_dropping_envs_keeps_memory_flat():
    def build_and_drop():
        env = forest_v0.parallel_env(n_agents=10, forest="forest-i")
        env.reset(seed=0)
        env.close()

    for _ in range(3):
        build_and_drop()
    gc.collect()
    before = _rss_mb()
    for _ in range(20):
        build_and_drop()
    gc.collect()
    # A forest's grid constants alone take about 4 MB: 20 kept alive would be 80 MB.
    assert _rss_mb() - before < 20.0
