"""Obstacles: the shapes of assumption A.3 and their vectorised signed distances.

The paper's obstacles are convex polygons, circles and ovals (assumption A.3); axis-aligned
rectangles are added as a convenience. Each shape gives the signed distance from points to
its surface, negative inside, zero on the surface and positive outside, in the units of the
workspace; :class:`~planners.occupancy.OccupancyMap` turns a set of them into the skewing
function Q(x).

Every shape is a frozen dataclass validated on construction, and ``to_dict`` /
:func:`obstacle_from_dict` read and write it as JSON-ready dictionaries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from planners.validation import check_array, check_float, check_points

__all__ = ["Circle", "Ellipse", "Obstacle", "Polygon", "Rectangle", "obstacle_from_dict"]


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
        center = check_array(self.center, "Circle.center", shape=(2,))
        object.__setattr__(self, "center", tuple(center.tolist()))
        radius = check_float(self.radius, "Circle.radius", low=0.0, low_open=True)
        object.__setattr__(self, "radius", radius)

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
        lo = tuple(check_array(self.lower, "Rectangle.lower", shape=(2,)).tolist())
        hi = tuple(check_array(self.upper, "Rectangle.upper", shape=(2,)).tolist())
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
        V = check_array(self.vertices, "Polygon.vertices", shape=(None, 2), min_rows=3)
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
        center = check_array(self.center, "Ellipse.center", shape=(2,))
        object.__setattr__(self, "center", tuple(center.tolist()))
        axes = check_array(self.semi_axes, "Ellipse.semi_axes", shape=(2,))
        a, b = (
            check_float(v, f"Ellipse.semi_axes[{i}]", low=0.0, low_open=True)
            for i, v in enumerate(axes)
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
