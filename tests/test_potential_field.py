import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.potential_field import (
    PotentialFieldConfig,
    attraction_gradient,
    avoidance_gradient,
    avoidance_potential,
    kde_on_grid,
    mean_flow,
    nearest_surface,
    saturate,
)
from planners import Circle, OccupancyMap, Rectangle

BOUNDS = ((0.0, 0.0), (10.0, 8.0))
H = 0.5


@pytest.fixture(scope="module")
def grid():
    return OccupancyMap([Circle((5.0, 5.0), 1.0)], bounds=BOUNDS).quadrature(0.1)


def _planned(grid):
    P = grid.points
    p = np.exp(-0.5 * np.sum((P - [6.0, 4.0]) ** 2, axis=1)) / (2 * np.pi) * grid.free
    return p.reshape(grid.shape)


def _direct_kde(grid, X, h):
    """Independent: exact Gaussian kernels summed at every grid point."""
    d2 = np.sum((grid.points[:, None, :] - X[None, :, :]) ** 2, axis=-1)
    return np.exp(-0.5 * d2 / h**2).sum(axis=1) / (2 * np.pi * h * h * X.shape[0])


def _finite_differences(u, X, eps):
    """Central differences of the scalar u(X) in every coordinate of X, shape X.shape."""
    fd = np.zeros_like(X)
    for n in range(X.shape[0]):
        for k in range(2):
            Xp, Xm = X.copy(), X.copy()
            Xp[n, k] += eps
            Xm[n, k] -= eps
            fd[n, k] = (u(Xp) - u(Xm)) / (2 * eps)
    return fd


def _direct_u_att(grid, X, planned, h):
    """U_Att = ∫ (p̂ - p)^2 as a plain grid sum of exact kernels (no binning, no filters)."""
    return np.sum((_direct_kde(grid, X, h) - planned.ravel()) ** 2) * grid.cell_area


def test_kde_matches_exact_kernels_and_integrates_to_one(grid):
    X = np.random.default_rng(10).normal([4.0, 4.0], [0.8, 0.6], size=(50, 2))
    fast = kde_on_grid(X, grid, H).ravel()
    exact = _direct_kde(grid, X, H)
    assert np.sum(fast) * grid.cell_area == pytest.approx(1.0, abs=1e-3)
    assert np.max(np.abs(fast - exact)) < 0.02 * exact.max()


def test_attraction_gradient_matches_finite_differences(grid):
    rng = np.random.default_rng(11)
    X = rng.normal([4.0, 4.0], [0.8, 0.6], size=(20, 2))
    planned = _planned(grid)
    grad, potential = attraction_gradient(X, planned, grid, H)
    assert potential == pytest.approx(_direct_u_att(grid, X, planned, H), rel=0.01)
    fd = _finite_differences(lambda Y: _direct_u_att(grid, Y, planned, H), X, 1e-4)
    assert np.linalg.norm(grad - fd) < 0.02 * np.linalg.norm(fd)
    # and the descent direction agrees agent by agent
    cos = np.sum(grad * fd, axis=1) / (np.linalg.norm(grad, axis=1) * np.linalg.norm(fd, axis=1))
    assert cos.min() > 0.99


def test_kde_and_attraction_at_the_walls(grid):
    """Agents within half a cell of a wall (beyond the outermost cell centres) count fully."""
    rng = np.random.default_rng(3)
    near = np.clip(rng.normal([0.6, 4.0], [0.3, 0.5], size=(8, 2)), 0.01, None)  # inside W
    at_walls = np.array([[0.02, 4.0], [0.03, 0.03], [5.0, 7.97], [9.98, 2.0]])
    for x in at_walls:
        fast = kde_on_grid(x[None], grid, H).ravel()
        exact = _direct_kde(grid, x[None], H)
        assert np.max(np.abs(fast - exact)) < 0.02 * exact.max()
    X = np.vstack([near, at_walls])
    planned = _planned(grid)
    grad, potential = attraction_gradient(X, planned, grid, H)
    assert potential == pytest.approx(_direct_u_att(grid, X, planned, H), rel=0.01)
    fd = _finite_differences(lambda Y: _direct_u_att(grid, Y, planned, H), X, 1e-4)
    assert np.linalg.norm(grad - fd) < 0.05 * np.linalg.norm(fd)
    cos = np.sum(grad * fd, axis=1) / (np.linalg.norm(grad, axis=1) * np.linalg.norm(fd, axis=1))
    assert cos.min() > 0.99
    # outside the workspace an agent adds nothing
    assert np.all(kde_on_grid(np.array([[-1.0, 4.0], [5.0, 9.0]]), grid, H) == 0)


