"""Re-planning during an episode: the reference planned again from where the agents are.

The reference of an env is planned once at reset and then followed by the clock (open
loop). With ``replan_every=K`` the env closes the loop: every K control periods
:func:`replan` fits a BRF-SNMM to the working agents' positions (the fitting of
``start="learned"``, :func:`swarm_env.learned_start.fit_positions`, warm-started from the
previous fit), plans from it to the goal now on the occupancy map now (SNMM-DI, or an APF
planner), and re-times the plan from the current step: the returned :class:`Replan`'s
``trajectory.at(0)`` is the density at the re-plan's step t, ``index(t')`` maps a later step
to the plan's time index. The pull and the reward's reference switch to it at step t.

Every working agent is fitted, those already in the goal too: they stay counted, and the
plan keeps a component where they are (its path to the goal is short) rather than pulling
them out. Failed agents are left out of the fit (they cannot follow a plan) and are in the
occupancy it is given as obstacles (:meth:`swarm_env.disturbances.Disturbances.occupancy_now`).

What it costs (BENCHMARKS.md): the fit's integrals and the new plan's normalisers are summed
over each component's window of :data:`~planners.windowed.WINDOW_SIGMAS` standard
deviations (:mod:`planners.windowed`, within ``4 Φ(-6)`` of the whole grid's normaliser),
the warm start is first moved to the positions by one Gaussian EM step, and L-BFGS stops at
:data:`FIT_TOL`. A fitted component of less than one agent's weight is dropped.

The plan starts from the fit with its spread floored (:mod:`swarm_env.packing`): a fit is as
tight as the swarm is, and planning from a swarm packed against a gap keeps it packed. No
component's peak agent density may exceed what the agents' discs allow at the packing
fraction, nor the densest component of the plan in force at that step. A component is
widened across before it is lengthened: a swarm strung out in a line through a gap is
floored to a band of the same length, not to a longer line whose plan would first pull its
ends outwards.

With ``max_fit_points`` set, above that many agents the fit sees a uniform subsample of
that many (drawn from the env's generator): the parameters' sampling error then grows as
``1 / sqrt(max_fit_points)`` instead of ``1 / sqrt(n)`` (about 3 cm on a mean for a 1 m
spread at 1,000 points). It is off by default: BENCHMARKS.md shows it did not pay.

SNMM-DI re-plans take milliseconds and are not kept in the plan cache (they would push the
reset plans out of it); the APF planners' re-plans go through the cache
(:func:`swarm_env.reference.plan_between`), so a replayed episode does not plan again.

The fit is deterministic (one BLAS thread, one seed drawn from the generator), so the same
seed gives the same re-plans in any process. The timings in the record are wall time and
differ from run to run; nothing else does.
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planners import brfsn
from planners.fitting import MIN_CELLS_PER_STD
from planners.occupancy import OccupancyMap
from planners.snmm import SkewNormalMixture
from planners.validation import check_float, check_int, check_points
from planners.windowed import WINDOW_SIGMAS
from swarm_env.forest_layout import QUADRATURE_RESOLUTION
from swarm_env.learned_start import fit_positions, one_blas_thread
from swarm_env.packing import PACKING_FRACTION, peak_density, spread_floor
from swarm_env.reference import PullField, plan_between
from swarm_env.world import AGENT_RADIUS

__all__ = [
    "FAILED_OBSTACLES",
    "FIT_TOL",
    "MIN_COMPONENT_AGENTS",
    "Replan",
    "ReplanConfig",
    "replan",
]

#: A fitted component of less than this many agents' weight (ω_i n) explains no agent: the
#: re-plan drops it (its warm start has one component fewer from then on).
MIN_COMPONENT_AGENTS = 1.0
#: Whether the re-plan's occupancy has the failed agents as obstacles by default (discs of the
#: agents' radius where they stopped; see BENCHMARKS.md for what it did on validation layouts).
FAILED_OBSTACLES = True
#: The re-plan's fit tolerance (:class:`planners.SkewNormalMixture`'s ``tol``; L-BFGS stops
#: when an iteration lowers the mean negative log-likelihood by less than ``tol / 1000`` of
#: it, about 3e-6 nats per point). The maximum-likelihood parameters themselves are uncertain
#: by their sampling error, an excess of about ``p / 2n`` nats per point for p parameters (5e-4
#: for 11 parameters at 10,000 agents): stopping there moves them by a small fraction of it
#: (tests/test_replanning.py checks a re-plan still recovers a known mixture within sampling
#: error).
FIT_TOL = 1e-3


@dataclass(frozen=True)
class ReplanConfig:
    """When and how an env re-plans.

    Parameters
    ----------
    every : int, >= 0
        Re-plan every this many control periods (at t = K, 2K, ...); 0 never (open loop).
    max_fit_points : int or None
        Fit a uniform subsample of this many positions when there are more; None (the
        default) fits all: the fit's cost is its grid's, and a subsample did not make it
        cheaper at 300 to 10,000 agents (BENCHMARKS.md).
    warm_start : bool
        Start each fit from the previous one (else from scikit-learn's Gaussian mixture).
    resolution : float, > 0
        Cell size (m) of the quadrature grid the plan's densities are summed on (the pull's
        normalisers, every step); the forest's
        (:data:`~swarm_env.forest_layout.QUADRATURE_RESOLUTION`) by default. Twice as coarse
        is four times fewer nodes (see BENCHMARKS.md for what it saves).
    window_sigmas : float or None, >= 3
        The fit's and the plan's integrals are summed over each component's window of this
        many marginal standard deviations (:mod:`planners.windowed`: within ``4 Φ(-s)`` of
        the whole grid's normaliser); None sums the whole grid.
    fit_tol : float, >= 0
        The fit's tolerance (:data:`FIT_TOL`).
    packing_fraction : float in (0, 1] or None
        η of the spread floor (:func:`swarm_env.packing.spread_floor`, its default
        :data:`swarm_env.packing.PACKING_FRACTION`); None: no packing floor.
    plan_floor : bool
        Also hold every fitted component no denser at its peak than the densest component
        of the plan in force at the re-plan's step (the swarm is not squeezed tighter than
        the plan it was following would have it).
    failed_obstacles : bool
        The re-plan's occupancy has the failed agents as obstacles
        (:meth:`swarm_env.disturbances.Disturbances.occupancy_now`); see
        :data:`FAILED_OBSTACLES` for the default.
    """

    every: int = 0
    max_fit_points: int | None = None
    warm_start: bool = True
    resolution: float = QUADRATURE_RESOLUTION
    window_sigmas: float | None = WINDOW_SIGMAS
    fit_tol: float = FIT_TOL
    packing_fraction: float | None = PACKING_FRACTION
    plan_floor: bool = True
    failed_obstacles: bool = FAILED_OBSTACLES

    def __post_init__(self) -> None:
        object.__setattr__(self, "every", check_int(self.every, "replan_every", low=0))
        if self.max_fit_points is not None:
            points = check_int(self.max_fit_points, "max_fit_points", low=1)
            object.__setattr__(self, "max_fit_points", points)
        resolution = check_float(self.resolution, "replan resolution", low=0.0, low_open=True)
        object.__setattr__(self, "resolution", resolution)
        if not isinstance(self.warm_start, bool):
            raise ValueError(f"warm_start must be True or False; got {self.warm_start!r}")
        if self.window_sigmas is not None:
            window = check_float(self.window_sigmas, "window_sigmas", low=3.0)
            object.__setattr__(self, "window_sigmas", window)
        object.__setattr__(self, "fit_tol", check_float(self.fit_tol, "fit_tol", low=0.0))
        if self.packing_fraction is not None:
            eta = check_float(self.packing_fraction, "packing_fraction", low=0.0, high=1.0)
            object.__setattr__(self, "packing_fraction", eta)
        for name in ("plan_floor", "failed_obstacles"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False; got {getattr(self, name)!r}")

    @property
    def active(self) -> bool:
        """Whether the env re-plans at all."""
        return self.every > 0

    def due(self, t: int) -> bool:
        """Whether to re-plan at step t (t control periods since reset; never at 0)."""
        return self.every > 0 and t > 0 and t % self.every == 0


@dataclass(frozen=True, eq=False)
class Replan:
    """One re-plan: the fitted mixture, the plan from it and when and what it cost.

    Attributes
    ----------
    t : int
        The step it was made at: ``trajectory.at(0)`` is the planned density at step t.
    start : SkewNormalMixture
        The mixture planned from: the fit, its empty components dropped, its spread floored
        (:func:`~swarm_env.packing.spread_floor`).
    fitted : SkewNormalMixture
        The fit with its empty components dropped, before the floor (the next re-plan's
        warm start).
    planned, trajectory : planners.DensityTrajectory
        The planner's iterates and the plan re-timed from step t.
    field : PullField
        The re-timed plan's pull.
    n_fitted : int
        Positions the fit saw.
    warm : bool
        Whether the fit that was kept started from the previous one.
    fit_seconds, plan_seconds : float
        Wall time of the fit, and of planning plus re-timing.
    """

    t: int
    start: SkewNormalMixture
    fitted: SkewNormalMixture
    planned: Any
    trajectory: Any
    field: PullField
    n_fitted: int
    warm: bool
    fit_seconds: float
    plan_seconds: float
    info: dict[str, Any] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(
            self,
            "info",
            {
                "replan_step": self.t,
                "replan_seconds": self.fit_seconds + self.plan_seconds,
                "replan_fit_seconds": self.fit_seconds,
                "replan_plan_seconds": self.plan_seconds,
                "replan_fitted": self.n_fitted,
            },
        )

    @property
    def seconds(self) -> float:
        """Wall time of the whole re-plan (fit, plan and re-time)."""
        return self.fit_seconds + self.plan_seconds

    def index(self, t: int) -> int:
        """The plan's time index at step t >= self.t (the last one once the plan has ended)."""
        return min(max(t - self.t, 0), self.trajectory.means.shape[0] - 1)


