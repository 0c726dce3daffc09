"""What an agent senses: its nearest tree surfaces and its nearest neighbours, vectorised.

:class:`TreeIndex` finds each agent's k nearest trees by distance to the tree's *surface*
(not its centre, which differs when radii differ). Trees are static, so it precomputes
once, for every cell of a grid, the few trees that can be among the k nearest of any point
in that cell: if ``d_j(x)`` is the distance from x to tree j's surface and c the cell's
centre, ``|d_j(x) - d_j(c)| <= |x - c| <= h`` (h the cell's half-diagonal), so the k
nearest of x are among the trees with ``d_j(c) <= d_(k)(c) + 2 h``. A step then computes
exact gaps to those candidates only: an (n, c) array with c a handful, instead of
(n, n_trees).

:func:`nearest_neighbours` uses ``scipy.spatial.cKDTree``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["TreeIndex", "nearest_neighbours"]

#: Cell size (m) of the candidate grid.
CELL = 0.5


class TreeIndex:
    """Exact k-nearest tree surfaces through a precomputed candidate grid.

    Parameters
    ----------
    centers : ndarray, shape (m, 2)
    radii : ndarray, shape (m,)
    bounds : ((x_min, y_min), (x_max, y_max))
        Queries are expected inside these bounds; points outside are assigned the nearest
        border cell, whose candidates are then not guaranteed (agents stay inside walls).
    k : int, 1 <= k <= m
    cell : float
        Grid cell size, metres.
    """

    def __init__(self, centers, radii, bounds, k: int, cell: float = CELL) -> None:
        self.centers = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
        self.radii = np.asarray(radii, dtype=np.float64)
        m = self.radii.size
        if not 1 <= k <= m:
            raise ValueError(f"k must be in [1, {m}]; got {k}")
        self.k = k
        (x0, y0), (x1, y1) = bounds
        self.origin = np.array([x0, y0])
        self.nx = max(1, math.ceil((x1 - x0) / cell))
        self.ny = max(1, math.ceil((y1 - y0) / cell))
        self.cell = np.array([(x1 - x0) / self.nx, (y1 - y0) / self.ny])
        half_diagonal = 0.5 * float(np.hypot(*self.cell))
        xs = x0 + self.cell[0] * (np.arange(self.nx) + 0.5)
        ys = y0 + self.cell[1] * (np.arange(self.ny) + 0.5)
        gx, gy = np.meshgrid(xs, ys)
        cells = np.stack([gx.ravel(), gy.ravel()], axis=1)
        gaps = np.hypot(*(cells[:, None, :] - self.centers[None, :, :]).transpose(2, 0, 1))
        gaps -= self.radii[None, :]
        kth = np.partition(gaps, k - 1, axis=1)[:, k - 1]
        candidate = gaps <= (kth + 2.0 * half_diagonal + 1e-9)[:, None]
        width = int(candidate.sum(axis=1).max())
        # Pad short rows with a virtual tree at infinity (index m), never among the k nearest.
        table = np.full((cells.shape[0], width), m, dtype=np.intp)
        for row in range(cells.shape[0]):
            idx = np.flatnonzero(candidate[row])
            table[row, : idx.size] = idx[np.argsort(gaps[row, idx], kind="stable")]
        self.table = table.reshape(self.ny, self.nx, width)
        self._centers = np.vstack([self.centers, [[1e12, 1e12]]])
        self._radii = np.append(self.radii, 0.0)

    @property
    def n_candidates(self) -> int:
        """Candidates per cell (the widest cell's count)."""
        return self.table.shape[2]

    def query(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The k nearest trees of each point by surface distance, nearest first.

        Parameters
        ----------
        X : ndarray, shape (n, 2)

        Returns
        -------
        gaps : ndarray, shape (n, k)
            Distances from each point to the trees' surfaces (negative inside).
        index : ndarray, shape (n, k) of int
            The trees' indices.
        """
        ij = ((X - self.origin) / self.cell).astype(np.intp)
        i = np.clip(ij[:, 1], 0, self.ny - 1)
        j = np.clip(ij[:, 0], 0, self.nx - 1)
        cand = self.table[i, j]  # (n, c)
        d = X[:, None, :] - self._centers[cand]
        gaps = np.sqrt(np.einsum("nci,nci->nc", d, d)) - self._radii[cand]
        order = np.argsort(gaps, axis=1, kind="stable")[:, : self.k]
        return np.take_along_axis(gaps, order, axis=1), np.take_along_axis(cand, order, axis=1)


def nearest_neighbours(X: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k nearest other points of each point, nearest first.

    Parameters
    ----------
    X : ndarray, shape (n, 2), n >= k + 1
    k : int, >= 1

    Returns
    -------
    distances : ndarray, shape (n, k)
    index : ndarray, shape (n, k) of int
        Never the point itself (if two points coincide, either may be listed first).
    """
    n = X.shape[0]
    dist, idx = cKDTree(X).query(X, k=k + 1)
    own = idx == np.arange(n)[:, None]
    # Each row holds itself once, normally first; move it to the end and drop it.
    order = np.argsort(own, axis=1, kind="stable")[:, :k]
    return np.take_along_axis(dist, order, axis=1), np.take_along_axis(idx, order, axis=1)
