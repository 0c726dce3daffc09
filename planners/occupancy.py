"""The skewing function Q(x) of a workspace with obstacles, and its quadrature grid.

The paper's BRF-SN distribution skews a Gaussian by Q(x) = P(Y(x) = 0 | x), the
probability that a location x is free of obstacles (Definition 2). An
:class:`OccupancyMap` holds a workspace and the obstacles of :mod:`planners.obstacles` (or
a grid of free probabilities made elsewhere); :meth:`OccupancyMap.free_probability` is Q.

Integrals over the workspace are sums over an even grid of cell centres times the cell
area (the paper's auxiliary samples D_A); :meth:`OccupancyMap.quadrature` builds and caches
that grid as a :class:`Quadrature`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from scipy import ndimage
from scipy.interpolate import RegularGridInterpolator
from scipy.spatial import cKDTree
from scipy.special import expit

from planners.obstacles import MAX_COORDINATE, Circle, Obstacle, obstacle_from_dict
from planners.validation import check_array, check_float, check_points

__all__ = ["OccupancyMap", "Quadrature"]

_T = TypeVar("_T")


@dataclass(frozen=True)
class Quadrature:
    """An even grid of cell centres over the workspace with the skewing function on it.

    The integral of g over the workspace is approximated by ``sum(g(points)) * cell_area``
    (the paper's auxiliary samples D_A and spatial resolutions Δx, Δy).

    Attributes
    ----------
    points : ndarray, shape (M, 2)
        Cell centres, x varying fastest (row-major over ``shape``).
    free : ndarray, shape (M,)
        Q at the cell centres.
    shape : (ny, nx)
        Grid shape, so that ``free.reshape(shape)`` is an image with y along rows.
    spacing : (dx, dy)
        Cell sizes.
    """

    points: np.ndarray
    free: np.ndarray
    shape: tuple[int, int]
    spacing: tuple[float, float]
    _derived: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def derived(self, key: str, build: Callable[[Quadrature], _T]) -> _T:
        """A constant derived from this grid, built once by ``build(self)`` and kept with it.

        The value lives exactly as long as the grid (no module-level cache holds dead grids),
        so building and dropping occupancy maps leaves memory flat.

        Parameters
        ----------
        key : str
            Names the constant (one key per kind of derived value).
        build : callable
            ``build(quadrature) -> value``, called on the first request for ``key``.
        """
        if key not in self._derived:
            self._derived[key] = build(self)
        return self._derived[key]

    @property
    def cell_area(self) -> float:
        """Δx Δy."""
        return self.spacing[0] * self.spacing[1]

    @property
    def resolution(self) -> float:
        """The coarser of the two cell sizes."""
        return max(self.spacing)

    def integrate(self, values: np.ndarray, axis: int = -1) -> np.ndarray:
        """Sum ``values`` over the grid axis and multiply by the cell area."""
        return np.sum(values, axis=axis) * self.cell_area


Bounds = tuple[tuple[float, float], tuple[float, float]]


def _obstacle(i: int, data: Any) -> Obstacle:
    """:func:`obstacle_from_dict` with the obstacle's index in the error message."""
    try:
        return obstacle_from_dict(data)
    except ValueError as exc:
        raise ValueError(f"occupancy map obstacles[{i}]: {exc}") from exc


def _bounds(value: Any, name: str = "OccupancyMap.bounds") -> Bounds:
    """``((x_min, y_min), (x_max, y_max))`` as floats, with x_min < x_max and y_min < y_max.

    Coordinates have magnitude at most :data:`planners.obstacles.MAX_COORDINATE`.
    """
    arr = check_array(value, name, shape=(2, 2))
    if np.abs(arr).max() > MAX_COORDINATE:
        raise ValueError(
            f"{name} must have coordinates within ±{MAX_COORDINATE:g} m (MAX_COORDINATE); "
            f"got {value!r:.100}"
        )
    if not (arr[0, 0] < arr[1, 0] and arr[0, 1] < arr[1, 1]):
        raise ValueError(f"{name} must have x_min < x_max and y_min < y_max; got {value!r}")
    return (float(arr[0, 0]), float(arr[0, 1])), (float(arr[1, 0]), float(arr[1, 1]))


@dataclass(frozen=True, eq=False)
class OccupancyMap:
    """A workspace with obstacles and its skewing function Q(x) = P(x is free).

    Parameters
    ----------
    obstacles : sequence of Obstacle
        The obstacles; their union is the occupied set B.
    bounds : ((x_min, y_min), (x_max, y_max))
        The workspace W. Outside it Q = 0: agents are walled in.
    softness : float, >= 0
        0 gives the binary skewing function Q = 1[x not in B]. A positive value gives the
        smooth probability of being free ``Q(x) = sigmoid(d(x) / softness)``, with d the
        signed distance to the nearest obstacle: a BRF whose measurement noise blurs the
        obstacles' edges over a few ``softness`` lengths.

    Notes
    -----
    Use :meth:`from_grid` for an occupancy grid made elsewhere (for example a Hilbert map).
    """

    obstacles: tuple[Obstacle, ...]
    bounds: Bounds
    softness: float = 0.0
    _grid: RegularGridInterpolator | None = field(default=None, repr=False)
    _grid_values: np.ndarray | None = field(default=None, repr=False)
    _cache: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        given = self.obstacles
        if isinstance(given, Obstacle | str | bytes | Mapping) or not isinstance(given, Iterable):
            hint = " (wrap a single obstacle in a list)" if isinstance(given, Obstacle) else ""
            raise ValueError(
                f"OccupancyMap.obstacles must be a list or tuple of obstacles{hint}; "
                f"got {given!r:.100}"
            )
        obstacles = tuple(given)
        for i, ob in enumerate(obstacles):
            if not isinstance(ob, Obstacle):
                raise ValueError(
                    f"OccupancyMap.obstacles[{i}] must be a Circle, Rectangle, Polygon or "
                    f"Ellipse; got {ob!r}"
                )
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "bounds", _bounds(self.bounds))
        softness = check_float(self.softness, "OccupancyMap.softness", low=0.0)
        object.__setattr__(self, "softness", softness)

    # -- construction -------------------------------------------------------------------

    @classmethod
    def from_grid(cls, probabilities: Any, bounds: Any) -> OccupancyMap:
        """An occupancy map from a grid of free probabilities made elsewhere.

        Parameters
        ----------
        probabilities : array-like, shape (ny, nx)
            Q = P(free) at the centres of an even grid of cells covering ``bounds``, y along
            rows (row 0 at y_min). Values in [0, 1]. Q between cell centres is bilinear.
        bounds : ((x_min, y_min), (x_max, y_max))

        Returns
        -------
        OccupancyMap
        """
        P = check_array(probabilities, "probabilities", shape=(None, None))
        if min(P.shape) < 2:
            raise ValueError(
                f"probabilities must have shape (ny, nx) with ny, nx >= 2; got {P.shape}"
            )
        if P.min() < 0 or P.max() > 1:
            raise ValueError(f"probabilities must be in [0, 1]; got range [{P.min()}, {P.max()}]")
        (x0, y0), (x1, y1) = _bounds(bounds)
        ny, nx = P.shape
        dx, dy = (x1 - x0) / nx, (y1 - y0) / ny
        xs = x0 + dx * (np.arange(nx) + 0.5)
        ys = y0 + dy * (np.arange(ny) + 0.5)
        interp = RegularGridInterpolator(
            (ys, xs), P, method="linear", bounds_error=False, fill_value=None
        )
        return cls(obstacles=(), bounds=((x0, y0), (x1, y1)), _grid=interp, _grid_values=P)

    # -- queries ------------------------------------------------------------------------

    @property
    def is_grid(self) -> bool:
        """Whether Q comes from a grid (:meth:`from_grid`) rather than from obstacles."""
        return self._grid is not None

    @property
    def area(self) -> float:
        """The workspace's area."""
        (x0, y0), (x1, y1) = self.bounds
        return (x1 - x0) * (y1 - y0)

    def in_bounds(self, X: Any) -> np.ndarray:
        """Whether each point lies inside the workspace, shape (n,) of bool."""
        return self._in_bounds(check_points(X))

    def _in_bounds(self, X: np.ndarray) -> np.ndarray:
        (x0, y0), (x1, y1) = self.bounds
        return (X[:, 0] >= x0) & (X[:, 0] <= x1) & (X[:, 1] >= y0) & (X[:, 1] <= y1)

    def signed_distance(self, X: Any) -> np.ndarray:
        """Signed distance to the nearest obstacle, shape (n,); +inf with no obstacles.

        For a union of obstacles the minimum of their signed distances is exact outside
        them and a bound inside. Workspace walls are not obstacles here. For a map made by
        :meth:`from_grid` the distance comes from a Euclidean distance transform of the
        cells with Q < 1/2 and is accurate to a cell.
        """
        return self._signed_distance(check_points(X))

    def _signed_distance(self, X: np.ndarray) -> np.ndarray:
        if self._grid is not None:
            return self._grid_distance(X)
        if not self.obstacles:
            return np.full(X.shape[0], np.inf)
        # A running minimum: memory stays O(n) however many obstacles there are.
        out = self.obstacles[0]._signed_distance(X)
        for ob in self.obstacles[1:]:
            np.minimum(out, ob._signed_distance(X), out=out)
        return out

    def free_probability(self, X: Any) -> np.ndarray:
        """The skewing function Q(x) = P(x is free), shape (n,), values in [0, 1].

        Binary (0 in obstacles and outside the workspace, 1 elsewhere) at softness 0;
        ``sigmoid(d(x) / softness)`` inside the workspace otherwise.
        """
        X = check_points(X)
        inside = self._in_bounds(X)
        if self._grid is not None:
            q = np.clip(self._grid(X[:, ::-1]), 0.0, 1.0)
        elif self.softness == 0.0 and self._circle_index() is not None:
            q = (~self._in_circles(X)).astype(np.float64)
        elif self.softness == 0.0:
            q = (self._signed_distance(X) > 0.0).astype(np.float64)
        else:
            with np.errstate(over="ignore"):  # d / softness = ±inf: Q is 0 or 1 exactly
                q = expit(self._signed_distance(X) / self.softness)
        return np.where(inside, q, 0.0)

    def _circle_index(self) -> tuple[cKDTree, float, int] | None:
        """A k-d tree of the centres when every obstacle is a circle; cached.

        Returns the tree, the reach ``R_max + 1e-9 (1 + R_max)`` within which a centre can
        hold a point, and k, the most centres within the reach of any point (at most the
        most centres within twice the reach of one centre). None without obstacles, for
        other shapes, or when k exceeds 64 (heaps of overlapping circles: every point is
        then measured against every circle).
        """
        key = ("circle_index",)
        if key not in self._cache:
            found = None
            if self.obstacles and all(isinstance(ob, Circle) for ob in self.obstacles):
                centers = np.array([ob.center for ob in self.obstacles], dtype=np.float64)
                r_max = max(ob.radius for ob in self.obstacles)
                reach = r_max + 1e-9 * (1.0 + r_max)
                index = cKDTree(centers)
                k = int(index.query_ball_point(centers, 2.0 * reach, return_length=True).max())
                if k <= 64:
                    found = (index, reach, k)
            self._cache[key] = found
        return self._cache[key]

    def _in_circles(self, X: np.ndarray) -> np.ndarray:
        """Whether each point (n, 2) lies in some circle, d(x) <= 0, by the circles near it.

        The same test, value for value, as ``self._signed_distance(X) <= 0`` (each circle's
        ``|x - c| - R`` is computed as :class:`~planners.obstacles.Circle` computes it), but
        only for the circles the k-d tree finds within reach: O(n log m), not O(n m).
        """
        index, reach, k = self._circle_index()
        n, m = X.shape[0], len(self.obstacles)
        _, near = index.query(X, k=k, distance_upper_bound=reach)
        near = near.reshape(n, -1)
        cx, cy, r = (
            np.array([ob.center[0] for ob in self.obstacles]),
            np.array([ob.center[1] for ob in self.obstacles]),
            np.array([ob.radius for ob in self.obstacles]),
        )
        inside = np.zeros(n, dtype=bool)
        for col in range(near.shape[1]):  # nearest first: later columns hold fewer circles
            rows = np.flatnonzero(near[:, col] < m)
            if rows.size == 0:
                break
            j = near[rows, col]
            inside[rows] |= np.hypot(X[rows, 0] - cx[j], X[rows, 1] - cy[j]) - r[j] <= 0.0
        return inside

    def is_free(self, X: Any) -> np.ndarray:
        """Whether Q(x) > 1/2 (for a binary map: x lies outside every obstacle), (n,) bool."""
        return self.free_probability(X) > 0.5

    def quadrature(self, resolution: float) -> Quadrature:
        """The even grid of cell centres with spacing at most ``resolution``; cached.

        Parameters
        ----------
        resolution : float, > 0
            Largest cell size. The grid covers the bounds exactly, so the actual spacing
            is ``width / ceil(width / resolution)``.
        """
        resolution = check_float(resolution, "resolution", low=0.0, low_open=True)
        key = ("quadrature", resolution)
        if key not in self._cache:
            (x0, y0), (x1, y1) = self.bounds
            cells_x, cells_y = (x1 - x0) / resolution, (y1 - y0) / resolution  # may be inf
            if not cells_x * cells_y <= 20_000_000:
                raise ValueError(
                    f"resolution={resolution} gives a {cells_x:.3g} x {cells_y:.3g} grid over "
                    f"the bounds {self.bounds}; choose a coarser resolution (at most 2e7 cells)"
                )
            nx = max(2, math.ceil(cells_x - 1e-9))
            ny = max(2, math.ceil(cells_y - 1e-9))
            dx, dy = (x1 - x0) / nx, (y1 - y0) / ny
            xs = x0 + dx * (np.arange(nx) + 0.5)
            ys = y0 + dy * (np.arange(ny) + 0.5)
            gx, gy = np.meshgrid(xs, ys)
            points = np.stack([gx.ravel(), gy.ravel()], axis=1)
            free = self._grid_free(points, xs, ys)
            points.setflags(write=False)
            free.setflags(write=False)
            self._cache[key] = Quadrature(points, free, (ny, nx), (dx, dy))
        return self._cache[key]

    def _grid_free(self, points: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Q at the cell centres ``points`` (M, 2) of the grid ``xs`` (nx,) by ``ys`` (ny,).

        :meth:`free_probability` of the points, value for value. A binary map of circles
        (a forest) marks each circle on the window of cells within one cell of it only,
        so the cost grows with the number of trees times their area, not with the grid size
        times the number of trees; every other map measures every point.
        """
        if (
            self._grid is not None
            or self.softness != 0.0
            or not all(isinstance(ob, Circle) for ob in self.obstacles)
        ):
            return self.free_probability(points)
        ny, nx = ys.size, xs.size
        margin = max(xs[1] - xs[0], ys[1] - ys[0])
        grid = points.reshape(ny, nx, 2)
        free = np.ones((ny, nx))
        for ob in self.obstacles:
            (cx, cy), reach = ob.center, ob.radius + margin
            j0, j1 = np.searchsorted(xs, [cx - reach, cx + reach])
            i0, i1 = np.searchsorted(ys, [cy - reach, cy + reach])
            window = grid[i0:i1, j0:j1].reshape(-1, 2)
            inside = ob._signed_distance(window) <= 0.0  # Q = 1[d(x) > 0], as in free_probability
            free[i0:i1, j0:j1][inside.reshape(i1 - i0, j1 - j0)] = 0.0
        return free.ravel()

    # -- serialisation -------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description; :meth:`from_dict` reads it back."""
        data: dict[str, Any] = {
            "bounds": [list(self.bounds[0]), list(self.bounds[1])],
            "softness": self.softness,
            "obstacles": [ob.to_dict() for ob in self.obstacles],
        }
        if self._grid_values is not None:
            data["free_grid"] = self._grid_values.tolist()
        return data

    @classmethod
    def from_dict(cls, data: Any) -> OccupancyMap:
        """Read the dictionary written by :meth:`to_dict`."""
        if not isinstance(data, dict):
            raise ValueError(f"an occupancy map must be a dict; got {type(data).__name__}")
        known = {"bounds", "softness", "obstacles", "free_grid"}
        unknown = set(data) - known
        if unknown:
            raise ValueError(
                f"unknown occupancy map keys {sorted(unknown)}; expected {sorted(known)}"
            )
        if "bounds" not in data:
            raise ValueError("an occupancy map needs 'bounds'")
        obstacles = data.get("obstacles", [])
        if not isinstance(obstacles, list | tuple):
            raise ValueError(f"occupancy map 'obstacles' must be a list; got {obstacles!r:.100}")
        if "free_grid" in data:
            if obstacles or data.get("softness", 0.0) != 0.0:
                raise ValueError(
                    "an occupancy map with a 'free_grid' has no 'obstacles' and softness 0; "
                    f"got {len(obstacles)} obstacle(s) and softness {data.get('softness')!r}"
                )
            return cls.from_grid(data["free_grid"], data["bounds"])
        return cls(
            obstacles=tuple(_obstacle(i, o) for i, o in enumerate(obstacles)),
            bounds=data["bounds"],
            softness=data.get("softness", 0.0),
        )

    def _grid_distance(self, X: np.ndarray) -> np.ndarray:
        key = ("grid_distance",)
        if key not in self._cache:
            P = self._grid_values
            (x0, y0), (x1, y1) = self.bounds
            ny, nx = P.shape
            sampling = ((y1 - y0) / ny, (x1 - x0) / nx)
            occupied = P < 0.5
            outside = ndimage.distance_transform_edt(~occupied, sampling=sampling)
            inside = ndimage.distance_transform_edt(occupied, sampling=sampling)
            sd = (
                np.where(occupied, -inside, outside) if occupied.any() else np.full(P.shape, np.inf)
            )
            xs = x0 + sampling[1] * (np.arange(nx) + 0.5)
            ys = y0 + sampling[0] * (np.arange(ny) + 0.5)
            self._cache[key] = RegularGridInterpolator(
                (ys, xs), sd, method="nearest", bounds_error=False, fill_value=None
            )
        return self._cache[key](X[:, ::-1])
