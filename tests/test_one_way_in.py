"""One way in: every command builds its env by id, takes --env and --trust-pickle alike.

The subcommand modules own their arguments (``add_arguments``, ``run``); envs are built by
``swarm_env.make`` only; a trained policy is evaluated in the env it records, and refused
in another one in one line naming both ids.
"""

import ast
import json
import re
from pathlib import Path

import numpy as np
import pytest

import swarm_env
from snmm_swarm import cli
from snmm_swarm.cli import SUBCOMMANDS, main

ROOT = Path(__file__).resolve().parents[1]

#: The subcommands whose work builds an env (the benchmark's suite fixes its own env).
ENV_COMMANDS = ("evaluate", "train", "table-i", "ablation", "paper-controller-sweep", "vlsr")
#: The subcommands that load a policy or a checkpoint.
LOADING_COMMANDS = ("evaluate", "benchmark", "train")

#: A tiny training run on forest_v0 (4 agents x 16 steps a rollout, two rollouts).
TRAIN_V0 = ["--env", "forest_v0", "--forest", "forest-i", "--reference", "none"]
TRAIN_TINY = ["--n-agents", "4", "--n-steps", "16", "--max-steps", "24", "--timesteps", "128"]
EVAL_TINY = ["--forest", "forest-i", "--reference", "none", "--n-agents", "4"]
EVAL_TINY += ["--max-steps", "5", "--quiet"]


def _option(name, subcommand):
    parser = cli.build_parser().subcommands[subcommand]
    return next((a for a in parser._actions if a.dest == name), None)


def test_every_subcommand_module_owns_its_arguments_and_cli_only_dispatches():
    from importlib import import_module

    for module_name in SUBCOMMANDS.values():
        module = import_module(module_name)
        assert callable(module.add_arguments) and callable(module.run), module_name
        assert {"add_arguments", "run"} <= set(module.__all__), module_name
    source = (ROOT / "snmm_swarm" / "cli.py").read_text()
    # no subcommand's option is written in the dispatcher, only the program's --version
    assert re.findall(r"add_argument\((\"[^\"]+\")", source) == ['"--version"']


