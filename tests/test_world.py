import copy
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from surface_gaps import brute_tree_gaps

from planners import Circle
from swarm_env import forest_ii, random_forest
from swarm_env.sensing import TreeIndex, nearest_neighbours, sense
from swarm_env.world import COLLISION_SLOP, SwarmWorld

BOUNDS = ((0.0, 0.0), (30.0, 20.0))


def test_free_agent_moves_exactly_by_its_command():
    world = SwarmWorld([], BOUNDS, [[5.0, 5.0], [10.0, 10.0]], substeps=20)
    world.step(np.array([[1.0, 0.0], [-0.3, 0.4]]))
    np.testing.assert_allclose(world.positions, [[5.1, 5.0], [9.97, 10.04]], atol=1e-12)
    np.testing.assert_allclose(world.velocities, [[1.0, 0.0], [-0.3, 0.4]], atol=1e-12)


def test_tree_stops_an_agent():
    tree = Circle((6.0, 5.0), 0.5)
    world = SwarmWorld([tree], BOUNDS, [[4.0, 5.0]])
    for _ in range(40):
        world.step(np.array([[1.0, 0.0]]))
    x = world.positions[0, 0]
    # Resting against the tree: overlapping it by at most pymunk's slop (1 mm).
    assert 5.5 - 0.05 - 0.01 <= x <= 5.5 - 0.05 + COLLISION_SLOP + 1e-4


def test_walls_hold_agents():
    world = SwarmWorld([], BOUNDS, [[0.5, 0.5], [29.5, 19.5]])
    for _ in range(30):
        world.step(np.array([[-1.0, -1.0], [1.0, 1.0]]) / np.sqrt(2))
    P = world.positions
    assert P.min() >= 0.05 - 0.01
    assert P[1, 0] <= 30 - 0.05 + 0.01 and P[1, 1] <= 20 - 0.05 + 0.01


def test_agent_collisions_can_be_switched_off():
    start = [[5.0, 5.0], [6.0, 5.0]]
    for collide, expect_pass in [(True, False), (False, True)]:
        world = SwarmWorld([], BOUNDS, start, agent_collisions=collide)
        for _ in range(10):
            world.step(np.array([[1.0, 0.0], [-1.0, 0.0]]))
        crossed = world.positions[0, 0] > world.positions[1, 0]
        assert crossed == expect_pass


def test_positions_are_read_only_and_in_agent_order():
    start = np.array([[3.0, 4.0], [5.0, 6.0], [7.0, 8.0]])
    world = SwarmWorld([], BOUNDS, start)
    np.testing.assert_array_equal(world.positions, start)
    world.step(np.array([[0.0, 1.0], [0.0, 0.0], [1.0, 0.0]]))
    np.testing.assert_allclose(
        world.positions, start + np.array([[0, 0.1], [0, 0], [0.1, 0]]), atol=1e-12
    )
    with pytest.raises(ValueError):
        world.positions[0, 0] = 1.0


def test_surface_gaps_closed_form():
    index = TreeIndex([[0.0, 0.0]], [1.0], BOUNDS, k=1)
    gaps, idx = index.query(np.array([[0.0, 0.0], [3.0, 4.0]]))
    np.testing.assert_allclose(gaps[:, 0], [-1.0, 4.0])
    np.testing.assert_array_equal(idx[:, 0], [0, 0])


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(1, 6))
def test_tree_index_matches_brute_force(seed, k):
    rng = np.random.default_rng(seed)
    centers = rng.uniform([1, 1], [29, 19], size=(25, 2))
    radii = rng.uniform(0.1, 1.5, size=25)  # mixed radii: nearest surface != nearest centre
    index = TreeIndex(centers, radii, BOUNDS, k)
    X = rng.uniform([0, 0], [30, 20], size=(400, 2))
    brute = brute_tree_gaps(X, centers, radii)
    for kk in range(1, k + 1):  # an index for k answers every smaller k
        gaps, idx = index.query(X, kk)
        expect = np.sort(brute, axis=1)[:, :kk]
        np.testing.assert_allclose(gaps, expect, atol=1e-12)
        np.testing.assert_allclose(np.take_along_axis(brute, idx, axis=1), expect, atol=1e-12)