def test_attraction_pulls_a_lone_agent_toward_the_planned_mass(grid):
    planned = _planned(grid)  # mass around (6, 4)
    grad, _ = attraction_gradient(np.array([[5.0, 4.0]]), planned, grid, H)
    assert -grad[0, 0] > 0  # descent moves it in +x


OBSTACLES = [Circle((5.0, 5.0), 1.0), Circle((2.0, 2.0), 0.5), Rectangle((7.0, 1.0), (8.0, 2.0))]


def _crowd(seed, n=300):
    return np.random.default_rng(seed).uniform([0.3, 0.3], [9.7, 7.7], size=(n, 2))


def test_nearest_surface_matches_brute_force():
    X = _crowd(12)
    r = 0.05
    rho, grad, _ = nearest_surface(X, OBSTACLES, BOUNDS, r)
    trees = np.min([ob.signed_distance(X) for ob in OBSTACLES], axis=0) - r
    pair = np.linalg.norm(X[:, None] - X[None], axis=-1) + np.diag(np.full(len(X), np.inf))
    walls = np.min([X[:, 0], 10 - X[:, 0], X[:, 1], 8 - X[:, 1]], axis=0) - r
    expected = np.minimum(np.minimum(trees, pair.min(axis=1) - 2 * r), walls)
    np.testing.assert_allclose(rho, expected, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(grad, axis=1), 1.0, atol=1e-6)
    # in two passes (trees and walls, then the agents added), as the controller does
    fixed = nearest_surface(X, OBSTACLES, BOUNDS, r, agents=False)
    np.testing.assert_allclose(fixed[0], np.minimum(trees, walls), atol=1e-9)
    two = nearest_surface(X, OBSTACLES, BOUNDS, r, start=fixed)
    for a, b in zip(two, nearest_surface(X, OBSTACLES, BOUNDS, r), strict=True):
        np.testing.assert_array_equal(a, b)


def test_avoidance_gradient_matches_finite_differences():
    X = _crowd(13)
    args = (OBSTACLES, BOUNDS, 0.05, 0.3, 0.02)
    grad = avoidance_gradient(X, *args)
    fd = _finite_differences(lambda Y: avoidance_potential(Y, *args), X, 1e-6)
    assert np.count_nonzero(fd) > 100  # many agents are within rho_0 of something
    np.testing.assert_allclose(grad, fd, rtol=1e-4, atol=1e-3)


def test_avoidance_is_finite_and_pushes_apart_when_discs_overlap():
    X = np.array([[5.0, 2.0], [5.05, 2.0]])  # 0.05 apart, radius 0.05: overlapping
    grad = avoidance_gradient(X, [], None, 0.05, 0.3, 0.02)
    assert np.isfinite(grad).all()
    assert -grad[0, 0] < 0 < -grad[1, 0]


def test_responsibilities_against_scipy_and_bad_covariances():
    from scipy.stats import multivariate_normal

    from agents.potential_field import responsibilities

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


