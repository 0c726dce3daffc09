"""The snmm-swarm command: bad arguments are one line and exit 2 before any work starts."""

import importlib
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from snmm_swarm import cli
from snmm_swarm.cli import SUBCOMMANDS, main
from snmm_swarm.output import check_output_dir, check_output_file, write_atomic, write_json

ROOT = Path(__file__).resolve().parents[1]

#: The library function that does each subcommand's work: none may be called on a bad argument.
WORK = {
    "plan": [("snmm_swarm.plan", "make_forest"), ("snmm_swarm.plan", "plan")],
    "evaluate": [("snmm_swarm.evaluate", "evaluate")],
    "benchmark": [("snmm_swarm.benchmark", "run_suite"), ("snmm_swarm.benchmark", "check_policy")],
    "train": [("snmm_swarm.train", "train")],
    "experiment-a": [("snmm_swarm.experiments.experiment_a", "run_experiment")],
    "table-i": [("snmm_swarm.experiments.table_i", "run_cell")],
    "ablation": [("snmm_swarm.experiments.ablation", "run_variants")],
    "paper-controller-sweep": [("snmm_swarm.experiments.paper_controller_sweep", "run_sweep")],
    "repulsion-sweep": [("snmm_swarm.experiments.repulsion_sweep", "run_sweep")],
    "vlsr": [("snmm_swarm.experiments.vlsr", "run_swarm")],
    "demo": [
        ("snmm_swarm.experiments.experiment_a", "run_experiment"),
        ("snmm_swarm.experiments.table_i", "run_cell"),
    ],
    "convert-policy": [("snmm_swarm.convert_policy", "convert_policy")],
}

as_root = os.geteuid() == 0 if hasattr(os, "geteuid") else False
writable_anyway = pytest.mark.skipif(as_root, reason="root writes into read-only directories")

