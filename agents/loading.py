"""Loading a trained policy from a file: the seam where learned controllers come in.

:func:`load_policy` turns a stable-baselines3 zip (as written by ``snmm-swarm train``)
into a callable with the same interface as the baseline controller,
``actions = policy(observations)``. A shared policy acts for every agent: the live agents'
observations are stacked into one batch of shape (n_agents, obs_dim) and predicted at once.
To add another kind of learned controller, add a loader here and a branch in
:func:`load_policy`; the evaluation harness needs nothing else.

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
    "load_policy",
    "pretrained_resource",
]

#: stable-baselines3 algorithms a policy file may come from.
ALGORITHMS = ("a2c", "ppo", "sac", "td3")
#: The policy name meaning the shipped policy.
PRETRAINED = "pretrained"
#: The shipped policy's file name in the package ``agents.pretrained``.
PRETRAINED_FILE = "forest_v1_ppo.zip"
#: The error when no policy is shipped.
NO_PRETRAINED = "no pretrained policy shipped in this installation"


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


def _check_spaces(model: Any, env: Any, path: Path) -> None:
    agent = env.possible_agents[0]
    pairs = (
        ("observation", model.observation_space, env.observation_space(agent)),
        ("action", model.action_space, env.action_space(agent)),
    )
    for what, theirs, ours in pairs:
        if type(theirs) is not type(ours) or getattr(theirs, "shape", None) != ours.shape:
            raise ValueError(
                f"policy file {str(path)!r} does not fit this environment: its {what} space "
                f"is {type(theirs).__name__}{getattr(theirs, 'shape', '')}, the environment's "
                f"is {type(ours).__name__}{ours.shape} (train it with the same forest_v0 "
                "observation settings: n_tree_obs, n_neighbour_obs, and n_agents > "
                "n_neighbour_obs)"
            )


def load_policy(path: str | Path, env: Any, algorithm: str = "ppo") -> SB3Policy:
    """Load a trained shared policy for ``env`` from a stable-baselines3 zip.

    Parameters
    ----------
    path : str or Path
        The ``.zip`` written by ``model.save(...)``, or ``"pretrained"``
        (:data:`PRETRAINED`): the PPO policy shipped in the package
        (:func:`pretrained_resource`).
    env : ParallelEnv
        The environment it will act in; its per-agent spaces must match the model's.
    algorithm : str, default "ppo"
        One of :data:`ALGORITHMS`.

    Returns
    -------
    SB3Policy

    Raises
    ------
    ValueError
        If the file does not exist (for ``pretrained``: :data:`NO_PRETRAINED`), is not a
        stable-baselines3 zip of that algorithm, or its spaces do not fit the environment's.
    """
    check_choice(algorithm, "algorithm", ALGORITHMS)
    if isinstance(path, str) and path == PRETRAINED:
        resource = pretrained_resource()
        if not resource.is_file():
            raise ValueError(NO_PRETRAINED)
        with resources.as_file(resource) as file:  # a real file even from a zipped package
            return _load_file(file, env, "ppo")
    return _load_file(Path(path), env, algorithm)


def _load_file(path: Path, env: Any, algorithm: str) -> SB3Policy:
    if not path.is_file():
        raise ValueError(f"policy file {str(path)!r} does not exist")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"policy file {str(path)!r} is not a stable-baselines3 zip")
    try:
        import stable_baselines3
    except ImportError as exc:  # pragma: no cover - the learn extra is missing
        raise ValueError(
            "loading a policy file needs stable-baselines3: pip install 'snmm-swarm[learn]'"
        ) from exc
    cls = getattr(stable_baselines3, algorithm.upper())
    try:
        model = cls.load(path, device="cpu")
    except Exception as exc:  # SB3 raises many kinds on a foreign or damaged file
        raise ValueError(
            f"policy file {str(path)!r} could not be loaded as a stable-baselines3 "
            f"{algorithm.upper()} model: {type(exc).__name__}: {exc}"
        ) from exc
    _check_spaces(model, env, path)
    return SB3Policy(model)
