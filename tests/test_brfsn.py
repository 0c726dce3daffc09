"""The BRF-SN mixture on a grid against independent computations (scipy, finite differences)."""

import numpy as np
import pytest
from scipy import integrate
from scipy.stats import multivariate_normal as mvn

from planners import brfsn
from planners.numerics import precision_cholesky
from planners.obstacles import Circle, Rectangle
from planners.occupancy import OccupancyMap

# The grid's cell edges fall on the rectangle's edges (bounds and rectangle on a 0.1 lattice),
# so the binary Q is integrated without a staircase error.
BOUNDS = ((4.0, 2.0), (15.0, 17.0))
RECT = Rectangle((9.5, 5.0), (12.0, 14.0))
MEANS = np.array([[9.0, 12.0], [9.0, 7.0]])
COVS = np.array([[[1.0, 0.3], [0.3, 0.7]], [[1.0, -0.3], [-0.3, 0.7]]])
WEIGHTS = np.array([0.5, 0.5])


def box_probability(mean, cov, lower, upper):
    """P(lower < X < upper) for a bivariate normal, by inclusion-exclusion of its CDF."""
    d = mvn(mean, cov)
    (a1, a2), (b1, b2) = lower, upper
    return d.cdf([b1, b2]) - d.cdf([a1, b2]) - d.cdf([b1, a2]) + d.cdf([a1, a2])


@pytest.fixture(scope="module")
def occ():
    return OccupancyMap([RECT], bounds=BOUNDS)


def test_log_normalizers_match_the_normal_cdf(occ):
    quad = occ.quadrature(0.05)
    log_c = brfsn.log_normalizers(quad, MEANS, COVS)
    for k in range(2):
        exact = box_probability(MEANS[k], COVS[k], *BOUNDS) - box_probability(
            MEANS[k], COVS[k], RECT.lower, RECT.upper
        )
        assert np.exp(log_c[k]) == pytest.approx(exact, abs=2e-4)


def test_truncated_moments_match_scipy_adaptive_cubature():
    # A smooth Q (soft circle) so that adaptive cubature converges quickly.
    occ = OccupancyMap([Circle((1.0, 0.5), 0.8)], bounds=((-4, -4), (5, 5)), softness=0.3)
    mean, cov = np.array([[0.3, 0.0]]), np.array([[[0.8, 0.2], [0.2, 0.5]]])
    log_c, t_mean, t_scatter = brfsn.truncated_moments(occ.quadrature(0.02), mean, cov)
    pdf = mvn(mean[0], cov[0]).pdf

    def integrand(P):
        g = pdf(P) * occ.free_probability(P)
        dx, dy = P[:, 0] - mean[0, 0], P[:, 1] - mean[0, 1]
        return np.stack([g, g * P[:, 0], g * P[:, 1], g * dx * dx, g * dx * dy, g * dy * dy], 1)

    res = integrate.cubature(integrand, [-4, -4], [5, 5], rtol=1e-9, atol=1e-11)
    assert res.status == "converged"
    c, mx, my, sxx, sxy, syy = res.estimate
    assert np.exp(log_c[0]) == pytest.approx(c, rel=1e-4)
    np.testing.assert_allclose(t_mean[0], [mx / c, my / c], atol=1e-4)
    np.testing.assert_allclose(t_scatter[0], [[sxx / c, sxy / c], [sxy / c, syy / c]], atol=1e-4)


def test_log_density_matches_scipy_brute_force(occ):
    quad = occ.quadrature(0.1)
    log_c = brfsn.log_normalizers(quad, MEANS, COVS)
    X = np.array([[8.0, 10.0], [9.0, 12.0], [10.0, 10.0], [13.0, 3.0], [20.0, 5.0]])
    got = brfsn.log_density(X, occ, WEIGHTS, MEANS, COVS, log_c)
    q = (~RECT.contains(X) & occ.in_bounds(X)).astype(float)
    c = [
        np.sum(mvn(MEANS[k], COVS[k]).pdf(quad.points) * quad.free) * quad.cell_area for k in (0, 1)
    ]
    dens = q * sum(WEIGHTS[k] * mvn(MEANS[k], COVS[k]).pdf(X) / c[k] for k in (0, 1))
    with np.errstate(divide="ignore"):
        want = np.log(dens)
    assert np.array_equal(np.isinf(got), np.isinf(want))
    np.testing.assert_allclose(got[np.isfinite(want)], want[np.isfinite(want)], rtol=1e-10)


