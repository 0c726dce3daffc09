"""The JSON formats of the planners' objects: fitted mixtures and density trajectories.

:class:`~planners.snmm.SkewNormalMixture` and :class:`~planners.trajectory.DensityTrajectory`
turn themselves into JSON-ready dicts and back through these functions (their ``to_dict``
and ``from_dict``, on which ``to_json`` / ``from_json`` and ``save`` / ``load`` rest). Each
document carries a format tag and every parameter needed to rebuild the object, its
occupancy map included; floats are written exactly, so a round trip gives the same
densities bit for bit. Reading checks the tag and the keys (missing and unknown ones are
both errors), then the values through the class's own validation.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.utils.validation import check_is_fitted

from planners.occupancy import OccupancyMap
from planners.validation import check_bool, check_int

__all__ = [
    "MIXTURE_FORMAT",
    "MIXTURE_VERSION",
    "TRAJECTORY_FORMAT",
    "mixture_from_dict",
    "mixture_to_dict",
    "trajectory_from_dict",
    "trajectory_to_dict",
]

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


# -- SkewNormalMixture ---------------------------------------------------------------------


def mixture_to_dict(model: Any) -> dict[str, Any]:
    """A fitted SkewNormalMixture as a JSON-ready dict: hyperparameters, map, parameters."""
    check_is_fitted(model, _FITTED)
    params = model.get_params()
    params.pop("occupancy")
    params.pop("n_components")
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
    if data["format"] != MIXTURE_FORMAT:
        raise ValueError(f"format must be {MIXTURE_FORMAT!r}; got {data['format']!r}")
    if data["version"] != MIXTURE_VERSION:
        raise ValueError(f"unsupported version {data['version']!r}; expected {MIXTURE_VERSION}")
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
    model.n_iter_ = check_int(data.get("n_iter", 0), "n_iter", low=0)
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
        "diagnostics": {k: np.asarray(v).tolist() for k, v in t.diagnostics.items()},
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
    try:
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
            skewed=bool(data["skewed"]),
            converged=bool(data["converged"]),
            planning_seconds=float(data["planning_seconds"]),
            distances=data["distances"],
            tolerance=data["tolerance"],
            times=data["times"],
            termination=str(data["termination"]),
            diagnostics={k: np.asarray(v) for k, v in dict(data["diagnostics"]).items()},
        )
    except (TypeError, KeyError) as exc:
        raise ValueError(f"malformed density trajectory: {exc}") from exc
