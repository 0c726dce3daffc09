"""The safety shield (swarm_env.shield, agents.shielded): exactness, the clearance property, edges.

Independent checks: the projections against a brute-force search over a grid of commands,
the predicted clearance against the one-period model written out here, and the wrapper's
answers against the policy's own.
"""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.shielded import Shielded, wear_shield
from swarm_env.sensing import TreeIndex, sense
from swarm_env.shield import (
    ShieldConfig,
    agent_constraints,
    project,
    project_one,
    shield_velocities,
    tree_constraints,
    wall_constraints,
)

R_AGENT, DT, V = 0.05, 0.1, 1.0
BOUNDS = ((0.0, 0.0), (4.0, 3.0))


def _grid(V=1.0, n=401):
    g = np.linspace(-V, V, n)
    G = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    return G[np.sum(G * G, axis=1) <= V * V]


GRID = _grid()


def _random_constraints(rng, n, K, b_low=-1.0, b_high=0.6):
    angle = rng.uniform(0, 2 * np.pi, (n, K))
    a = np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    return a, rng.uniform(b_low, b_high, (n, K))


def test_project_is_the_nearest_feasible_command_of_a_grid_search():
    rng = np.random.default_rng(0)
    u = rng.uniform(-1.3, 1.3, (150, 2))
    a, b = _random_constraints(rng, 150, 3)
    v, feasible = project(u, a, b, V)
    checked = 0
    for i in range(u.shape[0]):
        ok = ((GRID @ a[i].T) >= b[i]).all(axis=1)
        if not ok.any():  # a feasible sliver may hold no grid point
            continue
        assert feasible[i]
        checked += 1
        assert (a[i] @ v[i] >= b[i] - 1e-9).all() and v[i] @ v[i] <= 1 + 1e-9
        best = np.sum((GRID[ok] - u[i]) ** 2, axis=1).min()
        assert np.sum((v[i] - u[i]) ** 2) <= best + 1e-12  # no grid command is nearer
    assert checked > 70


@pytest.mark.parametrize("speed", [None, 1.0])
def test_project_one_closed_form_against_a_grid_search(speed):
    rng = np.random.default_rng(1)
    n = 150
    u = rng.uniform(-1, 1, (n, 2))
    u /= np.maximum(1.0, np.linalg.norm(u, axis=1))[:, None]  # inside the disc
    a, b = _random_constraints(rng, n, 1, -1.0, 0.95)
    v = project_one(u, a[:, 0], b[:, 0], speed)
    G, h = (GRID, 2.0 / 400) if speed is not None else (_grid(3.0, 801), 6.0 / 800)
    for i in range(n):
        ok = G @ a[i, 0] >= b[i, 0]
        d = np.sqrt(np.sum((G[ok] - u[i]) ** 2, axis=1).min())
        dv = np.linalg.norm(v[i] - u[i])
        assert a[i, 0] @ v[i] >= b[i, 0] - 1e-12
        # the grid's best, to a few spacings (a chord's end is a narrow wedge)
        assert dv <= d + 1e-12 and dv >= d - 10 * h
    # and project agrees with the closed form
    if speed is not None:
        np.testing.assert_allclose(project(u, a, b, speed)[0], v, atol=1e-12)


def test_project_one_when_the_line_misses_the_disc():
    v = project_one([[0.2, 0.5]], [[1.0, 0.0]], [1.4], 1.0)
    np.testing.assert_allclose(v, [[1.0, 0.0]])
    v, feasible = project([[0.2, 0.5]], [[[1.0, 0.0]]], [[1.4]], 1.0)
    assert not feasible[0]
    # θ = 1 / 1.4 to within 1/256: the point of the chord a . v = 1.4 θ on u's side
    assert 1.0 - 1.4 / 256 <= v[0, 0] <= 1.0 and v[0, 1] >= 0.0
    assert np.linalg.norm(v) <= 1.0 + 1e-9


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_feasible_commands_come_back_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    a, b = _random_constraints(rng, 50, 4, -1.0, -0.2)
    u = rng.uniform(-1, 1, (50, 2)) * 0.1  # |u| <= 0.15: a . u >= -0.15 >= every b
    v, feasible = project(u.copy(), a, b, V)
    assert feasible.all()
    assert v.tobytes() == u.tobytes()


