import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test, render_test
from pettingzoo.utils.conversions import parallel_to_aec
from surface_gaps import brute_tree_gaps

from planners import Circle
from swarm_env import Forest, forest_v0
from swarm_env.forest_env import GOAL_REGION_SIGMAS, SUCCESS_BONUS, ForestEnv

ROOT = Path(__file__).resolve().parents[1]


def small_env(**kwargs):
    args = {"n_agents": 20, "forest": "forest-ii", "max_steps": 60} | kwargs
    return forest_v0.parallel_env(**args)


def random_actions(env, rng):
    A = rng.uniform(-1, 1, size=(len(env.agents), 2)).astype(np.float32)
    return dict(zip(env.agents, A, strict=True))


def test_parallel_api():
    parallel_api_test(small_env(max_steps=40), num_cycles=50)


def test_parallel_seed():
    parallel_seed_test(lambda: small_env(max_steps=30), num_cycles=40)


def test_render_through_aec():
    def env_fn(render_mode=None):
        return parallel_to_aec(small_env(n_agents=4, forest="forest-i", render_mode=render_mode))

    with pytest.warns(UserWarning, match="interactive matplotlib backend"):
        render_test(env_fn)


def test_aec_env_module_function():
    aec = forest_v0.env(n_agents=3, max_steps=5)
    aec.reset(seed=1)
    assert aec.agents == ["agent_0", "agent_1", "agent_2"]


def _rollout(seed, steps, n_agents=30):
    env = small_env(n_agents=n_agents, max_steps=steps + 10)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    obs_log, rew_log, pos_log = [np.stack(list(obs.values()))], [], [env.positions.copy()]
    for _ in range(steps):
        obs, rew, *_ = env.step(random_actions(env, rng))
        obs_log.append(np.stack(list(obs.values())))
        rew_log.append(np.array(list(rew.values())))
        pos_log.append(env.positions.copy())
    return np.array(obs_log), np.array(rew_log), np.array(pos_log)


def test_same_seed_identical_over_500_steps_and_different_seed_differs():
    a, b, c = _rollout(5, 500), _rollout(5, 500), _rollout(6, 20)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[2][:21], c[2])


_HASH_CODE = textwrap.dedent(
    """
    import hashlib, numpy as np
    from swarm_env import forest_v0
    env = forest_v0.parallel_env(n_agents=25, forest="forest-ii", max_steps=100)
    env.reset(seed=9)
    rng = np.random.default_rng(1)
    for _ in range(60):
        A = rng.uniform(-1, 1, (25, 2)).astype(np.float32)
        env.step(dict(zip(env.agents, A)))
    digest = hashlib.sha256(env.positions.tobytes()).hexdigest()
    """
)


