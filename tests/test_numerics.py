"""planners.numerics against independent computations: scipy, closed forms, linear algebra."""

import math
import warnings

import numpy as np
import pytest
from scipy.special import logsumexp, softmax
from scipy.stats import multivariate_normal, norm

from planners import grid_sums, numerics
from planners.obstacles import Rectangle
from planners.occupancy import OccupancyMap


def _random_components(n, seed):
    """``n`` random means (n, 2) and SPD covariances (n, 2, 2) with std between 0.3 and 1.5."""
    rng = np.random.default_rng(seed)
    means = rng.uniform(-2.0, 2.0, size=(n, 2))
    angles = rng.uniform(0.0, np.pi, size=n)
    stds = rng.uniform(0.3, 1.5, size=(n, 2))
    R = np.stack(
        [
            np.stack([np.cos(angles), -np.sin(angles)], -1),
            np.stack([np.sin(angles), np.cos(angles)], -1),
        ],
        -2,
    )
    covs = R @ (stds[:, :, None] ** 2 * np.eye(2)) @ np.swapaxes(R, 1, 2)
    return means, 0.5 * (covs + np.swapaxes(covs, 1, 2))


MEANS, COVS = _random_components(5, seed=0)


def test_precision_cholesky_factors_the_precision_and_inverts_back():
    L = numerics.precision_cholesky(COVS)
    assert np.allclose(np.triu(L, 1), 0.0)
    np.testing.assert_allclose(L @ np.swapaxes(L, 1, 2), np.linalg.inv(COVS), rtol=1e-12)
    np.testing.assert_allclose(numerics.cholesky_to_covariance(L), COVS, rtol=1e-12, atol=1e-15)


def test_log_gaussian_matches_scipy():
    X = np.random.default_rng(1).normal(scale=2.0, size=(50, 2))
    got = numerics.log_gaussian(X, MEANS, numerics.precision_cholesky(COVS))
    assert got.shape == (50, 5)
    for k in range(5):
        want = multivariate_normal(MEANS[k], COVS[k]).logpdf(X)
        np.testing.assert_allclose(got[:, k], want, rtol=1e-12)


def test_squared_mahalanobis_matches_a_linear_solve():
    X = np.random.default_rng(2).normal(scale=3.0, size=(40, 2))
    got = numerics.squared_mahalanobis(X, MEANS, numerics.precision_cholesky(COVS))
    for k in range(5):
        d = X - MEANS[k]
        want = np.sum(d * np.linalg.solve(COVS[k], d.T).T, axis=1)
        np.testing.assert_allclose(got[:, k], want, rtol=1e-11)
    assert (got >= 0).all()


def test_logsumexp_rows_matches_scipy_and_is_minus_inf_for_an_empty_row():
    rng = np.random.default_rng(3)
    a = rng.normal(scale=300.0, size=(6, 9))
    a[2, :4] = -np.inf
    a[4] = -np.inf
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got, e = numerics.logsumexp_rows(a, return_exp=True)
    finite = [0, 1, 2, 3, 5]
    np.testing.assert_allclose(got[finite], logsumexp(a[finite], axis=1), rtol=1e-14)
    assert got[4] == -np.inf
    np.testing.assert_allclose(e[finite].max(axis=1), 1.0)
    np.testing.assert_array_equal(numerics.logsumexp_rows(a), got)


def test_responsibilities_are_a_softmax_and_uniform_where_the_density_is_zero():
    rng = np.random.default_rng(4)
    joint = rng.normal(scale=50.0, size=(7, 3))
    joint[5] = -np.inf
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log_prob, resp = numerics.responsibilities(joint)
    ok = np.arange(7) != 5
    np.testing.assert_allclose(resp[ok], softmax(joint[ok], axis=1), rtol=1e-12)
    np.testing.assert_allclose(log_prob[ok], logsumexp(joint[ok], axis=1), rtol=1e-14)
    assert log_prob[5] == -np.inf
    np.testing.assert_array_equal(resp[5], np.full(3, 1 / 3))


