"""SkewNormalMixture: density, sampling, fitting, bad input and JSON, checked independently."""

import json
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.stats import multivariate_normal as mvn
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.mixture import GaussianMixture

from planners import Circle, Ellipse, OccupancyMap, Polygon, Rectangle, SkewNormalMixture
from planners.snmm import MIN_FREE_MASS, CoarseGridWarning, ConvergenceWarning

BOUNDS = ((4.0, 2.0), (15.0, 17.0))
RECT = Rectangle((9.5, 5.0), (12.0, 14.0))
WEIGHTS = [0.5, 0.5]
MEANS = [[9.0, 12.0], [9.0, 7.0]]
COVS = [[[1.0, 0.3], [0.3, 0.7]], [[1.0, -0.3], [-0.3, 0.7]]]


@pytest.fixture(scope="module")
def occ():
    return OccupancyMap([RECT], bounds=BOUNDS)


@pytest.fixture(scope="module")
def truth(occ):
    return SkewNormalMixture.from_parameters(WEIGHTS, MEANS, COVS, occupancy=occ, resolution=0.1)


@pytest.fixture(scope="module")
def data(truth):
    return truth.sample(300, random_state=0)[0]


# -- the density --------------------------------------------------------------------------


def test_density_integrates_to_one_on_a_much_finer_grid(truth, occ):
    fine = occ.quadrature(0.025)
    total = np.sum(np.exp(truth.score_samples(fine.points))) * fine.cell_area
    assert total == pytest.approx(1.0, abs=1e-4)


@pytest.fixture(scope="module")
def fine_normalisers(occ):
    """c_i = ∫ φ_i Q dx by scipy's pdf summed over a 0.01 grid (1.65 million cells)."""
    fine = occ.quadrature(0.01)
    return [
        np.sum(mvn(m, c).pdf(fine.points) * fine.free) * fine.cell_area
        for m, c in zip(MEANS, COVS, strict=True)
    ]


@pytest.mark.parametrize(("resolution", "atol"), [(0.1, 2e-4), (0.025, 1e-5)])
def test_score_samples_matches_scipy_times_q_over_a_fine_grid_normaliser(
    occ, fine_normalisers, resolution, atol
):
    model = SkewNormalMixture.from_parameters(
        WEIGHTS, MEANS, COVS, occupancy=occ, resolution=resolution
    )
    X = np.array([[8.0, 10.0], [9.0, 12.0], [9.4, 6.0], [12.5, 9.0], [5.0, 16.0]])
    dens = sum(
        w * mvn(m, c).pdf(X) / norm
        for w, m, c, norm in zip(WEIGHTS, MEANS, COVS, fine_normalisers, strict=True)
    )
    np.testing.assert_allclose(model.score_samples(X), np.log(dens), atol=atol)


def test_score_samples_is_minus_inf_inside_obstacles_and_outside_bounds(truth):
    X = np.array([[10.0, 10.0], [11.9, 5.1], [3.0, 10.0], [9.0, 20.0]])
    assert np.all(truth.score_samples(X) == -np.inf)
    assert truth.score(X) == -np.inf


def test_predict_proba_matches_bayes_rule(truth):
    X = np.array([[8.0, 10.0], [9.0, 9.5]])
    p = [
        w * mvn(m, c).pdf(X) / np.exp(lc)
        for w, m, c, lc in zip(WEIGHTS, MEANS, COVS, truth.log_normalizers_, strict=True)
    ]
    want = np.stack(p, axis=1) / np.sum(p, axis=0)[:, None]
    np.testing.assert_allclose(truth.predict_proba(X), want, rtol=1e-10)
    np.testing.assert_array_equal(truth.predict(X), np.argmax(want, axis=1))


def test_bic_and_aic_follow_their_formulas(truth, data):
    log_l = np.sum(truth.score_samples(data))
    p = 2 * 6 - 1
    assert truth.bic(data) == pytest.approx(-2 * log_l + p * np.log(300))
    assert truth.aic(data) == pytest.approx(-2 * log_l + 2 * p)


# -- sampling -----------------------------------------------------------------------------


