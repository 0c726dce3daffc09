"""planners.fixed_order: the BLAS-free 2 x 2 algebra and grid sums against numpy/LAPACK."""

import numpy as np
import pytest

from planners.fixed_order import (
    cholesky_to_covariance_2d,
    matvec_2d,
    mixture_rows,
    moment_features,
    precision_cholesky_2d,
    raw_moments,
    tril_product_2d,
)


@pytest.fixture(scope="module")
def covariances():
    rng = np.random.default_rng(3)
    A = rng.standard_normal((40, 2, 2))
    C = A @ np.swapaxes(A, 1, 2) + 0.05 * np.eye(2)
    # Also a thin, strongly correlated one and a diagonal one.
    return np.concatenate([C, [[[1.0, 0.999], [0.999, 1.0]], [[4.0, 0.0], [0.0, 0.25]]]])


def test_precision_cholesky_is_lapacks_factor(covariances):
    L = precision_cholesky_2d(covariances)
    assert (L[:, 0, 1] == 0).all() and (L[:, 0, 0] > 0).all() and (L[:, 1, 1] > 0).all()
    lapack = np.linalg.cholesky(np.linalg.inv(covariances))
    np.testing.assert_allclose(L, lapack, rtol=1e-10, atol=1e-12 * np.abs(lapack).max())
    # L L^T Σ = I.
    eye = L @ np.swapaxes(L, 1, 2) @ covariances
    np.testing.assert_allclose(eye, np.broadcast_to(np.eye(2), eye.shape), atol=1e-9)


def test_covariance_from_cholesky_inverts_the_precision(covariances):
    L = precision_cholesky_2d(covariances)
    C = cholesky_to_covariance_2d(L)
    assert (C[:, 0, 1] == C[:, 1, 0]).all()
    np.testing.assert_allclose(C, covariances, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(C, np.linalg.inv(L @ np.swapaxes(L, 1, 2)), rtol=1e-12)


def test_small_products_match_matmul(covariances):
    rng = np.random.default_rng(4)
    K = covariances.shape[0]
    v = rng.standard_normal((K, 2))
    L = precision_cholesky_2d(covariances)
    np.testing.assert_allclose(matvec_2d(covariances, v), np.einsum("kij,kj->ki", covariances, v))
    np.testing.assert_allclose(
        tril_product_2d(covariances, L), np.tril(covariances @ L), rtol=1e-14, atol=1e-14
    )


def test_grid_sums_match_a_brute_force_loop():
    rng = np.random.default_rng(5)
    values = rng.standard_normal((3, 500))
    points = rng.uniform(-5, 5, (500, 2))
    x, y = points[:, 0], points[:, 1]
    features = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], 1)
    brute = np.array(
        [
            [sum(values[k, m] * features[m, j] for m in range(500)) for j in range(6)]
            for k in range(3)
        ]
    )
    got = raw_moments(values, moment_features(points))
    np.testing.assert_allclose(got, brute, rtol=1e-11, atol=1e-11)
    w = np.array([0.2, 0.5, 0.3])
    np.testing.assert_allclose(mixture_rows(w, values), w @ values, rtol=1e-14, atol=1e-15)
    # One row is that row times its weight, bit for bit.
    np.testing.assert_array_equal(mixture_rows(w[:1], values[:1]), w[0] * values[0])
