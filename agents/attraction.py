"""The paper's attractive potential U_Att: a Gaussian KDE of the agents against the plan.

The paper (Section IV-C) pulls the swarm toward the planned density with

    U_Att(t) = ∫_W [p̂(x, t) - p(x, t)]^2 dx,

p̂ a Gaussian kernel density estimate (KDE) of the agents' positions,
p̂(ξ) = (1/N) Σ_n K_h(ξ - x_n), K_h the isotropic Gaussian of bandwidth h, and p the planned
density at time t. Its gradient (derived here; the paper gives none) is

    ∂U_Att/∂x_n = (2/N) ∫ (p̂ - p)(ξ) K_h(ξ - x_n) (ξ - x_n) / h^2 dξ = (2/N) ∇(r * K_h)(x_n),

with r = p̂ - p the residual and * a convolution (K_h is symmetric).

Evaluation: on an even grid (the occupancy map's quadrature grid), p̂ is the agents binned
by cloud-in-cell (bilinear) deposit and smoothed with ``scipy.ndimage.gaussian_filter`` (its
separable passes, :func:`gaussian_filter`, with the kernels computed once); the gradient
field ∇(r * K_h) is a Gaussian derivative filter of the residual, interpolated bilinearly at
the agents. The paper does not give h, nor how its KDE is summed; an exact KDE sums every
agent's kernel at every point. Here each kernel is cut at :data:`KDE_TRUNCATE` bandwidths
(scipy's default, where a Gaussian has fallen to e^-8 of its peak), so an agent touches only
the cells within 4 h of it. No Python loop over agents.

Only the cells near the agents matter to their gradient: :func:`kde_window` is a
rectangle of cells on which the filters give, at every agent, the very numbers they give on
the whole grid (bit for bit), so a large workspace with the swarm in one part of it costs
the part; the planned density p is needed on that window only
(:func:`agents.planned_density.planned_density_on_grid`). The controller scales the
attraction by N (it descends N g_Att U_Att) so that a gain means the same thing for 30 or
3000 agents.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from scipy import ndimage

from agents.planned_density import Window, _whole, _window_shape
from planners.occupancy import Quadrature
from planners.validation import check_points

__all__ = ["KDE_TRUNCATE", "attraction_gradient", "gaussian_filter", "kde_on_grid", "kde_window"]

#: Gaussian kernels (the KDE's and its derivative's) are cut at this many standard
#: deviations: ``scipy.ndimage.gaussian_filter``'s ``truncate`` (its default).
KDE_TRUNCATE = 4.0


def _grid_coordinates(X: np.ndarray, grid: Quadrature) -> tuple[np.ndarray, np.ndarray]:
    """Fractional (column, row) indices of points on the grid's cell centres, shape (n,)."""
    dx, dy = grid.spacing
    x0 = grid.points[0, 0]
    y0 = grid.points[0, 1]
    return (X[:, 0] - x0) / dx, (X[:, 1] - y0) / dy


@lru_cache(maxsize=64)
def _kernel(sigma: float, order: int, truncate: float) -> np.ndarray:
    """The weights ``scipy.ndimage.gaussian_filter1d`` correlates with, read off a unit impulse.

    Its response to a unit impulse (of its own length, zero beyond) is its kernel reversed,
    exactly: each output is one product with 1.0 plus products with zeros.
    """
    radius = int(truncate * float(sigma) + 0.5)
    impulse = np.zeros(2 * radius + 1)
    impulse[radius] = 1.0
    response = ndimage.gaussian_filter1d(
        impulse, sigma, order=order, mode="constant", cval=0.0, truncate=truncate
    )
    weights = response[::-1].copy()
    weights.setflags(write=False)
    return weights


def gaussian_filter(
    values: np.ndarray, sigma: tuple[float, float], order: tuple[int, int] = (0, 0)
) -> np.ndarray:
    """``scipy.ndimage.gaussian_filter(values, sigma, order, mode="constant", truncate=4)``.

    The same separable passes (axis 0, then axis 1, each a ``correlate1d`` with the kernel
    scipy would build), bit for bit, with each kernel built once per (sigma, order) rather
    than at every call: a third of the filter's time on the controller's grids.

    Parameters
    ----------
    values : ndarray, shape (ny, nx), float64
    sigma : (float, float)
        Standard deviations along axes 0 and 1, in cells.
    order : (int, int)
        Derivative orders along axes 0 and 1.

    Returns
    -------
    ndarray, shape (ny, nx)
        A new array (``values`` is not written to).
    """
    out = values
    for axis in (0, 1):
        if sigma[axis] > 1e-15:  # scipy skips such an axis
            weights = _kernel(float(sigma[axis]), int(order[axis]), KDE_TRUNCATE)
            out = ndimage.correlate1d(out, weights, axis, mode="constant", cval=0.0, origin=0)
    return out if out is not values else values.copy()


