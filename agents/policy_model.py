"""A policy file and stable-baselines3: what a model puts in, and the policy that comes out.

:func:`manifest_from_model` writes a PPO or A2C model's settings, spaces, optimiser settings
and (with :func:`normalizer_to_json`) its ``VecNormalize`` statistics as the manifest of
:mod:`agents.policy_file`; :func:`model_tensors` are its weights and Adam's state by flat
name (``policy/NAME``, ``optimizer/PARAM/NAME``). Back out, :func:`build_policy` rebuilds the
``ActorCriticPolicy`` from the manifest alone (the activation from a whitelist) and
``load_state_dict``-s the weights: stable-baselines3's ``PPO.load``, which unpickles, is never
called. :class:`FilePolicy` acts with it for every agent, normalising observations as the
training run did; :func:`normalizer_from_json` gives ``train --resume`` its ``VecNormalize``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents._observations import live_agents
from agents.policy_file import (
    ACTIVATIONS,
    FORMAT,
    FORMAT_VERSION,
    POLICY_ALGORITHMS,
    PolicyFile,
    box_from_json,
    box_to_json,
    json_array,
    json_numbers,
    package_version,
)
from agents.reasons import exception_reason

#: The policy classes a policy file can hold (rebuilt from the manifest by name).
POLICY_CLASSES = ("ActorCriticPolicy", "ResidualActorCriticPolicy")

__all__ = [
    "POLICY_CLASSES",
    "FilePolicy",
    "build_policy",
    "manifest_from_model",
    "model_tensors",
    "normalizer_from_json",
    "normalizer_to_json",
    "policy_class",
]

#: The largest network a policy file may describe (it is built before the weights are read).
_MAX_WIDTH, _MAX_LAYERS = 65_536, 32


def normalizer_to_json(normalizer: Any) -> dict[str, Any] | None:
    """``VecNormalize``'s settings and running statistics as numbers (None for None)."""
    if normalizer is None:
        return None
    obs, ret = normalizer.obs_rms, normalizer.ret_rms
    return {
        "norm_obs": bool(normalizer.norm_obs),
        "norm_reward": bool(normalizer.norm_reward),
        "clip_obs": float(normalizer.clip_obs),
        "clip_reward": float(normalizer.clip_reward),
        "gamma": float(normalizer.gamma),
        "epsilon": float(normalizer.epsilon),
        "obs_mean": json_numbers(obs.mean),
        "obs_var": json_numbers(obs.var),
        "obs_count": float(obs.count),
        "ret_mean": float(np.asarray(ret.mean).ravel()[0]),
        "ret_var": float(np.asarray(ret.var).ravel()[0]),
        "ret_count": float(ret.count),
    }


def normalizer_from_json(data: dict[str, Any], venv: Any, what: str) -> Any:
    """A ``VecNormalize`` around ``venv`` holding the statistics of :func:`normalizer_to_json`."""
    from stable_baselines3.common.vec_env import VecNormalize

    try:
        n = int(np.prod(venv.observation_space.shape))
        env = VecNormalize(
            venv,
            norm_obs=bool(data["norm_obs"]),
            norm_reward=bool(data["norm_reward"]),
            clip_obs=float(data["clip_obs"]),
            clip_reward=float(data["clip_reward"]),
            gamma=float(data["gamma"]),
            epsilon=float(data["epsilon"]),
        )
        shape = venv.observation_space.shape
        env.obs_rms.mean = json_array(data["obs_mean"], np.float64, shape, what)
        env.obs_rms.var = json_array(data["obs_var"], np.float64, shape, what)
        env.obs_rms.count = float(data["obs_count"])
        env.ret_rms.mean = np.float64(data["ret_mean"])
        env.ret_rms.var = np.float64(data["ret_var"])
        env.ret_rms.count = float(data["ret_count"])
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{what}: the normalisation statistics lack {exc}") from None
    if len(data["obs_mean"]) != n:
        raise ValueError(f"{what}: normalisation statistics of {len(data['obs_mean'])} values")
    return env


def _activation_name(cls: Any) -> str:
    for name, torch_name in ACTIVATIONS.items():
        if getattr(cls, "__name__", None) == torch_name and cls.__module__.startswith("torch"):
            return name
    raise ValueError(
        f"activation {getattr(cls, '__name__', cls)!r} is not one a policy file can hold "
        f"({sorted(ACTIVATIONS)})"
    )


def _constant(value: Any) -> float | None:
    """A hyperparameter that is a number or a constant schedule, as a float (None if it varies)."""
    if value is None or not callable(value):
        return None if value is None else float(value)
    start, end = float(value(1.0)), float(value(0.0))
    return start if start == end else None


