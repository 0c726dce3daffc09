import json

import numpy as np

from planners import PLANNERS
from snmm_swarm import table_i
from snmm_swarm.cli import main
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