def _sigma(grid: Quadrature, bandwidth: float) -> tuple[float, float]:
    dx, dy = grid.spacing
    return (bandwidth / dy, bandwidth / dx)


def kde_window(positions: Any, grid: Quadrature, bandwidth: float) -> Window:
    """The rectangle of cells on which the attraction at these agents is computed exactly.

    The agents' cells (their deposits and the cells their gradient is interpolated from,
    plus one) grown by the derivative filter's radius ``int(KDE_TRUNCATE h / Δ + 1/2)``
    cells on each axis, clipped to the grid. On this window, with zero beyond it,
    :func:`kde_on_grid` and :func:`attraction_gradient` give at the agents exactly what
    they give on the whole grid: the KDE is zero beyond the agents' cells grown by that
    radius, and each filter output reads only the cells within it.

    Parameters
    ----------
    positions : array-like, shape (N, 2), N >= 1
    grid : Quadrature
    bandwidth : float
        h, metres.

    Returns
    -------
    (slice, slice)
        Rows and columns of the ``grid.shape`` image.
    """
    X = check_points(positions, "positions")
    if X.shape[0] == 0:
        raise ValueError("positions must hold at least one agent")
    return _kde_window(X, grid, bandwidth)


def _kde_window(X: np.ndarray, grid: Quadrature, bandwidth: float) -> Window:
    """:func:`kde_window` of checked points (at least one)."""
    ny, nx = grid.shape
    u, v = _grid_coordinates(X, grid)
    sigma_rows, sigma_cols = _sigma(grid, bandwidth)
    out = []
    for coord, size, sigma in ((v, ny, sigma_rows), (u, nx, sigma_cols)):
        cells = np.clip(np.floor(coord), 0, max(size - 2, 0))
        radius = int(KDE_TRUNCATE * sigma + 0.5)
        lo = int(cells.min()) - 1 - radius
        hi = int(cells.max()) + 3 + radius
        out.append(slice(max(lo, 0), min(hi, size)))
    return out[0], out[1]


def kde_on_grid(
    positions: Any, grid: Quadrature, bandwidth: float, window: Window | None = None
) -> np.ndarray:
    """The Gaussian KDE p̂(ξ) = (1/N) Σ_n K_h(ξ - x_n) on the grid's cell centres.

    Agents are deposited on the four nearest cell centres with bilinear (cloud-in-cell)
    weights and the counts are smoothed by a Gaussian of standard deviation h cut at
    :data:`KDE_TRUNCATE` h (``scipy.ndimage.gaussian_filter``, zero outside the grid). An
    agent in the half cell between the outermost cell centres and the wall is deposited on
    the two outermost rows or columns with linearly extrapolated weights (one of them
    negative), which keep its whole mass and its mean position. Agents outside the
    workspace are dropped, and kernel mass beyond the walls is lost, as it is for the
    integral over W.

    Parameters
    ----------
    positions : array-like, shape (N, 2)
        Agent positions x_n.
    grid : Quadrature
        The even grid (``OccupancyMap.quadrature(resolution)``).
    bandwidth : float
        h, metres.
    window : (slice, slice), optional
        Compute on these cells only: a window holding :func:`kde_window` of the same
        positions gives there the values of the whole grid, bit for bit. Default: the
        whole grid.

    Returns
    -------
    ndarray, shape of the window (default grid.shape = (ny, nx))
        p̂ at the cell centres, in 1/m^2.
    """
    X = check_points(positions, "positions")
    return _kde(X, grid, bandwidth, _whole(grid) if window is None else window)