def test_tree_index_exact_off_the_grid_and_on_its_edges():
    rng = np.random.default_rng(4)
    centers = rng.uniform([1, 1], [29, 19], size=(30, 2))
    radii = rng.uniform(0.1, 1.0, size=30)
    index = TreeIndex(centers, radii, BOUNDS, k=3)
    X = np.array([[-5.0, -5.0], [40.0, 10.0], [15.0, 25.0], [30.0, 20.0], [0.0, 0.0], [30, 0]])
    X = np.vstack([X, rng.uniform([0, 0], [30, 20], size=(20, 2))])
    gaps, _ = index.query(X)
    np.testing.assert_allclose(gaps, np.sort(brute_tree_gaps(X, centers, radii), 1)[:, :3])


def test_nearest_gradient_is_the_finite_difference_of_the_gap():
    rng = np.random.default_rng(5)
    centers = rng.uniform([1, 1], [29, 19], size=(20, 2))
    radii = rng.uniform(0.2, 1.2, size=20)
    index = TreeIndex(centers, radii, BOUNDS)
    X = rng.uniform([0.5, 0.5], [29.5, 19.5], size=(300, 2))
    gap, away = index.nearest(X)
    np.testing.assert_allclose(gap, brute_tree_gaps(X, centers, radii).min(axis=1), atol=1e-12)
    h = 1e-6
    for axis in (0, 1):
        e = np.zeros(2)
        e[axis] = h
        fd = (
            brute_tree_gaps(X + e, centers, radii).min(axis=1)
            - brute_tree_gaps(X - e, centers, radii).min(axis=1)
        ) / (2 * h)
        ok = np.abs(fd) <= 1.0 + 1e-6  # away from a kink (two trees equally near)
        np.testing.assert_allclose(away[ok, axis], fd[ok], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(away, axis=1), 1.0)


def test_surface_points_lie_on_the_nearest_surfaces():
    rng = np.random.default_rng(6)
    centers = rng.uniform([1, 1], [29, 19], size=(15, 2))
    radii = rng.uniform(0.2, 1.2, size=15)
    index = TreeIndex(centers, radii, BOUNDS, k=4)
    X = rng.uniform([0, 0], [30, 20], size=(200, 2))
    gaps, offsets = index.surface_points(X, 2)
    brute = brute_tree_gaps(X, centers, radii)
    near = np.argsort(brute, axis=1)[:, :2]
    for n in range(X.shape[0]):
        for j in range(2):
            c, r = centers[near[n, j]], radii[near[n, j]]
            point = X[n] + offsets[n, j]
            assert abs(np.linalg.norm(point - c) - r) < 1e-9  # on the tree's surface
            assert abs(np.linalg.norm(offsets[n, j]) - abs(gaps[n, j])) < 1e-9


def test_tree_index_without_trees_and_bad_arguments():
    empty = TreeIndex(np.zeros((0, 2)), np.zeros(0), BOUNDS, k=4)
    assert empty.k == 0 and empty.n_candidates == 0
    gap, away = empty.nearest(np.array([[1.0, 2.0]]))
    assert gap[0] == np.inf and np.all(away == 0)
    assert empty.query(np.zeros((3, 2)), 0)[0].shape == (3, 0)
    one = TreeIndex.from_trees([Circle((5.0, 5.0), 1.0)], BOUNDS, k=4)
    assert one.k == 1
    with pytest.raises(ValueError, match="k must be at most 1"):
        one.query(np.zeros((1, 2)), 2)
    with pytest.raises(ValueError, match="k must be an integer"):
        TreeIndex([[1.0, 1.0]], [0.5], BOUNDS, k=True)
    with pytest.raises(ValueError, match="radii"):
        TreeIndex([[1.0, 1.0]], [0.5, 0.2], BOUNDS)


