"""snmm-swarm train: durable checkpoints, resume, Ctrl-C, the log, paths checked first."""

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO

from agents.policy_file import read_policy_file
from snmm_swarm.checkpoints import save_checkpoint
from snmm_swarm.cli import main
from snmm_swarm.train import make_vec_env
from snmm_swarm.train_settings import EnvSettings

#: forest_v0 on Forest-I without a reference: the quickest env to train on. 4 agents x 16
#: steps = 64 agent-steps per rollout.
V0 = ["--env", "forest_v0", "--forest", "forest-i", "--reference", "none"]
TINY = ["--n-agents", "4", "--n-steps", "16", "--max-steps", "24", "--quiet"]
ROLLOUT = 4 * 16


def _rows(path):
    return [json.loads(line) for line in Path(path).read_text().splitlines()]


def _steps(path):
    return read_policy_file(path).manifest["num_timesteps"]


#: Runs ``snmm-swarm ARGV`` with the checkpoint writer patched so that its second model
#: write stops after half the bytes, flushed to disk, announces it in MARKER and sleeps.
PAUSING_WRITER = textwrap.dedent(
    """
    import io, os, sys, time
    from pathlib import Path
    import snmm_swarm.checkpoints as checkpoints

    marker, argv = Path(sys.argv[1]), sys.argv[2:]
    durable, writes = checkpoints._durable, []

    def pausing(path, fill):
        if path.suffix == ".zip":
            writes.append(path)
            if len(writes) == 2:
                buffer = io.BytesIO()
                fill(buffer)
                data = buffer.getvalue()
                with path.open("wb") as f:
                    f.write(data[: len(data) // 2])
                    f.flush()
                    os.fsync(f.fileno())
                marker.write_text(f"{path}\\n{len(data) // 2}")
                time.sleep(600)
        durable(path, fill)

    checkpoints._durable = pausing
    from snmm_swarm.cli import main
    sys.exit(main(argv))
    """
)


def _wait_for(predicate, process, timeout=120.0):
    end = time.monotonic() + timeout
    while not predicate():
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < end, "timed out"
        time.sleep(0.05)


def test_a_kill_during_a_checkpoint_write_leaves_the_previous_checkpoint(tmp_path):
    out, marker = tmp_path / "run" / "ppo.zip", tmp_path / "paused"
    script = tmp_path / "pausing.py"
    script.write_text(PAUSING_WRITER)
    argv = ["train", *V0, *TINY, "--timesteps", "100000", "--checkpoint-every", "1"]
    argv += ["--out", str(out), "--figure", str(tmp_path / "f.png")]
    process = subprocess.Popen(
        [sys.executable, str(script), str(marker), *argv],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        _wait_for(marker.exists, process)
        before = out.read_bytes()  # the first checkpoint, while the second is half written
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=30)
    finally:
        process.kill()
        process.communicate()
    assert process.returncode == -signal.SIGKILL
    temporary, written = marker.read_text().split("\n")
    temporary = Path(temporary)
    # The kill hit the write: half a zip lies in the temporary file beside the checkpoint.
    assert temporary.parent == out.parent and temporary != out
    assert temporary.stat().st_size == int(written) > 0
    with pytest.raises(ValueError, match="policy file"):  # half a zip: one line
        read_policy_file(temporary)
    # The checkpoint is the first one, byte for byte, and loads: after the first rollout.
    assert out.read_bytes() == before
    assert _steps(out) == ROLLOUT
    assert [r["rollout"] for r in _rows(out.with_suffix(".log.jsonl"))] == [1, 2]
    # The next start (a resume) removes the killed write's temporary file.
    resume = ["train", *V0, *TINY, "--timesteps", str(2 * ROLLOUT), "--resume", str(out)]
    assert main([*resume, "--out", str(out), "--figure", str(tmp_path / "f.png")]) == 0
    assert not temporary.exists()
    assert _steps(out) == 2 * ROLLOUT


def test_ctrl_c_saves_a_final_checkpoint_and_exits_130(tmp_path, monkeypatch, capsys):
    # A real SIGINT to this process at the end of rollout 3, as Ctrl-C would send.
    from snmm_swarm.training_monitor import TrainingMonitor

    end = TrainingMonitor._on_rollout_end

    def end_then_interrupt(self):
        end(self)
        if self.rollouts == 3:
            signal.raise_signal(signal.SIGINT)

    monkeypatch.setattr(TrainingMonitor, "_on_rollout_end", end_then_interrupt)
    out = tmp_path / "ppo.zip"
    argv = ["train", *V0, *TINY, "--timesteps", "100000", "--checkpoint-every", "2"]
    previous = signal.getsignal(signal.SIGINT)
    assert main([*argv, "--out", str(out), "--figure", str(tmp_path / "f.png")]) == 130
    assert signal.getsignal(signal.SIGINT) is previous  # the handler is put back
    assert "Traceback" not in capsys.readouterr().err
    # Stopped one step into rollout 4, after PPO's update on rollout 3, and saved there.
    assert _steps(out) == 3 * ROLLOUT + 4
    assert [r["rollout"] for r in _rows(out.with_suffix(".log.jsonl"))] == [1, 2, 3]
    assert (tmp_path / "f.png").is_file()
    curve = json.loads(out.with_suffix(".curve.json").read_text())
    assert curve[-1]["timesteps"] == 3 * ROLLOUT


