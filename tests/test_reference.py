"""The env's pull field and regions (swarm_env.reference) against scipy on the plan's grid."""

import numpy as np
import pytest
from scipy.spatial.distance import mahalanobis
from scipy.special import logsumexp
from scipy.stats import multivariate_normal
from small_forest import GOAL, START

from planners import plan_displacement_interpolation
from swarm_env.reference import PullField, Regions


@pytest.fixture(scope="module")
def field():
    timed = plan_displacement_interpolation(START, GOAL, n_steps=20).retime(1.0, 0.5)
    return PullField(timed, 3.0)


def _scipy_log_normalizers(trajectory, k):
    """log c_i = log Σ_grid φ_i Q ΔA with φ_i from scipy, on the plan's grid, shape (K,)."""
    quad = trajectory.density_occupancy.quadrature(trajectory.resolution)
    c = [
        np.sum(multivariate_normal(m, C).pdf(quad.points) * quad.free) * quad.cell_area
        for m, C in zip(trajectory.means[k], trajectory.covariances[k], strict=True)
    ]
    return np.log(c)


def test_pull_field_normalisers_match_scipy_on_the_plan_grid(field):
    T = field.n_times
    for k in (0, T // 2, T - 1):
        want = _scipy_log_normalizers(field.trajectory, k)
        np.testing.assert_allclose(field.log_normalizers(k), want, rtol=0, atol=1e-10)


def test_pull_field_responsibilities_match_scipy(field):
    X = np.random.default_rng(0).uniform((0.5, 0.5), (11.5, 7.5), size=(60, 2))
    traj = field.trajectory
    for k in (0, field.n_times // 2):
        log_joint = np.stack(
            [
                np.log(traj.weights[k, i]) + multivariate_normal(m, C).logpdf(X)
                for i, (m, C) in enumerate(zip(traj.means[k], traj.covariances[k], strict=True))
            ],
            axis=1,
        ) - _scipy_log_normalizers(traj, k)
        want = np.exp(log_joint - logsumexp(log_joint, axis=1, keepdims=True))
        np.testing.assert_allclose(field.responsibilities(X, k), want, atol=1e-9)
        np.testing.assert_allclose(field.precisions[k], np.linalg.inv(traj.covariances[k]))


def test_regions_measure_mahalanobis_distances_like_scipy():
    means = np.array([[2.0, 3.0], [6.0, 1.0]])
    covs = np.array([[[1.0, 0.4], [0.4, 0.5]], [[0.3, -0.1], [-0.1, 2.0]]])
    regions = Regions(means, covs, sigmas=1.5)
    X = np.random.default_rng(1).uniform((-1, -3), (9, 6), size=(80, 2))
    want = np.array(
        [[mahalanobis(x, m, np.linalg.inv(C)) for m, C in zip(means, covs, strict=True)] for x in X]
    )
    np.testing.assert_allclose(regions.mahalanobis(X), want, rtol=1e-12)
    np.testing.assert_array_equal(regions.inside(X), (want <= 1.5).any(axis=1))


class _Trajectory:
    """The arrays of a re-timed plan that PullField reads, on a given occupancy map."""

    def __init__(self, means, covariances, occupancy, resolution):
        self.means = np.asarray(means, dtype=float)
        self.covariances = np.asarray(covariances, dtype=float)
        T, K = self.means.shape[:2]
        self.weights = np.full((T, K), 1.0 / K)
        self.density_occupancy = occupancy
        self.resolution = resolution


def _mixed_field():
    """Forest-II's map; at each of 3 times an axis-aligned component, a rotated one, and an
    axis-aligned one sitting on a tree (almost all of its mass blocked)."""
    from swarm_env import forest_ii

    forest = forest_ii()
    tree = forest.trees[0]
    means = [[[4.0, 7.0], [15.0, 10.0], list(tree.center)]] * 3
    covariances = [
        [np.diag([1.0, 1.5]) * s, [[2.0, 0.7], [0.7, 1.0]], np.diag([0.01, 0.01])]
        for s in (0.5, 1.0, 4.0)
    ]
    traj = _Trajectory(means, covariances, forest.occupancy, 0.1)
    return PullField(traj, 3.0), traj


def test_pull_field_normalisers_by_factors_and_directly_match_scipy():
    field, traj = _mixed_field()
    for k in range(3):
        want = _scipy_log_normalizers(traj, k)
        np.testing.assert_allclose(field.log_normalizers(k), want, rtol=0, atol=1e-10)


def test_axis_aligned_components_on_a_forest_are_not_summed_node_by_node(monkeypatch):
    # SNMM-DI between axis-aligned components on a binary map: the factored sum only; the
    # direct sum over the free nodes runs for the rotated and the mostly blocked component.
    from swarm_env import reference

    field, traj = _mixed_field()
    calls = []
    real = reference.numerics.grid_log_normalizers

    def counting(nodes, log_q, cell_area, means, prec_chol, **kw):
        calls.append(means.copy())
        return real(nodes, log_q, cell_area, means, prec_chol, **kw)

    monkeypatch.setattr(reference.numerics, "grid_log_normalizers", counting)
    field.log_normalizers(1)  # times 1 and 2 at once (the times after a missing one)
    assert len(calls) == 1
    np.testing.assert_array_equal(calls[0], traj.means[1:, 1:].reshape(-1, 2))
    field.log_normalizers(2)
    field.log_normalizers(1)
    assert len(calls) == 1  # computed once


def test_normalisers_are_the_same_in_any_order_and_chunk(monkeypatch):
    # The agents' clock asks for the times in order, and each missing time is computed with
    # the missing ones after it; every component's sum is its own, so the numbers do not
    # depend on which times were summed together.
    from swarm_env import reference

    timed = plan_displacement_interpolation(START, GOAL, n_steps=20).retime(1.0, 0.5)
    T = timed.means.shape[0]
    forward = PullField(timed, 3.0)
    ahead = np.array([forward.log_normalizers(k) for k in range(T)])
    monkeypatch.setattr(reference, "MIX_CHUNK_VALUES", 1)  # one time per call
    backward = PullField(timed, 3.0)
    one_by_one = np.array([backward.log_normalizers(k) for k in reversed(range(T))])[::-1]
    np.testing.assert_array_equal(ahead, one_by_one)
    for k in (0, T - 1):
        want = _scipy_log_normalizers(timed, k)
        np.testing.assert_allclose(ahead[k], want, rtol=0, atol=1e-10)


def test_field_at_points_shares_one_pass_and_matches_regions(field):
    # FieldAt forms the squared Mahalanobis distances once for the pull and the regions;
    # its values are those of the field's methods and of Regions built from scratch.
    X = np.random.default_rng(3).uniform((0.5, 0.5), (11.5, 7.5), size=(50, 2))
    traj = field.trajectory
    for k in (0, field.n_times // 2, field.n_times - 1):
        here = field.at(X, k)
        regions = Regions(traj.means[k], traj.covariances[k], field.sigmas)
        np.testing.assert_array_equal(here.outside_distance(), regions.outside_distance(X))
        np.testing.assert_array_equal(here.pull(), field.pull(X, k))
        d = X[:, None, :] - traj.means[k][None]
        sq = np.einsum("nki,kij,nkj->nk", d, np.linalg.inv(traj.covariances[k]), d)
        np.testing.assert_allclose(here.squared_mahalanobis(), sq, rtol=1e-12)


def test_the_plan_cache_tells_a_windowed_pull_field_apart():
    from swarm_env import forest_i
    from swarm_env.reference import plan_between

    forest = forest_i()
    args = dict(max_speed=1.0, dt=0.1, planner_kwargs={}, sigmas=2.0)
    whole = plan_between(forest.start, forest.goal, "snmm-di", **args)
    windowed = plan_between(forest.start, forest.goal, "snmm-di", **args, window=6.0)
    assert windowed[2] is not whole[2]
    assert windowed[2]._window == 6.0 and whole[2]._window is None
    assert plan_between(forest.start, forest.goal, "snmm-di", **args, window=6.0)[2] is windowed[2]
