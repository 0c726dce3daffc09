"""The closed loop through the env (swarm_env.closed_loop): re-planning, disturbances."""

import copy
import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import swarm_env
from swarm_env.disturbances import (
    FailureConfig,
    GoalShiftConfig,
    MovingTreesConfig,
    SensingNoiseConfig,
    WindConfig,
)
from swarm_env.events import ContactEvents
from swarm_env.replanning import ReplanConfig

N = 40
STEPS = 25
BASE = dict(n_agents=N, forest="forest-ii", reference="snmm-di")
LOOP_KEYS = ("replan_step", "replan_seconds", "working", "replan_skipped")


def _commands(steps, seed=5):
    """Commands with no feedback from the episode: right with a random wobble."""
    rng = np.random.default_rng(seed)
    return np.array([0.6, 0.0]) + 0.4 * rng.uniform(-1.0, 1.0, (steps, N, 2))


def _episode(env, seed=3, steps=STEPS):
    """Everything an episode returns (observations, rewards, positions, infos), per step."""
    obs, info = env.reset_arrays(seed=seed)
    out = [(obs, info, env.positions)]
    for a in _commands(steps):
        obs, rewards, term, trunc, info = env.step_arrays(a)
        out.append((obs, rewards, env.positions, info, term, trunc))
    return out


def _assert_same(a, b, skip=("replan_seconds",)):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            if isinstance(u, dict):
                assert sorted(u) == sorted(v)
                for key in u:
                    if key not in skip:
                        np.testing.assert_array_equal(u[key], v[key], err_msg=key)
            else:
                np.testing.assert_array_equal(u, v)


OFF = {
    "replan_every": dict(replan_every=0, replan=ReplanConfig(warm_start=False)),
    "wind": dict(wind=WindConfig(speed=0.0, gust=0.0)),
    "failures": dict(failures=FailureConfig(0.0)),
    "moving_trees": dict(moving_trees=MovingTreesConfig(0.0)),
    "sensing_noise": dict(sensing_noise=SensingNoiseConfig(0.0)),
    "goal_shift": dict(goal_shift=GoalShiftConfig(0.0)),
    "all None": dict(
        wind=None, failures=None, moving_trees=None, sensing_noise=None, goal_shift=None
    ),
}


@pytest.mark.parametrize("off", list(OFF.values()), ids=list(OFF))
def test_each_disturbance_off_is_absent_bit_for_bit(off):
    plain = swarm_env.make("forest_v0", **BASE)
    other = swarm_env.make("forest_v0", **BASE, **off)
    a, b = _episode(plain), _episode(other)
    _assert_same(a, b)
    assert not any(key in a[-1][3] for key in LOOP_KEYS)
    assert plain.np_random.bit_generator.state == other.np_random.bit_generator.state


def test_a_disturbance_off_beside_one_on_is_absent_bit_for_bit():
    on = dict(failures=FailureConfig(0.2, 2, 10), replan_every=10)
    a = _episode(swarm_env.make("forest_v0", **BASE, **on))
    b = _episode(
        swarm_env.make("forest_v0", **BASE, **on, wind=WindConfig(), goal_shift=GoalShiftConfig())
    )
    _assert_same(a, b)


ALL_ON = dict(
    replan_every=10,
    wind=WindConfig(speed=0.3, gust=0.1),
    failures=FailureConfig(0.2, 2, 15),
    moving_trees=MovingTreesConfig(0.3, speed=0.4),
    sensing_noise=SensingNoiseConfig(0.05),
    goal_shift=GoalShiftConfig(3.0, 5, 12),
)

_PROBE = """
import hashlib, numpy as np, swarm_env
from test_closed_loop import ALL_ON, BASE, _digest, _episode
print(_digest(_episode(swarm_env.make("forest_v0", **BASE, **ALL_ON))))
"""