def test_bit_identical_across_processes():
    here: dict = {}
    exec(_HASH_CODE, here)
    there = subprocess.run(
        [sys.executable, "-c", _HASH_CODE + "print(digest)"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=True,
    ).stdout.strip()
    assert there == here["digest"] and len(there) == 64


def test_spaces_are_shared_objects():
    env = small_env()
    assert env.observation_space("agent_0") is env.observation_space("agent_7")
    assert env.action_space("agent_0") is env.action_space("agent_0")
    assert env.observation_space("agent_0").shape == (6 + 2 * 4 + 2 * 4 + 1,)


def test_start_positions_free_and_not_overlapping():
    env = forest_v0.parallel_env(n_agents=300, forest="forest-ii")
    env.reset(seed=3)
    P = env.positions
    assert brute_tree_gaps(P, env.forest.tree_centers, env.forest.tree_radii).min() > 0.05
    D = np.linalg.norm(P[:, None] - P[None], axis=2)
    np.fill_diagonal(D, np.inf)
    assert D.min() > 0.1
    # Drawn from the start mixture: both components used, near their means.
    labels = env.forest.start.predict(P)
    assert 100 < np.sum(labels == 0) < 200


def test_observation_layout_against_brute_force():
    env = small_env(n_agents=40)
    obs, _ = env.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, *_ = env.step(random_actions(env, rng))
    O = np.stack([obs[a] for a in env.possible_agents]).astype(np.float64)
    P, V = env.positions, env.velocities
    np.testing.assert_allclose(O[:, 0:2], P, atol=1e-5)
    np.testing.assert_allclose(O[:, 2:4], V, atol=1e-5)
    np.testing.assert_array_equal(O[:, 4:6], 0.0)  # no reference
    C, R = env.forest.tree_centers, env.forest.tree_radii
    gaps = brute_tree_gaps(P, C, R)
    for n in range(P.shape[0]):
        near = np.argsort(gaps[n])[:4]
        surface = [(C[j] - P[n]) / np.linalg.norm(C[j] - P[n]) * gaps[n, j] for j in near]
        np.testing.assert_allclose(O[n, 6:14], np.ravel(surface), atol=1e-4)
        d = np.linalg.norm(P - P[n], axis=1)
        d[n] = np.inf
        nb = np.argsort(d)[:4]
        np.testing.assert_allclose(O[n, 14:22], np.ravel(P[nb] - P[n]), atol=1e-4)
    np.testing.assert_allclose(O[:, 22], 5 / 60, atol=1e-7)


def test_out_of_range_commands_are_clipped_to_top_speed():
    forest = Forest.from_parameters(trees=[Circle((15.0, 10.0), 1.0)])
    env = forest_v0.parallel_env(n_agents=2, forest=forest, agent_collisions=False)
    env.reset(seed=0)
    before = env.positions.copy()
    env.step({"agent_0": np.array([5.0, 0.0]), "agent_1": np.array([-3.0, 3.0])})
    step = env.positions - before
    np.testing.assert_allclose(step[0], [0.1, 0.0], atol=1e-9)
    np.testing.assert_allclose(step[1], [-0.1 / np.sqrt(2), 0.1 / np.sqrt(2)], atol=1e-9)


def _state(env):
    return (env.positions.copy(), env.velocities.copy(), env.t, list(env.agents), env.state())


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda a: a.pop("agent_3"), r"missing \['agent_3'\]"),
        (lambda a: a.update(agent_99=np.zeros(2)), r"unexpected \['agent_99'\]"),
        (lambda a: a.update(agent_2=np.array([np.nan, 0.0])), "NaN or infinite.*agent_2"),
        (lambda a: a.update(agent_1=np.array([np.inf, 0.0])), "NaN or infinite.*agent_1"),
        (lambda a: a.update(agent_4=np.zeros(3)), r"actions\['agent_4'\] must be 2 numbers"),
        (lambda a: a.update(agent_0="fast"), r"actions\['agent_0'\] must be 2 numbers"),
        (lambda a: a.update(agent_5=np.zeros((1, 2))), r"actions\['agent_5'\]"),
        (lambda a: a.update(agent_7=[0.5, None]), r"actions\['agent_7'\]"),
        (lambda a: a.update(agent_3=("1", "2")), r"actions\['agent_3'\]"),
        (lambda a: a.update(agent_2=np.array([1j, 0.0])), r"actions\['agent_2'\]"),
    ],
)
def test_bad_actions_raise_and_leave_state_unchanged(edit, match):
    env = small_env(n_agents=8)
    env.reset(seed=0)
    env.step(dict.fromkeys(env.agents, np.array([0.5, 0.1])))
    before = _state(env)
    actions = dict.fromkeys(env.agents, np.zeros(2))
    edit(actions)
    with pytest.raises(ValueError, match=match):
        env.step(actions)
    after = _state(env)
    for x, y in zip(before, after, strict=True):
        np.testing.assert_array_equal(x, y)


