"""Re-planning (swarm_env.replanning): the fit from positions, the plan to the goal now."""

import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from planners import SkewNormalMixture, plan_displacement_interpolation
from swarm_env import forest_i
from swarm_env.disturbances import Disturbances, GoalShiftConfig
from swarm_env.forest_layout import QUADRATURE_RESOLUTION
from swarm_env.packing import PACKING_FRACTION, peak_density, spread_floor
from swarm_env.replanning import FIT_TOL, ReplanConfig, replan
from swarm_env.world import SwarmWorld

TRUTH_WEIGHTS = np.array([0.4, 0.6])
TRUTH_MEANS = np.array([[4.0, 6.5], [4.5, 13.0]])
TRUTH_COVARIANCES = np.array([[[0.8, 0.3], [0.3, 1.2]], [[1.1, -0.4], [-0.4, 0.9]]])


def _truth(forest):
    # Clear of trees and walls by more than 3.5 standard deviations: Q = 1 wherever the
    # components have mass, so the maximum-likelihood fit is the Gaussian one.
    return SkewNormalMixture.from_parameters(
        TRUTH_WEIGHTS,
        TRUTH_MEANS,
        TRUTH_COVARIANCES,
        occupancy=forest.occupancy,
        resolution=QUADRATURE_RESOLUTION,
    )


def _replan(X, forest, previous, t=30, seed=0, goal=None, **config):
    return replan(
        X,
        forest.occupancy,
        forest.goal if goal is None else goal,
        previous,
        t,
        np.random.default_rng(seed),
        reference="snmm-di",
        max_speed=1.0,
        dt=0.1,
        sigmas=3.0,
        config=ReplanConfig(**config),
    )


def _assert_within_standard_errors(model, n, z=4.0):
    """Weights, means and covariances within z standard errors of the truth.

    For well-separated Gaussian components the maximum-likelihood estimates are, to first
    order, each component's sample statistics over its n w_k points: se(w_k) =
    sqrt(w_k (1 - w_k) / n), se(μ_k,i) = sqrt(Σ_ii / (n w_k)), se(Σ_ij) = sqrt((Σ_ii Σ_jj +
    Σ_ij^2) / (n w_k)) (the Wishart variance).
    """
    order = np.argsort(model.means_[:, 1])  # components by height, as the truth's
    w, m, C = model.weights_[order], model.means_[order], model.covariances_[order]
    se_w = np.sqrt(TRUTH_WEIGHTS * (1 - TRUTH_WEIGHTS) / n)
    assert (np.abs(w - TRUTH_WEIGHTS) <= z * se_w).all(), (w, se_w)
    for k in range(2):
        S, nk = TRUTH_COVARIANCES[k], n * TRUTH_WEIGHTS[k]
        se_m = np.sqrt(np.diag(S) / nk)
        assert (np.abs(m[k] - TRUTH_MEANS[k]) <= z * se_m).all(), (k, m[k], se_m)
        se_c = np.sqrt((np.outer(np.diag(S), np.diag(S)) + S**2) / nk)
        assert (np.abs(C[k] - S) <= z * se_c).all(), (k, C[k], se_c)


@pytest.fixture(scope="module")
def forest():
    return forest_i()


@pytest.mark.parametrize("warm_start", [True, False])
def test_a_replan_recovers_the_mixture_the_positions_came_from(forest, warm_start):
    X, _ = _truth(forest).sample(3000, random_state=1)
    r = _replan(X, forest, forest.start, max_fit_points=None, warm_start=warm_start)
    assert r.n_fitted == 3000 and r.warm == warm_start
    _assert_within_standard_errors(r.fitted, 3000)
    with pytest.raises(AssertionError):  # the check can fail: the nominal start is refused
        _assert_within_standard_errors(forest.start, 3000)
    # The warm start began elsewhere (the forest's start mixture), so this is the fit's work.
    assert np.abs(forest.start.means_ - TRUTH_MEANS).max() > 0.4


def test_a_subsampled_replan_is_within_the_subsample_s_error(forest):
    X, _ = _truth(forest).sample(6000, random_state=2)
    r = _replan(X, forest, forest.start, max_fit_points=800)
    assert r.n_fitted == 800
    _assert_within_standard_errors(r.fitted, 800)


