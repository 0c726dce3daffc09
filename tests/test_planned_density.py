"""The planned density on the controller's grid (agents.planned_density) against scipy."""

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from agents.planned_density import planned_density_on_grid
from planners import Circle, OccupancyMap, PlannedMixture


@pytest.fixture(scope="module")
def grid():
    trees = [Circle((5.0, 5.0), 1.0), Circle((12.0, 3.0), 0.6)]
    return OccupancyMap(trees, bounds=((0.0, 0.0), (16.0, 10.0))).quadrature(0.1)


def _direct(planned, grid):
    """p = Q Σ w φ / c with c = Σ_all cells φ Q ΔA, every cell summed, φ from scipy."""
    q = grid.free if planned.skewed else np.ones(grid.points.shape[0])
    p = np.zeros(grid.points.shape[0])
    for w, mu, cov in zip(planned.weights, planned.means, planned.covariances, strict=True):
        phi = multivariate_normal(mu, cov).pdf(grid.points)
        p += w * phi / (np.sum(phi * q) * grid.cell_area)
    return (p * q).reshape(grid.shape)


COVARIANCES = {
    "axis-aligned": [[[1.0, 0.0], [0.0, 1.5]], [[2.0, 0.0], [0.0, 0.5]]],
    "rotated": [[[1.0, 0.4], [0.4, 1.5]], [[2.0, -0.6], [-0.6, 0.5]]],
}


@pytest.mark.parametrize("kind", list(COVARIANCES))
@pytest.mark.parametrize("skewed", [True, False])
def test_planned_mixture_matches_a_direct_sum_over_every_cell(grid, kind, skewed):
    planned = PlannedMixture(
        [0.3, 0.7], [[5.0, 6.0], [12.0, 3.5]], COVARIANCES[kind], skewed=skewed
    )
    exact = _direct(planned, grid)
    fast = planned_density_on_grid(planned, grid)
    np.testing.assert_allclose(fast, exact, rtol=1e-11, atol=1e-14 * exact.max())
    assert np.all(fast[exact == 0] == 0)  # zero in the trees when skewed
    window = (slice(20, 71), slice(30, 111))
    np.testing.assert_array_equal(planned_density_on_grid(planned, grid, window), fast[window])


@pytest.mark.parametrize("kind", list(COVARIANCES))
def test_a_component_mostly_in_a_tree_or_beyond_a_wall(grid, kind):
    """Little free mass: the normaliser is still the direct sum's (not a difference of sums)."""
    cov = np.array(COVARIANCES[kind]) * 0.05
    planned = PlannedMixture([0.5, 0.5], [[5.0, 5.2], [15.95, 9.9]], cov)
    exact = _direct(planned, grid)
    fast = planned_density_on_grid(planned, grid)
    np.testing.assert_allclose(fast, exact, rtol=1e-9, atol=1e-300)  # denormals aside


def test_a_component_with_no_free_mass_is_an_error(grid):
    planned = PlannedMixture([1.0], [[5.0, 5.0]], [[[1e-4, 0.0], [0.0, 1e-4]]])  # in a tree
    with pytest.raises(ValueError, match="no free mass"):
        planned_density_on_grid(planned, grid)
