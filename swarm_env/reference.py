"""The reference: a planned density trajectory, re-timed for the agents, and its pull.

:func:`plan` runs one of the distribution path planners of :mod:`planners` from a
forest's start mixture to its goal, re-times the result so that no component moves faster
than the agents (``DensityTrajectory.retime``), and caches it by layout and parameters (the
:data:`PLAN_CACHE_SIZE` most recently used) so that an environment's reset does not plan
again. :class:`PullField` evaluates, for agents
at given positions, the direction in which the planned density grows fastest;
:meth:`PullField.at` (a :class:`FieldAt`) gives that pull and the distance outside the
planned components' regions at one step's positions from one Mahalanobis pass.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
from collections import OrderedDict
from typing import Any, NamedTuple

import numpy as np

from planners import numerics
from planners.apf import APFSettings
from planners.registry import PLANNERS, get_planner
from planners.windowed import window_log_normalizers

__all__ = [
    "MIX_CHUNK_VALUES",
    "PLAN_CACHE_SIZE",
    "WINDOW_TIMES",
    "FieldAt",
    "PullField",
    "Regions",
    "clear_cache",
    "plan",
    "plan_between",
]

#: The most plans kept (least recently used first out): random layouts would otherwise
#: grow the cache without limit.
PLAN_CACHE_SIZE = 32

#: Grid values (components x grid terms) a pull field's normalisers are summed over at once.
MIX_CHUNK_VALUES = 1 << 20
#: Time indices a windowed pull field's normalisers are summed for at once (a re-plan's
#: field is used for a few tens of steps).
WINDOW_TIMES = 10

_CACHE: OrderedDict[str, tuple[Any, Any, PullField]] = OrderedDict()


class _PlanGrid(NamedTuple):
    """The plan's quadrature grid as the pull field uses it."""

    nodes: np.ndarray  # (M', 2) free nodes
    log_q: np.ndarray | None  # (M',) log Q there; None for a binary Q
    cell_area: float
    axes: tuple[np.ndarray, np.ndarray, np.ndarray] | None  # xs (nx,), ys (ny,), blocked (b, 2)


class Regions:
    """The ellipses ``(x - μ_i)^T Σ_i^-1 (x - μ_i) <= s^2`` of a mixture's components.

    Parameters
    ----------
    means : ndarray, shape (K, 2)
    covariances : ndarray, shape (K, 2, 2)
    sigmas : float
        The Mahalanobis radius s.
    """

    def __init__(self, means: np.ndarray, covariances: np.ndarray, sigmas: float) -> None:
        covariances = np.asarray(covariances, dtype=np.float64)
        self._set(
            means,
            numerics.precision_cholesky(covariances),
            np.linalg.det(covariances) ** 0.25,  # geometric-mean standard deviation
            sigmas,
        )

    @classmethod
    def from_factors(
        cls, means: np.ndarray, prec_chol: np.ndarray, scales: np.ndarray, sigmas: float
    ) -> Regions:
        """The regions from precision Choleskys (K, 2, 2) and ``det(Σ_i)^(1/4)`` (K,)."""
        regions = cls.__new__(cls)
        regions._set(means, prec_chol, scales, sigmas)
        return regions

    def _set(self, means, prec_chol, scales, sigmas) -> None:
        self.means = np.asarray(means, dtype=np.float64)
        self.prec_chol = prec_chol
        self.scales = scales
        self.sigmas = float(sigmas)

    def mahalanobis(self, X: np.ndarray) -> np.ndarray:
        """Mahalanobis distance of each point to each component's mean, shape (n, K)."""
        return np.sqrt(numerics.squared_mahalanobis(X, self.means, self.prec_chol))

    def inside(self, X: np.ndarray) -> np.ndarray:
        """Whether each point lies in some component's region, shape (n,) of bool."""
        return (self.mahalanobis(X) <= self.sigmas).any(axis=1)

    def outside_distance(self, X: np.ndarray, sigmas: float | None = None) -> np.ndarray:
        """``min_i max(0, m_i(x) - s) * scale_i``: roughly metres outside the regions, (n,).

        ``sigmas``: regions of that many Mahalanobis units instead of :attr:`sigmas`.
        """
        return self.outside_from_mahalanobis(self.mahalanobis(X), sigmas)

    def outside_from_mahalanobis(self, m: np.ndarray, sigmas: float | None = None) -> np.ndarray:
        """:meth:`outside_distance` from the Mahalanobis distances m (n, K) of the points.

        ``sigmas``: regions of that many Mahalanobis units instead of :attr:`sigmas`.
        """
        s = self.sigmas if sigmas is None else sigmas
        excess = np.maximum(m - s, 0.0) * self.scales[None, :]
        return excess.min(axis=1)


