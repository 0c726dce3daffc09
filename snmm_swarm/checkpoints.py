"""Training checkpoints: policy files written atomically, read back for ``train --resume``.

A checkpoint is the package's policy file (:mod:`agents.policy_file`): one zip of a JSON
manifest and the weights in safetensors, holding everything ``--resume`` needs as numbers:
PPO's settings, the policy's weights, Adam's state, ``num_timesteps`` and, with
``--normalize``, ``VecNormalize``'s running statistics; plus the env id and settings and the
training command. It is written into a temporary file in the target's directory, flushed to
disk and ``os.replace``-d over the target (:func:`snmm_swarm.output.write_atomic`): a kill at
any moment leaves either the previous checkpoint or the new one, never half a zip.

:func:`load_checkpoint` reads it with no unpickling. A stable-baselines3 zip from elsewhere
(and its ``NAME.vecnormalize.pkl`` beside it, :func:`normalization_path`) is pickles: it is
read only with ``trust_pickle=True`` (``--trust-pickle``), and every way such a file can be
broken (truncated, empty, another class) is a one-line ``ValueError``.
"""

from __future__ import annotations

import dataclasses
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from agents.policy_file import (
    ACTIVATIONS,
    box_from_json,
    is_policy_file,
    policy_file_bytes,
    read_policy_file,
    untrusted,
)
from agents.policy_model import (
    manifest_from_model,
    model_tensors,
    normalizer_from_json,
    policy_class,
)
from agents.reasons import exception_reason
from snmm_swarm.output import write_atomic