def test_samples_reproduce_the_grid_moments_and_avoid_the_obstacle(truth, occ):
    X, labels = truth.sample(40_000, random_state=1)
    assert X.shape == (40_000, 2) and labels.shape == (40_000,)
    assert occ.is_free(X).all()
    fine = occ.quadrature(0.02)
    p = np.exp(truth.score_samples(fine.points)) * fine.cell_area
    mean = p @ fine.points
    cov = (fine.points - mean).T @ ((fine.points - mean) * p[:, None])
    se = np.sqrt(np.diag(cov) / X.shape[0])
    assert np.all(np.abs(X.mean(axis=0) - mean) < 4 * se)
    np.testing.assert_allclose(np.cov(X.T), cov, atol=0.06)
    assert abs(np.mean(labels == 0) - 0.5) < 4 * np.sqrt(0.25 / X.shape[0])


def test_sampling_is_deterministic_for_a_seed(truth):
    a, la = truth.sample(500, random_state=7)
    b, lb = truth.sample(500, random_state=np.random.default_rng(7))
    c, _ = truth.sample(500, random_state=8)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(la, lb)
    assert not np.array_equal(a, c)


# -- property tests -------------------------------------------------------------------------

shapes = st.one_of(
    st.builds(
        lambda x, y, r: Circle((x, y), r),
        st.floats(-2, 2),
        st.floats(-2, 2),
        st.floats(0.2, 1.5),
    ),
    st.builds(
        lambda x, y, w, h: Rectangle((x, y), (x + w, y + h)),
        st.floats(-2, 1),
        st.floats(-2, 1),
        st.floats(0.3, 2),
        st.floats(0.3, 2),
    ),
    st.builds(
        lambda x, y, s, a: Polygon(
            [[x + s * np.cos(a + t), y + s * np.sin(a + t)] for t in (0, 2.1, 4.2)]
        ),
        st.floats(-2, 2),
        st.floats(-2, 2),
        st.floats(0.4, 1.5),
        st.floats(0, 3),
    ),
    st.builds(
        lambda x, y, a, b, t: Ellipse((x, y), (a, b), t),
        st.floats(-2, 2),
        st.floats(-2, 2),
        st.floats(0.3, 1.5),
        st.floats(0.3, 1.5),
        st.floats(0, 3),
    ),
)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    obstacle=shapes,
    n_components=st.integers(1, 3),
    seed=st.integers(0, 10_000),
    softness=st.sampled_from([0.0, 0.2]),
)
def test_density_is_normalised_nonnegative_and_zero_inside_obstacles(
    obstacle, n_components, seed, softness
):
    rng = np.random.default_rng(seed)
    occ = OccupancyMap([obstacle], bounds=((-5, -5), (5, 5)), softness=softness)
    weights = rng.dirichlet(np.ones(n_components) * 2)
    weights = np.maximum(weights, 0.05)
    weights /= weights.sum()
    means = rng.uniform(-2.5, 2.5, size=(n_components, 2))
    A = rng.normal(size=(n_components, 2, 2)) * 0.5
    covs = A @ np.swapaxes(A, 1, 2) + 0.3 * np.eye(2)
    try:
        model = SkewNormalMixture.from_parameters(
            weights, means, covs, occupancy=occ, resolution=0.05
        )
    except ValueError as exc:  # a component buried in the obstacle: a clear error
        assert "free mass" in str(exc)
        return
    fine = occ.quadrature(0.05)
    log_p = model.score_samples(fine.points)
    assert not np.isnan(log_p).any()
    assert np.all(np.exp(log_p) >= 0)
    # On the model's own grid the density sums to one exactly (up to round-off).
    assert np.sum(np.exp(log_p)) * fine.cell_area == pytest.approx(1.0, rel=1e-9)
    # On a grid twice as fine (an independent quadrature) it still integrates to one, up to
    # the binary edge's staircase error on the model's grid.
    finer = occ.quadrature(0.025)
    total = np.sum(np.exp(model.score_samples(finer.points))) * finer.cell_area
    assert total == pytest.approx(1.0, abs=0.02 if softness == 0.0 else 1e-3)
    # Where Q = 0 (binary map: inside the obstacle) the log density is -inf.
    if softness == 0.0:
        lo, hi = obstacle.bounding_box()
        inside = rng.uniform(lo, hi, size=(400, 2))
        inside = inside[obstacle.contains(inside)]
        assert inside.shape[0] > 0
        assert np.all(model.score_samples(inside) == -np.inf)
    outside = np.array([[-5.5, 0.0], [0.0, 5.2]])
    assert np.all(model.score_samples(outside) == -np.inf)
    X, _ = model.sample(200, random_state=seed)
    assert np.all(occ.free_probability(X) > 0)


