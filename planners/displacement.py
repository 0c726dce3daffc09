"""SNMM-DI: distribution path planning by displacement interpolation (Section IV-A).

The start mixture's parameters, read as a Gaussian mixture, are moved along Wasserstein
geodesics to the goal in the obstacle-free plane, and the obstacles enter only when the
parameters are turned back into BRF-SNMM densities by the skewing function (eq.
SNMM_agent_PDF). For the paper's one-component goal each start component follows the
Bures-Wasserstein geodesic to the goal (the displacement interpolation of Section IV-A). For a
goal of several components the components are paired by the GMM-OT plan P between start and
goal (Chen, Georgiou & Tannenbaum 2018; Delon & Desolneux 2020): every pair (i, j) with
P_ij > 0 becomes a component of weight P_ij that follows the geodesic from start component i
to goal component j. With one goal component P_i1 = w_i and this is the paper's case.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from planners import numerics
from planners._inputs import planner_inputs
from planners.trajectory import DensityTrajectory
from planners.transport import gaussian_geodesic, mixture_transport_plan
from planners.validation import check_bool, check_float, check_int

__all__ = ["plan_displacement_interpolation"]

#: Default largest displacement of a component mean per interpolation step, metres.
DEFAULT_STEP_LENGTH = 0.025

_TOLERANCE = 1e-6


def _log_normalizers(
    occupancy: Any, resolution: float, means: np.ndarray, covariances: np.ndarray
) -> np.ndarray:
    """The log normalisers log c_i at every iterate on the plan's grid, shape (T, K).

    ``log c_i = logsumexp_m(log φ_i(ξ_m) + log Q(ξ_m)) + log ΔA`` over the free grid nodes
    (:func:`planners.numerics.grid_log_normalizers`, all T K components in one call).
    """
    T, K = means.shape[:2]
    quad = occupancy.quadrature(resolution)
    _, nodes, log_q = numerics.free_nodes(quad)
    prec_chol = numerics.precision_cholesky(covariances.reshape(T * K, 2, 2))
    flat = numerics.grid_log_normalizers(
        nodes, log_q, quad.cell_area, means.reshape(T * K, 2), prec_chol
    )
    return flat.reshape(T, K)


def plan_displacement_interpolation(
    start: Any,
    goal: Any,
    *,
    n_steps: int | None = None,
    step_length: float = DEFAULT_STEP_LENGTH,
    resolution: float | None = None,
    plan_threshold: float = 1e-9,
    normalizers: bool = False,
) -> DensityTrajectory:
    """Plan a trajectory of densities from ``start`` to ``goal`` by displacement interpolation.

    Parameters
    ----------
    start : SkewNormalMixture
        The start BRF-SNMM (K components).
    goal : SkewNormalMixture
        The goal (the paper's one BRF-SN; several components are paired by GMM-OT).
    n_steps : int, optional
        Number of interpolation steps: the trajectory has ``n_steps + 1`` iterates at
        s = 0, 1/n_steps, ..., 1. By default ``ceil(max_i |μ_goal(i) - μ_i| / step_length)``
        (at least 1), so that no mean moves more than ``step_length`` per step.
    step_length : float, > 0
        Used only when ``n_steps`` is None; metres per step.
    resolution : float, optional
        Quadrature grid cell size stored with the trajectory for its densities; the start's
        resolution by default.
    plan_threshold : float, in [0, 1)
        Entries of the GMM-OT plan with at most this mass are dropped (then the remaining
        pair weights are renormalised to sum to 1).
    normalizers : bool, default False
        Also compute, inside the timed region, every iterate's log normalisers
        ``log c_i(s) = log ∫ φ(x | μ_i(s), Σ_i(s)) Q(x) dx`` on the plan's quadrature grid:
        the constants that turn the interpolated parameters into the BRF-SNMM densities of
        eq. SNMM_agent_PDF. The paper's Time counts obtaining those densities, so Table I
        sets this; by default they are left to whoever evaluates the densities (the env
        computes them per re-timed step when first needed).

    Returns
    -------
    DensityTrajectory
        ``planner="snmm-di"``, with ``distances`` left to :meth:`DensityTrajectory.goal_distances`
        (computing δ at every iterate costs more than the plan). The last iterate is the goal
        by construction; ``converged`` checks that its density is within δ <= 1e-6 of it.
        With ``normalizers=True``, ``diagnostics["log_normalizers"]`` has shape (T, K) and
        ``planning_seconds`` includes computing it.

    Raises
    ------
    ValueError
        On malformed or non-finite mixtures, start and goal of different dimension or on
        different maps, a goal inside an obstacle, ``n_steps < 1``, or a ``plan_threshold``
        outside [0, 1) or one that drops every pair of a start or goal component.
    """
    t0 = time.perf_counter()
    s, g, occupancy, resolution = planner_inputs(start, goal, resolution)
    if n_steps is not None:
        n_steps = check_int(n_steps, "n_steps", low=1)
    step_length = check_float(step_length, "step_length", low=0, low_open=True)
    plan_threshold = check_float(plan_threshold, "plan_threshold", low=0, high=1, high_open=True)
    normalizers = check_bool(normalizers, "normalizers")

    if g.weights.size == 1:
        pairs = [(i, 0) for i in range(s.weights.size)]
        weights = s.weights.copy()
    else:
        P = mixture_transport_plan(
            s.weights, s.means, s.covariances, g.weights, g.means, g.covariances
        )
        kept = P > plan_threshold
        for axis, label in ((1, "start"), (0, "goal")):
            for k in np.flatnonzero(~kept.any(axis=axis)):
                raise ValueError(
                    f"plan_threshold={plan_threshold!r} drops every pair of {label} component "
                    f"{k} from the GMM-OT plan (its largest entry is "
                    f"{float(P.max(axis=axis)[k]):.3g}); use a smaller threshold"
                )
        pairs = [(int(i), int(j)) for i, j in zip(*np.nonzero(kept), strict=True)]
        weights = np.array([P[i, j] for i, j in pairs])
        weights /= weights.sum()
    src = np.array([i for i, _ in pairs])
    dst = np.array([j for _, j in pairs])
    m0, c0 = s.means[src], s.covariances[src]
    m1, c1 = g.means[dst], g.covariances[dst]

    if n_steps is None:
        n_steps = max(1, math.ceil(float(np.max(np.linalg.norm(m1 - m0, axis=1))) / step_length))
    grid = np.arange(n_steps + 1) / n_steps
    means, covs = gaussian_geodesic(m0, c0, m1, c1, grid)
    W = np.broadcast_to(weights, (n_steps + 1, weights.size))
    diagnostics = {"s": grid}
    if normalizers:
        diagnostics["log_normalizers"] = _log_normalizers(occupancy, resolution, means, covs)
    traj = DensityTrajectory(
        planner="snmm-di",
        weights=np.array(W),
        means=means,
        covariances=covs,
        occupancy=occupancy,
        resolution=resolution,
        goal_weights=g.weights,
        goal_means=g.means,
        goal_covariances=g.covariances,
        skewed=True,
        tolerance=_TOLERANCE,
        termination="interpolated",
        diagnostics=diagnostics,
    )
    # The last iterate is the goal: each geodesic ends at its goal component's parameters
    # exactly (gaussian_geodesic), so where the pairs' weights add up to the goal's weights
    # its density is the goal's; otherwise (a threshold dropped pairs) check it on the grid.
    landed = np.array_equal(means[-1], m1) and np.array_equal(covs[-1], c1)
    sums = np.bincount(dst, weights=weights, minlength=g.weights.size)
    if landed and np.abs(sums - g.weights).max() <= 1e-12:
        converged = True
    else:
        converged = traj.final_distance <= _TOLERANCE
    return replace(traj, converged=converged, planning_seconds=time.perf_counter() - t0)
