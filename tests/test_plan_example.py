"""snmm-swarm plan run with tiny settings."""

import json

import pytest

from snmm_swarm.cli import main

KEYS = {
    "forest",
    "planner",
    "steps",
    "planning_seconds",
    "converged",
    "final_distance",
    "max_obstacle_mass",
}


def test_snmm_di_writes_summary_and_figure(tmp_path, capsys):
    out, fig = tmp_path / "di.json", tmp_path / "di.png"
    argv = ["plan", "--forest", "forest-i", "--planner", "snmm-di", "--resolution", "0.25"]
    assert main([*argv, "--json", str(out), "--figure", str(fig)]) == 0
    record = json.loads(out.read_text())
    assert set(record) == KEYS
    assert record["forest"] == "forest-i" and record["planner"] == "snmm-di"
    assert record["converged"] is True and record["final_distance"] < 1e-6
    assert record["max_obstacle_mass"] == 0.0
    assert record["steps"] > 100
    assert fig.stat().st_size > 10_000
    printed = capsys.readouterr().out
    assert "Step" in printed and "paper (MATLAB)  Step 859" in printed


@pytest.mark.parametrize("planner", ["snmm-apf", "gmm-apf"])
def test_apf_planners_run_quietly_on_a_random_forest(tmp_path, capsys, planner):
    out = tmp_path / "apf.json"
    argv = ["plan", "--forest", "random-3", "--planner", planner]
    argv += ["--resolution", "0.5"]
    argv += [
        "--max-steps",
        "15",
        "--quiet",
        "--json",
        str(out),
        "--figure",
        str(tmp_path / "f.png"),
    ]
    assert main(argv) == 0
    record = json.loads(out.read_text())
    assert record["steps"] == 15 and record["converged"] is False
    assert record["final_distance"] > 0.01
    if planner == "snmm-apf":
        assert record["max_obstacle_mass"] == 0.0
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--forest", "forest-iii"], "argument --forest: unknown forest 'forest-iii'"),
        (["--forest", "random"], "argument --forest: unknown forest 'random'"),
        (["--forest", "no/such.json"], "forest file 'no/such.json' does not exist"),
        (["--planner", "rrt"], "argument --planner: invalid choice: 'rrt'"),
        (["--max-steps", "0"], "argument --max-steps: must be an integer >= 1; got 0"),
        (["--resolution", "-1"], "argument --resolution: must be a finite number > 0; got -1"),
        (["--resolution", "inf"], "argument --resolution: must be a finite number > 0; got inf"),
        (["--dpi", "0"], "argument --dpi: must be an integer >= 1; got 0"),
        (["--seed", "0"], "unrecognized arguments: --seed 0"),
    ],
)
def test_bad_arguments_are_clear_messages(argv, message, capsys):
    assert main(["plan", *argv]) == 2
    assert message in capsys.readouterr().err
