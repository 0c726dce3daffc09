"""The planned density p = Q Σ_i w_i φ_i / c_i on the cells of the controller's grid.

The attraction (:mod:`agents.attraction`) compares the agents' KDE with the planned density
on the cells near the agents only (a :data:`Window` of the grid), so p is evaluated there,
not over the whole workspace. Its normalisers c_i = Σ_grid φ_i Q ΔA (the paper's
quadrature of the BRF-SN normaliser, on this grid) still cover the whole grid, at a cost
that does not grow with it where it can:

- an axis-aligned component on a binary Q (SNMM-DI between the forests' axis-aligned start
  and goal components stays axis-aligned) is summed by factors,
  :func:`planners.numerics.separable_log_normalizers`, in O(nx + ny + blocked cells);
- any other component by the direct sum over the cells within :data:`SUPPORT_SIGMAS`
  marginal standard deviations of its mean; the cells left out hold less than e^-50 of
  its mass, below the sum's rounding.

On the window's cells (a lattice) the Gaussian is evaluated as
φ(ξ_ij) = C exp(-z1_i^2 / 2) exp(-z0_ij^2 / 2), z = L^T (ξ - μ), Σ^-1 = L L^T: the
factor of the rows once per row, and for an axis-aligned component (L_10 = 0) the columns'
once per column, so p costs one multiplication per cell.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from planners import PlannedMixture, numerics
from planners.occupancy import Quadrature

__all__ = ["SUPPORT_SIGMAS", "Window", "planned_density_on_grid"]

#: A component's direct normaliser sums the cells within this many marginal standard
#: deviations of its mean; beyond lies less than e^(-SUPPORT_SIGMAS^2 / 2) of its mass.
SUPPORT_SIGMAS = 10.0

#: A rectangle of grid cells: (rows, columns) of the (ny, nx) image, as slices.
Window = tuple[slice, slice]


def _whole(grid: Quadrature) -> Window:
    ny, nx = grid.shape
    return slice(0, ny), slice(0, nx)


def _window_shape(window: Window) -> tuple[int, int]:
    return window[0].stop - window[0].start, window[1].stop - window[1].start


def _window_points(grid: Quadrature, window: Window) -> np.ndarray:
    """The cell centres of a window, shape (rows * columns, 2), x varying fastest."""
    ny, nx = grid.shape
    return grid.points.reshape(ny, nx, 2)[window].reshape(-1, 2)


class _Cells(NamedTuple):
    """The grid as a lattice: node coordinates, Q as an image, and its blocked cells."""

    xs: np.ndarray  # (nx,)
    ys: np.ndarray  # (ny,)
    free: np.ndarray  # (ny, nx), Q
    blocked: np.ndarray | None  # (b, 2) (row, column) where Q = 0; None unless Q is binary


def _build_cells(grid: Quadrature) -> _Cells:
    ny, nx = grid.shape
    free = grid.free.reshape(ny, nx)
    binary = bool(np.all((free == 0.0) | (free == 1.0)))
    blocked = np.argwhere(free == 0.0) if binary else None
    return _Cells(grid.points[:nx, 0], grid.points[::nx, 1], free, blocked)


def _cells(grid: Quadrature) -> _Cells:
    """:class:`_Cells` of a grid, built once and kept with it."""
    return grid.derived("agents.planned_density.cells", _build_cells)


def _gaussian_factors(
    xs: np.ndarray, ys: np.ndarray, mean: np.ndarray, L: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """The Gaussian on the lattice xs by ys in factors: φ = C exp(a0) exp(a1).

    With z = L^T (ξ - μ): ``a0 = -z0^2 / 2``, shape (len(ys), len(xs)), or (1, len(xs)) for
    an axis-aligned component; ``a1 = -z1^2 / 2``, shape (len(ys), 1); and
    ``log C = log |L00 L11| - log 2π``.
    """
    dx = xs - mean[0]
    dy = ys - mean[1]
    z0 = L[0, 0] * dx[None, :]
    if L[1, 0] != 0.0:
        z0 = z0 + (L[1, 0] * dy)[:, None]
    z1 = L[1, 1] * dy[:, None]
    log_c = math.log(abs(L[0, 0] * L[1, 1])) - math.log(2.0 * math.pi)
    return -0.5 * z0 * z0, -0.5 * z1 * z1, log_c


def _support(mean: np.ndarray, covariance: np.ndarray, cells: _Cells) -> Window:
    """The cells within :data:`SUPPORT_SIGMAS` marginal standard deviations of a mean."""
    reach = SUPPORT_SIGMAS * np.sqrt(np.diag(covariance))
    rows = np.searchsorted(cells.ys, [mean[1] - reach[1], mean[1] + reach[1]])
    cols = np.searchsorted(cells.xs, [mean[0] - reach[0], mean[0] + reach[0]])
    return slice(int(rows[0]), int(rows[1])), slice(int(cols[0]), int(cols[1]))


def _direct_log_normalizer(
    mean: np.ndarray, covariance: np.ndarray, L: np.ndarray, cells: _Cells, q: bool, area: float
) -> float:
    """The log of Σ φ Q ΔA over the component's :func:`_support`; nothing underflows."""
    box = _support(mean, covariance, cells)
    a0, a1, log_norm = _gaussian_factors(cells.xs[box[1]], cells.ys[box[0]], mean, L)
    a = a0 + a1
    if a.size == 0:
        return -math.inf
    top = float(a.max())
    e = np.exp(a - top)
    if q:
        e *= cells.free[box]
    with np.errstate(divide="ignore"):
        return math.log(float(e.sum())) + top + log_norm + math.log(area) if e.any() else -math.inf