def test_actions_must_be_a_dict():
    env = small_env(n_agents=3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="dict"):
        env.step(np.zeros((3, 2)))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_agent": 5}, r"unknown argument\(s\) \['n_agent'\]"),
        ({"n_agents": 0}, "n_agents"),
        ({"n_agents": 2.5}, "n_agents"),
        ({"forest": "forest-iii"}, "forest must be one of"),
        ({"reference": "rrt"}, r"reference must be one of \[None, 'snmm-di'"),
        ({"reference": {}}, "reference must be one of"),
        ({"forest": ["forest-i"]}, "forest must be one of"),
        ({"render_mode": "ansi"}, "render_mode"),
        ({"max_steps": 0}, "max_steps"),
        ({"agent_radius": -1}, "agent_radius"),
        ({"agent_radius": 0.2}, "larger than the radius"),
        ({"agent_radius": "0.05"}, "agent_radius must be a finite number"),
        ({"agent_radius": True}, "agent_radius must be a finite number"),
        ({"max_speed": "1"}, "max_speed must be a finite number"),
        ({"success_fraction": "0.9"}, "success_fraction must be a finite number"),
        ({"n_tree_obs": True}, "n_tree_obs must be an integer"),
        ({"verbose": 1}, "verbose must be True or False"),
        ({"max_steps": 10, "max_cycles": 20}, "max_cycles is PettingZoo's name for max_steps"),
        ({"max_cycles": 0}, "max_cycles must be an integer >= 1; got 0"),
        ({"max_cycles": True}, "max_cycles must be an integer >= 1; got True"),
        ({"max_cycles": 2.5}, "max_cycles must be an integer >= 1; got 2.5"),
        ({"max_speed": float("nan")}, "max_speed"),
        ({"substeps": 1}, "raise substeps"),
        ({"success_fraction": 1.5}, "success_fraction"),
        ({"agent_collisions": "yes"}, "agent_collisions"),
        ({"planner_kwargs": {"a": 1}}, "planner_kwargs given but reference is None"),
        (
            {"reference": "snmm-di", "planner_kwargs": {"n_step": 5}},
            r"planner_kwargs \['n_step'\] are not arguments of .*plan_displacement",
        ),
        (
            {"reference": "snmm-di", "planner_kwargs": {"verbose": True}},
            r"planner_kwargs \['verbose'\]",
        ),
        ({"reference": "gmm-apf", "planner_kwargs": {"start": None}}, r"\['start'\]"),
        ({"physics_threads": 3}, "physics_threads must be an integer >= 1 and <= 2; got 3"),
        ({"physics_threads": True}, "physics_threads must be an integer"),
    ],
)
def test_bad_constructor_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        forest_v0.parallel_env(**kwargs)


def test_config_numbers_are_stored_as_plain_numbers():
    cfg = small_env(n_agents=np.int64(3), max_speed=1, agent_collisions=np.bool_(False)).config
    assert type(cfg.n_agents) is int and cfg.n_agents == 3
    assert type(cfg.max_speed) is float and cfg.max_speed == 1.0
    assert cfg.agent_collisions is False


def test_truncation_at_max_steps():
    env = small_env(n_agents=5, max_steps=3)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for t in range(3):
        _, _, term, trunc, _ = env.step(random_actions(env, rng))
        assert all(v == (t == 2) for v in trunc.values())
        assert not any(term.values())
    assert env.agents == []
    with pytest.raises(ValueError, match="episode has ended"):
        env.step({})


def test_success_terminates_everyone_with_the_bonus():
    # A goal equal to the start: the swarm starts inside the goal region.
    means = ((4.0, 7.0), (4.0, 13.0))
    covs = (((1.0, 0.0), (0.0, 1.5)),) * 2
    forest = Forest.from_parameters(
        trees=[Circle((15.0, 10.0), 1.0)],
        goal_means=means,
        goal_covariances=covs,
        goal_weights=(0.5, 0.5),
    )
    env = forest_v0.parallel_env(n_agents=50, forest=forest, success_fraction=0.9)
    env.reset(seed=4)
    m = env._goal_regions.mahalanobis(env.positions).min(axis=1)
    assert np.mean(m <= GOAL_REGION_SIGMAS) >= 0.9  # independent check of the premise
    _, rew, term, trunc, infos = env.step(dict.fromkeys(env.agents, np.zeros(2)))
    assert all(term.values()) and not any(trunc.values())
    assert env.agents == []
    assert min(rew.values()) >= SUCCESS_BONUS - 1.0 - 0.6
    assert sum(i["in_goal"] for i in infos.values()) >= 45


