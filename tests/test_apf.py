"""SNMM-APF and GMM-APF: reaching the goal, the repulsive term, settings, determinism."""

import dataclasses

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


# Golden values of the default plans on the small three-tree layout, and how far another
# machine may move them. The descent goes through no BLAS (planners.fixed_order): every
# OpenBLAS kernel runnable on the machine that recorded them (AMD EPYC, AVX2: Haswell,
# Sandybridge, Nehalem, Prescott) gives these values bit for bit. Another machine computes
# exp and log with other last bits (glibc without FMA; numpy's AVX-512 exp and log), and
# the accept/reject steps of the descent turn last bits into a different stopping step.
# The tolerances cover the spreads measured (benchmarks/bench_kernels.py, BENCHMARKS.md)
# under such last-bit perturbations: glibc's exp/log without FMA here (SNMM-APF 2775,
# GMM-APF 2799) and, before the descent left BLAS, the OpenBLAS kernels (SNMM-APF 2768..2779
# over five kernels on an AVX-512 machine, GMM-APF 2793..2801 over four here). Largest
# spreads: 11 steps, 5.6e-6 in the final distance, 1.4e-3 m in a mean at step 1000 (6.2e-3 m
# at step 500).
GOLDEN = {
    "snmm-apf": {"n_steps": 2777, "final_distance": 0.00999612829461389},
    "gmm-apf": {"n_steps": 2799, "final_distance": 0.009998172566333438},
}
GOLDEN_MEANS_1000 = {
    "snmm-apf": [[10.009063763242654, 3.6882639619786817], [9.979041078861703, 4.319916749053575]],
    "gmm-apf": [[10.007810408483873, 3.6857296311742114], [9.980599537777938, 4.323404908427323]],
}
STEP_TOLERANCE = 30  # about 3x the largest spread seen
DISTANCE_TOLERANCE = 2e-5  # 3.5x
MEAN_TOLERANCE = 1e-2  # metres: 7x at step 1000, 1.6x the largest seen at any step


def check_golden(plan):
    golden = GOLDEN[plan.planner]
    assert abs(plan.n_steps - golden["n_steps"]) <= STEP_TOLERANCE, plan.n_steps
    assert plan.final_distance == pytest.approx(golden["final_distance"], abs=DISTANCE_TOLERANCE)
    means = GOLDEN_MEANS_1000[plan.planner]
    np.testing.assert_allclose(plan.means[1000], means, rtol=0, atol=MEAN_TOLERANCE)


def test_default_settings_give_the_golden_plan(snmm_plan):
    check_golden(snmm_plan)
    explicit = plan_snmm_apf(START, GOAL, APFSettings(max_steps=3000), verbose=False)
    np.testing.assert_array_equal(explicit.means, snmm_plan.means)


def test_snmm_apf_is_deterministic(snmm_plan):
    again = plan_snmm_apf(START, GOAL, verbose=False)
    np.testing.assert_array_equal(again.means, snmm_plan.means)
    np.testing.assert_array_equal(again.covariances, snmm_plan.covariances)


def test_gmm_apf_repulsion_lowers_the_mass_over_trees():
    with_rep = plan_gmm_apf(START, GOAL, verbose=False)
    without = plan_gmm_apf(START, GOAL, APFSettings(gamma_rep=0.0), verbose=False)
    check_golden(with_rep)
    assert with_rep.planner == "gmm-apf" and not with_rep.skewed
    assert with_rep.converged and without.converged
    assert with_rep.obstacle_mass().max() < without.obstacle_mass().max()
    assert without.obstacle_mass().max() > 0.05  # plain Gaussians do cross the trees
    # Recorded U_Rep is the trajectory's obstacle mass.
    np.testing.assert_allclose(
        with_rep.diagnostics["U_Rep"], with_rep.obstacle_mass(), rtol=1e-9, atol=1e-15
    )


def test_step_budget_and_progress_bar(capsys):
    plan = plan_snmm_apf(START, GOAL, APFSettings(max_steps=5), verbose=False)
    assert plan.n_steps == 5 and not plan.converged and plan.termination == "max_steps"
    assert plan.final_distance == pytest.approx(plan.distances[-1])
    assert capsys.readouterr().err == ""
    plan_snmm_apf(START, GOAL, APFSettings(max_steps=3), verbose=True)
    assert "snmm-apf" in capsys.readouterr().err


def test_start_at_the_goal_takes_no_step():
    plan = plan_snmm_apf(GOAL, GOAL, verbose=False)
    assert plan.n_steps == 0 and plan.converged and plan.final_distance < 1e-12


def test_divergence_is_a_warning_not_a_nan():
    with pytest.warns(PlannerDivergenceWarning, match="diverged"):
        plan = plan_gmm_apf(START, GOAL, APFSettings(gamma_rep=5.0), verbose=False)
    assert not plan.converged
    assert np.isfinite(plan.means).all() and np.isfinite(plan.covariances).all()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"max_steps": 0}, "APFSettings.max_steps"),
        ({"max_steps": 2.5}, "APFSettings.max_steps"),
        ({"max_steps": 3000.0}, "APFSettings.max_steps"),
        ({"learning_rate_mean": -1.0}, "APFSettings.learning_rate_mean"),
        ({"max_chol_step": 0}, "APFSettings.max_chol_step"),
        ({"tol": float("nan")}, "APFSettings.tol"),
        ({"gamma_sn": 0.0, "gamma_cs": 0.0}, "cannot both be 0"),
        ({"resolution": 0.0}, "APFSettings.resolution"),
        ({"resolution": "0.1"}, "APFSettings.resolution"),
        ({"gamma_rep": -1.0}, "APFSettings.gamma_rep"),
        ({"gamma_rep": float("inf")}, "APFSettings.gamma_rep"),
        ({"eta": 1.5}, "APFSettings.eta"),
        ({"eta": -0.01}, "APFSettings.eta"),
        # A bool is not a number, nor a step budget.
        ({"max_steps": True}, "APFSettings.max_steps"),
        ({"tol": True}, "APFSettings.tol"),
        ({"gamma_rep": False}, "APFSettings.gamma_rep"),
        ({"eta": True}, "APFSettings.eta"),
    ],
)
def test_bad_settings_name_the_field_and_value(kwargs, message):
    with pytest.raises(ValueError, match=message) as info:
        APFSettings(**kwargs)
    if len(kwargs) == 1:
        assert f"got {next(iter(kwargs.values()))!r}" in str(info.value)
    # dataclasses.replace goes through the same checks.
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(APFSettings(), **kwargs)


