"""Agent counts, network widths and rollouts are refused before any work: caps and memory.

Every command that takes ``--n-agents`` (or ``--net-arch``) refuses a count over the hard
cap while parsing and a run bigger than the available memory before it builds anything: one
line on stderr naming the argument, its value and the limit, exit status 2, and the
subcommand's ``command`` never called.
"""

import pytest

from snmm_swarm import limits
from snmm_swarm.cli import main

GIB = 1024**3
#: Subcommand -> what it needs besides --n-agents to get past parsing.
AGENT_COMMANDS = {
    "evaluate": [],
    "benchmark": [],
    "train": ["--n-steps", "1", "--batch-size", "1"],  # a rollout the size of the swarm
    "table-i": [],
    "ablation": [],
    "paper-controller-sweep": [],
    "vlsr": [],
}


@pytest.fixture
def machine(monkeypatch):
    """The machine has 4 GiB available (whatever this one has)."""
    monkeypatch.setattr(limits, "available_memory", lambda: 4 * GIB)


def _refusal(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"snmm-swarm {argv[0]}: error: argument ")
    assert len(err) < 300
    return err


@pytest.mark.parametrize("name", sorted(AGENT_COMMANDS))
def test_an_agent_count_over_the_cap_is_refused_while_parsing(name, never_run, capsys, tmp_path):
    argv = [name, *AGENT_COMMANDS[name], "--n-agents", "1000000000000"]
    err = _refusal(capsys, argv)
    assert "--n-agents: 1000000000000 agents exceed the limit of 1000000" in err
    assert "MAX_AGENTS" in err and never_run == []


@pytest.mark.parametrize("name", sorted(AGENT_COMMANDS))
def test_an_agent_count_over_the_memory_is_refused_before_any_work(
    name, never_run, machine, capsys
):
    # 300,000 agents need at least 300,000 x 16 KiB = 4.6 GiB: more than 4 GiB.
    err = _refusal(capsys, [name, *AGENT_COMMANDS[name], "--n-agents", "300000"])
    assert "argument --n-agents: 300000" in err and "would need at least" in err
    assert "4 GiB available" in err and never_run == []


def test_the_workers_multiply_the_estimate(never_run, machine, capsys):
    # 150,000 agents fit once (2.6 GiB), not in each of 2 worker processes (5.1 GiB)
    assert limits.agents_demand(150_000).nbytes < 4 * GIB
    err = _refusal(capsys, ["benchmark", "--n-agents", "150000", "--workers", "2"])
    assert "150000 x --workers 2 would need at least 5.08 GiB" in err
    err = _refusal(capsys, ["paper-controller-sweep", "--n-agents", "150000", "--workers", "3"])
    assert "150000 x --workers 3 would need at least 7.62 GiB" in err
    assert never_run == []


def test_train_refuses_a_width_over_the_cap_while_parsing(never_run, capsys):
    err = _refusal(capsys, ["train", "--net-arch", "10000000"])
    assert "argument --net-arch: width 10000000 exceeds the limit of 65536" in err
    err = _refusal(capsys, ["train", "--net-arch", ",".join(["8"] * 65)])
    assert "65 hidden layers exceed the limit of 64" in err
    assert never_run == []


@pytest.mark.parametrize("engine", [[], ["--engine", "rllib"]], ids=["sb3", "rllib"])
def test_train_refuses_a_network_the_memory_cannot_hold(engine, never_run, machine, capsys):
    # 2 x 30000^2 weights x 16 bytes = 26.8 GiB
    err = _refusal(capsys, ["train", *engine, "--net-arch", "30000,30000"])
    assert "argument --net-arch: 30000,30000 would need at least 27.4 GiB" in err
    assert "network 26.8 GiB" in err and never_run == []


@pytest.mark.parametrize("engine", [[], ["--engine", "rllib"]], ids=["sb3", "rllib"])
def test_train_multiplies_agents_by_env_copies(engine, never_run, machine, capsys):
    err = _refusal(capsys, ["train", *engine, "--n-agents", "600000", "--n-envs", "2"])
    assert "600000 x --n-envs 2 agents exceed the limit of 1000000" in err
    small = ["--n-steps", "1", "--batch-size", "1"]
    err = _refusal(capsys, ["train", *engine, *small, "--n-agents", "100000", "--n-envs", "3"])
    assert "argument --n-agents: 100000 x --n-envs 3 would need at least" in err
    assert never_run == []