def test_nearest_neighbours_match_brute_force():
    rng = np.random.default_rng(3)
    X = rng.uniform(0, 5, size=(200, 2))
    dist, idx = nearest_neighbours(X, 4)
    D = np.linalg.norm(X[:, None] - X[None], axis=2)
    np.fill_diagonal(D, np.inf)
    np.testing.assert_allclose(dist, np.sort(D, axis=1)[:, :4], atol=1e-12)
    assert not np.any(idx == np.arange(200)[:, None])


def test_sense_matches_brute_force_and_its_first_columns_match_smaller_queries():
    forest = random_forest(n_trees=40, radius=0.4, seed=2)
    trees = TreeIndex.from_trees(forest.trees, forest.bounds, k=4)
    rng = np.random.default_rng(6)
    X = rng.uniform(forest.bounds[0], forest.bounds[1], size=(250, 2))
    sensed = sense(trees, X, 4, 5)
    gaps = brute_tree_gaps(X, forest.tree_centers, forest.tree_radii)
    np.testing.assert_allclose(sensed.tree_gaps, np.sort(gaps, axis=1)[:, :4], atol=1e-12)
    D = np.linalg.norm(X[:, None] - X[None], axis=2)
    np.fill_diagonal(D, np.inf)
    np.testing.assert_allclose(sensed.neighbour_distances, np.sort(D, axis=1)[:, :5], atol=1e-12)
    # Users asking for fewer slice: the same numbers as a smaller query.
    for k in (1, 2, 3):
        g, offsets = trees.surface_points(X, k)
        np.testing.assert_array_equal(sensed.tree_gaps[:, :k], g)
        np.testing.assert_array_equal(sensed.tree_offsets(k), offsets)
        d, i = nearest_neighbours(X, k)
        np.testing.assert_array_equal(sensed.neighbour_distances[:, :k], d)
        np.testing.assert_array_equal(sensed.neighbour_index[:, :k], i)
    gap, away = trees.nearest(X)
    np.testing.assert_array_equal(sensed.tree_gaps[:, 0], gap)
    np.testing.assert_array_equal(
        sensed.tree_away[:, 0] / np.maximum(sensed.tree_distances[:, 0], 1e-12)[:, None], away
    )
    lone = sense(trees, X[:1], 4, 5)  # one agent: no neighbours; no trees asked: none
    assert lone.neighbour_distances.shape == (1, 0) and lone.tree_gaps.shape == (1, 4)
    assert sense(trees, X, 0, 1).tree_gaps.shape == (250, 0)


def _ram(world, centers, radii, steps, seed):
    """Drive agents at full speed into their nearest tree, then into the walls."""
    rng = np.random.default_rng(seed)
    worst_tree, worst_wall = -np.inf, -np.inf
    wall_dir = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    for t in range(steps):
        P = world.positions
        if (t // 100) % 2 == 0:
            g = brute_tree_gaps(P, centers, radii)
            d = centers[g.argmin(axis=1)] - P
            v = d / np.linalg.norm(d, axis=1, keepdims=True)
        else:
            v = wall_dir[rng.integers(0, 4)] + 0.2 * rng.normal(size=(P.shape[0], 2))
            v /= np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1.0)
        world.step(v)
        P = world.positions
        r = world.agent_radius
        worst_tree = max(worst_tree, float((r - brute_tree_gaps(P, centers, radii).min(1)).max()))
        (x0, y0), (x1, y1) = world.bounds
        beyond = np.maximum.reduce(
            [x0 + r - P[:, 0], P[:, 0] - (x1 - r), y0 + r - P[:, 1], P[:, 1] - (y1 - r)]
        )
        worst_wall = max(worst_wall, float(beyond.max()))
    return worst_tree, worst_wall