def test_warm_and_cold_fits_reach_the_same_optimum(forest):
    # Within a tenth of the smallest standard error of a mean (the fit's tolerance, FIT_TOL,
    # stops L-BFGS once an iteration gains far less than the sampling noise); with the
    # planners' own tolerance they agree to 1e-4.
    X, _ = _truth(forest).sample(1000, random_state=3)
    se = math.sqrt(TRUTH_COVARIANCES[:, [0, 1], [0, 1]].min() / (1000 * TRUTH_WEIGHTS.min()))
    for tol, atol in ((FIT_TOL, 0.1 * se), (1e-6, 1e-4)):
        warm = _replan(X, forest, forest.start, warm_start=True, fit_tol=tol).fitted
        cold = _replan(X, forest, forest.start, warm_start=False, fit_tol=tol).fitted
        a, b = np.argsort(warm.means_[:, 1]), np.argsort(cold.means_[:, 1])
        np.testing.assert_allclose(warm.means_[a], cold.means_[b], atol=atol)
        np.testing.assert_allclose(warm.covariances_[a], cold.covariances_[b], atol=atol)


def test_the_plan_starts_at_the_fit_now_and_ends_at_the_goal(forest):
    X, _ = _truth(forest).sample(500, random_state=4)
    r = _replan(X, forest, forest.start, t=40)
    traj = r.trajectory
    np.testing.assert_array_equal(traj.means[0], r.start.means_)
    np.testing.assert_allclose(traj.means[-1], np.repeat(forest.goal.means_, 2, axis=0), atol=1e-12)
    # Re-timed: no component mean moves faster than the agents, the plan's clock from t.
    speed = np.linalg.norm(np.diff(traj.means, axis=0), axis=-1).max() / 0.1
    assert 0.9 < speed <= 1.0 + 1e-9
    assert r.index(40) == 0 and r.index(45) == 5 and r.index(10**6) == traj.n_steps
    assert r.info["replan_step"] == 40 and r.info["replan_fitted"] == 500
    assert r.info["replan_seconds"] == pytest.approx(r.fit_seconds + r.plan_seconds)
    assert r.planned.converged


def test_one_interpolation_step_retimes_like_many(forest):
    # SNMM-DI is a geodesic at constant W2 speed: re-timing its one-step plan gives the
    # densities of re-timing the default many-step plan, up to rounding.
    X, _ = _truth(forest).sample(400, random_state=5)
    start = _replan(X, forest, forest.start).start
    many = plan_displacement_interpolation(start, forest.goal).retime(1.0, 0.1)
    one = plan_displacement_interpolation(start, forest.goal, n_steps=1).retime(1.0, 0.1)
    assert one.means.shape == many.means.shape
    np.testing.assert_allclose(one.means, many.means, atol=1e-9)
    np.testing.assert_allclose(one.covariances, many.covariances, atol=1e-9)


def test_after_the_goal_moves_the_new_plan_ends_at_the_new_goal(forest):
    d = Disturbances(goal_shift=GoalShiftConfig(3.0, 20, 21))
    world = SwarmWorld(forest.trees, forest.bounds, [[2.0, 2.0]])
    d.reset(np.random.default_rng(6), world, forest)
    moved = d.goal_at(20)
    assert np.hypot(*(moved.means_[0] - forest.goal.means_[0])) == pytest.approx(3.0)
    X, _ = _truth(forest).sample(500, random_state=6)
    r = _replan(X, forest, forest.start, t=20, goal=moved)
    np.testing.assert_allclose(
        r.trajectory.means[-1], np.repeat(moved.means_, 2, axis=0), atol=1e-12
    )
    assert r.planned.converged  # its last density is within 1e-6 (relative L2) of the goal's
    before = _replan(X, forest, forest.start, t=19, goal=d.goal_at(19))
    assert np.hypot(*(before.trajectory.means[-1, 0] - r.trajectory.means[-1, 0])) == pytest.approx(
        3.0
    )


def test_replan_config_and_inputs_are_checked(forest):
    assert not ReplanConfig().active and ReplanConfig(every=20).active
    due = [t for t in range(70) if ReplanConfig(every=20).due(t)]
    assert due == [20, 40, 60]
    with pytest.raises(ValueError, match="replan_every"):
        ReplanConfig(every=-1)
    with pytest.raises(ValueError, match="max_fit_points"):
        ReplanConfig(max_fit_points=0)
    with pytest.raises(ValueError, match="replan resolution"):
        ReplanConfig(resolution=0.0)
    with pytest.raises(ValueError, match="needs at least 2 positions; got 1"):
        _replan([[4.0, 7.0]], forest, forest.start)
    with pytest.raises(ValueError, match="positions"):
        _replan([[4.0, math.nan], [4.0, 8.0]], forest, forest.start)


_PROBE = """
import numpy as np
from swarm_env import forest_i
from swarm_env.replanning import ReplanConfig, replan
forest = forest_i()
X, _ = forest.start.sample(1500, random_state=8)
r = replan(X, forest.occupancy, forest.goal, forest.start, 10, np.random.default_rng(8),
           reference="snmm-di", max_speed=1.0, dt=0.1, sigmas=3.0,
           config=ReplanConfig(max_fit_points=600))
print(r.trajectory.means.tobytes().hex()[:4000], r.trajectory.covariances.tobytes().hex()[-4000:])
"""