def test_train_counts_the_rollout_and_the_minibatch(never_run, machine, capsys):
    # 10^5 steps x 2 x 10^3 agents x 60 bytes = 11.2 GiB of rollout
    argv = ["train", "--n-agents", "1000", "--n-envs", "2", "--n-steps", "100000"]
    err = _refusal(capsys, [*argv, "--batch-size", "64"])
    assert "argument --n-steps: 100000 x 2000 agents would need at least 11.5 GiB" in err
    assert "rollout 11.2 GiB" in err
    err = _refusal(capsys, argv)  # the default minibatch, a quarter of the rollout, is bigger
    assert "argument --batch-size: 50000000 rows (the default, a quarter of the rollout)" in err
    assert never_run == []


def test_rllib_env_runners_each_step_the_env_copies(never_run, machine, capsys):
    # 120,000 agents fit in one process (2.1 GiB), not in each of 2 env runners (4.18 GiB)
    argv = ["train", "--engine", "rllib", "--n-agents", "120000", "--num-env-runners", "2"]
    argv += ["--n-steps", "1", "--batch-size", "1"]
    err = _refusal(capsys, argv)
    assert "120000 x --n-envs 1 x --num-env-runners 2 would need at least 4.18 GiB" in err
    assert never_run == []


def test_network_parameters_count_stable_baselines3s_actor_critic():
    pytest.importorskip("stable_baselines3")
    import gymnasium
    import numpy as np
    from stable_baselines3.common.policies import ActorCriticPolicy

    for arch, n_inputs in (((64, 64), 29), ((7,), 7), ((5, 3, 2), 11)):
        obs = gymnasium.spaces.Box(-1.0, 1.0, (n_inputs,), np.float32)
        act = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
        policy = ActorCriticPolicy(
            obs, act, lambda _: 3e-4, net_arch={"pi": list(arch), "vf": list(arch)}
        )
        counted = sum(p.numel() for p in policy.parameters())
        assert limits.network_parameters(arch, n_inputs) == counted


def test_check_memory_sums_the_demands_and_names_the_largest():
    small = limits.Demand("--a", "1", 3 * GIB, "agents")
    large = limits.Demand("--b", "2", 5 * GIB, "network")
    limits.check_memory(small, available=3 * GIB)  # equal fits
    limits.check_memory(small, large, available=None)  # unknown here: only the caps
    with pytest.raises(ValueError) as info:
        limits.check_memory(small, large, available=7 * GIB)
    assert str(info.value) == (
        "argument --b: 2 would need at least 8 GiB of memory (agents 3 GiB, network 5 GiB), "
        "more than the 7 GiB available (snmm_swarm.limits' estimate)"
    )


def test_available_memory_reads_meminfo_and_a_cgroup_limit(tmp_path):
    meminfo = tmp_path / "meminfo"
    meminfo.write_text("MemTotal:       24681188 kB\nMemAvailable:    2048 kB\n")
    assert limits._meminfo_available(meminfo) == 2048 * 1024
    meminfo.write_text("MemTotal: 1 kB\n")
    assert limits._meminfo_available(meminfo) is None
    assert limits._meminfo_available(tmp_path / "missing") is None
    (tmp_path / "memory.max").write_text("max\n")
    assert limits._cgroup_available(tmp_path) is None
    (tmp_path / "memory.max").write_text("1000\n")
    (tmp_path / "memory.current").write_text("400\n")
    assert limits._cgroup_available(tmp_path) == 600
    assert limits.available_memory() is None or limits.available_memory() > 0


def test_pool_processes_is_what_the_pool_can_start():
    assert limits.pool_processes(1, 48) == 1
    assert limits.pool_processes(8, 1) == 1
    assert limits.pool_processes(100, 48) == 48
    assert limits.pool_processes(2, 48) == 2


def test_format_bytes():
    assert limits.format_bytes(512) == "512 B"
    assert limits.format_bytes(1536) == "1.5 KiB"
    assert limits.format_bytes(26.8 * GIB) == "26.8 GiB"


def test_benchmark_refuses_more_agents_than_the_start_holds_before_the_pool(monkeypatch, capsys):
    import agents.benchmark as benchmark

    def no_pool(*args, **kwargs):
        raise AssertionError("the pool started")

    monkeypatch.setattr(benchmark, "worker_pool", no_pool)
    assert main(["benchmark", "--n-agents", "5000", "--workers", "2", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "could not place 5000 agents" in err and "at most 2937 agents" in err


def test_experiment_a_fits_no_more_components_than_samples(never_run, capsys):
    err = _refusal(capsys, ["experiment-a", "--max-components", "1000000"])
    assert "argument --max-components: must be an integer >= 1 and <= 300; got 1000000" in err
    assert never_run == []
