import sys
import types
import zipfile

import gymnasium
import numpy as np
import pytest

from agents import RandomPolicy, SB3Policy, load_policy
from agents.loading import sb3_kind
from snmm_swarm.cli import main
from snmm_swarm.convert_policy import convert_policy
from swarm_env import forest_v0

SMALL = {"n_agents": 6, "forest": "forest-i", "reference": None, "max_steps": 10}


class _Dummy(gymnasium.Env):
    def __init__(self, obs_space, act_space):
        self.observation_space = obs_space
        self.action_space = act_space

    def reset(self, *, seed=None, options=None):
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, True, False, {}


def _save_ppo(path, obs_space, act_space):
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", _Dummy(obs_space, act_space), n_steps=8, batch_size=8, seed=0)
    model.save(path)
    return path


def _save(cls_name, path, obs_space, act_space, policy="MlpPolicy", **kwargs):
    import stable_baselines3

    cls = getattr(stable_baselines3, cls_name)
    if cls_name in ("PPO", "A2C"):
        kwargs.setdefault("n_steps", 8)
    else:
        kwargs.setdefault("buffer_size", 64)
    model = cls(policy, _Dummy(obs_space, act_space), seed=0, device="cpu", **kwargs)
    model.save(path)
    return model


@pytest.fixture(scope="module")
def env():
    e = forest_v0.parallel_env(**SMALL)
    e.reset(seed=0)
    return e


def test_loaded_policy_acts_for_every_agent(env, tmp_path):
    agent = env.possible_agents[0]
    path = _save_ppo(tmp_path / "fits.zip", env.observation_space(agent), env.action_space(agent))
    policy = load_policy(path, env, trust_pickle=True)  # a foreign zip: by consent only
    assert isinstance(policy, SB3Policy)
    obs, _ = env.reset(seed=1)
    actions = policy(obs)
    assert set(actions) == set(env.agents)
    A = np.stack(list(actions.values()))
    assert A.shape == (6, 2) and np.isfinite(A).all()
    again = policy(obs)
    assert all(np.array_equal(actions[a], again[a]) for a in actions)  # deterministic
    env.step(actions)  # the env accepts them
    # and the harness runs it end to end, converted into a policy file
    converted = tmp_path / "fits.policy.zip"
    convert_policy(path, converted, trust_pickle=True, env_id="forest_v0")
    rc = main(
        [
            "evaluate",
            "--forest",
            "forest-i",
            "--reference",
            "none",
            "--n-agents",
            "6",
            "--max-steps",
            "5",
            "--policy",
            str(converted),
            "--quiet",
        ]
    )
    assert rc == 0


def test_policy_with_other_spaces_is_refused(env, tmp_path):
    path = _save_ppo(
        tmp_path / "other.zip",
        gymnasium.spaces.Box(-1, 1, (5,), np.float32),
        gymnasium.spaces.Box(-1, 1, (2,), np.float32),
    )
    with pytest.raises(ValueError, match="does not fit this environment"):
        load_policy(path, env, trust_pickle=True)


