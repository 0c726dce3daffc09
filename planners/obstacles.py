"""Obstacles: the shapes of assumption A.3 and their vectorised signed distances.

The paper's obstacles are convex polygons, circles and ovals (assumption A.3); axis-aligned
rectangles are added as a convenience. Each shape gives the signed distance from points to
its surface, negative inside, zero on the surface and positive outside, in the units of the
workspace; :class:`~planners.occupancy.OccupancyMap` turns a set of them into the skewing
function Q(x).

Every shape is a frozen dataclass validated on construction, and ``to_dict`` /
:func:`obstacle_from_dict` read and write it as JSON-ready dictionaries.

Range. Every coordinate and length of a shape (centre, corners, vertices, radius,
semi-axes) has magnitude at most :data:`MAX_COORDINATE` metres, and an ellipse is at most
:data:`MAX_AXIS_RATIO` times longer than wide; larger values are refused. Within these
bounds the distances are free of overflow for every finite query point: polygons and
ellipses are evaluated in a frame centred on the shape and scaled by its size, and a point
farther than ``1e17`` sizes from the shape gets its distance to the shape's centre (the two
differ by less than the result's rounding; a distance beyond the float range is +inf).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from planners.validation import check_array, check_float, check_points

__all__ = [
    "MAX_AXIS_RATIO",
    "MAX_COORDINATE",
    "Circle",
    "Ellipse",
    "Obstacle",
    "Polygon",
    "Rectangle",
    "obstacle_from_dict",
]

#: The largest magnitude of an obstacle's coordinates and lengths, metres (far beyond any
#: workspace, even one in UTM coordinates, and far below the float range).
MAX_COORDINATE = 1e9
#: The largest ratio of an ellipse's semi-axes (a thinner ellipse is a segment on any grid:
#: use a Polygon).
MAX_AXIS_RATIO = 1e9
#: Beyond this many sizes from a shape's centre a point's signed distance is its distance to
#: the centre: the two differ by at most one size, below 1/20 of the result's last bit.
_FAR = 1e17


def _coordinates(value: Any, name: str, shape: tuple[int | None, ...], **kwargs: Any) -> np.ndarray:
    """Real coordinates of magnitude at most :data:`MAX_COORDINATE` (check_array's rules)."""
    arr = check_array(value, name, shape=shape, **kwargs)
    if arr.size and np.abs(arr).max() > MAX_COORDINATE:
        raise ValueError(
            f"{name} must have coordinates within ±{MAX_COORDINATE:g} m (MAX_COORDINATE); "
            f"got {np.abs(arr).max():g}"
        )
    return arr


def _length(value: Any, name: str) -> float:
    """A length > 0 and at most :data:`MAX_COORDINATE`."""
    length = check_float(value, name, low=0.0, low_open=True)
    if length > MAX_COORDINATE:
        raise ValueError(
            f"{name} must be at most {MAX_COORDINATE:g} m (MAX_COORDINATE); got {length:g}"
        )
    return length


def _with_far_field(X: np.ndarray, centre: np.ndarray, size: float, near) -> np.ndarray:
    """``near(X)`` for points within ``_FAR`` sizes of ``centre``, the distance to it beyond.

    Parameters
    ----------
    X : ndarray, shape (n, 2)
    centre : ndarray, shape (2,)
    size : float
        The shape's largest extent from ``centre``.
    near : callable
        The exact signed distance, ``(m, 2) -> (m,)``.
    """
    d = X - centre
    with np.errstate(over="ignore"):  # a distance beyond the float range is +inf
        r = np.hypot(d[:, 0], d[:, 1])
    far = r > _FAR * size
    if not far.any():
        return near(X)
    out = r
    if not far.all():
        out[~far] = near(X[~far])
    return out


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
        return self._signed_distance(check_points(X))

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
        center = _coordinates(self.center, "Circle.center", (2,))
        object.__setattr__(self, "center", tuple(center.tolist()))
        object.__setattr__(self, "radius", _length(self.radius, "Circle.radius"))

    def _signed_distance(self, X: np.ndarray) -> np.ndarray:
        with np.errstate(over="ignore"):  # a distance beyond the float range is +inf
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
        lo = tuple(_coordinates(self.lower, "Rectangle.lower", (2,)).tolist())
        hi = tuple(_coordinates(self.upper, "Rectangle.upper", (2,)).tolist())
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
        with np.errstate(over="ignore"):  # a distance beyond the float range is +inf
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
    _centre: np.ndarray = field(init=False, repr=False, compare=False)
    _size: float = field(init=False, repr=False, compare=False)
    _unit: np.ndarray = field(init=False, repr=False, compare=False)
    _normals: np.ndarray = field(init=False, repr=False, compare=False)
    _offsets: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        V = _coordinates(self.vertices, "Polygon.vertices", (None, 2), min_rows=3)
        # Shape checks and distances in the frame centred on the vertices' mean and scaled
        # by their largest distance from it: every quantity is O(1) whatever the polygon's
        # size, so nothing overflows or underflows.
        centre = V.mean(axis=0)
        size = float(np.max(np.hypot(*(V - centre).T)))
        if not size > 0.0:
            raise ValueError(f"Polygon.vertices must not all coincide; got {V.tolist()}")
        U = (V - centre) / size
        E = np.roll(U, -1, axis=0) - U
        cross = E[:, 0] * np.roll(E, -1, axis=0)[:, 1] - E[:, 1] * np.roll(E, -1, axis=0)[:, 0]
        scale = float(np.max(np.abs(E))) ** 2
        if np.all(cross < -1e-12 * scale):
            V, U = V[::-1].copy(), U[::-1].copy()
        elif not np.all(cross > 1e-12 * scale):
            # cross[i] is the turn at vertex i + 1; the offender turns against the majority.
            majority = 1.0 if cross.sum() >= 0 else -1.0
            vertex = (int(np.argmin(cross * majority)) + 1) % V.shape[0]
            raise ValueError(
                "Polygon.vertices must describe a strictly convex polygon in order; "
                f"the turn at vertex {vertex} breaks convexity: {V.tolist()}"
            )
        E = np.roll(U, -1, axis=0) - U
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
        object.__setattr__(self, "_centre", centre)
        object.__setattr__(self, "_size", size)
        object.__setattr__(self, "_unit", U)
        object.__setattr__(self, "_normals", normals)
        object.__setattr__(self, "_offsets", np.sum(normals * U, axis=1))

    def _signed_distance(self, X: np.ndarray) -> np.ndarray:
        return _with_far_field(X, self._centre, self._size, self._near_distance)

    def _near_distance(self, X: np.ndarray) -> np.ndarray:
        """The exact signed distance, in the polygon's unit frame and scaled back."""
        Y = (X - self._centre) / self._size
        U = self._unit
        # Inside a convex polygon the distance to the boundary is the largest edge-plane
        # distance (all negative); outside it is the distance to the nearest edge segment.
        plane = Y @ self._normals.T - self._offsets  # (n, m)
        inside = plane.max(axis=1)
        E = np.roll(U, -1, axis=0) - U  # (m, 2)
        rel = Y[:, None, :] - U[None, :, :]  # (n, m, 2)
        t = np.clip(np.sum(rel * E, axis=2) / np.sum(E * E, axis=1), 0.0, 1.0)
        seg = np.linalg.norm(rel - t[..., None] * E, axis=2).min(axis=1)
        return self._size * np.where(inside <= 0.0, inside, seg)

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
    The exact distance to an ellipse has no closed form. In the ellipse's frame, with
    semi-axes e0 >= e1 and the query y in the first quadrant, the closest boundary point is
    ``(r0 y0 / (s + r0), y1 / (s + 1))``, r0 = (e0 / e1)^2, where s solves
    ``(r0 z0 / (s + r0))^2 + (z1 / (s + 1))^2 = 1`` with z = (y0 / e0, y1 / e1); the left
    side decreases monotonically in s on (z1 - 1, ∞), so bisection finds the root. Points
    on an axis are closed-form. This is Eberly's robust algorithm ("Distance from a Point
    to an Ellipse, an Ellipsoid, or a Hyperellipsoid", Geometric Tools, 2013), written in
    the scaled variables z and u = s + 1 (bisected to full relative precision, since near
    the major axis u is as small as z1) so that nothing overflows, underflows or cancels.
    """

    center: tuple[float, float]
    semi_axes: tuple[float, float]
    angle: float = 0.0
    kind: ClassVar[str] = "ellipse"

    def __post_init__(self) -> None:
        center = _coordinates(self.center, "Ellipse.center", (2,))
        object.__setattr__(self, "center", tuple(center.tolist()))
        axes = check_array(self.semi_axes, "Ellipse.semi_axes", shape=(2,))
        a, b = (_length(v, f"Ellipse.semi_axes[{i}]") for i, v in enumerate(axes))
        if max(a, b) > MAX_AXIS_RATIO * min(a, b):
            raise ValueError(
                f"Ellipse.semi_axes must differ by a factor of at most {MAX_AXIS_RATIO:g} "
                f"(MAX_AXIS_RATIO; use a Polygon for a thinner shape); got {[a, b]}"
            )
        object.__setattr__(self, "semi_axes", (a, b))
        object.__setattr__(self, "angle", check_float(self.angle, "Ellipse.angle"))

    def _local(self, X: np.ndarray) -> tuple[np.ndarray, float, float]:
        """Points in the ellipse's frame, rotated so that the first semi-axis is the major."""
        a, b = self.semi_axes
        angle = self.angle if a >= b else self.angle + math.pi / 2
        c, s = math.cos(angle), math.sin(angle)
        d = X - np.asarray(self.center)
        local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)
        return local, max(a, b), min(a, b)

    def _signed_distance(self, X: np.ndarray) -> np.ndarray:
        size = max(self.semi_axes)
        return _with_far_field(X, np.asarray(self.center), size, self._near_distance)

    def _near_distance(self, X: np.ndarray) -> np.ndarray:
        local, e0, e1 = self._local(X)
        y0, y1 = np.abs(local[:, 0]), np.abs(local[:, 1])
        # A coordinate below 1e-290 of its axis is on the other axis (the distance moves by
        # less than that): the bisection below would divide by its subnormal ratio.
        y0 = np.where(y0 < 1e-290 * e0, 0.0, y0)
        y1 = np.where(y1 < 1e-290 * e1, 0.0, y1)
        z0, z1 = y0 / e0, y1 / e1
        g = z0 * z0 + z1 * z1 - 1.0
        # 1 - (e1/e0)^2 and (e0/e1)^2 - 1 from ratios (no underflow for tiny axes) and
        # without cancellation when e0 is close to e1 (e0 - e1 is exact then).
        d = (e0 - e1) / e0
        lens_width = d * (2.0 - d)
        r0m1 = lens_width / ((1.0 - d) * (1.0 - d))
        dist = np.empty_like(y0)
        # On the minor axis (y0 = 0): the closest point is the minor vertex.
        minor = (y0 == 0.0) & (y1 > 0.0)
        dist[minor] = np.abs(y1[minor] - e1)
        # On the major axis (y1 = 0): the major vertex, or a point above it between the foci.
        major = y1 == 0.0
        lens = major & (z0 < lens_width)
        xde0 = z0[lens] / lens_width
        dist[lens] = np.hypot(e0 * xde0 - y0[lens], e1 * np.sqrt(1.0 - xde0 * xde0))
        vertex = major & ~lens
        dist[vertex] = np.abs(y0[vertex] - e0)
        # Elsewhere: the root of the secular equation, by bisection on u = s + 1 > z1.
        general = (y0 > 0.0) & (y1 > 0.0)
        dist[general & (g == 0.0)] = 0.0
        root = general & (g != 0.0)
        if root.any():
            za, zb, ga = z0[root], z1[root], g[root]
            n0 = (1.0 + r0m1) * za  # r0 z0
            # F(u) = (n0 / (u + r0 - 1))^2 + (z1 / u)^2 - 1 decreases from +inf at u = z1; the
            # root is in (z1, 1] inside the ellipse and in (z1, |(n0, z1)|] outside.
            u0 = zb.copy()
            u1 = np.where(ga < 0.0, 1.0, np.hypot(n0, zb))
            for _ in range(2200):
                # Halve the interval, geometrically while it spans more than a factor of 4
                # (near the major axis u can be as small as z1, and is needed to full
                # relative precision there).
                u = np.where(u1 > 4.0 * u0, np.sqrt(u0) * np.sqrt(u1), 0.5 * (u0 + u1))
                with np.errstate(over="ignore"):
                    f = (n0 / (u + r0m1)) ** 2 + (zb / u) ** 2 - 1.0
                u0 = np.where(f > 0.0, u, u0)
                u1 = np.where(f < 0.0, u, u1)
                if np.all((u1 - u0 <= 2.3e-16 * u0) | (f == 0.0)):
                    break
            u = 0.5 * (u0 + u1)
            ya, yb = y0[root], y1[root]
            dist[root] = np.hypot(n0 * e0 / (u + r0m1) - ya, yb / u - yb)
        return np.where(g < 0.0, -dist, dist)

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
        raise ValueError(f"an obstacle must be a dict with a 'kind' key; got {data!r:.100}")
    kind = data["kind"]
    if not isinstance(kind, str) or kind not in _KINDS:
        raise ValueError(f"unknown obstacle kind {kind!r:.50}; expected one of {sorted(_KINDS)}")
    fields = {k: v for k, v in data.items() if k != "kind"}
    try:
        return _KINDS[kind](**fields)
    except TypeError as exc:
        raise ValueError(f"bad fields for a {kind} obstacle: {sorted(fields)} ({exc})") from exc