class PullField:
    """The pull of a planned density trajectory on agents.

    Away from obstacles the skewing function is 1, so the planned log-density is
    ``log Σ_i ω_i φ(x | μ_i, Σ_i) / c_i`` and its gradient is

        g(x) = Σ_i γ_i(x) Σ_i^-1 (μ_i - x),   γ_i ∝ ω_i φ(x | μ_i, Σ_i) / c_i,

    with γ the responsibilities. The pull is ``g / max(1, |g|)``: its direction, with a
    length that fades to zero at a mode and saturates at 1 far away.

    Parameters
    ----------
    trajectory : planners.DensityTrajectory
        Re-timed, with arrays ``weights`` (T, K), ``means`` (T, K, 2), ``covariances``
        (T, K, 2, 2).
    sigmas : float
        Mahalanobis radius of the components' regions (:meth:`regions`).
    window : float, optional
        Sum the normalisers that are not summed by factors over each component's window of
        this many marginal standard deviations (:mod:`planners.windowed`, within
        ``4 Φ(-window)`` of the whole grid's), :data:`WINDOW_TIMES` time indices at a time
        (a re-plan's field is used for a few tens of steps); None (the default) sums the
        whole grid.
    """

    def __init__(self, trajectory: Any, sigmas: float, window: float | None = None) -> None:
        self.trajectory = trajectory
        self.weights = np.asarray(trajectory.weights, dtype=np.float64)
        self.means = np.asarray(trajectory.means, dtype=np.float64)
        self.covariances = np.asarray(trajectory.covariances, dtype=np.float64)
        T, K = self.means.shape[:2]
        flat = numerics.precision_cholesky(self.covariances.reshape(T * K, 2, 2))
        self._prec_chol = flat.reshape(T, K, 2, 2)
        # Σ_i^-1 = L_i L_i^T from the same factors (numerics.precision_cholesky).
        self.precisions = self._prec_chol @ np.swapaxes(self._prec_chol, -1, -2)
        self._scales = np.linalg.det(self.covariances) ** 0.25  # (T, K), as Regions'
        self.sigmas = sigmas
        self._regions: tuple[int, Regions] | None = None
        self._occupancy = trajectory.density_occupancy
        self._resolution = trajectory.resolution
        with np.errstate(divide="ignore"):
            self._log_weights = np.log(self.weights)
        # log ω_i - log c_i per time index, computed when first needed (a new layout's reset
        # then costs one time's normalisers, not T).
        self._log_mix = np.empty((T, K))
        self._have_mix = np.zeros(T, dtype=bool)
        self._grid: _PlanGrid | None = None
        self._window = window

    def log_normalizers(self, k: int) -> np.ndarray:
        """The normalisers log c_i at time index k on the plan's quadrature grid, shape (K,)."""
        return self._log_weights[k] - self._mix(k)

    def _mix(self, k: int) -> np.ndarray:
        """The log weights minus the log normalisers at time index k, (K,), computed once.

        A missing row is computed with the missing rows after it, up to
        :data:`MIX_CHUNK_VALUES` grid values at once (the agents step through the times in
        order, and one call for many components costs little more than one for K): the
        same numbers, since every component's sum is its own.
        """
        if not self._have_mix[k]:
            T, K = self._log_mix.shape
            grid = self._quadrature_grid()
            factored = grid.axes is not None and not self._prec_chol[k, :, 1, 0].any()
            per_time = K * (
                grid.axes[0].size + grid.axes[1].size + grid.axes[2].shape[0]
                if factored
                else grid.nodes.shape[0]
            )
            stop = min(T, k + max(1, MIX_CHUNK_VALUES // max(per_time, 1)))
            if self._window is not None:
                stop = min(T, k + WINDOW_TIMES)
            missing = ~self._have_mix[k:stop]  # missing[0]: k itself
            ks = np.arange(k, k + (missing.size if missing.all() else int(np.argmin(missing))))
            log_c = self._log_normalizers(ks)
            self._log_mix[ks] = self._log_weights[ks] - log_c.reshape(ks.size, K)
            self._have_mix[ks] = True
        return self._log_mix[k]

    def _log_normalizers(self, ks: np.ndarray) -> np.ndarray:
        """The log normalisers log c_i at the time indices ks on the plan's grid, (len(ks) K,).

        On a binary skewing function (a forest), components with axis-aligned covariances
        (SNMM-DI between axis-aligned start and goal components keeps them so) are summed
        by factors (:func:`planners.numerics.separable_log_normalizers`: the same quadrature,
        O(nx + ny + blocked nodes) instead of O(nx ny)); the others, and any component with
        less than :data:`planners.grid_sums.SEPARABLE_MIN_FREE` of its grid mass on free
        nodes (where the factored sum's subtraction would lose digits), by the direct sum
        over the free nodes (:func:`planners.numerics.separable_where_exact` chooses).
        """
        grid = self._quadrature_grid()
        means = self.means[ks].reshape(-1, 2)
        prec_chol = self._prec_chol[ks].reshape(-1, 2, 2)
        log_c = np.empty(means.shape[0])
        direct = np.ones(means.shape[0], dtype=bool)
        if grid.axes is not None:
            log_c, done = numerics.separable_where_exact(
                *grid.axes, grid.cell_area, means, prec_chol
            )
            direct = ~done
        if direct.any() and self._window is not None:
            quad = self._occupancy.quadrature(self._resolution)
            log_c[direct] = window_log_normalizers(
                quad, means[direct], prec_chol[direct], sigmas=self._window
            )
        elif direct.any():
            log_c[direct] = numerics.grid_log_normalizers(
                grid.nodes, grid.log_q, grid.cell_area, means[direct], prec_chol[direct]
            )
        return log_c

    def _quadrature_grid(self) -> _PlanGrid:
        """The plan's quadrature grid: its free nodes, log Q there, and its axes if binary."""
        if self._grid is None:
            quad = self._occupancy.quadrature(self._resolution)
            _, nodes, log_q = numerics.free_nodes(quad)
            axes = None
            if not log_q.any():  # binary Q: log Q = 0 on every free node
                log_q = None
                ny, nx = quad.shape
                blocked = np.argwhere(quad.free.reshape(ny, nx) == 0.0)
                axes = (quad.points[:nx, 0], quad.points[::nx, 1], blocked)
            self._grid = _PlanGrid(nodes, log_q, quad.cell_area, axes)
        return self._grid

    @property
    def n_times(self) -> int:
        """T, the number of planned times."""
        return self.means.shape[0]

    def responsibilities(self, X: np.ndarray, k: int) -> np.ndarray:
        """The responsibilities γ_i(x) at time index k, shape (n, K), by ``numerics``."""
        return self.at(X, k).responsibilities()

    def gradient(self, X: np.ndarray, k: int) -> np.ndarray:
        """g(x), the gradient of the planned log-density away from obstacles, (n, 2)."""
        return self.at(X, k).gradient()

    def pull(self, X: np.ndarray, k: int) -> np.ndarray:
        """``g / max(1, |g|)`` at time index k, shape (n, 2)."""
        return self.at(X, k).pull()

    def regions(self, k: int) -> Regions:
        """The components' regions at time index k."""
        if self._regions is None or self._regions[0] != k:
            regions = Regions.from_factors(
                self.means[k], self._prec_chol[k], self._scales[k], self.sigmas
            )
            self._regions = (k, regions)
        return self._regions[1]

    def at(self, X: np.ndarray, k: int) -> FieldAt:
        """The field at points X (n, 2) and time index k: its pull and regions, one pass."""
        return FieldAt(self, X, k)

    def density_grid(self, k: int, resolution: float = 0.25) -> np.ndarray:
        """The planned density on a grid over the workspace, shape (ny, nx)."""
        return self.trajectory.density_grid(k, resolution=resolution)


class FieldAt:
    """A :class:`PullField` at points X and time index k, from one Mahalanobis pass.

    The pull (through the responsibilities) and the distance outside the components'
    regions both start from the squared Mahalanobis distances of X to the components at k;
    an env asks for both at the agents' positions every step, so they are formed once.
    Every value equals, bit for bit, that of the field's own methods.

    Parameters
    ----------
    field : PullField
    X : ndarray, shape (n, 2)
        Not copied: not to be changed while this is in use.
    k : int
        A time index of the field.
    """

    def __init__(self, field: PullField, X: np.ndarray, k: int) -> None:
        self.field, self.X, self.k = field, X, k
        self._sq: np.ndarray | None = None

    def squared_mahalanobis(self) -> np.ndarray:
        """``|L_i^T (x - μ_i)|^2`` at time index k, shape (n, K) (computed once)."""
        if self._sq is None:
            f = self.field
            self._sq = numerics.squared_mahalanobis(self.X, f.means[self.k], f._prec_chol[self.k])
        return self._sq

    def responsibilities(self) -> np.ndarray:
        """γ_i(x) ∝ ω_i φ(x | μ_i, Σ_i) / c_i, shape (n, K)."""
        f, k = self.field, self.k
        log_phi = numerics.log_gaussian_from_squared(self.squared_mahalanobis(), f._prec_chol[k])
        return numerics.responsibilities(log_phi + f._mix(k))[1]

    def gradient(self) -> np.ndarray:
        """g(x) = Σ_i γ_i(x) Σ_i^-1 (μ_i - x), shape (n, 2)."""
        f, k, X = self.field, self.k, self.X
        if f.means.shape[1] == 1:  # one component: γ = 1
            return (f.means[k, 0] - X) @ f.precisions[k, 0].T
        gamma = self.responsibilities()  # (n, K)
        (mx, my), P = f.means[k].T, f.precisions[k]
        dx, dy = mx[None, :] - X[:, 0, None], my[None, :] - X[:, 1, None]  # μ_i - x, (n, K)
        # Σ_i^-1 (μ_i - x), (n, K, 2): written out, as einsum("kij,nkj->nki") rounds, faster.
        pulled = np.stack(
            [P[:, 0, 0] * dx + P[:, 0, 1] * dy, P[:, 1, 0] * dx + P[:, 1, 1] * dy], axis=-1
        )
        return np.einsum("nk,nki->ni", gamma, pulled)

    def pull(self) -> np.ndarray:
        """``g / max(1, |g|)``, shape (n, 2)."""
        g = self.gradient()
        return g / np.maximum(1.0, np.sqrt(np.sum(g * g, axis=1)))[:, None]

    def outside_distance(self, sigmas: float | None = None) -> np.ndarray:
        """:meth:`Regions.outside_distance` of X for the regions at k (of ``sigmas``), (n,)."""
        m = np.sqrt(self.squared_mahalanobis())
        return self.field.regions(self.k).outside_from_mahalanobis(m, sigmas)


def _check_planner_kwargs(name: str, planner_kwargs: dict[str, Any]) -> None:
    """Unknown planner arguments are a ValueError naming them (not the planner's TypeError).

    ``planner_kwargs`` are keyword arguments of ``planners.PLANNERS[name]``: for SNMM-APF and
    GMM-APF ``settings`` (an :class:`~planners.APFSettings`) and ``verbose``. A setting given
    on its own (``max_steps=500``) is refused with the spelling that works.
    """
    func = get_planner(name)
    parameters = inspect.signature(func).parameters
    known = {
        p
        for p, spec in parameters.items()
        if spec.kind is inspect.Parameter.KEYWORD_ONLY
        or (spec.kind is inspect.Parameter.POSITIONAL_OR_KEYWORD and p not in ("start", "goal"))
    }
    unknown = sorted(set(planner_kwargs) - known, key=str)
    if unknown:
        hint = ""
        fields = {f.name for f in dataclasses.fields(APFSettings)}
        settings_fields = [k for k in unknown if k in fields]
        if "settings" in known and settings_fields:
            spelled = ", ".join(f"{k}={planner_kwargs[k]!r}" for k in settings_fields)
            hint = f"; APF settings travel as one object: {{'settings': APFSettings({spelled})}}"
        raise ValueError(
            f"planner_kwargs {unknown} are not arguments of planners.{func.__name__} "
            f"(reference={name!r}); expected some of {sorted(known)}{hint}"
        )
    settings = planner_kwargs.get("settings")
    if "settings" in known and settings is not None and not isinstance(settings, APFSettings):
        raise ValueError(
            f"planner_kwargs['settings'] must be an APFSettings or None (reference={name!r}); "
            f"got {type(settings).__name__} {settings!r:.200}"
        )


def _key_value(value: Any) -> Any:
    """JSON for the plan cache's key: a settings dataclass by its fields, else its repr."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {type(value).__name__: dataclasses.asdict(value)}
    return repr(value)


def plan(
    forest: Any,
    name: str,
    *,
    max_speed: float,
    dt: float,
    planner_kwargs: dict[str, Any],
    sigmas: float,
    verbose: bool = False,
) -> tuple[Any, Any, PullField]:
    """Plan from the forest's start to its goal, re-time, and cache.

    Parameters
    ----------
    forest : Forest
    name : str
        A key of :data:`planners.PLANNERS`.
    max_speed : float
        The agents' top speed, m/s: no planned component mean moves faster.
    dt : float
        The control period, s: the re-timed trajectory has one density per control period.
    planner_kwargs : dict
        Passed to the planner; a name it does not take is a ValueError. The APF planners
        take their settings as one object: ``{"settings": APFSettings(max_steps=500)}``.
    sigmas : float
        Mahalanobis radius of the planned components' regions (used for rewards).
    verbose : bool
        Passed to planners that show a progress bar (unless ``planner_kwargs`` sets it).

    Returns
    -------
    planned : planners.DensityTrajectory
        The planner's iterates (``n_steps`` is the paper's "Step").
    trajectory : planners.DensityTrajectory
        Re-timed: ``trajectory.at(t)`` is the planned density after t control periods.
    field : PullField
    """
    return plan_between(
        forest.start,
        forest.goal,
        name,
        max_speed=max_speed,
        dt=dt,
        planner_kwargs=planner_kwargs,
        sigmas=sigmas,
        verbose=verbose,
        layout=forest.to_dict(),
    )


def plan_between(
    start: Any,
    goal: Any,
    name: str,
    *,
    max_speed: float,
    dt: float,
    planner_kwargs: dict[str, Any],
    sigmas: float,
    verbose: bool = False,
    layout: dict[str, Any] | None = None,
    cache: bool = True,
    window: float | None = None,
) -> tuple[Any, Any, PullField]:
    """:func:`plan` from any start mixture to any goal on one map (a re-plan's).

    ``layout`` names the plan in the cache (a forest's ``to_dict()``); by default the two
    mixtures' own descriptions (their map included) do. ``cache=False`` plans without
    looking in the cache or adding to it. ``window`` is the pull field's
    (:class:`PullField`).
    """
    if name not in PLANNERS:
        raise ValueError(f"reference must be one of {sorted(PLANNERS)}; got {name!r}")
    _check_planner_kwargs(name, planner_kwargs)
    if not cache:
        return _plan_now(start, goal, name, max_speed, dt, planner_kwargs, sigmas, verbose, window)
    if layout is None:
        layout = {"start": start.to_dict(), "goal": goal.to_dict()}
    key = json.dumps(
        {
            "forest": layout,
            "planner": name,
            "max_speed": max_speed,
            "dt": dt,
            "kwargs": {k: v for k, v in planner_kwargs.items() if k != "verbose"},
            "sigmas": sigmas,
            "window": window,
        },
        sort_keys=True,
        default=_key_value,
    )
    if key in _CACHE:
        _CACHE.move_to_end(key)
    else:
        _CACHE[key] = _plan_now(
            start, goal, name, max_speed, dt, planner_kwargs, sigmas, verbose, window
        )
        while len(_CACHE) > PLAN_CACHE_SIZE:
            _CACHE.popitem(last=False)
    return _CACHE[key]


def _plan_now(start, goal, name, max_speed, dt, planner_kwargs, sigmas, verbose, window=None):
    """Run the planner, re-time its iterates and make their pull field."""
    func = get_planner(name)
    kwargs = dict(planner_kwargs)
    if "verbose" in inspect.signature(func).parameters:
        kwargs.setdefault("verbose", verbose)
    planned = func(start, goal, **kwargs)
    timed = planned.retime(max_speed, dt)
    return planned, timed, PullField(timed, sigmas, window)


def clear_cache() -> None:
    """Forget every cached plan."""
    _CACHE.clear()
