"""Distances to tree surfaces and to other agents: the one spatial index of the forest.

:class:`TreeIndex` answers, for many points at once, which trees' *surfaces* are nearest
(not their centres, which differ when radii differ) and how far away they are. Every user
of that distance goes through it: the env's start sampling and contact test, the
observations (the k nearest surface points) and the potential-field controller (the
nearest surface distance ρ and its gradient ∂ρ/∂x).

Trees are static, so the index precomputes once, for every cell of a grid over the
workspace, the few trees that can be among the k nearest of any point in that cell. With
``d_j(x) = |x - c_j| - R_j`` the distance from x to tree j's surface and c the cell's
centre, ``|d_j(x) - d_j(c)| <= |x - c| <= h`` (h the cell's half-diagonal), so the k nearest
of x are among the trees with ``d_j(c) <= d_(k)(c) + 2 h``. A query then computes exact
distances to those candidates only: an (n, c) array with c a handful, instead of
(n, n_trees). Points outside the grid (outside the workspace) are answered exactly from
every tree.

:func:`nearest_neighbours` finds the nearest other agents with ``scipy.spatial.cKDTree``;
:func:`sense` asks both at once for a step's positions (:class:`Sensed`), which an env then
shares between its observation, its rewards and a controller.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from planners.obstacles import Circle
from planners.validation import check_array, check_float, check_int, check_points

__all__ = [
    "CELL",
    "Sensed",
    "TreeIndex",
    "nearest_neighbours",
    "sense",
    "surface_offsets",
]

#: Cell size (m) of the candidate grid.
CELL = 0.5


class TreeIndex:
    """Exact nearest tree surfaces through a precomputed candidate grid.

    Parameters
    ----------
    centers : array-like, shape (m, 2)
        Tree centres, metres; ``m = 0`` (no trees) is allowed.
    radii : array-like, shape (m,)
        Tree radii, metres.
    bounds : ((x_min, y_min), (x_max, y_max))
        The region covered by the grid (the workspace).
    k : int, >= 1
        The most trees a query may ask for; clipped to ``m``. An index for k answers every
        k' <= k exactly (the candidates of k' are among those of k).
    cell : float, > 0
        Grid cell size, metres.

    Attributes
    ----------
    centers : ndarray, shape (m, 2)
    radii : ndarray, shape (m,)
    k : int
        ``min(k, m)``.
    """

    def __init__(self, centers: Any, radii: Any, bounds: Any, k: int = 1, cell: float = CELL):
        self.centers = check_array(centers, "centers").reshape(-1, 2)
        self.radii = check_array(radii, "radii", shape=(self.centers.shape[0],))
        k = check_int(k, "k", low=1)
        cell = check_float(cell, "cell", low=0.0, low_open=True)
        b = check_array(bounds, "bounds", shape=(2, 2))
        (x0, y0), (x1, y1) = b
        if not (x0 < x1 and y0 < y1):
            raise ValueError(f"bounds must be ((x_min, y_min), (x_max, y_max)); got {bounds!r}")
        m = self.radii.size
        self.k = min(k, m)
        self.origin = b[0]
        self.upper = b[1]
        self.nx = max(1, math.ceil((x1 - x0) / cell))
        self.ny = max(1, math.ceil((y1 - y0) / cell))
        self.cell = np.array([(x1 - x0) / self.nx, (y1 - y0) / self.ny])
        # A virtual tree at infinity (index m) pads short rows: never among the nearest.
        self._centers = np.vstack([self.centers, [[1e12, 1e12]]])
        self._radii = np.append(self.radii, 0.0)
        self._cx = np.ascontiguousarray(self._centers[:, 0])
        self._cy = np.ascontiguousarray(self._centers[:, 1])
        self._table = self._candidates() if m else None

    @classmethod
    def from_trees(cls, trees: Sequence[Circle], bounds: Any, k: int = 1) -> TreeIndex:
        """The index of a sequence of :class:`planners.obstacles.Circle` trees."""
        centers = np.array([t.center for t in trees], dtype=np.float64).reshape(-1, 2)
        radii = np.array([t.radius for t in trees], dtype=np.float64)
        return cls(centers, radii, bounds, k)

    def _candidates(self) -> np.ndarray:
        """The candidate table, shape (ny, nx, c): tree indices in ascending order, padded.

        For each cell centre c a k-d tree over the tree centres gives ``U``, the largest
        surface distance among the k trees with the nearest centres, so ``d_(k)(c) <= U``;
        every candidate then has ``|c - c_j| <= U + 2 h + R_max``, and ball queries of that
        radius (:func:`_balls`, vectorised) find them all without measuring every tree from
        every cell.
        """
        m, k = self.radii.size, self.k
        slack = 2.0 * (0.5 * float(np.hypot(*self.cell))) + 1e-9
        xs = self.origin[0] + self.cell[0] * (np.arange(self.nx) + 0.5)
        ys = self.origin[1] + self.cell[1] * (np.arange(self.ny) + 0.5)
        gx, gy = np.meshgrid(xs, ys)
        cells = np.stack([gx.ravel(), gy.ravel()], axis=1)
        index = cKDTree(self.centers)
        dist, near = index.query(cells, k=k)
        dist, near = dist.reshape(-1, k), near.reshape(-1, k)
        upper = (dist - self.radii[near]).max(axis=1)
        cell, tree = _balls(index, cells, upper + slack + self.radii.max(), k)
        counts = np.bincount(cell, minlength=cells.shape[0])
        gaps = np.hypot(*(cells[cell] - self.centers[tree]).T) - self.radii[tree]
        # The k-th smallest distance of each cell, from its ball (which holds the k nearest).
        by_gap = np.lexsort((gaps, cell))
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        kth = gaps[by_gap[first + k - 1]]
        keep = gaps <= kth[cell] + slack
        tree, cell = tree[keep], cell[keep]  # still ascending tree order within each cell
        counts = np.bincount(cell, minlength=cells.shape[0])
        rank = np.arange(tree.size) - np.concatenate([[0], np.cumsum(counts)[:-1]])[cell]
        table = np.full((cells.shape[0], int(counts.max())), m, dtype=np.intp)
        table[cell, rank] = tree
        return table.reshape(self.ny, self.nx, -1)

    @property
    def n_trees(self) -> int:
        """Number of trees indexed."""
        return self.radii.size

    @property
    def n_candidates(self) -> int:
        """Candidates per cell (the widest cell's count; 0 without trees)."""
        return 0 if self._table is None else self._table.shape[2]

    def _nearest_k(
        self, X: np.ndarray, k: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The k nearest trees: gaps (n, k), indices (n, k), x - c (n, k, 2), |x - c| (n, k)."""
        outside = ((X < self.origin) | (X > self.upper)).any(axis=1)
        if not outside.any():
            ij = ((X - self.origin) / self.cell).astype(np.intp)
            i = np.minimum(ij[:, 1], self.ny - 1)  # a point on the upper edge
            j = np.minimum(ij[:, 0], self.nx - 1)
            return self._select(X, self._table[i, j], k)
        # Off the grid (outside the workspace) every tree is a candidate.
        inside = ~outside
        ij = ((X[inside] - self.origin) / self.cell).astype(np.intp)
        i = np.minimum(ij[:, 1], self.ny - 1)
        j = np.minimum(ij[:, 0], self.nx - 1)
        everyone = np.broadcast_to(np.arange(self.n_trees), (int(outside.sum()), self.n_trees))
        parts = (
            self._select(X[inside], self._table[i, j], k),
            self._select(X[outside], everyone, k),
        )
        merged = []
        for a, b in zip(*parts, strict=True):
            out = np.empty((X.shape[0], *a.shape[1:]), dtype=a.dtype)
            out[inside], out[outside] = a, b
            merged.append(out)
        return tuple(merged)

    def _select(
        self, X: np.ndarray, cand: np.ndarray, k: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        n, c = cand.shape
        # Flat gathers (``take``) of the candidates' coordinates: fancy indexing of (m, 2)
        # rows, ``take_along_axis`` and (n, c, 2) temporaries cost more than the arithmetic.
        dx = X[:, 0, None] - self._cx.take(cand)  # (n, c)
        dy = X[:, 1, None] - self._cy.take(cand)
        dist = np.sqrt(dx * dx + dy * dy)
        gaps = dist - self._radii.take(cand)
        if k == 1:
            order = np.argmin(gaps, axis=1)[:, None]
        else:
            order = np.argsort(gaps, axis=1, kind="stable")[:, :k]
        flat = order + (c * np.arange(n))[:, None]  # (n, k) into the raveled (n, c) arrays
        away = np.stack([dx.take(flat), dy.take(flat)], axis=-1)  # (n, k, 2)
        return gaps.take(flat), cand.take(flat), away, dist.take(flat)

    def _check(self, X: Any, k: int | None) -> tuple[np.ndarray, int]:
        X = check_points(X, "points")
        k = self.k if k is None else check_int(k, "k", low=0)
        if k > self.k:
            raise ValueError(f"k must be at most {self.k} for this index; got {k}")
        return X, k

    def query(self, X: Any, k: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The k nearest trees of each point by surface distance, nearest first.

        Parameters
        ----------
        X : array-like, shape (n, 2)
        k : int, optional
            At most the index's k (the default).

        Returns
        -------
        gaps : ndarray, shape (n, k)
            ``|x - c_j| - R_j``, the distances from each point to the trees' surfaces
            (negative inside a tree).
        index : ndarray, shape (n, k) of int
            The trees' indices (on equal distances, the lower index first).
        """
        X, k = self._check(X, k)
        if k == 0:
            return np.zeros((X.shape[0], 0)), np.zeros((X.shape[0], 0), dtype=np.intp)
        gaps, idx, _, _ = self._nearest_k(X, k)
        return gaps, idx

    def nearest(self, X: Any) -> tuple[np.ndarray, np.ndarray]:
        """The distance to the nearest tree surface and its gradient.

        ρ(x) = min_j (|x - c_j| - R_j), and ∂ρ/∂x = (x - c) / |x - c| for the nearest tree
        c: the unit vector pointing away from that tree.

        Parameters
        ----------
        X : array-like, shape (n, 2)

        Returns
        -------
        gap : ndarray, shape (n,)
            ρ, metres (negative inside a tree; +inf without trees).
        away : ndarray, shape (n, 2)
            ∂ρ/∂x (zero without trees, and at a tree's centre).
        """
        X, _ = self._check(X, None)
        n = X.shape[0]
        if self.k == 0:
            return np.full(n, np.inf), np.zeros((n, 2))
        gaps, _, d, dist = self._nearest_k(X, 1)
        return gaps[:, 0], d[:, 0] / np.maximum(dist[:, 0], 1e-12)[:, None]

    def surface_points(self, X: Any, k: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The nearest point on each of the k nearest tree surfaces, relative to each point.

        For tree j at surface distance ``d_j(x)`` the point is ``(c_j - x) d_j / |c_j - x|``
        from x (behind x, at the same distance, when x is inside the tree).

        Parameters
        ----------
        X : array-like, shape (n, 2)
        k : int, optional
            At most the index's k (the default).

        Returns
        -------
        gaps : ndarray, shape (n, k)
            As for :meth:`query`.
        offsets : ndarray, shape (n, k, 2)
            Surface points minus x, metres, nearest first.
        """
        X, k = self._check(X, k)
        if k == 0:
            return np.zeros((X.shape[0], 0)), np.zeros((X.shape[0], 0, 2))
        gaps, _, away, dist = self._nearest_k(X, k)  # away = x - c_j, dist = |x - c_j|
        return gaps, surface_offsets(gaps, away, dist)

    def __repr__(self) -> str:
        return (
            f"TreeIndex(n_trees={self.n_trees}, k={self.k}, grid={self.nx}x{self.ny}, "
            f"candidates={self.n_candidates})"
        )


def _balls(
    index: cKDTree, points: np.ndarray, radii: np.ndarray, k0: int
) -> tuple[np.ndarray, np.ndarray]:
    """Every indexed point within ``radii[i]`` of ``points[i]``, as flat pairs.

    ``cKDTree.query_ball_point`` with a radius per point, but vectorised: the nearest
    ``kk`` points of every query are fetched at once, and the queries whose ``kk``-th
    neighbour still lies inside their ball ask again with twice as many.

    Parameters
    ----------
    index : scipy.spatial.cKDTree
        Over m points.
    points : ndarray, shape (n, 2)
    radii : ndarray, shape (n,)
    k0 : int
        Neighbours fetched first (each ball holds at least this many).

    Returns
    -------
    query : ndarray, shape (p,) of int
        Ascending; for each query its points in ascending index order.
    found : ndarray, shape (p,) of int
    """
    m = index.n
    queries, founds = [], []
    todo = np.arange(points.shape[0])
    kk = min(m, k0 + 8)
    while todo.size:
        dist, near = index.query(points[todo], k=kk)
        dist, near = dist.reshape(todo.size, kk), near.reshape(todo.size, kk)
        more = dist[:, -1] <= radii[todo]
        done = ~more if kk < m else np.ones(todo.size, dtype=bool)
        row, col = np.nonzero(dist[done] <= radii[todo[done], None])
        queries.append(todo[done][row])
        founds.append(near[done][row, col])
        todo = todo[~done]
        kk = min(m, 2 * kk)
    query, found = np.concatenate(queries), np.concatenate(founds)
    order = np.lexsort((found, query))
    return query[order], found[order]


def surface_offsets(gaps: np.ndarray, away: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Each tree's nearest surface point relative to x: ``(c_j - x) d_j / |c_j - x|``.

    From the gaps d_j (n, k), ``away = x - c_j`` (n, k, 2) and ``dist = |x - c_j|`` (n, k)
    of a query; returns (n, k, 2) (see :meth:`TreeIndex.surface_points`).
    """
    rel = np.negative(away)  # c_j - x, (n, k, 2)
    rel *= (gaps / np.maximum(dist, 1e-12))[..., None]
    return rel


class Sensed(NamedTuple):
    """The nearest tree surfaces and other agents of every agent at one set of positions.

    What the observation's tree and neighbour columns, the contact test, the clearance term
    and the paper's controller all start from (:func:`sense`); an env forms it once a step.
    Columns are nearest first; ``kt`` and ``ka`` are the numbers asked for (0 without trees
    or without other agents).
    """

    tree_gaps: np.ndarray  #: (n, kt) distances to the tree surfaces (negative inside one)
    tree_away: np.ndarray  #: (n, kt, 2) x - c_j
    tree_distances: np.ndarray  #: (n, kt) |x - c_j|
    neighbour_distances: np.ndarray  #: (n, ka) to the other agents' centres
    neighbour_index: np.ndarray  #: (n, ka) of int, never the agent itself

    def tree_offsets(self, k: int) -> np.ndarray:
        """The nearest points of the k nearest tree surfaces minus x, (n, k, 2)."""
        return surface_offsets(
            self.tree_gaps[:, :k], self.tree_away[:, :k], self.tree_distances[:, :k]
        )


def sense(trees: TreeIndex, X: np.ndarray, k_trees: int, k_neighbours: int) -> Sensed:
    """:class:`Sensed` at checked points X (n, 2): one tree query and one k-d tree.

    ``k_trees`` is clipped to ``trees.k`` and ``k_neighbours`` to ``n - 1``. The first k'
    columns equal, bit for bit, a query for k' (the tree index sorts stably; the k-d tree
    returns the nearest first, exactly equal distances in either order), so users asking
    for fewer slice.
    """
    n = X.shape[0]
    kt, ka = min(k_trees, trees.k), min(k_neighbours, n - 1)
    if kt:
        gaps, _, away, dist = trees._nearest_k(X, kt)
    else:
        gaps, away, dist = np.zeros((n, 0)), np.zeros((n, 0, 2)), np.zeros((n, 0))
    if ka >= 1:
        nd, ni = nearest_neighbours(X, ka)
    else:
        nd, ni = np.zeros((n, 0)), np.zeros((n, 0), dtype=np.intp)
    return Sensed(gaps, away, dist, nd, ni)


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
    dist, idx = dist.reshape(n, k + 1), idx.reshape(n, k + 1)
    own = idx == np.arange(n)[:, None]
    if own[:, 0].all():  # every row holds itself first (no two points coincide)
        return dist[:, 1:], idx[:, 1:]
    # Each row holds itself once, normally first; move it to the end and drop it.
    order = np.argsort(own, axis=1, kind="stable")[:, :k]
    return np.take_along_axis(dist, order, axis=1), np.take_along_axis(idx, order, axis=1)
