"""The sweeps: snmm-swarm paper-controller-sweep, repulsion-sweep and their grid runner."""

import itertools
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from planners import APFSettings
from snmm_swarm.cli import main
from snmm_swarm.experiments import paper_controller_sweep as pcs
from snmm_swarm.experiments import repulsion_sweep
from snmm_swarm.experiments.sweeps import grid, run_grid


def test_grid_spells_out_every_combination_last_axis_fastest():
    settings = grid(a=(1, 2), b=(3.0, 4.0, 5.0))
    assert settings == [{"a": a, "b": b} for a, b in itertools.product((1, 2), (3, 4, 5))]
    assert all(isinstance(s["a"], float) for s in settings)
    for bad, message in (
        ({"a": ()}, "needs at least one value"),
        ({"a": (1, 1)}, "repeats a value"),
        ({"a": (True,)}, "a"),
        ({"a": (math.nan,)}, "a"),
    ):
        with pytest.raises(ValueError, match=message):
            grid(**bad)


def test_run_grid_returns_the_grid_order_for_any_number_of_workers():
    settings = grid(x=(1, 2, 3), y=(4, 5))
    # ``dict`` echoes each setting: a result put in the wrong place would not match.
    assert run_grid(dict, settings, workers=2, progress=False) == settings
    assert run_grid(dict, settings, workers=1, progress=False) == settings


def test_best_is_a_fast_success_else_the_most_agents_in_the_goal():
    def r(in_goal, success, steps):
        return {"in_goal": in_goal, "success": success, "episode_steps": steps}

    failures = [r(0.2, False, 500), r(0.7, False, 500), r(0.7, False, 500), r(0.4, False, 500)]
    assert pcs.best(failures) is failures[1]  # the first of the ties
    mixed = [*failures, r(0.96, True, 330), r(0.95, True, 261), r(0.99, True, 400)]
    assert pcs.best(mixed) is mixed[5]  # a success beats any failure; then fewer steps
    with pytest.raises(ValueError, match="no sweep results"):
        pcs.best([])


def test_the_paper_config_switches_our_terms_off():
    config = pcs.paper_config(1.5, 400.0)
    assert (config.flow_gain, config.feedforward_gain) == (0.0, 0.0)
    assert (config.bandwidth, config.attraction_gain) == (1.5, 400.0)
    assert set(pcs.SWEPT_SETTINGS) == {"bandwidth", "attraction_gain", "retime_speed"}
    # The stored best setting is a point of the default grid.
    assert pcs.SWEPT_SETTINGS["bandwidth"] in pcs.BANDWIDTHS
    assert pcs.SWEPT_SETTINGS["attraction_gain"] in pcs.GAINS
    assert pcs.SWEPT_SETTINGS["retime_speed"] in pcs.SPEEDS


def test_paper_controller_sweep_writes_the_grid_its_results_and_their_best(tmp_path):
    out, figure = tmp_path / "sweep.json", tmp_path / "sweep.png"
    argv = [
        "paper-controller-sweep",
        *("--n-agents", "20", "--max-steps", "25", "--workers", "1"),
        *("--bandwidths", "0.5", "1.5", "--gains", "400", "--speeds", "1", "0.6"),
        *("--json", str(out), "--figure", str(figure), "--quiet"),
    ]
    assert main(argv) == 0
    doc = json.loads(out.read_text())
    assert doc["grid"] == {
        "bandwidth": [0.5, 1.5],
        "attraction_gain": [400.0],
        "retime_speed": [1.0, 0.6],
    }
    keys = [(r["bandwidth"], r["attraction_gain"], r["retime_speed"]) for r in doc["results"]]
    assert keys == list(itertools.product([0.5, 1.5], [400.0], [1.0, 0.6]))
    for r in doc["results"]:
        assert 0.0 <= r["in_goal"] <= 1.0 and r["episode_steps"] <= 25
        assert r["success"] == (r["in_goal"] >= 0.95)
    # The best is the argmax of the stored results, computed here independently.
    wins = [r for r in doc["results"] if r["success"]]
    if wins:
        expected = min(wins, key=lambda r: r["episode_steps"])
    else:
        top = max(r["in_goal"] for r in doc["results"])
        expected = next(r for r in doc["results"] if r["in_goal"] == top)
    assert doc["best"] == expected
    assert doc["controller_fixed"]["flow_gain"] == doc["controller_fixed"]["feedforward_gain"] == 0
    assert figure.stat().st_size > 1000