def _digest(episode):
    h = hashlib.sha256()
    for row in episode:
        for u in row:
            if isinstance(u, dict):
                for key in sorted(u):
                    if key != "replan_seconds":
                        h.update(np.ascontiguousarray(u[key]).tobytes())
            else:
                h.update(np.ascontiguousarray(u).tobytes())
    return h.hexdigest()


def test_the_same_seed_gives_the_same_disturbed_episode_in_another_process():
    out = subprocess.run(  # run from tests/, where `python -c` finds this module
        [sys.executable, "-c", _PROBE],
        capture_output=True,
        text=True,
        check=True,
        cwd=Path(__file__).parent,
    ).stdout.strip()
    env = swarm_env.make("forest_v0", **BASE, **ALL_ON)
    episode = _episode(env)
    assert out == _digest(episode)
    info = episode[-1][3]
    assert (info["replan_step"] == 20).all() and info["replan_seconds"][0] > 0
    assert info["working"].sum() == N - round(0.2 * N)
    assert _digest(_episode(env, seed=4)) != out  # another seed, another episode


def test_a_moved_goal_is_the_end_of_the_next_plan_and_the_goal_region():
    shift = GoalShiftConfig(3.0, 4, 5)  # moves at step 4
    env = swarm_env.make("forest_v0", **BASE, replan_every=10, goal_shift=shift)
    env.reset_arrays(seed=1)
    goal = env.forest.goal
    commands = _commands(10)
    for a in commands[:9]:
        env.step_arrays(a)
    moved = env._loop.goal
    shift_vector = env._loop.disturbances.goal_shift.shift
    np.testing.assert_allclose(np.linalg.norm(shift_vector), 3.0)
    np.testing.assert_allclose(moved.means_, np.asarray(goal.means_) + shift_vector)
    # Before the re-plan the plan (open loop so far) still ends at the old goal.
    ends = env.trajectory.means[-1]  # each start component ends at the goal's one component
    np.testing.assert_allclose(ends, np.broadcast_to(goal.means_, ends.shape), atol=1e-9)
    # The goal region is the moved one already (an independent Mahalanobis test).
    P = env.positions
    d = P[:, None, :] - np.asarray(moved.means_)[None]
    m2 = np.einsum("nki,kij,nkj->nk", d, np.linalg.inv(moved.covariances_), d)
    np.testing.assert_array_equal(env.in_goal(), (m2 <= 3.0**2).any(axis=1))
    _, _, _, _, info = env.step_arrays(commands[9])
    assert (info["replan_step"] == 10).all()
    ends, spreads = env.trajectory.means[-1], env.trajectory.covariances[-1]
    np.testing.assert_allclose(ends, np.broadcast_to(moved.means_, ends.shape), atol=1e-9)
    np.testing.assert_allclose(
        spreads, np.broadcast_to(moved.covariances_, spreads.shape), atol=1e-9
    )
    # The re-plan starts where the agents are: its first means are the fit's.
    np.testing.assert_allclose(env.trajectory.means[0], env._loop.last.start.means_)
    assert env.reference is not None and env._reference_index(10) == 0


def test_the_pull_switches_at_the_re_plan_and_the_step_reward_uses_the_plan_before():
    env = swarm_env.make("forest_v0", **BASE, replan_every=5)
    plain = swarm_env.make("forest_v0", **BASE)
    env.reset_arrays(seed=2)
    plain.reset_arrays(seed=2)
    commands = _commands(5)
    for a in commands:
        obs, rewards, *_ = env.step_arrays(a)
        obs0, rewards0, *_ = plain.step_arrays(a)
    # The re-plan's own draw aside, the step's reward is the open loop's (same plan in force)
    np.testing.assert_array_equal(rewards, rewards0)
    np.testing.assert_array_equal(env.positions, plain.positions)
    # and the observation's pull is the new plan's (columns 4, 5), formed independently.
    pull = env._loop.last.field.at(env.positions, 0).pull()
    np.testing.assert_allclose(obs[:, 4:6], pull.astype(np.float32))
    assert not np.allclose(obs[:, 4:6], obs0[:, 4:6])


