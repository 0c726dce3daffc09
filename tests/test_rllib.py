"""RLlib training on Ray (issue 11): the env registration, checkpoints, the command, loading.

The tests that start Ray are ``slow`` (``.ci/run`` runs them in their own step, after
installing the distributed extra); every test that needs Ray skips without it.
"""

import json

import numpy as np
import pytest

from snmm_swarm.cli import main
from snmm_swarm.rllib_checkpoints import check_checkpoint_target, replace_directory

NEEDS_RAY = "needs the distributed extra (ray[rllib]): pip install 'snmm-swarm[distributed]'"


# -- checkpoint directories (no Ray needed) --------------------------------------------------


@pytest.mark.parametrize("exchange", [True, False])
def test_a_checkpoint_directory_is_swapped_in_whole(tmp_path, exchange):
    target = tmp_path / "ck"

    def write(name):
        def fill(tmp):
            (tmp / name).write_text(name)
            (tmp / "sub").mkdir()
            (tmp / "sub" / "state.pkl").write_bytes(b"x" * 10)

        return fill

    replace_directory(target, write("first"), exchange=exchange)
    replace_directory(target, write("second"), exchange=exchange)
    assert sorted(p.name for p in target.iterdir()) == ["second", "sub"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck"]  # nothing left beside it

    def broken(tmp):
        (tmp / "half").write_text("half")
        raise RuntimeError("killed half-way")

    with pytest.raises(RuntimeError):
        replace_directory(target, broken, exchange=exchange)
    assert (target / "second").read_text() == "second"  # untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck"]


def test_the_checkpoint_target_is_checked_before_it_is_replaced(tmp_path):
    assert check_checkpoint_target(tmp_path / "new") == tmp_path / "new"
    (tmp_path / "empty").mkdir()
    check_checkpoint_target(tmp_path / "empty")
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="is a file"):
        check_checkpoint_target(tmp_path / "file")
    work = tmp_path / "work"
    work.mkdir()
    (work / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="holds no RLlib checkpoint"):
        check_checkpoint_target(work)
    ck = tmp_path / "ck"
    ck.mkdir()
    (ck / "rllib_checkpoint.json").write_text("{}")
    check_checkpoint_target(ck)  # an earlier checkpoint: replaced