@pytest.mark.parametrize("subcommand", ENV_COMMANDS)
def test_env_takes_the_registered_ids(subcommand, capsys):
    action = _option("env", subcommand)
    assert action is not None
    assert tuple(action.choices) == swarm_env.registered_envs()
    assert main([subcommand, "--env", "forest_v9"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1
    assert "argument --env: invalid choice: 'forest_v9'" in lines[0]
    assert all(env_id in lines[0] for env_id in swarm_env.registered_envs())


@pytest.mark.parametrize("subcommand", LOADING_COMMANDS)
def test_trust_pickle_is_one_shared_flag(subcommand):
    action = _option("trust_pickle", subcommand)
    assert action is not None and action.default is False
    assert action.option_strings == ["--trust-pickle"]
    reference = _option("trust_pickle", "evaluate")
    assert action.help == reference.help


def test_evaluate_passes_trust_pickle_and_the_policys_env_to_the_loader(
    tmp_path, monkeypatch, capsys
):
    import agents
    from snmm_swarm import evaluate

    policy = tmp_path / "policy.zip"
    policy.write_bytes(b"stands for a policy file")
    monkeypatch.setattr(agents, "policy_env_id", lambda name: "forest_v1", raising=False)

    def loader(name, env, seed=None, *, trust_pickle=False):
        raise ValueError(f"loader saw {env.metadata['name']} trust_pickle={trust_pickle}")

    monkeypatch.setattr(evaluate, "make_policy", loader)
    argv = ["evaluate", *EVAL_TINY, "--policy", str(policy)]
    assert main(argv) == 2
    assert main([*argv, "--trust-pickle"]) == 2
    assert main([*argv, "--env", "forest_v0"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].endswith("loader saw forest_v1 trust_pickle=False")
    assert lines[1].endswith("loader saw forest_v1 trust_pickle=True")
    assert lines[2].endswith("loader saw forest_v0 trust_pickle=False")


def test_evaluate_without_a_recorded_env_builds_forest_v0(monkeypatch):
    import agents
    from snmm_swarm.evaluate import env_for

    monkeypatch.setattr(agents, "policy_env_id", lambda name: None, raising=False)
    assert env_for("baseline") == "forest_v0"
    monkeypatch.setattr(agents, "policy_env_id", lambda name: "forest_v1", raising=False)
    assert env_for("anything") == "forest_v1"


def test_benchmark_and_train_pass_trust_pickle_on(tmp_path, monkeypatch, capsys):
    from snmm_swarm import benchmark, train

    def check(policy, n_agents=300, *, trust_pickle=False):
        raise ValueError(f"check saw trust_pickle={trust_pickle}")

    monkeypatch.setattr(benchmark, "check_policy", check)
    policy = tmp_path / "policy.zip"
    policy.write_bytes(b"stands for a policy file")
    assert main(["benchmark", "--policy", str(policy), "--trust-pickle", "--quiet"]) == 2

    def fake_train(env, ppo, **options):
        raise ValueError(f"train saw trust_pickle={options['trust_pickle']} on {env.env}")

    monkeypatch.setattr(train, "train", fake_train)
    monkeypatch.chdir(tmp_path)
    argv = ["train", *TRAIN_V0, "--resume", str(policy), "--trust-pickle", "--quiet"]
    assert main(argv) == 2
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].endswith("check saw trust_pickle=True")
    assert lines[1].endswith("train saw trust_pickle=True on forest_v0")


def test_train_with_rllib_refuses_trust_pickle(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["train", "--engine", "rllib", "--trust-pickle", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--trust-pickle: only with --engine sb3" in err


def test_no_env_is_chosen_by_module_name_in_the_commands():
    pattern = re.compile(r"import_module\(|forest_v[0-9]\.(parallel_env|env)\(|ForestEnv(V1)?\(")
    offenders = [
        str(p.relative_to(ROOT))
        for folder in ("snmm_swarm", "examples")
        for p in (ROOT / folder).rglob("*.py")
        if p.name != "cli.py" and pattern.search(p.read_text())
    ]
    assert offenders == []
    for path in ("agents/evaluation.py", "swarm_env/rllib_env.py", "swarm_env/vec_env.py"):
        assert not pattern.search((ROOT / path).read_text()), path


def _imports(path):
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


def test_the_training_modules_import_one_way():
    """train -> train_rllib (lazily), both -> train_settings; never back."""
    folder = ROOT / "snmm_swarm"
    assert "snmm_swarm.train" not in _imports(folder / "train_rllib.py")
    for name in ("train_settings.py", "train_arguments.py"):
        imports = _imports(folder / name)
        assert not {"snmm_swarm.train", "snmm_swarm.train_rllib"} & imports, name


def test_env_config_is_json_and_builds_the_env_the_options_name():
    from snmm_swarm.train_settings import EnvSettings, env_kwargs

    settings = EnvSettings(
        env="forest_v0",
        forest="random-3",
        reference="none",
        n_agents=5,
        max_steps=7,
        tree_contact_penalty=0.25,
        clearance_penalty=0.5,
    )
    config = settings.env_config()
    assert json.loads(json.dumps(config)) == config
    env = swarm_env.make("forest_v0", **env_kwargs(settings))
    # The same env, its arguments written out by hand.
    by_hand = swarm_env.make(
        "forest_v0",
        n_agents=5,
        forest=swarm_env.make_forest("random-3"),
        reference=None,
        max_steps=7,
        reward_weights=swarm_env.RewardWeights(
            tree_contact=0.25, agent_contact=0.1, clearance=0.5, clearance_margin=0.1
        ),
    )
    assert env.config.reward_weights == by_hand.config.reward_weights
    assert (env.config.n_agents, env.config.max_steps) == (5, 7)
    a, _ = env.reset_arrays(seed=4)
    b, _ = by_hand.reset_arrays(seed=4)
    assert np.array_equal(a, b)


# -- train, then evaluate its output (needs the policy file format of helper policyfile) --


def _train(out, env_id):
    argv = ["train", "--env", env_id, "--forest", "forest-i", "--reference", "none"]
    return main([*argv, *TRAIN_TINY, "--out", str(out), "--quiet"])


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    pytest.importorskip("stable_baselines3")
    folder = tmp_path_factory.mktemp("trained")
    paths = {}
    for env_id in ("forest_v0", "forest_v1"):
        paths[env_id] = folder / f"{env_id}.zip"
        assert _train(paths[env_id], env_id) == 0
    return paths


@pytest.mark.parametrize("env_id", ["forest_v0", "forest_v1"])
def test_evaluate_runs_the_output_of_train_with_no_extra_flag(trained, env_id, tmp_path):
    rows = tmp_path / "rows.json"
    policy = str(trained[env_id])
    assert main(["evaluate", *EVAL_TINY, "--policy", policy, "--json", str(rows)]) == 0
    (row,) = json.loads(rows.read_text())
    assert row["policy"] == policy and row["episode_steps"] == 5


@pytest.mark.parametrize(
    ("trained_on", "other"), [("forest_v0", "forest_v1"), ("forest_v1", "forest_v0")]
)
def test_a_policy_is_refused_in_another_env_version_in_one_line(trained, trained_on, other, capsys):
    policy = str(trained[trained_on])
    assert main(["evaluate", *EVAL_TINY, "--policy", policy, "--env", other]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert trained_on in err and other in err
