"""The paper's attractive potential U_Att: a Gaussian KDE of the agents against the plan.

The paper (Section IV-C) pulls the swarm toward the planned density with

    U_Att(t) = ∫_W [p̂(x, t) - p(x, t)]^2 dx,

p̂ a Gaussian kernel density estimate (KDE) of the agents' positions,
p̂(ξ) = (1/N) Σ_n K_h(ξ - x_n), K_h the isotropic Gaussian of bandwidth h, and p the planned
density at time t. Its gradient (derived here; the paper gives none) is

    ∂U_Att/∂x_n = (2/N) ∫ (p̂ - p)(ξ) K_h(ξ - x_n) (ξ - x_n) / h^2 dξ = (2/N) ∇(r * K_h)(x_n),

with r = p̂ - p the residual and * a convolution (K_h is symmetric).

Evaluation: on an even grid (the occupancy map's quadrature grid), p̂ is the agents binned by
cloud-in-cell (bilinear) deposit and smoothed with ``scipy.ndimage.gaussian_filter``; the
gradient field ∇(r * K_h) is a Gaussian derivative filter of the residual, interpolated
bilinearly at the agents. The cost is a few image filters per step, independent of N: no
Python loop over agents. The controller scales the attraction by N (it descends
N g_Att U_Att) so that a gain means the same thing for 30 or 3000 agents.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import ndimage

from planners import numerics
from planners.occupancy import Quadrature
from planners.validation import check_points

__all__ = ["attraction_gradient", "kde_on_grid", "planned_density_on_grid"]


def _grid_coordinates(X: np.ndarray, grid: Quadrature) -> tuple[np.ndarray, np.ndarray]:
    """Fractional (column, row) indices of points on the grid's cell centres, shape (n,)."""
    dx, dy = grid.spacing
    x0 = grid.points[0, 0]
    y0 = grid.points[0, 1]
    return (X[:, 0] - x0) / dx, (X[:, 1] - y0) / dy


def _sigma(grid: Quadrature, bandwidth: float) -> tuple[float, float]:
    dx, dy = grid.spacing
    return (bandwidth / dy, bandwidth / dx)


def kde_on_grid(positions: Any, grid: Quadrature, bandwidth: float) -> np.ndarray:
    """The Gaussian KDE p̂(ξ) = (1/N) Σ_n K_h(ξ - x_n) on the grid's cell centres.

    Agents are deposited on the four nearest cell centres with bilinear (cloud-in-cell)
    weights and the counts are smoothed by a Gaussian of standard deviation h
    (``scipy.ndimage.gaussian_filter``, zero outside the grid). An agent in the half cell
    between the outermost cell centres and the wall is deposited on the two outermost rows
    or columns with linearly extrapolated weights (one of them negative), which keep its
    whole mass and its mean position. Agents outside the workspace are dropped, and kernel
    mass beyond the walls is lost, as it is for the integral over W.

    Parameters
    ----------
    positions : array-like, shape (N, 2)
        Agent positions x_n.
    grid : Quadrature
        The even grid (``OccupancyMap.quadrature(resolution)``).
    bandwidth : float
        h, metres.

    Returns
    -------
    ndarray, shape grid.shape = (ny, nx)
        p̂ at the cell centres, in 1/m^2.
    """
    X = check_points(positions, "positions")
    ny, nx = grid.shape
    u, v = _grid_coordinates(X, grid)
    # the workspace is u in [-1/2, nx - 1/2], v in [-1/2, ny - 1/2] (cell centres at integers)
    ok = (u >= -0.5) & (u <= nx - 0.5) & (v >= -0.5) & (v <= ny - 0.5)
    u, v = u[ok], v[ok]
    i0 = np.clip(np.floor(u), 0, nx - 2).astype(np.int64)
    j0 = np.clip(np.floor(v), 0, ny - 2).astype(np.int64)
    fu = u - i0  # in [-1/2, 3/2]: outside [0, 1] only in the half cell at a wall
    fv = v - j0
    counts = np.zeros(ny * nx)
    for di, wu in ((0, 1.0 - fu), (1, fu)):
        for dj, wv in ((0, 1.0 - fv), (1, fv)):
            counts += np.bincount((j0 + dj) * nx + i0 + di, weights=wu * wv, minlength=ny * nx)
    density = counts.reshape(ny, nx) / (X.shape[0] * grid.cell_area)
    return ndimage.gaussian_filter(density, _sigma(grid, bandwidth), mode="constant")


