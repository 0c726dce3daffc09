"""SNMM-APF and GMM-APF: reaching the goal, the repulsive term, bad input, determinism."""

import numpy as np
import pytest
from small_forest import GOAL, OCC, START

from planners import (
    APFSettings,
    SkewNormalMixture,
    plan_gmm_apf,
    plan_snmm_apf,
)
from planners.apf import PlannerDivergenceWarning
from planners.transport import mixture_distance


@pytest.fixture(scope="module")
def snmm_plan():
    return plan_snmm_apf(START, GOAL, verbose=False)


def test_snmm_apf_reaches_the_goal_through_the_trees(snmm_plan):
    plan = snmm_plan
    assert plan.planner == "snmm-apf" and plan.skewed
    assert plan.converged and plan.n_steps < 3000
    assert plan.final_distance <= plan.tolerance == 0.01
    assert plan.termination == "converged"
    # The recorded distances are the density distances of the stored iterates, and the
    # recorded MW2 their parameter distances.
    for k in (0, plan.n_steps // 2, plan.n_steps):
        assert plan.distances[k] == pytest.approx(plan.density_distance(k), rel=1e-9)
        d = mixture_distance(
            plan.weights[k],
            plan.means[k],
            plan.covariances[k],
            GOAL.weights_,
            GOAL.means_,
            GOAL.covariances_,
        )
        assert plan.diagnostics["MW2"][k] == pytest.approx(d, rel=1e-12)
    # Every accepted step lowered the potential (no repulsive term: no indicator switches).
    assert (np.diff(plan.diagnostics["U"]) <= 0).all()
    assert plan.distances[: plan.n_steps].min() > plan.tolerance  # it stopped when reached
    np.testing.assert_array_equal(plan.means[0], START.means_)
    np.testing.assert_array_equal(plan.weights, np.tile(START.weights_, (plan.n_steps + 1, 1)))
    # The potential went down: from far apart to the goal.
    U = plan.diagnostics["U"]
    assert U.shape == (plan.n_steps + 1,)
    assert U[-1] < U[0] - 10
    assert plan.obstacle_mass().max() == 0.0
    # Iterates pass the trees: some iterate has its means beyond the trees' x.
    assert plan.means[-1, :, 0].min() > 8.0


def test_snmm_apf_is_deterministic(snmm_plan):
    again = plan_snmm_apf(START, GOAL, verbose=False)
    np.testing.assert_array_equal(again.means, snmm_plan.means)
    np.testing.assert_array_equal(again.covariances, snmm_plan.covariances)


def test_gmm_apf_repulsion_lowers_the_mass_over_trees():
    with_rep = plan_gmm_apf(START, GOAL, verbose=False)
    without = plan_gmm_apf(START, GOAL, gamma_rep=0.0, verbose=False)
    assert with_rep.planner == "gmm-apf" and not with_rep.skewed
    assert with_rep.converged and without.converged
    assert with_rep.obstacle_mass().max() < without.obstacle_mass().max()
    assert without.obstacle_mass().max() > 0.05  # plain Gaussians do cross the trees
    # Recorded U_Rep is the trajectory's obstacle mass.
    np.testing.assert_allclose(
        with_rep.diagnostics["U_Rep"], with_rep.obstacle_mass(), rtol=1e-9, atol=1e-15
    )


def test_step_budget_and_progress_bar(capsys):
    plan = plan_snmm_apf(START, GOAL, max_steps=5, verbose=False)
    assert plan.n_steps == 5 and not plan.converged and plan.termination == "max_steps"
    assert plan.final_distance == pytest.approx(plan.distances[-1])
    assert capsys.readouterr().err == ""
    plan_snmm_apf(START, GOAL, max_steps=3, verbose=True)
    assert "snmm-apf" in capsys.readouterr().err


def test_start_at_the_goal_takes_no_step():
    plan = plan_snmm_apf(GOAL, GOAL, verbose=False)
    assert plan.n_steps == 0 and plan.converged and plan.final_distance < 1e-12


def test_divergence_is_a_warning_not_a_nan():
    with pytest.warns(PlannerDivergenceWarning, match="diverged"):
        plan = plan_gmm_apf(START, GOAL, gamma_rep=5.0, verbose=False)
    assert not plan.converged
    assert np.isfinite(plan.means).all() and np.isfinite(plan.covariances).all()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"max_steps": 0}, "max_steps"),
        ({"max_steps": 2.5}, "max_steps"),
        ({"learning_rate_mean": -1.0}, "learning_rate_mean"),
        ({"tol": float("nan")}, "tol"),
        ({"gamma_sn": 0.0, "gamma_cs": 0.0}, "cannot both be 0"),
        ({"resolution": 0.0}, "resolution"),
    ],
)
def test_bad_settings(kwargs, message):
    with pytest.raises(ValueError, match=message):
        plan_snmm_apf(START, GOAL, verbose=False, **kwargs)
    with pytest.raises(ValueError, match=message):
        plan_gmm_apf(START, GOAL, verbose=False, **kwargs)