def _on(model: SkewNormalMixture, occupancy: OccupancyMap, config: ReplanConfig):
    """The mixture on ``occupancy``, the plan's grid and window (itself when it already is)."""
    window = getattr(model, "window_sigmas", None)
    if (
        model.occupancy is occupancy
        and model.resolution == config.resolution
        and window == config.window_sigmas
    ):
        return model
    return SkewNormalMixture.from_parameters(
        model.weights_,
        model.means_,
        model.covariances_,
        occupancy=occupancy,
        resolution=config.resolution,
        window_sigmas=config.window_sigmas,
    )


_GOALS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _goal_on(goal: SkewNormalMixture, occupancy: OccupancyMap, config: ReplanConfig):
    """:func:`_on` for the goal, kept while the goal and its map live.

    A goal rarely moves and an episode re-plans to it many times: this saves building it
    (its normalisers) again at every re-plan.
    """
    key = (config.resolution, config.window_sigmas)
    held = _GOALS.get(goal)
    if held is not None and held[0] is occupancy and held[1] == key:
        return goal if held[2] is None else held[2]
    moved = _on(goal, occupancy, config)
    # The goal itself is not held in its own entry (the entry would keep it alive).
    _GOALS[goal] = (occupancy, key, None if moved is goal else moved)
    return moved


