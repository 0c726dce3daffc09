"""The planners' potentials against finite differences, brute force and closed forms."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import multivariate_normal

from planners import Circle, OccupancyMap, Rectangle
from planners.numerics import cholesky_to_covariance, precision_cholesky
from planners.potentials import GridPotential

OCC = OccupancyMap(
    [Circle((6.0, 5.0), 0.8), Circle((5.0, 3.0), 0.5), Rectangle((3.0, 6.5), (4.0, 7.5))],
    bounds=((0.0, 0.0), (10.0, 8.0)),
)
W = np.array([0.4, 0.6])
MU = np.array([[3.0, 5.0], [5.0, 2.5]])
COV = np.array([[[1.0, 0.3], [0.3, 0.7]], [[0.8, -0.2], [-0.2, 0.5]]])
GOAL_M = np.array([[8.0, 4.0]])
GOAL_C = np.array([[[0.6, 0.1], [0.1, 0.5]]])


def _potential(skewed, gamma_sn, gamma_cs, gamma_rep=0.0, eta=0.01, resolution=0.1):
    return GridPotential(
        OCC.quadrature(resolution),
        W,
        np.ones(1),
        GOAL_M,
        GOAL_C,
        skewed=skewed,
        gamma_sn=gamma_sn,
        gamma_cs=gamma_cs,
        gamma_rep=gamma_rep,
        eta=eta,
    )


@pytest.mark.parametrize(
    ("skewed", "gammas"),
    [
        (True, (1.0, 0.0, 0.0)),
        (True, (0.0, 1.0, 0.0)),
        (True, (1.3, 0.7, 0.0)),
        (False, (1.0, 1.0, 0.0)),
        (False, (0.0, 0.0, 1.0)),
        (False, (1.3, 0.7, 1.0)),
    ],
)
def test_gradients_match_central_differences(skewed, gammas):
    U = _potential(skewed, *gammas)
    if gammas[2] > 0:
        assert U(MU, precision_cholesky(COV)).u_rep >= U.eta  # the repulsive term is active
    _assert_gradients_match_central_differences(U)


def _assert_gradients_match_central_differences(U):
    """∂U/∂μ and ∂U/∂L at (MU, COV) against central differences of U.total."""
    L = precision_cholesky(COV)
    v = U(MU, L)
    eps = 1e-6
    for k in range(2):
        for j in range(2):
            hi, lo = MU.copy(), MU.copy()
            hi[k, j] += eps
            lo[k, j] -= eps
            fd = (U(hi, L).total - U(lo, L).total) / (2 * eps)
            assert v.grad_means[k, j] == pytest.approx(fd, rel=1e-5, abs=1e-7)
        for a, b in [(0, 0), (1, 0), (1, 1)]:
            hi, lo = L.copy(), L.copy()
            hi[k, a, b] += eps
            lo[k, a, b] -= eps
            fd = (U(MU, hi).total - U(MU, lo).total) / (2 * eps)
            assert v.grad_chol[k, a, b] == pytest.approx(fd, rel=1e-5, abs=1e-7)
        assert v.grad_chol[k, 0, 1] == 0.0


def _brute_force(skewed):
    """U_SN, U_CS, U_Rep with scipy's Gaussians on the full grid, no log-space tricks."""
    quad = OCC.quadrature(0.1)
    X, Q, dA = quad.points, quad.free, quad.cell_area
    q = Q if skewed else np.ones_like(Q)

    def brf(m, C):
        g = multivariate_normal(m, C).pdf(X) * q
        return g / (g.sum() * dA)

    f = [brf(MU[k], COV[k]) for k in range(2)]
    fg = brf(GOAL_M[0], GOAL_C[0])
    p = W[0] * f[0] + W[1] * f[1]
    u_sn = 0.5 * math.log(np.sum((p - fg) ** 2) * dA)
    u_cs = sum(
        -W[k]
        * math.log(np.sum(f[k] * fg) * dA / math.sqrt(np.sum(f[k] ** 2) * dA * np.sum(fg**2) * dA))
        for k in range(2)
    )
    u_rep = np.sum(p * (1 - Q)) * dA
    return u_sn, u_cs, u_rep


@pytest.mark.parametrize("skewed", [True, False])
def test_values_match_brute_force(skewed):
    v = _potential(skewed, 1.0, 1.0)(MU, precision_cholesky(COV))
    u_sn, u_cs, u_rep = _brute_force(skewed)
    assert v.u_sn == pytest.approx(u_sn, rel=1e-10)
    assert v.u_cs == pytest.approx(u_cs, rel=1e-10)
    assert v.u_rep == pytest.approx(u_rep, rel=1e-10, abs=1e-14)
    assert v.total == pytest.approx(u_sn + u_cs, rel=1e-10)
    if skewed:
        assert v.u_rep == 0.0  # BRF-SN components put no mass on obstacles


