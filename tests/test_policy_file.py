"""The policy file: acts as the model it came from, resumes it, refuses a changed file."""

import hashlib
import io
import json
import zipfile

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("safetensors")

from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

from agents import load_policy, make_policy, policy_env_id, registered_policies
from agents.benchmark import BenchmarkSuite, SuiteLayout, run_suite
from agents.policy_file import MANIFEST, WEIGHTS, read_manifest, read_policy_file
from agents.policy_model import FilePolicy
from snmm_swarm.checkpoints import load_checkpoint, save_checkpoint
from snmm_swarm.cli import main
from snmm_swarm.train import EnvSettings, make_vec_env
from swarm_env import forest_v0, forest_v1

V0 = {"env": "forest_v0", "forest": "forest-i", "reference": "none", "n_agents": 4}


def _model(settings, normalize=False, learn=0):
    vec = make_vec_env(settings)
    venv = VecNormalize(vec) if normalize else vec
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=16, seed=3, device="cpu")
    if learn:
        model.learn(learn)
    return model, venv


@pytest.fixture(scope="module")
def v0_file(tmp_path_factory):
    """A PPO trained one rollout on forest_v0 with VecNormalize, and its policy file."""
    model, venv = _model(EnvSettings(**V0), normalize=True, learn=64)
    path = tmp_path_factory.mktemp("v0") / "ppo.zip"
    save_checkpoint(model, path, venv, manifest={"env_id": "forest_v0", "command": ["x"]})
    yield model, venv, path
    venv.close()


def _env(module=forest_v0, **kwargs):
    env = module.parallel_env(n_agents=4, forest="forest-i", reference=None, **kwargs)
    env.reset(seed=0)
    return env


def test_the_file_holds_a_manifest_and_safetensors_only(v0_file):
    _, _, path = v0_file
    with zipfile.ZipFile(path) as zf:
        assert sorted(zf.namelist()) == sorted([MANIFEST, WEIGHTS])
        weights = zf.read(WEIGHTS)
        manifest = json.loads(zf.read(MANIFEST))
    assert manifest["weights"]["sha256"] == hashlib.sha256(weights).hexdigest()
    # safetensors: an 8-byte little-endian header length, then a JSON header (no pickle)
    n = int.from_bytes(weights[:8], "little")
    header = json.loads(weights[8 : 8 + n])
    assert "policy/action_net.weight" in header and "optimizer/0/exp_avg" in header
    assert manifest["env_id"] == "forest_v0" and manifest["observation"]["length"] == 21
    assert manifest["policy"]["net_arch"] == {"pi": [64, 64], "vf": [64, 64]}
    assert manifest["normalization"]["norm_obs"] is True
    assert manifest["hyperparameters"]["n_steps"] == 16 and manifest["num_timesteps"] == 64
    assert manifest["command"] == ["x"]


def test_a_policy_file_acts_as_the_model_with_its_normalisation(v0_file):
    model, venv, path = v0_file
    env = _env()
    policy = load_policy(path, env)
    assert isinstance(policy, FilePolicy)
    observations, _ = env.reset(seed=5)
    for _ in range(5):
        actions = policy(observations)
        batch = np.stack([observations[a] for a in env.agents]).astype(np.float32)
        # stable-baselines3's own VecNormalize and predict, on the in-memory model
        expected, _ = model.predict(venv.normalize_obs(batch), deterministic=True)
        assert np.array_equal(np.stack([actions[a] for a in env.agents]), expected)
        observations, *_ = env.step(actions)
    env.close()


