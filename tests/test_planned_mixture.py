"""PlannedMixture (planners.planned_mixture) against scipy and score_samples."""

import numpy as np
import pytest
from field_checks import BOUNDS, one_tree_grid

from planners import Circle, OccupancyMap


@pytest.fixture(scope="module")
def grid():
    return one_tree_grid()


@pytest.mark.parametrize("skewed", [True, False])
def test_planned_mixture_density_on_grid_matches_scipy(grid, skewed):
    """p = Q Σ_i w_i φ_i / c_i on the grid, with φ_i from scipy and c_i = Σ φ_i Q ΔA."""
    from scipy.stats import multivariate_normal

    from planners import PlannedMixture

    w = np.array([0.3, 0.7])
    mu = np.array([[4.0, 5.0], [6.5, 3.0]])
    cov = np.array([[[1.0, 0.3], [0.3, 0.7]], [[0.8, -0.2], [-0.2, 1.5]]])
    q = grid.free if skewed else np.ones(grid.points.shape[0])
    phi = np.stack([multivariate_normal(mu[i], cov[i]).pdf(grid.points) * q for i in (0, 1)], 1)
    expected = (phi / (phi.sum(axis=0) * grid.cell_area)) @ w
    got = PlannedMixture(w, mu, cov, skewed=skewed).density_on_grid(grid)
    np.testing.assert_allclose(got.ravel(), expected, rtol=1e-10, atol=1e-14)
    with pytest.raises(ValueError, match="no free mass"):
        PlannedMixture([1.0], [[500.0, 500.0]], [np.eye(2)]).density_on_grid(grid)


def test_planned_mixture_from_a_gmm_apf_mixture_is_not_skewed(grid):
    """GMM-APF's densities live on the obstacle-free map: from_mixture must not put Q on them."""
    from planners import DensityTrajectory, PlannedMixture

    occ = OccupancyMap([Circle((5.0, 5.0), 1.0)], bounds=BOUNDS)
    means, covs = np.array([[[5.0, 4.5]]]), np.array([[[[1.0, 0.2], [0.2, 1.2]]]])
    kwargs = {"weights": np.ones((1, 1)), "means": means, "covariances": covs, "occupancy": occ}
    kwargs |= {"resolution": 0.1, "goal_weights": np.ones(1), "goal_means": means[0]}
    gmm = DensityTrajectory(planner="gmm-apf", skewed=False, goal_covariances=covs[0], **kwargs)
    snmm = DensityTrajectory(planner="snmm-apf", skewed=True, goal_covariances=covs[0], **kwargs)
    for traj in (gmm, snmm):
        expected = np.exp(traj.at(0).score_samples(grid.points)).reshape(grid.shape)
        got = PlannedMixture.from_mixture(traj.at(0)).density_on_grid(grid)
        np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-12)


def test_planned_mixture_rejects_a_covariance_that_is_not_positive_definite():
    from planners import PlannedMixture

    with pytest.raises(ValueError, match=r"covariances\[1\] is not positive definite"):
        PlannedMixture([0.5, 0.5], [[1.0, 1.0], [2.0, 2.0]], [np.eye(2), [[1.0, 2.0], [2.0, 1.0]]])


def test_from_trajectory_skips_no_check_it_would_pass_and_gives_the_same_bits():
    """from_trajectory of a DensityTrajectory (checked when built) is the checked instance."""
    from planners import PlannedMixture
    from swarm_env import forest_v0

    env = forest_v0.parallel_env(n_agents=5, reference="snmm-di")
    env.reset(seed=0)
    trajectory = env.trajectory
    T = trajectory.means.shape[0]
    for t in (0, 1, T // 2, T - 2, T - 1, T + 5):
        fast = PlannedMixture.from_trajectory(trajectory, t)
        k = min(t, T - 1)
        checked = PlannedMixture(
            trajectory.weights[k],
            trajectory.means[k],
            trajectory.covariances[k],
            skewed=trajectory.skewed,
            mean_velocities=fast.mean_velocities,
        )
        for name in ("weights", "means", "covariances", "mean_velocities"):
            a, b = getattr(fast, name), getattr(checked, name)
            assert a.dtype == b.dtype and a.shape == b.shape
            assert a.tobytes() == b.tobytes(), name
            assert a.flags.writeable and not np.shares_memory(a, trajectory.means)
        assert fast.skewed is checked.skewed
