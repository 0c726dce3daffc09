"""Obstacles, the skewing function Q(x) and the quadrature grid over the workspace.

The paper's BRF-SN distribution skews a Gaussian by Q(x) = P(Y(x) = 0 | x), the
probability that a location x is free of obstacles (Definition 2). This module describes
obstacles geometrically (assumption A.3: convex polygons, circles and ovals, plus
axis-aligned rectangles), gives each a vectorised signed distance, and turns a set of them
into an :class:`OccupancyMap` whose :meth:`OccupancyMap.free_probability` is Q.

Integrals over the workspace are sums over an even grid of cell centres times the cell
area (the paper's auxiliary samples D_A); :meth:`OccupancyMap.quadrature` builds and caches
that grid.

Signed distances are negative inside an obstacle, zero on its surface and positive
outside, in the units of the workspace.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from scipy import ndimage
from scipy.interpolate import RegularGridInterpolator
from scipy.special import expit

__all__ = [
    "Circle",
    "Ellipse",
    "Obstacle",
    "OccupancyMap",
    "Polygon",
    "Quadrature",
    "Rectangle",
    "as_points",
    "obstacle_from_dict",
]


def as_points(X: Any, name: str = "X") -> np.ndarray:
    """Validate and return an array of 2-D points.

    Parameters
    ----------
    X : array-like, shape (n, 2) or (2,)
        Points. A single point of shape (2,) is promoted to shape (1, 2).
    name : str
        The name used in error messages.

    Returns
    -------
    ndarray of float64, shape (n, 2)

    Raises
    ------
    ValueError
        If X is not numeric, not of shape (n, 2), or holds NaN or infinite values.
    """
    try:
        arr = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array of shape (n, 2); got {X!r}") from exc
    if arr.ndim == 1 and arr.shape[0] == 2:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2); got shape {arr.shape}")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        rows = np.flatnonzero(bad)
        raise ValueError(
            f"{name} holds {rows.size} non-finite row(s) (NaN or inf), first at row(s) "
            f"{rows[:5].tolist()}: {arr[rows[0]].tolist()}"
        )
    return arr


def _vector(value: Any, name: str, size: int = 2) -> tuple[float, ...]:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be {size} finite numbers; got {value!r}") from exc
    if arr.shape != (size,) or not np.isfinite(arr).all():
        raise ValueError(f"{name} must be {size} finite numbers; got {value!r}")
    return tuple(float(v) for v in arr)


def _positive(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a positive number; got {value!r}") from exc
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number; got {value!r}")
    return v


class Obstacle:
    """Base class of obstacle shapes: a closed region with a signed distance."""

    kind: ClassVar[str] = ""

    def signed_distance(self, X: Any) -> np.ndarray:
        """Signed distance from each point to the obstacle's surface.

        Parameters
        ----------
        X : array-like, shape (n, 2)

        Returns
        -------
        ndarray, shape (n,)
            Negative inside, zero on the surface, positive outside.
        """
        return self._signed_distance(as_points(X))

    def contains(self, X: Any) -> np.ndarray:
        """Whether each point lies inside or on the obstacle, shape (n,) of bool."""
        return self.signed_distance(X) <= 0.0

    def bounding_box(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Axis-aligned box ((x_min, y_min), (x_max, y_max)) enclosing the obstacle."""
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description; :func:`obstacle_from_dict` reads it back."""
        raise NotImplementedError

    def _signed_distance(self, X: np.ndarray) -> np.ndarray:
        raise NotImplementedError


@dataclass(frozen=True)
class Circle(Obstacle):
    """A disc: ``|x - center| <= radius``.

    Parameters
    ----------
    center : (2,) sequence of float
    radius : float, > 0
    """

    center: tuple[float, float]
    radius: float
    kind: ClassVar[str] = "circle"

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vector(self.center, "Circle.center"))
        object.__setattr__(self, "radius", _positive(self.radius, "Circle.radius"))

    def _signed_distance(self, X: np.ndarray) -> np.ndarray:
        return np.hypot(X[:, 0] - self.center[0], X[:, 1] - self.center[1]) - self.radius

    def bounding_box(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Axis-aligned box ((x_min, y_min), (x_max, y_max)) enclosing the disc."""
        (cx, cy), r = self.center, self.radius
        return (cx - r, cy - r), (cx + r, cy + r)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description."""
        return {"kind": self.kind, "center": list(self.center), "radius": self.radius}


@dataclass(frozen=True)
class Rectangle(Obstacle):
    """An axis-aligned rectangle ``lower <= x <= upper``.

    Parameters
    ----------
    lower, upper : (2,) sequence of float
        Opposite corners, with ``lower < upper`` in both coordinates.
    """

    lower: tuple[float, float]
    upper: tuple[float, float]
    kind: ClassVar[str] = "rectangle"

    def __post_init__(self) -> None:
        lo = _vector(self.lower, "Rectangle.lower")
        hi = _vector(self.upper, "Rectangle.upper")
        if not (lo[0] < hi[0] and lo[1] < hi[1]):
            raise ValueError(
                f"Rectangle.lower must be below Rectangle.upper in both coordinates; "
                f"got lower={lo}, upper={hi}"
            )
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)

    def _signed_distance(self, X: np.ndarray) -> np.ndarray:
        lo, hi = np.asarray(self.lower), np.asarray(self.upper)
        centre, half = (lo + hi) / 2.0, (hi - lo) / 2.0
        d = np.abs(X - centre) - half
        outside = np.hypot(np.maximum(d[:, 0], 0.0), np.maximum(d[:, 1], 0.0))
        inside = np.minimum(np.maximum(d[:, 0], d[:, 1]), 0.0)
        return outside + inside

    def bounding_box(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The rectangle itself."""
        return self.lower, self.upper

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description."""
        return {"kind": self.kind, "lower": list(self.lower), "upper": list(self.upper)}


@dataclass(frozen=True)
class Polygon(Obstacle):
    """A convex polygon given by its vertices in order (either orientation).

    Parameters
    ----------
    vertices : array-like, shape (m, 2), m >= 3
        The corners in order around the boundary. The polygon must be strictly convex
        (no three consecutive vertices on a line) and simple.
    """

    vertices: tuple[tuple[float, float], ...]
    kind: ClassVar[str] = "polygon"
    _normals: np.ndarray = field(init=False, repr=False, compare=False)
    _offsets: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        try:
            V = np.asarray(self.vertices, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"Polygon.vertices must be an (m, 2) array; got {self.vertices!r}"
            ) from exc
        if V.ndim != 2 or V.shape[1] != 2 or V.shape[0] < 3 or not np.isfinite(V).all():
            raise ValueError(
                f"Polygon.vertices must be at least 3 finite points of shape (m, 2); "
                f"got shape {V.shape}"
            )
        E = np.roll(V, -1, axis=0) - V
        cross = E[:, 0] * np.roll(E, -1, axis=0)[:, 1] - E[:, 1] * np.roll(E, -1, axis=0)[:, 0]
        scale = float(np.max(np.abs(E))) ** 2
        if np.all(cross < -1e-12 * scale):
            V, E = V[::-1].copy(), None
        elif not np.all(cross > 1e-12 * scale):
            # cross[i] is the turn at vertex i + 1; the offender turns against the majority.
            majority = 1.0 if cross.sum() >= 0 else -1.0
            vertex = (int(np.argmin(cross * majority)) + 1) % V.shape[0]
            raise ValueError(
                "Polygon.vertices must describe a strictly convex polygon in order; "
                f"the turn at vertex {vertex} breaks convexity: {V.tolist()}"
            )
        E = np.roll(V, -1, axis=0) - V
        # The turns all share a sign but the boundary may still wind twice (a pentagram).
        total_turn = np.sum(
            np.arctan2(
                E[:, 0] * np.roll(E, -1, axis=0)[:, 1] - E[:, 1] * np.roll(E, -1, axis=0)[:, 0],
                np.sum(E * np.roll(E, -1, axis=0), axis=1),
            )
        )
        if not math.isclose(total_turn, 2 * math.pi, rel_tol=1e-6):
            raise ValueError(f"Polygon.vertices wind around more than once: {V.tolist()}")
        normals = np.stack([E[:, 1], -E[:, 0]], axis=1)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        object.__setattr__(self, "vertices", tuple((float(x), float(y)) for x, y in V))
        object.__setattr__(self, "_normals", normals)
        object.__setattr__(self, "_offsets", np.sum(normals * V, axis=1))

    def _signed_distance(self, X: np.ndarray) -> np.ndarray:
        V = np.asarray(self.vertices)
        # Inside a convex polygon the distance to the boundary is the largest edge-plane
        # distance (all negative); outside it is the distance to the nearest edge segment.
        plane = X @ self._normals.T - self._offsets  # (n, m)
        inside = plane.max(axis=1)
        E = np.roll(V, -1, axis=0) - V  # (m, 2)
        rel = X[:, None, :] - V[None, :, :]  # (n, m, 2)
        t = np.clip(np.sum(rel * E, axis=2) / np.sum(E * E, axis=1), 0.0, 1.0)
        seg = np.linalg.norm(rel - t[..., None] * E, axis=2).min(axis=1)
        return np.where(inside <= 0.0, inside, seg)

    def bounding_box(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Axis-aligned box ((x_min, y_min), (x_max, y_max)) enclosing the polygon."""
        V = np.asarray(self.vertices)
        lo, hi = V.min(axis=0), V.max(axis=0)
        return (float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1]))

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description."""
        return {"kind": self.kind, "vertices": [list(v) for v in self.vertices]}


@dataclass(frozen=True)
class Ellipse(Obstacle):
    """An ellipse (the paper's "oval"), rotated by ``angle`` radians about its centre.

    Parameters
    ----------
    center : (2,) sequence of float
    semi_axes : (2,) sequence of float, > 0
        Semi-axis lengths (a, b) along the ellipse's own x and y axes.
    angle : float
        Counter-clockwise rotation of the ellipse's x axis from the workspace's, radians.

    Notes
    -----
    The exact distance to an ellipse has no closed form. The closest boundary point of
    y (in the ellipse's frame, axes sorted so that a >= b) is
    ``(a^2 y0 / (t + a^2), b^2 y1 / (t + b^2))`` where t > -b^2 solves
    ``(a y0 / (t + a^2))^2 + (b y1 / (t + b^2))^2 = 1``; the left side decreases
    monotonically in t, so bisection finds the root to machine precision (Eberly,
    "Distance from a point to an ellipse", 2013).
    """

    center: tuple[float, float]
    semi_axes: tuple[float, float]
    angle: float = 0.0
    kind: ClassVar[str] = "ellipse"

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vector(self.center, "Ellipse.center"))
        a, b = _vector(self.semi_axes, "Ellipse.semi_axes")
        _positive(a, "Ellipse.semi_axes[0]")
        _positive(b, "Ellipse.semi_axes[1]")
        object.__setattr__(self, "semi_axes", (a, b))
        try:
            angle = float(self.angle)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"Ellipse.angle must be a finite number; got {self.angle!r}") from exc
        if not math.isfinite(angle):
            raise ValueError(f"Ellipse.angle must be a finite number; got {self.angle!r}")
        object.__setattr__(self, "angle", angle)

    def _local(self, X: np.ndarray) -> tuple[np.ndarray, float, float]:
        """Points in the ellipse's frame, rotated so that the first semi-axis is the major."""
        a, b = self.semi_axes
        angle = self.angle if a >= b else self.angle + math.pi / 2
        c, s = math.cos(angle), math.sin(angle)
        d = X - np.asarray(self.center)
        local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)
        return local, max(a, b), min(a, b)

    def _signed_distance(self, X: np.ndarray) -> np.ndarray:
        local, a, b = self._local(X)
        y0, y1 = np.abs(local[:, 0]), np.abs(local[:, 1])
        # On the minor axis (y1 = 0) the closest point is degenerate; nudging y1 by a
        # relative 1e-12 keeps the root bracketed and changes the distance by ~1e-12.
        y1 = np.maximum(y1, 1e-12 * a)
        lo = np.full_like(y0, -b * b)
        hi = a * np.hypot(y0, y1) + 1e-300
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            f = (a * y0 / (mid + a * a)) ** 2 + (b * y1 / (mid + b * b)) ** 2 - 1.0
            above = f > 0.0
            lo = np.where(above, mid, lo)
            hi = np.where(above, hi, mid)
            if np.all(hi - lo <= 4e-16 * (np.abs(hi) + b * b)):
                break
        t = 0.5 * (lo + hi)
        px = a * a * y0 / (t + a * a)
        py = b * b * y1 / (t + b * b)
        dist = np.hypot(y0 - px, y1 - py)
        inside = (y0 / a) ** 2 + (y1 / b) ** 2 < 1.0
        return np.where(inside, -dist, dist)

    def bounding_box(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Axis-aligned box ((x_min, y_min), (x_max, y_max)) enclosing the ellipse."""
        a, b = self.semi_axes
        c, s = math.cos(self.angle), math.sin(self.angle)
        hx, hy = math.hypot(a * c, b * s), math.hypot(a * s, b * c)
        cx, cy = self.center
        return (cx - hx, cy - hy), (cx + hx, cy + hy)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description."""
        return {
            "kind": self.kind,
            "center": list(self.center),
            "semi_axes": list(self.semi_axes),
            "angle": self.angle,
        }


_KINDS: dict[str, type[Obstacle]] = {cls.kind: cls for cls in (Circle, Rectangle, Polygon, Ellipse)}


def obstacle_from_dict(data: Any) -> Obstacle:
    """Build an obstacle from the dictionary written by its ``to_dict``.

    Raises
    ------
    ValueError
        If the dictionary names an unknown kind or has missing or unknown fields.
    """
    if not isinstance(data, dict) or "kind" not in data:
        raise ValueError(f"an obstacle must be a dict with a 'kind' key; got {data!r}")
    kind = data["kind"]
    if not isinstance(kind, str) or kind not in _KINDS:
        raise ValueError(f"unknown obstacle kind {kind!r}; expected one of {sorted(_KINDS)}")
    fields = {k: v for k, v in data.items() if k != "kind"}
    try:
        return _KINDS[kind](**fields)
    except TypeError as exc:
        raise ValueError(f"bad fields for a {kind} obstacle: {sorted(fields)} ({exc})") from exc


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


def _bounds(value: Any, name: str = "OccupancyMap.bounds") -> Bounds:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be ((x_min, y_min), (x_max, y_max)); got {value!r}") from exc
    if arr.shape != (2, 2) or not np.isfinite(arr).all():
        raise ValueError(f"{name} must be ((x_min, y_min), (x_max, y_max)); got {value!r}")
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
        obstacles = tuple(self.obstacles)
        for i, ob in enumerate(obstacles):
            if not isinstance(ob, Obstacle):
                raise ValueError(
                    f"OccupancyMap.obstacles[{i}] must be a Circle, Rectangle, Polygon or "
                    f"Ellipse; got {ob!r}"
                )
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "bounds", _bounds(self.bounds))
        try:
            softness = float(self.softness)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"OccupancyMap.softness must be a number >= 0; got {self.softness!r}"
            ) from exc
        if not (math.isfinite(softness) and softness >= 0):
            raise ValueError(f"OccupancyMap.softness must be a number >= 0; got {self.softness!r}")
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
        try:
            P = np.asarray(probabilities, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"probabilities must be a numeric (ny, nx) array; got {exc}") from exc
        if P.ndim != 2 or min(P.shape) < 2:
            raise ValueError(
                f"probabilities must have shape (ny, nx) with ny, nx >= 2; got {P.shape}"
            )
        if not np.isfinite(P).all() or P.min() < 0 or P.max() > 1:
            raise ValueError(
                f"probabilities must be finite and in [0, 1]; got range "
                f"[{np.nanmin(P)}, {np.nanmax(P)}] with {int((~np.isfinite(P)).sum())} non-finite"
            )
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
        X = as_points(X)
        (x0, y0), (x1, y1) = self.bounds
        return (X[:, 0] >= x0) & (X[:, 0] <= x1) & (X[:, 1] >= y0) & (X[:, 1] <= y1)

    def signed_distance(self, X: Any) -> np.ndarray:
        """Signed distance to the nearest obstacle, shape (n,); +inf with no obstacles.

        For a union of obstacles the minimum of their signed distances is exact outside
        them and a bound inside. Workspace walls are not obstacles here. For a map made by
        :meth:`from_grid` the distance comes from a Euclidean distance transform of the
        cells with Q < 1/2 and is accurate to a cell.
        """
        X = as_points(X)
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
        X = as_points(X)
        inside = self.in_bounds(X)
        if self._grid is not None:
            q = np.clip(self._grid(X[:, ::-1]), 0.0, 1.0)
        elif self.softness == 0.0:
            q = (self.signed_distance(X) > 0.0).astype(np.float64)
        else:
            q = expit(self.signed_distance(X) / self.softness)
        return np.where(inside, q, 0.0)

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
        resolution = _positive(resolution, "resolution")
        key = ("quadrature", resolution)
        if key not in self._cache:
            (x0, y0), (x1, y1) = self.bounds
            nx = max(2, math.ceil((x1 - x0) / resolution - 1e-9))
            ny = max(2, math.ceil((y1 - y0) / resolution - 1e-9))
            if nx * ny > 20_000_000:
                raise ValueError(
                    f"resolution={resolution} gives a {nx} x {ny} grid over {self.bounds}; "
                    "choose a coarser resolution"
                )
            dx, dy = (x1 - x0) / nx, (y1 - y0) / ny
            xs = x0 + dx * (np.arange(nx) + 0.5)
            ys = y0 + dy * (np.arange(ny) + 0.5)
            gx, gy = np.meshgrid(xs, ys)
            points = np.stack([gx.ravel(), gy.ravel()], axis=1)
            free = self.free_probability(points)
            points.setflags(write=False)
            free.setflags(write=False)
            self._cache[key] = Quadrature(points, free, (ny, nx), (dx, dy))
        return self._cache[key]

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
        if "free_grid" in data:
            return cls.from_grid(data["free_grid"], data["bounds"])
        obstacles = data.get("obstacles", [])
        if not isinstance(obstacles, Sequence):
            raise ValueError(f"'obstacles' must be a list; got {obstacles!r}")
        return cls(
            obstacles=tuple(obstacle_from_dict(o) for o in obstacles),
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