def test_settings_are_one_frozen_validated_object():
    s = APFSettings(max_steps=10, eta=np.float64(0.1), gamma_rep=1)
    assert s.max_steps == 10 and s.gamma_sn == 1.0
    assert type(s.eta) is float and type(s.gamma_rep) is float
    assert dataclasses.replace(s, max_steps=20).max_steps == 20
    assert APFSettings() == APFSettings(gamma_rep=1.0, eta=0.05, max_steps=3000)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.max_steps = 5
    with pytest.raises(TypeError):
        APFSettings(1.0)  # keyword arguments only


@pytest.mark.parametrize("planner", [plan_snmm_apf, plan_gmm_apf])
@pytest.mark.parametrize("old", ["max_steps", "gamma_sn", "tol", "resolution", "gamma_rep", "eta"])
def test_the_settings_object_is_the_only_way_in(planner, old):
    # A setting given on its own is refused, naming it (Python's TypeError).
    with pytest.raises(TypeError, match=old):
        planner(START, GOAL, verbose=False, **{old: 1})


@pytest.mark.parametrize("settings", [{"max_steps": 5}, 5, "default", APFSettings])
def test_settings_must_be_an_apf_settings(settings):
    for planner in (plan_snmm_apf, plan_gmm_apf):
        with pytest.raises(ValueError, match="settings must be an APFSettings or None"):
            planner(START, GOAL, settings, verbose=False)


def test_a_non_boolean_verbose_is_refused():
    with pytest.raises(ValueError, match="verbose"):
        plan_snmm_apf(START, GOAL, verbose="yes")


@pytest.mark.parametrize("change", [{"gamma_rep": 0.0}, {"gamma_rep": 2.0}, {"eta": 0.1}])
def test_snmm_apf_refuses_a_repulsion_it_does_not_have(change):
    ((name, value),) = change.items()
    with pytest.raises(ValueError, match=rf"no repulsive term.*{name}={value!r}"):
        plan_snmm_apf(START, GOAL, APFSettings(**change), verbose=False)


def test_goal_in_a_tree():
    in_tree = SkewNormalMixture.from_parameters(
        [1.0], [[7.5, 4.0]], [[[1.0, 0.0], [0.0, 1.0]]], occupancy=OCC, resolution=0.2
    )
    with pytest.raises(ValueError, match="inside an obstacle"):
        plan_snmm_apf(START, in_tree, verbose=False)
    with pytest.raises(ValueError, match="inside an obstacle"):
        plan_gmm_apf(START, in_tree, verbose=False)


@pytest.mark.parametrize(
    ("reference", "planner_kwargs", "message"),
    [
        ("snmm-apf", {"max_steps": 5}, r"\['max_steps'\].*'settings': APFSettings\(max_steps=5\)"),
        ("gmm-apf", {"gamma_rep": 0.0, "eta": 0.1}, r"APFSettings\(eta=0.1, gamma_rep=0.0\)"),
        ("gmm-apf", {"settings": {"max_steps": 5}}, r"planner_kwargs\['settings'\] must be"),
        ("snmm-di", {"settings": APFSettings()}, r"\['settings'\] are not arguments"),
    ],
)
def test_env_planner_kwargs_take_the_settings_object(reference, planner_kwargs, message):
    from swarm_env import forest_v0

    with pytest.raises(ValueError, match=message):
        forest_v0.parallel_env(n_agents=3, reference=reference, planner_kwargs=planner_kwargs)


def test_equal_settings_objects_share_a_cached_plan():
    from swarm_env import forest_i
    from swarm_env.reference import clear_cache, plan

    forest = forest_i()

    def planned(**settings):
        kwargs = {"settings": APFSettings(**settings)}
        return plan(forest, "snmm-apf", max_speed=1.0, dt=0.1, planner_kwargs=kwargs, sigmas=3.0)

    clear_cache()
    try:
        first = planned(max_steps=2)
        assert planned(max_steps=2) is first  # an equal, distinct object: the same key
        other = planned(max_steps=3)
        assert other is not first and other[0].n_steps == 3 and first[0].n_steps == 2
    finally:
        clear_cache()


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
    # η = 5% of their mass over the trees on the way.
    assert plan.obstacle_mass().max() > 0.05


def test_the_plan_does_not_depend_on_the_blas_thread_count():
    # A grid big enough (Forest-I at 0.1 m, 55k cells) for a threaded BLAS to split its sums.
    from threadpoolctl import threadpool_limits

    from swarm_env import forest_i

    forest = forest_i()
    plans = []
    for threads in (1, 2):
        with threadpool_limits(limits=threads, user_api="blas"):
            plan = plan_snmm_apf(
                forest.start, forest.goal, APFSettings(max_steps=40), verbose=False
            )
            plans.append(plan)
    np.testing.assert_array_equal(plans[0].means, plans[1].means)
    np.testing.assert_array_equal(plans[0].covariances, plans[1].covariances)