__all__ = [
    "load_checkpoint",
    "normalization_path",
    "save_checkpoint",
    "training_manifest",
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


def _write(path: str | os.PathLike, data: bytes) -> Path:
    """``data`` into exactly ``path``, atomically and durably."""
    return write_atomic(path, lambda tmp: _durable(tmp, lambda f: f.write(data)))


def training_manifest(env: Any, ppo: Any, *, timesteps: int, seed: int) -> dict[str, Any]:
    """The manifest fields of a ``snmm-swarm train`` run: env id, env settings, the command.

    Parameters
    ----------
    env : snmm_swarm.train.EnvSettings
    ppo : snmm_swarm.train.PPOSettings
    timesteps, seed : int

    Returns
    -------
    dict
        ``env_id`` (``env.env``), ``env_config`` (the env settings' fields, JSON-able) and
        ``command``: the argv that repeats the run (``snmm-swarm train --FIELD VALUE ...``).
    """
    argv = ["snmm-swarm", "train"]
    for settings in (env, ppo):
        for field in dataclasses.fields(settings):
            value = getattr(settings, field.name)
            flag = "--" + field.name.replace("_", "-")
            if isinstance(value, bool):
                argv += [flag] if value else []
            elif isinstance(value, tuple):
                argv += [flag, ",".join(str(v) for v in value)]
            elif value is not None:
                argv += [flag, str(value)]
    argv += ["--timesteps", str(timesteps), "--seed", str(seed)]
    config = {k: v for k, v in dataclasses.asdict(env).items() if k != "env"}
    return {"env_id": env.env, "env_config": config, "command": argv}


def save_checkpoint(
    model: Any,
    path: str | os.PathLike,
    normalizer: Any = None,
    *,
    manifest: dict[str, Any] | None = None,
) -> Path:
    """Save ``model`` (and the normalisation statistics) to ``path`` as one policy file.

    Parameters
    ----------
    model : stable_baselines3.PPO
        The model; its weights, Adam's state, settings and ``num_timesteps`` are saved.
    path : str or PathLike
        The checkpoint zip.
    normalizer : stable_baselines3.common.vec_env.VecNormalize, optional
        Its running statistics go into the manifest, as numbers.
    manifest : dict, optional
        ``env_id``, ``env_config`` (JSON-able env keyword arguments) and ``command`` (the
        argv) of the run (:func:`training_manifest`); absent ones are recorded as unknown.

    Returns
    -------
    Path
        ``path``.
    """
    extra = manifest or {}
    document = manifest_from_model(
        model,
        normalizer,
        env_id=extra.get("env_id"),
        env_config=extra.get("env_config"),
        command=extra.get("command"),
    )
    return _write(path, policy_file_bytes(document, model_tensors(model)))


def load_checkpoint(
    path: str | os.PathLike,
    venv: Any,
    *,
    normalize: bool,
    tensorboard_log: str | None = None,
    trust_pickle: bool = False,
) -> tuple[Any, Any]:
    """A PPO checkpoint to continue training on ``venv``, with its normalisation statistics.

    Parameters
    ----------
    path : str or PathLike
        A policy file written by :func:`save_checkpoint`; with ``trust_pickle``, a PPO zip
        from stable-baselines3's ``model.save`` (and its :func:`normalization_path`).
    venv : stable_baselines3.common.vec_env.VecEnv
        The run's vector env, not yet normalised; its spaces must equal the checkpoint's (its
        number of slots may differ).
    normalize : bool
        Whether the run normalises: then the checkpoint's statistics wrap ``venv`` (it must
        hold some); otherwise it must hold none.
    tensorboard_log : str, optional
        The TensorBoard directory of the continued run (None: none).
    trust_pickle : bool, default False
        Allow a stable-baselines3 zip and its pickled statistics (unpickling runs any code
        hidden in them).

    Returns
    -------
    model : stable_baselines3.PPO
        Bound to the returned env, ``num_timesteps``, weights, Adam's state and settings as
        saved.
    env : VecEnv
        ``venv``, or a ``VecNormalize`` around it with the saved statistics (training mode).

    Raises
    ------
    ValueError
        In one line: the file is missing, not a checkpoint, pickle-based without
        ``trust_pickle``, damaged, or its spaces differ from the env's; the statistics are
        missing, damaged, or present without ``normalize``.
    """
    path = Path(path)
    where = f"--resume {str(path)!r}"
    if str(path) in ("", "."):
        raise ValueError(f"--resume {str(path)!r}: not a file name")
    if not path.is_file():
        raise ValueError(f"{where}: no such file")
    if is_policy_file(path):
        return _resume_policy_file(path, venv, normalize, tensorboard_log, where)
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{where}: not a policy file (nor a stable-baselines3 zip)")
    if not trust_pickle:
        raise ValueError(f"{where}: {untrusted(path, 'a stable-baselines3 zip')}")
    return _resume_sb3_zip(path, venv, normalize, tensorboard_log, where)


def _mismatch(where: str, manifest: dict[str, Any], venv: Any) -> str:
    ours = int(np.prod(venv.observation_space.shape))
    theirs = manifest["observation"]["length"]
    env = manifest.get("env_id") or "an unnamed env"
    return (
        f"{where} was trained on {env} ({theirs} observations, actions "
        f"{tuple(manifest['action']['space']['shape'])}) and cannot continue on this env "
        f"({ours} observations, actions {venv.action_space.shape}); resume with the --env it "
        "was trained on"
    )


def _resume_policy_file(
    path: Path, venv: Any, normalize: bool, tensorboard_log: str | None, where: str
) -> tuple[Any, Any]:
    """PPO rebuilt from a policy file's manifest and tensors (nothing unpickled)."""
    import torch
    from stable_baselines3 import PPO

    try:
        file = read_policy_file(path)
        manifest = file.manifest
        spaces = [box_from_json(manifest[k]["space"], where) for k in ("observation", "action")]
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{where}: {exc}") from None
    if manifest["algorithm"] != "ppo" or not manifest.get("hyperparameters"):
        raise ValueError(f"{where}: not a PPO checkpoint with constant settings (cannot resume)")
    if spaces != [venv.observation_space, venv.action_space]:
        raise ValueError(_mismatch(where, manifest, venv))
    stats = manifest.get("normalization")
    if normalize and stats is None:
        raise ValueError(f"{where}: --normalize needs its statistics; it was trained without")
    if stats is not None and not normalize:
        raise ValueError(f"{where} was trained with --normalize; resume with --normalize")
    env = venv if stats is None else normalizer_from_json(stats, venv, where)  # training mode
    settings = manifest["policy"]
    cls, extra = policy_class(settings, where)
    policy_kwargs = {
        **extra,
        "net_arch": settings["net_arch"],
        "activation_fn": getattr(torch.nn, ACTIVATIONS[settings["activation"]]),
        "log_std_init": settings["log_std_init"],
        "ortho_init": settings["ortho_init"],
        "share_features_extractor": settings["share_features_extractor"],
    }
    hyper = manifest["hyperparameters"]
    try:
        model = PPO(
            cls,
            env,
            device="cpu",
            verbose=0,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            **hyper,
        )
        model.policy.load_state_dict(file.section("policy"), strict=True)
        model.policy.optimizer.load_state_dict(_optimizer_state(file))
    except (TypeError, ValueError, RuntimeError, KeyError) as exc:
        reason = exception_reason(exc)
        raise ValueError(f"{where}: its weights do not fit its settings ({reason})") from None
    model.num_timesteps = int(manifest["num_timesteps"])
    model._n_updates = int(manifest.get("n_updates", 0))
    return model, env


def _optimizer_state(file: Any) -> dict[str, Any]:
    """Adam's ``state_dict`` from the file's tensors and the manifest's ``param_groups``."""
    state: dict[int, dict[str, Any]] = {}
    for name, tensor in file.section("optimizer").items():
        index, _, key = name.partition("/")
        state.setdefault(int(index), {})[key] = tensor
    groups = [dict(g) for g in file.manifest["optimizer"]["param_groups"]]
    for group in groups:
        if "betas" in group:
            group["betas"] = tuple(group["betas"])
    return {"state": state, "param_groups": groups}


def _resume_sb3_zip(
    path: Path, venv: Any, normalize: bool, tensorboard_log: str | None, where: str
) -> tuple[Any, Any]:
    """A foreign PPO zip (the user trusts it): SB3's own loaders, every failure one line."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.save_util import load_from_zip_file

    try:
        data, _, _ = load_from_zip_file(path, device="cpu", load_data=True)
        policy = data["policy_class"]
        saved = {name: data[name] for name in ("observation_space", "action_space")}
    except Exception as exc:  # SB3 raises many kinds for a foreign or damaged zip
        reason = exception_reason(exc)
        raise ValueError(f"{where}: not a loadable PPO checkpoint ({reason})") from None
    if getattr(policy, "__name__", "") != "ActorCriticPolicy":
        raise ValueError(f"{where}: not a PPO MlpPolicy checkpoint (policy {policy!r})")
    for name, space in saved.items():
        if space != getattr(venv, name):
            theirs, ours = getattr(space, "shape", "?"), getattr(venv, name).shape
            what = name.replace("_", " ")
            if theirs == ours:  # the bounds or the dtype: named, the arrays never printed
                raise ValueError(
                    f"{where}: its {what} {_difference(space, getattr(venv, name))}; resume "
                    "with the --env and settings it was trained with"
                )
            raise ValueError(
                f"{where}: its {what} of shape {theirs} differs from this "
                f"env's {ours}; resume with the --env it was trained on"
            )
    stats = normalization_path(path)
    env = venv
    if normalize:
        if not stats.is_file():
            raise ValueError(f"{where}: --normalize needs {str(stats)!r}, which does not exist")
        env = _load_vecnormalize(stats, venv)
    elif stats.is_file():
        raise ValueError(
            f"{where} was trained with --normalize (found {str(stats)!r}); resume with --normalize"
        )
    try:
        model = PPO.load(path, env=env, device="cpu", tensorboard_log=tensorboard_log)
    except Exception as exc:
        reason = exception_reason(exc)
        raise ValueError(f"{where}: not a loadable PPO checkpoint ({reason})") from None
    return model, env


def _difference(theirs: Any, ours: Any) -> str:
    """How two spaces of one shape differ, in a few words (type, dtype, or which bounds)."""
    if type(theirs) is not type(ours):
        return f"is a {type(theirs).__name__}, this env's a {type(ours).__name__}"
    if getattr(theirs, "dtype", None) != getattr(ours, "dtype", None):
        return f"has dtype {theirs.dtype}, this env's {ours.dtype}"
    try:
        low_a, high_a, low_b, high_b = (
            np.asarray(x, dtype=np.float64).ravel()
            for x in (theirs.low, theirs.high, ours.low, ours.high)
        )
        differ = np.flatnonzero((low_a != low_b) | (high_a != high_b))
    except (AttributeError, TypeError, ValueError):
        return f"of shape {ours.shape} differs from this env's"
    if differ.size == 0:
        return f"of shape {ours.shape} differs from this env's"
    i = int(differ[0])
    return (
        f"of shape {ours.shape} differs from this env's in {differ.size} of its {low_a.size} "
        f"bounds (entry {i}: {low_a[i]:g}..{high_a[i]:g}, this env's {low_b[i]:g}..{high_b[i]:g})"
    )


def _load_vecnormalize(stats: Path, venv: Any) -> Any:
    """``VecNormalize.load`` of a trusted pickle; truncated, empty or foreign: one line."""
    from stable_baselines3.common.vec_env import VecNormalize

    what = f"normalisation file {str(stats)!r}"
    try:
        env = VecNormalize.load(str(stats), venv)
    except Exception as exc:  # a pickle fails in many ways: EOFError, UnpicklingError, ...
        reason = exception_reason(exc, empty="empty or truncated")
        raise ValueError(f"{what} cannot be read ({type(exc).__name__}: {reason})") from None
    if not isinstance(env, VecNormalize):
        raise ValueError(f"{what} holds a {type(env).__name__}, not VecNormalize statistics")
    env.training = True
    return env