def test_responsibilities_are_c_ordered_for_a_transposed_joint():
    # log_gaussian returns a transposed view; the EM's sums over the responsibilities round
    # by their memory order, so the fast path (every density positive) keeps C order: the
    # same fitted mixtures, bit for bit, as the masked path gives.
    rng = np.random.default_rng(5)
    joint = rng.normal(scale=20.0, size=(3, 500)).T  # (500, 3), F-ordered
    log_prob, resp = numerics.responsibilities(joint)
    assert resp.flags.c_contiguous
    np.testing.assert_allclose(resp, softmax(joint, axis=1), rtol=1e-12)
    masked = np.exp(joint[np.isfinite(log_prob)] - log_prob[:, None])
    np.testing.assert_array_equal(resp.sum(axis=0), masked.sum(axis=0))


def _half_plane(cut, resolution):
    """A workspace 16 standard deviations wide, blocked for x >= ``cut``, its grid and nodes."""
    bounds = ((-12.0, -12.0), (12.0, 12.0))
    occ = OccupancyMap([Rectangle((cut, -13.0), (13.0, 13.0))], bounds=bounds)
    quad = occ.quadrature(resolution)
    return quad, numerics.free_nodes(quad)


def test_grid_normalisers_of_many_components_match_the_normal_cdf_of_a_half_plane():
    # c = P(X_1 < cut) = Φ((cut - μ_1) / σ_1) when the other edges are far away; more
    # components than one chunk, so the chunked passes are checked too.
    cut = 0.5
    quad, (keep, points, log_q) = _half_plane(cut, 0.02)
    assert keep.sum() == points.shape[0] < quad.points.shape[0]
    means, covs = _random_components(3 * numerics.GRID_CHUNK + 7, seed=5)
    L = numerics.precision_cholesky(covs)
    log_c = numerics.grid_log_normalizers(points, log_q, quad.cell_area, means, L)
    exact = norm.cdf((cut - means[:, 0]) / np.sqrt(covs[:, 0, 0]))
    # The midpoint rule's error here is about h^2 / 24 max|φ'| < 1e-4.
    np.testing.assert_allclose(np.exp(log_c), exact, rtol=0, atol=1e-4)
    again = numerics.grid_log_normalizers(points, log_q, quad.cell_area, means, L, chunk=5)
    np.testing.assert_allclose(again, log_c, rtol=1e-14)


def test_grid_masses_give_the_truncated_normal_mean():
    # X_1 | X_1 < cut has mean μ_1 - σ_1 φ(α) / Φ(α), α = (cut - μ_1) / σ_1.
    cut = 0.5
    quad, (_, points, log_q) = _half_plane(cut, 0.02)
    L = numerics.precision_cholesky(COVS)
    log_c, w = numerics.grid_masses(points, log_q, quad.cell_area, MEANS, L)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=1e-12)
    sigma = np.sqrt(COVS[:, 0, 0])
    alpha = (cut - MEANS[:, 0]) / sigma
    exact = MEANS[:, 0] - sigma * norm.pdf(alpha) / norm.cdf(alpha)
    np.testing.assert_allclose(w @ points[:, 0], exact, atol=2e-3)
    np.testing.assert_allclose(np.exp(log_c), norm.cdf(alpha), rtol=0, atol=1e-4)


def test_grid_log_densities_are_normalised_component_densities():
    quad, (_, points, log_q) = _half_plane(0.5, 0.05)
    L = numerics.precision_cholesky(COVS)
    log_f, f, log_c = numerics.grid_log_densities(points, log_q, quad.cell_area, MEANS, L)
    np.testing.assert_allclose(f.sum(axis=1) * quad.cell_area, 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.exp(log_f), f, rtol=1e-10, atol=1e-300)
    for k in range(5):  # f_k = φ_k Q / c_k, with φ_k from scipy
        want = multivariate_normal(MEANS[k], COVS[k]).pdf(points) / math.exp(log_c[k])
        np.testing.assert_allclose(f[k], want, rtol=1e-10, atol=1e-300)
    # Q ≡ 1: on a box 16 standard deviations wide every component has all its mass.
    _, _, log_c1 = numerics.grid_log_densities(quad.points, None, quad.cell_area, MEANS, L)
    np.testing.assert_allclose(np.exp(log_c1), 1.0, rtol=1e-6)


def test_a_component_without_free_mass_is_an_error_naming_it():
    quad, (_, points, log_q) = _half_plane(0.5, 0.1)
    far = np.array([[0.0, 0.0], [400.0, 0.0]])
    L = numerics.precision_cholesky(np.stack([np.eye(2), np.eye(2)]))
    with pytest.raises(ValueError, match=r"goal 1 \(mean \[400.0, 0.0\]\) has no free mass"):
        numerics.grid_log_densities(points, log_q, quad.cell_area, far, L, name="goal")
    log_c = numerics.grid_log_normalizers(points, log_q, quad.cell_area, far, L)
    assert log_c[1] < -700.0 < log_c[0]