#: (subcommand, arguments, the argument the message names, the value it quotes). In the
#: arguments, FILE is an existing regular file, DIR an existing directory and RO a read-only
#: directory.
BAD = [
    ("plan", ["--forest", "random--1"], "--forest", "random--1"),
    ("plan", ["--resolution", "inf"], "--resolution", "inf"),
    ("plan", ["--resolution", "nan"], "--resolution", "nan"),
    ("plan", ["--dpi", "0"], "--dpi", "0"),
    ("plan", ["--max-steps", "1.5"], "--max-steps", "1.5"),
    ("plan", ["--forest", "forest-iii"], "--forest", "forest-iii"),
    ("plan", ["--planner", "rrt"], "--planner", "rrt"),
    ("plan", ["--json", "FILE/plan.json"], "--json", "FILE"),
    ("plan", ["--figure", "DIR"], "--figure", "DIR"),
    ("plan", ["--figure", "DIR/plan.txt"], "--figure", "plan.txt"),
    pytest.param("plan", ["--json", "RO/plan.json"], "--json", "RO", marks=writable_anyway),
    ("evaluate", ["--seed", "-1"], "--seed", "-1"),
    ("evaluate", ["--episodes", "0"], "--episodes", "0"),
    ("evaluate", ["--n-agents", "1.5"], "--n-agents", "1.5"),
    ("evaluate", ["--max-steps", "true"], "--max-steps", "true"),
    ("evaluate", ["--forest", "nowhere"], "--forest", "nowhere"),
    ("evaluate", ["--forest", "missing.json"], "--forest", "missing.json"),
    ("evaluate", ["--reference", "rrt"], "--reference", "rrt"),
    ("evaluate", ["--policy", "missing.zip"], "--policy", "missing.zip"),
    ("evaluate", ["--json", "FILE/rows.json"], "--json", "FILE"),
    ("evaluate", ["--json", "DIR"], "--json", "DIR"),
    ("evaluate", ["--gif", "DIR/episode.png"], "--gif", "episode.png"),
    pytest.param("evaluate", ["--gif", "RO/e.gif"], "--gif", "RO", marks=writable_anyway),
    ("benchmark", ["--policy", "missing.zip"], "--policy", "missing.zip"),
    ("convert-policy", ["FILE", "DIR", "--trust-pickle"], "OUT", "DIR"),
    ("convert-policy", ["FILE", "FILE/out.zip"], "OUT", "FILE"),
    ("benchmark", ["--n-agents", "0"], "--n-agents", "0"),
    ("benchmark", ["--workers", "1.5"], "--workers", "1.5"),
    ("benchmark", ["--json", "DIR"], "--json", "DIR"),
    pytest.param("benchmark", ["--json", "RO/b.json"], "--json", "RO", marks=writable_anyway),
    ("train", ["--n-agents", "0"], "--n-agents", "0"),
    ("train", ["--learning-rate", "nan"], "--learning-rate", "nan"),
    ("train", ["--gamma", "1.5"], "--gamma", "1.5"),
    ("train", ["--checkpoint-every", "-1"], "--checkpoint-every", "-1"),
    ("train", ["--batch-size", "99", "--n-agents", "2", "--n-steps", "4"], "--batch-size", "99"),
    ("train", ["--forest", "nowhere"], "--forest", "nowhere"),
    ("train", ["--reference", "rrt"], "--reference", "rrt"),
    ("train", ["--out", "DIR"], "--out", "DIR"),
    ("train", ["--figure", "FILE/curve.png"], "--figure", "FILE"),
    ("train", ["--out", "DIR/a.zip", "--checkpoint-every", "1"], "--out", "a.curve.json"),
    pytest.param(
        "train", ["--curve-json", "RO/c.json"], "--curve-json", "RO", marks=writable_anyway
    ),
    ("experiment-a", ["--seed", "-1"], "--seed", "-1"),
    ("experiment-a", ["--max-components", "0"], "--max-components", "0"),
    ("experiment-a", ["--dpi", "1.5"], "--dpi", "1.5"),
    ("experiment-a", ["--json", "FILE/a.json"], "--json", "FILE"),
    ("experiment-a", ["--figure", "DIR"], "--figure", "DIR"),
    ("table-i", ["--n-agents", "1"], "--n-agents", "1"),
    ("table-i", ["--seed", "x"], "--seed", "x"),
    ("table-i", ["--figures", "FILE"], "--figures", "FILE"),
    ("table-i", ["--figures", "FILE/sub"], "--figures", "FILE"),
    ("table-i", ["--json", "DIR"], "--json", "DIR"),
    pytest.param("table-i", ["--figures", "RO/figs"], "--figures", "RO", marks=writable_anyway),
    ("ablation", ["--n-agents", "0"], "--n-agents", "0"),
    ("ablation", ["--max-steps", "0"], "--max-steps", "0"),
    ("ablation", ["--forest", "random-x"], "--forest", "random-x"),
    ("ablation", ["--reference", "rrt"], "--reference", "rrt"),
    ("ablation", ["--json", "FILE/a.json"], "--json", "FILE"),
    ("ablation", ["--figure", "DIR"], "--figure", "DIR"),
    ("paper-controller-sweep", ["--bandwidths", "1", "0"], "--bandwidths", "0"),
    ("paper-controller-sweep", ["--speeds", "1.5"], "--speeds", "1.5"),
    ("paper-controller-sweep", ["--gains", "-1"], "--gains", "-1"),
    ("paper-controller-sweep", ["--workers", "0"], "--workers", "0"),
    ("paper-controller-sweep", ["--json", "DIR"], "--json", "DIR"),
    ("repulsion-sweep", ["--gamma-sn", "nan"], "--gamma-sn", "nan"),
    ("repulsion-sweep", ["--eta", "2"], "--eta", "2"),
    ("repulsion-sweep", ["--forest", "nowhere"], "--forest", "nowhere"),
    ("repulsion-sweep", ["--figure", "DIR"], "--figure", "DIR"),
    ("vlsr", ["--n-agents", "1"], "--n-agents", "1"),
    ("vlsr", ["--frames", "0"], "--frames", "0"),
    ("vlsr", ["--forest-seed", "-1"], "--forest-seed", "-1"),
    ("vlsr", ["--gif", "DIR/run.png"], "--gif", "run.png"),
    ("vlsr", ["--figure", "FILE/f.png"], "--figure", "FILE"),
    ("vlsr", ["--json", "DIR"], "--json", "DIR"),
    ("demo", ["--results", "FILE"], "--results", "FILE"),
    ("demo", ["--results", "FILE/results"], "--results", "FILE"),
    ("demo", ["--results", "DIR", "--quick"], "--results", "experiment_a.json"),
    pytest.param("demo", ["--results", "RO/results"], "--results", "RO", marks=writable_anyway),
]


