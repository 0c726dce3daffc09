"""Two short recorded episodes (forest_v0 and forest_v1), the fixture of test_recorded_episodes.

``python tests/recorded_episodes.py`` rewrites ``tests/data/recorded_episodes.npz``; do that
only when a change of the env's numbers is intended (and say so in the commit).
``OPENBLAS_CORETYPE=Sandybridge python tests/recorded_episodes.py --spread`` prints the
largest difference from the fixture under a forced kernel (how the test's tolerance was
measured; set the variable in that command only, never in tests or CI). Each episode:
20 agents, 60 steps, random actions from a fixed generator (no feedback from the
observation to the actions, so a last-bit difference of another BLAS kernel stays a last-bit
difference), with a reference (the planner's iterates go through BLAS). Stored: every
step's rewards (float64), the observations of every 20th step (float32), the final
positions, one SHA-256 per step over all observations and rewards, and the machine it was
recorded on: the OpenBLAS kernel (threadpoolctl's ``architecture``) and numpy's SIMD dispatch
targets (:func:`simd`). ``NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR"`` in the
command replays an AVX2 recording bit for bit on an AVX-512 machine.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

import swarm_env
from swarm_env.layouts import RandomForestSpec

FIXTURE = Path(__file__).resolve().parent / "data" / "recorded_episodes.npz"
N_AGENTS = 20
STEPS = 60
OBS_EVERY = 20
#: The two episodes: env id and arguments, reset seed.
EPISODES = {
    "v0": ("forest_v0", {"forest": "forest-ii", "reference": "snmm-di"}, 7),
    "v1": ("forest_v1", {"forest_spec": RandomForestSpec(n_trees=(5, 12), radius=(0.3, 0.6))}, 8),
}


def blas_kernel() -> str:
    """OpenBLAS's kernel as threadpoolctl reports it ("" if none)."""
    from threadpoolctl import threadpool_info

    return next(
        (i.get("architecture", "") for i in threadpool_info() if i["user_api"] == "blas"), ""
    )


def simd() -> str:
    """numpy's SIMD dispatch targets in effect, e.g. "X86_V3" or "X86_V3,X86_V4,AVX512_ICL".

    Its float64 loops (exp, log, sums) differ in the last bits between targets: on an
    AVX-512 machine (X86_V4) the rewards differ from an AVX2 (X86_V3) recording by up to
    9e-15 under the same OpenBLAS kernel.
    """
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # numpy < 2
        from numpy.core import _multiarray_umath as umath
    features = umath.__cpu_features__
    return ",".join(t for t in umath.__cpu_dispatch__ if features.get(t))


def _digest(*arrays: np.ndarray) -> np.ndarray:
    """SHA-256 of the arrays' bytes, as 32 uint8."""
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return np.frombuffer(h.digest(), dtype=np.uint8)


def run(name: str) -> dict[str, np.ndarray]:
    """One recorded episode's arrays, as stored in the fixture under ``name + "/" + key``."""
    env_id, kwargs, seed = EPISODES[name]
    env = swarm_env.make(env_id, n_agents=N_AGENTS, max_steps=STEPS, **kwargs)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset_arrays(seed=seed)
    observations, rewards, digests = [obs], [], [_digest(obs)]
    for _ in range(STEPS):
        A = rng.uniform(-1, 1, (N_AGENTS, 2)).astype(np.float32)
        obs, r, term, trunc, _ = env.step_arrays(A)
        observations.append(obs)
        rewards.append(r)
        digests.append(_digest(obs, r))
        if term or trunc:
            break
    return {
        "observations": np.stack(observations[::OBS_EVERY]),
        "rewards": np.stack(rewards),
        "positions": env.positions.copy(),
        "digests": np.stack(digests),
    }


def write() -> None:
    arrays = {f"{name}/{k}": v for name in EPISODES for k, v in run(name).items()}
    arrays["kernel"] = np.array(blas_kernel())
    arrays["simd"] = np.array(simd())
    FIXTURE.parent.mkdir(exist_ok=True)
    np.savez_compressed(FIXTURE, **arrays)
    print(f"{FIXTURE}: {FIXTURE.stat().st_size} bytes, kernel {arrays['kernel']} {arrays['simd']}")


def spread() -> None:
    """Print the largest absolute difference of every stored array from the fixture."""
    with np.load(FIXTURE) as data:
        for name in EPISODES:
            now = run(name)
            for key in ("observations", "rewards", "positions"):
                diff = np.abs(now[key].astype(np.float64) - data[f"{name}/{key}"]).max()
                print(f"{blas_kernel()} {simd()} {name} {key} {diff:.3g}")


if __name__ == "__main__":
    import sys

    spread() if "--spread" in sys.argv[1:] else write()
