"""The shipped policy in its new format acts as the stable-baselines3 zip it was made from.

The ``pretrained-ppo`` policy (``pretrained`` until the residual policy replaced it) used
to ship as stable-baselines3's pickle-based zip; it now ships as a policy file (safetensors
and a JSON manifest, nothing unpickled). The old zip is taken
from the repository's history (``git show``; the tests skip without the history) and loaded
with the opt-in: its actions on the same observations, and the suite's rows it produces,
must be those of the new file bit for bit.
"""

import subprocess
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents import load_policy, make_policy
from agents.benchmark import EPISODE_SEEDS, SUITE, BenchmarkSuite, run_suite
from swarm_env import forest_v1

ROOT = Path(__file__).resolve().parents[1]
#: A commit at which agents/pretrained/forest_v1_ppo.zip was still stable-baselines3's zip.
OLD_COMMIT = "6ff4292"
OLD_PATH = "agents/pretrained/forest_v1_ppo.zip"


@pytest.fixture(scope="module")
def old_zip(tmp_path_factory):
    """The shipped policy as it was: stable-baselines3's zip (from the git history)."""
    try:
        shown = subprocess.run(
            ["git", "-C", str(ROOT), "show", f"{OLD_COMMIT}:{OLD_PATH}"],
            capture_output=True,
            check=False,
            timeout=60,
        )
    except (OSError, subprocess.TimeoutExpired):
        pytest.skip("no git to read the old shipped zip from the history")
    if shown.returncode != 0 or not shown.stdout.startswith(b"PK"):
        pytest.skip(f"the history has no {OLD_COMMIT} (a shallow clone?)")
    out = tmp_path_factory.mktemp("old") / "forest_v1_ppo.zip"
    out.write_bytes(shown.stdout)
    return out


def _observations(env, n_random=2000, seed=0):
    """The suite's first start (every agent) and uniform draws from the observation box."""
    batches = []
    for s in EPISODE_SEEDS:
        observations, _ = env.reset(seed=s)
        batches.append(np.stack([observations[a] for a in env.agents]))
    space = env.observation_space(env.possible_agents[0])
    rng = np.random.default_rng(seed)
    low, high = np.maximum(space.low, -10.0), np.minimum(space.high, 10.0)
    batches.append(rng.uniform(low, high, (n_random, space.shape[0])).astype(space.dtype))
    return np.concatenate(batches)


def _act(policy, batch):
    names = [f"agent_{i}" for i in range(len(batch))]
    actions = policy(dict(zip(names, batch, strict=True)))
    return np.stack([actions[n] for n in names])


def test_the_two_formats_act_alike_bit_for_bit(old_zip):
    env = forest_v1.parallel_env(n_agents=300, forest="forest-i")
    batch = _observations(env)
    new = make_policy("pretrained-ppo", env)
    old = load_policy(old_zip, env, trust_pickle=True)
    ours = _act(new, batch)
    assert ours.shape == (len(batch), 2) and ours.dtype == np.float32
    assert np.array_equal(ours, _act(old, batch))
    assert np.array_equal(ours, _act(new, batch))  # deterministic
    assert np.array_equal(ours, _act(make_policy("pretrained-ppo", env), batch))  # a fresh load
    assert len(np.unique(ours, axis=0)) > len(batch) // 2  # not a constant answer
    env.close()


@pytest.mark.slow
def test_the_two_formats_give_the_same_suite_rows(old_zip):
    # Forest-II and two held-out layouts, both episode seeds, 100 agents
    suite = BenchmarkSuite("forest-suite-v1-parity", SUITE.layouts[1:4], EPISODE_SEEDS)
    kwargs = {"n_agents": 100, "workers": 1, "progress": False, "suite": suite}
    new = run_suite("pretrained-ppo", **kwargs)
    old = run_suite(str(old_zip), trust_pickle=True, **kwargs)
    assert len(new) == len(old) == 6
    for a, b in zip(new, old, strict=True):
        assert a.pop("policy") == "pretrained-ppo" and b.pop("policy") == str(old_zip)
        assert a == b