def _grid_start(n, forest):
    side = int(np.ceil(np.sqrt(n)))
    gx, gy = np.meshgrid(np.linspace(1.0, 7.0, side), np.linspace(1.0, 19.0, side))
    return np.c_[gx.ravel(), gy.ravel()][:n]


@pytest.mark.parametrize("forest_fn", [forest_ii, lambda: random_forest(40, 0.6, seed=11)])
def test_never_more_than_1cm_inside_a_tree_or_wall(forest_fn):
    forest = forest_fn()
    world = SwarmWorld(forest.trees, forest.bounds, _grid_start(80, forest))
    worst_tree, worst_wall = _ram(world, forest.tree_centers, forest.tree_radii, 250, 0)
    assert worst_tree <= 0.01, worst_tree
    assert worst_wall <= 0.01, worst_wall


@pytest.mark.slow
@pytest.mark.parametrize("seed", [21, 22, 23])
def test_never_more_than_1cm_inside_full(seed):
    for forest in (forest_ii(), random_forest(60, 0.5, seed=seed)):
        world = SwarmWorld(forest.trees, forest.bounds, _grid_start(300, forest))
        worst_tree, worst_wall = _ram(world, forest.tree_centers, forest.tree_radii, 1000, seed)
        assert worst_tree <= 0.01, (forest.name, worst_tree)
        assert worst_wall <= 0.01, (forest.name, worst_wall)


def test_positions_handed_out_stay_snapshots():
    world = SwarmWorld([], BOUNDS, [[5.0, 5.0]])
    before = world.positions
    world.step(np.array([[1.0, 0.0]]))
    assert before[0, 0] == 5.0 and world.positions[0, 0] > 5.0


def _crowd(seed=0, n=120):
    """A world whose agents press into each other and a tree (many cached contacts)."""
    rng = np.random.default_rng(seed)
    world = SwarmWorld([Circle((8.0, 10.0), 1.0)], BOUNDS, rng.uniform([2, 7], [5, 13], (n, 2)))
    return world, rng


def _push(world, rng, steps):
    for _ in range(steps):
        v = np.array([1.0, 0.0]) + 0.3 * rng.standard_normal((world.n_agents, 2))
        world.step(v / np.maximum(1.0, np.linalg.norm(v, axis=1, keepdims=True)))


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_a_copied_world_continues_bit_identically(how):
    world, rng = _crowd()
    _push(world, rng, 60)
    twin = pickle.loads(pickle.dumps(world)) if how == "pickle" else copy.deepcopy(world)
    np.testing.assert_array_equal(twin.positions, world.positions)
    np.testing.assert_array_equal(twin.velocities, world.velocities)
    state = rng.bit_generator.state
    _push(world, rng, 60)
    rng.bit_generator.state = state
    _push(twin, rng, 60)
    assert not np.array_equal(twin.positions, _crowd()[0].positions)  # it moved
    np.testing.assert_array_equal(twin.positions, world.positions)
    np.testing.assert_array_equal(twin.velocities, world.velocities)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"substeps": 2.7}, "substeps must be an integer >= 1; got 2.7"),
        ({"substeps": True}, "substeps must be an integer >= 1; got True"),
        ({"substeps": 0}, "substeps must be an integer >= 1; got 0"),
        ({"agent_radius": True}, "agent_radius must be a finite number > 0; got True"),
        ({"agent_radius": "0.05"}, "agent_radius must be a finite number > 0"),
        ({"control_period": 0.0}, "control_period must be a finite number > 0; got 0.0"),
        ({"threads": 3}, "threads must be an integer >= 1 and <= 2; got 3"),
        ({"threads": 0}, "threads must be an integer >= 1 and <= 2; got 0"),
    ],
)
def test_swarm_world_refuses_loose_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SwarmWorld([], BOUNDS, [[5.0, 5.0]], **kwargs)