@pytest.fixture
def places(tmp_path):
    """FILE, DIR and RO for the table; DIR holds a directory where demo writes a file."""
    file = tmp_path / "a-file"
    file.write_text("not a directory")
    directory = tmp_path / "a-dir"
    (directory / "experiment_a.json").mkdir(parents=True)
    (directory / "a.curve.json").mkdir()
    readonly = tmp_path / "read-only"
    readonly.mkdir()
    readonly.chmod(0o555)
    yield {"FILE": str(file), "DIR": str(directory), "RO": str(readonly)}
    readonly.chmod(0o755)


@pytest.fixture
def no_work(monkeypatch):
    """Every subcommand's work function raises if called."""

    def refuse(*args, **kwargs):
        raise AssertionError("work started before the arguments were checked")

    for functions in WORK.values():
        for module, name in functions:
            monkeypatch.setattr(importlib.import_module(module), name, refuse)


def _fill(argv, places):
    out = []
    for arg in argv:
        for key, value in places.items():
            arg = re.sub(rf"^{key}(?=/|$)", value, arg)
        out.append(arg)
    return out


def test_the_table_covers_every_subcommand():
    covered = {case.values[0] if hasattr(case, "values") else case[0] for case in BAD}
    assert covered == set(SUBCOMMANDS) == set(WORK)


@pytest.mark.parametrize(("subcommand", "argv", "argument", "value"), BAD)
def test_a_bad_argument_is_one_line_and_status_2_before_any_work(
    subcommand, argv, argument, value, places, no_work, monkeypatch, tmp_path, capsys
):
    monkeypatch.chdir(tmp_path)  # the default outputs (results/...) are writable here
    status = main([subcommand, *_fill(argv, places)])
    captured = capsys.readouterr()
    assert status == 2
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    line = lines[0]
    assert line.startswith(f"snmm-swarm {subcommand}: error: ")
    assert argument in line
    assert places.get(value, value) in line


def test_a_library_error_after_parsing_is_one_line(monkeypatch, capsys):
    def fails(*args, **kwargs):
        raise ValueError("could not do it:\nfor two reasons")

    monkeypatch.setattr(
        importlib.import_module("snmm_swarm.experiments.experiment_a"), "run_experiment", fails
    )
    assert main(["experiment-a", "--quiet"]) == 2
    assert capsys.readouterr().err == (
        "snmm-swarm experiment-a: error: could not do it: for two reasons\n"
    )


