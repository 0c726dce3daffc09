"""The mean flow and the responsibilities (agents.flow) against scipy and a closed form."""

import numpy as np
import pytest

from agents.flow import mean_flow


def test_responsibilities_against_scipy_and_bad_covariances():
    from scipy.stats import multivariate_normal

    from agents.flow import responsibilities

    X = np.random.default_rng(15).uniform(0, 8, size=(30, 2))
    w, mu = np.array([0.2, 0.8]), np.array([[2.0, 3.0], [5.0, 5.0]])
    cov = np.array([[[1.0, 0.3], [0.3, 0.7]], [[2.0, -0.5], [-0.5, 1.0]]])
    joint = np.stack([w[i] * multivariate_normal(mu[i], cov[i]).pdf(X) for i in (0, 1)], 1)
    expected = joint / joint.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(responsibilities(X, w, mu, cov), expected, rtol=1e-10)
    for bad in ([[1.0, 2.0], [2.0, 1.0]], [[-1.0, 0.0], [0.0, -1.0]]):  # indefinite, negative
        with pytest.raises(ValueError, match="positive definite"):
            responsibilities(X, w, mu, [cov[0], bad])


def test_mean_flow_closed_form():
    mean = np.array([[3.0, 2.0]])
    cov = np.array([[[4.0, 0.0], [0.0, 1.0]]])
    X = np.array([[3.0 + 2.0, 2.0], [3.0 + 10.0, 2.0], [3.0, 2.0 + 5.0]])
    v = mean_flow(X, [1.0], mean, cov, radius=1.5)
    assert np.allclose(v[0], 0.0)  # Mahalanobis distance 1 < 1.5
    np.testing.assert_allclose(v[1], [-10.0 * (1 - 1.5 / 5.0), 0.0])
    np.testing.assert_allclose(v[2], [0.0, -5.0 * (1 - 1.5 / 5.0)])


def test_mean_flow_factors_the_covariances_once(monkeypatch):
    from agents import flow
    from planners import numerics

    calls = []
    original = numerics.precision_cholesky

    def counting(cov):
        calls.append(cov.shape)
        return original(cov)

    monkeypatch.setattr(numerics, "precision_cholesky", counting)
    X = np.array([[0.0, 0.0], [5.0, 1.0]])
    covs = np.array([np.eye(2), 2.0 * np.eye(2)])
    flow.mean_flow(X, [0.5, 0.5], [[1.0, 0.0], [4.0, 1.0]], covs, radius=1.0)
    assert calls == [(2, 2, 2)]
