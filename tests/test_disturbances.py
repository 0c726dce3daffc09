"""Disturbances (swarm_env.disturbances) on the pymunk world, without an env around them."""

import math
import subprocess
import sys

import numpy as np
import pytest

from planners import Circle
from swarm_env import forest_i, forest_ii
from swarm_env.disturbances import (
    GUST_CAP,
    Disturbances,
    FailureConfig,
    GoalShiftConfig,
    MovingTreesConfig,
    SensingNoiseConfig,
    WindConfig,
)
from swarm_env.passages import REGION_SIGMAS
from swarm_env.world import COLLISION_SLOP, SwarmWorld


def _grid_positions(forest, spacing=0.4):
    """Agents on a grid over the forest's free space (clear of trees by 0.1 m)."""
    (x0, y0), (x1, y1) = forest.bounds
    xs, ys = np.meshgrid(
        np.arange(x0 + 0.5, x1 - 0.4, spacing), np.arange(y0 + 0.5, y1 - 0.4, spacing)
    )
    P = np.stack([xs.ravel(), ys.ravel()], axis=1)
    gaps = (
        np.hypot(*(P[:, None] - forest.tree_centers[None]).transpose(2, 0, 1)) - forest.tree_radii
    )
    return P[gaps.min(axis=1) > 0.15]


def _all_on(fraction_trees=0.3):
    return dict(
        wind=WindConfig(speed=0.3, gust=0.2),
        failures=FailureConfig(0.2, 2, 30),
        moving_trees=MovingTreesConfig(fraction_trees, speed=0.4, travel=2.0),
        sensing_noise=SensingNoiseConfig(0.05),
        goal_shift=GoalShiftConfig(3.0, 5, 20),
    )


def _rollout(disturbances, forest, P, steps, seed=0):
    """Positions after each step of agents commanded to drift right, shape (steps, n, 2)."""
    world = SwarmWorld(forest.trees, forest.bounds, P)
    rng = np.random.default_rng(seed)
    disturbances.reset(rng, world, forest)
    command = np.tile([0.3, 0.05], (P.shape[0], 1))
    out = []
    for t in range(steps):
        world.step(disturbances.before_physics(t, rng, world, command))
        out.append(world.positions)
    return np.array(out), rng, world


@pytest.mark.parametrize(
    "configs",
    [
        {},
        dict(
            wind=WindConfig(),
            failures=FailureConfig(),
            moving_trees=MovingTreesConfig(),
            sensing_noise=SensingNoiseConfig(),
            goal_shift=GoalShiftConfig(),
        ),
    ],
    ids=["none", "zero-strength"],
)
def test_off_is_absent_bit_for_bit(configs):
    forest = forest_i()
    P = _grid_positions(forest, 1.0)
    plain = SwarmWorld(forest.trees, forest.bounds, P)
    command = np.tile([0.3, 0.05], (P.shape[0], 1))
    expected = []
    for _ in range(15):
        plain.step(command)
        expected.append(plain.positions)
    d = Disturbances(**configs)
    assert not d.active
    got, rng, world = _rollout(d, forest, P, 15)
    np.testing.assert_array_equal(got, np.array(expected))
    # Nothing was drawn from the generator, and the answers are the undisturbed ones.
    assert rng.bit_generator.state == np.random.default_rng(0).bit_generator.state
    assert d.before_physics(3, rng, world, command) is command
    assert d.goal_at(10) is forest.goal and d.trees_now(world) is forest.trees
    assert d.occupancy_now(world) is forest.occupancy
    assert d.observed(rng, P) is P
    assert d.working(world).all()


def test_steady_wind_moves_idle_agents_by_its_velocity():
    forest = forest_i()
    P = np.array([[3.0, 3.0], [4.0, 16.0]])
    d = Disturbances(wind=WindConfig(speed=0.4, direction=math.pi / 3))
    world = SwarmWorld(forest.trees, forest.bounds, P)
    rng = np.random.default_rng(0)
    d.reset(rng, world, forest)
    for t in range(10):
        world.step(d.before_physics(t, rng, world, np.zeros((2, 2))))
    shift = 0.4 * 1.0 * np.array([math.cos(math.pi / 3), math.sin(math.pi / 3)])  # 1 s
    np.testing.assert_allclose(world.positions, P + shift, atol=1e-12)


