"""One-line errors stay one line and short: spaces and arrays are named, never printed.

A policy or a checkpoint that does not fit the env is refused naming the env ids and the
shapes (or which bounds differ); a foreign library's exception quoted as a reason
(stable-baselines3's "Observation spaces do not match: Box([...]) != Box([...])") has its
spaces written as shape and dtype (:func:`agents.reasons.exception_reason`).
"""

import gymnasium
import numpy as np
import pytest

from agents.reasons import REASON_LIMIT, exception_reason
from snmm_swarm.cli import main

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO

from snmm_swarm.train import EnvSettings, make_vec_env

V0 = {"env": "forest_v0", "forest": "forest-i", "reference": "none", "n_agents": 4}
V0_ARGS = ["--env", "forest_v0", "--forest", "forest-i", "--reference", "none"]
TINY = ["--n-agents", "4", "--n-steps", "8", "--timesteps", "64", "--quiet"]


def _one_short_line(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err
    short = err  # the length without the paths the user gave (pytest's are long)
    for arg in argv:
        if "/" in arg:
            short = short.replace(arg, "P")
    assert err.count("\n") == 1 and len(short) < 300, err
    assert "[" not in err.split("error: ", 1)[1].replace("[Errno", "")  # no array printed
    return err


@pytest.fixture(scope="module")
def zips(tmp_path_factory):
    """A PPO zip for forest_v0 (4 agents), and one whose observation bounds are changed."""
    folder = tmp_path_factory.mktemp("zips")
    vec = make_vec_env(EnvSettings(**V0))
    model = PPO("MlpPolicy", vec, n_steps=8, batch_size=8, seed=0, device="cpu")
    model.save(folder / "v0.zip")
    space = vec.observation_space
    low, high = space.low.copy(), space.high.copy()
    high[3] += 1.0
    model.observation_space = gymnasium.spaces.Box(low, high, dtype=space.dtype)
    model.save(folder / "bounds.zip")
    vec.close()
    return folder


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory):
    """A policy file of forest_v0 written by ``snmm-swarm train``."""
    out = tmp_path_factory.mktemp("policy") / "v0.zip"
    argv = ["train", *V0_ARGS, *TINY, "--out", str(out)]
    assert main([*argv, "--figure", str(out.with_suffix(".png"))]) == 0
    return out


def test_a_wrong_env_resume_of_a_policy_file_names_the_envs_and_sizes(
    policy_file, capsys, tmp_path
):
    argv = ["train", "--env", "forest_v1", "--forest", "forest-i", *TINY]
    argv += ["--timesteps", "128", "--resume", str(policy_file), "--out", str(tmp_path / "o.zip")]
    err = _one_short_line(capsys, argv)
    assert "was trained on forest_v0 (21 observations" in err and "(29 observations" in err


def test_a_wrong_env_resume_of_a_zip_names_the_shapes(zips, capsys, tmp_path):
    argv = ["train", "--env", "forest_v1", "--forest", "forest-i", *TINY, "--trust-pickle"]
    argv += ["--resume", str(zips / "v0.zip"), "--out", str(tmp_path / "o.zip")]
    err = _one_short_line(capsys, argv)
    assert "observation space of shape (21,) differs from this env's (29,)" in err


def test_a_resume_whose_bounds_differ_names_the_entry(zips, capsys, tmp_path):
    argv = ["train", *V0_ARGS, *TINY, "--trust-pickle"]
    argv += ["--resume", str(zips / "bounds.zip"), "--out", str(tmp_path / "o.zip")]
    err = _one_short_line(capsys, argv)
    assert "observation space of shape (21,) differs from this env's in 1 of its 21 bounds" in err
    assert "(entry 3: " in err


def test_evaluate_names_the_shapes_of_a_policy_that_does_not_fit(zips, capsys):
    argv = ["evaluate", "--env", "forest_v1", "--n-agents", "4", "--quiet", "--trust-pickle"]
    err = _one_short_line(capsys, [*argv, "--policy", str(zips / "v0.zip")])
    assert "observation space is Box(21,), the environment's is Box(29,)" in err


def test_stable_baselines3s_space_error_is_shortened():
    from stable_baselines3.common.utils import check_for_correct_spaces

    from swarm_env import forest_v1

    env = forest_v1.parallel_env(n_agents=3, forest="forest-i")
    ours = env.observation_space(env.possible_agents[0])
    vec = make_vec_env(EnvSettings(**V0))
    with pytest.raises(ValueError) as info:
        check_for_correct_spaces(vec, ours, vec.action_space)
    vec.close()
    assert len(str(info.value)) > 300  # whole arrays
    assert exception_reason(info.value) == (
        "Observation spaces do not match: Box(29,) float32 != Box(21,) float32"
    )


def test_exception_reason_folds_cuts_and_names_the_empty():
    assert exception_reason(ValueError("a\n  b\tc")) == "a b c"
    assert exception_reason(EOFError()) == "EOFError"
    assert exception_reason(EOFError(), empty="empty or truncated") == "empty or truncated"
    long = exception_reason(RuntimeError("x" * 1000))
    assert len(long) == REASON_LIMIT and long.endswith("...")
    array = RuntimeError(f"weights {np.linspace(0.0, 1.0, 50)} do not fit")
    assert exception_reason(array) == "weights [...] do not fit"
    assert exception_reason(ValueError("shape (3,) and [1, 2]")) == "shape (3,) and [1, 2]"


@pytest.mark.parametrize("content", [b"", b"\x80\x04\x95truncated"], ids=["empty", "truncated"])
def test_a_broken_normalisation_file_through_the_command(zips, capsys, tmp_path, content):
    from snmm_swarm.checkpoints import normalization_path

    resume = tmp_path / "v0.zip"
    resume.write_bytes((zips / "v0.zip").read_bytes())
    normalization_path(resume).write_bytes(content)
    argv = ["train", *V0_ARGS, *TINY, "--trust-pickle", "--normalize", "--resume", str(resume)]
    err = _one_short_line(capsys, [*argv, "--out", str(tmp_path / "o.zip")])
    assert f"normalisation file {str(normalization_path(resume))!r} cannot be read" in err
    assert not (tmp_path / "o.zip").exists()
