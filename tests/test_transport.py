"""Gaussian optimal transport against POT's independent implementations."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ot.gaussian import bures_wasserstein_distance, bures_wasserstein_mapping
from ot.gmm import gmm_ot_loss

from planners.transport import (
    bures_map,
    gaussian_geodesic,
    mixture_distance,
    mixture_distances,
    mixture_transport_plan,
)


def _spd(rng, k):
    A = rng.normal(size=(k, 2, 2))
    return A @ np.swapaxes(A, 1, 2) + 0.2 * np.eye(2)


@given(st.integers(0, 10_000))
@settings(max_examples=20, deadline=None)
def test_bures_map_matches_pot_and_pushes_covariance(seed):
    rng = np.random.default_rng(seed)
    C0, C1 = _spd(rng, 3), _spd(rng, 3)
    A = bures_map(C0, C1)
    for k in range(3):
        A_pot, _ = bures_wasserstein_mapping(np.zeros(2), np.zeros(2), C0[k], C1[k])
        np.testing.assert_allclose(A[k], A_pot, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(A @ C0 @ A, C1, rtol=1e-8, atol=1e-9)


@given(st.integers(0, 10_000))
@settings(max_examples=20, deadline=None)
def test_geodesic_end_points_and_linear_w2(seed):
    rng = np.random.default_rng(seed)
    m0, m1 = rng.normal(size=(2, 2)) * 5, rng.normal(size=(2, 2)) * 5
    C0, C1 = _spd(rng, 2), _spd(rng, 2)
    s = np.linspace(0.0, 1.0, 11)
    means, covs = gaussian_geodesic(m0, C0, m1, C1, s)
    np.testing.assert_array_equal(means[0], m0)
    np.testing.assert_array_equal(covs[0], C0)
    np.testing.assert_allclose(means[-1], m1, atol=1e-12)
    np.testing.assert_array_equal(covs[-1], C1)
    for k in range(2):
        total = float(bures_wasserstein_distance(m0[k], m1[k], C0[k], C1[k]))
        for j, sj in enumerate(s):
            w_from_start = float(bures_wasserstein_distance(m0[k], means[j, k], C0[k], covs[j, k]))
            w_to_goal = float(bures_wasserstein_distance(means[j, k], m1[k], covs[j, k], C1[k]))
            assert w_from_start == pytest.approx(sj * total, rel=1e-5, abs=1e-6)
            assert w_to_goal == pytest.approx((1 - sj) * total, rel=1e-5, abs=1e-6)


def test_mixture_distance_one_goal_component_closed_form():
    rng = np.random.default_rng(1)
    w = np.array([0.3, 0.7])
    m, C = rng.normal(size=(2, 2)), _spd(rng, 2)
    gm, gC = rng.normal(size=(1, 2)) + 3, _spd(rng, 1)
    expected = np.sqrt(
        sum(
            w[k] * float(bures_wasserstein_distance(m[k], gm[0], C[k], gC[0])) ** 2
            for k in range(2)
        )
    )
    assert mixture_distance(w, m, C, np.ones(1), gm, gC) == pytest.approx(expected, rel=1e-9)


def test_mixture_distances_batch_matches_pot_for_mixture_goal():
    rng = np.random.default_rng(2)
    T, K, J = 4, 2, 3
    W = rng.dirichlet(np.ones(K), size=T)
    M, C = rng.normal(size=(T, K, 2)), np.stack([_spd(rng, K) for _ in range(T)])
    gw, gm, gC = rng.dirichlet(np.ones(J)), rng.normal(size=(J, 2)), _spd(rng, J)
    got = mixture_distances(W, M, C, gw, gm, gC)
    for t in range(T):
        assert got[t] == pytest.approx(np.sqrt(gmm_ot_loss(M[t], gm, C[t], gC, W[t], gw)))


def test_transport_plan_marginals():
    rng = np.random.default_rng(3)
    w, v = np.array([0.2, 0.8]), np.array([0.5, 0.25, 0.25])
    P = mixture_transport_plan(
        w, rng.normal(size=(2, 2)), _spd(rng, 2), v, rng.normal(size=(3, 2)), _spd(rng, 3)
    )
    np.testing.assert_allclose(P.sum(axis=1), w, atol=1e-12)
    np.testing.assert_allclose(P.sum(axis=0), v, atol=1e-12)
