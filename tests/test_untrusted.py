"""Files crafted to run code when unpickled: every load path refuses them, unread, in one line.

A crafted file carries a pickle whose unpickling writes a marker file (as an attacker's would
run a command). Each way the package loads a policy or a checkpoint is tried with it: no
marker may appear and the refusal is one line; with the opt-in (``trust_pickle=True``) the
genuine foreign file loads. The first test shows the crafted file really runs its code when
trusted, so the other tests can fail.
"""

import base64
import json
import pickle
import sys
import types
import zipfile

import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

from agents import SB3Policy, load_policy, make_policy, policy_env_id
from agents.benchmark import BenchmarkSuite, SuiteLayout, run_suite
from agents.loading import sb3_kind
from snmm_swarm.checkpoints import load_checkpoint, normalization_path, save_checkpoint
from snmm_swarm.cli import main
from snmm_swarm.convert_policy import convert_policy
from snmm_swarm.output import remove_stale_temporaries, write_atomic
from snmm_swarm.train import EnvSettings, make_vec_env
from swarm_env import forest_v0

V0_ARGS = ["--env", "forest_v0", "--forest", "forest-i", "--reference", "none"]
V0 = {"env": "forest_v0", "forest": "forest-i", "reference": "none", "n_agents": 4}
TINY_SUITE = BenchmarkSuite("tiny", (SuiteLayout("forest-i"),), (0,))