def test_responsibilities_rows_sum_to_one_and_are_uniform_where_q_is_zero(occ):
    quad = occ.quadrature(0.1)
    log_c = brfsn.log_normalizers(quad, MEANS, COVS)
    X = np.array([[8.0, 10.0], [10.0, 10.0]])
    log_prob, resp = brfsn.responsibilities(X, occ, WEIGHTS, MEANS, COVS, log_c)
    np.testing.assert_allclose(resp.sum(axis=1), 1.0)
    assert log_prob[1] == -np.inf
    np.testing.assert_array_equal(resp[1], [0.5, 0.5])


def _reference_terms(X, resp, quad, weights, means, L):
    """J̃ (without the entropy term) and J, computed with scipy on the same grid."""
    K = means.shape[0]
    logf = np.empty((X.shape[0], K))
    for k in range(K):
        cov = np.linalg.inv(L[k] @ L[k].T)
        d = mvn(means[k], cov)
        c = np.sum(d.pdf(quad.points) * quad.free) * quad.cell_area
        logf[:, k] = d.logpdf(X) - np.log(c)
    j_tilde = -np.sum(resp * (np.log(weights) + logf))
    nll = -np.sum(np.log(np.exp(logf) @ weights))
    return j_tilde, nll


def _rand_problem(seed):
    rng = np.random.default_rng(seed)
    occ = OccupancyMap([RECT], bounds=BOUNDS, softness=0.2)
    quad = occ.quadrature(0.1)
    X = np.concatenate([rng.normal(m, 0.8, size=(20, 2)) for m in MEANS])
    X = X[occ.is_free(X)]
    means = MEANS + rng.normal(0, 0.3, size=MEANS.shape)
    L = precision_cholesky(COVS * rng.uniform(0.7, 1.4, size=(2, 1, 1)))
    weights = np.array([0.4, 0.6])
    resp = rng.dirichlet([1.0, 1.0], size=X.shape[0])
    return X, np.log(occ.free_probability(X)), quad, weights, means, L, resp


@pytest.mark.parametrize("seed", [0, 1])
def test_m_step_gradients_match_finite_differences(seed):
    X, _, quad, weights, means, L, resp = _rand_problem(seed)
    _, g_mu, g_L = brfsn.m_step_gradients(X, resp, quad, means, L)
    h = 1e-6
    for k in range(2):
        for i in range(2):
            e = np.zeros_like(means)
            e[k, i] = h
            jp = _reference_terms(X, resp, quad, weights, means + e, L)[0]
            jm = _reference_terms(X, resp, quad, weights, means - e, L)[0]
            assert g_mu[k, i] == pytest.approx((jp - jm) / (2 * h), rel=1e-5, abs=1e-5)
        for i, j in [(0, 0), (1, 0), (1, 1)]:
            e = np.zeros_like(L)
            e[k, i, j] = h
            jp = _reference_terms(X, resp, quad, weights, means, L + e)[0]
            jm = _reference_terms(X, resp, quad, weights, means, L - e)[0]
            assert g_L[k, i, j] == pytest.approx((jp - jm) / (2 * h), rel=1e-5, abs=1e-5)
    assert np.all(np.triu(g_L, 1) == 0)