def test_unknown_setting_is_an_error():
    with pytest.raises(TypeError, match="learning_rate"):
        plan_snmm_apf(START, GOAL, learning_rate=0.1)


def test_bad_gmm_settings_and_goal_in_a_tree():
    with pytest.raises(ValueError, match="eta"):
        plan_gmm_apf(START, GOAL, eta=1.5, verbose=False)
    with pytest.raises(ValueError, match="gamma_rep"):
        plan_gmm_apf(START, GOAL, gamma_rep=-1.0, verbose=False)
    in_tree = SkewNormalMixture.from_parameters(
        [1.0], [[7.5, 4.0]], [[[1.0, 0.0], [0.0, 1.0]]], occupancy=OCC, resolution=0.2
    )
    with pytest.raises(ValueError, match="inside an obstacle"):
        plan_snmm_apf(START, in_tree, verbose=False)
    with pytest.raises(ValueError, match="inside an obstacle"):
        plan_gmm_apf(START, in_tree, verbose=False)


def test_settings_are_validated_once():
    s = APFSettings(max_steps=10)
    assert s.max_steps == 10 and s.gamma_sn == 1.0
    with pytest.raises(ValueError, match="max_chol_step"):
        APFSettings(max_chol_step=0)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["forest_i", "forest_ii"])
def test_snmm_apf_reaches_the_goal_on_the_paper_forests(name):
    from swarm_env import forests

    forest = getattr(forests, name)()
    plan = plan_snmm_apf(forest.start, forest.goal, verbose=False)
    assert plan.converged and plan.n_steps <= 3000
    assert plan.obstacle_mass().max() == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["forest_i", "forest_ii"])
def test_gmm_apf_on_the_paper_forests_stays_within_budget(name):
    from swarm_env import forests

    forest = getattr(forests, name)()
    plan = plan_gmm_apf(forest.start, forest.goal, verbose=False)
    assert plan.n_steps <= 3000 and np.isfinite(plan.final_distance)
    # What the repulsive term cannot prevent: plain Gaussians put more than the tolerated
    # η = 5% of their mass over the trees on the way (we measured 31% and 12%).
    assert plan.obstacle_mass().max() > 0.05


def test_the_plan_does_not_depend_on_the_blas_thread_count():
    # A grid big enough (Forest-I at 0.1 m, 55k cells) for a threaded BLAS to split its sums.
    from threadpoolctl import threadpool_limits

    from swarm_env import forest_i

    forest = forest_i()
    plans = []
    for threads in (1, 2):
        with threadpool_limits(limits=threads, user_api="blas"):
            plans.append(plan_snmm_apf(forest.start, forest.goal, max_steps=40, verbose=False))
    np.testing.assert_array_equal(plans[0].means, plans[1].means)
    np.testing.assert_array_equal(plans[0].covariances, plans[1].covariances)
