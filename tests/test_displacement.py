"""SNMM-DI against the Bures-Wasserstein geodesic computed by POT."""

from types import SimpleNamespace

import numpy as np
import pytest
from ot.gaussian import bures_wasserstein_distance
from ot.gmm import gmm_ot_plan
from small_forest import GOAL, OCC, START

from planners import (
    OccupancyMap,
    Rectangle,
    SkewNormalMixture,
    plan_displacement_interpolation,
)
from planners.transport import mixture_distances


def test_end_points_are_start_and_goal():
    traj = plan_displacement_interpolation(START, GOAL, n_steps=40)
    assert traj.planner == "snmm-di"
    assert traj.n_steps == 40
    assert traj.means.shape == (41, 2, 2) and traj.covariances.shape == (41, 2, 2, 2)
    np.testing.assert_array_equal(traj.means[0], START.means_)
    np.testing.assert_array_equal(traj.covariances[0], START.covariances_)
    np.testing.assert_allclose(traj.means[-1], np.repeat(GOAL.means_, 2, axis=0), atol=1e-12)
    np.testing.assert_allclose(traj.covariances[-1], np.repeat(GOAL.covariances_, 2, axis=0))
    np.testing.assert_array_equal(traj.weights, np.tile(START.weights_, (41, 1)))
    assert traj.converged and traj.final_distance < 1e-6


def test_w2_from_start_grows_linearly():
    traj = plan_displacement_interpolation(START, GOAL, n_steps=20)
    s = np.arange(21) / 20
    for k in range(2):
        total = float(
            bures_wasserstein_distance(
                START.means_[k], GOAL.means_[0], START.covariances_[k], GOAL.covariances_[0]
            )
        )
        w2 = [
            float(
                bures_wasserstein_distance(
                    START.means_[k], traj.means[j, k], START.covariances_[k], traj.covariances[j, k]
                )
            )
            for j in range(21)
        ]
        np.testing.assert_allclose(w2, s * total, rtol=1e-6, atol=1e-6)
    # The parameter distance to the goal shrinks linearly too (MW2 along geodesics).
    mw2 = mixture_distances(
        traj.weights, traj.means, traj.covariances, GOAL.weights_, GOAL.means_, GOAL.covariances_
    )
    np.testing.assert_allclose(mw2, (1 - s) * mw2[0], rtol=1e-6, atol=1e-6)
    # The density distance falls from far (disjoint densities: δ ~ sqrt(1 + ...)) to 0.
    delta = traj.goal_distances()
    assert delta[0] > 1.0 and delta[-1] < 1e-12 and traj.final_distance == delta[-1]


def test_default_step_count_from_step_length():
    traj = plan_displacement_interpolation(START, GOAL)
    longest = np.max(np.linalg.norm(GOAL.means_[0] - START.means_, axis=1))
    assert traj.n_steps == int(np.ceil(longest / 0.025))
    assert np.max(np.linalg.norm(np.diff(traj.means, axis=0), axis=2)) <= 0.025 + 1e-12
    assert plan_displacement_interpolation(START, GOAL, step_length=0.5).n_steps == int(
        np.ceil(longest / 0.5)
    )


def test_several_goal_components_are_paired_by_gmm_ot():
    goal = SkewNormalMixture.from_parameters(
        [0.3, 0.7],
        [[10.0, 2.0], [10.0, 6.0]],
        [[[0.3, 0.0], [0.0, 0.3]], [[0.2, 0.0], [0.0, 0.4]]],
        occupancy=OCC,
        resolution=0.2,
    )
    traj = plan_displacement_interpolation(START, goal, n_steps=10)
    P = gmm_ot_plan(
        START.means_,
        goal.means_,
        START.covariances_,
        goal.covariances_,
        START.weights_,
        goal.weights_,
    )
    pairs = np.argwhere(P > 1e-9)
    assert traj.n_components == len(pairs) == 3
    np.testing.assert_allclose(traj.weights[0], P[P > 1e-9], rtol=1e-9)
    np.testing.assert_allclose(traj.means[0], START.means_[pairs[:, 0]])
    np.testing.assert_allclose(traj.means[-1], goal.means_[pairs[:, 1]], atol=1e-12)
    assert traj.converged and traj.final_distance < 1e-6
    # At s = 0 the split mixture is the start density itself.
    X = np.array([[2.0, 2.5], [2.5, 5.0], [6.0, 2.5]])
    np.testing.assert_allclose(traj.at(0).score_samples(X), START.score_samples(X), rtol=1e-10)