def _scene(rng, n_agents, n_trees):
    """Random trees, agents anywhere (even inside trees), velocities and commands."""
    (x0, y0), (x1, y1) = BOUNDS
    centers = np.column_stack([rng.uniform(x0, x1, n_trees), rng.uniform(y0, y1, n_trees)])
    radii = rng.uniform(0.1, 0.5, n_trees)
    X = np.column_stack([rng.uniform(x0, x1, n_agents), rng.uniform(y0, y1, n_agents)])
    # some agents right at a tree's surface, some pairs almost touching
    k = n_agents // 4
    t = rng.integers(0, n_trees, k)
    angle = rng.uniform(0, 2 * np.pi, k)
    gap = rng.uniform(-0.02, 0.05, k)
    X[:k] = centers[t] + (radii[t] + R_AGENT + gap)[:, None] * np.column_stack(
        [np.cos(angle), np.sin(angle)]
    )
    X[k : 2 * k] = X[2 * k : 3 * k] + rng.uniform(-0.1, 0.1, (k, 2))
    X = np.clip(X, x0 + 0.01, x1 - 0.01)
    vel = rng.uniform(-1, 1, (n_agents, 2)) * 0.7
    u = rng.uniform(-1, 1, (n_agents, 2))
    u /= np.maximum(1.0, np.linalg.norm(u, axis=1))[:, None]
    trees = TreeIndex(centers, radii, BOUNDS, k=n_trees)
    return X, vel, u, sense(trees, X, n_trees, 3), trees


def _slack(u, X, vel, sensed, config):
    """a_k . u - b_k of every constraint, written out from the one-period model (n, K)."""
    c, r = config, R_AGENT
    cols = []
    # trees: predicted gap h + dt n . u must stay >= m + (1 - γ)(h - m)
    d = sensed.tree_distances[:, : c.k_trees]
    n_hat = sensed.tree_away[:, : c.k_trees] / d[..., None]
    h = sensed.tree_gaps[:, : c.k_trees] - r
    predicted = h + DT * np.einsum("nkd,nd->nk", n_hat, u)
    cols.append((predicted - c.margin - (1 - c.gain) * (h - c.margin)) / DT)
    if c.walls:
        (x0, y0), (x1, y1) = BOUNDS
        for coord, lo, hi in ((0, x0, x1), (1, y0, y1)):
            low = X[:, coord] - lo <= hi - X[:, coord]
            h = np.where(low, X[:, coord] - lo, hi - X[:, coord]) - r
            step = np.where(low, u[:, coord], -u[:, coord]) * DT
            cols.append(((h + step - c.margin - (1 - c.gain) * (h - c.margin)) / DT)[:, None])
    if c.k_agents:
        j = sensed.neighbour_index[:, : c.k_agents]
        rel = X[:, None] - X[j]
        dist = np.linalg.norm(rel, axis=2)
        n_hat = rel / dist[..., None]
        h = dist - 2 * r
        # the pair's predicted gap with the other agent at its velocity, agent i's half of
        # the change the pair needs: ORCA's split
        B = -c.gain * (h - c.agent_margin) / DT
        share = 0.5 * (B + np.einsum("nkd,nkd->nk", n_hat, vel[:, None] + vel[j]))
        cols.append(np.einsum("nkd,nd->nk", n_hat, u) - share)
    return np.concatenate(cols, axis=1)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.sampled_from([1.0, 0.5, 0.2]),
    st.sampled_from([0.0, 0.02, 0.05]),
    st.booleans(),
)
def test_shielded_command_never_predicts_less_clearance(seed, gain, margin, with_agents):
    rng = np.random.default_rng(seed)
    X, vel, u, sensed, trees = _scene(rng, 40, 6)
    config = ShieldConfig(
        margin=margin, agent_margin=margin, gain=gain, k_trees=6, k_agents=3 if with_agents else 0
    )
    v, feasible = shield_velocities(
        u,
        X,
        vel,
        sensed,
        BOUNDS,
        agent_radius=R_AGENT,
        control_period=DT,
        max_speed=V,
        config=config,
    )
    assert np.isfinite(v).all() and (np.linalg.norm(v, axis=1) <= V + 1e-9).all()
    raw, shielded = _slack(u, X, vel, sensed, config), _slack(v, X, vel, sensed, config)
    worst_raw = np.minimum(raw.min(axis=1), 0.0)
    worst = np.minimum(shielded.min(axis=1), 0.0)
    f = feasible
    assert (worst[f] >= -1e-7).all()  # every constraint holds where one command does
    assert (worst[f] >= worst_raw[f] - 1e-7).all()
    unchanged = f & (worst_raw >= 0) & (np.linalg.norm(u, axis=1) <= V)
    assert np.array_equal(v[unchanged], u[unchanged])
    # without agents and with γ = 1 the clearance itself: the true gap after one period
    # (|x + u dt - c| - R - r, not the first-order one) never falls below min(raw's, m)
    if not with_agents and gain == 1.0:

        def true_gap(w):
            Y = X + w * DT
            gaps, _ = trees.query(Y, trees.k)
            (x0, y0), (x1, y1) = BOUNDS
            walls = np.column_stack([Y[:, 0] - x0, x1 - Y[:, 0], Y[:, 1] - y0, y1 - Y[:, 1]])
            return np.minimum(gaps.min(axis=1), walls.min(axis=1)) - R_AGENT

        assert (true_gap(v)[f] >= np.minimum(true_gap(u)[f], margin) - 1e-7).all()


