"""DensityTrajectory: re-timing bounds the speed, densities, obstacle mass, JSON round trip."""

import json

import numpy as np
import pytest
from ot.gaussian import bures_wasserstein_distance
from scipy.stats import multivariate_normal

from planners import (
    Circle,
    DensityTrajectory,
    OccupancyMap,
    SkewNormalMixture,
    plan_displacement_interpolation,
)

OCC = OccupancyMap([Circle((6.0, 4.0), 0.8)], bounds=((0.0, 0.0), (12.0, 8.0)))
START = SkewNormalMixture.from_parameters(
    [0.4, 0.6],
    [[2.0, 2.5], [2.0, 5.5]],
    [[[0.3, 0.05], [0.05, 0.4]], [[0.4, 0.0], [0.0, 0.3]]],
    occupancy=OCC,
    resolution=0.2,
)
GOAL = SkewNormalMixture.from_parameters(
    [1.0], [[10.0, 4.0]], [[[0.6, 0.0], [0.0, 1.0]]], occupancy=OCC, resolution=0.2
)


@pytest.fixture(scope="module")
def plan():
    return plan_displacement_interpolation(START, GOAL, n_steps=25)


def _like(plan, **changes):
    """A DensityTrajectory with ``plan``'s arrays on the test map, some fields changed."""
    fields = {
        "planner": "snmm-di",
        "weights": plan.weights,
        "means": plan.means,
        "covariances": plan.covariances,
        "occupancy": OCC,
        "resolution": 0.2,
        "goal_weights": plan.goal_weights,
        "goal_means": plan.goal_means,
        "goal_covariances": plan.goal_covariances,
    }
    return DensityTrajectory(**{**fields, **changes})