# -- fitting ------------------------------------------------------------------------------


def test_fit_beats_the_gmm_and_lands_near_the_truth(occ, data, truth):
    model = SkewNormalMixture(2, occupancy=occ, random_state=0).fit(data)
    gmm = GaussianMixture(2, random_state=0).fit(data)
    assert model.converged_
    nll = -model.score(data) * 300
    assert nll < -gmm.score(data) * 300 - 30  # the GMM wastes mass in the obstacle
    assert nll <= -truth.score(data) * 300  # the MLE is at least as good as the truth
    order = np.argsort(model.means_[:, 1])[::-1]
    np.testing.assert_allclose(model.means_[order], MEANS, atol=0.35)
    np.testing.assert_allclose(model.weights_[order], WEIGHTS, atol=0.08)


def test_fit_is_a_moment_matching_stationary_point(occ, data):
    # The paper's gradients vanish at the optimum: each truncated component's mean and
    # scatter about μ_i equal the responsibility-weighted sample mean and scatter.
    from planners import brfsn

    model = SkewNormalMixture(2, occupancy=occ, random_state=0, tol=1e-9).fit(data)
    resp = model.predict_proba(data)
    Nk = resp.sum(axis=0)
    _, t_mean, t_scatter = brfsn.truncated_moments(
        occ.quadrature(0.1), model.means_, model.covariances_
    )
    mu_hat = resp.T @ data / Nk[:, None]
    np.testing.assert_allclose(t_mean, mu_hat, atol=2e-3)
    for k in range(2):
        d = data - model.means_[k]
        np.testing.assert_allclose(t_scatter[k], (resp[:, k] * d.T) @ d / Nk[k], atol=5e-3)
    np.testing.assert_allclose(model.weights_, Nk / 300, atol=1e-3)


def test_default_solver_is_no_worse_than_algorithm_1(occ, data):
    lbfgs = SkewNormalMixture(2, occupancy=occ, random_state=0).fit(data)
    em = SkewNormalMixture(2, occupancy=occ, random_state=0, solver="em").fit(data)
    assert em.n_iter_ > 1
    assert lbfgs.score(data) >= em.score(data) - 1e-9
    # Both start from the same GMM and reach the same optimum.
    assert lbfgs.score(data) == pytest.approx(em.score(data), abs=1e-4)


def test_algorithm_1_decreases_the_nll_from_the_gmm_start(occ, data):
    gmm = GaussianMixture(2, random_state=0).fit(data)
    start = SkewNormalMixture.from_parameters(
        gmm.weights_, gmm.means_, gmm.covariances_, occupancy=occ
    )
    em = SkewNormalMixture(2, occupancy=occ, solver="em", max_iter=3, random_state=0)
    with pytest.warns(ConvergenceWarning, match="max_iter=3"):
        em.fit(data)
    assert em.score(data) > start.score(data) + 0.05


def test_one_step_of_algorithm_1_is_the_papers_update(occ, data):
    from planners import brfsn
    from planners.numerics import precision_cholesky

    w0 = np.array([0.4, 0.6])
    m0 = np.array([[8.6, 11.8], [8.5, 7.3]])
    C0 = np.array([[[0.6, 0.1], [0.1, 0.8]], [[0.5, -0.1], [-0.1, 0.6]]])
    model = SkewNormalMixture(
        2,
        occupancy=occ,
        solver="em",
        max_iter=1,
        inner_iter=1,
        weights_init=w0,
        means_init=m0,
        covariances_init=C0,
        learning_rate_mean=0.3,
        learning_rate_precision=0.05,
        reg_covar=0.0,  # the paper's update has no regularisation
    )
    with pytest.warns(ConvergenceWarning):
        model.fit(data)
    # E-step with scipy (eq. gamma_n_i), weights as mean responsibilities (eq. cal_omega_k),
    # then one gradient step on μ and L (eqs. update_mu .. update_Sigma).
    quad = occ.quadrature(0.1)
    f = np.stack(
        [
            w0[k]
            * mvn(m0[k], C0[k]).pdf(data)
            / (np.sum(mvn(m0[k], C0[k]).pdf(quad.points) * quad.free) * quad.cell_area)
            for k in range(2)
        ],
        axis=1,
    )
    resp = f / f.sum(axis=1, keepdims=True)
    L0 = precision_cholesky(C0)
    _, g_mu, g_L = brfsn.m_step_gradients(data, resp, quad, m0, L0)
    L1 = L0 - 0.05 * g_L / 300
    np.testing.assert_allclose(model.weights_, resp.mean(axis=0), rtol=1e-10)
    np.testing.assert_allclose(model.means_, m0 - 0.3 * g_mu / 300, rtol=1e-10)
    np.testing.assert_allclose(
        model.covariances_, np.linalg.inv(L1 @ np.swapaxes(L1, 1, 2)), rtol=1e-9
    )
    assert model.n_iter_ == 1 and not model.converged_