def test_tree_index_refuses_points_that_are_not_numbers():
    index = TreeIndex([[10.0, 10.0]], [1.0], BOUNDS, k=1)
    with pytest.raises(ValueError, match="points must hold real numbers; got booleans"):
        index.query(np.array([[True, False]]))
    with pytest.raises(ValueError, match="points must have shape"):
        index.query(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="points holds 1 non-finite row"):
        index.query([[np.nan, 1.0]])


def test_two_solver_threads_without_crowding_step_as_one_does():
    # A threaded space solves on one thread while a physics step has at most 50 contacts
    # (swarm_env.world): agents far apart, a few of them touching a tree, move bit for bit
    # as in the ordinary space.
    start = np.c_[np.linspace(2.0, 28.0, 40), np.full(40, 10.0)]
    runs = []
    for threads in (1, 2):
        world = SwarmWorld([Circle((15.0, 12.0), 1.5)], BOUNDS, start, threads=threads)
        assert world.space.threaded == (threads == 2) and world.space.threads == threads
        rng = np.random.default_rng(0)
        for _ in range(30):
            world.step(np.c_[rng.uniform(-1, 1, 40), np.ones(40)] / np.sqrt(2.0))
        runs.append(world.positions)
    np.testing.assert_array_equal(runs[0], runs[1])


def test_a_threaded_world_copies_with_its_threads():
    world = SwarmWorld([], BOUNDS, [[5.0, 5.0]], threads=2)
    for twin in (copy.deepcopy(world), pickle.loads(pickle.dumps(world))):
        assert twin.threads == 2 and twin.space.threaded and twin.space.threads == 2


# -- moving trees and frozen agents (swarm_env.disturbances builds on these) ---------------

# Final positions of a 12-agent, 2-tree, 40-period rollout with contacts, recorded with the
# world as it was before kinematic trees and freezing were added (float.hex, x and y).
_RECORDED = [
    ["0x1.e4e80ee433f29p+2", "0x1.1f0f2111e623dp+2"],
    ["0x1.ff1616a6d00c7p+2", "0x1.204a9d5867eb2p+2"],
    ["0x1.0958fad1a9aa0p+3", "0x1.3002075b98210p+2"],
    ["0x1.0a5ab97326f54p+3", "0x1.1f4f808613d48p+2"],
    ["0x1.a7dcf0174296cp+2", "0x1.17d5dcd685b96p+2"],
    ["0x1.d88a78a490badp+2", "0x1.1c5bace98c646p+2"],
    ["0x1.08b156524e546p+3", "0x1.24c6e6a0178eep+2"],
    ["0x1.0d76a4af1511ep+3", "0x1.1d654c59b5936p+2"],
    ["0x1.e56d00e88c77dp+2", "0x1.70065897d334cp+2"],
    ["0x1.d77168a56203bp+2", "0x1.70afb64959df2p+2"],
    ["0x1.79c006d243567p+2", "0x1.15d29d95c5662p+2"],
    ["0x1.ecc00d124c2acp+2", "0x1.6e660dc98b50bp+2"],
]


