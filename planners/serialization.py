"""The JSON formats of the planners' objects: fitted mixtures and density trajectories.

:class:`~planners.snmm.SkewNormalMixture` and :class:`~planners.trajectory.DensityTrajectory`
turn themselves into JSON-ready dicts and back through these functions (their ``to_dict``
and ``from_dict``, on which ``to_json`` / ``from_json`` and ``save`` / ``load`` rest). Each
document carries a format tag and every parameter needed to rebuild the object, its
occupancy map included; floats are written exactly, so a round trip gives the same
densities bit for bit. Reading checks the tag and the keys (missing and unknown ones are
both errors), then the values through the class's own validation: loading is parsing plus
the constructor, with the same checks.

Every JSON file of the project (mixtures, trajectories, forest layouts) is read by
:func:`read_json` and written by :func:`save_json`, which are strict where the ``json``
module is lenient: the bytes must be UTF-8, ``NaN`` and ``Infinity`` (not JSON) are
refused, as are number literals beyond the float range, integer literals of more than
:data:`MAX_INT_DIGITS` digits, nesting deeper than :data:`MAX_JSON_DEPTH` and repeated keys.
Every failure is one ``ValueError`` that names the file (and the field, when a field is at
fault), never a bare ``OSError``, ``UnicodeDecodeError``, ``RecursionError`` or
``OverflowError``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from sklearn.utils.validation import check_is_fitted

from planners.occupancy import OccupancyMap
from planners.validation import check_bool, check_int

__all__ = [
    "MAX_INT_DIGITS",
    "MAX_JSON_DEPTH",
    "MIXTURE_FORMAT",
    "MIXTURE_VERSION",
    "TRAJECTORY_FORMAT",
    "load_json",
    "mixture_from_dict",
    "mixture_to_dict",
    "parse_json",
    "read_json",
    "save_json",
    "trajectory_from_dict",
    "trajectory_to_dict",
]

_T = TypeVar("_T")

#: The deepest nesting of arrays and objects a document may have (the formats here need 6).
MAX_JSON_DEPTH = 32
#: The most digits an integer literal may have (a seed of 2**128 has 39).
MAX_INT_DIGITS = 64

#: The format tag and version of a SkewNormalMixture document.
MIXTURE_FORMAT = "snmm-swarm/SkewNormalMixture"
MIXTURE_VERSION = 1

#: The format tag of a DensityTrajectory document.
TRAJECTORY_FORMAT = "snmm-swarm/density-trajectory/1"

_FITTED = ["weights_", "means_", "covariances_", "log_normalizers_"]

_TRAJECTORY_KEYS = (
    "format",
    "planner",
    "weights",
    "means",
    "covariances",
    "occupancy",
    "resolution",
    "goal_weights",
    "goal_means",
    "goal_covariances",
    "skewed",
    "converged",
    "planning_seconds",
    "distances",
    "tolerance",
    "times",
    "termination",
    "diagnostics",
)


# -- strict JSON ---------------------------------------------------------------------------


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number (NaN and Infinity are refused)")


def _bounded_int(text: str) -> int:
    digits = len(text.lstrip("-"))
    if digits > MAX_INT_DIGITS:
        raise ValueError(
            f"an integer literal of {digits} digits (more than MAX_INT_DIGITS = {MAX_INT_DIGITS})"
        )
    return int(text)


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"the number {text[:30]} is beyond the float range")
    return value


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"the key {key!r} appears twice in one object")
        out[key] = value
    return out


def _check_depth(data: Any) -> None:
    """A ValueError if arrays and objects nest deeper than :data:`MAX_JSON_DEPTH`."""
    stack = [(data, 1)] if isinstance(data, dict | list) else []
    while stack:
        item, depth = stack.pop()
        if depth > MAX_JSON_DEPTH:
            raise ValueError(
                f"arrays and objects nest deeper than MAX_JSON_DEPTH = {MAX_JSON_DEPTH}"
            )
        children = item.values() if isinstance(item, dict) else item
        stack.extend((c, depth + 1) for c in children if isinstance(c, dict | list))


def parse_json(text: str | bytes, source: str = "JSON document") -> Any:
    """Parse a JSON document strictly (see the module docstring).

    Parameters
    ----------
    text : str or bytes
        The document; bytes must be UTF-8.
    source : str
        What the document is, for the error message (e.g. ``"mixture file 'm.json'"``).

    Returns
    -------
    The parsed value: dicts, lists, str, int, float (finite), bool and None.

    Raises
    ------
    ValueError
        ``"{source}: ..."`` saying what is wrong and where.
    """
    if isinstance(text, bytes | bytearray):
        try:
            text = bytes(text).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ValueError(
                f"{source} is not UTF-8 text: byte {exc.start} is {bytes(text)[exc.start]:#04x}"
            ) from None
    if not isinstance(text, str):
        raise ValueError(f"{source} must be a str or bytes; got {type(text).__name__}")
    try:
        data = json.loads(
            text,
            parse_constant=_refuse_constant,
            parse_int=_bounded_int,
            parse_float=_finite_float,
            object_pairs_hook=_unique_keys,
        )
    except json.JSONDecodeError as exc:
        raise ValueError(f"{source} is not valid JSON: {exc}") from None
    except RecursionError:
        raise ValueError(
            f"{source}: arrays and objects nest deeper than MAX_JSON_DEPTH = {MAX_JSON_DEPTH}"
        ) from None
    except ValueError as exc:  # from the hooks above
        raise ValueError(f"{source}: {exc}") from None
    try:
        _check_depth(data)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None
    return data


def _path(path: Any) -> Path:
    if not isinstance(path, str | os.PathLike):
        raise ValueError(f"path must be a str or os.PathLike; got {type(path).__name__}")
    return Path(path)


def read_json(path: str | os.PathLike, what: str = "JSON") -> Any:
    """Read and strictly parse the JSON file at ``path`` (see :func:`parse_json`).

    Parameters
    ----------
    path : str or os.PathLike
    what : str
        What the file holds, for error messages (``"mixture"``: "mixture file 'm.json': ...").

    Raises
    ------
    ValueError
        Naming the file: it cannot be read (missing, a directory, no permission), is not
        UTF-8, is not valid JSON (truncated, say) or breaks one of the limits.
    """
    path = _path(path)
    source = f"{what} file {str(path)!r}"
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read {source}: {exc.strerror or exc}") from None
    return parse_json(raw, source)


def load_json(path: str | os.PathLike, what: str, build: Callable[[Any], _T]) -> _T:
    """``build(read_json(path))``, with the file's name on every error ``build`` raises.

    Raises
    ------
    ValueError
        ``"{what} file '{path}': {message}"``, the message naming the field at fault.
    """
    data = read_json(path, what)
    try:
        return build(data)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{what} file {str(_path(path))!r}: {exc}") from exc


def save_json(path: str | os.PathLike, data: Any, *, indent: int | None = None) -> None:
    """Write ``data`` as UTF-8 JSON that :func:`read_json` reads back, atomically.

    The text goes to a temporary file in the same directory, which then replaces ``path``
    (``os.replace``), so an interrupted write never leaves half a file.

    Raises
    ------
    ValueError
        If ``data`` holds a non-finite float (strict JSON cannot carry it) or is not
        JSON-serialisable.
    OSError
        If the file cannot be written.
    """
    path = _path(path)
    try:
        text = json.dumps(data, indent=indent, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"cannot write {str(path)!r} as JSON: {exc}") from exc
    if indent is not None:
        text += "\n"
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise OSError(exc.errno, f"cannot write {str(path)!r}: {exc.strerror}") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


# -- SkewNormalMixture ---------------------------------------------------------------------


def mixture_to_dict(model: Any) -> dict[str, Any]:
    """A fitted SkewNormalMixture as a JSON-ready dict: hyperparameters, map, parameters."""
    check_is_fitted(model, _FITTED)
    params = model.get_params()
    params.pop("occupancy")
    params.pop("n_components")
    if params.get("window_sigmas") is None:
        params.pop("window_sigmas", None)  # the default: documents as before it existed
    for key, value in params.items():
        if isinstance(value, np.generic):  # numpy scalars are not JSON-serialisable
            params[key] = value.item()
    if not (params["random_state"] is None or isinstance(params["random_state"], int)):
        params["random_state"] = None  # a Generator is not serialisable
    for key in ("weights_init", "means_init", "covariances_init"):
        if params[key] is not None:
            params[key] = np.asarray(params[key], dtype=np.float64).tolist()
    return {
        "format": MIXTURE_FORMAT,
        "version": MIXTURE_VERSION,
        "params": params,
        "occupancy": model.occupancy.to_dict(),
        "weights": model.weights_.tolist(),
        "means": model.means_.tolist(),
        "covariances": model.covariances_.tolist(),
        "converged": bool(getattr(model, "converged_", True)),
        "n_iter": int(getattr(model, "n_iter_", 0)),
    }


def mixture_from_dict(cls: type, data: Any) -> Any:
    """Rebuild a SkewNormalMixture (class ``cls``) from :func:`mixture_to_dict`'s dict.

    Raises
    ------
    ValueError
        On a wrong format tag or version, missing or unknown keys, or malformed values.
    """
    if not isinstance(data, dict):
        raise ValueError(f"a SkewNormalMixture must be a JSON object; got {type(data).__name__}")
    required = {"format", "version", "params", "occupancy", "weights", "means", "covariances"}
    known = required | {"converged", "n_iter"}
    missing, unknown = required - set(data), set(data) - known
    if missing:
        raise ValueError(f"SkewNormalMixture JSON is missing keys {sorted(missing)}")
    if unknown:
        raise ValueError(f"SkewNormalMixture JSON has unknown keys {sorted(unknown)}")
    if not isinstance(data["format"], str) or data["format"] != MIXTURE_FORMAT:
        raise ValueError(f"'format' must be {MIXTURE_FORMAT!r}; got {data['format']!r:.100}")
    if check_int(data["version"], "'version'") != MIXTURE_VERSION:
        raise ValueError(f"unsupported 'version' {data['version']!r}; expected {MIXTURE_VERSION}")
    params = data["params"]
    if not isinstance(params, dict):
        raise ValueError(f"'params' must be an object; got {params!r}")
    allowed = set(cls._get_param_names()) - {"occupancy", "n_components"}
    bad = set(params) - allowed
    if bad:
        raise ValueError(f"unknown params {sorted(bad)}; expected some of {sorted(allowed)}")
    occupancy = OccupancyMap.from_dict(data["occupancy"])
    params = dict(params)
    resolution = params.pop("resolution", 0.1)
    model = cls._from_checked(
        data["weights"],
        data["means"],
        data["covariances"],
        occupancy,
        resolution,
        params,
        normalise=False,
    )
    model.converged_ = check_bool(data.get("converged", True), "'converged'")
    model.n_iter_ = check_int(data.get("n_iter", 0), "'n_iter'", low=0)
    return model


# -- DensityTrajectory ---------------------------------------------------------------------


def trajectory_to_dict(trajectory: Any) -> dict[str, Any]:
    """A DensityTrajectory as a JSON-ready dict; :func:`trajectory_from_dict` reads it."""
    t = trajectory
    return {
        "format": TRAJECTORY_FORMAT,
        "planner": t.planner,
        "weights": t.weights.tolist(),
        "means": t.means.tolist(),
        "covariances": t.covariances.tolist(),
        "occupancy": t.occupancy.to_dict(),
        "resolution": t.resolution,
        "goal_weights": t.goal_weights.tolist(),
        "goal_means": t.goal_means.tolist(),
        "goal_covariances": t.goal_covariances.tolist(),
        "skewed": t.skewed,
        "converged": t.converged,
        "planning_seconds": t.planning_seconds,
        "distances": None if t.distances is None else t.distances.tolist(),
        "tolerance": t.tolerance,
        "times": None if t.times is None else t.times.tolist(),
        "termination": t.termination,
        "diagnostics": {k: _encode_diagnostic(v) for k, v in t.diagnostics.items()},
    }


def trajectory_from_dict(cls: type, data: Any) -> Any:
    """Rebuild a DensityTrajectory (class ``cls``) from :func:`trajectory_to_dict`'s dict.

    Raises
    ------
    ValueError
        If the dictionary is not a trajectory of this format, has missing or unknown keys,
        or malformed values.
    """
    if not isinstance(data, dict) or data.get("format") != TRAJECTORY_FORMAT:
        raise ValueError(f"not a density trajectory (expected format {TRAJECTORY_FORMAT!r})")
    known = set(_TRAJECTORY_KEYS)
    unknown, missing = set(data) - known, known - set(data)
    if unknown or missing:
        raise ValueError(
            f"bad density trajectory keys: unknown {sorted(unknown)}, missing {sorted(missing)}"
        )
    diagnostics = data["diagnostics"]
    if not isinstance(diagnostics, dict):
        raise ValueError(f"'diagnostics' must be an object; got {diagnostics!r:.100}")
    return cls(
        planner=data["planner"],
        weights=data["weights"],
        means=data["means"],
        covariances=data["covariances"],
        occupancy=OccupancyMap.from_dict(data["occupancy"]),
        resolution=data["resolution"],
        goal_weights=data["goal_weights"],
        goal_means=data["goal_means"],
        goal_covariances=data["goal_covariances"],
        skewed=data["skewed"],
        converged=data["converged"],
        planning_seconds=data["planning_seconds"],
        distances=data["distances"],
        tolerance=data["tolerance"],
        times=data["times"],
        termination=data["termination"],
        diagnostics={k: _decode_diagnostic(v) for k, v in diagnostics.items()},
    )


# Strict JSON has no NaN or Infinity; a diagnostic (a potential of -inf, say) may hold them,
# so they are written as these strings and read back exactly.
_NON_FINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def _encode_diagnostic(value: Any) -> Any:
    arr = np.asarray(value)
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        out = arr.astype(object)
        out[np.isnan(arr)] = "NaN"
        out[np.isposinf(arr)] = "Infinity"
        out[np.isneginf(arr)] = "-Infinity"
        return out.tolist()
    return arr.tolist()


def _decode_diagnostic(value: Any) -> Any:
    """The written diagnostic with its non-finite strings turned back into floats.

    The values are checked by the DensityTrajectory constructor.
    """
    if not isinstance(value, list):
        return value
    try:
        arr = np.asarray(value, dtype=object)
    except ValueError:  # irregular nesting: left for the constructor to refuse
        return value
    flat = arr.reshape(-1)
    for i, item in enumerate(flat):
        if isinstance(item, str) and item in _NON_FINITE:
            flat[i] = _NON_FINITE[item]
    return arr
