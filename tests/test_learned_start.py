"""The learned start (swarm_env.learned_start) and the env options start= and retime_speed=."""

import subprocess
import sys

import numpy as np
import pytest

from swarm_env import forest_v0
from swarm_env.learned_start import fit_start, planning_forest


def _moments_on_a_fine_grid(model, x_max=12.0, h=0.025):
    """Mean (2,) and covariance (2, 2) of a fitted mixture by summing its density on a grid.

    Independent of the fit: the density comes from ``score_samples`` at the points of a grid
    four times finer than the fit's quadrature; the start region lies in x < ``x_max``.
    """
    xs = np.arange(h / 2, x_max, h)
    ys = np.arange(h / 2, 20.0, h)
    points = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    p = np.exp(model.score_samples(points)) * h * h
    mass = p.sum()
    mean = p @ points / mass
    d = points - mean
    return mass, mean, (d * p[:, None]).T @ d / mass


@pytest.fixture(scope="module")
def start_positions():
    env = forest_v0.parallel_env(n_agents=300, forest="forest-i")
    env.reset(seed=0)
    return env.forest, np.array(env.positions)


def test_the_fit_matches_the_positions_moments(start_positions):
    # At the maximum-likelihood fit the mixture's mean and covariance are the sample's
    # (moment matching); the nominal start's differ by ~0.1 m and ~0.1 m^2 here.
    forest, X = start_positions
    model = fit_start(forest, X, np.random.default_rng(0))
    assert model.weights_.size == forest.start.weights_.size
    mass, mean, cov = _moments_on_a_fine_grid(model)
    assert mass == pytest.approx(1.0, abs=1e-4)
    np.testing.assert_allclose(mean, X.mean(axis=0), atol=1e-3)
    np.testing.assert_allclose(cov, np.cov(X.T, bias=True), atol=1e-3)
    _, nominal_mean, nominal_cov = _moments_on_a_fine_grid(forest.start)
    assert np.abs(nominal_mean - X.mean(axis=0)).max() > 1e-2
    assert np.abs(nominal_cov - np.cov(X.T, bias=True)).max() > 1e-2


def test_the_learned_env_plans_from_the_fit_and_repeats_bit_for_bit():
    kwargs = dict(n_agents=100, forest="forest-i", reference="snmm-di", start="learned")
    env, again = forest_v0.parallel_env(**kwargs), forest_v0.parallel_env(**kwargs)
    env.reset(seed=3)
    again.reset(seed=3)
    first = env.planned_trajectory
    np.testing.assert_array_equal(first.means, again.planned_trajectory.means)
    np.testing.assert_array_equal(first.covariances, again.planned_trajectory.covariances)
    # The plan's first iterate is a mixture whose moments are the agents' (the fit).
    start = first.at(0)
    _, mean, cov = _moments_on_a_fine_grid(start, h=0.05)
    X = np.array(env.positions)
    np.testing.assert_allclose(mean, X.mean(axis=0), atol=2e-3)
    np.testing.assert_allclose(cov, np.cov(X.T, bias=True), atol=2e-3)
    # Another seed, other positions, another plan; the goal stays the forest's.
    env.reset(seed=4)
    assert not np.array_equal(env.planned_trajectory.means[0], first.means[0])
    np.testing.assert_array_equal(env.planned_trajectory.means[-1, 0], env.forest.goal.means_[0])


def test_the_nominal_start_is_the_default_and_plans_from_the_forest():
    env = forest_v0.parallel_env(n_agents=50, forest="forest-i", reference="snmm-di")
    assert env.config.start == "nominal"
    env.reset(seed=0)
    np.testing.assert_array_equal(env.planned_trajectory.means[0], env.forest.start.means_)
    rng = np.random.default_rng(1)
    assert planning_forest(env.forest, env.positions, rng, "nominal") is env.forest
    assert rng.integers(1000) == np.random.default_rng(1).integers(1000)  # nothing drawn


_PROBE = """
import numpy as np
from swarm_env import forest_v0
env = forest_v0.parallel_env(n_agents=60, forest="forest-ii", reference="snmm-di",
                             start="learned")
env.reset(seed=11)
print(env.planned_trajectory.means[0].tobytes().hex())
"""


@pytest.mark.slow
def test_the_learned_start_is_the_same_in_another_process():
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], capture_output=True, text=True, check=True
    ).stdout.strip()
    env = forest_v0.parallel_env(
        n_agents=60, forest="forest-ii", reference="snmm-di", start="learned"
    )
    env.reset(seed=11)
    assert out == env.planned_trajectory.means[0].tobytes().hex()


def test_retime_speed_bounds_the_planned_components_speed():
    env = forest_v0.parallel_env(n_agents=20, forest="forest-i", reference="snmm-di")
    slow = forest_v0.parallel_env(
        n_agents=20, forest="forest-i", reference="snmm-di", retime_speed=0.5
    )
    env.reset(seed=0)
    slow.reset(seed=0)
    dt = env.config.control_period
    for e, speed in ((env, 1.0), (slow, 0.5)):
        means = np.asarray(e.trajectory.means)
        fastest = np.linalg.norm(np.diff(means, axis=0), axis=-1).max() / dt
        assert speed * 0.95 < fastest <= speed + 1e-9
    # The same path, twice the time: the re-timed plan is twice as long (to a step).
    assert abs(slow.trajectory.n_steps - 2 * env.trajectory.n_steps) <= 1
    np.testing.assert_array_equal(slow.planned_trajectory.means, env.planned_trajectory.means)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"start": "learned"}, "start='learned' fits the plan's start mixture: it needs a"),
        ({"start": "fitted", "reference": "snmm-di"}, "start"),
        ({"retime_speed": 1.5, "reference": "snmm-di"}, "retime_speed"),
        ({"retime_speed": 0.0, "reference": "snmm-di"}, "retime_speed"),
        ({"retime_speed": True, "reference": "snmm-di"}, "retime_speed"),
    ],
)
def test_bad_start_options_name_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        forest_v0.parallel_env(n_agents=5, **kwargs)


def test_too_few_positions_for_the_components():
    env = forest_v0.parallel_env(n_agents=5, forest="forest-i")
    with pytest.raises(ValueError, match="needs at least 2 positions; got 1"):
        fit_start(env.forest, [[4.0, 7.0]], np.random.default_rng(0))
