"""Loading a trained policy from a file: the seam where learned controllers come in.

:func:`load_policy` turns a saved policy into a callable with the same interface as the
baseline controller, ``actions = policy(observations)``. A shared policy acts for every
agent: the live agents' observations are stacked into one batch of shape
(n_agents, obs_dim) and predicted at once. Three kinds of file load:

- the package's policy file (:mod:`agents.policy_file`; ``snmm-swarm train`` writes it):
  weights and a JSON manifest, read with no unpickling at all, so it is safe to take from
  anyone. The manifest's env id and observation length must be the env's;
- a stable-baselines3 zip from elsewhere (``model.save``): its ``data`` holds pickles, and
  unpickling runs whatever code the file's maker put there, so it loads only with
  ``trust_pickle=True`` (``--trust-pickle``); the algorithm is read from the zip itself
  (:func:`sb3_kind`) and a zip of a kind this package cannot run is refused naming it.
  ``snmm-swarm convert-policy --trust-pickle IN OUT`` turns a PPO/A2C one into a policy file;
- an RLlib checkpoint directory (``snmm-swarm train --engine rllib``): RLlib's own format is
  pickles too, so only with ``trust_pickle=True``
  (:func:`agents.rllib_policy.load_rllib_policy`, which needs the ``distributed`` extra).

Without the opt-in a pickle-based file is refused in one line that says why and how to
convert it (:func:`untrusted`), before any byte of it is unpickled.

The name ``pretrained`` (:data:`PRETRAINED`) means the policy shipped in the package,
:data:`PRETRAINED_FILE` in ``agents/pretrained/`` (a policy file; package data, read with
``importlib.resources``); ``pretrained-ppo`` the one shipped before it (:data:`SHIPPED`).
:mod:`agents.policies` resolves every policy name in one place.
"""

from __future__ import annotations

import zipfile
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from agents._observations import live_agents
from agents.policy_file import (
    check_fits,
    check_spaces,
    is_policy_file,
    read_policy_file,
    untrusted,
)
from agents.policy_model import FilePolicy, build_policy
from agents.reasons import exception_reason
from planners.validation import check_bool, check_choice

__all__ = [
    "ALGORITHMS",
    "NO_PRETRAINED",
    "PRETRAINED",
    "PRETRAINED_FILE",
    "SHIPPED",
    "SB3Policy",
    "check_spaces",
    "load_policy",
    "pretrained_resource",
    "sb3_kind",
    "untrusted",
]

#: Algorithms a policy may come from: stable-baselines3's (a zip) and RLlib's PPO (a
#: checkpoint directory, ``ppo`` too).
ALGORITHMS = ("a2c", "ddpg", "dqn", "ppo", "sac", "td3")
#: The policy name meaning the shipped policy.
PRETRAINED = "pretrained"
#: The shipped policy's file name in the package ``agents.pretrained``: residual PPO on
#: the paper's controller, trained wearing the safety shield (README's leaderboard).
PRETRAINED_FILE = "forest_residual_v1_ppo.zip"
#: Every shipped policy by name: ``pretrained`` and the PPO policy shipped before it.
SHIPPED = {PRETRAINED: PRETRAINED_FILE, "pretrained-ppo": "forest_v1_ppo.zip"}
#: The error when no policy is shipped.
NO_PRETRAINED = "no pretrained policy shipped in this installation"

# stable-baselines3's policy modules -> the algorithms whose zips store a class from there.
_POLICY_MODULES = {
    "stable_baselines3.common.policies": ("a2c", "ppo"),
    "stable_baselines3.sac.policies": ("sac",),
    "stable_baselines3.td3.policies": ("ddpg", "td3"),
    "stable_baselines3.dqn.policies": ("dqn",),
}


def pretrained_resource(name: str = PRETRAINED) -> Any:
    """A shipped policy (:data:`SHIPPED`) as a ``resources`` Traversable (it may not exist)."""
    return resources.files("agents.pretrained").joinpath(SHIPPED[name])


