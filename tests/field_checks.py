"""Independent computations for the controller's tests: exact kernels, plain grid sums, FD.

Nothing here calls the code under test; the tests compare the grid filters and closed forms
of ``agents`` against these.
"""

import numpy as np

from planners import Circle, OccupancyMap, Rectangle

BOUNDS = ((0.0, 0.0), (10.0, 8.0))
H = 0.5
OBSTACLES = [Circle((5.0, 5.0), 1.0), Circle((2.0, 2.0), 0.5), Rectangle((7.0, 1.0), (8.0, 2.0))]


def one_tree_grid():
    """The quadrature grid (0.1 m) of a 10 x 8 m workspace with one tree at (5, 5)."""
    return OccupancyMap([Circle((5.0, 5.0), 1.0)], bounds=BOUNDS).quadrature(0.1)


def planned_gaussian(grid):
    P = grid.points
    p = np.exp(-0.5 * np.sum((P - [6.0, 4.0]) ** 2, axis=1)) / (2 * np.pi) * grid.free
    return p.reshape(grid.shape)


def direct_kde(grid, X, h):
    """Independent: exact Gaussian kernels summed at every grid point."""
    d2 = np.sum((grid.points[:, None, :] - X[None, :, :]) ** 2, axis=-1)
    return np.exp(-0.5 * d2 / h**2).sum(axis=1) / (2 * np.pi * h * h * X.shape[0])


def finite_differences(u, X, eps):
    """Central differences of the scalar u(X) in every coordinate of X, shape X.shape."""
    fd = np.zeros_like(X)
    for n in range(X.shape[0]):
        for k in range(2):
            Xp, Xm = X.copy(), X.copy()
            Xp[n, k] += eps
            Xm[n, k] -= eps
            fd[n, k] = (u(Xp) - u(Xm)) / (2 * eps)
    return fd


def direct_u_att(grid, X, planned, h):
    """U_Att = ∫ (p̂ - p)^2 as a plain grid sum of exact kernels (no binning, no filters)."""
    return np.sum((direct_kde(grid, X, h) - planned.ravel()) ** 2) * grid.cell_area


def crowd(seed, n=300):
    return np.random.default_rng(seed).uniform([0.3, 0.3], [9.7, 7.7], size=(n, 2))
