"""forest_residual_v1 and the residual policy: the paper's command observed, then acted on."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import agents
import swarm_env
from agents import PotentialFieldPolicy, ResidualActorCriticPolicy, load_policy
from agents.residual_env import ENV_ID, PaperCommandObservation
from snmm_swarm.checkpoints import load_checkpoint, save_checkpoint
from swarm_env.vec_env import make_vec_env

pytest.importorskip("stable_baselines3")


def _env(**kwargs):
    return swarm_env.make(ENV_ID, n_agents=12, forest="forest-ii", **kwargs)


def test_the_observation_ends_with_the_paper_command_bit_for_bit():
    env = _env()
    base = swarm_env.make("forest_v1", n_agents=12, forest="forest-ii")
    obs, _ = env.reset_arrays(seed=0)
    base_obs, _ = base.reset_arrays(seed=0)
    paper = PotentialFieldPolicy(env)
    for _ in range(15):
        np.testing.assert_array_equal(obs[:, :-2], base_obs)
        commands = paper.act_arrays()
        np.testing.assert_array_equal(obs[:, -2:], commands)
        obs, *_ = env.step_arrays(commands)
        base_obs, *_ = base.step_arrays(commands)
    assert env.observation_space("agent_0").shape == (31,)
    assert PaperCommandObservation().command_index(env) == 29


def test_under_sensing_noise_the_observed_command_is_the_paper_command_at_each_observation():
    """Each step's command columns are the paper's controller's at that observation's noisy
    positions: a policy built afresh on the env gives them (not the reset's positions)."""
    from swarm_env.disturbances import SensingNoiseConfig

    env = _env(sensing_noise=SensingNoiseConfig(0.1))
    obs, _ = env.reset_arrays(seed=1)
    for _ in range(12):
        np.testing.assert_array_equal(obs[:, -2:], PotentialFieldPolicy(env).act_arrays())
        obs, *_ = env.step_arrays(obs[:, -2:])
    assert np.abs(env.observed().positions - env.positions).max() > 0.05


def test_it_passes_pettingzoos_parallel_api_test():
    parallel_api_test(_env(max_steps=20), num_cycles=20)


def _residual_model(vec, **kwargs):
    from stable_baselines3 import PPO

    index = PaperCommandObservation().command_index(vec.envs[0])
    return PPO(
        ResidualActorCriticPolicy,
        vec,
        n_steps=16,
        batch_size=48,
        seed=0,
        device="cpu",
        policy_kwargs={"command_index": index, "max_correction": 0.5},
        **kwargs,
    )


def test_the_untrained_residual_policy_is_the_paper_controller_exactly(tmp_path):
    vec = make_vec_env(ENV_ID, 1, n_agents=12, forest="forest-ii")
    model = _residual_model(vec)
    env = _env()
    obs, _ = env.reset_arrays(seed=3)
    paper = PotentialFieldPolicy(env)
    for _ in range(10):
        actions, _ = model.predict(obs, deterministic=True)
        np.testing.assert_array_equal(actions, paper.act_arrays())
        obs, *_ = env.step_arrays(actions)
    # ... and so is the policy file written from it, which loads with no unpickling.
    path = save_checkpoint(model, tmp_path / "residual.zip", manifest={"env_id": ENV_ID})
    policy = load_policy(path, env)
    obs, _ = env.reset_arrays(seed=4)
    dicts = policy({f"agent_{i}": row for i, row in enumerate(obs)})
    np.testing.assert_array_equal(np.stack(list(dicts.values())), paper.act_arrays())
    assert agents.policy_env_id(str(path)) == ENV_ID
    with pytest.raises(ValueError, match=r"forest_residual_v1 \(31 observations\).*forest_v1"):
        load_policy(path, swarm_env.make("forest_v1", n_agents=12, forest="forest-ii"))


def test_a_residual_checkpoint_resumes_as_a_residual_policy(tmp_path):
    vec = make_vec_env(ENV_ID, 1, n_agents=12, forest="forest-ii")
    model = _residual_model(vec)
    model.learn(48)
    path = save_checkpoint(model, tmp_path / "r.zip", manifest={"env_id": ENV_ID})
    again, _ = load_checkpoint(
        path, make_vec_env(ENV_ID, 1, n_agents=12, forest="forest-ii"), normalize=False
    )
    assert isinstance(again.policy, ResidualActorCriticPolicy)
    assert again.policy.command_index == model.policy.command_index
    obs = np.random.default_rng(0).uniform(-1, 1, (20, 31)).astype(np.float32)
    np.testing.assert_array_equal(
        again.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )


def test_the_benchmark_runs_a_residual_policy_in_its_own_variant_of_the_suite_env(tmp_path):
    from agents.benchmark import SUITE, BenchmarkSuite, run_suite, suite_env

    vec = make_vec_env(ENV_ID, 1, n_agents=12, forest="forest-ii")
    path = save_checkpoint(_residual_model(vec), tmp_path / "r.zip", manifest={"env_id": ENV_ID})
    assert suite_env(str(path)) == ENV_ID
    assert suite_env("baseline") == suite_env("pretrained-ppo") == "forest_v1"
    assert suite_env("pretrained") == "forest_residual_v1"
    tiny = BenchmarkSuite(name="tiny", layouts=SUITE.layouts[:1], episode_seeds=(10**9,))
    rows = run_suite(str(path), n_agents=12, workers=1, progress=False, suite=tiny, max_steps=6)
    assert rows[0]["env"] == ENV_ID and rows[0]["episode_steps"] == 6