@pytest.mark.parametrize(("max_speed", "dt"), [(1.0, 0.1), (0.3, 0.25), (5.0, 1.0)])
def test_retime_bounds_the_speed_and_keeps_the_path(plan, max_speed, dt):
    timed = plan.retime(max_speed, dt)
    assert timed.dt == pytest.approx(dt)
    np.testing.assert_allclose(np.diff(timed.times), dt)
    steps = np.linalg.norm(np.diff(timed.means, axis=0), axis=2)
    assert steps.max() <= max_speed * dt * (1 + 1e-9)
    # W2 (means and covariances together) per component per sample is bounded as well.
    for t in range(0, timed.n_steps, max(1, timed.n_steps // 20)):
        for k in range(2):
            w2 = float(
                bures_wasserstein_distance(
                    timed.means[t, k],
                    timed.means[t + 1, k],
                    timed.covariances[t, k],
                    timed.covariances[t + 1, k],
                )
            )
            assert w2 <= max_speed * dt * (1 + 1e-6) + 1e-9
    np.testing.assert_array_equal(timed.means[0], plan.means[0])
    np.testing.assert_allclose(timed.means[-1], plan.means[-1], atol=1e-12)
    np.testing.assert_allclose(timed.covariances[-1], plan.covariances[-1], atol=1e-12)
    # The fastest component needs W2 / max_speed seconds: the duration is tight.
    w2_total = max(
        float(
            bures_wasserstein_distance(
                START.means_[k], GOAL.means_[0], START.covariances_[k], GOAL.covariances_[0]
            )
        )
        for k in range(2)
    )
    assert w2_total / max_speed <= timed.duration < w2_total / max_speed + dt + 1e-9


def test_retime_bad_arguments(plan):
    with pytest.raises(ValueError, match="max_speed"):
        plan.retime(0.0, 0.1)
    with pytest.raises(ValueError, match="dt"):
        plan.retime(1.0, float("nan"))


def test_density_grid_integrates_to_one_and_matches_scipy(plan):
    k = 12
    grid = plan.density_grid(k)
    quad = OCC.quadrature(plan.resolution)
    assert grid.sum() * quad.cell_area == pytest.approx(1.0, rel=1e-12)
    assert (grid.ravel()[quad.free == 0] == 0).all()
    # Independent: scipy Gaussians times Q, normalised on the same grid.
    dens = np.zeros(quad.points.shape[0])
    for w, m, C in zip(plan.weights[k], plan.means[k], plan.covariances[k], strict=True):
        g = multivariate_normal(m, C).pdf(quad.points) * quad.free
        dens += w * g / (g.sum() * quad.cell_area)
    np.testing.assert_allclose(grid.ravel(), dens, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(
        np.exp(plan.at(k).score_samples(quad.points[quad.free > 0])),
        dens[quad.free > 0],
        rtol=1e-6,
    )


def test_gmm_obstacle_mass_matches_brute_force(plan):
    gmm = _like(plan, planner="gmm-apf", skewed=False)
    mass = gmm.obstacle_mass()
    quad = OCC.quadrature(0.2)
    k = 12
    p = sum(
        w
        * multivariate_normal(m, C).pdf(quad.points)
        / (multivariate_normal(m, C).pdf(quad.points).sum() * quad.cell_area)
        for w, m, C in zip(plan.weights[k], plan.means[k], plan.covariances[k], strict=True)
    )
    assert mass[k] == pytest.approx(np.sum(p * (1 - quad.free)) * quad.cell_area, rel=1e-10)
    assert mass[k] > 0.05  # the Gaussians cross the tree at mid-way
    assert plan.obstacle_mass().max() == 0.0  # the BRF-SNMM puts none there
    assert gmm.at(k).occupancy.obstacles == ()


def test_json_round_trip(plan, tmp_path):
    timed = plan.retime(1.0, 0.5)
    path = tmp_path / "plan.json"
    timed.save(path)
    back = DensityTrajectory.load(path)
    for name in ("weights", "means", "covariances", "times", "goal_means"):
        np.testing.assert_array_equal(getattr(back, name), getattr(timed, name))
    assert back.distances is None and back.termination == "interpolated"
    assert back.planner == "snmm-di" and back.converged == timed.converged
    assert back.occupancy.to_dict() == OCC.to_dict()
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        DensityTrajectory.load(path)
    path.write_text('{"format": "something else"}')
    with pytest.raises(ValueError, match="not a density trajectory"):
        DensityTrajectory.load(path)
    data = timed.to_dict()
    data["extra"] = 1
    with pytest.raises(ValueError, match="unknown \\['extra'\\]"):
        DensityTrajectory.from_dict(data)


def test_at_checks_its_index_and_fields_are_read_only(plan):
    assert plan.at(-1).means_.shape == (2, 2)
    with pytest.raises(ValueError, match="k must be an integer"):
        plan.at(plan.n_steps + 1)
    with pytest.raises(ValueError):
        plan.means[0, 0, 0] = 1.0
    assert _like(plan, planner="rrt").planner == "rrt"  # a planner of one's own
    for bad in ("", 3, True, None):
        with pytest.raises(ValueError, match="planner must be a non-empty string"):
            _like(plan, planner=bad)


def test_construction_copies_the_callers_arrays(plan):
    means = np.array(plan.means)
    traj = _like(
        plan, weights=np.array(plan.weights), means=means, covariances=np.array(plan.covariances)
    )
    assert means.flags.writeable and not traj.means.flags.writeable
    means[0, 0, 0] = -1.0
    assert traj.means[0, 0, 0] == plan.means[0, 0, 0]


def _set(path, value):
    """A mutation of a trajectory's dictionary: ``data[path[0]][path[1]]... = value``."""

    def mutate(data):
        target = data
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value

    return mutate


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (_set(("weights", 0, 0), -0.4), r"weights\[0\] must be positive and sum to 1"),
        (_set(("weights", 3, 0), 3.0), r"weights\[3\] must be positive and sum to 1"),
        (
            _set(("covariances", 2, 1, 0), [-1.0, 0.0]),
            r"covariances\[2, 1\] is not symmetric positive definite",
        ),
        (
            _set(("goal_covariances",), [[[1.0, 2.0], [2.0, 1.0]]]),
            r"goal_covariances\[0\] is not symmetric positive definite",
        ),
        (_set(("goal_weights",), [0.5]), "goal_weights must be positive and sum to 1"),
        (_set(("goal_means",), [[1.0, 2.0, 3.0]]), "goal_means \\(J, 2\\)"),
        (
            _set(("goal_means", 0, 0), float("nan")),
            r"goal_means holds a non-finite value at index \(0, 0\)",
        ),
        (_set(("goal_weights",), "abc"), "goal_weights must hold real numbers; element 0 is a str"),
        (_set(("resolution",), -1.0), "resolution must be a finite number > 0; got -1.0"),
        (_set(("resolution",), None), "resolution must be a finite number > 0; got None"),
        (_set(("tolerance",), float("nan")), "tolerance must be a finite number >= 0; got nan"),
        # Strict types: JSON true/false only, no coercion of strings, numbers or nulls.
        (_set(("skewed",), "false"), "skewed must be True or False; got 'false'"),
        (_set(("converged",), "no"), "converged must be True or False; got 'no'"),
        (_set(("converged",), 1), "converged must be True or False; got 1"),
        (_set(("planning_seconds",), -1.0), "planning_seconds must be a finite number >= 0"),
        (_set(("planning_seconds",), float("nan")), "planning_seconds .* got nan"),
        (_set(("planning_seconds",), "3"), "planning_seconds .* got '3'"),
        (_set(("planning_seconds",), True), "planning_seconds .* got True"),
        (_set(("termination",), 5), "termination must be a string; got 5"),
        (_set(("diagnostics",), [1, 2]), "'diagnostics' must be an object"),
        (_set(("diagnostics",), {"s": ["a"]}), r"diagnostics\['s'\] must hold real numbers"),
        (_set(("diagnostics",), {"s": [True]}), r"diagnostics\['s'\] must hold real numbers"),
        (_set(("goal_means", 0), [None, 1.0]), "goal_means must hold real numbers"),
        (_set(("occupancy", "obstacles", 0, "radius"), "0.8"), "Circle.radius .* got '0.8'"),
        (_set(("occupancy", "bounds", 1, 0), True), "OccupancyMap.bounds .* bool"),
    ],
)
def test_bad_trajectory_parameters_are_rejected_on_load(plan, mutate, message):
    data = plan.to_dict()
    mutate(data)
    with pytest.raises(ValueError, match=message):
        DensityTrajectory.from_dict(data)


def test_loading_a_bad_trajectory_file_names_the_file_and_the_field(plan, tmp_path):
    data = plan.to_dict()
    data["converged"] = "no"
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"trajectory file '.*plan\.json': converged must be"):
        DensityTrajectory.load(path)


