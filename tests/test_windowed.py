"""planners.windowed: a component's integrals over its window, against the whole grid."""

import math

import numpy as np
import pytest
from scipy.stats import norm

from planners import OccupancyMap, SkewNormalMixture, brfsn
from planners.numerics import precision_cholesky
from planners.obstacles import Circle, Rectangle
from planners.windowed import WINDOW_SIGMAS, window_log_normalizers, window_moments
from swarm_env import forest_ii

# The mass of a Gaussian outside its window of s marginal standard deviations is at most
# P(|X - μx| > s σx) + P(|Y - μy| > s σy) = 4 Φ(-s); the lattice's tail is within a few
# per cent of the integral's, hence the factor.
BOUND = 1.2 * 4.0 * norm.cdf(-WINDOW_SIGMAS)


def _components(rng, K, bounds, sd=(0.25, 2.5)):
    (x0, y0), (x1, y1) = bounds
    means = rng.uniform([x0, y0], [x1, y1], size=(K, 2))
    angles = rng.uniform(0, np.pi, K)
    sds = rng.uniform(*sd, size=(K, 2))
    R = np.stack([np.cos(angles), -np.sin(angles), np.sin(angles), np.cos(angles)], 1)
    R = R.reshape(K, 2, 2)
    C = R @ (sds[:, :, None] ** 2 * np.eye(2)) @ np.swapaxes(R, 1, 2)
    return means, C


def _compare(quad, means, C):
    L = precision_cholesky(C)
    log_c, mean, scatter = brfsn.truncated_moments(quad, means, prec_chol=L)
    w_log_c, w_mean, w_scatter = window_moments(quad, means, L)
    keep = np.exp(log_c) > 1e-3  # components with free mass (the fit's and planners' range)
    assert keep.sum() > 0.5 * keep.size
    c, wc = np.exp(log_c[keep]), np.exp(w_log_c[keep])
    assert np.abs(wc - c).max() <= BOUND
    # The batched normalisers are the same sums (and blocked nodes farther out).
    batched = np.exp(window_log_normalizers(quad, means, L)[keep])
    assert np.abs(batched - c).max() <= BOUND
    # The moments' tails: E|Z| and E Z^2 beyond s sigmas are O(s φ(s)) per axis.
    sd = np.sqrt(np.linalg.eigvalsh(C[keep])[:, -1])
    tail = 4.0 * (WINDOW_SIGMAS + 1.0) ** 2 * norm.pdf(WINDOW_SIGMAS) / c
    assert (np.abs(w_mean[keep] - mean[keep]).max(axis=1) <= tail * sd + 1e-12).all()
    scale = (tail * sd**2 + 1e-12)[:, None, None]
    assert (np.abs(w_scatter[keep] - scatter[keep]) <= scale).all()
    return log_c, w_log_c


def test_window_sums_are_the_whole_grid_s_within_the_tail_bound_on_a_forest():
    forest = forest_ii()
    quad = forest.occupancy.quadrature(0.1)
    rng = np.random.default_rng(0)
    means, C = _components(rng, 120, forest.occupancy.bounds)
    log_c, _ = _compare(quad, means, C)
    # The bound is tight enough to matter: summing over half the window misses far more.
    L = precision_cholesky(C)
    narrow = window_moments(quad, means, L, sigmas=3.0, moments=False)[0]
    assert np.abs(np.exp(narrow) - np.exp(log_c)).max() > 100 * BOUND


def test_window_sums_on_a_smooth_map_and_at_the_corners():
    # A smooth Q (the direct sum) and components astride the walls and corners (the
    # off-grid lines and corners of the complement on a binary map).
    bounds = ((0.0, 0.0), (12.0, 9.0))
    obstacles = [Circle((4.0, 4.0), 1.0), Rectangle((7.0, 2.0), (9.0, 3.5))]
    rng = np.random.default_rng(1)
    means, C = _components(rng, 60, bounds, sd=(0.3, 1.5))
    corners = np.array([[0.2, 0.3], [11.8, 0.2], [0.4, 8.8], [11.7, 8.6], [6.0, 0.1]])
    means = np.concatenate([means, corners])
    C = np.concatenate([C, np.repeat([[[0.6, 0.2], [0.2, 0.4]]], len(corners), axis=0)])
    for softness in (0.0, 0.2):
        occupancy = OccupancyMap(obstacles, bounds=bounds, softness=softness)
        _compare(occupancy.quadrature(0.1), means, C)


def test_a_windowed_fit_is_the_whole_grid_fit():
    forest = forest_ii()
    truth = SkewNormalMixture.from_parameters(
        [0.5, 0.5],
        [[9.0, 8.0], [11.0, 13.0]],
        [[[0.8, 0.3], [0.3, 1.2]], [[1.1, -0.4], [-0.4, 0.9]]],
        occupancy=forest.occupancy,
    )
    X, _ = truth.sample(800, random_state=0)
    grid = SkewNormalMixture(2, occupancy=forest.occupancy, random_state=0).fit(X)
    windowed = SkewNormalMixture(
        2, occupancy=forest.occupancy, random_state=0, window_sigmas=WINDOW_SIGMAS
    ).fit(X)
    np.testing.assert_allclose(windowed.means_, grid.means_, atol=1e-5)
    np.testing.assert_allclose(windowed.covariances_, grid.covariances_, atol=1e-5)
    np.testing.assert_allclose(windowed.log_normalizers_, grid.log_normalizers_, atol=1e-6)
    assert "window_sigmas" not in grid.to_dict()["params"]  # documents as before
    again = SkewNormalMixture.from_json(windowed.to_json())
    assert again.window_sigmas == WINDOW_SIGMAS


def test_a_window_below_three_sigmas_is_refused():
    forest = forest_ii()
    with pytest.raises(ValueError, match="window_sigmas"):
        SkewNormalMixture(1, occupancy=forest.occupancy, window_sigmas=2.0).fit(
            np.array([[10.0, 10.0], [11.0, 9.0], [10.5, 11.0]])
        )


def test_a_component_with_no_free_node_in_its_window_has_no_mass():
    occupancy = OccupancyMap([Rectangle((2.0, 2.0), (8.0, 8.0))], bounds=((0, 0), (10, 10)))
    quad = occupancy.quadrature(0.1)
    L = precision_cholesky(np.array([[[0.04, 0.0], [0.0, 0.04]]]))
    log_c, mean, _ = window_moments(quad, np.array([[5.0, 5.0]]), L)
    assert log_c[0] == -math.inf and np.isfinite(mean).all()