@pytest.mark.slow
def test_a_replan_is_the_same_in_another_process(forest):
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], capture_output=True, text=True, check=True
    ).stdout.strip()
    X, _ = forest.start.sample(1500, random_state=8)
    r = _replan(X, forest, forest.start, t=10, seed=8, max_fit_points=600)
    here = (
        r.trajectory.means.tobytes().hex()[:4000],
        r.trajectory.covariances.tobytes().hex()[-4000:],
    )
    assert out == " ".join(here)


def test_the_spread_floor_caps_each_component_s_peak_density_widening_it_across_first():
    rng = np.random.default_rng(5)
    K, n = 8, 300
    w = rng.dirichlet(np.ones(K))
    A = rng.normal(size=(K, 2, 2)) * 0.6
    C = A @ np.swapaxes(A, 1, 2) + 0.01 * np.eye(2)
    C[0] = 0.002 * np.array([[1.1, 0.05], [0.05, 1.0]])  # compact and nearly round
    # Peak density from scipy's Gaussian pdf at the mean (an independent computation).
    peak = np.array(
        [w[k] * n * multivariate_normal(np.zeros(2), C[k]).pdf(np.zeros(2)) for k in range(K)]
    )
    np.testing.assert_allclose(peak_density(w, C, n), peak, rtol=1e-12)
    cap = float(np.median(peak))
    floored = spread_floor(w, C, n, cap)
    after = np.array(
        [w[k] * n * multivariate_normal(np.zeros(2), floored[k]).pdf(np.zeros(2)) for k in range(K)]
    )
    assert (after <= cap * (1 + 1e-9)).all()
    over = peak > cap
    assert over.any() and (~over).any()
    np.testing.assert_allclose(after[over], cap, rtol=1e-9)  # no wider than it must be
    np.testing.assert_array_equal(floored[~over], C[~over])  # the others untouched
    for k in np.flatnonzero(over):
        lam, vec = np.linalg.eigh(C[k])
        lam2 = np.linalg.eigh(floored[k])[0]
        # The axes kept: the floored covariance is diagonal in the fit's eigenvectors.
        rotated = vec.T @ floored[k] @ vec
        assert abs(rotated[0, 1]) < 1e-9 * lam2[1]
        # The minor axis grows first; the major one only once the component is round.
        if lam2[0] < lam[1] * (1 - 1e-9):
            np.testing.assert_allclose(lam2[1], lam[1], rtol=1e-9)
        else:
            np.testing.assert_allclose(lam2[0], lam2[1], rtol=1e-9)
    # Both kinds occur in this draw: a thin component widened across, a round one grown.
    kinds = {bool(np.isclose(*np.linalg.eigh(floored[k])[0])) for k in np.flatnonzero(over)}
    assert kinds == {True, False}


@pytest.mark.parametrize("minor", [1e-14, 1e-16, 1e-17, 0.0])
def test_the_spread_floor_of_a_thin_or_singular_component_is_finite_and_at_the_cap(minor):
    c, s = math.cos(math.pi / 6), math.sin(math.pi / 6)
    R = np.array([[c, -s], [s, c]])
    C = (R @ np.diag([4.0, minor]) @ R.T)[None]
    floored = spread_floor(np.array([1.0]), C, 200, cap=10.0)
    assert np.isfinite(floored).all()
    after = 200 * multivariate_normal(np.zeros(2), floored[0]).pdf(np.zeros(2))
    np.testing.assert_allclose(after, 10.0, rtol=1e-9)
    np.testing.assert_allclose(np.linalg.eigvalsh(floored[0])[1], 4.0, rtol=1e-9)  # as long
    for bad in (0.0, -1.0, float("nan"), "10"):
        with pytest.raises(ValueError, match="cap"):
            spread_floor(np.array([1.0]), C, 200, cap=bad)


def test_the_goal_is_moved_to_the_plan_s_grid_once_and_re_plans_are_unchanged(forest):
    from swarm_env import replanning

    X, _ = _truth(forest).sample(600, random_state=3)
    replanning._GOALS.clear()
    first = _replan(X, forest, forest.start, resolution=0.2)
    held = replanning._GOALS[forest.goal][2]
    assert held is not None and held.resolution == 0.2
    again = _replan(X, forest, forest.start, resolution=0.2)
    assert replanning._GOALS[forest.goal][2] is held  # not built again
    np.testing.assert_array_equal(again.trajectory.means, first.trajectory.means)
    np.testing.assert_array_equal(again.trajectory.covariances, first.trajectory.covariances)
    replanning._GOALS.clear()  # and without the cache the same plan
    fresh = _replan(X, forest, forest.start, resolution=0.2)
    np.testing.assert_array_equal(fresh.trajectory.means, first.trajectory.means)