@settings(max_examples=25, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=1, max_size=20),
    st.floats(0.1, 5.0),
)
def test_saturate_keeps_direction_and_bounds_norm(vs, speed):
    v = np.array(vs, dtype=np.float64)
    a = saturate(v, speed).astype(np.float64)
    assert np.all(np.linalg.norm(a, axis=1) <= 1.0 + 1e-6)
    scaled = v / speed
    small = np.linalg.norm(scaled, axis=1) <= 1.0
    np.testing.assert_allclose(a[small], scaled[small], atol=1e-6)
    big = ~small
    cross = a[big, 0] * scaled[big, 1] - a[big, 1] * scaled[big, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-4 * (1 + np.abs(scaled[big]).max(initial=0)))


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="bandwidth"):
        PotentialFieldConfig(bandwidth=0.0)
    with pytest.raises(ValueError, match="attraction_gain"):
        PotentialFieldConfig(attraction_gain=-1.0)
    with pytest.raises(ValueError, match="rho_min"):
        PotentialFieldConfig(rho_0=0.1, rho_min=0.2)
    with pytest.raises(ValueError, match="flow_gain"):
        PotentialFieldConfig(flow_gain="fast")
    with pytest.raises(ValueError, match="feedforward_gain must be a number; got True"):
        PotentialFieldConfig(feedforward_gain=True)
    with pytest.raises(ValueError, match="gain_att"):
        PotentialFieldConfig.from_dict({"gain_att": 1.0})
    assert PotentialFieldConfig.from_dict({"rho_0": 0.5}).rho_0 == 0.5


def test_bad_positions_and_planned(grid):
    with pytest.raises(ValueError, match="positions"):
        attraction_gradient(np.array([[np.nan, 1.0]]), _planned(grid), grid, H)
    with pytest.raises(ValueError, match="shape"):
        attraction_gradient(np.zeros((3, 2)) + 4, np.zeros((5, 5)), grid, H)
    with pytest.raises(ValueError, match="agent_radius"):
        nearest_surface(np.zeros((3, 2)), [], None, -1.0)


def test_planned_density_on_grid_matches_score_samples():
    from agents.potential_field import planned_density_on_grid
    from swarm_env.forests import forest_i

    forest = forest_i()
    grid = forest.occupancy.quadrature(0.2)
    fast = planned_density_on_grid(forest.start, grid)
    exact = np.exp(forest.start.score_samples(grid.points)).reshape(grid.shape)
    np.testing.assert_allclose(fast, exact, rtol=1e-10, atol=1e-300)
    assert np.all(fast[~forest.occupancy.is_free(grid.points).reshape(grid.shape)] == 0)


@pytest.mark.parametrize("skewed", [True, False])
def test_planned_mixture_density_on_grid_matches_scipy(grid, skewed):
    """p = Q Σ_i w_i φ_i / c_i on the grid, with φ_i from scipy and c_i = Σ φ_i Q ΔA."""
    from scipy.stats import multivariate_normal

    from agents.potential_field import PlannedMixture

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
    from agents.potential_field import PlannedMixture
    from planners import DensityTrajectory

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
    from agents.potential_field import PlannedMixture

    with pytest.raises(ValueError, match=r"covariances\[1\] is not positive definite"):
        PlannedMixture([0.5, 0.5], [[1.0, 1.0], [2.0, 2.0]], [np.eye(2), [[1.0, 2.0], [2.0, 1.0]]])


def test_safety_filter_cuts_only_the_inward_speed():
    from agents.potential_field import safety_filter

    tree = [Circle((5.0, 5.0), 1.0)]
    X = np.array([[3.9, 5.0], [3.9, 5.0], [2.0, 2.0]])  # clearance 0.05 to the tree
    v = np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 0.0]])
    out = safety_filter(v, X, tree, None, 0.05, 0.1, 0.02)
    # inward speed limited to (0.05 - 0.02) / 0.1 = 0.3 m/s, tangential part kept
    np.testing.assert_allclose(out[0], [0.3, 0.0], atol=1e-12)
    np.testing.assert_allclose(out[1], [0.3, 1.0], atol=1e-12)
    np.testing.assert_allclose(out[2], v[2])  # far away: unchanged
    assert np.all(np.linalg.norm(out, axis=1) <= np.linalg.norm(v, axis=1) + 1e-12)


