"""Training checkpoints: written atomically, read back for ``snmm-swarm train --resume``.

A checkpoint is a stable-baselines3 PPO zip (``model.save``) and, when the run normalises
observations or rewards with ``VecNormalize``, its statistics in a pickle beside it
(:func:`normalization_path`). Both are written into a temporary file in the target's
directory, flushed to disk and ``os.replace``-d over the target
(:func:`snmm_swarm.output.write_atomic`): a kill at any moment leaves either the previous
checkpoint or the new one, never half a zip. The statistics are written before the model,
so a kill between the two replaces leaves statistics one checkpoint newer than the model
(a running mean a few rollouts ahead), never a model without statistics.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Any

from snmm_swarm.output import write_atomic

__all__ = [
    "load_checkpoint",
    "normalization_path",
    "save_checkpoint",
    "save_model",
]


def normalization_path(checkpoint: str | os.PathLike) -> Path:
    """Where the ``VecNormalize`` statistics of ``checkpoint`` live: ``NAME.vecnormalize.pkl``."""
    return Path(checkpoint).with_suffix(".vecnormalize.pkl")


def _durable(path: Path, fill: Any) -> None:
    """``fill(file)`` into ``path`` opened for binary writing, then flush and fsync it."""
    with path.open("wb") as f:
        fill(f)
        f.flush()
        os.fsync(f.fileno())


def save_model(model: Any, path: str | os.PathLike) -> Path:
    """``model.save`` into exactly ``path`` (no ``.zip`` appended), atomically and durably."""
    return write_atomic(path, lambda tmp: _durable(tmp, model.save))


def save_checkpoint(model: Any, path: str | os.PathLike, normalizer: Any = None) -> Path:
    """Save ``model`` to ``path`` and, if given, the ``VecNormalize`` statistics beside it.

    Parameters
    ----------
    model : stable_baselines3.PPO
        The model; its ``num_timesteps`` is saved with it.
    path : str or PathLike
        The checkpoint zip.
    normalizer : stable_baselines3.common.vec_env.VecNormalize, optional
        Its statistics go to :func:`normalization_path` ``(path)``, written first.

    Returns
    -------
    Path
        ``path``.
    """
    if normalizer is not None:
        import pickle

        write_atomic(
            normalization_path(path),
            lambda tmp: _durable(tmp, lambda f: pickle.dump(normalizer, f)),
        )
    return save_model(model, path)


def load_checkpoint(
    path: str | os.PathLike, venv: Any, *, normalize: bool, tensorboard_log: str | None = None
) -> tuple[Any, Any]:
    """A PPO checkpoint to continue training on ``venv``, with its normalisation statistics.

    Parameters
    ----------
    path : str or PathLike
        A zip written by :func:`save_checkpoint` (or any PPO ``model.save``).
    venv : stable_baselines3.common.vec_env.VecEnv
        The run's vector env, not yet normalised; its spaces must equal the checkpoint's (its
        number of slots may differ).
    normalize : bool
        Whether the run normalises: then the statistics beside the checkpoint are loaded
        and wrap ``venv`` (they must exist); otherwise there must be none.
    tensorboard_log : str, optional
        The TensorBoard directory of the continued run (None: none).

    Returns
    -------
    model : stable_baselines3.PPO
        Bound to the returned env, ``num_timesteps`` and hyperparameters as saved.
    env : VecEnv
        ``venv``, or the loaded ``VecNormalize`` around it (in training mode).

    Raises
    ------
    ValueError
        In one line: the file is missing, not a PPO zip, or its spaces differ from the env's;
        the statistics are missing, or present without ``normalize``.
    """
    from stable_baselines3 import PPO
    from stable_baselines3.common.save_util import load_from_zip_file
    from stable_baselines3.common.vec_env import VecNormalize

    path = Path(path)
    where = f"--resume {str(path)!r}"
    if not path.is_file():
        raise ValueError(f"{where}: no such file")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{where}: not a stable-baselines3 zip")
    try:
        data, _, _ = load_from_zip_file(path, device="cpu", load_data=True)
        policy = data["policy_class"]
        saved = {name: data[name] for name in ("observation_space", "action_space")}
    except Exception as exc:  # SB3 raises many kinds for a foreign or damaged zip
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise ValueError(f"{where}: not a loadable PPO checkpoint ({reason})") from None
    if getattr(policy, "__name__", "") != "ActorCriticPolicy":
        raise ValueError(f"{where}: not a PPO MlpPolicy checkpoint (policy {policy!r})")
    for name, space in saved.items():
        if space != getattr(venv, name):
            raise ValueError(
                f"{where}: its {name.replace('_', ' ')} {space} differs from this env's "
                f"{getattr(venv, name)}; resume with the --env it was trained on"
            )
    stats = normalization_path(path)
    env = venv
    if normalize:
        if not stats.is_file():
            raise ValueError(f"{where}: --normalize needs {str(stats)!r}, which does not exist")
        env = VecNormalize.load(str(stats), venv)
        env.training = True
    elif stats.is_file():
        raise ValueError(
            f"{where} was trained with --normalize (found {str(stats)!r}); resume with --normalize"
        )
    try:
        model = PPO.load(path, env=env, device="cpu", tensorboard_log=tensorboard_log)
    except Exception as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise ValueError(f"{where}: not a loadable PPO checkpoint ({reason})") from None
    return model, env