@pytest.mark.parametrize(
    ("covariances", "message"),
    [
        ([[[1.0, 0.5], [0.4, 1.0]]], r"covariances\[0\] is not symmetric"),
        ([[[1.0, 2.0], [2.0, 1.0]]], r"covariances\[0\] is not positive definite"),
        ([[[1.0, 0.0], [0.0, np.nan]]], "non-finite"),
        ([[1.0, 0.0], [0.0, 1.0]], r"shape \(K, d, d\)"),
        ([[[True, False], [False, True]]], "must hold real numbers"),
    ],
)
def test_check_covariances_names_the_bad_matrix(covariances, message):
    with pytest.raises(ValueError, match=message):
        numerics.check_covariances(covariances)


def test_moments_about_gives_the_mean_and_the_scatter_about_a_point():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(500, 2)) @ np.array([[1.0, 0.3], [0.0, 0.7]]) + [2.0, -1.0]
    w = rng.uniform(0.5, 2.0, size=500)  # a weighted sample: any positive mass
    features = np.column_stack([np.ones(500), X, X[:, 0] ** 2, X[:, 0] * X[:, 1], X[:, 1] ** 2])
    about = np.array([[1.5, -0.5], [0.0, 0.0]])
    raw = np.stack([3.0 * w @ features, w @ features])  # the scale of a row does not matter
    mean, scatter = numerics.moments_about(raw, about)
    want_mean = w @ X / w.sum()
    for k in range(2):
        d = X - about[k]
        want_scatter = (w[:, None, None] * d[:, :, None] * d[:, None, :]).sum(0) / w.sum()
        np.testing.assert_allclose(mean[k], want_mean, rtol=1e-12)
        np.testing.assert_allclose(scatter[k], want_scatter, rtol=1e-10, atol=1e-12)


# -- the grid sums at scale: blocks, numpy's pairwise order, separable components ----------


def test_run_sums_add_up_as_numpy_sums_a_row():
    # Runs split as numpy's pairwise summation splits them give its sum bit for bit, at
    # lengths around the leaf sizes and the split points.
    rng = np.random.default_rng(3)
    for leaf in (128, 1000, 8192):
        for n in (1, 7, 128, 129, 1023, 8191, 8192, 8193, 2 * 8192 + 8, 10 * 8192 + 3, 123_457):
            a = rng.normal(size=(3, n)) * 30.0
            got = grid_sums.pairwise_run_sums(lambda s, e, a=a: a[:, s:e], n, leaf)
            np.testing.assert_array_equal(got, a.sum(axis=1))


def test_grid_functions_over_many_blocks_equal_the_whole_grid_formulas():
    # Far more nodes than one block: the blocked passes give the values of evaluating the
    # formulas on every node at once with plain numpy, bit for bit.
    rng = np.random.default_rng(4)
    M = 5 * 8192 + 11  # many blocks of the grid functions
    points = rng.uniform(-6.0, 6.0, size=(M, 2))
    log_q = np.log(rng.uniform(0.05, 1.0, size=M))
    L = numerics.precision_cholesky(COVS)
    d = points[None, :, :] - MEANS[:, None, :]  # (K, M, 2)
    z0 = L[:, 0, 0, None] * d[..., 0] + L[:, 1, 0, None] * d[..., 1]
    z1 = L[:, 1, 1, None] * d[..., 1]
    log_g = (-math.log(2 * math.pi) + np.log(L[:, 0, 0] * L[:, 1, 1]))[:, None] - 0.5 * (
        z0 * z0 + z1 * z1
    )
    a = log_g + log_q
    top = a.max(axis=1, keepdims=True)
    want = np.log(np.exp(a - top).sum(axis=1)) + top[:, 0] + math.log(0.01)
    got = numerics.grid_log_normalizers(points, log_q, 0.01, MEANS, L)
    np.testing.assert_allclose(got, want, rtol=1e-14)  # our own op order, checked bitwise below
    blocked_a = numerics._grid_log_terms(points, log_q, MEANS, L)
    whole_a = numerics._log_gaussian_kn(points, MEANS, L) + log_q
    np.testing.assert_array_equal(blocked_a, whole_a)
    log_c_whole = np.log(np.exp(whole_a - top).sum(axis=1)) + top[:, 0] + math.log(0.01)
    np.testing.assert_array_equal(got, log_c_whole)
    log_f, f, log_c = numerics.grid_log_densities(points, log_q, 0.01, MEANS, L)
    np.testing.assert_array_equal(log_c, got)
    e = np.exp(whole_a - top)
    np.testing.assert_array_equal(f, e / (e.sum(axis=1, keepdims=True) * 0.01))
    np.testing.assert_array_equal(log_f, whole_a - log_c[:, None])