def test_progress_reward_and_infos():
    forest = Forest.from_parameters(trees=[Circle((15.0, 16.0), 1.0)])
    env = forest_v0.parallel_env(n_agents=2, forest=forest, agent_collisions=False)
    env.reset(seed=0)
    # Toward the goal (26, 10) at full speed from far away: progress close to +1; away: -1.
    toward = np.array([26.0, 10.0]) - env.positions
    toward /= np.linalg.norm(toward, axis=1, keepdims=True)
    _, rew, _, _, infos = env.step({"agent_0": toward[0], "agent_1": -toward[1]})
    assert rew["agent_0"] > 0.8 and rew["agent_1"] < -0.8
    assert infos["agent_0"]["path_length"] == pytest.approx(0.1, abs=1e-9)
    assert infos["agent_0"]["tree_contacts"] == 0 and infos["agent_0"]["agent_contacts"] == 0


def test_tree_contacts_are_counted_and_penalised():
    forest = Forest.from_parameters(trees=[Circle((9.0, 10.0), 0.5)])
    env = forest_v0.parallel_env(n_agents=1, forest=forest, max_steps=200)
    env.reset(seed=0)
    for _ in range(150):
        d = np.array([9.0, 10.0]) - env.positions[0]
        _, rew, *_, infos = env.step({"agent_0": d / np.linalg.norm(d)})
    assert infos["agent_0"]["tree_contacts"] > 50
    assert rew["agent_0"] < 0  # pressed against the tree: penalty, no progress


def test_state_layout():
    env = small_env(n_agents=6)
    env.reset(seed=1)
    s = env.state()
    assert s.shape == env.state_space.shape == (4 * 6 + 1,)
    np.testing.assert_allclose(s[:12].reshape(6, 2), env.positions, atol=1e-5)
    assert env.state_space.contains(s)


def test_use_before_reset_is_an_error():
    env = small_env()
    with pytest.raises(RuntimeError, match="reset"):
        env.state()


