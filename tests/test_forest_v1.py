import hashlib
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test
from scipy.linalg import sqrtm
from scipy.stats import multivariate_normal

from agents import PotentialFieldPolicy
from planners import Circle
from swarm_env import Forest, ForestEnvV1, forest_v0, forest_v1, reference
from swarm_env.egocentric import OFFSET_SIGMAS, SENSING_RANGE
from swarm_env.forests import GOAL_COVARIANCE, GOAL_MEAN
from swarm_env.layouts import TRAINING_SEEDS, RandomForestSpec
from swarm_env.scenario import GOAL_REGION_SIGMAS

ROOT = Path(__file__).resolve().parents[1]
SMALL_SPEC = RandomForestSpec(n_trees=(5, 12), radius=(0.3, 0.6))


def small_env(**kwargs):
    args = {"n_agents": 12, "forest_spec": SMALL_SPEC, "max_steps": 40} | kwargs
    return forest_v1.parallel_env(**args)


def random_actions(env, rng):
    A = rng.uniform(-1, 1, size=(len(env.agents), 2)).astype(np.float32)
    return dict(zip(env.agents, A, strict=True))


def stacked(obs):
    return np.stack(list(obs.values()))


def layout_digest(forest):
    return hashlib.sha256(json.dumps(forest.to_dict(), sort_keys=True).encode()).hexdigest()


# -- PettingZoo's tests --------------------------------------------------------------------


def test_parallel_api():
    parallel_api_test(small_env(max_steps=15), num_cycles=20)


def test_parallel_seed():
    parallel_seed_test(lambda: small_env(max_steps=15), num_cycles=20)


def test_metadata_and_module():
    env = forest_v1.parallel_env(n_agents=3, forest="forest-ii", max_steps=5)
    assert env.metadata["name"] == "forest_v1" and forest_v0.ForestEnv.metadata["name"] == (
        "forest_v0"
    )
    aec = forest_v1.env(n_agents=3, forest="forest-ii", max_steps=5)
    aec.reset(seed=1)
    assert aec.agents == ["agent_0", "agent_1", "agent_2"]
    with pytest.raises(ValueError, match="unknown argument"):
        forest_v1.parallel_env(n_agent=3)


# -- the observation -----------------------------------------------------------------------


def test_space_does_not_depend_on_forest_or_swarm_size():
    a = forest_v1.parallel_env(n_agents=2, forest="forest-i", reference=None)
    b = forest_v1.parallel_env(n_agents=40, forest="forest-ii", reference=None)
    assert a.observation_space("agent_0") == b.observation_space("agent_0")
    assert a.observation_space("agent_0").shape == (13 + 2 * 4 + 2 * 4,)
    obs, _ = a.reset(seed=0)
    assert all(a.observation_space(k).contains(v) for k, v in obs.items())
    assert a.observation_space("agent_0") is a.observation_space("agent_1")


def _shifted_forest(shift):
    s = np.asarray(shift, dtype=float)
    trees = [Circle((9.0, 8.0), 0.7), Circle((12.0, 12.5), 1.0), Circle((15.0, 6.0), 0.5)]
    return Forest.from_parameters(
        trees=[Circle(tuple(np.asarray(t.center) + s), t.radius) for t in trees],
        start_means=np.array([[4.0, 7.0], [4.0, 13.0]]) + s,
        goal_means=np.array([GOAL_MEAN]) + s,
        bounds=np.array([[0.0, 0.0], [30.0, 20.0]]) + s,
        name="shifted",
    )


@pytest.mark.parametrize("ref", [None, "snmm-di"])
def test_translating_forest_and_agents_leaves_observations_unchanged(ref):
    shift = (7.0, -3.0)
    logs = []
    for s in [(0.0, 0.0), shift]:
        env = forest_v1.parallel_env(
            n_agents=25, forest=_shifted_forest(s), reference=ref, max_steps=50
        )
        obs, _ = env.reset(seed=4)
        rng = np.random.default_rng(0)
        log, positions = [stacked(obs)], [env.positions - np.asarray(s)]
        for _ in range(15):
            obs, *_ = env.step(random_actions(env, rng))
            log.append(stacked(obs))
            positions.append(env.positions - np.asarray(s))
        logs.append((np.array(log), np.array(positions)))
    (obs_a, pos_a), (obs_b, pos_b) = logs
    np.testing.assert_allclose(pos_a, pos_b, atol=1e-6)  # the same swarm, translated
    np.testing.assert_allclose(obs_a, obs_b, atol=2e-4)
    # forest_v0 on the same two forests does see the shift
    v0 = [forest_v0.parallel_env(n_agents=25, forest=_shifted_forest(s)) for s in [(0, 0), shift]]
    first = [stacked(e.reset(seed=4)[0]) for e in v0]
    assert np.abs(first[0][:, :2] - first[1][:, :2]).max() > 2.0