class _Env:
    """The least an event detector reads: sensing of far-apart agents, goal and working sets."""

    def __init__(self, in_goal, working):
        self._in, self._working = np.array(in_goal), np.array(working)
        self.n_agents = self._in.size
        self.trees = type("T", (), {"k": 0})()
        self.config = type("C", (), {"agent_radius": 0.05, "success_fraction": 0.95})()

    def sensing(self):
        n = self.n_agents
        return type("S", (), {"neighbour_distances": np.full((n, 1), 10.0)})()

    def in_goal(self):
        return self._in

    def working(self):
        return self._working


@pytest.mark.parametrize(
    ("in_goal", "working", "success"),
    [
        ([1, 1, 1, 0, 0], [1, 1, 1, 0, 0], True),  # the failed ones are out of the count
        ([1, 1, 1, 0, 0], [1, 1, 1, 1, 1], False),
        ([1, 1, 1, 1, 0], [1, 1, 1, 1, 0], True),
        ([1, 1, 1, 0, 0], [1, 1, 1, 1, 0], False),
        ([0, 0, 0, 0, 0], [0, 0, 0, 0, 0], False),  # nobody works: no success, no NaN
    ],
)
def test_success_counts_the_working_agents(in_goal, working, success):
    events = ContactEvents()(_Env(np.array(in_goal, bool), np.array(working, bool)))
    assert events.success is success


def test_failed_agents_stop_and_leave_the_working_set_through_the_env():
    env = swarm_env.make("forest_v0", **BASE, failures=FailureConfig(0.25, 1, 3))
    env.reset_arrays(seed=0)
    commands = _commands(8)
    for a in commands[:3]:
        env.step_arrays(a)
    _, _, _, _, info = env.step_arrays(commands[3])
    failed = ~info["working"]
    assert failed.sum() == round(0.25 * N)
    before = env.positions[failed].copy()
    for a in commands[4:]:
        _, _, _, _, info = env.step_arrays(a)
    np.testing.assert_array_equal(env.positions[failed], before)
    np.testing.assert_array_equal(info["working"], ~failed)


def test_sensing_noise_reaches_the_observation_only():
    noisy = swarm_env.make("forest_v0", **BASE, sensing_noise=SensingNoiseConfig(0.05))
    plain = swarm_env.make("forest_v0", **BASE)
    a, b = _episode(noisy), _episode(plain)
    for x, y in zip(a[1:], b[1:], strict=True):
        np.testing.assert_array_equal(x[1], y[1])  # rewards: the truth
        np.testing.assert_array_equal(x[2], y[2])  # positions: the truth
    error = np.concatenate([x[0][:, :2] - x[2] for x in a[1:]])  # observed - true position
    assert abs(error.std() - 0.05) < 0.005 and abs(error.mean()) < 0.005
    np.testing.assert_array_equal(a[-1][0][:, 2:4], b[-1][0][:, 2:4])  # velocities: true


def test_a_closed_loop_env_deep_copies_and_continues_bit_identically():
    env = swarm_env.make("forest_v0", **BASE, **ALL_ON)
    env.reset_arrays(seed=6)
    commands = _commands(24)
    for a in commands[:12]:
        env.step_arrays(a)
    twin = copy.deepcopy(env)
    for a in commands[12:]:
        x, y = env.step_arrays(a), twin.step_arrays(a)
        for u, v in zip(x[:4], y[:4], strict=True):
            np.testing.assert_array_equal(u, v)
    np.testing.assert_array_equal(env.positions, twin.positions)