def manifest_from_model(
    model: Any,
    normalizer: Any = None,
    *,
    env_id: str | None,
    env_config: dict[str, Any] | None = None,
    command: list[str] | None = None,
) -> dict[str, Any]:
    """The manifest of a stable-baselines3 PPO or A2C ``model`` (all but ``weights``).

    Raises
    ------
    ValueError
        If the model is not an MlpPolicy with Box spaces and a whitelisted activation.
    """
    import torch
    from stable_baselines3.common.torch_layers import FlattenExtractor

    policy = model.policy
    if type(policy).__name__ not in POLICY_CLASSES or policy.use_sde:
        raise ValueError(
            f"a policy file holds a PPO/A2C MlpPolicy (or a residual one) without gSDE; got "
            f"{type(policy).__name__}"
        )
    if policy.features_extractor_class is not FlattenExtractor:
        raise ValueError(
            "a policy file holds an MlpPolicy with the default FlattenExtractor; got "
            f"{policy.features_extractor_class.__name__}"
        )
    if type(policy.optimizer) is not torch.optim.Adam:
        raise ValueError(f"a policy file holds Adam's state; got {type(policy.optimizer).__name__}")
    algorithm = type(model).__name__.lower()
    if algorithm not in POLICY_ALGORITHMS:
        raise ValueError(f"a policy file holds PPO or A2C; got {type(model).__name__}")
    arch = policy.net_arch
    if isinstance(arch, list):
        arch = {"pi": list(arch), "vf": list(arch)}
    hyper: dict[str, Any] | None = {
        "learning_rate": _constant(model.learning_rate),
        "n_steps": int(model.n_steps),
        "gamma": float(model.gamma),
        "gae_lambda": float(model.gae_lambda),
        "ent_coef": float(model.ent_coef),
        "vf_coef": float(model.vf_coef),
        "max_grad_norm": float(model.max_grad_norm),
        "normalize_advantage": bool(model.normalize_advantage),
    }
    if algorithm == "ppo":
        hyper |= {
            "batch_size": int(model.batch_size),
            "n_epochs": int(model.n_epochs),
            "clip_range": _constant(model.clip_range),
            "clip_range_vf": _constant(model.clip_range_vf),
            "target_kl": None if model.target_kl is None else float(model.target_kl),
        }
    if hyper["learning_rate"] is None or (algorithm == "ppo" and hyper["clip_range"] is None):
        hyper = None  # a schedule that varies: the policy acts, but cannot be resumed from here
    groups = policy.optimizer.state_dict()["param_groups"]
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "package_version": package_version(),
        "algorithm": algorithm,
        "env_id": env_id,
        "env_config": env_config or {},
        "command": list(command or []),
        "observation": {
            "length": int(np.prod(model.observation_space.shape)),
            "space": box_to_json(model.observation_space),
        },
        "action": {"space": box_to_json(model.action_space)},
        "policy": {
            "class": type(policy).__name__,
            **_residual_settings(policy),
            "net_arch": {"pi": [int(w) for w in arch["pi"]], "vf": [int(w) for w in arch["vf"]]},
            "activation": _activation_name(policy.activation_fn),
            "log_std_init": float(policy.log_std_init),
            "squash_output": bool(policy.squash_output),
            "ortho_init": bool(policy.ortho_init),
            "share_features_extractor": bool(policy.share_features_extractor),
        },
        "normalization": normalizer_to_json(normalizer),
        "hyperparameters": hyper,
        "optimizer": {"class": type(policy.optimizer).__name__, "param_groups": groups},
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(getattr(model, "_n_updates", 0)),
    }


def _residual_settings(policy: Any) -> dict[str, Any]:
    """A residual policy's own settings (its command's index, its correction's bound)."""
    if type(policy).__name__ != "ResidualActorCriticPolicy":
        return {}
    return {"command_index": int(policy.command_index), "max_correction": policy.max_correction}


def policy_class(settings: dict[str, Any], what: str) -> tuple[type, dict[str, Any]]:
    """The class a manifest's ``policy`` names (:data:`POLICY_CLASSES`) and its own arguments.

    Raises
    ------
    ValueError
        For a class a policy file cannot hold, naming it, or a residual policy's missing or
        invalid settings.
    """
    name = settings.get("class") if isinstance(settings, dict) else None
    if name not in POLICY_CLASSES:
        raise ValueError(f"{what}: its policy class {name!r} is not one of {list(POLICY_CLASSES)}")
    if name == "ActorCriticPolicy":
        from stable_baselines3.common.policies import ActorCriticPolicy

        return ActorCriticPolicy, {}
    from agents.residual_policy import ResidualActorCriticPolicy

    try:
        extra = {
            "command_index": int(settings["command_index"]),
            "max_correction": float(settings["max_correction"]),
        }
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{what}: its residual policy's settings are missing ({exc})") from None
    return ResidualActorCriticPolicy, extra


