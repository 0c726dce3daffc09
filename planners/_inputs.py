"""Validation of mixtures: their weights, and a planner's start and goal on one occupancy map."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from planners.brfsn import log_normalizers
from planners.numerics import check_covariances
from planners.occupancy import OccupancyMap
from planners.validation import check_array, check_float

__all__ = ["MixtureArrays", "check_weights", "planner_inputs"]


def check_weights(weights: Any, name: str = "weights", *, normalise: bool = True) -> np.ndarray:
    """Mixture weights ω, shape (K,) with K >= 1: finite, positive, summing to 1 to 1e-6.

    Returns
    -------
    ndarray, shape (K,)
        ``ω / Σ ω`` (or ω as given with ``normalise=False``).

    Raises
    ------
    ValueError
        Naming ``name`` and the weights received.
    """
    w = check_array(weights, name, shape=(None,), min_rows=1)
    if (w <= 0).any():
        raise ValueError(f"{name} must be positive; got {w.tolist()}")
    if abs(w.sum() - 1.0) > 1e-6:
        raise ValueError(f"{name} must sum to 1; got sum {w.sum():.8g} for {w.tolist()}")
    return w / w.sum() if normalise else w


@dataclass(frozen=True)
class MixtureArrays:
    """A mixture's parameters as validated arrays.

    Attributes
    ----------
    weights : ndarray, shape (K,)
    means : ndarray, shape (K, 2)
    covariances : ndarray, shape (K, 2, 2)
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray


def _arrays(mixture: Any, name: str) -> tuple[MixtureArrays, OccupancyMap, float | None]:
    missing = [a for a in ("weights_", "means_", "covariances_") if not hasattr(mixture, a)]
    if missing:
        raise ValueError(
            f"{name} must be a SkewNormalMixture with weights_, means_ and covariances_; "
            f"got {type(mixture).__name__} without {missing}"
        )
    w = check_weights(mixture.weights_, f"{name}.weights_")
    m = check_array(mixture.means_, f"{name}.means_", shape=(w.size, None))
    C = check_covariances(mixture.covariances_, w.size, name=f"{name}.covariances_")
    if C.shape[1] != m.shape[1]:
        raise ValueError(
            f"{name}.covariances_ must have shape ({w.size}, {m.shape[1]}, {m.shape[1]}) "
            f"like its {m.shape[1]}-D means_; got {C.shape}"
        )
    occupancy = getattr(mixture, "occupancy", None)
    if not isinstance(occupancy, OccupancyMap):
        raise ValueError(f"{name}.occupancy must be an OccupancyMap; got {occupancy!r}")
    resolution = getattr(mixture, "resolution", None)
    return MixtureArrays(w, m, C), occupancy, resolution


def _same_map(a: OccupancyMap, b: OccupancyMap) -> bool:
    return a is b or a.to_dict() == b.to_dict()


def planner_inputs(
    start: Any, goal: Any, resolution: Any
) -> tuple[MixtureArrays, MixtureArrays, OccupancyMap, float]:
    """Validate a planner's start and goal mixtures and its grid resolution.

    Parameters
    ----------
    start, goal : SkewNormalMixture
        Objects with ``weights_``, ``means_``, ``covariances_`` and ``occupancy``.
    resolution : float or None
        None takes the start's ``resolution`` (0.1 when it has none).

    Returns
    -------
    start, goal : MixtureArrays
    occupancy : OccupancyMap
    resolution : float

    Raises
    ------
    ValueError
        On non-finite or malformed parameters, start and goal of different dimensions,
        start and goal on different occupancy maps, a goal mean inside an obstacle or
        outside the workspace, or a goal with (almost) no free mass.
    """
    s, s_occ, s_res = _arrays(start, "start")
    g, g_occ, _ = _arrays(goal, "goal")
    if s.means.shape[1] != g.means.shape[1]:
        raise ValueError(
            f"start and goal have different dimensions: {s.means.shape[1]} and {g.means.shape[1]}"
        )
    if s.means.shape[1] != 2:
        raise ValueError(f"the planners work in 2-D; start and goal are {s.means.shape[1]}-D")
    if not _same_map(s_occ, g_occ):
        raise ValueError(
            "start and goal are on different occupancy maps; plan both on the same OccupancyMap"
        )
    if resolution is None:
        resolution = 0.1 if s_res is None else s_res
    resolution = check_float(resolution, "resolution", low=0, low_open=True)
    q_goal = s_occ.free_probability(g.means)
    for j in np.flatnonzero(q_goal < 0.5):
        raise ValueError(
            f"goal component {j} has its mean {g.means[j].tolist()} inside an obstacle or "
            f"outside the workspace (Q = {q_goal[j]:.3g})"
        )
    quad = s_occ.quadrature(resolution)
    window = getattr(start, "window_sigmas", None)  # the start's integrals, windowed or not
    for label, mix in (("start", s), ("goal", g)):
        with np.errstate(divide="ignore"):
            log_c = log_normalizers(quad, mix.means, mix.covariances, window=window)
        for k in np.flatnonzero(~(log_c >= math.log(1e-3))):
            raise ValueError(
                f"{label} component {k} (mean {mix.means[k].tolist()}) has free mass "
                f"{math.exp(log_c[k]):.3g} < 1e-3: it lies almost entirely inside obstacles "
                "or outside the workspace"
            )
    return s, g, s_occ, resolution