def attraction_gradient(
    positions: Any, planned: np.ndarray, grid: Quadrature, bandwidth: float
) -> tuple[np.ndarray, float]:
    """∂U_Att/∂x_n for all agents, and U_Att itself.

    Implements ∂U_Att/∂x_n = (2/N) ∇(r * K_h)(x_n), r = p̂ - p, with
    U_Att = ∫_W (p̂ - p)^2 dx (the paper's attractive potential).

    Parameters
    ----------
    positions : array-like, shape (N, 2)
        Agent positions.
    planned : ndarray, shape grid.shape = (ny, nx)
        The planned density p at the grid's cell centres (0 inside obstacles), 1/m^2.
    grid : Quadrature
        The even grid.
    bandwidth : float
        KDE bandwidth h, metres.

    Returns
    -------
    gradient : ndarray, shape (N, 2)
        ∂U_Att/∂x_n, in 1/m^3.
    potential : float
        U_Att, in 1/m^2.
    """
    X = check_points(positions, "positions")
    planned = np.asarray(planned, dtype=np.float64)
    if planned.shape != grid.shape:
        raise ValueError(f"planned must have the grid's shape {grid.shape}; got {planned.shape}")
    if not np.isfinite(planned).all():
        raise ValueError("planned holds NaN or infinite values")
    sigma = _sigma(grid, bandwidth)
    residual = kde_on_grid(X, grid, bandwidth) - planned
    potential = float(np.sum(residual**2) * grid.cell_area)
    dx, dy = grid.spacing
    gx = ndimage.gaussian_filter(residual, sigma, order=(0, 1), mode="constant") / dx
    gy = ndimage.gaussian_filter(residual, sigma, order=(1, 0), mode="constant") / dy
    u, v = _grid_coordinates(X, grid)
    coords = np.stack([v, u])
    # "nearest": in the half cell between the outermost cell centres and a wall the field is
    # that of the outermost centres ("constant" would give 0 there: no attraction at all)
    grad = np.empty_like(X)
    grad[:, 0] = ndimage.map_coordinates(gx, coords, order=1, mode="nearest")
    grad[:, 1] = ndimage.map_coordinates(gy, coords, order=1, mode="nearest")
    return grad * (2.0 / X.shape[0]), potential


def _skewing_on(reference: Any, grid: Quadrature) -> np.ndarray:
    """Q of the reference's own occupancy map at the grid points, shape (M,).

    The reference may live on a different map than the controller (GMM-APF plans plain
    Gaussians on the obstacle-free map); its quadrature grid is cached per map, so this is
    free after the first call when both grids coincide.
    """
    occupancy = getattr(reference, "occupancy", None)
    if occupancy is None:
        return np.ones(grid.points.shape[0])
    quad = occupancy.quadrature(grid.resolution)
    if quad.shape == grid.shape and np.allclose(quad.points[[0, -1]], grid.points[[0, -1]]):
        return quad.free
    return occupancy.free_probability(grid.points)


def planned_density_on_grid(reference: Any, grid: Quadrature) -> np.ndarray:
    """The planned density p at the grid's cell centres, shape grid.shape (0 in trees).

    Parameters
    ----------
    reference : SkewNormalMixture
        The planned density now (anything with ``score_samples(X)`` returning log p).
    grid : Quadrature

    Returns
    -------
    ndarray, shape (ny, nx)
    """
    if all(hasattr(reference, a) for a in ("weights_", "means_", "covariances_")) and hasattr(
        reference, "log_normalizers_"
    ):
        # p = Q Σ_i w_i φ_i / c_i (the BRF-SNMM), with Q cached on the grid: no signed
        # distances per step.
        w = np.asarray(reference.weights_, dtype=np.float64)
        means = np.asarray(reference.means_, dtype=np.float64)
        L = numerics.precision_cholesky(np.asarray(reference.covariances_, dtype=np.float64))
        log_mix = np.log(w) - np.asarray(reference.log_normalizers_, dtype=np.float64)
        joint = numerics.log_gaussian(grid.points, means, L) + log_mix[None, :]
        p = np.exp(numerics.logsumexp_rows(joint)) * _skewing_on(reference, grid)
        return p.reshape(grid.shape)
    logp = np.asarray(reference.score_samples(grid.points), dtype=np.float64)
    if logp.shape != (grid.points.shape[0],) or np.isnan(logp).any():
        raise ValueError(
            "reference.score_samples must return one finite or -inf log density per grid "
            f"point; got shape {logp.shape}"
        )
    return np.exp(logp).reshape(grid.shape)