def test_gusts_have_the_stated_spread_and_correlation_time():
    # The Ornstein-Uhlenbeck gust: stationary std `gust` per component and lag-1
    # autocorrelation exp(-dt / gust_time). Over 40,000 periods with a correlation of 0.95
    # the effective sample size is ~1,000 per component: the estimates below hold within
    # ~4 standard errors (std: ~2.3%; correlation: ~0.005).
    gust, tau, dt = 0.3, 2.0, 0.1
    d = Disturbances(wind=WindConfig(speed=0.0, gust=gust, gust_time=tau))
    world = SwarmWorld([], ((0.0, 0.0), (30.0, 20.0)), [[5.0, 5.0]])
    rng = np.random.default_rng(3)
    d.reset(rng, world, forest_i())
    g = np.array([d.wind.before_physics(t, rng, world) for t in range(40_000)])
    assert np.hypot(g[:, 0], g[:, 1]).max() <= GUST_CAP * gust + 1e-12
    np.testing.assert_allclose(g.std(axis=0), gust, rtol=0.1)
    a = math.exp(-dt / tau)
    for c in range(2):
        x = g[:, c] - g[:, c].mean()
        assert abs(float(x[1:] @ x[:-1] / (x @ x)) - a) < 0.02
    assert abs(g.mean()) < 0.1


def test_failed_agents_stop_for_good_at_their_step_and_leave_the_working_set():
    forest = forest_i()
    P = _grid_positions(forest, 1.0)
    d = Disturbances(failures=FailureConfig(0.25, 3, 12))
    got, _, world = _rollout(d, forest, P, 20)
    times = d.failures.times
    failing = np.flatnonzero(times >= 0)
    assert failing.size == round(0.25 * P.shape[0])
    assert times[failing].min() >= 3 and times[failing].max() < 12
    np.testing.assert_array_equal(d.working(world), times < 0)
    for i in failing:  # still from the step it failed at (its physics never ran again)
        t = times[i]
        np.testing.assert_array_equal(got[t:, i], np.broadcast_to(got[t - 1, i], got[t:, i].shape))
        assert not np.array_equal(got[t - 2, i], got[t - 1, i])  # it moved before


def _moving_world(forest, config, P, rng):
    d = Disturbances(moving_trees=config)
    world = SwarmWorld(forest.trees, forest.bounds, P)
    d.reset(rng, world, forest)
    return d, world


def test_moving_trees_sweep_clear_of_walls_other_trees_and_the_start_and_goal():
    forest = forest_ii()
    config = MovingTreesConfig(0.4, speed=0.5, travel=2.0, clearance=0.3)
    d, _ = _moving_world(forest, config, np.array([[1.0, 1.0]]), np.random.default_rng(5))
    moving = d.moving_trees
    assert 0 < moving.indices.size <= round(0.4 * len(forest.trees))
    # Brute force: discs along each segment against every other tree's segment or centre.
    s = np.linspace(-1.0, 1.0, 201)
    sweeps = {int(j): forest.tree_centers[j] for j in range(len(forest.trees))}
    for j, u in zip(moving.indices, moving.directions, strict=True):
        sweeps[int(j)] = forest.tree_centers[j] + s[:, None] * u
    (x0, y0), (x1, y1) = forest.bounds
    for j in moving.indices:
        r = forest.tree_radii[j]
        path = np.atleast_2d(sweeps[int(j)])
        assert (path - r - 0.3 >= [x0, y0]).all() and (path + r + 0.3 <= [x1, y1]).all()
        for i, other in sweeps.items():
            if i != j:
                other = np.atleast_2d(other)
                gap = np.hypot(*(path[:, None] - other[None]).transpose(2, 0, 1)).min()
                assert gap >= r + forest.tree_radii[i] + 0.3 - 0.01  # the sampled path
        for model in (forest.start, forest.goal):
            for mean, cov in zip(model.means_, model.covariances_, strict=True):
                d2 = np.einsum("ni,ij,nj->n", path - mean, np.linalg.inv(cov), path - mean)
                # Outside the region's ellipse, by more than the tree's radius in the
                # ellipse's own narrowest units (a sufficient condition).
                margin = (r + 0.3) / math.sqrt(np.linalg.eigvalsh(cov)[0])
                assert (np.sqrt(d2) >= REGION_SIGMAS + margin - 1e-9).all()