def _log_normalizers(planned: PlannedMixture, grid: Quadrature, L: np.ndarray) -> np.ndarray:
    """The normalisers log c_i = log Σ_grid φ_i Q ΔA, shape (K,), as the module describes.

    Q is the grid's skewing function for a skewed density and 1 otherwise, as for
    ``PlannedMixture.density_on_grid``.

    Raises
    ------
    ValueError
        If a component has no mass on the free part of the grid.
    """
    cells = _cells(grid)
    K = planned.weights.shape[0]
    log_c = np.empty(K)
    direct = np.ones(K, dtype=bool)
    blocked = cells.blocked if planned.skewed else np.zeros((0, 2), dtype=np.intp)
    if blocked is not None:
        log_c, done = numerics.separable_where_exact(
            cells.xs, cells.ys, blocked, grid.cell_area, planned.means, L
        )
        direct = ~done
    for k in np.flatnonzero(direct):
        log_c[k] = _direct_log_normalizer(
            planned.means[k], planned.covariances[k], L[k], cells, planned.skewed, grid.cell_area
        )
    numerics.check_free_mass(log_c, planned.means, "planned component")
    return log_c


def _planned_mixture_on(planned: PlannedMixture, grid: Quadrature, window: Window) -> np.ndarray:
    """The density Q Σ_i w_i φ_i / c_i of a PlannedMixture on the window's cells."""
    cells = _cells(grid)
    L = numerics.precision_cholesky(planned.covariances)
    log_c = _log_normalizers(planned, grid, L)
    xs, ys = cells.xs[window[1]], cells.ys[window[0]]
    p = np.zeros(_window_shape(window))
    for k in range(planned.weights.shape[0]):
        if planned.weights[k] == 0.0:
            continue
        a0, a1, log_norm = _gaussian_factors(xs, ys, planned.means[k], L[k])
        scale = math.exp(math.log(planned.weights[k]) + log_norm - log_c[k])
        p += np.exp(a0) * (scale * np.exp(a1))
    if planned.skewed:
        p *= cells.free[window]
    return p


def _skewing_on(reference: Any, grid: Quadrature, window: Window) -> np.ndarray:
    """Q of the reference's own occupancy map at the window's cell centres, shape (M_w,).

    The reference may live on a different map than the controller (GMM-APF plans plain
    Gaussians on the obstacle-free map); its quadrature grid is cached per map, so this is
    free after the first call when both grids coincide.
    """
    occupancy = getattr(reference, "occupancy", None)
    if occupancy is None:
        return np.ones(_window_shape(window)).ravel()
    quad = occupancy.quadrature(grid.resolution)
    if quad.shape == grid.shape and np.allclose(quad.points[[0, -1]], grid.points[[0, -1]]):
        return quad.free.reshape(grid.shape)[window].ravel()
    return occupancy.free_probability(_window_points(grid, window))


def planned_density_on_grid(
    reference: Any, grid: Quadrature, window: Window | None = None
) -> np.ndarray:
    """The planned density p at the grid's cell centres (0 in trees).

    p = Q Σ_i w_i φ_i / c_i (a BRF-SNMM). A :class:`planners.PlannedMixture` is normalised on
    this grid, c_i = Σ_grid φ_i Q ΔA with Q = 1 for one that is not skewed (as in
    ``PlannedMixture.density_on_grid``, summed as the module describes); a fitted
    ``planners.SkewNormalMixture`` brings its own normalisers; anything else is read
    through ``score_samples``.

    Parameters
    ----------
    reference : PlannedMixture or SkewNormalMixture
        The planned density now (or anything with ``score_samples(X)`` returning log p).
    grid : Quadrature
    window : (slice, slice), optional
        Evaluate on these cells only (default: the whole grid).

    Returns
    -------
    ndarray, shape of the window (default grid.shape = (ny, nx))

    Raises
    ------
    ValueError
        If a planned component has no mass on the free part of the grid, or
        ``score_samples`` returns something else than one log density per point.
    """
    window = _whole(grid) if window is None else window
    if isinstance(reference, PlannedMixture):
        return _planned_mixture_on(reference, grid, window)
    shape = _window_shape(window)
    points = _window_points(grid, window)
    if all(hasattr(reference, a) for a in ("weights_", "means_", "covariances_")) and hasattr(
        reference, "log_normalizers_"
    ):
        # p = Q Σ_i w_i φ_i / c_i with the mixture's own c_i, Q cached on the grid: no
        # signed distances per step.
        w = np.asarray(reference.weights_, dtype=np.float64)
        means = np.asarray(reference.means_, dtype=np.float64)
        L = numerics.precision_cholesky(np.asarray(reference.covariances_, dtype=np.float64))
        log_mix = np.log(w) - np.asarray(reference.log_normalizers_, dtype=np.float64)
        joint = numerics.log_gaussian(points, means, L) + log_mix[None, :]
        p = np.exp(numerics.logsumexp_rows(joint)) * _skewing_on(reference, grid, window)
        return p.reshape(shape)
    logp = np.asarray(reference.score_samples(points), dtype=np.float64)
    if logp.shape != (points.shape[0],) or np.isnan(logp).any():
        raise ValueError(
            "reference.score_samples must return one finite or -inf log density per grid "
            f"point; got shape {logp.shape}"
        )
    return np.exp(logp).reshape(shape)