def test_lbfgs_objective_gradient_matches_finite_differences(occ, data, monkeypatch):
    # The default solver's chain rule (softmax weight logits, log-diagonal of L) on top of
    # brfsn.nll_gradients: capture the objective it hands to scipy and difference it.
    from scipy.optimize import approx_fprime

    import planners.fitting

    captured = {}
    real_minimize = planners.fitting.minimize

    def spy(fun, x0, **kwargs):
        captured.update(fun=fun, x0=np.array(x0))
        return real_minimize(fun, x0, **kwargs)

    monkeypatch.setattr(planners.fitting, "minimize", spy)
    with pytest.warns(ConvergenceWarning):
        SkewNormalMixture(2, occupancy=occ, random_state=0, max_iter=1).fit(data[:120])
    fun, x0 = captured["fun"], captured["x0"]
    rng = np.random.default_rng(0)
    for theta in (x0, x0 + rng.normal(scale=0.05, size=x0.shape)):
        grad = fun(theta)[1]
        fd = approx_fprime(theta, lambda t: fun(t)[0], 1e-7)
        np.testing.assert_allclose(grad, fd, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("seed", [0, 5])
def test_fit_on_near_uniform_data_keeps_components_in_the_workspace(occ, seed):
    # Uniform data: without bounds one component's mean ran off to (-12, 63) with a
    # diverging variance, ending in a vanished free mass or a singular covariance.
    U = np.random.default_rng(0).uniform((4, 2), (15, 17), size=(400, 2))
    U = U[occ.is_free(U)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model = SkewNormalMixture(2, occupancy=occ, random_state=seed).fit(U)
    (x0, y0), (x1, y1) = occ.bounds
    assert np.all((model.means_ >= (x0, y0)) & (model.means_ <= (x1, y1)))
    assert np.all(model.log_normalizers_ >= np.log(MIN_FREE_MASS))
    # Near-uniform data: about the uniform density's log-likelihood, -log(free area).
    free_area = 11 * 15 - 2.5 * 9
    assert model.score(U) == pytest.approx(-np.log(free_area), abs=0.05)


def test_partial_start_is_an_error(occ, data):
    with pytest.raises(ValueError, match="all of weights_init"):
        SkewNormalMixture(2, occupancy=occ, means_init=[[9, 12], [9, 7]]).fit(data)


def test_fit_is_deterministic_for_a_seed(occ, data):
    a = SkewNormalMixture(2, occupancy=occ, random_state=3, n_init=2).fit(data)
    b = SkewNormalMixture(2, occupancy=occ, random_state=3, n_init=2).fit(data)
    np.testing.assert_array_equal(a.means_, b.means_)
    np.testing.assert_array_equal(a.covariances_, b.covariances_)


def test_non_convergence_warns_and_says_what_to_change(occ, data):
    with pytest.warns(ConvergenceWarning, match="increase max_iter"):
        SkewNormalMixture(2, occupancy=occ, max_iter=1, random_state=0).fit(data)


def test_coarse_grid_warns(occ):
    with pytest.warns(CoarseGridWarning, match="finer resolution"):
        SkewNormalMixture.from_parameters(
            [1.0], [[7.0, 9.0]], [[[0.05, 0.0], [0.0, 1.0]]], occupancy=occ, resolution=0.5
        )


def test_estimator_protocol(occ, data):
    model = SkewNormalMixture(2, occupancy=occ, solver="em", max_iter=5)
    assert "solver='em'" in repr(model)
    assert clone(model).get_params()["max_iter"] == 5
    with pytest.raises(NotFittedError):
        model.score_samples(data)
    with pytest.raises(NotFittedError):
        model.sample(3)


# -- bad input ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("X", "match"),
    [
        (np.array([[5.0, 5.0], [np.nan, 3.0]]), "non-finite"),
        (np.array([[5.0, 5.0], [6.0, np.inf]]), "non-finite"),
        (np.zeros((4, 3)), r"shape \(n, 2\)"),
        ("abc", "real numbers"),
        (np.array([[5.0, 5.0]]), "fewer than n_components=2"),
        (np.array([[5.0, 5.0]] * 3), r"1 distinct point\(s\) among its 3 samples, fewer than"),
    ],
)
def test_bad_training_data(occ, X, match):
    with pytest.raises(ValueError, match=match):
        SkewNormalMixture(2, occupancy=occ).fit(X)


@pytest.mark.parametrize(
    ("X", "what"),
    [
        (np.full((10, 2), 6.0) + 1j, "complex numbers"),  # not cast to its real part
        (np.full((10, 2), 6.0).astype(complex), "complex numbers"),  # even with 0j
        (np.full((10, 2), 6, dtype="datetime64[s]"), "datetimes"),
        (np.full((10, 2), 6, dtype="timedelta64[s]"), "timedeltas"),
        (np.full((10, 2), "6.0", dtype=object), "element 0 is a str"),
        (np.full((10, 2), "6.0"), "strings"),
        ([[6.0, 6.0]] * 9 + [[6.0, 6.0 + 1j]], "element 19 is a complex"),
    ],
)
def test_training_data_that_is_not_real_numbers_is_refused(occ, X, what):
    with pytest.raises(ValueError, match=f"X must hold real numbers.*{what}"):
        SkewNormalMixture(1, occupancy=occ).fit(X)


@pytest.mark.parametrize("seed", ["abc", -1, 1.5])
def test_a_bad_random_state_is_a_clear_error(truth, data, occ, seed):
    with pytest.raises(ValueError, match=f"random_state must be .*; got {seed!r}"):
        truth.sample(3, random_state=seed)
    with pytest.raises(ValueError, match=f"random_state must be .*; got {seed!r}"):
        SkewNormalMixture(2, occupancy=occ, random_state=seed).fit(data)


def test_scores_of_no_points_are_an_error_not_nan(truth):
    empty = np.zeros((0, 2))
    assert truth.score_samples(empty).shape == (0,)
    for method in (truth.score, truth.bic, truth.aic):
        with pytest.raises(ValueError, match="X holds no points"):
            method(empty)


def test_one_sample_is_a_clear_error_unless_a_start_is_given(occ):
    with pytest.raises(ValueError, match="X has 1 sample; the Gaussian-mixture start needs"):
        SkewNormalMixture(1, occupancy=occ).fit([[5.0, 5.0]])
    model = SkewNormalMixture(
        1, occupancy=occ, weights_init=[1.0], means_init=[[5.0, 5.0]], covariances_init=COVS[:1]
    ).fit([[5.0, 5.0]])
    assert np.isfinite(model.score([[5.0, 5.0]]))


def test_training_samples_in_obstacles_are_reported_with_where(occ, data):
    X = np.concatenate([data[:50], [[10.0, 10.0], [11.0, 6.0], [20.0, 3.0]]])
    with pytest.raises(ValueError, match=r"3 of 53 training samples .*rows \[50, 51, 52\]"):
        SkewNormalMixture(2, occupancy=occ).fit(X)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_components": 0}, "n_components"),
        ({"solver": "newton"}, "solver"),
        ({"max_iter": 0}, "max_iter"),
        ({"tol": -1.0}, "tol"),
        ({"resolution": 0.0}, "resolution"),
        ({"learning_rate_mean": 0.0}, "learning_rate_mean"),
        ({"n_init": 1.5}, "n_init"),
        ({"occupancy": "map"}, "OccupancyMap"),
    ],
)
def test_bad_hyperparameters_are_reported_in_fit(occ, data, kwargs, match):
    params = {"n_components": 2, "occupancy": occ, **kwargs}
    model = SkewNormalMixture(**params)  # __init__ only stores
    with pytest.raises(ValueError, match=match):
        model.fit(data)


