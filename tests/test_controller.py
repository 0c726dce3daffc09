"""PotentialFieldController (agents.controller): the U_MC gradient and the feed-forward."""

import numpy as np
import pytest
from field_checks import (
    BOUNDS,
    H,
    direct_u_att,
    finite_differences,
    one_tree_grid,
    planned_gaussian,
)

from agents.attraction import attraction_gradient
from agents.avoidance import avoidance_gradient, avoidance_potential
from agents.config import PotentialFieldConfig
from planners import Circle, OccupancyMap


@pytest.fixture(scope="module")
def grid():
    return one_tree_grid()


def test_u_mc_gradient_matches_finite_differences(grid):
    """∂U_MC/∂x_n = g_Att ∂U_Att/∂x_n + g_CA ∂U_CA/∂x_n against FD of a direct U_MC."""
    g_att, g_ca = 3.0, 2e-7  # both terms of comparable size here
    rng = np.random.default_rng(14)
    X = rng.normal([4.0, 4.0], [0.3, 0.3], size=(15, 2))  # packed: repulsion is active
    planned = planned_gaussian(grid)
    args = ([Circle((5.0, 5.0), 1.0)], BOUNDS, 0.05, 0.3, 0.02)

    def u_mc(Y):
        return g_att * direct_u_att(grid, Y, planned, H) + g_ca * avoidance_potential(Y, *args)

    grad = g_att * attraction_gradient(X, planned, grid, H)[0] + g_ca * avoidance_gradient(X, *args)
    fd = finite_differences(u_mc, X, 1e-5)
    assert np.linalg.norm(grad - fd) < 0.02 * np.linalg.norm(fd)


def test_feedforward_follows_the_plans_mean_velocity():
    from agents import PotentialFieldController
    from planners import DensityTrajectory, PlannedMixture

    occ = OccupancyMap((), BOUNDS)
    means = np.array([[[2.0, 4.0]], [[2.3, 4.4]], [[2.6, 4.8]]])  # 0.5 m per 0.5 s: 1 m/s
    covs = np.tile(np.eye(2), (3, 1, 1, 1))
    traj = DensityTrajectory(
        planner="snmm-di",
        weights=np.ones((3, 1)),
        means=means,
        covariances=covs,
        occupancy=occ,
        resolution=0.1,
        goal_weights=np.ones(1),
        goal_means=means[-1],
        goal_covariances=covs[-1],
        times=np.array([0.0, 0.5, 1.0]),
    )
    planned = PlannedMixture.from_trajectory(traj, 1)
    np.testing.assert_allclose(planned.mean_velocities, [[0.6, 0.8]])
    assert np.all(PlannedMixture.from_trajectory(traj, 5).mean_velocities == 0)  # plan over
    cfg = PotentialFieldConfig(attraction_gain=0, avoidance_gain=0, flow_gain=0)
    controller = PotentialFieldController([], BOUNDS, 0.05, 2.0, 0.1, cfg)
    X = np.array([[2.5, 4.5], [3.0, 3.0]])
    np.testing.assert_allclose(controller.velocities(X, planned), [[0.6, 0.8], [0.6, 0.8]])
    np.testing.assert_allclose(controller.commands(X, planned), [[0.3, 0.4], [0.3, 0.4]], atol=1e-6)


@pytest.mark.parametrize(
    ("field", "value"),
    [("agent_radius", True), ("agent_radius", -0.1), ("max_speed", 0.0), ("control_period", "0.1")],
)
def test_controller_refuses_a_bad_physical_parameter(field, value):
    from agents import PotentialFieldController

    kwargs = {"agent_radius": 0.05, "max_speed": 2.0, "control_period": 0.1} | {field: value}
    with pytest.raises(ValueError, match=f"{field} must be a finite number"):
        PotentialFieldController([], BOUNDS, **kwargs)