def test_moving_trees_start_where_the_layout_has_them_and_move():
    env = swarm_env.make("forest_v0", **BASE, moving_trees=MovingTreesConfig(0.3, speed=0.4))
    env.reset_arrays(seed=0)
    centres = np.array([c.center for c in env.forest.trees])
    np.testing.assert_array_equal(env.world.tree_positions, centres[env.world.moving_trees])
    for a in _commands(5):
        env.step_arrays(a)
    moved = np.array([c.center for c in env.world.current_trees()])
    assert env.world.moving_trees.size and not np.array_equal(moved, centres)
    # The sensing follows the trees now: the nearest surface gap of each agent, by brute force.
    P = env.positions
    radii = np.array([c.radius for c in env.forest.trees])
    gaps = np.hypot(*(P[:, None] - moved[None]).transpose(2, 0, 1)) - radii
    np.testing.assert_allclose(env.sensing().tree_gaps[:, 0], gaps.min(axis=1), atol=1e-9)


@pytest.mark.parametrize(
    ("arguments", "name"),
    [
        (dict(replan_every=10), "replan_every"),
        (dict(reference="snmm-di", replan_every=-1), "replan_every"),
        (dict(reference="snmm-di", replan=5), "replan"),
        (dict(wind=0.3), "wind"),
        (dict(failures="a few"), "failures"),
        (dict(wind=WindConfig(speed=9.0, gust=0.5)), "wind"),  # would tunnel through a disc
        (dict(goal_shift=GoalShiftConfig(80.0)), "goal_shift.distance"),
    ],
)
def test_bad_closed_loop_arguments_name_the_field(arguments, name):
    with pytest.raises(ValueError, match=name):
        swarm_env.make("forest_v0", n_agents=N, **arguments).reset_arrays(seed=0)


def test_the_paper_controller_follows_the_plan_in_force_after_a_re_plan():
    from agents import PotentialFieldPolicy

    env = swarm_env.make("forest_v0", **BASE, replan_every=5)
    env.reset_arrays(seed=2)
    policy = PotentialFieldPolicy(env)
    for a in _commands(7):
        env.step_arrays(a)
    assert env.plan_index() == 2  # two periods after the re-plan at step 5
    followed = policy.reference()
    np.testing.assert_array_equal(followed.means, env._loop.last.trajectory.means[2])
    np.testing.assert_array_equal(followed.means, np.asarray(env.reference.means_))


def test_a_reset_after_a_disturbed_episode_is_a_fresh_reset():
    played = swarm_env.make("forest_v0", **BASE, **ALL_ON)
    played.reset_arrays(seed=0)
    for a in _commands(24):  # trees moved, agents failed, the goal moved, two re-plans
        played.step_arrays(a)
    assert played._loop.last is not None
    fresh = swarm_env.make("forest_v0", **BASE, **ALL_ON)
    _assert_same(_episode(played, seed=5, steps=12), _episode(fresh, seed=5, steps=12))


def test_a_re_plan_the_fit_or_planner_refuses_keeps_the_plan_and_is_counted(monkeypatch):
    import swarm_env.closed_loop as closed_loop

    def refuse(*args, **kwargs):
        raise ValueError("start component 1 has free mass 0.000989 < 1e-3")

    monkeypatch.setattr(closed_loop, "replan", refuse)
    env = swarm_env.make("forest_v0", **BASE, replan_every=5)
    plain = swarm_env.make("forest_v0", **BASE)
    a, b = _episode(env, steps=12), _episode(plain, steps=12)
    for x, y in zip(a[1:], b[1:], strict=True):  # the episode of the open loop
        for u, v in zip(x[:3], y[:3], strict=True):
            np.testing.assert_array_equal(u, v)
    info = a[-1][3]
    assert (info["replan_step"] == -1).all() and (info["replan_skipped"] == 2).all()


def test_building_a_re_planning_env_leaves_the_blas_threads_alone():
    from threadpoolctl import threadpool_info

    def blas_threads():
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    before = blas_threads()
    env = swarm_env.make("forest_v0", **BASE, replan_every=10)
    assert blas_threads() == before
    env.reset_arrays(seed=0)
    for a in _commands(12):
        env.step_arrays(a)  # a re-plan at step 10 limits BLAS to one thread, then restores
    assert blas_threads() == before