def _closed_form_cs(m1, C1, m2, C2):
    """D_CS between two Gaussians in the plane (Kampa et al. 2011)."""
    log_overlap = multivariate_normal(m2, C1 + C2).logpdf(m1)
    log_self1 = -math.log(4 * math.pi * math.sqrt(np.linalg.det(C1)))
    log_self2 = -math.log(4 * math.pi * math.sqrt(np.linalg.det(C2)))
    return -log_overlap + 0.5 * (log_self1 + log_self2)


@pytest.mark.parametrize("separation", [3.0, 40.0])
def test_cauchy_schwarz_matches_closed_form_even_far_apart(separation):
    # Obstacle-free, big workspace: the Gaussians' mass outside is negligible. At 40 m with
    # these covariances the overlap is ~exp(-400), which linear-space sums would lose.
    occ = OccupancyMap([], bounds=((-20.0, -10.0), (60.0, 10.0)))
    C1, C2 = np.array([[0.8, 0.2], [0.2, 1.1]]), np.array([[1.2, -0.1], [-0.1, 0.6]])
    m1, m2 = np.array([0.0, 0.0]), np.array([separation, 1.0])
    U = GridPotential(
        occ.quadrature(0.1),
        np.ones(1),
        np.ones(1),
        m2[None],
        C2[None],
        skewed=False,
        gamma_sn=0.0,
        gamma_cs=1.0,
    )
    v = U(m1[None], precision_cholesky(C1[None]))
    assert math.isfinite(v.u_cs)
    assert v.u_cs == pytest.approx(_closed_form_cs(m1, C1, m2, C2), rel=1e-6)
    # ∂D_CS/∂μ_1 = (Σ_1 + Σ_2)^-1 (μ_1 - μ_2) for Gaussians.
    expected = np.linalg.solve(C1 + C2, m1 - m2)
    np.testing.assert_allclose(v.grad_means[0], expected, rtol=1e-6)


def test_obstacle_mass_is_u_rep_and_cholesky_round_trip():
    U = _potential(False, 1.0, 1.0)
    L = precision_cholesky(COV)
    assert U.obstacle_mass(MU, L) == pytest.approx(_brute_force(False)[2], rel=1e-10)
    np.testing.assert_allclose(cholesky_to_covariance(L), COV, rtol=1e-12)


def test_component_without_free_mass_is_a_clear_error():
    U = _potential(True, 1.0, 1.0)
    inside = np.array([[6.0, 5.0], [5.0, 2.5]])  # first mean in the big tree ...
    tiny = np.array([[[1e-4, 0.0], [0.0, 1e-4]], COV[1]])  # ... with a tiny spread
    with pytest.raises(ValueError, match=r"component 0 .*no free mass"):
        U(inside, precision_cholesky(tiny))


@given(st.integers(0, 10_000))
@settings(max_examples=10, deadline=None)
def test_gradients_match_finite_differences_at_random_parameters(seed):
    rng = np.random.default_rng(seed)
    means = rng.uniform([1.5, 1.5], [8.5, 6.5], size=(2, 2))
    A = rng.normal(scale=0.5, size=(2, 2, 2))
    covs = A @ np.swapaxes(A, 1, 2) + 0.3 * np.eye(2)
    U = _potential(seed % 2 == 0, 1.0, 0.5, gamma_rep=1.0, eta=0.0)
    L = precision_cholesky(covs)
    v = U(means, L)
    theta = np.concatenate([means.ravel(), L[:, [0, 1, 1], [0, 0, 1]].ravel()])
    grad = np.concatenate([v.grad_means.ravel(), v.grad_chol[:, [0, 1, 1], [0, 0, 1]].ravel()])

    def total(t):
        m = t[:4].reshape(2, 2)
        LL = np.zeros((2, 2, 2))
        LL[:, [0, 1, 1], [0, 0, 1]] = t[4:].reshape(2, 3)
        return U(m, LL).total

    eps = 1e-6
    fd = np.array(
        [(total(theta + eps * e) - total(theta - eps * e)) / (2 * eps) for e in np.eye(theta.size)]
    )
    np.testing.assert_allclose(grad, fd, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("skewed", [True, False])
def test_gradients_match_finite_differences_for_a_mixture_goal(skewed):
    # A goal of two components takes the log-space path through ln(Σ_j w_j f_j).
    U = GridPotential(
        OCC.quadrature(0.1),
        W,
        np.array([0.3, 0.7]),
        np.array([[8.0, 4.0], [7.0, 2.0]]),
        np.array([[[0.6, 0.1], [0.1, 0.5]], [[0.4, 0.0], [0.0, 0.3]]]),
        skewed=skewed,
        gamma_sn=1.0,
        gamma_cs=0.7,
        gamma_rep=1.0,
        eta=0.0,
    )
    _assert_gradients_match_central_differences(U)