def test_non_finite_and_integer_diagnostics_round_trip_exactly(plan, tmp_path):
    # Strict JSON has no NaN or Infinity: they are written as strings and read back.
    U = np.array([1.5, -np.inf, np.nan, np.inf] + [0.0] * (plan.n_steps - 3))
    seg = np.arange(plan.n_steps + 1, dtype=np.int64)
    traj = _like(plan, diagnostics={"U": U, "planner_segment": seg})
    path = tmp_path / "plan.json"
    traj.save(path)
    assert "NaN" not in path.read_text().replace('"NaN"', "")  # only as a string
    json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"bare {c}"))
    back = DensityTrajectory.load(path)
    np.testing.assert_array_equal(back.diagnostics["U"], U)
    assert back.diagnostics["planner_segment"].dtype == np.int64
    np.testing.assert_array_equal(back.diagnostics["planner_segment"], seg)


def test_non_finite_distances_are_rejected(plan):
    with pytest.raises(ValueError, match="distances holds a non-finite value"):
        _like(plan, distances=np.full(plan.n_steps + 1, np.nan))


def test_a_zero_resolution_is_an_error_not_the_default(plan):
    for call in (plan.density_grid, lambda k, resolution: plan.obstacle_mass(resolution)):
        with pytest.raises(ValueError, match=r"resolution must be a finite number > 0; got 0\.0"):
            call(0, resolution=0.0)


def test_snmm_obstacle_mass_on_a_soft_map_matches_brute_force():
    # With a soft Q the BRF-SNMM does put mass where 0 < Q < 1: ∫ p (1 - Q) > 0.
    soft = OccupancyMap(OCC.obstacles, bounds=OCC.bounds, softness=0.3)
    start, goal = (
        SkewNormalMixture.from_parameters(
            m.weights_, m.means_, m.covariances_, occupancy=soft, resolution=0.2
        )
        for m in (START, GOAL)
    )
    traj = plan_displacement_interpolation(start, goal, n_steps=10)
    quad = soft.quadrature(0.2)
    k = 5
    p = sum(
        w
        * multivariate_normal(m, C).pdf(quad.points)
        * quad.free
        / (np.sum(multivariate_normal(m, C).pdf(quad.points) * quad.free) * quad.cell_area)
        for w, m, C in zip(traj.weights[k], traj.means[k], traj.covariances[k], strict=True)
    )
    expected = np.sum(p * (1 - quad.free)) * quad.cell_area
    assert expected > 1e-3
    assert traj.obstacle_mass()[k] == pytest.approx(expected, rel=1e-9)