def _tiny_forest():
    # start means 1.5 m from the left wall, a tree 2.7 m to their right: walls and a tree
    # within range for some agents, the other tree out of range
    return Forest.from_parameters(
        trees=[Circle((4.5, 6.0), 0.5), Circle((15.0, 10.0), 1.0)],
        start_means=((1.5, 6.0), (1.5, 12.0)),
        start_covariances=(((0.15, 0.0), (0.0, 0.2)), ((0.2, 0.05), (0.05, 0.15))),
        goal_means=((26.0, 6.0), (26.0, 14.0)),
        goal_covariances=(GOAL_COVARIANCE, ((1.0, 0.2), (0.2, 1.0))),
        goal_weights=(0.4, 0.6),
        name="tiny",
    )


def _clip(r, limit):
    return r / max(np.linalg.norm(r), limit)


def _expected_observations(env, n_trees_obs, n_nb_obs):
    """Every column recomputed agent by agent, from scipy and brute force."""
    P, V = env.positions, env.velocities
    n = P.shape[0]
    forest = env.forest
    if env.trajectory is None:
        mix = forest.goal
        w, mu, cov = mix.weights_, mix.means_, mix.covariances_
        log_c = mix.log_normalizers_
        vel = np.zeros_like(mu)
        progress = 1.0
    else:
        traj = env.trajectory
        T = traj.means.shape[0]
        k = min(env.t, T - 1)
        w, mu, cov = traj.weights[k], traj.means[k], traj.covariances[k]
        log_c = env._pull_field.log_normalizers(k)
        vel = (
            (traj.means[k + 1] - traj.means[k]) / (traj.times[k + 1] - traj.times[k])
            if k + 1 < T
            else np.zeros_like(mu)
        )
        progress = min(1.0, env.t / (T - 1))
    centers, radii = forest.tree_centers, forest.tree_radii
    (x0, y0), (x1, y1) = forest.bounds
    rows = []
    for i in range(n):
        x = P[i]
        dens = [
            np.log(w[j]) + multivariate_normal(mu[j], cov[j]).logpdf(x) - log_c[j]
            for j in range(len(w))
        ]
        j = int(np.argmax(dens))
        z = np.real(sqrtm(np.linalg.inv(cov[j]))) @ (mu[j] - x)
        row = list(V[i] / env.config.max_speed)
        row += list(_clip(z, OFFSET_SIGMAS))
        row += [np.nan, np.nan]  # the pull: checked against forest_v0 separately
        row += list(vel[j] / env.config.max_speed)
        gaps = np.linalg.norm(centers - x, axis=1) - radii
        trees = []
        for t in np.argsort(gaps, kind="stable")[:n_trees_obs]:
            d = centers[t] - x
            trees.append(_clip(d * gaps[t] / np.linalg.norm(d), SENSING_RANGE))
        while len(trees) < n_trees_obs:
            trees.append(trees[-1] / np.linalg.norm(trees[-1]))
        others = [m for m in range(n) if m != i]
        dists = np.linalg.norm(P[others] - x, axis=1)
        nbs = [_clip(P[others[m]] - x, SENSING_RANGE) for m in np.argsort(dists)[:n_nb_obs]]
        while len(nbs) < n_nb_obs:
            nbs.append(nbs[-1] / np.linalg.norm(nbs[-1]))
        row += list(np.ravel(trees)) + list(np.ravel(nbs))
        row += list(np.clip([x[0] - x0, x1 - x[0], x[1] - y0, y1 - x[1]], 0, 2) / 2)
        row.append(progress)
        rows.append(row)
    return np.array(rows)