@pytest.mark.parametrize(
    ("weights", "means", "covs", "match"),
    [
        ([0.5, 0.5], MEANS, [[[1.0, 2.0], [2.0, 1.0]], COVS[1]], r"covariances\[0\].*positive"),
        ([0.5, 0.5], MEANS, [[[1.0, 0.3], [0.0, 0.7]], COVS[1]], "symmetric"),
        ([0.5, 0.5], MEANS, COVS[:1], "2 matrices"),
        ([0.7, 0.5], MEANS, COVS, "sum to 1"),
        ([1.2, -0.2], MEANS, COVS, "positive"),
        ([0.5, 0.5], [[9.0, 12.0]], COVS, r"shape \(2, 2\)"),
        ([0.5, 0.5], [[9.0, np.nan], [9.0, 7.0]], COVS, "non-finite"),
    ],
)
def test_bad_parameters(occ, weights, means, covs, match):
    with pytest.raises(ValueError, match=match):
        SkewNormalMixture.from_parameters(weights, means, covs, occupancy=occ)


def test_unknown_constructor_arguments_in_from_parameters(occ):
    with pytest.raises(ValueError, match=r"unknown SkewNormalMixture arguments \['colour'\]"):
        SkewNormalMixture.from_parameters(WEIGHTS, MEANS, COVS, occupancy=occ, colour="red")