@pytest.mark.parametrize("seed", [0, 3])
def test_nll_gradients_match_finite_differences(seed):
    X, log_q, quad, weights, means, L, _ = _rand_problem(seed)
    nll, g_w, g_mu, g_L = brfsn.nll_gradients(X, log_q, quad, weights, means, L)
    ref = _reference_terms(X, np.zeros((X.shape[0], 2)), quad, weights, means, L)[1]
    assert nll == pytest.approx(ref - np.sum(log_q), rel=1e-10)
    h = 1e-6
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        jp = _reference_terms(X, np.zeros((X.shape[0], 2)), quad, weights + e, means, L)[1]
        jm = _reference_terms(X, np.zeros((X.shape[0], 2)), quad, weights - e, means, L)[1]
        assert g_w[k] == pytest.approx((jp - jm) / (2 * h), rel=1e-5)
        for i in range(2):
            e = np.zeros_like(means)
            e[k, i] = h
            jp = _reference_terms(X, np.zeros((X.shape[0], 2)), quad, weights, means + e, L)[1]
            jm = _reference_terms(X, np.zeros((X.shape[0], 2)), quad, weights, means - e, L)[1]
            assert g_mu[k, i] == pytest.approx((jp - jm) / (2 * h), rel=1e-5, abs=1e-5)
        for i, j in [(0, 0), (1, 0), (1, 1)]:
            e = np.zeros_like(L)
            e[k, i, j] = h
            jp = _reference_terms(X, np.zeros((X.shape[0], 2)), quad, weights, means, L + e)[1]
            jm = _reference_terms(X, np.zeros((X.shape[0], 2)), quad, weights, means, L - e)[1]
            assert g_L[k, i, j] == pytest.approx((jp - jm) / (2 * h), rel=1e-5, abs=1e-5)


def test_a_workspace_without_free_cells_is_an_error():
    occ = OccupancyMap([Rectangle((-1, -1), (2, 2))], bounds=((0, 0), (1, 1)))
    with pytest.raises(ValueError, match="no free cell"):
        brfsn.log_normalizers(occ.quadrature(0.1), MEANS, COVS)


def _build_grid_constants() -> OccupancyMap:
    """A map whose grid (300 x 200 nodes) has its BRF-SN constants built."""
    occ = OccupancyMap([Circle((15.0, 10.0), 1.0)], bounds=((0.0, 0.0), (30.0, 20.0)))
    brfsn.log_normalizers(occ.quadrature(0.1), MEANS, COVS)
    return occ


def test_grid_constants_live_and_die_with_their_grid():
    import gc
    import weakref

    occ = _build_grid_constants()
    quad = occ.quadrature(0.1)
    # A second evaluation reuses the constants kept with the grid ...
    first = brfsn._node_cache(quad)
    assert all(a is b for a, b in zip(brfsn._node_cache(quad), first, strict=True))
    nodes = weakref.ref(first[0])
    grid = weakref.ref(quad)
    del occ, quad, first
    gc.collect()
    # ... and nothing outside the grid keeps them once the map is dropped.
    assert grid() is None
    assert nodes() is None


def test_building_and_dropping_maps_keeps_memory_flat():
    import gc
    import tracemalloc

    occ = _build_grid_constants()
    quad = occ.quadrature(0.1)
    # What one map's grid and its constants take, counted from the arrays themselves (an
    # RSS difference for one build is at the allocator's mercy).
    arrays = (quad.points, quad.free, *brfsn._node_cache(quad))
    one = sum(a.nbytes for a in arrays if isinstance(a, np.ndarray)) / 2**20
    del occ, quad, arrays
    gc.collect()
    # Memory still allocated, as tracemalloc counts it (numpy reports its buffers to it): the
    # process's RSS would also count what the allocator keeps for reuse after a free, which
    # varies with the load and the order of the tests (this test once failed on RSS so).
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for _ in range(30):
            _build_grid_constants()
        gc.collect()
        grown = (tracemalloc.get_traced_memory()[0] - before) / 2**20
    finally:
        tracemalloc.stop()
    # 30 dead maps kept alive would take 30 times ``one`` (about 5 MB each).
    assert one > 2.0
    assert grown < 3.0 * one