@pytest.mark.parametrize("ref", [None, "snmm-di"])
def test_every_column_against_an_independent_computation(ref):
    n = 4  # 3 other agents for 5 neighbour slots, 2 trees for 3 tree slots
    kwargs = {"n_agents": n, "forest": _tiny_forest(), "reference": ref, "max_steps": 200}
    env = forest_v1.parallel_env(n_tree_obs=3, n_neighbour_obs=5, **kwargs)
    v0 = forest_v0.parallel_env(**kwargs)
    obs, _ = env.reset(seed=3)
    obs0, _ = v0.reset(seed=3)
    seen_near_tree = seen_near_wall = False
    for step in range(12):
        got = stacked(obs)
        want = _expected_observations(env, 3, 5)
        mask = ~np.isnan(want)
        np.testing.assert_allclose(got[mask], want[mask].astype(np.float32), atol=2e-6)
        np.testing.assert_array_equal(got[:, 4:6], stacked(obs0)[:, 4:6])  # v0's pull
        assert np.all(np.abs(np.linalg.norm(got[:, 8:14].reshape(n, 3, 2), axis=2)) <= 1 + 1e-6)
        seen_near_tree |= bool((np.linalg.norm(got[:, 8:10], axis=1) < 0.99).any())
        seen_near_wall |= bool((got[:, -5] < 0.99).any())
        actions = {a: np.array([1.0, 0.3 * (-1) ** step], np.float32) for a in env.agents}
        obs, *_ = env.step(actions)
        obs0, *_ = v0.step(actions)
    assert seen_near_tree and seen_near_wall  # the case exercises the in-range readings


def test_a_swarm_of_one_and_a_forest_without_trees_read_nothing_near():
    forest = Forest.from_parameters(trees=[], name="empty")
    env = forest_v1.parallel_env(n_agents=1, forest=forest, reference=None)
    obs, _ = env.reset(seed=0)
    o = obs["agent_0"]
    np.testing.assert_array_equal(o[8 : 8 + 16].reshape(8, 2), np.tile([1.0, 0.0], (8, 1)))


# -- layouts per reset ---------------------------------------------------------------------


def _layouts(seed, resets=3, **kwargs):
    env = small_env(reference=None, **kwargs)
    digests = [env.reset(seed=seed) and layout_digest(env.forest)]
    for _ in range(resets - 1):
        env.reset()
        digests.append(layout_digest(env.forest))
    return digests, env


def test_same_seed_same_layouts_different_seed_different_layouts():
    a, env = _layouts(11)
    b, _ = _layouts(11)
    c, _ = _layouts(12)
    assert a == b
    assert len(set(a)) == 3  # a new layout at every reset
    assert not set(a) & set(c)
    seed = int(env.forest.name.rsplit("-s", 1)[1])
    assert seed in TRAINING_SEEDS


_LAYOUT_CODE = textwrap.dedent(
    """
    import hashlib, json
    import numpy as np
    from swarm_env import forest_v1
    from swarm_env.layouts import RandomForestSpec
    env = forest_v1.parallel_env(
        n_agents=12, forest_spec=RandomForestSpec(n_trees=(5, 12), radius=(0.3, 0.6)),
        max_steps=40,
    )
    h = hashlib.sha256()
    for i in range(3):
        obs, _ = env.reset(seed=21) if i == 0 else env.reset()
        h.update(json.dumps(env.forest.to_dict(), sort_keys=True).encode())
        h.update(env.positions.tobytes())
        h.update(np.stack(list(obs.values())).tobytes())
    digest = h.hexdigest()
    """
)