def _forest_grid():
    """A 24 m x 16 m workspace with 30 trees on a 0.1 m grid: its axes and blocked nodes."""
    from planners.obstacles import Circle

    rng = np.random.default_rng(8)
    centers = rng.uniform((3.0, 2.0), (21.0, 14.0), size=(30, 2))
    trees = [Circle(tuple(c), r) for c, r in zip(centers, rng.uniform(0.2, 0.8, 30), strict=True)]
    quad = OccupancyMap(trees, ((0.0, 0.0), (24.0, 16.0))).quadrature(0.1)
    ny, nx = quad.shape
    blocked = np.argwhere(quad.free.reshape(ny, nx) == 0.0)
    return quad, quad.points[:nx, 0], quad.points[::nx, 1], blocked


def test_separable_normalisers_equal_the_direct_sum_over_the_free_nodes():
    quad, xs, ys, blocked = _forest_grid()
    _, points, _ = numerics.free_nodes(quad)
    rng = np.random.default_rng(9)
    means = rng.uniform((-2.0, -2.0), (26.0, 18.0), size=(12, 2))  # some off the grid
    stds = rng.uniform(0.2, 6.0, size=(12, 2))
    L = numerics.precision_cholesky(stds[:, :, None] ** 2 * np.eye(2))
    assert np.all(L[:, 1, 0] == 0.0)
    got, free = numerics.separable_log_normalizers(xs, ys, blocked, quad.cell_area, means, L)
    want = numerics.grid_log_normalizers(points, None, quad.cell_area, means, L)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # the free fraction is the free nodes' share of each component's whole-grid sum
    whole = numerics.grid_log_normalizers(quad.points, None, quad.cell_area, means, L)
    np.testing.assert_allclose(free, np.exp(want - whole), rtol=1e-10)
    assert np.all(free < 1.0)


def test_separable_normalisers_of_a_free_box_match_the_normal_cdf():
    # No trees: c = Π_d [Φ((b_d - μ_d) / σ_d) - Φ((a_d - μ_d) / σ_d)] up to the midpoint rule.
    quad = OccupancyMap([], ((0.0, 0.0), (8.0, 6.0))).quadrature(0.02)
    nx = quad.shape[1]
    means = np.array([[1.0, 2.0], [7.5, 3.0], [4.0, 0.2]])
    stds = np.array([[0.6, 1.1], [0.9, 0.4], [1.5, 0.7]])
    L = numerics.precision_cholesky(stds[:, :, None] ** 2 * np.eye(2))
    got, free = numerics.separable_log_normalizers(
        quad.points[:nx, 0], quad.points[::nx, 1], np.zeros((0, 2), int), quad.cell_area, means, L
    )
    upper = np.array([8.0, 6.0])
    exact = np.prod(norm.cdf((upper - means) / stds) - norm.cdf((0.0 - means) / stds), axis=1)
    np.testing.assert_allclose(np.exp(got), exact, rtol=1e-4)
    np.testing.assert_allclose(free, 1.0, rtol=1e-14)


def test_separable_normalisers_refuse_a_rotated_component():
    quad, xs, ys, blocked = _forest_grid()
    L = numerics.precision_cholesky(COVS[:2])
    with pytest.raises(ValueError, match="component 0 has a non-diagonal covariance"):
        numerics.separable_log_normalizers(xs, ys, blocked, quad.cell_area, MEANS[:2], L)


def test_free_nodes_are_built_once_per_grid_and_read_only():
    quad, _, _, _ = _forest_grid()
    first = numerics.free_nodes(quad)
    assert all(a is b for a, b in zip(numerics.free_nodes(quad), first, strict=True))
    keep, points, log_q = first
    np.testing.assert_array_equal(points, quad.points[quad.free > 0])
    assert not (keep.flags.writeable or points.flags.writeable or log_q.flags.writeable)
