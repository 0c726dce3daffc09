"""The reference: a planned density trajectory, re-timed for the agents, and its pull.

:func:`plan` runs one of the distribution path planners of :mod:`planners` from a
forest's start mixture to its goal, re-times the result so that no component moves faster
than the agents (``DensityTrajectory.retime``), and caches it by layout and parameters (the
:data:`PLAN_CACHE_SIZE` most recently used) so that an environment's reset does not plan
again. :class:`PullField` evaluates, for agents
at given positions, the direction in which the planned density grows fastest.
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

__all__ = ["PLAN_CACHE_SIZE", "PullField", "Regions", "clear_cache", "plan"]

#: The most plans kept (least recently used first out): random layouts would otherwise
#: grow the cache without limit.
PLAN_CACHE_SIZE = 32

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
        self.means = np.asarray(means, dtype=np.float64)
        covariances = np.asarray(covariances, dtype=np.float64)
        self.prec_chol = numerics.precision_cholesky(covariances)
        self.scales = np.linalg.det(covariances) ** 0.25  # geometric-mean standard deviation
        self.sigmas = float(sigmas)

    def mahalanobis(self, X: np.ndarray) -> np.ndarray:
        """Mahalanobis distance of each point to each component's mean, shape (n, K)."""
        return np.sqrt(numerics.squared_mahalanobis(X, self.means, self.prec_chol))

    def inside(self, X: np.ndarray) -> np.ndarray:
        """Whether each point lies in some component's region, shape (n,) of bool."""
        return (self.mahalanobis(X) <= self.sigmas).any(axis=1)

    def outside_distance(self, X: np.ndarray) -> np.ndarray:
        """``min_i max(0, m_i(x) - s) * scale_i``: roughly metres outside the regions, (n,)."""
        excess = np.maximum(self.mahalanobis(X) - self.sigmas, 0.0) * self.scales[None, :]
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
    """

    def __init__(self, trajectory: Any, sigmas: float) -> None:
        self.trajectory = trajectory
        self.weights = np.asarray(trajectory.weights, dtype=np.float64)
        self.means = np.asarray(trajectory.means, dtype=np.float64)
        self.covariances = np.asarray(trajectory.covariances, dtype=np.float64)
        T, K = self.means.shape[:2]
        flat = numerics.precision_cholesky(self.covariances.reshape(T * K, 2, 2))
        self._prec_chol = flat.reshape(T, K, 2, 2)
        # Σ_i^-1 = L_i L_i^T from the same factors (numerics.precision_cholesky).
        self.precisions = self._prec_chol @ np.swapaxes(self._prec_chol, -1, -2)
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

    def log_normalizers(self, k: int) -> np.ndarray:
        """The normalisers log c_i at time index k on the plan's quadrature grid, shape (K,)."""
        return self._log_weights[k] - self._mix(k)

    def _mix(self, k: int) -> np.ndarray:
        """The log weights minus the log normalisers at time index k, (K,), computed once."""
        row = self._log_mix[k]
        if not self._have_mix[k]:
            row[:] = self._log_weights[k] - self._log_normalizers(k)
            self._have_mix[k] = True
        return row

    def _log_normalizers(self, k: int) -> np.ndarray:
        """The log normalisers log c_i at time index k on the plan's grid, shape (K,).

        On a binary skewing function (a forest), components with axis-aligned covariances
        (SNMM-DI between axis-aligned start and goal components keeps them so) are summed
        by factors (:func:`planners.numerics.separable_log_normalizers`: the same quadrature,
        O(nx + ny + blocked nodes) instead of O(nx ny)); the others, and any component with
        less than :data:`planners.grid_sums.SEPARABLE_MIN_FREE` of its grid mass on free
        nodes (where the factored sum's subtraction would lose digits), by the direct sum
        over the free nodes (:func:`planners.numerics.separable_where_exact` chooses).
        """
        grid = self._quadrature_grid()
        means, prec_chol = self.means[k], self._prec_chol[k]
        log_c = np.empty(means.shape[0])
        direct = np.ones(means.shape[0], dtype=bool)
        if grid.axes is not None:
            log_c, done = numerics.separable_where_exact(
                *grid.axes, grid.cell_area, means, prec_chol
            )
            direct = ~done
        if direct.any():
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
        joint = numerics.log_gaussian(X, self.means[k], self._prec_chol[k]) + self._mix(k)
        return numerics.responsibilities(joint)[1]

    def gradient(self, X: np.ndarray, k: int) -> np.ndarray:
        """g(x), the gradient of the planned log-density away from obstacles, (n, 2)."""
        if self.means.shape[1] == 1:  # one component: γ = 1
            return (self.means[k, 0] - X) @ self.precisions[k, 0].T
        gamma = self.responsibilities(X, k)  # (n, K)
        d = self.means[k][None, :, :] - X[:, None, :]  # (n, K, 2)
        pulled = np.einsum("kij,nkj->nki", self.precisions[k], d)
        return np.einsum("nk,nki->ni", gamma, pulled)

    def pull(self, X: np.ndarray, k: int) -> np.ndarray:
        """``g / max(1, |g|)`` at time index k, shape (n, 2)."""
        g = self.gradient(X, k)
        return g / np.maximum(1.0, np.sqrt(np.sum(g * g, axis=1)))[:, None]

    def regions(self, k: int) -> Regions:
        """The components' regions at time index k."""
        if self._regions is None or self._regions[0] != k:
            self._regions = (k, Regions(self.means[k], self.covariances[k], self.sigmas))
        return self._regions[1]

    def density_grid(self, k: int, resolution: float = 0.25) -> np.ndarray:
        """The planned density on a grid over the workspace, shape (ny, nx)."""
        return self.trajectory.density_grid(k, resolution=resolution)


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
    if name not in PLANNERS:
        raise ValueError(f"reference must be one of {sorted(PLANNERS)}; got {name!r}")
    _check_planner_kwargs(name, planner_kwargs)
    key = json.dumps(
        {
            "forest": forest.to_dict(),
            "planner": name,
            "max_speed": max_speed,
            "dt": dt,
            "kwargs": {k: v for k, v in planner_kwargs.items() if k != "verbose"},
            "sigmas": sigmas,
        },
        sort_keys=True,
        default=_key_value,
    )
    if key in _CACHE:
        _CACHE.move_to_end(key)
    else:
        func = get_planner(name)
        kwargs = dict(planner_kwargs)
        if "verbose" in inspect.signature(func).parameters:
            kwargs.setdefault("verbose", verbose)
        planned = func(forest.start, forest.goal, **kwargs)
        timed = planned.retime(max_speed, dt)
        _CACHE[key] = (planned, timed, PullField(timed, sigmas))
        while len(_CACHE) > PLAN_CACHE_SIZE:
            _CACHE.popitem(last=False)
    return _CACHE[key]


def clear_cache() -> None:
    """Forget every cached plan."""
    _CACHE.clear()