class SB3Policy:
    """A stable-baselines3 model acting for every agent with one batched ``predict``.

    Parameters
    ----------
    model : stable_baselines3 BaseAlgorithm
        A loaded model whose observation and action spaces fit the env's per-agent spaces.
    deterministic : bool, default True
        Use the policy's mean action (no exploration noise).
    """

    def __init__(self, model: Any, deterministic: bool = True) -> None:
        self.model = model
        self.deterministic = check_bool(deterministic, "deterministic")

    def __call__(self, observations: dict[str, Any]) -> dict[str, np.ndarray]:
        """One action of shape (2,) float32 per agent in ``observations``."""
        agents = live_agents(observations)
        if not agents:
            return {}
        batch = np.stack([np.asarray(observations[a], dtype=np.float32) for a in agents])
        actions, _ = self.model.predict(batch, deterministic=self.deterministic)
        actions = np.asarray(actions, dtype=np.float32).reshape(len(agents), -1)
        return dict(zip(agents, actions, strict=True))


def _check_name(path: Any) -> None:
    if isinstance(path, str) and path.strip() == "":
        raise ValueError(f"policy {path!r} is empty: give a policy name or a file")
    if not isinstance(path, (str, Path)):
        raise ValueError(f"policy must be a name or a path; got {path!r}")


def load_policy(
    path: str | Path, env: Any, algorithm: str | None = None, *, trust_pickle: bool = False
) -> Any:
    """Load a trained shared policy for ``env``: a policy file, an SB3 zip or an RLlib checkpoint.

    Parameters
    ----------
    path : str or Path
        A policy file (:mod:`agents.policy_file`, written by ``snmm-swarm train``);
        ``"pretrained"`` (:data:`PRETRAINED`): the policy file shipped in the package
        (:func:`pretrained_resource`); with ``trust_pickle``, a ``.zip`` written by
        stable-baselines3's ``model.save(...)`` or an RLlib checkpoint directory
        (:mod:`agents.rllib_policy`).
    env : ParallelEnv
        The environment it will act in; a policy file's env id and observation length must
        be its own (:func:`agents.policy_file.check_fits`), another file's spaces must fit.
    algorithm : str, optional
        One of :data:`ALGORITHMS`: the algorithm the file must hold (an error if it holds
        another). None (default) loads whatever the file holds.
    trust_pickle : bool, default False
        Allow the pickle-based kinds (an SB3 zip, an RLlib checkpoint): unpickling a file runs
        any code hidden in it. Without it they are refused (:func:`untrusted`), unread.

    Returns
    -------
    FilePolicy, SB3Policy or agents.rllib_policy.RLlibPolicy
        ``policy(observations) -> actions``.

    Raises
    ------
    ValueError
        In one line: the file does not exist (for ``pretrained``: :data:`NO_PRETRAINED`), is
        no kind above, is pickle-based without ``trust_pickle``, fails its checksum, holds
        another ``algorithm`` or one this package cannot run, or does not fit the env.
    """
    _check_name(path)
    if algorithm is not None:
        check_choice(algorithm, "algorithm", ALGORITHMS)
    trust_pickle = check_bool(trust_pickle, "trust_pickle")
    if isinstance(path, str) and path in SHIPPED:
        resource = pretrained_resource(path)
        if not resource.is_file():
            raise ValueError(NO_PRETRAINED)
        with resources.as_file(resource) as file:  # a real file even from a zipped package
            return _load_policy_file(file, env, algorithm)
    path = Path(path)
    if path.is_dir():
        from agents.rllib_policy import load_rllib_policy

        return load_rllib_policy(path, env, algorithm=algorithm, trust_pickle=trust_pickle)
    if not path.is_file():
        raise ValueError(f"policy file {str(path)!r} does not exist")
    if is_policy_file(path):
        return _load_policy_file(path, env, algorithm)
    if not _is_sb3_zip(path):
        raise ValueError(
            f"policy file {str(path)!r} is not a policy file (nor a stable-baselines3 zip or "
            "an RLlib checkpoint directory)"
        )
    if not trust_pickle:
        raise untrusted(path, "a stable-baselines3 zip")
    return _load_sb3_zip(path, env, algorithm)


def _is_sb3_zip(path: Path) -> bool:
    """Whether ``path`` is a zip with stable-baselines3's ``data`` member (names only read)."""
    try:
        with zipfile.ZipFile(path) as zf:
            return "data" in zf.namelist()
    except (OSError, zipfile.BadZipFile):
        return False


def _load_policy_file(path: Path, env: Any, algorithm: str | None) -> FilePolicy:
    what = f"policy file {str(path)!r}"
    _sb3()
    file = read_policy_file(path)
    kind = file.manifest["algorithm"]
    if algorithm is not None and kind != algorithm:
        raise ValueError(f"{what} holds a {kind.upper()} policy, not {algorithm.upper()}")
    check_fits(file.manifest, env, what)
    return FilePolicy(build_policy(file), file.manifest)