def _recorded_rollout():
    rng = np.random.default_rng(7)
    trees = [Circle((6.0, 5.0), 0.6), Circle((7.5, 6.2), 0.4)]
    P = np.array([[4.0 + 0.3 * (i % 4), 4.4 + 0.3 * (i // 4)] for i in range(12)])
    world = SwarmWorld(trees, ((0.0, 0.0), (10.0, 10.0)), P)
    for _ in range(40):
        world.step(np.tile([1.0, 0.15], (12, 1)) + 0.3 * rng.standard_normal((12, 2)))
    return world


def test_the_world_without_moving_trees_or_failures_is_as_recorded():
    # Exact on the machine that recorded it; a pymunk built by another compiler may round
    # the last bits differently, far below the 1e-9 m a change of the physics would show.
    recorded = np.array([[float.fromhex(v) for v in row] for row in _RECORDED])
    np.testing.assert_allclose(_recorded_rollout().positions, recorded, rtol=0, atol=1e-9)


@pytest.mark.parametrize("collide", [True, False])
def test_a_frozen_agent_is_an_obstacle_that_never_moves(collide):
    world = SwarmWorld([], BOUNDS, [[5.0, 5.0], [6.0, 5.0], [6.0, 8.0]], agent_collisions=collide)
    world.freeze([1])
    held = world.positions[1].copy()
    for _ in range(20):  # agent 0 runs into agent 1 and pushes; agent 1's command is ignored
        world.step(np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]))
    np.testing.assert_array_equal(world.positions[1], held)
    np.testing.assert_array_equal(world.velocities[1], [0.0, 0.0])
    # Agent 0 rests against it: two radii apart, overlapping by at most pymunk's slop.
    assert 6.0 - 0.1 - 5e-3 <= world.positions[0, 0] <= 6.0 - 0.1 + COLLISION_SLOP + 1e-6
    np.testing.assert_array_equal(world.frozen, [False, True, False])
    world.freeze([1, 1])  # again: nothing changes
    assert world.frozen.sum() == 1


def test_kinematic_trees_move_at_their_velocity_and_push_agents():
    trees = [Circle((5.0, 5.0), 0.5), Circle((12.0, 5.0), 0.5)]
    world = SwarmWorld(trees, BOUNDS, [[6.0, 5.0]])
    world.make_trees_kinematic([0])
    world.set_tree_velocities([[0.5, 0.0]])
    for _ in range(20):
        world.step(np.zeros((1, 2)))
    np.testing.assert_allclose(world.tree_positions, [[6.0, 5.0]], atol=1e-12)  # 2 s at 0.5 m/s
    # The agent was pushed ahead of the tree's surface.
    assert world.positions[0, 0] >= 6.0 + 0.5 + 0.05 - COLLISION_SLOP - 3e-3
    current = world.current_trees()
    assert current[0].center == pytest.approx((6.0, 5.0)) and current[1] == trees[1]
    assert world.trees == tuple(trees)  # as built


def test_moving_and_frozen_worlds_copy_and_continue_identically():
    trees = [Circle((5.0, 5.0), 0.5), Circle((9.0, 5.0), 0.5)]
    world = SwarmWorld(trees, BOUNDS, [[6.0, 5.0], [3.0, 5.0], [3.0, 6.0]])
    world.make_trees_kinematic([1])
    world.freeze([2])
    world.set_tree_velocities([[-0.3, 0.0]])
    for _ in range(5):
        world.step(np.array([[0.5, 0.0], [1.0, 0.0], [1.0, 0.0]]))
    copies = [pickle.loads(pickle.dumps(world)), copy.deepcopy(world)]
    for _ in range(10):
        for w in [world, *copies]:
            w.step(np.array([[0.5, 0.0], [1.0, 0.0], [1.0, 0.0]]))
    for c in copies:
        np.testing.assert_array_equal(c.positions, world.positions)
        np.testing.assert_array_equal(c.tree_positions, world.tree_positions)
        np.testing.assert_array_equal(c.frozen, world.frozen)


def test_moving_tree_arguments_are_checked():
    world = SwarmWorld([Circle((5.0, 5.0), 0.5)], BOUNDS, [[2.0, 2.0]])
    with pytest.raises(ValueError, match="distinct tree indices"):
        world.make_trees_kinematic([1])
    with pytest.raises(ValueError, match="tree velocities"):
        world.set_tree_velocities([[1.0, 0.0]])
    world.make_trees_kinematic([0])
    with pytest.raises(ValueError, match="once per world"):
        world.make_trees_kinematic([0])
    with pytest.raises(ValueError, match="agents must be in"):
        world.freeze([3])
