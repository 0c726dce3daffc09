"""The planned density at one time, by its parameters: p = Q Σ_i w_i φ_i / c_i.

A light view of one iterate of a :class:`planners.DensityTrajectory` (or of a fitted
:class:`planners.SkewNormalMixture`), normalised on whatever grid it is evaluated on, with
the components' mean velocities dμ_i/dt when the trajectory is re-timed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from planners.numerics import check_covariances, free_nodes, grid_log_densities, precision_cholesky
from planners.occupancy import Quadrature
from planners.validation import check_array, check_bool

__all__ = ["PlannedMixture"]


@dataclass(frozen=True, eq=False)
class PlannedMixture:
    """The planned density at one time, by its parameters: p = Q Σ_i w_i φ_i / c_i.

    Reading the parameters straight from a re-timed ``DensityTrajectory`` avoids building a
    ``SkewNormalMixture`` (and its fine-grid normalisers) every control period; the
    controller normalises on its own grid.

    Parameters
    ----------
    weights : ndarray, shape (K,)
    means : ndarray, shape (K, 2)
    covariances : ndarray, shape (K, 2, 2)
    skewed : bool
        True for a BRF-SNMM (Q of the map's obstacles); False for a plain Gaussian mixture
        on the workspace (GMM-APF).
    mean_velocities : ndarray, shape (K, 2), optional
        dμ_i/dt of the plan now, m/s (zero when the plan has ended); None if unknown.
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    skewed: bool = True
    mean_velocities: np.ndarray | None = None

    def __post_init__(self) -> None:
        w = check_array(self.weights, "PlannedMixture.weights").reshape(-1)
        k = w.shape[0]
        mu = check_array(self.means, "PlannedMixture.means", shape=(k, 2))
        cov = check_array(self.covariances, "PlannedMixture.covariances", shape=(k, 2, 2))
        cov = check_covariances(cov, k, "PlannedMixture.covariances")
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "means", mu)
        object.__setattr__(self, "covariances", cov)
        object.__setattr__(self, "skewed", check_bool(self.skewed, "PlannedMixture.skewed"))
        if self.mean_velocities is not None:
            v = check_array(self.mean_velocities, "PlannedMixture.mean_velocities", shape=(k, 2))
            object.__setattr__(self, "mean_velocities", v)

    @classmethod
    def from_trajectory(cls, trajectory: Any, t: int) -> PlannedMixture:
        """The density of a re-timed trajectory after ``t`` control periods (held at the end).

        ``mean_velocities`` is the forward difference (μ(t+1) - μ(t)) / (time(t+1) - time(t))
        when the trajectory carries ``times``, zero once the plan has ended. A
        :class:`planners.DensityTrajectory` validated its iterates when it was built, so
        they are not checked again (the controller reads one every control period); the
        arrays are the ones the checks would give, bit for bit (tests/test_planned_mixture.py).
        """
        T = trajectory.means.shape[0]
        k = min(int(t), T - 1)
        velocities = None
        times = getattr(trajectory, "times", None)
        if times is not None:
            if k + 1 < T and times[k + 1] > times[k]:
                span = float(times[k + 1] - times[k])
                velocities = (trajectory.means[k + 1] - trajectory.means[k]) / span
            else:
                velocities = np.zeros_like(trajectory.means[k])
        from planners.trajectory import DensityTrajectory

        if type(trajectory) is DensityTrajectory and isinstance(trajectory.skewed, bool):
            return cls._checked_already(
                trajectory.weights[k],
                trajectory.means[k],
                trajectory.covariances[k],
                trajectory.skewed,
                velocities,
            )
        return cls(
            trajectory.weights[k],
            trajectory.means[k],
            trajectory.covariances[k],
            skewed=trajectory.skewed,
            mean_velocities=velocities,
        )

    @classmethod
    def _checked_already(
        cls,
        weights: np.ndarray,
        means: np.ndarray,
        covariances: np.ndarray,
        skewed: bool,
        velocities: np.ndarray | None,
    ) -> PlannedMixture:
        """The instance ``__post_init__`` would make from parameters already checked."""
        self = object.__new__(cls)
        C = np.array(covariances, dtype=np.float64)
        for name, value in (
            ("weights", np.array(weights, dtype=np.float64).reshape(-1)),
            ("means", np.array(means, dtype=np.float64)),
            ("covariances", 0.5 * (C + np.swapaxes(C, 1, 2))),  # as check_covariances
            ("skewed", skewed),
            ("mean_velocities", None if velocities is None else np.array(velocities, float)),
        ):
            object.__setattr__(self, name, value)
        return self

    @classmethod
    def from_mixture(cls, mixture: Any) -> PlannedMixture:
        """The parameters of a fitted ``SkewNormalMixture``.

        ``skewed`` is whether the mixture's own map blocks anything (on its quadrature grid):
        False for a mixture on an obstacle-free map, such as GMM-APF's
        ``trajectory.at(k)`` or ``env.reference``. A skewed density is then skewed by the
        controller's map, which must be the same.
        """
        free = mixture.occupancy.quadrature(mixture.resolution).free
        skewed = bool(np.any(free < 1.0))
        return cls(mixture.weights_, mixture.means_, mixture.covariances_, skewed=skewed)

    def density_on_grid(self, grid: Quadrature) -> np.ndarray:
        """P on the grid's cell centres, normalised on that grid, shape grid.shape.

        c_i = Σ_grid φ_i Q ΔA (the paper's quadrature), Q the grid's skewing function when
        ``skewed`` and 1 otherwise; evaluated by the planners' own
        :func:`planners.numerics.grid_log_densities`.

        Raises
        ------
        ValueError
            If a component has no mass on the free part of the grid.
        """
        if self.skewed:
            keep, points, log_q = free_nodes(grid)
        else:
            keep, points, log_q = slice(None), grid.points, None
        _, f, _ = grid_log_densities(
            points,
            log_q,
            grid.cell_area,
            self.means,
            precision_cholesky(self.covariances),
            name="planned component",
        )
        out = np.zeros(grid.points.shape[0])
        out[keep] = self.weights @ f
        return out.reshape(grid.shape)