def test_resume_continues_the_step_count_the_log_and_the_curve(tmp_path):
    out, first = tmp_path / "ppo.zip", tmp_path / "first.zip"
    common = ["train", *V0, *TINY, "--max-steps", "16", "--checkpoint-every", "1"]
    common += ["--out", str(out), "--figure", str(tmp_path / "f.png")]
    assert main([*common, "--timesteps", str(2 * ROLLOUT)]) == 0
    assert _steps(out) == 2 * ROLLOUT
    first.write_bytes(out.read_bytes())
    assert main([*common, "--timesteps", str(4 * ROLLOUT), "--resume", str(out)]) == 0
    saved = read_policy_file(out)
    assert saved.manifest["num_timesteps"] == 4 * ROLLOUT
    rows = _rows(out.with_suffix(".log.jsonl"))
    assert [r["rollout"] for r in rows] == [1, 2, 3, 4]
    assert [r["agent_steps"] for r in rows] == [ROLLOUT * k for k in (1, 2, 3, 4)]
    walls = [r["wall_time"] for r in rows]
    assert walls == sorted(walls)
    for r in rows:
        assert set(r) == {
            "rollout",
            "agent_steps",
            "episodes",
            "mean_return",
            "success_rate",
            "fps",
            "wall_time",
        }
        assert (r["mean_return"] is None) == (r["episodes"] == 0)
        assert r["success_rate"] is None or 0 <= r["success_rate"] <= 1
    # 16-step episodes of 4 agents end at steps 16, 32, 48, 64 of each slot: rollout k of 16
    # steps ends one episode of 4 agent-episodes.
    assert [r["episodes"] for r in rows] == [4, 4, 4, 4]
    curve = json.loads(out.with_suffix(".curve.json").read_text())
    assert [c["timesteps"] for c in curve] == [ROLLOUT * k for k in (1, 2, 3, 4)]
    # The resumed run started from the checkpoint's weights and trained them further.
    before = read_policy_file(first).section("policy")
    after = saved.section("policy")
    assert before.keys() == after.keys()
    assert any(not (before[k] == after[k]).all() for k in before)


def test_resume_keeps_the_normalisation_statistics(tmp_path):
    out = tmp_path / "ppo.zip"
    stats = tmp_path / "ppo.vecnormalize.pkl"
    common = ["train", *V0, *TINY, "--normalize", "--checkpoint-every", "0"]
    common += ["--out", str(out), "--figure", str(tmp_path / "f.png")]
    assert main([*common, "--timesteps", str(ROLLOUT)]) == 0
    count = read_policy_file(out).manifest["normalization"]["obs_count"]
    assert count == pytest.approx(ROLLOUT + 4, abs=1)  # every step's observations, and the reset
    assert main([*common, "--timesteps", str(2 * ROLLOUT), "--resume", str(out)]) == 0
    resumed = read_policy_file(out).manifest["normalization"]["obs_count"]
    assert resumed == pytest.approx(count + ROLLOUT + 4, abs=1)  # continued, not restarted
    assert not stats.exists()  # the statistics live in the policy file, as numbers


def test_the_default_route_trains_on_random_forest_v1_layouts(tmp_path):
    # forest_v1 with a new random layout at every reset of each of 2 copies.
    out = tmp_path / "ppo.zip"
    argv = ["train", *TINY, "--n-envs", "2", "--max-steps", "16", "--timesteps", "128"]
    assert main([*argv, "--out", str(out), "--figure", str(tmp_path / "f.png")]) == 0
    saved = read_policy_file(out).manifest
    assert saved["num_timesteps"] == 8 * 16  # 8 slots x 16 steps
    assert saved["env_id"] == "forest_v1" and saved["env_config"]["forest"] == "random"
    vec = make_vec_env(EnvSettings(n_agents=4))
    assert saved["observation"]["length"] == vec.observation_space.shape[0]
    vec.close()
    rows = _rows(out.with_suffix(".log.jsonl"))
    assert [r["episodes"] for r in rows] == [8]  # one 16-step episode per agent
    assert rows[0]["success_rate"] == 0.0  # no swarm crosses a forest in 16 steps


