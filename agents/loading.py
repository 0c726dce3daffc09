"""Loading a trained policy from a file: the seam where learned controllers come in.

:func:`load_policy` turns a saved policy into a callable with the same interface as the
baseline controller, ``actions = policy(observations)``. A shared policy acts for every
agent: the live agents' observations are stacked into one batch of shape
(n_agents, obs_dim) and predicted at once. Two kinds of file load:

- a stable-baselines3 zip (``snmm-swarm train``): the algorithm is read from the zip itself
  (:func:`sb3_kind`: the policy class stored in its ``data`` and the settings only that
  algorithm saves), the model is loaded with that algorithm's class, and a zip of a kind
  this package cannot run (another library's policy class) is refused naming it;
- an RLlib checkpoint directory (``snmm-swarm train --engine rllib``):
  :func:`agents.rllib_policy.load_rllib_policy`, which needs the ``distributed`` extra.

To add another kind of learned controller, add a loader and a branch in :func:`load_policy`;
the evaluation harness needs nothing else.

The name ``pretrained`` (:data:`PRETRAINED`) means the policy shipped in the package,
:data:`PRETRAINED_FILE` in ``agents/pretrained/`` (package data, read with
``importlib.resources``).
"""

from __future__ import annotations

import zipfile
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from agents._observations import live_agents
from planners.validation import check_bool, check_choice

__all__ = [
    "ALGORITHMS",
    "NO_PRETRAINED",
    "PRETRAINED",
    "PRETRAINED_FILE",
    "SB3Policy",
    "check_spaces",
    "load_policy",
    "pretrained_resource",
    "sb3_kind",
]

#: Algorithms a policy may come from: stable-baselines3's (a zip) and RLlib's PPO (a
#: checkpoint directory, ``ppo`` too).
ALGORITHMS = ("a2c", "ddpg", "dqn", "ppo", "sac", "td3")
#: The policy name meaning the shipped policy.
PRETRAINED = "pretrained"
#: The shipped policy's file name in the package ``agents.pretrained``.
PRETRAINED_FILE = "forest_v1_ppo.zip"
#: The error when no policy is shipped.
NO_PRETRAINED = "no pretrained policy shipped in this installation"

# stable-baselines3's policy modules -> the algorithms whose zips store a class from there.
_POLICY_MODULES = {
    "stable_baselines3.common.policies": ("a2c", "ppo"),
    "stable_baselines3.sac.policies": ("sac",),
    "stable_baselines3.td3.policies": ("ddpg", "td3"),
    "stable_baselines3.dqn.policies": ("dqn",),
}


def pretrained_resource() -> Any:
    """The shipped policy as an ``importlib.resources`` Traversable (it may not exist)."""
    return resources.files("agents.pretrained").joinpath(PRETRAINED_FILE)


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


def check_spaces(observation_space: Any, action_space: Any, env: Any, what: str) -> None:
    """Refuse a policy whose per-agent spaces differ from ``env``'s (type and shape).

    Raises
    ------
    ValueError
        Naming ``what`` (the file), the space that differs, and both spaces.
    """
    agent = env.possible_agents[0]
    pairs = (
        ("observation", observation_space, env.observation_space(agent)),
        ("action", action_space, env.action_space(agent)),
    )
    for name, theirs, ours in pairs:
        if type(theirs) is not type(ours) or getattr(theirs, "shape", None) != ours.shape:
            raise ValueError(
                f"{what} does not fit this environment: its {name} space "
                f"is {type(theirs).__name__}{getattr(theirs, 'shape', '')}, the environment's "
                f"is {type(ours).__name__}{ours.shape} (train it with the same env and "
                "observation settings: n_tree_obs, n_neighbour_obs, and n_agents > "
                "n_neighbour_obs)"
            )