def test_a_missing_or_unknown_subcommand_is_one_line(capsys):
    assert main([]) == 2
    assert main(["fly"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2
    assert lines[1].startswith("snmm-swarm: error: argument SUBCOMMAND: invalid choice: 'fly'")


@pytest.mark.parametrize("subcommand", list(SUBCOMMANDS))
def test_every_subcommand_has_help(subcommand, capsys):
    assert main([subcommand, "--help"]) == 0
    assert f"usage: snmm-swarm {subcommand}" in capsys.readouterr().out


def test_python_m_snmm_swarm_help():
    done = subprocess.run(
        [sys.executable, "-m", "snmm_swarm", "--help"], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    for name in SUBCOMMANDS:
        assert name in done.stdout


def test_the_console_script_evaluates_an_episode(tmp_path):
    script = Path(sys.executable).with_name("snmm-swarm")
    if not script.exists():
        script = shutil.which("snmm-swarm")
    if script is None:
        pytest.skip("the snmm-swarm console script is not installed")
    argv = [str(script), "evaluate", "--forest", "forest-ii", "--reference", "none"]
    argv += ["--policy", "baseline", "--episodes", "1", "--n-agents", "5", "--max-steps", "3"]
    argv += ["--json", "rows.json", "--quiet"]
    done = subprocess.run(argv, capture_output=True, text=True, cwd=tmp_path, check=False)
    assert done.returncode == 0, done.stderr
    assert "forest-ii" in done.stdout
    assert (tmp_path / "rows.json").read_text().startswith("[")


def test_check_output_file_accepts_a_new_nested_path_without_creating_it(tmp_path):
    path = tmp_path / "new" / "deeper" / "out.json"
    assert check_output_file(path) == path
    assert not (tmp_path / "new").exists()
    (tmp_path / "old.json").write_text("x")
    assert check_output_file(tmp_path / "old.json") == tmp_path / "old.json"
    assert check_output_dir(tmp_path / "figs" / "more") == tmp_path / "figs" / "more"
    assert check_output_dir(tmp_path) == tmp_path


def test_check_output_paths_refuse(tmp_path):
    file = tmp_path / "f"
    file.write_text("x")
    with pytest.raises(ValueError, match="is a directory"):
        check_output_file(tmp_path)
    with pytest.raises(ValueError, match="is not a directory"):
        check_output_file(file / "x.json")
    with pytest.raises(ValueError, match="is not a directory"):
        check_output_dir(file)
    with pytest.raises(ValueError, match="is not a directory"):
        check_output_dir(file / "sub")


def test_write_atomic_replaces_whole_files_only(tmp_path):
    path = tmp_path / "sub" / "rows.json"
    write_json(path, [1, 2])
    assert path.read_text() == "[\n 1,\n 2\n]\n"

    def half(tmp):
        tmp.write_text("[1,")
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError):
        write_atomic(path, half)
    assert path.read_text() == "[\n 1,\n 2\n]\n"  # the previous result is intact
    assert [p.name for p in path.parent.iterdir()] == ["rows.json"]  # no temporary left
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask


def test_no_sys_path_manipulation_in_the_repository():
    needle = "sys." + "path"
    offenders = [
        str(p.relative_to(ROOT))
        for folder in (
            "planners",
            "swarm_env",
            "agents",
            "snmm_swarm",
            "examples",
            "benchmarks",
            "tests",
        )
        for p in (ROOT / folder).rglob("*.py")
        if needle in p.read_text()
    ]
    assert offenders == []


def test_only_the_top_layer_imports_the_command_package():
    pattern = re.compile(r"^\s*(from|import)\s+snmm_swarm\b", re.M)
    offenders = [
        str(p.relative_to(ROOT))
        for folder in ("planners", "swarm_env", "agents")
        for p in (ROOT / folder).rglob("*.py")
        if pattern.search(p.read_text())
    ]
    assert offenders == []


def test_the_parser_lists_the_registries():
    from agents.evaluation import REFERENCES
    from planners import PLANNERS
    from swarm_env import FORESTS

    parser = cli.build_parser()
    plan = parser.subcommands["plan"]
    choices = {a.dest: a.choices for a in plan._actions if a.choices}
    assert list(choices["planner"]) == list(PLANNERS)
    assert "forest" not in choices  # any name swarm_env.make_forest reads
    assert all(plan.parse_args(["--forest", name]).forest == name for name in FORESTS)
    evaluate = parser.subcommands["evaluate"]
    assert next(a.choices for a in evaluate._actions if a.dest == "reference") == REFERENCES


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
def test_check_output_paths_refuse_a_directory_that_takes_no_files(capsys, no_work):
    """/proc passes ``os.access`` for root, yet no file can be created in it."""
    with pytest.raises(ValueError, match="is not writable"):
        check_output_file("/proc/rows.json")
    with pytest.raises(ValueError, match="is not writable"):
        check_output_dir("/proc/figures")
    assert main(["evaluate", "--json", "/proc/rows.json"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--json" in err and "/proc" in err