def _fit(X, occupancy, K, seed, init, config: ReplanConfig) -> SkewNormalMixture:
    """The fit on the forest's grid, on the plan's grid; a ValueError if either fails.

    A component wider than the workspace is not warned of: :func:`_drop_empty` drops it.
    """
    fitted = fit_positions(
        X,
        occupancy,
        K,
        seed,
        init,
        window_sigmas=config.window_sigmas,
        tol=config.fit_tol,
        warn_wide=False,
    )
    return _on(fitted, occupancy, config)


def _floored(
    fitted: SkewNormalMixture, n: int, config: ReplanConfig, agent_radius: float, plan_now
) -> SkewNormalMixture:
    """The fit with its spread floored (:func:`~swarm_env.packing.spread_floor`): both caps."""
    caps = []
    if config.packing_fraction is not None:
        caps.append(config.packing_fraction / (np.pi * agent_radius**2))
    if config.plan_floor and plan_now is not None:
        caps.append(float(np.max(peak_density(plan_now[0], plan_now[1], n))))
    if not caps:
        return fitted
    C = spread_floor(fitted.weights_, fitted.covariances_, n, min(caps))
    if np.array_equal(C, fitted.covariances_):
        return fitted
    return _with(fitted, fitted.weights_, fitted.means_, C)