def test_density_is_zero_in_trees_and_deterministic():
    a = plan_displacement_interpolation(START, GOAL, n_steps=30)
    b = plan_displacement_interpolation(START, GOAL, n_steps=30)
    np.testing.assert_array_equal(a.means, b.means)
    np.testing.assert_array_equal(a.covariances, b.covariances)
    mid = a.at(15)
    assert np.isneginf(mid.score_samples(np.array([[6.0, 2.5], [7.5, 4.0]]))).all()
    assert float(a.obstacle_mass().max()) == 0.0


def _duck(means, covs, weights=(1.0,), occupancy=OCC):
    return SimpleNamespace(
        weights_=np.asarray(weights, dtype=float),
        means_=np.asarray(means, dtype=float),
        covariances_=np.asarray(covs, dtype=float),
        occupancy=occupancy,
        resolution=0.2,
    )


@pytest.mark.parametrize(
    ("goal", "kwargs", "message"),
    [
        (_duck([[6.0, 2.5]], [[[0.3, 0], [0, 0.3]]]), {}, "inside an obstacle"),
        (_duck([[6.0, 2.5]], [[[0.01, 0], [0, 0.01]]]), {}, "inside an obstacle"),
        (_duck([[10.0, 4.0, 1.0]], np.eye(3)[None]), {}, "different dimensions"),
        (_duck([[10.0, 4.0]], np.eye(3)[None]), {}, r"covariances_ must have shape \(1, 2, 2\)"),
        (_duck([[np.nan, 4.0]], [[[0.3, 0], [0, 0.3]]]), {}, "non-finite"),
        (_duck([[10.0, 4.0]], [[[0.3, 0], [0, -0.3]]]), {}, "positive definite"),
        (GOAL, {"n_steps": 0}, "n_steps"),
        (GOAL, {"step_length": -1.0}, "step_length"),
        (
            _duck([[10.0, 4.0]], [[[0.3, 0], [0, 0.3]]], occupancy=OccupancyMap([], OCC.bounds)),
            {},
            "different occupancy maps",
        ),
        (object(), {}, "SkewNormalMixture"),
    ],
)
def test_bad_input_is_a_clear_error(goal, kwargs, message):
    with pytest.raises(ValueError, match=message):
        plan_displacement_interpolation(START, goal, **kwargs)


def test_goal_with_almost_no_free_mass_is_rejected():
    # The goal mean is free (a 2 cm slot between two walls) but the quadrature grid sees
    # no free cell under the goal's Gaussian.
    walls = [Rectangle((5.0, 0.0), (6.0, 8.0)), Rectangle((6.02, 0.0), (7.0, 8.0))]
    occ = OccupancyMap(walls, bounds=((0.0, 0.0), (12.0, 8.0)))
    start = _duck([[2.0, 4.0]], [[[0.3, 0], [0, 0.3]]], occupancy=occ)
    goal = _duck([[6.01, 4.0]], [[[0.01, 0], [0, 0.01]]], occupancy=occ)
    assert occ.is_free(goal.means_).all()
    with pytest.raises(ValueError, match=r"goal component 0 .* free mass"):
        plan_displacement_interpolation(start, goal)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["forest_i", "forest_ii"])
def test_reaches_the_goal_on_the_paper_forests(name):
    from swarm_env import forests

    forest = getattr(forests, name)()
    traj = plan_displacement_interpolation(forest.start, forest.goal)
    assert traj.converged and traj.final_distance < 1e-6
    assert float(traj.obstacle_mass().max()) == 0.0


@pytest.mark.parametrize(
    ("threshold", "message"),
    [
        (float("nan"), "plan_threshold must be a finite number >= 0 and < 1; got nan"),
        (-0.1, "plan_threshold must be a finite number >= 0 and < 1; got -0.1"),
        ("small", "plan_threshold must be a finite number >= 0 and < 1; got 'small'"),
        (1.0, "plan_threshold must be a finite number >= 0 and < 1; got 1.0"),
        # The plan is [[0.3, 0.2], [0, 0.5]]: 0.35 drops both pairs of start component 0,
        # which would vanish from the trajectory (and so would goal component 0).
        (0.35, "drops every pair of start component 0"),
    ],
)
def test_bad_plan_threshold_is_a_clear_error(threshold, message):
    goal = SkewNormalMixture.from_parameters(
        [0.3, 0.7],
        [[10.0, 2.0], [10.0, 6.0]],
        [[[0.3, 0.0], [0.0, 0.3]], [[0.2, 0.0], [0.0, 0.4]]],
        occupancy=OCC,
        resolution=0.2,
    )
    with pytest.raises(ValueError, match=message):
        plan_displacement_interpolation(START, goal, n_steps=5, plan_threshold=threshold)