def test_component_buried_in_the_obstacle_is_an_error_not_nan(occ):
    with pytest.raises(ValueError, match=r"component 1 .* free mass"):
        SkewNormalMixture.from_parameters(
            WEIGHTS,
            [[7.0, 9.0], [10.75, 9.5]],
            [COVS[0], [[0.01, 0], [0, 0.01]]],
            occupancy=occ,
            resolution=0.05,
        )
    assert MIN_FREE_MASS > 0


def test_a_component_narrower_than_the_grid_is_blamed_on_the_grid_not_the_obstacles(occ):
    # Mean in free space, σ = 1e-4 on a 0.1 grid: every node is 500 σ away, so c = 0 there.
    with pytest.raises(ValueError, match=r"component 0 .*mean is free.*finer resolution") as e:
        SkewNormalMixture.from_parameters(
            [1.0], [[5.0, 5.0]], [[[1e-8, 0.0], [0.0, 1e-8]]], occupancy=occ
        )
    assert "inside the obstacles" not in str(e.value)


def test_algorithm_1_from_a_collapsed_start_says_to_refine_the_grid(occ):
    # Two identical samples: the GMM start has σ = sqrt(reg_covar) = 1e-3, far below a cell.
    model = SkewNormalMixture(1, occupancy=occ, solver="em")
    with (
        pytest.warns(ConvergenceWarning, match="the 2 samples lie at one point"),
        pytest.raises(ValueError, match=r"Algorithm 1 at iteration 1: .*finer resolution"),
    ):
        model.fit([[5.0, 5.0], [5.0, 5.0]])


def test_sampling_a_component_nearly_buried_in_the_obstacle_is_an_error_not_a_hang(occ):
    # Free mass about 2e-8: above MIN_FREE_MASS, but rejection would need ~5e8 draws.
    model = SkewNormalMixture.from_parameters(
        [1.0], [[10.75, 9.5]], [[[0.05, 0.0], [0.0, 0.05]]], occupancy=occ, resolution=0.05
    )
    assert MIN_FREE_MASS < np.exp(model.log_normalizers_[0]) < 1e-7
    with pytest.raises(ValueError, match=r"component 0 .* free mass c = 2.*Gaussian draws"):
        model.sample(10, random_state=0)


# Small uniform samples near a tree, in a 10 m workspace: Algorithm 1 used to end in a bare
# numpy LinAlgError from its M-step (the first four) or report convergence with variances of
# 1e10 to 1e15 m^2 and no warning (the last three).
_TREE = OccupancyMap([Circle((5.0, 5.0), 1.0)], bounds=((0.0, 0.0), (10.0, 10.0)))
_SMALL_SAMPLES = [(5, 5), (5, 13), (8, 0), (12, 5), (5, 12), (12, 0), (5, 10)]


