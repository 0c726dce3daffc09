"""planners.numerics against independent computations: scipy, closed forms, linear algebra."""

import math
import warnings

import numpy as np
import pytest
from scipy.special import logsumexp, softmax
from scipy.stats import multivariate_normal, norm

from planners import numerics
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