def model_tensors(model: Any) -> dict[str, Any]:
    """The policy's state dict and the optimiser's per-parameter tensors, by flat name."""
    tensors = {f"policy/{k}": v.detach().contiguous() for k, v in model.policy.state_dict().items()}
    for index, state in model.policy.optimizer.state_dict()["state"].items():
        for name, value in state.items():
            tensors[f"optimizer/{index}/{name}"] = value.detach().contiguous()
    return tensors


def build_policy(file: PolicyFile) -> Any:
    """The ``ActorCriticPolicy`` the manifest describes, holding the file's weights (eval mode).

    Raises
    ------
    ValueError
        If a setting is not one a policy file can hold, or the weights do not fit.
    """
    import torch

    what = f"policy file {file.path!r}"
    settings = file.manifest.get("policy")
    cls, extra = policy_class(settings, what)
    activation = settings.get("activation")
    if activation not in ACTIVATIONS:
        raise ValueError(f"{what}: activation {activation!r} is not one of {sorted(ACTIVATIONS)}")
    try:
        arch = {k: [int(w) for w in settings["net_arch"][k]] for k in ("pi", "vf")}
        widths = arch["pi"] + arch["vf"]
        if len(widths) > 2 * _MAX_LAYERS or any(not 1 <= w <= _MAX_WIDTH for w in widths):
            raise ValueError(
                f"{what}: net_arch {arch} is outside 1..{_MAX_WIDTH} units and "
                f"{_MAX_LAYERS} layers a network"
            )
        policy = cls(
            box_from_json(file.manifest["observation"]["space"], what),
            box_from_json(file.manifest["action"]["space"], what),
            lambda _: 0.0,
            net_arch=arch,
            activation_fn=getattr(torch.nn, ACTIVATIONS[activation]),
            log_std_init=float(settings["log_std_init"]),
            squash_output=bool(settings["squash_output"]),
            ortho_init=bool(settings["ortho_init"]),
            share_features_extractor=bool(settings["share_features_extractor"]),
            **extra,
        )
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{what}: its manifest lacks {exc}") from None
    try:
        policy.load_state_dict(file.section("policy"), strict=True)
    except RuntimeError as exc:
        reason = exception_reason(exc)
        raise ValueError(f"{what}: the weights do not fit the network ({reason})") from None
    policy.set_training_mode(False)
    return policy


class FilePolicy:
    """A policy file acting for every agent with one batched ``predict``.

    The observations are normalised as the training run's ``VecNormalize`` did (when the
    manifest holds statistics with ``norm_obs``):
    ``clip((o - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)``, then
    ``ActorCriticPolicy.predict`` (the same as ``PPO.predict``).

    Parameters
    ----------
    policy : stable_baselines3.common.policies.ActorCriticPolicy
    manifest : dict
    deterministic : bool, default True
    """

    def __init__(self, policy: Any, manifest: dict[str, Any], deterministic: bool = True) -> None:
        self.policy = policy
        self.manifest = manifest
        self.deterministic = bool(deterministic)
        stats = manifest.get("normalization")
        self._norm = None
        if stats and stats.get("norm_obs"):
            n = manifest["observation"]["length"]
            try:
                mean = json_array(stats["obs_mean"], np.float64, (n,), "obs_mean")
                var = json_array(stats["obs_var"], np.float64, (n,), "obs_var")
                scale = np.sqrt(var + float(stats["epsilon"]))
                self._norm = (mean, scale, float(stats["clip_obs"]))
            except (KeyError, TypeError, ValueError) as exc:
                raise ValueError(
                    f"the policy's normalisation statistics are malformed ({exc})"
                ) from None

    def __call__(self, observations: dict[str, Any]) -> dict[str, np.ndarray]:
        """One action of shape (2,) float32 per agent in ``observations``."""
        agents = live_agents(observations)
        if not agents:
            return {}
        batch = np.stack([np.asarray(observations[a], dtype=np.float32) for a in agents])
        if self._norm is not None:
            mean, scale, clip = self._norm
            batch = np.clip((batch - mean) / scale, -clip, clip).astype(np.float32)
        actions, _ = self.policy.predict(batch, deterministic=self.deterministic)
        actions = np.asarray(actions, dtype=np.float32).reshape(len(agents), -1)
        return dict(zip(agents, actions, strict=True))