def test_repulsion_sweep_writes_its_results_and_which_got_stuck(tmp_path):
    out, figure = tmp_path / "rep.json", tmp_path / "rep.png"
    argv = [
        "repulsion-sweep",
        *("--gamma-sn", "1", "0.1", "--gamma-cs", "1", "--gamma-rep", "1"),
        *("--max-steps", "10", "--workers", "1"),
        *("--json", str(out), "--figure", str(figure), "--quiet"),
    ]
    assert main(argv) == 0
    doc = json.loads(out.read_text())
    assert [(r["gamma_sn"], r["gamma_cs"]) for r in doc["results"]] == [(1.0, 1.0), (0.1, 1.0)]
    for r in doc["results"]:
        assert (r["gamma_rep"], r["eta"]) == (1.0, 0.05)
        assert r["steps"] <= 10
        assert r["stuck"] == (r["termination"] in ("max_steps", "stalled"))
        assert 0.0 <= r["repulsion_share"] <= 1.0 and r["max_obstacle_mass"] >= 0.0
    keys = ("gamma_rep", "gamma_sn", "gamma_cs", "termination", "steps")
    assert doc["stuck"] == [{k: r[k] for k in keys} for r in doc["results"] if r["stuck"]]
    assert doc["stuck"]  # ten steps do not cross a forest
    assert figure.stat().st_size > 1000


def test_repulsion_share_matches_finite_differences():
    from planners.numerics import precision_cholesky
    from planners.potentials import GridPotential
    from swarm_env.forests import forest_ii

    forest = forest_ii()
    means = np.array([[14.0, 8.0], [15.0, 12.0]])
    covs = np.array([[[1.0, 0.2], [0.2, 1.5]], [[1.2, 0.0], [0.0, 1.0]]])
    weights = np.array([0.5, 0.5])
    plan = SimpleNamespace(resolution=0.1, weights=[weights], means=[means], covariances=[covs])
    settings = APFSettings(gamma_sn=0.3, gamma_cs=0.5)
    share = repulsion_sweep.repulsion_share(forest, plan, settings, 0)

    goal = forest.goal
    args = (forest.occupancy.quadrature(0.1), weights, goal.weights_, goal.means_)
    attraction = GridPotential(
        *args, goal.covariances_, skewed=False, gamma_sn=0.3, gamma_cs=0.5, gamma_rep=0.0
    )
    L = precision_cholesky(covs)
    assert attraction.obstacle_mass(means, L) > settings.eta  # the repulsion is on here

    def numeric_gradient(f, h=1e-5):
        g = np.zeros_like(means)
        for idx in np.ndindex(means.shape):
            step = np.zeros_like(means)
            step[idx] = h
            g[idx] = (f(means + step) - f(means - step)) / (2 * h)
        return g

    g_att = numeric_gradient(lambda m: attraction(m, L).total)
    g_rep = numeric_gradient(
        lambda m: settings.gamma_rep * math.log(attraction.obstacle_mass(m, L))
    )
    expected = np.linalg.norm(g_rep) / (np.linalg.norm(g_att) + np.linalg.norm(g_rep))
    assert share == pytest.approx(expected, rel=1e-4)
    assert 0.0 < share < 1.0
    # With eta = 1 the mass over trees stays below the tolerance: the repulsion is off.
    off = APFSettings(gamma_sn=0.3, gamma_cs=0.5, eta=1.0)
    assert repulsion_sweep.repulsion_share(forest, plan, off, 0) == 0.0