def _uniform_sample(n, seed):
    X = np.random.default_rng(seed).uniform(0.5, 9.5, (n, 2))
    return X[_TREE.free_probability(X) > 0]


@pytest.mark.parametrize(("n", "seed"), _SMALL_SAMPLES)
def test_algorithm_1_on_small_samples_ends_in_a_usable_model_or_says_what_to_change(n, seed):
    model = SkewNormalMixture(1, occupancy=_TREE, solver="em", random_state=0)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            model.fit(_uniform_sample(n, seed))
    except ValueError as exc:
        assert type(exc) is ValueError  # not numpy's LinAlgError (a ValueError subclass)
        assert "solver='lbfgs'" in str(exc) and "more samples" in str(exc)
        return
    diagonal = np.hypot(10.0, 10.0)
    assert np.sqrt(np.linalg.eigvalsh(model.covariances_).max()) <= 10 * diagonal
    model.sample(100, random_state=0)  # usable


def test_algorithm_1_refuses_a_component_that_ran_off_the_workspace():
    model = SkewNormalMixture(1, occupancy=_TREE, solver="em", random_state=0)
    with pytest.raises(ValueError, match=r"Algorithm 1 ran off: component 0 has standard devi"):
        model.fit(_uniform_sample(5, 10))


def test_a_component_wider_than_the_workspace_is_a_warning():
    model = SkewNormalMixture(1, occupancy=_TREE, random_state=0)
    with pytest.warns(ConvergenceWarning, match=r"component 0 .* wider than the workspace"):
        model.fit(_uniform_sample(5, 10))
    assert np.sqrt(np.linalg.eigvalsh(model.covariances_).max()) > np.hypot(10.0, 10.0)


