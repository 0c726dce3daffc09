"""The leaderboard's options: the safety rate, ``--shield``, ``--torch-threads``, orca and hl."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.benchmark import BenchmarkSuite, SuiteLayout, run_suite, worker_pool
from agents.evaluation import make_env, run_episode
from agents.policies import make_policy, registered_policies, uses_torch
from agents.random_policy import RandomPolicy
from agents.torch_threads import torch_threads
from snmm_swarm.cli import main
from swarm_env import forest_v1
from swarm_env.shield import ShieldConfig

ONE = BenchmarkSuite("one", (SuiteLayout("forest-ii"),), episode_seeds=(4,))


def test_safety_rate_against_a_brute_force_count_of_per_step_contacts():
    def env():
        return make_env("forest-ii", "snmm-di", 80, 40, env_id="forest_v1")

    row, _ = run_episode(env(), "random", 11, verbose=False)
    # brute force: the same episode, step by step, each agent's contacts of each step
    e = env()
    observations, _ = e.reset(seed=11)
    policy = RandomPolicy(e, 11)
    touched = np.zeros(80, dtype=bool)
    before = {a: 0 for a in e.possible_agents}
    while e.agents:
        observations, _, _, _, infos = e.step(policy(observations))
        for i, a in enumerate(e.possible_agents):
            count = infos[a]["tree_contacts"] + infos[a]["agent_contacts"]
            touched[i] |= count > before[a]
            before[a] = count
    assert 0.0 < row["safety_rate"] < 1.0  # some agents touched, some never did
    assert row["safety_rate"] == np.count_nonzero(~touched) / 80


def test_orca_and_hl_are_registered_names_every_command_accepts():
    names = registered_policies()
    assert "orca" in names and "hl" in names
    assert not uses_torch("orca") and not uses_torch("baseline") and uses_torch("pretrained")
    pytest.importorskip("navground.core")
    from agents.navground_policy import NavgroundPolicy

    env = forest_v1.parallel_env(n_agents=4, forest="forest-ii", reference="snmm-di")
    for name, behavior in (("orca", "orca"), ("hl", "hl")):
        policy = make_policy(name, env, 0)
        assert isinstance(policy, NavgroundPolicy) and policy.config.behavior == behavior


def test_a_missing_navground_is_the_policy_s_one_line_error(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "navground", None)  # import navground fails
    env = forest_v1.parallel_env(n_agents=4, forest="forest-ii")
    with pytest.raises(ValueError, match=r"^the orca and hl policies need navground"):
        make_policy("orca", env, 0)


def test_the_suite_shielded_names_the_policy_and_changes_the_episode():
    kwargs = {"n_agents": 40, "workers": 1, "progress": False, "suite": ONE, "max_steps": 30}
    off = run_suite("random", **kwargs)
    on = run_suite("random", shield=ShieldConfig(), **kwargs)
    assert off[0]["policy"] == "random" and on[0]["policy"] == "random+shield"
    assert on[0]["tree_contacts"] + on[0]["agent_contacts"] < (
        off[0]["tree_contacts"] + off[0]["agent_contacts"]
    )
    with pytest.raises(ValueError, match="shield"):
        run_suite("random", shield=True, **kwargs)
    with pytest.raises(ValueError, match="torch_threads"):
        run_suite("random", torch_threads=0, **kwargs)


def _threads() -> int:
    import torch

    return torch.get_num_threads()


@pytest.mark.parametrize("requested", [None, 3])
def test_the_rule_is_applied_in_the_worker_processes(requested):
    with worker_pool("pretrained", 2, requested) as pool:
        seen = {pool.submit(_threads).result() for _ in range(4)}
    assert seen == {torch_threads(requested, workers=2)}


def test_the_commands_take_shield_and_torch_threads(monkeypatch, tmp_path, capsys):
    import snmm_swarm.benchmark as command

    seen = {}

    def tiny(policy, **kwargs):
        seen.update(kwargs)
        return run_suite(
            policy,
            n_agents=4,
            workers=1,
            progress=False,
            suite=ONE,
            max_steps=5,
            shield=kwargs["shield"],
        )

    monkeypatch.setattr(command, "run_suite", tiny)
    out = tmp_path / "bench.json"
    argv = ["benchmark", "--policy", "random", "--shield", "--torch-threads", "1"]
    assert main([*argv, "--json", str(out)]) == 0
    assert seen["shield"] == ShieldConfig() and seen["torch_threads"] == 1
    document = json.loads(out.read_text())
    assert document["policy"] == "random+shield" and document["torch_threads"] == 1
    assert document["shield"]["gain"] == ShieldConfig().gain
    assert "policy random+shield" in capsys.readouterr().out
    assert main(["benchmark", "--torch-threads", "0"]) == 2
    assert "--torch-threads" in capsys.readouterr().err
    rows = tmp_path / "rows.json"
    argv = ["evaluate", "--forest", "forest-ii", "--policy", "random", "--n-agents", "8"]
    assert main([*argv, "--max-steps", "3", "--shield", "--quiet", "--json", str(rows)]) == 0
    assert json.loads(rows.read_text())[0]["policy"] == "random+shield"