def test_infeasible_keeps_the_tangential_motion():
    # pressed between two surfaces closer than their margins (push-outs 0.3 m/s each way)
    a = np.array([[[1.0, 0.0], [-1.0, 0.0]]])
    b = np.array([[0.3, 0.3]])
    v, feasible = project([[0.7, 0.7]], a, b, V)
    assert not feasible[0]
    np.testing.assert_allclose(v, [[0.0, 0.7]], atol=1e-12)  # θ = 0: approach neither


def test_infeasible_rows_never_approach_a_surface_too_close():
    rng = np.random.default_rng(5)
    u = rng.uniform(-1, 1, (500, 2))
    a, b = _random_constraints(rng, 500, 5, -0.5, 0.9)
    b[:, 4] = -np.inf  # no constraint
    a[::7, 3] = 0.0  # no direction, no constraint
    b[::7, 3] = -np.inf
    v, feasible = project(u, a, b, V)
    assert (~feasible).sum() > 50
    assert np.isfinite(v).all()
    assert (np.einsum("nkd,nd->nk", a, v) >= np.minimum(b, 0.0) - 1e-9).all()
    assert (np.abs(v[~feasible]) > 0).any(axis=1).mean() > 0.5  # not a halt by default


def test_degenerate_scenes_give_finite_commands():
    trees = TreeIndex([[1.0, 1.0], [2.5, 1.5]], [0.3, 0.4], BOUNDS, k=2)
    X = np.array(
        [
            [1.0, 1.0],  # at a tree's centre
            [1.35, 1.0],  # disc touching the tree's surface
            [1.3, 1.0],  # centre on the surface
            [3.0, 2.5],  # two coincident agents
            [3.0, 2.5],
            [0.05, 0.05],  # touching two walls
            [3.0, 0.2],
        ]
    )
    sensed = sense(trees, X, 2, 2)
    for u in (np.zeros_like(X), np.tile([[-1.0, -1.0]], (7, 1)), np.tile([[1.0, 0.0]], (7, 1))):
        v, _ = shield_velocities(
            u,
            X,
            np.zeros_like(X),
            sensed,
            BOUNDS,
            agent_radius=R_AGENT,
            control_period=DT,
            max_speed=V,
            config=ShieldConfig(k_agents=2),
        )
        assert np.isfinite(v).all() and (np.linalg.norm(v, axis=1) <= V + 1e-9).all()
    # zero command, nothing too close: nothing to do
    far = np.array([[2.0, 2.6]])
    v, ok = shield_velocities(
        np.zeros((1, 2)),
        far,
        np.zeros((1, 2)),
        sense(trees, far, 2, 0),
        BOUNDS,
        agent_radius=R_AGENT,
        control_period=DT,
        max_speed=V,
        config=ShieldConfig(),
    )
    assert ok[0] and (v == 0).all()