def test_resume_restores_settings_weights_adam_and_statistics(v0_file):
    model, venv, path = v0_file
    vec = make_vec_env(EnvSettings(**V0))
    resumed, renv = load_checkpoint(path, vec, normalize=True)
    for name in ("n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "ent_coef"):
        assert getattr(resumed, name) == getattr(model, name), name
    for name in ("vf_coef", "max_grad_norm", "normalize_advantage", "target_kl"):
        assert getattr(resumed, name) == getattr(model, name), name
    assert resumed.clip_range(1.0) == model.clip_range(1.0) == 0.2
    assert resumed.learning_rate == model.learning_rate
    assert resumed.num_timesteps == model.num_timesteps == 64
    assert resumed._n_updates == model._n_updates > 0
    ours, theirs = resumed.policy.state_dict(), model.policy.state_dict()
    assert ours.keys() == theirs.keys()
    assert all(np.array_equal(ours[k].numpy(), theirs[k].numpy()) for k in ours)
    a, b = resumed.policy.optimizer.state_dict(), model.policy.optimizer.state_dict()
    assert a["param_groups"] == b["param_groups"] and a["state"].keys() == b["state"].keys()
    for i in a["state"]:
        for key in b["state"][i]:
            assert np.array_equal(a["state"][i][key].numpy(), b["state"][i][key].numpy())
    assert isinstance(renv, VecNormalize) and renv.training
    assert np.array_equal(renv.obs_rms.mean, venv.obs_rms.mean)
    assert np.array_equal(renv.obs_rms.var, venv.obs_rms.var)
    assert renv.obs_rms.count == venv.obs_rms.count
    assert renv.ret_rms.var == venv.ret_rms.var and renv.clip_obs == venv.clip_obs
    renv.close()


def _rewrite(path, out, manifest=None, weights=None, extra=None):
    with zipfile.ZipFile(path) as zf:
        m, w = json.loads(zf.read(MANIFEST)), zf.read(WEIGHTS)
    m = manifest(m) if manifest else m
    w = weights(w) if weights else w
    with zipfile.ZipFile(out, "w") as zf:
        zf.writestr(MANIFEST, json.dumps(m))
        zf.writestr(WEIGHTS, w)
        for name, data in (extra or {}).items():
            zf.writestr(name, data)
    return out


def _flip(w):
    b = bytearray(w)
    b[-3] ^= 0x01
    return bytes(b)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"weights": _flip}, r"sha256 of weights\.safetensors is not the manifest's"),
        ({"manifest": lambda m: {**m, "format_version": 2}}, r"format version 2"),
        ({"manifest": lambda m: {**m, "format": "other"}}, r"not an 'snmm-swarm-policy'"),
        ({"manifest": lambda m: {**m, "algorithm": "sac"}}, r"algorithm 'sac'"),
        (
            {"manifest": lambda m: {**m, "policy": {**m["policy"], "activation": "os.system"}}},
            r"activation 'os\.system' is not one of",
        ),
        (
            {"manifest": lambda m: {**m, "policy": {**m["policy"], "net_arch": {"pi": [10**7]}}}},
            r"manifest lacks 'vf'",
        ),
        (
            {
                "manifest": lambda m: {
                    **m,
                    "policy": {**m["policy"], "net_arch": {"pi": [10**7], "vf": [64]}},
                }
            },
            r"net_arch .* is outside 1\.\.65536 units",
        ),
        ({"extra": {"data": b"{}"}}, r"not exactly"),
        ({"manifest": lambda m: {**m, "observation": {"length": "29"}}}, r"observation\.length"),
        ({"manifest": lambda m: {k: v for k, v in m.items() if k != "action"}}, r"action\.space"),
    ],
)
def test_a_changed_file_is_refused_in_one_line(v0_file, tmp_path, change, message):
    _, _, path = v0_file
    bad = _rewrite(path, tmp_path / "bad.zip", **change)
    with pytest.raises(ValueError, match=message) as info:
        load_policy(bad, _env())
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04 truncated", "cut"])
def test_an_empty_or_truncated_file_is_refused_in_one_line(v0_file, tmp_path, content):
    _, _, path = v0_file
    bad = tmp_path / "bad.zip"
    data = path.read_bytes()
    bad.write_bytes(data[: len(data) // 2] if content == "cut" else content)
    with pytest.raises(ValueError) as info:
        load_policy(bad, _env())
    assert "\n" not in str(info.value) and str(bad) in str(info.value)


def test_a_manifest_that_is_not_json_is_refused(tmp_path):
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr(MANIFEST, "{not json")
        zf.writestr(WEIGHTS, b"")
    with pytest.raises(ValueError, match=r"manifest\.json is not JSON"):
        read_manifest(bad)


def test_a_policy_of_another_env_is_refused_naming_both(v0_file, tmp_path, capsys):
    _, _, path = v0_file
    v1 = forest_v1.parallel_env(n_agents=4, forest="forest-i")
    with pytest.raises(ValueError) as info:
        load_policy(path, v1)
    assert str(info.value) == (
        f"policy file {str(path)!r} was trained on forest_v0 (21 observations) and cannot "
        "act in forest_v1 (29)"
    )
    # ... and the other way round, through the command (--env forest_v0 against the record)
    model, venv = _model(EnvSettings(n_agents=4, forest="forest-i"))
    other = tmp_path / "v1.zip"
    save_checkpoint(model, other, manifest={"env_id": "forest_v1"})
    venv.close()
    argv = ["evaluate", "--env", "forest_v0", "--forest", "forest-i", "--reference", "none"]
    argv += ["--n-agents", "4"]
    assert main([*argv, "--max-steps", "2", "--quiet", "--policy", str(other)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "was trained on forest_v1 (29 observations) and cannot act in forest_v0 (21)" in err


def test_policy_env_id_reads_the_manifest_only(v0_file):
    _, _, path = v0_file
    assert policy_env_id("pretrained") == "forest_residual_v1"
    assert policy_env_id("pretrained-ppo") == "forest_v1"
    assert policy_env_id("baseline") is None and policy_env_id("random") is None
    assert policy_env_id(str(path)) == "forest_v0"


def test_the_registry_resolves_every_name_and_takes_new_ones(monkeypatch):
    from agents import policies

    assert registered_policies()[:3] == ("baseline", "random", "pretrained")
    with pytest.raises(ValueError, match="already registered"):
        policies.register_policy(policies.PolicySpec("random", lambda *a: None, "again"))
    monkeypatch.setattr(policies, "_REGISTRY", dict(policies._REGISTRY))
    seen = []
    spec = policies.PolicySpec("still", lambda env, seed, trust: seen.append(seed) or "P", "x")
    policies.register_policy(spec)
    assert make_policy("still", _env(), 7) == "P" and seen == [7]
    assert "still" in registered_policies() and not policies.reusable("still")
    with pytest.raises(ValueError, match=r"policy '' is empty"):
        make_policy("", _env())


def test_a_file_is_loaded_once_per_worker_not_per_episode(v0_file, monkeypatch, tmp_path):
    from agents import benchmark, policies

    model, venv = _model(EnvSettings(n_agents=4, forest="forest-i"))
    path = tmp_path / "v1.zip"
    save_checkpoint(model, path, manifest={"env_id": "forest_v1"})
    venv.close()
    calls = []
    real = policies.make_policy

    def counting(name, env, seed=None, *, trust_pickle=False):
        calls.append(name)
        return real(name, env, seed, trust_pickle=trust_pickle)

    monkeypatch.setattr(policies, "make_policy", counting)
    monkeypatch.setattr(benchmark, "_LOADED", [])
    suite = BenchmarkSuite("tiny", (SuiteLayout("forest-i"), SuiteLayout("forest-ii")), (0, 1))
    rows = run_suite(str(path), n_agents=4, workers=1, progress=False, suite=suite, max_steps=2)
    assert len(rows) == 4 and calls == [str(path)]  # four episodes, one load
    calls.clear()
    run_suite("random", n_agents=4, workers=1, progress=False, suite=suite, max_steps=2)
    assert calls == ["random"] * 4  # seeded per episode


def test_the_shipped_policy_holds_the_weights_of_the_stable_baselines3_zip():
    from importlib import resources

    from agents.loading import pretrained_resource

    with resources.as_file(pretrained_resource("pretrained-ppo")) as file:
        shipped = read_policy_file(file)
    weights = shipped.section("policy")
    digest = hashlib.sha256()
    for name in sorted(weights):
        digest.update(name.encode())
        digest.update(weights[name].numpy().tobytes())
    # sha256 over the names and bytes of policy.pth of the zip shipped before (commit
    # 449b75a; torch.load(weights_only=True)): the same 13 tensors, bit for bit.
    assert len(weights) == 13
    assert digest.hexdigest() == "cb23f644e1f7628c7a548532c3c907d8c0d19ad4f81275cac9c79fae7b583243"
    m = shipped.manifest
    assert m["env_id"] == "forest_v1" and m["observation"]["length"] == 29
    assert m["num_timesteps"] == 24_012_800 and m["command"][:2] == ["snmm-swarm", "train"]
    env = forest_v1.parallel_env(n_agents=3, forest="forest-i")
    observations, _ = env.reset(seed=0)
    actions = make_policy("pretrained-ppo", env)(observations)
    assert set(actions) == set(env.agents)
    assert all(a.shape == (2,) and np.isfinite(a).all() for a in actions.values())


def test_the_shipped_residual_policy_is_a_policy_file_trained_with_the_shield():
    from importlib import resources

    from agents.loading import pretrained_resource
    from agents.residual_env import ForestResidualEnv

    with resources.as_file(pretrained_resource()) as file:
        shipped = read_policy_file(file)
    m = shipped.manifest
    assert m["env_id"] == "forest_residual_v1" and m["policy"]["class"].startswith("Residual")
    assert m["env_config"]["shield"] is True and m["num_timesteps"] >= 500_000
    env = ForestResidualEnv(n_agents=3, forest="forest-i")
    observations, _ = env.reset(seed=0)
    actions = make_policy("pretrained", env)(observations)
    assert set(actions) == set(env.agents)
    assert all(a.shape == (2,) and np.isfinite(a).all() for a in actions.values())


def test_convert_policy_gives_the_models_actions(tmp_path):
    from snmm_swarm.convert_policy import convert_policy

    model, venv = _model(EnvSettings(**V0))
    foreign = tmp_path / "sb3.zip"
    model.save(foreign)
    venv.close()
    out = convert_policy(foreign, tmp_path / "converted.zip", trust_pickle=True, env_id="forest_v0")
    env = _env()
    observations, _ = env.reset(seed=2)
    actions = load_policy(out, env)(observations)
    batch = np.stack([observations[a] for a in env.agents]).astype(np.float32)
    expected, _ = model.predict(batch, deterministic=True)
    assert np.array_equal(np.stack([actions[a] for a in env.agents]), expected)
    with pytest.raises(ValueError, match="already a policy file"):
        convert_policy(out, tmp_path / "again.zip", trust_pickle=True)
    with pytest.raises(ValueError, match=r"unknown env 'forest_v9'"):
        convert_policy(foreign, tmp_path / "x.zip", trust_pickle=True, env_id="forest_v9")


def test_convert_policy_refuses_other_algorithms(tmp_path):
    import gymnasium
    from stable_baselines3 import SAC

    from snmm_swarm.convert_policy import convert_policy

    env = _env()
    agent = env.possible_agents[0]

    class Spaces(gymnasium.Env):
        observation_space = env.observation_space(agent)
        action_space = env.action_space(agent)

        def reset(self, *, seed=None, options=None):
            return self.observation_space.sample(), {}

        def step(self, action):
            return self.observation_space.sample(), 0.0, True, False, {}

    path = tmp_path / "sac.zip"
    SAC("MlpPolicy", Spaces(), buffer_size=16, device="cpu").save(path)
    with pytest.raises(ValueError, match="holds a stable-baselines3 SAC model"):
        convert_policy(path, tmp_path / "out.zip", trust_pickle=True)
    assert not (tmp_path / "out.zip").exists()


def test_policy_file_bytes_are_the_same_for_the_same_model(v0_file, tmp_path):
    from agents.policy_file import policy_file_bytes
    from agents.policy_model import manifest_from_model, model_tensors

    model, venv, _ = v0_file
    manifest = manifest_from_model(model, venv, env_id="forest_v0")
    first = policy_file_bytes(manifest, model_tensors(model))
    second = policy_file_bytes(manifest, model_tensors(model))
    with zipfile.ZipFile(io.BytesIO(first)) as a, zipfile.ZipFile(io.BytesIO(second)) as b:
        assert a.read(WEIGHTS) == b.read(WEIGHTS) and a.read(MANIFEST) == b.read(MANIFEST)