def test_layouts_and_plans_bit_identical_across_processes():
    here: dict = {}
    exec(_LAYOUT_CODE, here)
    there = subprocess.run(
        [sys.executable, "-c", _LAYOUT_CODE + "print(digest)"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=True,
    ).stdout.strip()
    assert there == here["digest"] and len(there) == 64


def test_a_new_layout_is_planned_and_its_trees_are_observed():
    env = small_env()
    env.reset(seed=5)
    first_plan = env.trajectory
    first_trees = env.trees
    env.reset()
    assert env.trajectory is not first_plan and env.trees is not first_trees
    assert env.trees.n_trees == len(env.forest.trees)
    np.testing.assert_array_equal(env.trajectory.means[0], env.forest.start.means_)


def test_fixed_forests_stay_fixed():
    forest = _tiny_forest()
    env = forest_v1.parallel_env(n_agents=5, forest=forest, reference=None)
    env.reset(seed=0)
    env.reset(seed=1)
    assert env.forest is forest
    env = forest_v1.parallel_env(n_agents=5, forest="forest-ii", reference=None)
    env.reset(seed=0)
    assert env.forest.name == "forest-ii"


def test_layout_reuse_keeps_each_layout_and_its_plan_for_that_many_episodes():
    env = small_env(layout_reuse=3)
    names, plans, starts = [], [], []
    for i in range(7):
        env.reset(seed=5) if i == 0 else env.reset()
        names.append(env.forest.name)
        plans.append(env.trajectory)
        starts.append(env.positions.copy())
    assert names[0:3] == [names[0]] * 3 and names[3:6] == [names[3]] * 3
    assert len({names[0], names[3], names[6]}) == 3
    assert plans[0] is plans[1] is plans[2] and plans[3] is not plans[2]
    assert not np.array_equal(starts[0], starts[1])  # new start positions each episode
    first = small_env()  # reuse 1 (the default): the same first layout from the same seed
    first.reset(seed=5)
    assert first.forest.name == names[0]
    env.reset()  # the eighth episode, second on the third layout ...
    env.reset(seed=5)  # ... but a seeded reset draws anew, as the first did
    assert env.forest.name == names[0]
    np.testing.assert_array_equal(env.positions, starts[0])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"forest": "forest-i", "layout_reuse": 2}, "layout_reuse is only used"),
        ({"layout_reuse": 0}, "layout_reuse"),
        ({"forest": "forest-i", "forest_spec": RandomForestSpec()}, "forest_spec"),
        ({"forest_spec": {"n_trees": (1, 2)}}, "forest_spec must be"),
        ({"forest": "forest-iii"}, "forest"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ForestEnvV1(n_agents=3, **kwargs)


# -- the reference's costs -----------------------------------------------------------------


def test_normalisers_are_computed_per_time_and_match_the_whole_batch(monkeypatch):
    from planners import numerics

    monkeypatch.setattr(reference, "MIX_CHUNK_VALUES", 1)  # one time per call
    env = small_env()
    env.reset(seed=2)
    field = env._pull_field
    assert field._have_mix.sum() == 1  # the reset needed time 0 only
    T, K = field.means.shape[:2]
    times = np.arange(0, T, 7)  # one batch of many times, as the up-front version computed
    lazy = np.stack([field.log_normalizers(k) for k in times])
    quad = field._occupancy.quadrature(field._resolution)
    _, nodes, log_q = numerics.free_nodes(quad)
    batch = numerics.grid_log_normalizers(
        nodes,
        log_q,
        quad.cell_area,
        field.means[times].reshape(-1, 2),
        field._prec_chol[times].reshape(-1, 2, 2),
    ).reshape(times.size, K)
    w = field._log_weights[times]
    # The lazy normalisers of axis-aligned components are summed by factors
    # (numerics.separable_log_normalizers): the batch's values up to rounding.
    np.testing.assert_allclose(w - lazy, w - batch, rtol=0, atol=1e-12)


def test_plan_cache_keeps_the_most_recently_used(monkeypatch):
    monkeypatch.setattr(reference, "PLAN_CACHE_SIZE", 2)
    reference.clear_cache()
    forests = [_shifted_forest((0.0, float(d))) for d in (0, 1, 2)]

    def plan(f):
        return reference.plan(
            f, "snmm-di", max_speed=1.0, dt=0.1, planner_kwargs={}, sigmas=GOAL_REGION_SIGMAS
        )

    a, b = plan(forests[0]), plan(forests[1])
    assert plan(forests[0]) is a  # a hit, and now the most recent
    plan(forests[2])  # evicts forests[1], the least recently used
    assert len(reference._CACHE) == 2
    assert plan(forests[0]) is a and plan(forests[1]) is not b
    reference.clear_cache()


# -- the paper's controller ----------------------------------------------------------------


def test_potential_field_policy_crosses_a_random_forest_on_v1():
    spec = RandomForestSpec(n_trees=(4, 6), radius=(0.3, 0.4))
    env = forest_v1.parallel_env(n_agents=30, forest_spec=spec, max_steps=800)
    obs, _ = env.reset(seed=1)
    policy = PotentialFieldPolicy(env)  # reads this layout: build it after the reset
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terms, truncs, infos = env.step(policy(obs))
        terminated, truncated = any(terms.values()), any(truncs.values())
    assert terminated and not truncated
    assert np.mean([i["in_goal"] for i in infos.values()]) >= 0.95