def _kde(X: np.ndarray, grid: Quadrature, bandwidth: float, window: Window) -> np.ndarray:
    """:func:`kde_on_grid` of checked points on a window."""
    ny, nx = grid.shape
    rows, cols = window
    wy, wx = _window_shape(window)
    u, v = _grid_coordinates(X, grid)
    # the workspace is u in [-1/2, nx - 1/2], v in [-1/2, ny - 1/2] (cell centres at integers)
    ok = (u >= -0.5) & (u <= nx - 0.5) & (v >= -0.5) & (v <= ny - 0.5)
    u, v = u[ok], v[ok]
    i0 = np.clip(np.floor(u), 0, nx - 2).astype(np.int64)
    j0 = np.clip(np.floor(v), 0, ny - 2).astype(np.int64)
    fu = u - i0  # in [-1/2, 3/2]: outside [0, 1] only in the half cell at a wall
    fv = v - j0
    i0 -= cols.start
    j0 -= rows.start
    inside = (i0 >= 0) & (i0 + 1 < wx) & (j0 >= 0) & (j0 + 1 < wy)
    if not inside.all():
        raise ValueError("window must hold every agent's cells (see kde_window)")
    counts = np.zeros(wy * wx)
    for di, wu in ((0, 1.0 - fu), (1, fu)):
        for dj, wv in ((0, 1.0 - fv), (1, fv)):
            counts += np.bincount((j0 + dj) * wx + i0 + di, weights=wu * wv, minlength=wy * wx)
    density = counts.reshape(wy, wx) / (X.shape[0] * grid.cell_area)
    return gaussian_filter(density, _sigma(grid, bandwidth))


def attraction_gradient(
    positions: Any,
    planned: np.ndarray,
    grid: Quadrature,
    bandwidth: float,
    window: Window | None = None,
) -> tuple[np.ndarray, float]:
    """∂U_Att/∂x_n for all agents, and U_Att itself.

    Implements ∂U_Att/∂x_n = (2/N) ∇(r * K_h)(x_n), r = p̂ - p, with
    U_Att = ∫_W (p̂ - p)^2 dx (the paper's attractive potential).

    Parameters
    ----------
    positions : array-like, shape (N, 2)
        Agent positions.
    planned : ndarray, shape of the window (default grid.shape = (ny, nx))
        The planned density p at the window's cell centres (0 inside obstacles), 1/m^2.
    grid : Quadrature
        The even grid.
    bandwidth : float
        KDE bandwidth h, metres.
    window : (slice, slice), optional
        Compute on these cells only (a window holding :func:`kde_window` of the positions:
        the gradient is then the whole grid's, bit for bit). Default: the whole grid.

    Returns
    -------
    gradient : ndarray, shape (N, 2)
        ∂U_Att/∂x_n, in 1/m^3.
    potential : float
        U_Att, in 1/m^2: the integral over the window's cells (over W for the whole grid).
    """
    X = check_points(positions, "positions")
    window = _whole(grid) if window is None else window
    planned = np.asarray(planned, dtype=np.float64)
    if planned.shape != _window_shape(window):
        raise ValueError(
            f"planned must have the window's shape {_window_shape(window)}; got {planned.shape}"
        )
    if not np.isfinite(planned).all():
        raise ValueError("planned holds NaN or infinite values")
    return _attraction(X, planned, grid, bandwidth, window)


def _attraction(
    X: np.ndarray, planned: np.ndarray, grid: Quadrature, bandwidth: float, window: Window
) -> tuple[np.ndarray, float]:
    """:func:`attraction_gradient` of checked points and a checked planned density."""
    sigma = _sigma(grid, bandwidth)
    residual = _kde(X, grid, bandwidth, window) - planned
    potential = float(np.sum(residual**2) * grid.cell_area)
    dx, dy = grid.spacing
    gx = gaussian_filter(residual, sigma, order=(0, 1)) / dx
    gy = gaussian_filter(residual, sigma, order=(1, 0)) / dy
    u, v = _grid_coordinates(X, grid)
    # integer offsets: the differences are exact, so the interpolation weights are those of
    # the whole grid
    coords = np.stack([v - window[0].start, u - window[1].start])
    # "nearest": in the half cell between the outermost cell centres and a wall the field is
    # that of the outermost centres ("constant" would give 0 there: no attraction at all)
    grad = np.empty_like(X)
    grad[:, 0] = ndimage.map_coordinates(gx, coords, order=1, mode="nearest")
    grad[:, 1] = ndimage.map_coordinates(gy, coords, order=1, mode="nearest")
    return grad * (2.0 / X.shape[0]), potential