def test_rgb_array_frame_shows_agents():
    env = small_env(n_agents=50, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    blue = (frame[..., 2] > 120) & (frame[..., 0] < 80)
    assert blue.sum() >= 20  # agents are drawn in blue
    env.step(dict.fromkeys(env.agents, np.array([1.0, 0.0])))
    assert not np.array_equal(env.render(), frame)
    env.close()


def test_forest_object_accepted():
    forest = Forest.from_parameters(trees=[Circle((15.0, 10.0), 1.0)], name="one-tree")
    env = ForestEnv(n_agents=3, forest=forest)
    env.reset(seed=0)
    assert env.forest is forest and env.k_trees == 1


@pytest.fixture(scope="module")
def di_env():
    env = forest_v0.parallel_env(n_agents=30, forest="forest-i", reference="snmm-di")
    env.reset(seed=0)
    return env


def test_reference_is_the_retimed_plan(di_env):
    env = di_env
    ref = env.reference
    np.testing.assert_array_equal(ref.means_, env.trajectory.means[env.t])
    assert env.planned_trajectory.planner == "snmm-di"
    assert env.planned_trajectory.n_steps >= 1
    # No component mean moves faster than the agents' top speed.
    step = np.linalg.norm(np.diff(env.trajectory.means, axis=0), axis=2)
    assert step.max() <= 1.0 * 0.1 + 1e-9
    # Both start components end on the single goal component.
    np.testing.assert_allclose(env.trajectory.means[-1], [[26.0, 10.0]] * 2, atol=1e-6)


def test_reference_plans_are_cached(di_env):
    other = forest_v0.parallel_env(n_agents=5, forest="forest-i", reference="snmm-di")
    other.reset(seed=3)
    assert other.trajectory is di_env.trajectory


def test_plan_cache_tells_parameters_apart(di_env):
    # A slower swarm needs its own re-timing: twice the control periods for the same path.
    slow = forest_v0.parallel_env(n_agents=5, forest="forest-i", reference="snmm-di", max_speed=0.5)
    slow.reset(seed=0)
    assert slow.trajectory is not di_env.trajectory
    assert slow.trajectory.means.shape[0] > 1.8 * di_env.trajectory.means.shape[0]
    coarse = forest_v0.parallel_env(
        n_agents=5,
        forest="forest-i",
        reference="snmm-di",
        planner_kwargs={"step_length": 0.05},
    )
    coarse.reset(seed=0)
    assert coarse.planned_trajectory is not di_env.planned_trajectory
    assert coarse.planned_trajectory.n_steps < di_env.planned_trajectory.n_steps


def _outside_distance(X, means, covariances, sigmas=GOAL_REGION_SIGMAS):
    """D(x) written out: min over components of (Mahalanobis - sigmas)+ * det(Sigma)^(1/4)."""
    out = []
    for m, C in zip(means, covariances, strict=True):
        d = X - m
        maha = np.sqrt(np.einsum("ni,ij,nj->n", d, np.linalg.inv(C), d))
        out.append(np.maximum(maha - sigmas, 0.0) * np.linalg.det(C) ** 0.25)
    return np.min(out, axis=0)


def test_progress_is_measured_against_the_moving_plan(di_env):
    # Agents that stand still while the planned region leaves them must lose reward: the
    # progress term is D_t(x_t) - D_{t+1}(x_{t+1}). (It compared both positions with the
    # target of t+1, which paid 0 for standing still and +1 a step for trailing the plan.)
    env = forest_v0.parallel_env(
        n_agents=5, forest="forest-i", reference="snmm-di", agent_collisions=False
    )
    env.reset(seed=0)
    T = env.trajectory
    assert T is di_env.trajectory  # the cached plan
    X = env.positions.copy()
    total = np.zeros(5)
    for t in range(40):
        _, rew, *_ = env.step(dict.fromkeys(env.agents, np.zeros(2)))
        np.testing.assert_array_equal(env.positions, X)
        D0 = _outside_distance(X, T.means[t], T.covariances[t])
        D1 = _outside_distance(X, T.means[t + 1], T.covariances[t + 1])
        expect = np.clip((D0 - D1) / 0.1, -1.0, 1.0)
        got = np.array([rew[a] for a in env.possible_agents])
        np.testing.assert_allclose(got, expect, atol=1e-9)
        total += got
    assert np.sum(total < -1.0) >= 3  # the agents the plan has left behind have paid


def test_pull_matches_finite_differences_of_the_reference_density(di_env):
    env = di_env
    obs, _ = env.reset(seed=1)
    for _ in range(30):
        obs, *_ = env.step({a: o[4:6] for a, o in obs.items()})
    ref = env.reference
    P = env.positions
    far = brute_tree_gaps(P, env.forest.tree_centers, env.forest.tree_radii).min(axis=1) > 0.01
    h = 1e-5
    dx, dy = np.array([h, 0.0]), np.array([0.0, h])
    g = np.stack(
        [
            (ref.score_samples(P + dx) - ref.score_samples(P - dx)) / (2 * h),
            (ref.score_samples(P + dy) - ref.score_samples(P - dy)) / (2 * h),
        ],
        axis=1,
    )
    expect = g / np.maximum(1.0, np.linalg.norm(g, axis=1, keepdims=True))
    got = np.stack([obs[a][4:6] for a in env.possible_agents])
    np.testing.assert_allclose(got[far], expect[far], atol=2e-4)


def test_following_the_pull_makes_progress(di_env):
    env = di_env
    obs, _ = env.reset(seed=2)
    total = 0.0
    start = env.positions[:, 0].mean()
    for _ in range(60):
        obs, rew, *_ = env.step({a: o[4:6] for a, o in obs.items()})
        total += np.mean(list(rew.values()))
    assert env.positions[:, 0].mean() > start + 3.0


def test_pull_of_a_one_component_plan_matches_finite_differences():
    import planners
    from swarm_env.reference import PullField

    forest = Forest.from_parameters(
        trees=[Circle((15.0, 10.0), 1.0)],
        start_means=((4.0, 10.0),),
        start_covariances=(((1.0, 0.3), (0.3, 1.5)),),
        start_weights=(1.0,),
    )
    timed = planners.plan_displacement_interpolation(forest.start, forest.goal).retime(1.0, 0.1)
    field = PullField(timed, GOAL_REGION_SIGMAS)
    rng = np.random.default_rng(0)
    X = rng.uniform([1, 1], [29, 19], size=(200, 2))
    X = X[np.linalg.norm(X - [15.0, 10.0], axis=1) > 1.1]
    h = 1e-5
    ex, ey = np.array([h, 0.0]), np.array([0.0, h])
    for k in (0, field.n_times // 2):
        ref = timed.at(k)
        fd = np.stack(
            [
                (ref.score_samples(X + ex) - ref.score_samples(X - ex)) / (2 * h),
                (ref.score_samples(X + ey) - ref.score_samples(X - ey)) / (2 * h),
            ],
            axis=1,
        )
        np.testing.assert_allclose(field.gradient(X, k), fd, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("seed", [True, -1, 1.5, "0"])
def test_reset_refuses_a_seed_that_is_not_an_integer_at_least_0(seed):
    env = forest_v0.parallel_env(n_agents=5)
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        env.reset(seed=seed)


def test_more_agents_than_the_start_region_holds_fail_before_any_allocation():
    # 2**40 agents: one name each would take terabytes; the env refuses at once, naming
    # the start region's capacity.
    from swarm_env import make_forest
    from swarm_env.scenario import start_capacity

    capacity = start_capacity(make_forest("forest-i"), 0.05)
    with pytest.raises(ValueError, match=rf"could not place {2**40} agents .* at most {capacity}"):
        forest_v0.parallel_env(n_agents=2**40)
    with pytest.raises(ValueError, match=f"at most {capacity} agents"):
        forest_v0.parallel_env(n_agents=capacity + 1)
    assert forest_v0.parallel_env(n_agents=capacity).n_agents == capacity  # built, not reset


def test_start_capacity_is_the_densest_packing_of_the_two_sigma_ellipses():
    # Two components of standard deviations (1, sqrt 1.5) m: ellipses of area 4 π sqrt(1.5)
    # each, agents 0.05 m in radius kept 0.01 m apart (discs of radius 0.055 m), hexagonal
    # packing π / (2 sqrt 3).
    from swarm_env import forest_ii, scaled_forest
    from swarm_env.scenario import start_capacity

    area = 2 * 4 * np.pi * np.sqrt(1.5)
    fits = np.pi / (2 * np.sqrt(3)) * area / (np.pi * 0.055**2)
    assert start_capacity(forest_ii(), 0.05) == int(fits) == 2937
    assert start_capacity(scaled_forest(3000), 0.05) == int(10 * fits)  # 10 times the area


def test_physics_threads_reach_the_world():
    env = small_env(physics_threads=2)
    env.reset(seed=0)
    assert env.world.threads == 2 and env.world.space.threaded
    env = small_env()
    env.reset(seed=0)
    assert env.world.threads == 1 and not env.world.space.threaded


def test_sensing_is_formed_once_a_step_and_needs_a_reset():
    from swarm_env.sensing import sense

    env = forest_v0.parallel_env(n_agents=20, forest="forest-ii", max_steps=5)
    with pytest.raises(RuntimeError, match="reset"):
        env.sensing()
    env.reset(seed=0)
    first = env.sensing()
    assert env.sensing() is first  # the observation's, shared
    env.step(dict.fromkeys(env.agents, np.array([1.0, 0.0])))
    now = env.sensing()
    assert now is not first
    want = sense(env.trees, env.positions, env.trees.k, env.config.n_neighbour_obs)
    for got, expect in zip(now, want, strict=True):
        np.testing.assert_array_equal(got, expect)
