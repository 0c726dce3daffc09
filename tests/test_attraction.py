"""U_Att and its gradient (agents.attraction) against exact kernels and finite differences."""

import numpy as np
import pytest
from field_checks import (
    H,
    direct_kde,
    direct_u_att,
    finite_differences,
    one_tree_grid,
    planned_gaussian,
)

from agents.attraction import attraction_gradient, kde_on_grid


@pytest.fixture(scope="module")
def grid():
    return one_tree_grid()


def test_kde_matches_exact_kernels_and_integrates_to_one(grid):
    X = np.random.default_rng(10).normal([4.0, 4.0], [0.8, 0.6], size=(50, 2))
    fast = kde_on_grid(X, grid, H).ravel()
    exact = direct_kde(grid, X, H)
    assert np.sum(fast) * grid.cell_area == pytest.approx(1.0, abs=1e-3)
    assert np.max(np.abs(fast - exact)) < 0.02 * exact.max()


def test_attraction_gradient_matches_finite_differences(grid):
    rng = np.random.default_rng(11)
    X = rng.normal([4.0, 4.0], [0.8, 0.6], size=(20, 2))
    planned = planned_gaussian(grid)
    grad, potential = attraction_gradient(X, planned, grid, H)
    assert potential == pytest.approx(direct_u_att(grid, X, planned, H), rel=0.01)
    fd = finite_differences(lambda Y: direct_u_att(grid, Y, planned, H), X, 1e-4)
    assert np.linalg.norm(grad - fd) < 0.02 * np.linalg.norm(fd)
    # and the descent direction agrees agent by agent
    cos = np.sum(grad * fd, axis=1) / (np.linalg.norm(grad, axis=1) * np.linalg.norm(fd, axis=1))
    assert cos.min() > 0.99


def test_kde_and_attraction_at_the_walls(grid):
    """Agents within half a cell of a wall (beyond the outermost cell centres) count fully."""
    rng = np.random.default_rng(3)
    near = np.clip(rng.normal([0.6, 4.0], [0.3, 0.5], size=(8, 2)), 0.01, None)  # inside W
    at_walls = np.array([[0.02, 4.0], [0.03, 0.03], [5.0, 7.97], [9.98, 2.0]])
    for x in at_walls:
        fast = kde_on_grid(x[None], grid, H).ravel()
        exact = direct_kde(grid, x[None], H)
        assert np.max(np.abs(fast - exact)) < 0.02 * exact.max()
    X = np.vstack([near, at_walls])
    planned = planned_gaussian(grid)
    grad, potential = attraction_gradient(X, planned, grid, H)
    assert potential == pytest.approx(direct_u_att(grid, X, planned, H), rel=0.01)
    fd = finite_differences(lambda Y: direct_u_att(grid, Y, planned, H), X, 1e-4)
    assert np.linalg.norm(grad - fd) < 0.05 * np.linalg.norm(fd)
    cos = np.sum(grad * fd, axis=1) / (np.linalg.norm(grad, axis=1) * np.linalg.norm(fd, axis=1))
    assert cos.min() > 0.99
    # outside the workspace an agent adds nothing
    assert np.all(kde_on_grid(np.array([[-1.0, 4.0], [5.0, 9.0]]), grid, H) == 0)


def test_attraction_pulls_a_lone_agent_toward_the_planned_mass(grid):
    planned = planned_gaussian(grid)  # mass around (6, 4)
    grad, _ = attraction_gradient(np.array([[5.0, 4.0]]), planned, grid, H)
    assert -grad[0, 0] > 0  # descent moves it in +x


def test_bad_positions_and_planned(grid):
    with pytest.raises(ValueError, match="positions"):
        attraction_gradient(np.array([[np.nan, 1.0]]), planned_gaussian(grid), grid, H)
    with pytest.raises(ValueError, match="shape"):
        attraction_gradient(np.zeros((3, 2)) + 4, np.zeros((5, 5)), grid, H)


def test_planned_density_on_grid_matches_score_samples():
    from agents.planned_density import planned_density_on_grid
    from swarm_env.forests import forest_i

    forest = forest_i()
    grid = forest.occupancy.quadrature(0.2)
    fast = planned_density_on_grid(forest.start, grid)
    exact = np.exp(forest.start.score_samples(grid.points)).reshape(grid.shape)
    np.testing.assert_allclose(fast, exact, rtol=1e-10, atol=1e-300)
    assert np.all(fast[~forest.occupancy.is_free(grid.points).reshape(grid.shape)] == 0)


def _crowds(grid):
    """Swarms of every size and spread, some against the walls and corners."""
    rng = np.random.default_rng(21)
    (x1, y1) = grid.points[-1] + 0.5 * np.array(grid.spacing)
    for n, centre, spread in ((1, (5.0, 4.0), 0.1), (40, (1.0, 1.0), 0.8), (200, (8.0, 3.0), 3.0)):
        X = rng.normal(centre, spread, size=(n, 2))
        yield np.clip(X, [0.0, 0.0], [x1, y1])  # on the walls too


def test_kde_window_gives_the_whole_grids_numbers_bit_for_bit(grid):
    from agents.attraction import kde_window

    planned = planned_gaussian(grid)
    for X in _crowds(grid):
        window = kde_window(X, grid, H)
        np.testing.assert_array_equal(
            kde_on_grid(X, grid, H, window), kde_on_grid(X, grid, H)[window]
        )
        fast, _ = attraction_gradient(X, planned[window], grid, H, window)
        np.testing.assert_array_equal(fast, attraction_gradient(X, planned, grid, H)[0])
        # the agents' cells grown by the kernel's reach (4 h = 20 cells), not the grid
        if X.shape[0] == 1:
            assert max(planned[window].shape) <= 2 * 20 + 4
    with pytest.raises(ValueError, match="window"):
        kde_on_grid(np.array([[9.0, 7.0]]), grid, H, (slice(0, 10), slice(0, 10)))


@pytest.mark.parametrize("order", [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0)])
@pytest.mark.parametrize("sigma", [(1.0, 1.0), (2.5, 0.7), (0.0, 3.2), (6.3, 6.3)])
def test_the_cached_gaussian_filter_is_scipy_s_bit_for_bit(sigma, order):
    from scipy import ndimage

    from agents.attraction import KDE_TRUNCATE, gaussian_filter

    values = np.random.default_rng(11).normal(size=(47, 61))
    want = ndimage.gaussian_filter(
        values, sigma, order=order, mode="constant", truncate=KDE_TRUNCATE
    )
    for _ in range(2):  # the kernels built, then read from the cache
        got = gaussian_filter(values, sigma, order)
        np.testing.assert_array_equal(got, want)
    assert got is not values
