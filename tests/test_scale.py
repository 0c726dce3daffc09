"""The large-swarm paths (issue 10) against plain computations on scaled forests.

The forests of many trees and the swarms of thousands go through shortcuts: the quadrature
grid marks each tree on its own window of cells, Q at scattered points asks a k-d tree of
the centres, the tree index builds its candidate table by vectorised ball queries, and the
start is sampled in rounds over k-d trees. Each is checked here against the plain
computation it replaces (every tree measured from every point), on a scaled forest.
"""

import numpy as np
import pytest
from scipy.spatial.distance import pdist
from surface_gaps import brute_tree_gaps

from planners import Circle, OccupancyMap
from swarm_env import scaled_forest
from swarm_env.scenario import START_CLEARANCE, start_positions
from swarm_env.sensing import TreeIndex


@pytest.fixture(scope="module")
def forest():
    """Forest-II's densities for 1,500 agents: 250 trees on a 67 m x 45 m workspace."""
    return scaled_forest(1500)


def _brute_free(occupancy, X):
    """Q = 1[every tree's |x - c| - R > 0] inside the workspace, every tree measured."""
    nearest = np.full(X.shape[0], np.inf)
    for ob in occupancy.obstacles:
        np.minimum(nearest, ob._signed_distance(X), out=nearest)
    return np.where(occupancy._in_bounds(X), (nearest > 0.0).astype(float), 0.0)


def test_a_forest_quadrature_grid_equals_measuring_every_tree(forest):
    for resolution in (0.15, 0.37):
        occupancy = OccupancyMap(forest.trees, forest.bounds)  # a fresh map, no cached grid
        quad = occupancy.quadrature(resolution)
        np.testing.assert_array_equal(quad.free, _brute_free(occupancy, quad.points))
        assert 0.9 < quad.free.mean() < 1.0


def test_q_at_scattered_points_equals_measuring_every_tree(forest):
    occupancy = forest.occupancy
    rng = np.random.default_rng(0)
    (x0, y0), (x1, y1) = forest.bounds
    X = rng.uniform((x0 - 1, y0 - 1), (x1 + 1, y1 + 1), size=(50_000, 2))
    # and points on, just inside and just outside tree surfaces
    tree = forest.trees[7]
    angle = rng.uniform(0, 2 * np.pi, 300)
    ring = np.c_[np.cos(angle), np.sin(angle)]
    for r in (tree.radius, np.nextafter(tree.radius, 0), np.nextafter(tree.radius, 1)):
        X = np.vstack([X, np.asarray(tree.center) + r * ring])
    np.testing.assert_array_equal(occupancy.free_probability(X), _brute_free(occupancy, X))


def test_heaped_circles_are_measured_one_by_one_and_agree():
    heap = [Circle((5.0 + 0.01 * i, 3.0), 1.0) for i in range(80)]  # 80 circles at each point
    occupancy = OccupancyMap(heap, ((0.0, 0.0), (10.0, 7.0)))
    assert occupancy._circle_index() is None
    X = np.random.default_rng(1).uniform((0, 0), (10, 7), size=(2000, 2))
    np.testing.assert_array_equal(occupancy.free_probability(X), _brute_free(occupancy, X))


def test_tree_index_of_a_scaled_forest_gives_the_brute_force_nearest_surfaces(forest):
    index = TreeIndex.from_trees(forest.trees, forest.bounds, k=4)
    (x0, y0), (x1, y1) = forest.bounds
    X = np.random.default_rng(2).uniform((x0, y0), (x1, y1), size=(20_000, 2))
    gaps, idx = index.query(X, 4)
    brute = brute_tree_gaps(X, forest.tree_centers, forest.tree_radii)
    order = np.argsort(brute, axis=1, kind="stable")[:, :4]
    np.testing.assert_array_equal(idx, order)
    np.testing.assert_allclose(gaps, np.take_along_axis(brute, order, axis=1), rtol=0, atol=1e-12)


def test_thousands_of_start_positions_keep_their_clearances(forest):
    index = TreeIndex.from_trees(forest.trees, forest.bounds, k=1)
    r = 0.05
    P = start_positions(forest, index, 1500, r, np.random.default_rng(3))
    keep = r + START_CLEARANCE
    (x0, y0), (x1, y1) = forest.bounds
    assert np.all((P[:, 0] - x0 >= keep) & (x1 - P[:, 0] >= keep))
    assert np.all((P[:, 1] - y0 >= keep) & (y1 - P[:, 1] >= keep))
    assert brute_tree_gaps(P, forest.tree_centers, forest.tree_radii).min() >= keep
    assert pdist(P).min() >= 2 * r + START_CLEARANCE