# -- the controller in the environment -------------------------------------------------------


def _run(env, seed=0):
    """Run the baseline to the end; return (terminated, deepest tree penetration in m)."""
    from agents import PotentialFieldPolicy
    from swarm_env.world import tree_gaps

    obs, _ = env.reset(seed=seed)
    policy = PotentialFieldPolicy(env)
    forest = env.forest
    deepest, terminated = 0.0, False
    while env.agents:
        obs, _, term, _, _ = env.step(policy(obs))
        terminated = terminated or any(term.values())
        if len(forest.trees):
            gap = tree_gaps(env.positions, forest.tree_centers, forest.tree_radii).min()
            deepest = max(deepest, env.config.agent_radius - float(gap))
    return terminated, deepest


def _env(**kwargs):
    from swarm_env import forest_v0

    return forest_v0.parallel_env(**kwargs)


def test_policy_answers_the_live_agents_in_the_action_box():
    from agents import PotentialFieldPolicy

    env = _env(n_agents=20, forest="forest-i", max_steps=5)
    obs, _ = env.reset(seed=0)
    policy = PotentialFieldPolicy(env)
    actions = policy(obs)
    assert list(actions) == env.agents
    space = env.action_space(env.agents[0])
    assert all(space.contains(a) for a in actions.values())
    assert all(np.linalg.norm(a) <= 1 + 1e-6 for a in actions.values())
    with pytest.raises(ValueError, match="unknown agents"):
        policy({"agent_999": obs["agent_0"]})
    with pytest.raises(ValueError, match="dict"):
        policy([obs["agent_0"]])


def test_no_tree_world_reaches_the_goal():
    from swarm_env.forests import Forest

    env = _env(n_agents=100, forest=Forest.from_parameters(trees=[], name="empty"), max_steps=500)
    terminated, _ = _run(env)
    assert terminated  # the env's success test: 95% within 3 sigma of the goal


def test_forest_i_snmm_di_small_swarm_succeeds_without_entering_trees():
    env = _env(n_agents=60, forest="forest-i", reference="snmm-di", max_steps=600)
    terminated, deepest = _run(env)
    assert terminated
    assert deepest < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("forest", ["forest-i", "forest-ii"])
def test_table_i_swarm_of_300_with_snmm_di(forest):
    env = _env(n_agents=300, forest=forest, reference="snmm-di")
    terminated, deepest = _run(env)
    assert terminated
    assert deepest < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("seed", [7301, 7302, 7303])
def test_random_forests_with_snmm_di(seed):
    from swarm_env.forests import random_forest

    env = _env(n_agents=300, forest=random_forest(40, 0.5, seed), reference="snmm-di")
    terminated, deepest = _run(env)
    assert terminated
    assert deepest < 0.01


def test_u_mc_gradient_matches_finite_differences(grid):
    """∂U_MC/∂x_n = g_Att ∂U_Att/∂x_n + g_CA ∂U_CA/∂x_n against FD of a direct U_MC."""
    g_att, g_ca = 3.0, 2e-7  # both terms of comparable size here
    rng = np.random.default_rng(14)
    X = rng.normal([4.0, 4.0], [0.3, 0.3], size=(15, 2))  # packed: repulsion is active
    planned = _planned(grid)
    args = ([Circle((5.0, 5.0), 1.0)], BOUNDS, 0.05, 0.3, 0.02)

    def u_mc(Y):
        return g_att * _direct_u_att(grid, Y, planned, H) + g_ca * avoidance_potential(Y, *args)

    grad = g_att * attraction_gradient(X, planned, grid, H)[0] + g_ca * avoidance_gradient(X, *args)
    fd = _finite_differences(u_mc, X, 1e-5)
    assert np.linalg.norm(grad - fd) < 0.02 * np.linalg.norm(fd)


def test_feedforward_follows_the_plans_mean_velocity():
    from agents.potential_field import PlannedMixture, PotentialFieldController
    from planners import DensityTrajectory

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