def test_contact_penalties_reach_every_env_copy():
    vec = make_vec_env(
        EnvSettings(
            n_agents=3,
            n_envs=2,
            tree_contact_penalty=2.0,
            agent_contact_penalty=0.4,
            clearance_penalty=0.3,
            clearance_margin=0.2,
            progress_sigmas=1.5,
            progress_lead=6,
        )
    )
    weights = [env.unwrapped.config.reward_weights for env in vec.envs]
    vec.close()
    got = [
        (
            w.tree_contact,
            w.agent_contact,
            w.success,
            w.clearance,
            w.clearance_margin,
            w.progress_sigmas,
            w.progress_lead,
        )
        for w in weights
    ]
    assert got == [(2.0, 0.4, 10.0, 0.3, 0.2, 1.5, 6)] * 2
    with pytest.raises(ValueError, match="agent_contact"):
        EnvSettings(agent_contact_penalty=-0.1)


@pytest.fixture
def no_learning(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("training started")

    monkeypatch.setattr(PPO, "learn", refuse)


def _v0_checkpoint(path, n_agents=4):
    vec = make_vec_env(
        EnvSettings(env="forest_v0", forest="forest-i", reference="none", n_agents=n_agents)
    )
    model = PPO("MlpPolicy", vec, n_steps=8, batch_size=8, device="cpu")
    model.num_timesteps = 64
    save_checkpoint(model, path, manifest={"env_id": "forest_v0"})
    vec.close()


@pytest.mark.parametrize(
    ("arguments", "names"),
    [
        (["--out", "FILE/ppo.zip"], "--out"),
        (["--out", "DIR"], "--out"),
        (["--log", "FILE/log.jsonl"], "--log"),
        (["--log", "DIR"], "--log"),
        (["--figure", "FILE/f.png"], "--figure"),
        (["--curve-json", "FILE/c.json"], "--curve-json"),
        (["--tensorboard", "FILE"], "--tensorboard"),
        (["--resume", "missing.zip"], "--resume"),
        (["--resume", "FILE"], "--resume"),
        (["--resume", "V0"], "--resume"),  # forest_v0's observations, forest_v1's env
        (["--resume", "V0", *V0, "--timesteps", "64"], "already"),  # at 64 agent-steps
        (["--resume", "V0", *V0], "--normalize"),  # statistics needed, none saved
        (["--env", "forest_v0", "--forest", "random"], "--env forest_v1"),
        (["--batch-size", "10000", "--n-agents", "2", "--n-steps", "4"], "--batch-size 10000"),
        (["--tree-contact-penalty", "-1"], "--tree-contact-penalty"),
        (["--agent-contact-penalty", "nan"], "--agent-contact-penalty"),
        (["--clearance-margin", "0"], "--clearance-margin"),
        (["--progress-sigmas", "0"], "--progress-sigmas"),
        (["--progress-sigmas", "two"], "--progress-sigmas"),
        (["--progress-lead", "-3"], "--progress-lead"),
    ],
)
def test_bad_paths_and_options_exit_2_before_training(
    tmp_path, monkeypatch, capsys, no_learning, arguments, names
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "FILE").write_text("not a zip")
    (tmp_path / "DIR").mkdir()
    v0 = tmp_path / "v0.zip"
    if "V0" in arguments:
        _v0_checkpoint(v0)
        if "--timesteps" not in arguments:
            arguments = [*arguments, "--timesteps", "1000"]
        if names == "--normalize":
            arguments = [*arguments, "--normalize"]
    arguments = [str(v0) if a == "V0" else a for a in arguments]
    capsys.readouterr()
    assert main(["train", *TINY, *arguments]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert names in err
    assert not (tmp_path / "results").exists()


def test_checkpoints_land_every_k_rollouts_after_the_update(tmp_path, monkeypatch):
    # Record every checkpoint's step count as it is written.
    import snmm_swarm.checkpoints as checkpoints

    seen = []
    policy_file_bytes = checkpoints.policy_file_bytes

    def recording(manifest, tensors):
        seen.append(int(manifest["num_timesteps"]))
        return policy_file_bytes(manifest, tensors)

    monkeypatch.setattr(checkpoints, "policy_file_bytes", recording)
    out = tmp_path / "ppo.zip"
    argv = ["train", *V0, *TINY, "--timesteps", str(7 * ROLLOUT), "--checkpoint-every", "3"]
    assert main([*argv, "--out", str(out), "--figure", str(tmp_path / "f.png")]) == 0
    # Before rollouts 4 and 7 (after the updates on 3 and 6), then the final one.
    assert seen == [3 * ROLLOUT, 6 * ROLLOUT, 7 * ROLLOUT]
    assert _steps(out) == 7 * ROLLOUT
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries


def test_tensorboard_log_is_written(tmp_path):
    pytest.importorskip("tensorboard")
    out, tb = tmp_path / "ppo.zip", tmp_path / "tb"
    argv = ["train", *V0, *TINY, "--timesteps", str(ROLLOUT), "--tensorboard", str(tb)]
    assert main([*argv, "--out", str(out), "--figure", str(tmp_path / "f.png")]) == 0
    events = list(tb.rglob("events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 0