def test_missing_or_foreign_files_are_refused(env, tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_policy(tmp_path / "missing.zip", env)
    text = tmp_path / "notes.zip"
    text.write_text("not a zip")
    with pytest.raises(ValueError, match="is not a policy file"):
        load_policy(text, env)
    import zipfile

    foreign = tmp_path / "foreign.zip"
    with zipfile.ZipFile(foreign, "w") as z:
        z.writestr("hello.txt", "hi")
    for trust in (False, True):  # names only are read: no data member, no SB3 zip
        with pytest.raises(ValueError, match="is not a policy file"):
            load_policy(foreign, env, trust_pickle=trust)
    with pytest.raises(ValueError, match="algorithm"):
        load_policy(foreign, env, algorithm="dqn-ish")
    folder = tmp_path / "folder"
    folder.mkdir()
    with pytest.raises(ValueError, match="not an RLlib checkpoint"):
        load_policy(folder, env)


# -- the kind of policy a zip holds (issue 12) ---------------------------------------------


def _spaces(env):
    agent = env.possible_agents[0]
    return env.observation_space(agent), env.action_space(agent)


@pytest.mark.parametrize("kind", ["A2C", "SAC", "TD3", "DDPG"])
def test_a_zip_loads_as_the_algorithm_it_holds(env, tmp_path, kind):
    import stable_baselines3

    path = tmp_path / f"{kind}.zip"
    model = _save(kind, path, *_spaces(env))
    assert sb3_kind(path, trust_pickle=True) == kind.lower()
    policy = load_policy(path, env, trust_pickle=True)
    assert type(policy.model) is getattr(stable_baselines3, kind)  # not PPO
    obs, _ = env.reset(seed=2)
    actions = policy(obs)
    batch = np.stack([obs[a] for a in env.agents]).astype(np.float32)
    expected, _ = model.predict(batch, deterministic=True)  # the saved model's own prediction
    assert np.allclose(np.stack([actions[a] for a in env.agents]), expected, atol=1e-6)
    again = load_policy(path, env, algorithm=kind.lower(), trust_pickle=True)
    assert again.model.__class__.__name__ == kind


def test_ppo_zip_is_still_ppo_and_a_wrong_algorithm_is_named(env, tmp_path):
    ppo = _save_ppo(tmp_path / "ppo.zip", *_spaces(env))
    a2c = tmp_path / "a2c.zip"
    _save("A2C", a2c, *_spaces(env))
    assert sb3_kind(ppo, trust_pickle=True) == "ppo"
    assert type(load_policy(ppo, env, algorithm="ppo", trust_pickle=True).model).__name__ == "PPO"
    with pytest.raises(ValueError, match=r"holds a stable-baselines3 A2C model, not PPO"):
        load_policy(a2c, env, algorithm="ppo", trust_pickle=True)
    with pytest.raises(ValueError, match=r"holds a stable-baselines3 PPO model, not SAC"):
        load_policy(ppo, env, algorithm="sac", trust_pickle=True)


def test_a_dqn_zip_is_named_and_refused_for_its_discrete_actions(env, tmp_path):
    obs_space, _ = _spaces(env)
    path = tmp_path / "dqn.zip"
    _save("DQN", path, obs_space, gymnasium.spaces.Discrete(4), learning_starts=0)
    assert sb3_kind(path, trust_pickle=True) == "dqn"
    with pytest.raises(ValueError, match=r"its action space is Discrete"):
        load_policy(path, env, trust_pickle=True)


def test_another_librarys_policy_class_is_refused_naming_it(env, tmp_path, monkeypatch):
    from stable_baselines3.common.policies import ActorCriticPolicy

    # A policy class from a package other than stable-baselines3 (as sb3-contrib's are).
    module = types.ModuleType("other_rl_library")

    class RecurrentPolicy(ActorCriticPolicy):
        pass

    RecurrentPolicy.__module__ = module.__name__
    RecurrentPolicy.__qualname__ = "RecurrentPolicy"
    module.RecurrentPolicy = RecurrentPolicy
    monkeypatch.setitem(sys.modules, module.__name__, module)
    path = tmp_path / "other.zip"
    _save("PPO", path, *_spaces(env), policy=RecurrentPolicy, batch_size=8)
    with pytest.raises(ValueError, match=r"other_rl_library\.RecurrentPolicy policy"):
        load_policy(path, env, trust_pickle=True)
    # ... and when that package is not installed, the error names it too.
    monkeypatch.delitem(sys.modules, module.__name__)
    with pytest.raises(ValueError, match=r"cannot load.*other_rl_library"):
        load_policy(path, env, trust_pickle=True)
    with zipfile.ZipFile(path) as z:
        assert "other_rl_library" in z.read("data").decode()


def test_bad_file_through_the_harness_is_a_message(tmp_path, capsys):
    foreign = _save_ppo(
        tmp_path / "other.zip",
        gymnasium.spaces.Box(-1, 1, (5,), np.float32),
        gymnasium.spaces.Box(-1, 1, (2,), np.float32),
    )
    path = convert_policy(foreign, tmp_path / "other.policy.zip", trust_pickle=True)
    rc = main(
        [
            "evaluate",
            "--forest",
            "forest-i",
            "--reference",
            "none",
            "--n-agents",
            "6",
            "--policy",
            str(path),
            "--quiet",
        ]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "was trained on an unnamed env (5 observations) and cannot act in forest_v0" in err


def test_random_policy_is_seeded_and_in_the_box(env):
    obs, _ = env.reset(seed=0)
    a = RandomPolicy(env, seed=4)(obs)
    b = RandomPolicy(env, seed=4)(obs)
    c = RandomPolicy(env, seed=5)(obs)
    A = np.stack(list(a.values()))
    assert np.array_equal(A, np.stack(list(b.values())))
    assert not np.array_equal(A, np.stack(list(c.values())))
    assert A.dtype == np.float32 and np.all(np.abs(A) <= 1)


def test_train_ppo_writes_a_policy_the_harness_loads(tmp_path):
    out, fig = tmp_path / "ppo.zip", tmp_path / "curve.png"
    args = ["train", "--env", "forest_v0", "--forest", "forest-i", "--reference", "none"]
    args += ["--n-agents", "6", "--max-steps", "16", "--timesteps", "192"]
    args += ["--n-steps", "32"]
    assert main([*args, "--out", str(out), "--figure", str(fig), "--quiet"]) == 0
    assert out.is_file() and fig.is_file()
    rc = main(
        [
            "evaluate",
            "--forest",
            "forest-i",
            "--reference",
            "none",
            "--n-agents",
            "6",
            "--max-steps",
            "4",
            "--policy",
            str(out),
            "--quiet",
        ]
    )
    assert rc == 0