@pytest.mark.parametrize(
    ("arguments", "names"),
    [
        (["--engine", "rllib", "--normalize"], "--normalize"),
        (["--engine", "rllib", "--tensorboard", "tb"], "--tensorboard"),
        (["--engine", "rllib", "--resume", "x.zip"], "--resume"),
        (["--num-env-runners", "2"], "--num-env-runners"),
        (["--address", "127.0.0.1:6379"], "--address"),
        (["--engine", "rllib", "--out", "WORK"], "--out"),
        (["--engine", "rllib", "--out", "FILE"], "--out"),
        (["--engine", "rllib", "--num-env-runners", "-1"], "--num-env-runners"),
        (["--engine", "rllib", "--address", " "], "--address"),
        (["--engine", "spark"], "--engine"),
        # copy j of runner w first resets with seed + w * n_envs + j: 2 runners x 2 copies
        (["--engine", "rllib", "--seed", str(10**9 - 5), "--n-envs", "2"], None),
        (
            [
                "--engine",
                "rllib",
                "--seed",
                str(10**9 - 5),
                "--n-envs",
                "2",
                "--num-env-runners",
                "2",
            ],
            "--seed",
        ),
    ],
)
def test_engine_options_are_checked_before_any_work(
    tmp_path, monkeypatch, capsys, arguments, names
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "WORK").mkdir()
    (tmp_path / "WORK" / "notes.txt").write_text("mine")
    (tmp_path / "FILE").write_text("x")
    if names is None:  # the largest seed fits: only the missing work stops it
        from snmm_swarm import train_arguments, train_rllib

        monkeypatch.setattr(train_rllib, "command", lambda **kw: kw)
        monkeypatch.setattr(train_arguments, "require_distributed_extra", lambda: None)
        assert main(["train", *arguments, "--quiet"]) == 0
        return
    assert main(["train", *arguments, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and names in err and "Traceback" not in err


# -- the env RLlib samples from (needs Ray, no cluster) --------------------------------------


def test_the_env_creator_builds_by_registered_id_and_names_them_for_another():
    pytest.importorskip("ray.rllib", reason=NEEDS_RAY)
    from swarm_env.rllib_env import ENV_KEY, make_env

    env = make_env({ENV_KEY: "forest_v0", "n_agents": 3, "forest": "forest-i"})
    assert env.par_env.metadata["name"] == "forest_v0"
    with pytest.raises(ValueError, match=r"unknown env id 'forest_v7'; registered: \[.*forest_v0"):
        make_env({ENV_KEY: "forest_v7", "n_agents": 3})


def test_the_registered_env_is_forest_v1_with_distinct_first_seeds():
    pytest.importorskip("ray.rllib", reason=NEEDS_RAY)
    from ray.rllib.env.env_context import EnvContext
    from ray.rllib.env.multi_agent_env import MultiAgentEnv

    from swarm_env import forest_v1
    from swarm_env.rllib_env import COPIES_KEY, ENV_KEY, make_env

    kwargs = {"n_agents": 4, "forest": "random", "reference": None, "max_steps": 6}
    config = EnvContext({ENV_KEY: "forest_v1", COPIES_KEY: 3, **kwargs}, worker_index=2)
    env = make_env(config)
    assert isinstance(env, MultiAgentEnv)
    assert env.par_env.world is None  # built without a throw-away reset
    reference = forest_v1.parallel_env(**kwargs)
    # runner 2, copy 1: RLlib passes seed + 2 + 1; the env resets with seed + 2 * 3 + 1
    obs, _ = env.reset(seed=100 + 2 + 1)
    expected, _ = reference.reset(seed=100 + 2 * 3 + 1)
    assert env.par_env.forest.name == reference.forest.name
    assert all(np.array_equal(obs[a], expected[a]) for a in reference.agents)
    assert env.get_observation_space("agent_0") == reference.observation_space("agent_0")
    actions = {a: np.array([1.0, 0.0], np.float32) for a in env.agents}
    for t in range(1, 7):
        obs, rewards, terminated, truncated, _ = env.step(actions)
        ref = reference.step(actions)
        assert all(np.array_equal(obs[a], ref[0][a]) for a in ref[0])
        assert rewards == ref[1]
        assert terminated["__all__"] == any(ref[2].values())
        assert truncated["__all__"] == (t == 6 and not any(ref[2].values()))
        if terminated["__all__"] or truncated["__all__"]:
            break
    assert env.agents == []
    env.reset()  # no seed: the next layout from the env's own generator
    assert env.agents == reference.possible_agents


# -- training, checkpoint, loading (a local Ray of 2 CPUs) -----------------------------------


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray", reason=NEEDS_RAY)
    pytest.importorskip("ray.rllib", reason=NEEDS_RAY)
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def _train(out, tmp_path, timesteps, *extra):
    argv = ["train", "--engine", "rllib", "--num-env-runners", "1", "--n-agents", "4"]
    argv += ["--max-steps", "10", "--n-steps", "10", "--n-epochs", "2", "--net-arch", "16,16"]
    argv += ["--timesteps", str(timesteps), "--out", str(out)]
    argv += ["--figure", str(tmp_path / "curve.png"), "--quiet", *extra]
    return main(argv)


@pytest.mark.slow
def test_one_rllib_iteration_trains_saves_and_loads_into_the_batched_policy(local_ray, tmp_path):
    from ray.rllib.algorithms.algorithm import Algorithm

    from agents import load_policy
    from agents.benchmark import SUITE, BenchmarkSuite, run_suite
    from agents.rllib_policy import MARKER, RLlibPolicy, is_rllib_checkpoint
    from swarm_env import forest_v1

    out = tmp_path / "runs" / "ck"
    assert _train(out, tmp_path, 40) == 0  # one iteration: 10 steps x 4 agents x 1 runner
    assert is_rllib_checkpoint(out)
    log = [
        json.loads(line) for line in (tmp_path / "runs" / "ck.log.jsonl").read_text().splitlines()
    ]
    assert len(log) == 1 and log[0]["agent_steps"] >= 40 and log[0]["episodes"] >= 4
    marker = json.loads((out / MARKER).read_text())
    assert marker["module_id"] == "shared" and marker["agent_steps"] == log[0]["agent_steps"]

    env = forest_v1.parallel_env(n_agents=7, forest="forest-i", max_steps=5)  # any swarm size
    policy = load_policy(out, env, trust_pickle=True)
    assert isinstance(policy, RLlibPolicy)
    observations, _ = env.reset(seed=0)
    actions = policy(observations)
    A = np.stack([actions[a] for a in env.agents])
    assert list(actions) == env.agents and A.shape == (7, 2) and A.dtype == np.float32
    assert np.all(np.abs(A) <= 1) and np.array_equal(
        A, np.stack(list(policy(observations).values()))
    )

    # Independently: the trained Algorithm restored by RLlib, its module's Gaussian mean.
    import torch

    algo = Algorithm.from_checkpoint(str(out))
    try:
        module = algo.get_module("shared")
        batch = torch.from_numpy(np.stack([observations[a] for a in env.agents]))
        with torch.no_grad():
            inputs = module.forward_inference({"obs": batch})["action_dist_inputs"].numpy()
    finally:
        algo.stop()
    assert np.allclose(A, np.clip(inputs[:, :2], -1, 1), atol=1e-6)

    while env.agents:  # it acts in the env to the end of an episode
        observations, *_ = env.step(policy(observations))
    assert env.t == 5

    # ... and the benchmark harness judges it like any policy file.
    tiny = BenchmarkSuite(
        name="tiny", layouts=SUITE.layouts[:1], episode_seeds=(SUITE.episode_seeds[0],)
    )
    rows = run_suite(
        str(out), n_agents=5, workers=1, progress=False, suite=tiny, max_steps=4, trust_pickle=True
    )
    assert rows[0]["policy"] == str(out) and rows[0]["episode_steps"] == 4

    # A second run to the same --out replaces the checkpoint, whole, at every iteration.
    assert _train(out, tmp_path, 80, "--checkpoint-every", "1") == 0
    marker = json.loads((out / MARKER).read_text())
    assert marker["agent_steps"] >= 80
    assert sorted(p.name for p in out.parent.iterdir()) == [
        "ck",
        "ck.curve.json",
        "ck.log.jsonl",
    ]