def test_algorithm_1_regularises_the_covariance_as_sklearn_does():
    # Far from the walls and the tree the BRF-SN component is the Gaussian itself, so
    # Algorithm 1's fixed point is sklearn's M-step: sample covariance + reg_covar I.
    occ = OccupancyMap([Circle((18.0, 18.0), 0.5)], bounds=((0.0, 0.0), (20.0, 20.0)))
    rng = np.random.default_rng(1)
    X = rng.multivariate_normal([9.0, 10.0], [[1.0, 0.3], [0.3, 0.6]], size=200)
    for reg in (0.0, 0.5):
        em = SkewNormalMixture(
            1,
            occupancy=occ,
            resolution=0.2,
            solver="em",
            reg_covar=reg,
            tol=1e-12,
            max_iter=400,
            random_state=0,
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            em.fit(X)
        gmm = GaussianMixture(1, reg_covar=reg, random_state=0).fit(X)
        np.testing.assert_allclose(em.covariances_[0], gmm.covariances_[0], atol=2e-3)
        np.testing.assert_allclose(em.means_[0], gmm.means_[0], atol=2e-3)


def test_identical_samples_warn_and_reg_covar_sets_their_spread_as_in_sklearn(occ):
    X = np.tile([[6.0, 9.0]], (20, 1))
    with pytest.warns(ConvergenceWarning, match="the 20 samples lie at one point"):
        with pytest.raises(ValueError, match=r"Raise reg_covar \(now 1e-06; 0.0625 keeps"):
            SkewNormalMixture(1, occupancy=occ, solver="em").fit(X)
    with pytest.warns(ConvergenceWarning, match="lie at one point"):
        em = SkewNormalMixture(1, occupancy=occ, solver="em", reg_covar=0.0625).fit(X)
    gmm = GaussianMixture(1, reg_covar=0.0625).fit(X)
    np.testing.assert_allclose(em.covariances_, gmm.covariances_, atol=1e-9)
    line = np.column_stack([np.linspace(5.0, 8.0, 20), np.full(20, 9.0)])
    with pytest.warns(ConvergenceWarning, match="the 20 samples lie on one line"):
        SkewNormalMixture(1, occupancy=occ).fit(line)


def test_diverging_algorithm_1_says_to_lower_the_learning_rates(occ, data):
    model = SkewNormalMixture(
        1, occupancy=occ, solver="em", learning_rate_precision=50.0, random_state=0
    )
    with pytest.raises(ValueError, match=r"(?i)lower learning_rate"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.fit(data)


# -- JSON -----------------------------------------------------------------------------------


def test_json_round_trip_is_exact(occ, data, tmp_path):
    model = SkewNormalMixture(
        2,
        occupancy=occ,
        random_state=0,
        weights_init=np.array([0.5, 0.5]),
        means_init=np.array(MEANS),
        covariances_init=np.array(COVS),
    ).fit(data)
    path = tmp_path / "model.json"
    model.save(path)
    back = SkewNormalMixture.load(path)
    for name in ("weights_", "means_", "covariances_", "log_normalizers_"):
        np.testing.assert_array_equal(getattr(back, name), getattr(model, name))
    np.testing.assert_array_equal(back.score_samples(data), model.score_samples(data))
    assert back.get_params(deep=False).keys() == model.get_params(deep=False).keys()
    assert back.occupancy.to_dict() == occ.to_dict()
    assert back.converged_ == model.converged_ and back.n_iter_ == model.n_iter_


def test_numpy_scalar_hyperparameters_survive_the_json_round_trip(occ):
    model = SkewNormalMixture.from_parameters(
        WEIGHTS,
        MEANS,
        COVS,
        occupancy=occ,
        max_iter=np.int64(50),
        tol=np.float32(1e-4),
        random_state=np.int64(7),
    )
    back = SkewNormalMixture.from_json(model.to_json())
    params = back.get_params()
    assert (params["max_iter"], params["random_state"]) == (50, 7)
    assert params["tol"] == pytest.approx(1e-4)


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d.pop("means"), "missing keys"),
        (lambda d: d.update(extra=1), "unknown keys"),
        (lambda d: d.update(format="pickle"), "format"),
        (lambda d: d.update(version=99), "version"),
        (lambda d: d.update(means=[[1.0, 2.0]]), "shape"),
        (lambda d: d.update(covariances="x"), "covariances"),
        (lambda d: d["params"].update(colour="red"), "unknown params"),
        (lambda d: d.update(occupancy={"bounds": 3}), "bounds"),
        (lambda d: d.update(n_iter=None), "'n_iter' must be an integer >= 0; got None"),
        (lambda d: d.update(n_iter="12"), "'n_iter' must be an integer"),
        (lambda d: d.update(converged="no"), "'converged' must be True or False; got 'no'"),
        (
            lambda d: d["occupancy"].update(obstacles=[{"kind": ["circle"]}]),
            "unknown obstacle kind",
        ),
        # Strict types: the constructors' checks, no coercion.
        (lambda d: d["occupancy"]["obstacles"][0].update(lower=["9.5", 5]), "Rectangle.lower"),
        (lambda d: d["occupancy"].update(softness=True), "softness .* got True"),
        (lambda d: d.update(converged=1), "'converged' must be True or False; got 1"),
        (lambda d: d.update(version="1"), "'version' must be an integer"),
        (lambda d: d["params"].update(verbose="false"), "verbose must be True or False"),
        (lambda d: d["params"].update(random_state="7"), "random_state must be"),
        (lambda d: d["params"].update(max_iter=2.0), "max_iter must be an integer"),
        (
            lambda d: d["params"].update(
                weights_init=[0.5, 0.5], means_init=[None, None], covariances_init=COVS
            ),
            "means_init must hold real numbers; element 0 is a NoneType",
        ),
        (lambda d: d["params"].update(means_init=[[9.0, 12.0]]), "give all of weights_init"),
        (lambda d: d["weights"].__setitem__(0, True), "weights must hold real numbers"),
    ],
)
def test_malformed_json_is_a_clear_error(truth, tmp_path, mutate, match):
    data = truth.to_dict()
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=match) as info:
        SkewNormalMixture.load(path)
    assert str(info.value).startswith(f"mixture file {str(path)!r}: ")


def test_not_json_is_a_clear_error(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text("{not json")
    with pytest.raises(ValueError, match=r"mixture file '.*bad\.json' is not valid JSON"):
        SkewNormalMixture.load(path)
    with pytest.raises(ValueError, match="JSON object"):
        SkewNormalMixture.from_json("[1, 2]")