def load_policy(path: str | Path, env: Any, algorithm: str | None = None) -> Any:
    """Load a trained shared policy for ``env``: a stable-baselines3 zip or an RLlib checkpoint.

    Parameters
    ----------
    path : str or Path
        A ``.zip`` written by stable-baselines3's ``model.save(...)``; a directory written by
        ``snmm-swarm train --engine rllib`` (:mod:`agents.rllib_policy`); or ``"pretrained"``
        (:data:`PRETRAINED`): the PPO policy shipped in the package
        (:func:`pretrained_resource`).
    env : ParallelEnv
        The environment it will act in; its per-agent spaces must match the policy's.
    algorithm : str, optional
        One of :data:`ALGORITHMS`: the algorithm the file must hold (an error if it holds
        another). None (default) loads whatever the file holds (:func:`sb3_kind`).

    Returns
    -------
    SB3Policy or agents.rllib_policy.RLlibPolicy
        ``policy(observations) -> actions``.

    Raises
    ------
    ValueError
        If the file does not exist (for ``pretrained``: :data:`NO_PRETRAINED`), is neither a
        stable-baselines3 zip nor an RLlib checkpoint, holds a policy of another kind than
        ``algorithm`` or one this package cannot run, or its spaces do not fit the env's.
    """
    if algorithm is not None:
        check_choice(algorithm, "algorithm", ALGORITHMS)
    if isinstance(path, str) and path == PRETRAINED:
        resource = pretrained_resource()
        if not resource.is_file():
            raise ValueError(NO_PRETRAINED)
        with resources.as_file(resource) as file:  # a real file even from a zipped package
            return _load_file(file, env, algorithm)
    path = Path(path)
    if path.is_dir():
        from agents.rllib_policy import load_rllib_policy

        return load_rllib_policy(path, env, algorithm=algorithm)
    return _load_file(path, env, algorithm)


def _sb3() -> Any:
    try:
        import stable_baselines3
    except ImportError as exc:  # pragma: no cover - the learn extra is missing
        raise ValueError(
            "loading a policy file needs stable-baselines3: pip install 'snmm-swarm[learn]'"
        ) from exc
    return stable_baselines3


def sb3_kind(path: str | Path) -> str:
    """The algorithm a stable-baselines3 zip holds, read from the zip (a name in ALGORITHMS).

    A zip stores no algorithm name, but its ``data`` (read with stable-baselines3's
    ``save_util.load_from_zip_file``) holds the policy class and the algorithm's settings.
    The class's module narrows the kind (``common.policies``: A2C or PPO; ``sac.policies``:
    SAC; ``td3.policies``: TD3 or DDPG; ``dqn.policies``: DQN) and the settings only one of
    them saves decide the rest: PPO saves ``clip_range``, A2C does not; DDPG is TD3 with
    ``policy_delay`` 1 and ``target_noise_clip`` 0.

    Raises
    ------
    ValueError
        If the zip cannot be read, or its policy class is not stable-baselines3's own (e.g.
        sb3-contrib's RecurrentPPO or TQC), naming the class.
    """
    path = Path(path)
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
        reason = " ".join(str(exc).split()) or type(exc).__name__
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


def _load_file(path: Path, env: Any, algorithm: str | None) -> SB3Policy:
    if not path.is_file():
        raise ValueError(f"policy file {str(path)!r} does not exist")
    if not zipfile.is_zipfile(path):
        raise ValueError(
            f"policy file {str(path)!r} is not a stable-baselines3 zip (nor an RLlib "
            "checkpoint directory)"
        )
    kind = sb3_kind(path)
    if algorithm is not None and kind != algorithm:
        raise ValueError(
            f"policy file {str(path)!r} holds a stable-baselines3 {kind.upper()} model, "
            f"not {algorithm.upper()}"
        )
    cls = getattr(_sb3(), kind.upper())
    try:
        model = cls.load(path, device="cpu")
    except Exception as exc:  # SB3 raises many kinds on a foreign or damaged file
        raise ValueError(
            f"policy file {str(path)!r} could not be loaded as a stable-baselines3 "
            f"{kind.upper()} model: {type(exc).__name__}: {exc}"
        ) from exc
    check_spaces(model.observation_space, model.action_space, env, f"policy file {str(path)!r}")
    return SB3Policy(model)
