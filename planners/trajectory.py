"""The planned trajectory of densities that every distribution path planner returns.

A :class:`DensityTrajectory` stores the mixture parameters Θ_{1:N_C} at each planner step
(the paper's time-varying BRF-SNMM, eq. SNMM_agent_PDF): weights (T, K), means (T, K, 2) and
covariances (T, K, 2, 2), with the occupancy map whose skewing function Q turns them into
densities. Planner steps are not time; :meth:`DensityTrajectory.retime` turns them into a
trajectory sampled every ``dt`` seconds in which no component moves faster than the agents.

Distance to the goal. Every planner reports the relative L2 distance between the planned
density and the goal density on the plan's quadrature grid,

    δ = sqrt(∫ (p - f_goal)^2) / sqrt(∫ f_goal^2),

dimensionless, the quantity inside the paper's U_SN (δ = exp(U_SN) / ||f_goal||). For the
SNMM planners p and f_goal are BRF-SN(MM)s skewed by the occupancy's Q; for GMM-APF they are
the Gaussians normalised over the workspace (its own Q ≡ 1 densities). A plan has
``converged`` when δ falls to the planner's tolerance. Densities, not parameters, are
compared because a K-component mixture can match a one-component goal closely with its
components not merged (two components a few cm apart with narrower spreads), which the
potentials hardly penalise; :func:`planners.transport.mixture_distance` gives the parameter
(GMM-OT) distance when that is wanted.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from planners import serialization
from planners.numerics import free_nodes, grid_log_densities, precision_cholesky
from planners.occupancy import OccupancyMap
from planners.snmm import SkewNormalMixture
from planners.transport import gaussian_geodesic
from planners.validation import check_array, check_bool, check_float, check_int

__all__ = ["DensityTrajectory"]


def _bures_step_lengths(means: np.ndarray, covariances: np.ndarray) -> np.ndarray:
    """W2 between consecutive Gaussians of each component, shape (T - 1, K)."""
    from ot.gaussian import bures_wasserstein_distance  # POT may import torch: lazily

    T, K = means.shape[:2]
    w2 = bures_wasserstein_distance(
        means[:-1].reshape(-1, 2),
        means[1:].reshape(-1, 2),
        covariances[:-1].reshape(-1, 2, 2),
        covariances[1:].reshape(-1, 2, 2),
        paired=True,
    )
    return np.asarray(w2, dtype=np.float64).reshape(T - 1, K)


def _index(idx: np.ndarray) -> str:
    """``[t, k]`` for a non-empty index, else nothing."""
    return f"[{', '.join(map(str, idx))}]" if len(idx) else ""


def _check_mixtures(w: np.ndarray, C: np.ndarray, prefix: str) -> None:
    """Weights (..., K) positive summing to 1, covariances (..., K, 2, 2) SPD (finite input)."""
    sums = w.sum(axis=-1)
    for idx in np.argwhere((w <= 0).any(axis=-1) | (np.abs(sums - 1.0) > 1e-6)):
        raise ValueError(
            f"{prefix}weights{_index(idx)} must be positive and sum to 1; "
            f"got {w[tuple(idx)].tolist()}"
        )
    # In units of each matrix's largest entry, so that nothing overflows near the float limit.
    scale = np.maximum(np.abs(C).max(axis=(-2, -1)), 1e-300)
    U = C / scale[..., None, None]
    a, b, c, d = U[..., 0, 0], U[..., 0, 1], U[..., 1, 0], U[..., 1, 1]
    # Eigenvalues of the symmetric part: (a + d) / 2 ± sqrt(((a - d) / 2)^2 + ((b + c) / 2)^2).
    half_gap = np.hypot(0.5 * (a - d), 0.5 * (b + c))
    low, high = 0.5 * (a + d) - half_gap, 0.5 * (a + d) + half_gap
    bad = (np.abs(b - c) > 1e-8) | (low <= 1e-12 * np.maximum(high, 1e-300))
    for idx in np.argwhere(bad):
        raise ValueError(
            f"{prefix}covariances{_index(idx)} is not symmetric positive definite: "
            f"{C[tuple(idx)].tolist()}"
        )


def _diagnostic(key: Any, value: Any) -> np.ndarray:
    """A per-iterate diagnostic: real numbers (NaN and infinities allowed), integers kept."""
    if not isinstance(key, str) or not key:
        raise ValueError(f"diagnostics keys must be non-empty strings; got {key!r:.100}")
    name = f"diagnostics[{key!r}]"
    out = check_array(value, name, finite=False)
    raw = value if isinstance(value, np.ndarray) else np.asarray(value, dtype=object)
    integral = raw.dtype.kind in "iu" or (
        raw.dtype == object
        and raw.size > 0
        and all(isinstance(x, numbers.Integral) and not isinstance(x, bool) for x in raw.flat)
    )
    if integral:
        if np.abs(out).max(initial=0.0) >= 2.0**63:
            raise ValueError(f"{name} holds an integer beyond the int64 range")
        out = raw.astype(np.int64)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class DensityTrajectory:
    """A planned sequence of mixtures from the start to the goal.

    Attributes
    ----------
    planner : str
        The name of the planner that made it: a key of :data:`planners.PLANNERS` for the
        built-in planners; any non-empty label for a planner of your own.
    weights : ndarray, shape (T, K)
    means : ndarray, shape (T, K, 2)
    covariances : ndarray, shape (T, K, 2, 2)
        The mixture at each of the T = n_steps + 1 iterates (start included).
    occupancy : OccupancyMap
        The workspace and its obstacles.
    resolution : float
        The quadrature grid's cell size the plan was made on.
    goal_weights : ndarray, shape (J,)
    goal_means : ndarray, shape (J, 2)
    goal_covariances : ndarray, shape (J, 2, 2)
    skewed : bool
        True when the planned densities are BRF-SNMMs (skewed by the occupancy's Q);
        False for GMM-APF, whose densities are plain Gaussians (Q ≡ 1 on the workspace).
    converged : bool
        Whether the goal was reached: ``final_distance <= tolerance``.
    planning_seconds : float
        Wall time of the planning.
    distances : ndarray, shape (T,) or None
        Relative L2 distance δ from each iterate to the goal (see the module docstring), as
        recorded by the planner; None when not recorded (then :meth:`goal_distances`
        computes it).
    tolerance : float
        The convergence threshold on ``distances``.
    times : ndarray, shape (T,) or None
        Seconds from the start, for a re-timed trajectory; None for planner iterates.
    termination : str
        Why the planner stopped: ``"converged"``, ``"max_steps"`` (the step budget ran
        out), ``"stalled"`` (no step lowered the potential: a local minimum),
        ``"diverged"``, or ``"interpolated"`` (SNMM-DI, which has no iterations to stop).
    diagnostics : dict of str to ndarray
        Per-iterate extras recorded by the planner (e.g. potentials ``U``, ``U_SN``,
        ``U_CS``, obstacle mass ``U_Rep``).
    """

    planner: str
    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    occupancy: OccupancyMap
    resolution: float
    goal_weights: np.ndarray
    goal_means: np.ndarray
    goal_covariances: np.ndarray
    skewed: bool = True
    converged: bool = False
    planning_seconds: float = 0.0
    distances: np.ndarray | None = None
    tolerance: float = 0.0
    times: np.ndarray | None = None
    termination: str = ""
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.planner, str) or not self.planner:
            raise ValueError(f"planner must be a non-empty string; got {self.planner!r}")
        w = check_array(self.weights, "weights")
        m = check_array(self.means, "means")
        C = check_array(self.covariances, "covariances")
        if m.ndim != 3 or m.shape[2] != 2 or w.shape != m.shape[:2]:
            raise ValueError(
                f"weights (T, K) and means (T, K, 2) disagree: {w.shape} and {m.shape}"
            )
        if C.shape != (*m.shape, 2):
            raise ValueError(f"covariances must have shape {(*m.shape, 2)}; got {C.shape}")
        if m.shape[0] < 1 or m.shape[1] < 1:
            raise ValueError(f"a trajectory needs at least one iterate and component; {m.shape}")
        _check_mixtures(w, C, "")
        gw = check_array(self.goal_weights, "goal_weights")
        gm = check_array(self.goal_means, "goal_means")
        gC = check_array(self.goal_covariances, "goal_covariances")
        J = gw.size
        if gw.shape != (J,) or J < 1 or gm.shape != (J, 2) or gC.shape != (J, 2, 2):
            raise ValueError(
                "goal_weights (J,), goal_means (J, 2) and goal_covariances (J, 2, 2) disagree: "
                f"{gw.shape}, {gm.shape} and {gC.shape}"
            )
        _check_mixtures(gw, gC, "goal_")
        for name, value in (
            ("weights", w),
            ("means", m),
            ("covariances", C),
            ("goal_weights", gw),
            ("goal_means", gm),
            ("goal_covariances", gC),
        ):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        if self.distances is not None:
            d = check_array(self.distances, "distances")
            if d.shape != (m.shape[0],):
                raise ValueError(f"distances must have shape ({m.shape[0]},); got {d.shape}")
            if (d < 0).any():
                raise ValueError(f"distances must be >= 0; got {d.tolist()}")
            d.setflags(write=False)
            object.__setattr__(self, "distances", d)
        if self.times is not None:
            t = check_array(self.times, "times")
            if t.shape != (m.shape[0],) or (np.diff(t) < 0).any():
                raise ValueError(f"times must be non-decreasing of shape ({m.shape[0]},)")
            t.setflags(write=False)
            object.__setattr__(self, "times", t)
        resolution = check_float(self.resolution, "resolution", low=0, low_open=True)
        object.__setattr__(self, "resolution", resolution)
        object.__setattr__(self, "tolerance", check_float(self.tolerance, "tolerance", low=0))
        object.__setattr__(self, "skewed", check_bool(self.skewed, "skewed"))
        object.__setattr__(self, "converged", check_bool(self.converged, "converged"))
        seconds = check_float(self.planning_seconds, "planning_seconds", low=0)
        object.__setattr__(self, "planning_seconds", seconds)
        if not isinstance(self.termination, str):
            raise ValueError(f"termination must be a string; got {self.termination!r:.100}")
        if not isinstance(self.diagnostics, dict):
            kind = type(self.diagnostics).__name__
            raise ValueError(f"diagnostics must be a dict of str to arrays; got a {kind}")
        diagnostics = {k: _diagnostic(k, v) for k, v in self.diagnostics.items()}
        object.__setattr__(self, "diagnostics", diagnostics)

    # -- summary ---------------------------------------------------------------------------

    @property
    def n_steps(self) -> int:
        """Number of steps: iterates minus one (the paper's "Step" for a planner)."""
        return int(self.means.shape[0] - 1)

    @property
    def n_components(self) -> int:
        """K, the number of components of each iterate."""
        return int(self.means.shape[1])

    @property
    def final_distance(self) -> float:
        """Relative L2 distance δ from the last iterate's density to the goal's."""
        if self.distances is not None:
            return float(self.distances[-1])
        return self.density_distance(-1)

    @property
    def dt(self) -> float | None:
        """The time step of a re-timed trajectory (None for planner iterates)."""
        if self.times is None or self.times.size < 2:
            return None
        return float(self.times[1] - self.times[0])

    @property
    def duration(self) -> float | None:
        """Seconds from the first to the last iterate of a re-timed trajectory."""
        return None if self.times is None else float(self.times[-1])

    @cached_property
    def density_occupancy(self) -> OccupancyMap:
        """The map whose Q skews the planned densities: the obstacles, or none for GMM-APF.

        Built once per trajectory, so that its quadrature grids are cached with it.
        """
        if self.skewed:
            return self.occupancy
        return OccupancyMap((), bounds=self.occupancy.bounds)

    # -- densities -------------------------------------------------------------------------

    def _check_index(self, k: Any) -> int:
        """``k`` as an iterate index, or a ValueError."""
        T = self.means.shape[0]
        return check_int(k, "k", low=-T, high=T - 1)

    def _resolution(self, resolution: float | None) -> float:
        """The given grid cell size, checked, or the plan's."""
        if resolution is None:
            return self.resolution
        return check_float(resolution, "resolution", low=0, low_open=True)

    def _grid(self, resolution: float | None):
        """The density map's quadrature, its cells with Q > 0, their points and ln Q."""
        quad = self.density_occupancy.quadrature(self._resolution(resolution))
        return (quad, *free_nodes(quad))

    @staticmethod
    def _grid_density(grid, weights, means, covariances) -> np.ndarray:
        """The mixture density on the free cells of ``grid`` (from :meth:`_grid`), (M',)."""
        quad, _, points, log_q = grid
        _, f, _ = grid_log_densities(
            points, log_q, quad.cell_area, means, precision_cholesky(covariances)
        )
        return weights @ f

    def _mixture(self, weights: np.ndarray, means: np.ndarray, covariances: np.ndarray):
        return SkewNormalMixture.from_parameters(
            weights,
            means,
            covariances,
            occupancy=self.density_occupancy,
            resolution=self.resolution,
        )

    def at(self, k: int):
        """The planned density at iterate ``k`` as a :class:`planners.SkewNormalMixture`.

        Parameters
        ----------
        k : int
            Iterate index, ``-n_steps - 1 <= k <= n_steps``.

        Returns
        -------
        SkewNormalMixture
            On the occupancy map (GMM-APF: on the obstacle-free map with the same bounds).
        """
        k = self._check_index(k)
        return self._mixture(self.weights[k], self.means[k], self.covariances[k])

    @property
    def goal(self):
        """The goal as a :class:`planners.SkewNormalMixture` on the occupancy map."""
        return SkewNormalMixture.from_parameters(
            self.goal_weights,
            self.goal_means,
            self.goal_covariances,
            occupancy=self.occupancy,
            resolution=self.resolution,
        )

    def density_grid(self, k: int, resolution: float | None = None) -> np.ndarray:
        """The planned density p(x) at iterate ``k`` on the occupancy's quadrature grid.

        Parameters
        ----------
        k : int
        resolution : float, optional
            Grid cell size; the plan's resolution by default.

        Returns
        -------
        ndarray, shape (ny, nx)
            Density values at the cell centres, y along rows (row 0 at y_min); zero inside
            obstacles for the SNMM planners.
        """
        k = self._check_index(k)
        grid = self._grid(resolution)
        quad, keep = grid[:2]
        out = np.zeros(quad.free.shape)
        out[keep] = self._grid_density(grid, self.weights[k], self.means[k], self.covariances[k])
        return out.reshape(quad.shape)

    def density_distance(self, k: int) -> float:
        """Relative L2 distance δ = ||p_k - f_goal|| / ||f_goal|| at iterate ``k``.

        Parameters
        ----------
        k : int

        Returns
        -------
        float
            On the plan's grid, with the plan's densities (see the module docstring).
        """
        k = self._check_index(k)
        grid = self._grid(None)
        goal = self._grid_density(grid, self.goal_weights, self.goal_means, self.goal_covariances)
        p = self._grid_density(grid, self.weights[k], self.means[k], self.covariances[k])
        return float(np.linalg.norm(p - goal) / np.linalg.norm(goal))

    def goal_distances(self) -> np.ndarray:
        """δ at every iterate, shape (T,): the recorded ``distances`` or computed now."""
        if self.distances is not None:
            return self.distances
        return np.array([self.density_distance(k) for k in range(self.means.shape[0])])

    def obstacle_mass(self, resolution: float | None = None) -> np.ndarray:
        """Mass the planned density puts inside obstacles at each iterate, ∫ p (1 - Q).

        For the SNMM planners the density is a BRF-SNMM, zero where Q = 0, so with a binary
        Q this is exactly zero (returned without evaluating the densities); for GMM-APF the
        density is the Gaussian mixture normalised over the workspace (the paper's U_Rep).

        Parameters
        ----------
        resolution : float, optional
            Grid cell size; the plan's resolution by default.

        Returns
        -------
        ndarray, shape (T,)
        """
        grid = self._grid(resolution)
        quad, keep = grid[:2]
        blocked = 1.0 - self.occupancy.quadrature(self._resolution(resolution)).free[keep]
        out = np.zeros(self.means.shape[0])
        if not blocked.any():
            return out  # the density lives only where Q = 1
        for t in range(self.means.shape[0]):
            p = self._grid_density(grid, self.weights[t], self.means[t], self.covariances[t])
            out[t] = float(p @ blocked) * quad.cell_area
        return out

    # -- time ------------------------------------------------------------------------------

    def retime(self, max_speed: float, dt: float) -> DensityTrajectory:
        """The same path sampled in time, with no component moving faster than ``max_speed``.

        Each planner step k -> k+1 gets the duration ``τ_k = max_i W2(N_i(k), N_i(k+1)) /
        max_speed``, the W2 step of the fastest component (W2 bounds the mean's displacement,
        so no mean moves faster than ``max_speed``; it also bounds the covariance's change,
        which agents must follow too). The path is then sampled every ``dt`` seconds: a time
        t inside step k at fraction s = (t - t_k) / τ_k gets, per component, the point at s
        on the Bures-Wasserstein geodesic between the two iterates (means linear in s,
        covariances by the displacement interpolation of Section IV-A), whose W2 speed is
        constant over the step. The last sample is the last iterate, reached at
        ``ceil(Σ τ_k / dt) dt``.

        Parameters
        ----------
        max_speed : float, > 0
            Largest speed of a component, m/s (the agents' top speed or less).
        dt : float, > 0
            Sampling period, s (the control period).

        Returns
        -------
        DensityTrajectory
            With ``times = dt * arange(T')``; ``n_steps`` then counts time steps.
        """
        max_speed = check_float(max_speed, "max_speed", low=0, low_open=True)
        dt = check_float(dt, "dt", low=0, low_open=True)
        T = self.means.shape[0]
        if T == 1:
            steps = np.zeros(0)
        else:
            steps = _bures_step_lengths(self.means, self.covariances).max(axis=1) / max_speed
        knots = np.concatenate([[0.0], np.cumsum(steps)])
        total = float(knots[-1])
        n = max(1, math.ceil(total / dt - 1e-9)) if total > 0 else 0
        if n > 5_000_000:
            raise ValueError(f"retime would give {n} samples; use a larger dt or max_speed")
        times = dt * np.arange(n + 1)
        query = np.minimum(times, total)
        seg = np.clip(np.searchsorted(knots, query, side="right") - 1, 0, max(T - 2, 0))
        if T == 1:
            means = np.repeat(self.means, n + 1, axis=0)
            covs = np.repeat(self.covariances, n + 1, axis=0)
            weights = np.repeat(self.weights, n + 1, axis=0)
        else:
            span = steps[seg]
            s = np.where(span > 0, (query - knots[seg]) / np.where(span > 0, span, 1.0), 1.0)
            s = np.clip(s, 0.0, 1.0)
            s[-1] = 1.0
            seg[-1] = T - 2
            K = self.means.shape[1]
            means = np.empty((n + 1, K, 2))
            covs = np.empty((n + 1, K, 2, 2))
            for j in np.unique(seg):
                rows = np.flatnonzero(seg == j)
                m_j, c_j = gaussian_geodesic(
                    self.means[j],
                    self.covariances[j],
                    self.means[j + 1],
                    self.covariances[j + 1],
                    s[rows],
                )
                means[rows], covs[rows] = m_j, c_j
            weights = self.weights[seg + 1]
        diagnostics = {"planner_segment": seg.astype(np.int64)} if T > 1 else {}
        return replace(
            self,
            weights=weights,
            means=means,
            covariances=covs,
            distances=None,
            times=times,
            diagnostics=diagnostics,
        )

    # -- serialisation -----------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description; :meth:`from_dict` reads it back."""
        return serialization.trajectory_to_dict(self)

    @classmethod
    def from_dict(cls, data: Any) -> DensityTrajectory:
        """Read the dictionary written by :meth:`to_dict`.

        Raises
        ------
        ValueError
            If the dictionary is not a trajectory of this format or has missing or unknown
            keys.
        """
        return serialization.trajectory_from_dict(cls, data)

    def save(self, path: str | Path) -> None:
        """Write the trajectory to a JSON file (atomically; floats exactly)."""
        serialization.save_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> DensityTrajectory:
        """Read a trajectory written by :meth:`save`.

        Raises
        ------
        ValueError
            Naming the file (and the field at fault): it cannot be read, is not strict
            UTF-8 JSON (:func:`planners.serialization.read_json`), or is not a valid
            density trajectory.
        """
        return serialization.load_json(path, "density trajectory", cls.from_dict)
