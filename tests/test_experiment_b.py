import json

import numpy as np
import pytest

from planners import PLANNERS
from snmm_swarm.cli import main
from snmm_swarm.experiments import table_i
from swarm_env import FORESTS


def test_quick_run_writes_table_json_and_snapshots(tmp_path, capsys):
    out, figs = tmp_path / "b.json", tmp_path / "figs"
    rc = main(
        [
            "table-i",
            "--quick",
            "--n-agents",
            "40",
            "--json",
            str(out),
            "--figures",
            str(figs),
            "--quiet",
        ]
    )
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["n_agents"] == 40 and len(data["rows"]) == 1
    row = data["rows"][0]
    assert (row["forest"], row["reference"], row["policy"]) == ("forest-i", "snmm-di", "baseline")
    assert row["success"] is True
    assert row["plan_converged"] is True and row["swarm_success"] is True
    assert data["start"] == row["start"] == "learned"  # the paper's learned start
    assert row["max_tree_penetration"] < 0.01
    assert row["steps"] >= 1 and row["planning_seconds"] >= 0
    assert row["paper"] == {
        "steps": 859,
        "minutes": 1.55,
        "length_mean": 19.75,
        "length_std": 0.92,
        "success": True,
    }
    assert (figs / "forest-i_snmm-di.png").stat().st_size > 1000
    printed = capsys.readouterr().out
    assert "paper (MATLAB)" in printed and "859" in printed


def test_table_has_every_cell_of_the_paper():
    assert set(table_i.PAPER) == {(f, p) for f in FORESTS for p in PLANNERS}
    assert set(table_i.cells()) == set(table_i.PAPER)
    assert table_i.cells(quick=True) == [("forest-i", "snmm-di")]
    assert table_i.PAPER[("forest-ii", "gmm-apf")][4] is False  # the paper's failure


def test_snapshot_figure_from_positions(tmp_path):
    from planners import PlannedMixture
    from swarm_env.forests import forest_ii

    forest = forest_ii()
    planned = PlannedMixture.from_mixture(forest.goal)
    X = np.random.default_rng(0).uniform([1, 1], [29, 19], size=(30, 2))
    snaps = [(t, X, planned if t else None) for t in (0, 10, 20, 30, 40)]
    path = tmp_path / "snap.png"
    table_i.snapshot_figure(forest, snaps, "test", path, 0.1)
    assert path.stat().st_size > 1000


def test_bad_agent_count_is_a_message(capsys):
    assert main(["table-i", "--quick", "--n-agents", "1", "--quiet"]) == 2
    assert "argument --n-agents: must be an integer >= 2; got 1" in capsys.readouterr().err


def test_a_run_that_cannot_start_is_a_message(capsys, tmp_path):
    args = ["--quick", "--n-agents", "3000", "--figures", str(tmp_path), "--quiet"]
    assert main(["table-i", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("snmm-swarm table-i: error: could not place 3000 agents")
    assert err.count("\n") == 1


def test_success_requires_the_plan_to_converge(monkeypatch):
    # A planner that returns SNMM-DI's plan but reports it unconverged: the agents still
    # follow it to the goal (swarm success), but Table I's Success is no.
    import dataclasses
    import functools

    from swarm_env import reference

    real = reference.get_planner

    def unconverged(name):
        planner = real(name)

        @functools.wraps(planner)  # the env checks planner_kwargs against its signature
        def plan(*args, **kwargs):
            return dataclasses.replace(planner(*args, **kwargs), converged=False)

        return plan

    reference.clear_cache()
    monkeypatch.setattr(reference, "get_planner", unconverged)
    try:
        row = table_i.run_cell("forest-i", "snmm-di", 0, None, False, n_agents=40)
    finally:
        reference.clear_cache()
    assert row["swarm_success"] is True
    assert row["plan_converged"] is False
    assert row["success"] is False
    ours = table_i.format_table([row]).splitlines()[3].split("|")[1].split()
    assert ours[-5:-2] == ["no", "yes", "no"]  # plan, swarm, Success


def test_snmm_di_times_its_normalisers_which_match_an_independent_quadrature():
    from scipy.stats import multivariate_normal

    from planners import plan_displacement_interpolation
    from swarm_env.forests import forest_i

    forest = forest_i()
    plain = plan_displacement_interpolation(forest.start, forest.goal, n_steps=20)
    timed = plan_displacement_interpolation(forest.start, forest.goal, n_steps=20, normalizers=True)
    assert "log_normalizers" not in plain.diagnostics
    log_c = timed.diagnostics["log_normalizers"]
    assert log_c.shape == (21, 2)
    np.testing.assert_array_equal(timed.means, plain.means)
    quad = forest.occupancy.quadrature(timed.resolution)
    for k in (0, 7, 20):
        for i in range(2):
            pdf = multivariate_normal(timed.means[k, i], timed.covariances[k, i]).pdf(quad.points)
            c = float(pdf @ quad.free) * quad.cell_area  # ∫ φ_i Q over the free cells
            assert log_c[k, i] == pytest.approx(np.log(c), abs=1e-9)
    assert table_i.PLANNER_KWARGS["snmm-di"] == {"normalizers": True}


def test_apf_records_mw2_outside_the_timed_descent(monkeypatch):
    # The MW2 diagnostic is computed after the descent (outside planning_seconds), and its
    # values are the Bures-Wasserstein closed form for a one-component goal.
    from planners import APFSettings, apf, plan_snmm_apf
    from swarm_env.forests import forest_i

    descending = []
    calls_inside = []
    real_descend, real_distance = apf._descend, apf.mixture_distance

    def descend(*args, **kwargs):
        descending.append(True)
        try:
            return real_descend(*args, **kwargs)
        finally:
            descending.pop()

    def distance(*args, **kwargs):
        calls_inside.append(bool(descending))
        return real_distance(*args, **kwargs)

    monkeypatch.setattr(apf, "_descend", descend)
    monkeypatch.setattr(apf, "mixture_distance", distance)
    forest = forest_i()
    plan = plan_snmm_apf(forest.start, forest.goal, APFSettings(max_steps=15), verbose=False)
    assert len(calls_inside) == plan.n_steps + 1 and not any(calls_inside)
    w, m1, S1 = forest.goal.weights_, forest.goal.means_[0], forest.goal.covariances_[0]
    assert w.size == 1
    root = _sqrtm(S1)
    for k in (0, plan.n_steps):
        terms = []
        for i in range(plan.n_components):
            m0, S0 = plan.means[k, i], plan.covariances[k, i]
            cross = _sqrtm(root @ S0 @ root)
            terms.append(np.sum((m0 - m1) ** 2) + np.trace(S0 + S1 - 2 * cross))
        expected = np.sqrt(plan.weights[k] @ np.array(terms))
        assert plan.diagnostics["MW2"][k] == pytest.approx(expected, rel=1e-9)


def _sqrtm(S):
    values, vectors = np.linalg.eigh(S)
    return (vectors * np.sqrt(values)) @ vectors.T
