"""The package's policy file: weights as tensors and a JSON manifest, no code, no pickles.

A policy file is ONE zip holding exactly two members:

- ``manifest.json`` (:data:`MANIFEST`): what the policy is and was trained on, as numbers
  and names only: ``format`` (:data:`FORMAT`) and ``format_version``
  (:data:`FORMAT_VERSION`), ``package_version``, ``algorithm`` (``ppo`` or ``a2c``),
  ``env_id`` and ``env_config`` (the env's keyword arguments), ``command`` (the training
  argv), ``observation`` (``length`` and the ``space``) and ``action`` (``space``), each space
  a Box as numbers (``shape``, ``dtype``, ``low``, ``high``; infinities as the strings
  ``"inf"``/``"-inf"``), ``policy`` (stable-baselines3's ``ActorCriticPolicy`` settings:
  ``net_arch``, ``activation`` from :data:`ACTIVATIONS`, ``log_std_init``,
  ``squash_output``, ``ortho_init``, ``share_features_extractor``), ``normalization``
  (``VecNormalize``'s running statistics and settings, or null), ``hyperparameters`` (PPO's
  settings for ``--resume``, or null), ``optimizer`` (Adam's ``param_groups``, or null),
  ``num_timesteps``, ``n_updates`` and ``weights`` (``file``, ``sha256`` of it);
- ``weights.safetensors`` (:data:`WEIGHTS`): the policy's ``state_dict`` under
  ``policy/NAME`` and the optimiser's tensors under ``optimizer/PARAM/NAME``, in the
  safetensors format (a JSON header and raw little-endian tensors: reading it runs no code,
  unlike a pickle or ``torch.load`` without ``weights_only``).

:func:`read_policy_file` opens one without unpickling anything: it checks the zip's members
and sizes, the manifest's format and version, the weights' sha256 (a tampered file is a
one-line refusal) and only then parses the tensors. :func:`build_policy` rebuilds the
``ActorCriticPolicy`` from the manifest and ``load_state_dict``-s the weights (never
``PPO.load``); :class:`FilePolicy` acts with it (and the observation normalisation, when the
policy was trained with ``--normalize``). :func:`check_fits` refuses, in one line naming both,
an env of another id or observation length than the manifest's. Writing is
:func:`policy_file_bytes` (the bytes; ``snmm_swarm.checkpoints`` writes them atomically).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import zipfile
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from agents._observations import live_agents

__all__ = [
    "ACTIVATIONS",
    "FORMAT",
    "FORMAT_VERSION",
    "MANIFEST",
    "WEIGHTS",
    "FilePolicy",
    "PolicyFile",
    "box_from_json",
    "box_to_json",
    "build_policy",
    "check_fits",
    "check_spaces",
    "is_policy_file",
    "manifest_from_model",
    "normalizer_from_json",
    "normalizer_to_json",
    "policy_file_bytes",
    "read_manifest",
    "read_policy_file",
    "untrusted",
]

#: The manifest's ``format``.
FORMAT = "snmm-swarm-policy"
#: The manifest's ``format_version`` this package reads and writes.
FORMAT_VERSION = 1
#: The manifest member of the zip.
MANIFEST = "manifest.json"
#: The weights member of the zip.
WEIGHTS = "weights.safetensors"
#: Activation names a manifest may use -> the ``torch.nn`` class name.
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}
#: The algorithms whose policy is an ``ActorCriticPolicy``.
_ALGORITHMS = ("a2c", "ppo")
_MAX_MANIFEST = 16 * 2**20  # bytes: observation statistics of ~10^5 floats fit
_MAX_WEIGHTS = 2**31  # bytes


def _package_version() -> str:
    try:
        return metadata.version("snmm-swarm")
    except metadata.PackageNotFoundError:  # pragma: no cover - run from a plain checkout
        return "unknown"


def _numbers(values: np.ndarray) -> list[Any]:
    """Flat float list with non-finite values as strings (JSON has no infinities)."""
    out: list[Any] = []
    for v in np.asarray(values, dtype=np.float64).ravel().tolist():
        out.append(v if math.isfinite(v) else str(v))
    return out


def _array(values: Any, dtype: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    try:
        array = np.array([float(v) for v in values], dtype=np.float64).astype(dtype)
        return array.reshape(shape)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what}: not {shape} numbers ({exc})") from None


def box_to_json(space: Any) -> dict[str, Any]:
    """A gymnasium Box as numbers: ``shape``, ``dtype``, ``low``, ``high`` (flat lists)."""
    from gymnasium import spaces

    if not isinstance(space, spaces.Box):
        raise ValueError(f"a policy file holds Box spaces only; got {type(space).__name__}")
    return {
        "shape": list(space.shape),
        "dtype": str(space.dtype),
        "low": _numbers(space.low),
        "high": _numbers(space.high),
    }


def box_from_json(data: Any, what: str) -> Any:
    """The gymnasium Box a :func:`box_to_json` dict describes (ValueError naming ``what``)."""
    from gymnasium import spaces

    if not isinstance(data, dict):
        raise ValueError(f"{what}: not a space")
    try:
        shape = tuple(int(n) for n in data["shape"])
        dtype = np.dtype(str(data["dtype"]))
        low = _array(data["low"], dtype, shape, what)
        high = _array(data["high"], dtype, shape, what)
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{what}: no {exc} in the space") from None
    if dtype.kind != "f" or any(n < 1 for n in shape):
        raise ValueError(f"{what}: a Box of shape {shape} and dtype {dtype} is not supported")
    return spaces.Box(low=low, high=high, shape=shape, dtype=dtype)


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
        "obs_mean": _numbers(obs.mean),
        "obs_var": _numbers(obs.var),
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
        env.obs_rms.mean = _array(data["obs_mean"], np.float64, shape, what)
        env.obs_rms.var = _array(data["obs_var"], np.float64, shape, what)
        env.obs_rms.count = float(data["obs_count"])
        env.ret_rms.mean = np.float64(data["ret_mean"])
        env.ret_rms.var = np.float64(data["ret_var"])
        env.ret_rms.count = float(data["ret_count"])
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{what}: the normalisation statistics lack {exc}") from None
    if len(data["obs_mean"]) != n:
        raise ValueError(f"{what}: normalisation statistics of {len(data['obs_mean'])} values")
    return env


def untrusted(path: str | Path, kind: str) -> ValueError:
    """The one-line refusal of a pickle-based file loaded without ``trust_pickle``."""
    convert = (
        f"convert it once: snmm-swarm convert-policy --trust-pickle {path!s} OUT.zip, or "
        if kind == "a stable-baselines3 zip"
        else ""
    )
    return ValueError(
        f"policy {str(path)!r} is {kind}: loading it unpickles data, which runs any code its "
        f"maker hid in it; if you trust who made it, {convert}pass --trust-pickle "
        "(trust_pickle=True in Python)"
    )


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
    policy = model.policy
    if type(policy).__name__ != "ActorCriticPolicy" or policy.use_sde:
        raise ValueError(
            f"a policy file holds a PPO/A2C MlpPolicy without gSDE; got {type(policy).__name__}"
        )
    algorithm = type(model).__name__.lower()
    if algorithm not in _ALGORITHMS:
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
        "package_version": _package_version(),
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
            "class": "ActorCriticPolicy",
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


def _tensors(model: Any) -> dict[str, Any]:
    """The policy's state dict and the optimiser's per-parameter tensors, by flat name."""
    tensors = {f"policy/{k}": v.detach().contiguous() for k, v in model.policy.state_dict().items()}
    for index, state in model.policy.optimizer.state_dict()["state"].items():
        for name, value in state.items():
            tensors[f"optimizer/{index}/{name}"] = value.detach().contiguous()
    return tensors


def policy_file_bytes(manifest: dict[str, Any], model: Any) -> bytes:
    """The policy file of ``model`` (its weights and Adam state) with ``manifest``, as bytes."""
    from safetensors.torch import save

    weights = save(_tensors(model))
    document = {**manifest, "weights": {"file": WEIGHTS, "sha256": _sha256(weights)}}
    text = json.dumps(document, indent=1, allow_nan=False) + "\n"
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(MANIFEST, text)
        zf.writestr(WEIGHTS, weights)
    return buffer.getvalue()


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def is_policy_file(path: str | Path) -> bool:
    """Whether ``path`` is a zip holding :data:`MANIFEST` (read without unpickling)."""
    path = Path(path)
    try:
        if not path.is_file() or not zipfile.is_zipfile(path):
            return False
        with zipfile.ZipFile(path) as zf:
            return MANIFEST in zf.namelist()
    except (OSError, zipfile.BadZipFile):
        return False


def _member(zf: zipfile.ZipFile, name: str, limit: int, what: str) -> bytes:
    try:
        info = zf.getinfo(name)
    except KeyError:
        raise ValueError(f"{what} has no {name}") from None
    if info.file_size > limit:
        raise ValueError(f"{what}: {name} is {info.file_size} bytes, more than {limit}")
    try:
        return zf.read(info)
    except (OSError, zipfile.BadZipFile, EOFError, RuntimeError) as exc:
        raise ValueError(f"{what}: {name} cannot be read ({exc})") from None


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The manifest of a policy file, checked for format and version (no weights read).

    Raises
    ------
    ValueError
        In one line: not a readable zip, no or a malformed manifest, another format or version.
    """
    what = f"policy file {str(path)!r}"
    try:
        with zipfile.ZipFile(path) as zf:
            text = _member(zf, MANIFEST, _MAX_MANIFEST, what)
    except (OSError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{what} is not a readable zip ({exc})") from None
    try:
        manifest = json.loads(text.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(f"{what}: {MANIFEST} is not JSON ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise ValueError(f"{what}: {MANIFEST} is not an {FORMAT!r} manifest")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{what} is format version {manifest.get('format_version')!r}; this package reads "
            f"version {FORMAT_VERSION}"
        )
    if manifest.get("algorithm") not in _ALGORITHMS:
        raise ValueError(f"{what}: algorithm {manifest.get('algorithm')!r} is not ppo or a2c")
    return manifest


@dataclass(frozen=True)
class PolicyFile:
    """A policy file read by :func:`read_policy_file`: its manifest and tensors by name."""

    path: str
    manifest: dict[str, Any]
    tensors: dict[str, Any]

    def section(self, prefix: str) -> dict[str, Any]:
        """The tensors under ``prefix/``, by the rest of their name."""
        cut = len(prefix) + 1
        return {k[cut:]: v for k, v in self.tensors.items() if k.startswith(prefix + "/")}


def read_policy_file(path: str | Path) -> PolicyFile:
    """Read a policy file: the manifest, the checksum, then the tensors. Nothing is unpickled.

    Raises
    ------
    ValueError
        In one line, for anything :func:`read_manifest` refuses, other members in the zip, a
        weights file whose sha256 differs from the manifest's, or weights that do not parse.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load

    what = f"policy file {str(path)!r}"
    manifest = read_manifest(path)
    with zipfile.ZipFile(path) as zf:
        names = sorted(zf.namelist())
        if names != sorted((MANIFEST, WEIGHTS)):
            raise ValueError(f"{what} holds {names}, not exactly {[MANIFEST, WEIGHTS]}")
        weights = _member(zf, WEIGHTS, _MAX_WEIGHTS, what)
    expected = (manifest.get("weights") or {}).get("sha256")
    if _sha256(weights) != expected:
        raise ValueError(
            f"{what}: the sha256 of {WEIGHTS} is not the manifest's (the file was changed "
            "or damaged); refusing it"
        )
    try:
        tensors = load(weights)
    except (SafetensorError, ValueError, RuntimeError) as exc:
        raise ValueError(f"{what}: {WEIGHTS} does not parse ({exc})") from None
    return PolicyFile(str(path), manifest, tensors)


def build_policy(file: PolicyFile) -> Any:
    """The ``ActorCriticPolicy`` the manifest describes, holding the file's weights (eval mode).

    Raises
    ------
    ValueError
        If a setting is not one a policy file can hold, or the weights do not fit.
    """
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    what = f"policy file {file.path!r}"
    settings = file.manifest.get("policy")
    if not isinstance(settings, dict) or settings.get("class") != "ActorCriticPolicy":
        raise ValueError(f"{what}: its policy is not an ActorCriticPolicy")
    activation = settings.get("activation")
    if activation not in ACTIVATIONS:
        raise ValueError(f"{what}: activation {activation!r} is not one of {sorted(ACTIVATIONS)}")
    try:
        arch = {k: [int(w) for w in settings["net_arch"][k]] for k in ("pi", "vf")}
        policy = ActorCriticPolicy(
            box_from_json(file.manifest["observation"]["space"], what),
            box_from_json(file.manifest["action"]["space"], what),
            lambda _: 0.0,
            net_arch=arch,
            activation_fn=getattr(torch.nn, ACTIVATIONS[activation]),
            log_std_init=float(settings["log_std_init"]),
            squash_output=bool(settings["squash_output"]),
            ortho_init=bool(settings["ortho_init"]),
            share_features_extractor=bool(settings["share_features_extractor"]),
        )
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{what}: its manifest lacks {exc}") from None
    try:
        policy.load_state_dict(file.section("policy"), strict=True)
    except RuntimeError as exc:
        reason = " ".join(str(exc).split())
        raise ValueError(f"{what}: the weights do not fit the network ({reason})") from None
    policy.set_training_mode(False)
    return policy


def _env_name(env: Any) -> str:
    return str(getattr(env, "metadata", {}).get("name", type(env).__name__))


def check_fits(manifest: dict[str, Any], env: Any, what: str) -> None:
    """Refuse, in one line naming both, an env of another id or observation length.

    Raises
    ------
    ValueError
        "policy FILE was trained on forest_v0 (23 observations) and cannot act in forest_v1
        (29)", and likewise for the action shape.
    """
    agent = env.possible_agents[0]
    ours_id, ours_n = _env_name(env), int(np.prod(env.observation_space(agent).shape))
    theirs_id, theirs_n = manifest.get("env_id"), manifest["observation"]["length"]
    if (theirs_id is not None and theirs_id != ours_id) or theirs_n != ours_n:
        raise ValueError(
            f"{what} was trained on {theirs_id or 'an unnamed env'} ({theirs_n} observations) "
            f"and cannot act in {ours_id} ({ours_n})"
        )
    theirs_a = tuple(manifest["action"]["space"]["shape"])
    if theirs_a != env.action_space(agent).shape:
        raise ValueError(
            f"{what} acts with actions of shape {theirs_a}; {ours_id}'s are "
            f"{env.action_space(agent).shape}"
        )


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
            mean = _array(stats["obs_mean"], np.float64, (n,), "obs_mean")
            var = _array(stats["obs_var"], np.float64, (n,), "obs_var")
            self._norm = (mean, np.sqrt(var + float(stats["epsilon"])), float(stats["clip_obs"]))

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