def test_constraint_builders_match_the_geometry():
    trees = TreeIndex([[1.0, 1.0]], [0.3], BOUNDS, k=1)
    X = np.array([[1.5, 1.0], [1.5, 1.3]])
    sensed = sense(trees, X, 1, 1)
    a, b = tree_constraints(sensed, R_AGENT, DT, 0.02, 1.0, 1)
    np.testing.assert_allclose(a[0, 0], [1.0, 0.0])
    np.testing.assert_allclose(b[0, 0], -(0.5 - 0.3 - 0.05 - 0.02) / DT)
    a, b = wall_constraints(X, BOUNDS, R_AGENT, DT, 0.02, 0.5)
    np.testing.assert_allclose(a[0], [[1.0, 0.0], [0.0, 1.0]])  # x = 0 and y = 0 nearer
    np.testing.assert_allclose(b[0], -0.5 * (np.array([1.5, 1.0]) - 0.05 - 0.02) / DT)
    vel = np.array([[0.0, 0.4], [0.0, -0.2]])
    a, b = agent_constraints(X, vel, sensed, R_AGENT, DT, 0.01, 1.0, 1)
    np.testing.assert_allclose(a[:, 0], [[0.0, -1.0], [0.0, 1.0]])
    B = -(0.3 - 0.1 - 0.01) / DT
    np.testing.assert_allclose(b[:, 0], [0.5 * (B - 0.2), 0.5 * (B + 0.2)])
    # the two halves add up to the pair's constraint a . (u_0 - u_1) >= B
    np.testing.assert_allclose(b[0, 0] + b[1, 0], B)


@pytest.mark.parametrize(
    "field, value",
    [("margin", -0.1), ("agent_margin", float("nan")), ("gain", 0.0), ("gain", 1.5)],
)
def test_config_refuses_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        ShieldConfig(**{field: value})
    with pytest.raises(ValueError, match="k_trees"):
        ShieldConfig(k_trees=-1)
    with pytest.raises(ValueError, match="walls"):
        ShieldConfig(walls=1)


@pytest.fixture(scope="module")
def env():
    from swarm_env import forest_v0

    e = forest_v0.parallel_env(n_agents=60, forest="forest-ii", max_steps=40)
    e.reset(seed=2)
    return e


def test_the_wrapper_keeps_the_policy_s_unchanged_commands(env):
    from agents import RandomPolicy

    env.reset(seed=2)
    policy = RandomPolicy(env, 0)
    shielded = Shielded(RandomPolicy(env, 0), env)
    observations = env.reset(seed=2)[0]
    for _ in range(10):
        raw = policy(observations)
        out = shielded(observations)
        assert list(out) == list(raw)
        changed = shielded.last_changed
        for i, agent in enumerate(env.possible_agents):
            if changed[i]:
                assert np.linalg.norm(out[agent]) <= 1.0 + 1e-6
            else:
                assert out[agent].tobytes() == raw[agent].tobytes()
        observations, *_ = env.step(out)


def test_the_array_path_equals_the_dict_path(env):
    from agents import PotentialFieldPolicy

    env.reset(seed=2)
    shielded = Shielded(PotentialFieldPolicy(env), env, ShieldConfig(k_agents=3))
    observations, _ = env.reset(seed=2)
    for _ in range(5):
        A = shielded.act_arrays()
        D = shielded(observations)
        assert np.stack([D[a] for a in env.possible_agents]).tobytes() == A.tobytes()
        observations, *_ = env.step(D)


def test_a_dict_policy_has_an_array_path_when_shielded(env):
    # A policy file (or any dict-in dict-out callable) has no act_arrays of its own.
    from agents import PotentialFieldPolicy

    inner = PotentialFieldPolicy(env)

    def by_dict(observations):
        return inner(observations)

    arrays = Shielded(by_dict, env, ShieldConfig(k_agents=3))
    dicts = Shielded(by_dict, env, ShieldConfig(k_agents=3))
    observations, _ = env.reset(seed=2)
    for _ in range(5):
        stacked = np.stack([observations[a] for a in env.possible_agents])
        A = arrays.act_arrays(stacked)
        D = dicts(observations)
        assert np.stack([D[a] for a in env.possible_agents]).tobytes() == A.tobytes()
        observations, *_ = env.step(D)


def test_off_is_the_policy_itself_and_on_needs_every_agent(env):
    from agents import RandomPolicy

    policy = RandomPolicy(env, 0)
    assert wear_shield(policy, env, None) is policy
    on = wear_shield(policy, env, ShieldConfig())
    assert isinstance(on, Shielded) and on.config == ShieldConfig()
    observations, _ = env.reset(seed=2)
    with pytest.raises(ValueError, match="every agent"):
        on({"agent_0": observations["agent_0"]})
    with pytest.raises(ValueError, match="config"):
        Shielded(policy, env, dataclasses.asdict(ShieldConfig()))
    with pytest.raises(ValueError, match="act_arrays"):
        on.act_arrays()