def test_moving_trees_never_overlap_agents_as_they_move():
    forest = forest_i()
    P = _grid_positions(forest, 0.35)
    config = MovingTreesConfig(0.5, speed=0.5, travel=3.0, clearance=0.3)
    d, world = _moving_world(forest, config, P, np.random.default_rng(2))
    moving = d.moving_trees
    assert moving.indices.size >= 2
    radii = forest.tree_radii[moving.indices]
    homes = forest.tree_centers[moving.indices]
    rng = np.random.default_rng(0)
    r, worst = world.agent_radius, np.inf
    for t in range(100):
        world.step(d.before_physics(t, rng, world, np.zeros_like(P)))
        trees = world.tree_positions
        # On its segment, and never more than a period's travel from where it was.
        along = np.einsum("mi,mi->m", trees - homes, moving.directions)
        assert (np.abs(along) <= 1.5 + 1e-9).all()
        np.testing.assert_allclose(homes + along[:, None] * moving.directions, trees, atol=1e-9)
        gaps = np.hypot(*(world.positions[:, None] - trees[None]).transpose(2, 0, 1)) - radii - r
        worst = min(worst, float(gaps.min()))
    # Pushed ahead, never overlapped by more than the solver's slop plus one sub-step's
    # travel of the tree (0.5 m/s * 5 ms).
    assert worst >= -(COLLISION_SLOP + 0.5 * world._dt + 1e-6)
    assert worst < 0.01  # the trees did reach agents


def test_a_moving_tree_turns_back_before_a_failed_agent():
    forest = forest_i()
    config = MovingTreesConfig(1.0, speed=0.5, travel=4.0, clearance=0.3)
    P = np.array([[1.0, 1.0]])
    d, world = _moving_world(forest, config, P, np.random.default_rng(1))
    j, u = d.moving_trees.indices[0], d.moving_trees.directions[0]
    r_tree = forest.tree_radii[j]
    # A failed agent placed in the tree's way, 1 m ahead of its surface.
    spot = forest.tree_centers[j] + u * (r_tree + 1.0)
    world = SwarmWorld(forest.trees, forest.bounds, np.array([spot]))
    d.reset(np.random.default_rng(1), world, forest)
    assert d.moving_trees.indices[0] == j
    world.freeze([0])
    rng = np.random.default_rng(0)
    closest = np.inf
    for t in range(80):
        world.step(d.before_physics(t, rng, world, np.zeros((1, 2))))
        k = list(d.moving_trees.indices).index(j)
        gap = np.hypot(*(world.tree_positions[k] - spot)) - r_tree - world.agent_radius
        assert gap > 2.0 * world.agent_radius  # room for a working agent between them
        closest = min(closest, gap)
    assert closest < 2.0 * world.agent_radius + 0.15  # it came up to the agent and turned
    np.testing.assert_array_equal(world.positions[0], spot)


def test_sensing_noise_has_its_spread_and_leaves_the_input_alone():
    d = Disturbances(sensing_noise=SensingNoiseConfig(0.2))
    values = np.zeros((20_000, 3, 2))
    noisy = d.observed(np.random.default_rng(0), values)
    assert noisy.shape == values.shape and not values.any()
    # 120,000 draws: the std's standard error is 0.2 / sqrt(240,000) ~ 4e-4.
    assert abs(noisy.std() - 0.2) < 2e-3 and abs(noisy.mean()) < 2e-3


def test_the_goal_moves_once_by_its_distance_to_a_possible_forest():
    forest = forest_i()
    d = Disturbances(goal_shift=GoalShiftConfig(4.0, 10, 30))
    world = SwarmWorld(forest.trees, forest.bounds, [[2.0, 2.0]])
    d.reset(np.random.default_rng(0), world, forest)
    shift = d.goal_shift
    assert 10 <= shift.time < 30
    assert np.hypot(*shift.shift) == pytest.approx(4.0)
    assert d.goal_at(shift.time - 1) is forest.goal
    moved = d.goal_at(shift.time)
    np.testing.assert_allclose(moved.means_, forest.goal.means_ + shift.shift, atol=1e-12)
    np.testing.assert_array_equal(moved.covariances_, forest.goal.covariances_)
    assert shift.shifted.goal is moved and shift.shifted.trees == forest.trees