def _with(model: SkewNormalMixture, weights, means, covariances) -> SkewNormalMixture:
    """A mixture of these parameters on ``model``'s map, grid and window."""
    return SkewNormalMixture.from_parameters(
        weights,
        means,
        covariances,
        occupancy=model.occupancy,
        resolution=model.resolution,
        window_sigmas=model.window_sigmas,
    )


def _drop_empty(fitted: SkewNormalMixture, n: int) -> SkewNormalMixture:
    """The fit without its empty and its flat components (kept if none would be left).

    Empty: less than :data:`MIN_COMPONENT_AGENTS` agents' weight. Flat: a standard deviation
    wider than the workspace's diagonal (a few agents scattered far from the rest, which the
    likelihood explains by an ever wider component: the solver's stopping point sets its
    covariance, not the agents). The agents a dropped component held are then the others'.
    """
    (x0, y0), (x1, y1) = fitted.occupancy.bounds
    widest = np.sqrt(np.linalg.eigvalsh(fitted.covariances_)[:, -1])
    keep = (fitted.weights_ * n >= MIN_COMPONENT_AGENTS) & (widest <= np.hypot(x1 - x0, y1 - y0))
    if keep.all() or not keep.any():
        return fitted
    w = fitted.weights_[keep]
    return _with(fitted, w / w.sum(), fitted.means_[keep], fitted.covariances_[keep])


def _moved(previous: SkewNormalMixture, X: np.ndarray) -> SkewNormalMixture:
    """The warm start moved to the positions now: one Gaussian EM step from ``previous``.

    The responsibilities of ``previous``'s Gaussians at X, then each component's weight,
    mean and covariance from its weighted points (scikit-learn's M-step, its variances no
    smaller than the fit's bounds allow). Away from the trees this is the BRF-SNMM fit's
    fixed point already, so L-BFGS starts near the optimum (fewer iterations: 6 against 14
    in one Forest-II state at 300 agents).
    ``previous`` itself when a component would get less than one point's weight.
    """
    w, m, C = previous.weights_, previous.means_, previous.covariances_
    _, resp = brfsn.responsibilities(X, previous.occupancy, w, m, C, np.zeros(w.size))
    Nk = resp.sum(axis=0)
    if not (Nk >= 1.0).all():
        return previous
    means = resp.T @ X / Nk[:, None]
    d = X[None, :, :] - means[:, None, :]
    covs = np.einsum("nk,kni,knj->kij", resp, d, d) / Nk[:, None, None]
    # No narrower than the fit's bounds allow (MIN_CELLS_PER_STD grid cells; a swarm lined
    # up along a wall can be thinner than that).
    lam, vec = np.linalg.eigh(covs)
    lam = np.maximum(lam, (MIN_CELLS_PER_STD * QUADRATURE_RESOLUTION) ** 2 * (1.0 + 1e-9))
    covs = (vec * lam[:, None, :]) @ np.swapaxes(vec, 1, 2)
    try:
        return _with(previous, Nk / Nk.sum(), means, covs)
    except ValueError:  # e.g. a component moved into the trees
        return previous


def _planner_kwargs(reference: str, planner_kwargs: dict[str, Any] | None) -> dict[str, Any]:
    """The planner's arguments for a re-plan: SNMM-DI in one interpolation step by default.

    SNMM-DI moves each component along its Bures-Wasserstein geodesic, at constant W2 speed
    in s, and re-timing cuts the path by W2 length: one step re-times to the same densities
    as many (up to rounding; the tests check it) and skips re-timing segment by segment.
    """
    kwargs = dict(planner_kwargs or {})
    if reference == "snmm-di" and "n_steps" not in kwargs and "step_length" not in kwargs:
        kwargs["n_steps"] = 1
    return kwargs


