"""snmm-swarm train --residual and --cost-limit: the policy file, evaluation, refusals."""

import json
import zipfile

import pytest

from snmm_swarm.cli import main
from snmm_swarm.lagrangian import LagrangianReward
from snmm_swarm.train import train
from snmm_swarm.train_settings import EnvSettings, PPOSettings

pytest.importorskip("stable_baselines3")

SMALL = ["--n-agents", "12", "--max-steps", "20", "--n-steps", "16", "--forest", "forest-ii"]


def _manifest(path):
    with zipfile.ZipFile(path) as z:
        return json.loads(z.read("manifest.json"))


def test_train_residual_writes_a_residual_policy_file_that_evaluate_runs(tmp_path, capsys):
    out = tmp_path / "r.zip"
    argv = ["train", "--residual", "--max-correction", "0.3", "--timesteps", "384", *SMALL]
    assert main([*argv, "--out", str(out), "--figure", str(tmp_path / "r.png"), "--quiet"]) == 0
    manifest = _manifest(out)
    assert manifest["env_id"] == "forest_residual_v1"
    assert manifest["policy"]["class"] == "ResidualActorCriticPolicy"
    assert manifest["policy"]["command_index"] == 29
    assert manifest["policy"]["max_correction"] == 0.3
    assert "--residual" in manifest["command"]
    capsys.readouterr()
    argv = ["evaluate", "--policy", str(out), "--forest", "forest-ii", "--n-agents", "12"]
    assert main([*argv, "--max-steps", "5", "--quiet"]) == 0  # no --env: the recorded one
    assert "forest-ii" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--residual", "--env", "forest_v0"], "--residual observes the paper's command"),
        (["--residual", "--engine", "rllib"], "argument --residual: only with --engine sb3"),
        (["--cost-limit", "-1"], "argument --cost-limit"),
        (["--max-correction", "0"], "argument --max-correction"),
    ],
)
def test_bad_residual_or_cost_options_are_one_line(extra, message, tmp_path, capsys):
    out = ["--out", str(tmp_path / "x.zip"), "--figure", str(tmp_path / "x.png")]
    assert main(["train", "--timesteps", "64", *SMALL, *out, *extra, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_a_cost_limit_trains_on_the_lagrangian_reward(tmp_path):
    env = EnvSettings(n_agents=40, forest="forest-ii", max_steps=16)
    ppo = PPOSettings(n_steps=16, n_epochs=1, cost_limit=0.0)
    model, _, _ = train(
        env, ppo, timesteps=1280, out=tmp_path / "c.zip", progress=False, announce=False
    )
    shaped = model.get_env()
    assert isinstance(shaped, LagrangianReward)
    # 40 agents packed at the start touch each other: a limit of 0 raises the multiplier.
    assert shaped.multiplier.value > 0.0