def test_a_goal_shift_too_far_for_the_workspace_is_refused():
    forest = forest_i()
    d = Disturbances(goal_shift=GoalShiftConfig(60.0))
    world = SwarmWorld(forest.trees, forest.bounds, [[2.0, 2.0]])
    with pytest.raises(ValueError, match=r"goal_shift.distance=60.0: no direction"):
        d.reset(np.random.default_rng(0), world, forest)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: WindConfig(speed=-1.0), "wind.speed"),
        (lambda: WindConfig(gust_time=0.0), "wind.gust_time"),
        (lambda: WindConfig(direction=float("nan")), "wind.direction"),
        (lambda: FailureConfig(fraction=1.5), "failures.fraction"),
        (lambda: FailureConfig(first=10, last=10), "failures.last"),
        (lambda: MovingTreesConfig(speed=0.0), "moving_trees.speed"),
        (lambda: MovingTreesConfig(clearance=-0.1), "moving_trees.clearance"),
        (lambda: SensingNoiseConfig(std=True), "sensing_noise.std"),
        (lambda: GoalShiftConfig(distance="far"), "goal_shift.distance"),
        (lambda: Disturbances(wind=0.3), "wind must be a WindConfig"),
    ],
)
def test_bad_configs_name_the_field(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_occupancy_now_follows_the_moving_trees():
    forest = forest_i()
    d, world = _moving_world(
        forest, MovingTreesConfig(0.5), np.array([[1.0, 1.0]]), np.random.default_rng(4)
    )
    rng = np.random.default_rng(0)
    for t in range(5):
        world.step(d.before_physics(t, rng, world, np.zeros((1, 2))))
    occ = d.occupancy_now(world)
    assert occ is d.occupancy_now(world)  # one map per tree position
    j = d.moving_trees.indices[0]
    assert occ.obstacles[j].center == pytest.approx(tuple(world.tree_positions[0]))
    assert occ.obstacles[j] != forest.trees[j]
    assert isinstance(occ.obstacles[j], Circle)


def test_the_replan_s_occupancy_has_the_failed_agents_as_obstacles():
    forest = forest_i()
    P = _grid_positions(forest, 1.0)
    d = Disturbances(failures=FailureConfig(0.25, 3, 12))
    _, _, world = _rollout(d, forest, P, 6)
    failed = ~d.working(world)
    assert 0 < failed.sum() < round(0.25 * P.shape[0])  # some have failed, not all yet
    occ = d.occupancy_now(world)
    assert occ is d.occupancy_now(world)  # one map until another agent fails
    # Q = 0 on each failed agent's body (its centre and a point just inside its rim), free
    # beside it; the trees are still there; the working agents are free.
    r = world.agent_radius
    stopped = world.positions[failed]
    assert (occ.free_probability(stopped) == 0).all()
    assert (occ.free_probability(stopped + np.array([0.9 * r, 0.0])) == 0).all()
    assert (occ.free_probability(stopped + np.array([1.5 * r, 0.0])) == 1).all()
    assert (occ.free_probability(forest.tree_centers) == 0).all()
    assert (occ.free_probability(world.positions[~failed]) == 1).all()
    assert len(occ.obstacles) == len(forest.trees) + failed.sum()
    assert d.occupancy_now(world, failed_agents=False) is forest.occupancy  # switched off
    # Nothing failed, nothing moved: the forest's own map.
    plain = Disturbances(failures=FailureConfig(0.25, 50, 60))
    _, _, world = _rollout(plain, forest, P, 3)
    assert plain.occupancy_now(world) is forest.occupancy


_PROBE = """
import hashlib
import numpy as np
from test_disturbances import _all_on, _grid_positions, _rollout
from swarm_env import forest_i
from swarm_env.disturbances import Disturbances
forest = forest_i()
P = _grid_positions(forest, 0.8)
got, rng, world = _rollout(Disturbances(**_all_on()), forest, P, 40, seed=9)
print(hashlib.sha256(got.tobytes() + world.tree_positions.tobytes()).hexdigest())
"""


def test_the_same_seed_gives_the_same_disturbed_sequence_in_another_process():
    import hashlib
    from pathlib import Path

    out = subprocess.run(  # run from tests/, where `python -c` finds this module
        [sys.executable, "-c", _PROBE],
        capture_output=True,
        text=True,
        check=True,
        cwd=Path(__file__).parent,
    ).stdout.strip()
    forest = forest_i()
    P = _grid_positions(forest, 0.8)
    got, _, world = _rollout(Disturbances(**_all_on()), forest, P, 40, seed=9)
    assert out == hashlib.sha256(got.tobytes() + world.tree_positions.tobytes()).hexdigest()
    other, _, _ = _rollout(Disturbances(**_all_on()), forest, P, 40, seed=10)
    assert not np.array_equal(other, got)