class _Payload:
    """Unpickles into a call that writes ``marker`` (what an attacker's file would do)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('ran')",))


def _payload(marker):
    return pickle.dumps(_Payload(marker))


@pytest.fixture
def marker(tmp_path):
    return tmp_path / "MARKER"


@pytest.fixture(scope="module")
def genuine(tmp_path_factory):
    """A genuine stable-baselines3 PPO zip for forest_v0 (4 agents), and its VecNormalize."""
    folder = tmp_path_factory.mktemp("genuine")
    vec = make_vec_env(EnvSettings(**V0))
    venv = VecNormalize(vec)
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=8, seed=0, device="cpu")
    path = folder / "ppo.zip"
    model.save(path)
    venv.save(str(folder / "ppo_stats.pkl"))
    vec.close()
    return path, folder / "ppo_stats.pkl"


def _crafted_zip(genuine_zip, out, marker):
    """The genuine zip with its pickled policy class and spaces replaced by the payload."""
    with zipfile.ZipFile(genuine_zip) as zf:
        members = {name: zf.read(name) for name in zf.namelist()}
    data = json.loads(members["data"])
    evil = base64.b64encode(_payload(marker)).decode()
    for key in ("policy_class", "observation_space", "action_space"):
        data[key][":serialized:"] = evil
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(out, "w") as zf:
        for name, content in members.items():
            zf.writestr(name, content)
    return out


@pytest.fixture
def crafted(genuine, tmp_path, marker):
    return _crafted_zip(genuine[0], tmp_path / "crafted.zip", marker)


@pytest.fixture
def crafted_rllib(tmp_path, marker):
    """An RLlib checkpoint directory: rllib_checkpoint.json and a crafted module pickle."""
    root = tmp_path / "rllib_ckpt"
    module = root / "learner_group" / "learner" / "rl_module" / "shared"
    module.mkdir(parents=True)
    (root / "rllib_checkpoint.json").write_text(json.dumps({"type": "Algorithm"}))
    (module / "rllib_checkpoint.json").write_text(json.dumps({"type": "RLModule"}))
    (module / "class_and_ctor_args.pkl").write_bytes(_payload(marker))
    return root


def _env():
    env = forest_v0.parallel_env(n_agents=4, forest="forest-i", reference=None)
    env.reset(seed=0)
    return env


def _one_line_refusal(info, marker, *words):
    text = str(info.value)
    assert "\n" not in text and not marker.exists()
    assert "--trust-pickle" in text and "code" in text
    for word in words:
        assert word in text


def test_the_crafted_file_runs_its_code_when_trusted(crafted, marker):
    with pytest.raises(ValueError):
        sb3_kind(crafted, trust_pickle=True)
    assert marker.read_text() == "ran"  # so a missing marker below means "not unpickled"


def test_load_policy_and_make_policy_refuse_it(crafted, marker):
    with pytest.raises(ValueError) as info:
        load_policy(crafted, _env())
    _one_line_refusal(info, marker, "stable-baselines3 zip", "convert-policy --trust-pickle")
    with pytest.raises(ValueError) as info:
        make_policy(str(crafted), _env(), 0)
    _one_line_refusal(info, marker)
    with pytest.raises(ValueError) as info:
        sb3_kind(crafted)
    _one_line_refusal(info, marker)
    assert policy_env_id(str(crafted)) is None and not marker.exists()


def test_evaluate_refuses_it_in_one_line(crafted, marker, capsys):
    argv = ["evaluate", "--forest", "forest-i", "--reference", "none", "--n-agents", "4"]
    assert main([*argv, "--max-steps", "2", "--quiet", "--policy", str(crafted)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--trust-pickle" in err and not marker.exists()


def test_benchmark_and_its_workers_refuse_it(crafted, marker, capsys):
    assert main(["benchmark", "--policy", str(crafted), "--n-agents", "4", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--trust-pickle" in err and not marker.exists()
    for workers in (1, 2):  # in this process, and in spawned worker processes
        with pytest.raises(ValueError) as info:
            run_suite(str(crafted), n_agents=4, workers=workers, progress=False, suite=TINY_SUITE)
        _one_line_refusal(info, marker)


def test_the_ray_sweep_refuses_it(crafted, marker):
    pytest.importorskip("ray")
    with pytest.raises(ValueError) as info:
        run_suite(str(crafted), n_agents=4, progress=False, suite=TINY_SUITE, ray=True)
    _one_line_refusal(info, marker)


def test_train_resume_refuses_it(crafted, marker, capsys):
    vec = make_vec_env(EnvSettings(**V0))
    with pytest.raises(ValueError) as info:
        load_checkpoint(crafted, vec, normalize=False)
    vec.close()
    _one_line_refusal(info, marker, "--resume")
    tiny = ["--n-agents", "4", "--n-steps", "16", "--max-steps", "24", "--quiet"]
    argv = ["train", *V0_ARGS, *tiny, "--timesteps", "1000", "--resume", str(crafted)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--trust-pickle" in err and not marker.exists()


def test_a_crafted_normalisation_file_is_never_read_untrusted(genuine, tmp_path, marker):
    # beside a genuine SB3 zip: the zip itself needs the opt-in, so neither is read
    zip_path = tmp_path / "ppo.zip"
    zip_path.write_bytes(genuine[0].read_bytes())
    normalization_path(zip_path).write_bytes(_payload(marker))
    vec = make_vec_env(EnvSettings(**V0))
    with pytest.raises(ValueError) as info:
        load_checkpoint(zip_path, vec, normalize=True)
    _one_line_refusal(info, marker)
    with pytest.raises(ValueError) as info:
        convert_policy(zip_path, tmp_path / "out.zip")
    _one_line_refusal(info, marker)
    # beside a policy file: the statistics live in the manifest, the pickle is ignored
    model = PPO("MlpPolicy", vec, n_steps=8, batch_size=8, seed=0, device="cpu")
    ours = tmp_path / "ours.zip"
    save_checkpoint(model, ours, manifest={"env_id": "forest_v0"})
    normalization_path(ours).write_bytes(_payload(marker))
    resumed, _ = load_checkpoint(ours, vec, normalize=False)
    assert resumed.num_timesteps == 0 and not marker.exists()
    vec.close()


def test_an_rllib_directory_is_refused_before_anything_is_unpickled(crafted_rllib, marker):
    with pytest.raises(ValueError) as info:
        load_policy(crafted_rllib, _env())
    _one_line_refusal(info, marker, "RLlib checkpoint")
    with pytest.raises(ValueError) as info:
        make_policy(str(crafted_rllib), _env())
    _one_line_refusal(info, marker)
    assert policy_env_id(str(crafted_rllib)) is None and not marker.exists()
    with pytest.raises(ValueError, match="RLlib checkpoint") as info:
        convert_policy(crafted_rllib, crafted_rllib.parent / "out.zip", trust_pickle=True)
    assert not marker.exists()


def test_convert_policy_refuses_without_the_opt_in(crafted, marker, capsys):
    with pytest.raises(ValueError) as info:
        convert_policy(crafted, crafted.parent / "out.zip")
    _one_line_refusal(info, marker)
    assert not (crafted.parent / "out.zip").exists()


# -- with the opt-in, the genuine foreign file loads ---------------------------------------


def test_the_genuine_zip_loads_with_the_opt_in(genuine, tmp_path):
    zip_path, stats = genuine
    assert isinstance(load_policy(zip_path, _env(), trust_pickle=True), SB3Policy)
    assert isinstance(make_policy(str(zip_path), _env(), trust_pickle=True), SB3Policy)
    v1 = tmp_path / "v1.zip"  # the suite runs forest_v1
    vec = make_vec_env(EnvSettings(n_agents=4, forest="forest-i"))
    PPO("MlpPolicy", vec, n_steps=8, batch_size=8, seed=0, device="cpu").save(v1)
    vec.close()
    rows = run_suite(
        str(v1),
        n_agents=4,
        workers=1,
        progress=False,
        suite=TINY_SUITE,
        max_steps=2,
        trust_pickle=True,
    )
    assert len(rows) == 1 and rows[0]["episode_steps"] == 2
    resume = tmp_path / "ppo.zip"
    resume.write_bytes(zip_path.read_bytes())
    normalization_path(resume).write_bytes(stats.read_bytes())
    vec = make_vec_env(EnvSettings(**V0))
    model, env = load_checkpoint(resume, vec, normalize=True, trust_pickle=True)
    assert isinstance(env, VecNormalize) and env.training and model.n_steps == 8
    vec.close()


@pytest.mark.parametrize(
    "content",
    [b"", b"\x80\x04\x95truncated", pickle.dumps({"not": "VecNormalize"}), b"not a pickle"],
    ids=["empty", "truncated", "foreign", "text"],
)
def test_a_broken_normalisation_file_is_one_line_even_when_trusted(genuine, tmp_path, content):
    resume = tmp_path / "ppo.zip"
    resume.write_bytes(genuine[0].read_bytes())
    normalization_path(resume).write_bytes(content)
    vec = make_vec_env(EnvSettings(**V0))
    with pytest.raises(ValueError, match="normalisation file") as info:
        load_checkpoint(resume, vec, normalize=True, trust_pickle=True)
    vec.close()
    assert "\n" not in str(info.value) and str(normalization_path(resume)) in str(info.value)
    assert info.value.__cause__ is None  # raised from None: no chained traceback


# -- edges: stray temporaries, RLlib by relative path -----------------------------------


def test_stale_temporaries_of_a_killed_write_are_removed_on_the_next_write(tmp_path):
    target = tmp_path / "ppo.zip"
    stale = [tmp_path / ".ppo.ab12_xyz.zip", tmp_path / ".ppo.00000000.zip"]
    kept = [
        tmp_path / ".ppo.short.zip",  # not 8 characters
        tmp_path / ".other.ab12_xyz.zip",  # another target's
        tmp_path / ".ppo.ab12_xyz.json",  # another suffix
        tmp_path / "ppo.ab12_xyz.zip",  # not hidden
    ]
    for p in stale + kept:
        p.write_bytes(b"half a zip")
    write_atomic(target, lambda tmp: tmp.write_bytes(b"new"))
    assert target.read_bytes() == b"new"
    assert not any(p.exists() for p in stale) and all(p.exists() for p in kept)
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".ppo.")) == sorted(
        [".ppo.short.zip", ".ppo.ab12_xyz.json"]
    )
    (tmp_path / ".ppo.zzzzzzzz.zip").write_bytes(b"x")
    assert remove_stale_temporaries(target) == [tmp_path / ".ppo.zzzzzzzz.zip"]
    assert remove_stale_temporaries(tmp_path / "missing" / "x.zip") == []


@pytest.fixture
def stand_in_rllib(monkeypatch):
    """A stand-in for ray.rllib whose RLModule.from_checkpoint records the path it is given."""
    seen = []

    class RLModule:
        @staticmethod
        def from_checkpoint(path):
            seen.append(path)
            raise RuntimeError("stand-in")

    core = types.ModuleType("ray.rllib.core")
    core.COMPONENT_LEARNER_GROUP, core.COMPONENT_LEARNER = "learner_group", "learner"
    core.COMPONENT_RL_MODULE = "rl_module"
    rl_module = types.ModuleType("ray.rllib.core.rl_module.rl_module")
    rl_module.RLModule = RLModule
    for name, module in {
        "ray": types.ModuleType("ray"),
        "ray.rllib": types.ModuleType("ray.rllib"),
        "ray.rllib.core": core,
        "ray.rllib.core.rl_module": types.ModuleType("ray.rllib.core.rl_module"),
        "ray.rllib.core.rl_module.rl_module": rl_module,
    }.items():
        monkeypatch.setitem(sys.modules, name, module)
    return seen


def test_an_rllib_checkpoint_is_read_by_its_absolute_path(
    crafted_rllib, monkeypatch, stand_in_rllib
):
    # RLlib reads a checkpoint through pyarrow, which takes a relative path for a URI without
    # a scheme (ArrowInvalid "URI has empty scheme").
    monkeypatch.chdir(crafted_rllib.parent)
    with pytest.raises(ValueError, match="could not be loaded: RuntimeError: stand-in"):
        load_policy(crafted_rllib.name, _env(), trust_pickle=True)
    assert len(stand_in_rllib) == 1 and stand_in_rllib[0].is_absolute()
    module = crafted_rllib / "learner_group" / "learner" / "rl_module" / "shared"
    assert stand_in_rllib[0] == module


def test_an_rllib_checkpoint_of_another_env_is_refused_naming_both(crafted_rllib, stand_in_rllib):
    from agents.rllib_policy import MARKER, MARKER_FORMAT

    marker = {"format": MARKER_FORMAT, "algorithm": "ppo", "env_settings": {"env": "forest_v1"}}
    (crafted_rllib / MARKER).write_text(json.dumps(marker))
    assert policy_env_id(str(crafted_rllib)) == "forest_v1"
    with pytest.raises(ValueError) as info:
        load_policy(crafted_rllib, _env(), trust_pickle=True)
    assert str(info.value) == (
        f"RLlib checkpoint {str(crafted_rllib)!r} was trained on forest_v1 and cannot act in "
        "forest_v0"
    )
    assert stand_in_rllib == []  # refused before RLlib is asked to read it
