"""forest_v0 and forest_v1 replay their recorded episodes (tests/data/recorded_episodes.npz).

On the machine the fixture was recorded on (the same OpenBLAS kernel, threadpoolctl's
``architecture``, and the same numpy SIMD dispatch targets), every step's observations and
rewards are bit-identical (one digest per step). Under another kernel the planner's iterates
differ in their last bits, and under other SIMD targets numpy's float64 loops do: the
reference-pull columns and the progress rewards must agree within :data:`TOLERANCE`,
measured by ``OPENBLAS_CORETYPE=K python tests/recorded_episodes.py --spread`` (see the
constant).
"""

import numpy as np
import pytest

from tests.recorded_episodes import EPISODES, FIXTURE, blas_kernel, run, simd

#: Largest absolute difference allowed under another BLAS kernel than the recording's.
#: Measured on a Haswell machine (the recording's kernel) with OPENBLAS_CORETYPE=Sandybridge,
#: Prescott (OpenBLAS runs Katmai), Nehalem, Zen and SkylakeX (both run Haswell there) forced
#: in the command, also with NPY_DISABLE_CPU_FEATURES=X86_V3: the largest difference was 0
#: (these episodes' plans and observations do not move with the kernel). 1e-5 leaves room for
#: kernels not available there: about 5 float32 ulps of the largest observation (30 m).
#: On an AVX-512 machine (numpy's X86_V4 targets) against the AVX2 recording, Haswell
#: kernel both: 9e-15 in the rewards, 0 in the observations and positions.
TOLERANCE = 1e-5


@pytest.fixture(scope="module")
def recorded():
    with np.load(FIXTURE) as data:
        return {k: data[k] for k in data.files}


@pytest.mark.parametrize("name", sorted(EPISODES))
def test_episode_replays_the_recording(name, recorded):
    now = run(name)
    same_kernel = blas_kernel() == str(recorded["kernel"]) and simd() == str(recorded["simd"])
    for key in ("observations", "rewards", "positions"):
        want = recorded[f"{name}/{key}"]
        assert now[key].shape == want.shape, key
        if same_kernel:
            np.testing.assert_array_equal(now[key], want, err_msg=key)
        else:
            np.testing.assert_allclose(now[key], want, rtol=0, atol=TOLERANCE, err_msg=key)
    if same_kernel:
        differ = np.flatnonzero((now["digests"] != recorded[f"{name}/digests"]).any(axis=1))
        assert differ.size == 0, f"step {differ[:1]} differs from the recording"


def test_the_recording_can_tell_a_changed_env():
    """A changed reward weight moves the rewards: the comparison is not vacuous."""
    with np.load(FIXTURE) as data:
        want = data["v0/rewards"]
    env_id, kwargs, seed = EPISODES["v0"]
    import swarm_env

    env = swarm_env.make(
        env_id, n_agents=want.shape[1], max_steps=want.shape[0],
        reward_weights=swarm_env.RewardWeights(agent_contact=0.2), **kwargs,
    )  # fmt: skip
    rng = np.random.default_rng(seed)
    env.reset_arrays(seed=seed)
    rewards = [env.step_arrays(rng.uniform(-1, 1, (want.shape[1], 2)).astype(np.float32))[1]
               for _ in range(want.shape[0])]  # fmt: skip
    assert np.abs(np.stack(rewards) - want).max() > TOLERANCE
