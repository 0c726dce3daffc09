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
one-line refusal) and only then parses the tensors. :func:`check_fits` refuses, in one line
naming both, an env of another id or observation length than the manifest's. Writing is
:func:`policy_file_bytes` (the bytes; ``snmm_swarm.checkpoints`` writes them atomically).
What a stable-baselines3 model puts in, and how a policy comes back out of it (the
``ActorCriticPolicy`` rebuilt from the manifest, never ``PPO.load``), is
:mod:`agents.policy_model`.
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

__all__ = [
    "ACTIVATIONS",
    "FORMAT",
    "FORMAT_VERSION",
    "MANIFEST",
    "POLICY_ALGORITHMS",
    "WEIGHTS",
    "PolicyFile",
    "box_from_json",
    "box_to_json",
    "check_fits",
    "check_spaces",
    "is_policy_file",
    "json_array",
    "json_numbers",
    "package_version",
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
#: The algorithms a policy file holds (their policy is an ``ActorCriticPolicy``).
POLICY_ALGORITHMS = ("a2c", "ppo")
#: Manifest entries every reader relies on: (key path, type).
_REQUIRED = (
    (("env_id",), (str, type(None))),
    (("observation", "length"), int),
    (("observation", "space", "shape"), list),
    (("action", "space", "shape"), list),
    (("policy",), dict),
    (("weights", "sha256"), str),
)
_MAX_MANIFEST = 16 * 2**20  # bytes: observation statistics of ~10^5 floats fit
_MAX_WEIGHTS = 2**31  # bytes


def package_version() -> str:
    """The installed snmm-swarm version (``unknown`` when run from a plain checkout)."""
    try:
        return metadata.version("snmm-swarm")
    except metadata.PackageNotFoundError:  # pragma: no cover - run from a plain checkout
        return "unknown"


def json_numbers(values: np.ndarray) -> list[Any]:
    """``values`` as a flat float list, non-finite ones as strings (JSON has no infinity)."""
    out: list[Any] = []
    for v in np.asarray(values, dtype=np.float64).ravel().tolist():
        out.append(v if math.isfinite(v) else str(v))
    return out


def json_array(values: Any, dtype: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    """The ``shape``, ``dtype`` array :func:`json_numbers` wrote (ValueError naming ``what``)."""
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
        "low": json_numbers(space.low),
        "high": json_numbers(space.high),
    }


def box_from_json(data: Any, what: str) -> Any:
    """The gymnasium Box a :func:`box_to_json` dict describes (ValueError naming ``what``)."""
    from gymnasium import spaces

    if not isinstance(data, dict):
        raise ValueError(f"{what}: not a space")
    try:
        shape = tuple(int(n) for n in data["shape"])
        dtype = np.dtype(str(data["dtype"]))
        low = json_array(data["low"], dtype, shape, what)
        high = json_array(data["high"], dtype, shape, what)
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{what}: no {exc} in the space") from None
    if dtype.kind != "f" or any(n < 1 for n in shape):
        raise ValueError(f"{what}: a Box of shape {shape} and dtype {dtype} is not supported")
    return spaces.Box(low=low, high=high, shape=shape, dtype=dtype)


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


def policy_file_bytes(manifest: dict[str, Any], tensors: dict[str, Any]) -> bytes:
    """The policy file of ``tensors`` (torch tensors by flat name) with ``manifest``, as bytes.

    ``manifest`` gets its ``weights`` entry here (the file name and the sha256 of the
    safetensors bytes); writing the same tensors and manifest gives the same bytes.
    """
    from safetensors.torch import save

    weights = save(tensors)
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
    if manifest.get("algorithm") not in POLICY_ALGORITHMS:
        raise ValueError(f"{what}: algorithm {manifest.get('algorithm')!r} is not ppo or a2c")
    for keys, kind in _REQUIRED:
        value: Any = manifest
        for key in keys:
            value = value.get(key) if isinstance(value, dict) else None
        if not isinstance(value, kind) or isinstance(value, bool):
            raise ValueError(f"{what}: its manifest has no valid {'.'.join(keys)}")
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