def test_the_spread_floor_widens_a_line_of_agents_across_not_along():
    # 200 agents strung out along x through a gap: 4 m long, 5 cm thick.
    w, C = np.array([1.0]), np.array([[[4.0, 0.0], [0.0, 0.0025]]])
    floored = spread_floor(w, C, 200, cap=10.0)
    np.testing.assert_allclose(floored[0, 0, 0], 4.0, rtol=1e-12)  # as long as it was
    # sqrt(4 * v) = 200 / (2π * 10): the thickness that brings the peak to the cap.
    np.testing.assert_allclose(floored[0, 1, 1], (200 / (2 * math.pi * 10)) ** 2 / 4, rtol=1e-12)
    assert floored[0, 0, 1] == 0.0


def test_a_clump_floored_round_is_exactly_round_and_axis_aligned():
    # a tight, tilted clump: too dense even once the minor axis reaches the major one
    angle = 0.7
    R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    C = (R @ np.diag([0.02, 0.005]) @ R.T)[None]
    floored = spread_floor(np.array([1.0]), C, 300, cap=10.0)
    t = 300 / (2 * math.pi * 10)  # sqrt(det) at the cap, both axes alike
    np.testing.assert_array_equal(floored[0], t * np.eye(2))  # off-diagonal exactly 0
    np.testing.assert_allclose(peak_density(np.array([1.0]), floored, 300), 10.0, rtol=1e-12)


def test_a_replan_plans_from_the_floored_fit_and_warm_starts_from_the_fit(forest):
    X, _ = _truth(forest).sample(3000, random_state=6)
    r = _replan(X, forest, forest.start)
    cap = PACKING_FRACTION / (math.pi * 0.05**2)  # the agents' radius, 5 cm
    raw = peak_density(r.fitted.weights_, r.fitted.covariances_, 3000)
    assert (raw > cap).all()  # 3,000 agents in these two ellipses: denser than the floor
    got = peak_density(r.start.weights_, r.start.covariances_, 3000)
    np.testing.assert_allclose(got, cap, rtol=1e-9)
    np.testing.assert_array_equal(r.start.means_, r.fitted.means_)
    np.testing.assert_array_equal(r.trajectory.covariances[0], r.start.covariances_)
    # The plan in force caps it too: a plan half as dense as the packing floor wins.
    plan_w, plan_C = r.start.weights_, r.start.covariances_ * 2.0
    capped = replan(
        X,
        forest.occupancy,
        forest.goal,
        forest.start,
        30,
        np.random.default_rng(0),
        reference="snmm-di",
        max_speed=1.0,
        dt=0.1,
        sigmas=3.0,
        plan_now=(plan_w, plan_C),
    )
    top = peak_density(plan_w, plan_C, 3000).max()
    np.testing.assert_allclose(
        peak_density(capped.start.weights_, capped.start.covariances_, 3000), top, rtol=1e-9
    )
    # Off, the fit is planned from as it is.
    bare = _replan(X, forest, forest.start, packing_fraction=None)
    np.testing.assert_array_equal(bare.start.covariances_, bare.fitted.covariances_)


def test_a_re_plan_drops_a_component_gone_flat_without_a_warning(forest):
    import warnings

    from swarm_env.learned_start import fit_positions

    # 297 agents in the goal, three scattered into corners: a second component explains them
    # by flattening (the likelihood rises as it widens), wider than the workspace.
    rng = np.random.default_rng(0)
    m = forest.goal.means_[0]
    (x0, y0), (x1, y1) = forest.bounds
    corners = [[x0 + 1, y0 + 1], [x1 - 1, y0 + 1], [x0 + 1, y1 - 1]]
    X = np.vstack([m + 0.5 * rng.normal(size=(297, 2)), corners])
    prev = SkewNormalMixture.from_parameters(
        [0.9, 0.1],
        [m, [(x0 + x1) / 2, (y0 + y1) / 2]],
        [0.25 * np.eye(2), 1600.0 * np.eye(2)],
        occupancy=forest.occupancy,
        resolution=QUADRATURE_RESOLUTION,
    )
    with pytest.warns(Warning, match="wider than the workspace"):
        raw = fit_positions(X, forest.occupancy, 2, 0, prev, window_sigmas=6.0, tol=1e-3)
    assert np.sqrt(np.linalg.eigvalsh(raw.covariances_)[:, -1]).max() > math.hypot(x1 - x0, y1 - y0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = _replan(X, forest, prev)
    assert r.fitted.weights_.tolist() == [1.0]  # the flat one dropped, the goal's kept
    np.testing.assert_allclose(r.fitted.means_[0], X[:297].mean(axis=0), atol=0.1)