def _sb3() -> Any:
    try:
        import safetensors  # noqa: F401 - a policy file's weights
        import stable_baselines3
    except ImportError as exc:  # pragma: no cover - the learn extra is missing
        raise ValueError(
            f"loading a policy needs {exc.name}: pip install 'snmm-swarm[learn]'"
        ) from None
    return stable_baselines3


def sb3_kind(path: str | Path, *, trust_pickle: bool = False) -> str:
    """The algorithm a stable-baselines3 zip holds, read from the zip (a name in ALGORITHMS).

    A zip stores no algorithm name, but its ``data`` (read with stable-baselines3's
    ``save_util.load_from_zip_file``) holds the policy class and the algorithm's settings.
    The class's module narrows the kind (``common.policies``: A2C or PPO; ``sac.policies``:
    SAC; ``td3.policies``: TD3 or DDPG; ``dqn.policies``: DQN) and the settings only one of
    them saves decide the rest: PPO saves ``clip_range``, A2C does not; DDPG is TD3 with
    ``policy_delay`` 1 and ``target_noise_clip`` 0.

    Reading ``data`` unpickles it: only with ``trust_pickle``.

    Raises
    ------
    ValueError
        Without ``trust_pickle`` (:func:`untrusted`); if the zip cannot be read, or its policy
        class is not stable-baselines3's own (e.g. sb3-contrib's RecurrentPPO or TQC), naming
        the class.
    """
    path = Path(path)
    if not check_bool(trust_pickle, "trust_pickle"):
        raise untrusted(path, "a stable-baselines3 zip")
    _sb3()
    from stable_baselines3.common.save_util import load_from_zip_file

    try:
        data, _, _ = load_from_zip_file(path, device="cpu", load_data=True)
    except ImportError as exc:  # the stored class lives in a package that is not installed
        raise ValueError(
            f"policy file {str(path)!r} holds a policy of a kind this package cannot load: "
            f"its class needs {exc.name or exc} (not a stable-baselines3 algorithm)"
        ) from None
    except Exception as exc:  # SB3 raises many kinds on a foreign or damaged file
        reason = exception_reason(exc)
        raise ValueError(
            f"policy file {str(path)!r} could not be loaded as a stable-baselines3 zip: "
            f"{type(exc).__name__}: {reason}"
        ) from None
    policy_class = (data or {}).get("policy_class")
    if not isinstance(policy_class, type):
        raise ValueError(
            f"policy file {str(path)!r} could not be loaded as a stable-baselines3 zip: "
            "its data names no policy class"
        )
    module = policy_class.__module__
    kinds = _POLICY_MODULES.get(module)
    if kinds is None:
        raise ValueError(
            f"policy file {str(path)!r} holds a {module}.{policy_class.__qualname__} policy, "
            f"not one of stable-baselines3's {', '.join(a.upper() for a in ALGORITHMS)}: "
            "this package cannot load it"
        )
    if kinds == ("a2c", "ppo"):
        return "ppo" if "clip_range" in data else "a2c"
    if kinds == ("ddpg", "td3"):
        ddpg = data.get("policy_delay") == 1 and data.get("target_noise_clip") == 0.0
        return "ddpg" if ddpg else "td3"
    return kinds[0]


def _load_sb3_zip(path: Path, env: Any, algorithm: str | None) -> SB3Policy:
    """A foreign stable-baselines3 zip (the caller has the user's trust to unpickle it)."""
    kind = sb3_kind(path, trust_pickle=True)
    if algorithm is not None and kind != algorithm:
        raise ValueError(
            f"policy file {str(path)!r} holds a stable-baselines3 {kind.upper()} model, "
            f"not {algorithm.upper()}"
        )
    cls = getattr(_sb3(), kind.upper())
    try:
        model = cls.load(path, device="cpu")
    except Exception as exc:  # SB3 raises many kinds on a foreign or damaged file
        reason = exception_reason(exc)
        raise ValueError(
            f"policy file {str(path)!r} could not be loaded as a stable-baselines3 "
            f"{kind.upper()} model: {type(exc).__name__}: {reason}"
        ) from None
    check_spaces(model.observation_space, model.action_space, env, f"policy file {str(path)!r}")
    return SB3Policy(model)