def replan(
    positions: Any,
    occupancy: OccupancyMap,
    goal: SkewNormalMixture,
    previous: SkewNormalMixture,
    t: int,
    rng: np.random.Generator,
    *,
    reference: str,
    max_speed: float,
    dt: float,
    sigmas: float,
    planner_kwargs: dict[str, Any] | None = None,
    config: ReplanConfig = ReplanConfig(),
    agent_radius: float = AGENT_RADIUS,
    plan_now: tuple[np.ndarray, np.ndarray] | None = None,
) -> Replan:
    """Fit the agents' mixture now, plan from it to the goal, re-time from step t.

    Parameters
    ----------
    positions : array-like, shape (n, 2)
        The working agents' positions now, metres (n at least the components). Those where
        the occupancy's Q is 0 (an agent pressed into a failed agent's disc) are left out.
    occupancy : OccupancyMap
        The trees now (the forest's map while no tree moves).
    goal : SkewNormalMixture
        The goal now (moved to ``occupancy`` if on another map).
    previous : SkewNormalMixture
        The last fitted (or the reset's planning) start: its component count is the fit's,
        and with ``config.warm_start`` its parameters start the fit.
    t : int
        The step of the re-plan.
    rng : numpy.random.Generator
        The env's generator: one integer (the fit's seed) is drawn, and the subsample when
        there are more than ``config.max_fit_points`` positions.
    reference : str
        A planner of :data:`planners.PLANNERS`.
    max_speed, dt : float
        The re-timing's speed (m/s) and control period (s).
    sigmas : float
        The Mahalanobis radius of the plan's regions (the env's goal region).
    planner_kwargs : dict, optional
        As for :func:`swarm_env.reference.plan`.
    config : ReplanConfig
    agent_radius : float
        The agents' radius, m (the packing floor's).
    plan_now : (weights (K',), covariances (K', 2, 2)), optional
        The plan in force at step t (the plan floor's; see :class:`ReplanConfig`).

    Returns
    -------
    Replan

    Raises
    ------
    ValueError
        On malformed positions, too few of them, or a fit that fails from the warm start
        and from scikit-learn's start alike (naming the step).
    """
    X = check_points(positions, "positions")
    t = check_int(t, "t", low=0)
    K = int(np.asarray(previous.weights_).size)
    if X.shape[0] < K:
        raise ValueError(
            f"a re-plan of {K} components needs at least {K} positions; got {X.shape[0]}"
        )
    t0 = time.perf_counter()
    free = occupancy.free_probability(X) > 0.0
    if not free.all():  # an agent pressed into a failed one's disc: the fit cannot see it
        X = X[free]
        if X.shape[0] < K:
            raise ValueError(f"a re-plan of {K} components has {X.shape[0]} free positions")
    n = X.shape[0]
    m = config.max_fit_points
    if m is not None and X.shape[0] > m:
        X = X[np.sort(rng.choice(X.shape[0], size=m, replace=False))]
    seed = int(rng.integers(np.iinfo(np.int32).max))
    fitted, warm = None, config.warm_start
    if warm:
        try:
            fitted = _fit(X, occupancy, K, seed, _moved(previous, X), config)
        except ValueError:
            warm = False
    if fitted is None:
        try:
            fitted = _fit(X, occupancy, K, seed, None, config)
        except ValueError as exc:
            raise ValueError(f"the re-plan at step {t} could not fit the agents: {exc}") from exc
    fitted = _drop_empty(fitted, n)
    start = _floored(fitted, n, config, agent_radius, plan_now)
    t1 = time.perf_counter()
    with one_blas_thread():  # a threaded BLAS wakes its threads for the plan's few dot products
        planned, trajectory, pull = plan_between(
            start,
            _goal_on(goal, occupancy, config),
            reference,
            max_speed=max_speed,
            dt=dt,
            planner_kwargs=_planner_kwargs(reference, planner_kwargs),
            sigmas=sigmas,
            cache=reference != "snmm-di",
            window=config.window_sigmas,
        )
    t2 = time.perf_counter()
    return Replan(
        t=t,
        start=start,
        fitted=fitted,
        planned=planned,
        trajectory=trajectory,
        field=pull,
        n_fitted=int(X.shape[0]),
        warm=warm,
        fit_seconds=t1 - t0,
        plan_seconds=t2 - t1,
    )
