"""Obstacle shapes, against independent geometric computations.

Distances are compared with the distance to a densely sampled boundary (a k-d tree query),
and inside/outside with matplotlib's point-in-path test or the shape's inequality.
"""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.path import Path
from scipy.spatial import cKDTree

from planners import Circle, Ellipse, Polygon, Rectangle
from planners.obstacles import obstacle_from_dict


def _boundary(ob, n=200_001):
    """Densely sampled boundary of an obstacle, shape (n, 2), and an inside test."""
    t = np.linspace(0.0, 2 * np.pi, n)
    if isinstance(ob, Circle):
        pts = np.asarray(ob.center) + ob.radius * np.stack([np.cos(t), np.sin(t)], 1)
        return pts, lambda X: np.hypot(*(X - ob.center).T) < ob.radius
    if isinstance(ob, Ellipse):
        a, b = ob.semi_axes
        c, s = math.cos(ob.angle), math.sin(ob.angle)
        local = np.stack([a * np.cos(t), b * np.sin(t)], 1)
        pts = np.asarray(ob.center) + local @ np.array([[c, s], [-s, c]])

        def inside(X):
            d = X - ob.center
            u, v = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
            return (u / a) ** 2 + (v / b) ** 2 < 1

        return pts, inside
    if isinstance(ob, Rectangle):
        (x0, y0), (x1, y1) = ob.lower, ob.upper
        V = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    else:
        V = np.asarray(ob.vertices)
    E = np.roll(V, -1, axis=0) - V
    per_edge = n // len(V)
    s = np.linspace(0, 1, per_edge, endpoint=False)
    pts = (V[:, None, :] + s[None, :, None] * E[:, None, :]).reshape(-1, 2)
    path = Path(V)
    return pts, lambda X: path.contains_points(X)


SHAPES = [
    Circle((1.0, 2.0), 0.7),
    Rectangle((0.0, 0.0), (2.0, 1.0)),
    Polygon([(0, 0), (3, 0.5), (2, 2), (0.2, 1.5)]),
    Polygon([(0, 0), (0.2, 1.5), (2, 2), (3, 0.5)]),  # clockwise: reoriented
    Ellipse((0.5, -0.5), (2.0, 0.6), 0.4),
    Ellipse((0.0, 0.0), (0.5, 1.5), -1.1),  # major axis along the second semi-axis
]


@pytest.mark.parametrize("ob", SHAPES, ids=lambda o: type(o).__name__)
def test_signed_distance_matches_dense_boundary(ob):
    rng = np.random.default_rng(0)
    (x0, y0), (x1, y1) = ob.bounding_box()
    X = rng.uniform([x0 - 1, y0 - 1], [x1 + 1, y1 + 1], size=(2000, 2))
    pts, inside = _boundary(ob)
    dist, _ = cKDTree(pts).query(X)
    expected = np.where(inside(X), -dist, dist)
    got = ob.signed_distance(X)
    # The dense boundary is a polyline; its distance errs by at most ~spacing^2 / radius.
    np.testing.assert_allclose(got, expected, atol=2e-4)


@pytest.mark.parametrize("ob", SHAPES, ids=lambda o: type(o).__name__)
def test_json_round_trip(ob):
    again = obstacle_from_dict(json.loads(json.dumps(ob.to_dict())))
    assert again == ob


def test_bounding_box_contains_shape():
    for ob in SHAPES:
        pts, _ = _boundary(ob, n=4001)
        (x0, y0), (x1, y1) = ob.bounding_box()
        assert pts[:, 0].min() >= x0 - 1e-9 and pts[:, 0].max() <= x1 + 1e-9
        assert pts[:, 1].min() >= y0 - 1e-9 and pts[:, 1].max() <= y1 + 1e-9


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: Circle((0, 0), -1), "Circle.radius"),
        (lambda: Circle((0, 0), True), "Circle.radius"),  # a bool is not a number
        (lambda: Circle((0, np.nan), 1), "Circle.center"),
        (lambda: Circle((0, "1"), 1), "Circle.center"),
        (lambda: Circle((0, 0, 0), 1), "Circle.center"),
        (lambda: Rectangle((1, 0), (0, 1)), "Rectangle.lower"),
        (lambda: Rectangle((0, 0), (True, 1)), "Rectangle.upper"),
        (lambda: Polygon([(0, 0), (1, 1)]), "Polygon.vertices"),
        (lambda: Polygon([(0, 0), (2, 0), (1, 0.2), (1, 2)]), "convex"),
        (lambda: Polygon([(0, 0), (2, 0), (0, 2), (2, 2)]), "convex"),
        (lambda: Ellipse((0, 0), (1, 0), 0.0), r"semi_axes\[1\]"),
        (lambda: Ellipse((0, 0), (1, 1), "north"), "Ellipse.angle"),
        (lambda: Ellipse((0, 0), (1, 1), False), "Ellipse.angle"),
        (lambda: obstacle_from_dict({"kind": "blob"}), "unknown obstacle kind"),
        (lambda: obstacle_from_dict({"kind": "circle", "centre": [0, 0]}), "bad fields"),
        (lambda: Circle((0, 0), 1).signed_distance([[0, 0], [np.inf, 1]]), "non-finite"),
        (lambda: Circle((0, 0), 1).signed_distance(np.zeros((3, 3))), r"\(n, 2\)"),
        (lambda: Circle((0, 0), 1).signed_distance("abc"), "real numbers"),
    ],
)
def test_bad_input_names_the_field(make, match):
    with pytest.raises(ValueError, match=match):
        make()


_coord = st.floats(-5, 5, allow_nan=False)
_size = st.floats(0.1, 3, allow_nan=False)
_shapes = st.one_of(
    st.builds(Circle, st.tuples(_coord, _coord), _size),
    st.builds(
        lambda c, w, h: Rectangle(c, (c[0] + w, c[1] + h)), st.tuples(_coord, _coord), _size, _size
    ),
    st.builds(Ellipse, st.tuples(_coord, _coord), st.tuples(_size, _size), st.floats(-3, 3)),
    st.builds(
        lambda c, r, k, phase: Polygon(
            [
                (
                    c[0] + r * math.cos(phase + 2 * math.pi * j / k),
                    c[1] + r * math.sin(phase + 2 * math.pi * j / k),
                )
                for j in range(k)
            ]
        ),
        st.tuples(_coord, _coord),
        _size,
        st.integers(3, 8),
        st.floats(0, 6),
    ),
)


@settings(max_examples=40, deadline=None)
@given(ob=_shapes, seed=st.integers(0, 2**32 - 1))
def test_property_signed_distance_is_1_lipschitz_and_sign_matches_inside(ob, seed):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-9, 9, size=(300, 2))
    Y = X + rng.normal(scale=0.3, size=X.shape)
    dX, dY = ob.signed_distance(X), ob.signed_distance(Y)
    assert np.all(np.abs(dX - dY) <= np.linalg.norm(X - Y, axis=1) + 1e-9)
    _, inside = _boundary(ob, n=20_001)
    clear = np.abs(dX) > 1e-6
    np.testing.assert_array_equal((dX < 0)[clear], inside(X)[clear])


@pytest.mark.parametrize(
    "vertices",
    [
        [(0, 0), (2, 0), (1, 0.2), (1, 2)],  # counter-clockwise, reflex at vertex 2
        [(0, 0), (1, 2), (1, 0.2), (2, 0)],  # clockwise, reflex at vertex 2
        [(1, 0.2), (1, 2), (0, 0), (2, 0)],  # reflex at vertex 0
    ],
)
def test_non_convex_polygon_names_the_reflex_vertex(vertices):
    with pytest.raises(ValueError, match=r"the turn at vertex (\d+)") as info:
        Polygon(vertices)
    reflex = next(i for i, v in enumerate(vertices) if tuple(v) == (1, 0.2))
    assert f"the turn at vertex {reflex} " in str(info.value)


def _ellipse_distance_by_search(ob, X):
    """Signed distance to an ellipse in 40-digit arithmetic (mpmath), independently.

    The closest point E(t) = (a cos t, b sin t) (in the ellipse's frame) makes
    d/dt |E(t) - p|^2 vanish: roots found by mpmath from the four vertices and the best of
    a dense sample of t, the nearest kept.
    """
    import mpmath

    mpmath.mp.dps = 40
    a, b = (mpmath.mpf(v) for v in ob.semi_axes)
    c, s = mpmath.cos(ob.angle), mpmath.sin(ob.angle)
    ts = np.linspace(0.0, 2 * np.pi, 4001)
    out = []
    for x, y in np.asarray(X, dtype=float):
        dx, dy = mpmath.mpf(x) - ob.center[0], mpmath.mpf(y) - ob.center[1]
        p, q = c * dx + s * dy, -s * dx + c * dy

        def sq(t, p=p, q=q):
            return (a * mpmath.cos(t) - p) ** 2 + (b * mpmath.sin(t) - q) ** 2

        def slope(t, p=p, q=q):
            return -(a * mpmath.cos(t) - p) * a * mpmath.sin(t) + (
                b * mpmath.sin(t) - q
            ) * b * mpmath.cos(t)

        dense = np.hypot(float(a) * np.cos(ts) - float(p), float(b) * np.sin(ts) - float(q))
        starts = [0.0, np.pi / 2, np.pi, 3 * np.pi / 2, ts[np.argmin(dense)]]
        best = min(sq(t) for t in starts)
        for t0 in starts:
            try:
                best = min(best, sq(mpmath.findroot(slope, mpmath.mpf(t0))))
            except (ValueError, ZeroDivisionError):  # no convergence from this start
                pass
        inside = (p / a) ** 2 + (q / b) ** 2 < 1
        out.append(float(-mpmath.sqrt(best) if inside else mpmath.sqrt(best)))
    return np.array(out)


@pytest.mark.parametrize(
    "ob",
    [
        Ellipse((0.0, 0.0), (1.0, 1e-9)),  # a needle: the old minor-axis nudge flipped signs
        Ellipse((3.0, -1.0), (1e-6, 2.0), 0.7),
        Ellipse((0.0, 0.0), (1e6, 1.0)),
        Ellipse((1.0, 1.0), (1.0, 1.0)),  # a circle
        Ellipse((1.0, 1.1e-152), (6.0, 1.0)),  # points a hair off the major axis
    ],
)
def test_extreme_ellipses_match_a_search_over_the_boundary(ob):
    a, b = ob.semi_axes
    big, small = max(a, b), min(a, b)
    rng = np.random.default_rng(1)
    X = np.asarray(ob.center) + np.concatenate(
        [
            rng.normal(size=(20, 2)) * big,
            rng.normal(size=(20, 2)) * small,  # near the centre, inside a thin one
            [[0.0, 0.0], [0.5 * a, 0.0], [0.0, 0.5 * b], [0.0, 2 * b], [2 * a, 0.0]],
        ]
    )
    expected = _ellipse_distance_by_search(ob, X)
    got = ob.signed_distance(X)
    assert np.isfinite(got).all()
    np.testing.assert_allclose(got, expected, rtol=1e-7, atol=1e-9 * small)


@pytest.mark.parametrize(
    "make",
    [
        lambda: Circle((1e10, 0.0), 1.0),
        lambda: Circle((0.0, 0.0), 1e300),
        lambda: Rectangle((-1e308, 0.0), (1.0, 1.0)),
        lambda: Polygon([(0, 0), (1e300, 0), (0, 1e300)]),
        lambda: Ellipse((0.0, 0.0), (1e12, 1.0)),
        lambda: Ellipse((0.0, 0.0), (1.0, 1e-10)),  # thinner than MAX_AXIS_RATIO
    ],
)
def test_coordinates_beyond_the_documented_range_are_refused(make):
    with pytest.raises(ValueError, match=r"MAX_COORDINATE|MAX_AXIS_RATIO"):
        make()


@pytest.mark.parametrize(
    "ob",
    [
        Polygon([(0, 0), (1e9, 0), (0, 1e9)]),
        Polygon([(0, 0), (1e-200, 0), (0, 1e-200)]),
        Ellipse((1e9, -1e9), (1e9, 2.0), 0.3),
        Ellipse((0.0, 0.0), (1e-200, 1e-201)),
    ],
)
def test_far_and_huge_query_points_give_no_nan_or_overflow(ob):
    # RuntimeWarnings from planners are errors (pyproject.toml), so an overflow fails here.
    X = np.array([[1e30, -1e30], [1e300, 1e300], [1.7e308, -1.7e308], [-1e-300, 5e-301]])
    d = ob.signed_distance(X)
    assert not np.isnan(d).any()
    centre = np.mean(np.asarray(ob.bounding_box()), axis=0)
    with np.errstate(over="ignore"):
        far = np.hypot(*(X - centre).T)
    # Beyond 1e17 sizes the distance is the distance to the centre, to rounding.
    for i in range(3):
        assert d[i] == pytest.approx(far[i], rel=1e-15)
    assert d[3] == pytest.approx(ob.signed_distance(X[3:])[0])


@settings(max_examples=25, deadline=None)
@given(
    axes=st.tuples(st.floats(1e-3, 1e3), st.floats(1e-3, 1e3)),
    angle=st.floats(-4, 4),
    offsets=st.lists(
        st.tuples(st.floats(-3, 3), st.sampled_from([0.0, 1e-300, 1e-150, 1e-9, 0.3, -2.0])),
        min_size=1,
        max_size=4,
    ),
)
def test_property_ellipse_distance_matches_a_40_digit_search(axes, angle, offsets):
    ob = Ellipse((0.5, -0.25), axes, angle)
    scale = max(axes)
    c, s = math.cos(angle), math.sin(angle)
    # Points given in the ellipse's frame (some on or a hair off its axes), in units of a.
    local = np.array(offsets) * scale
    X = np.asarray(ob.center) + local @ np.array([[c, s], [-s, c]])
    np.testing.assert_allclose(
        ob.signed_distance(X), _ellipse_distance_by_search(ob, X), rtol=1e-7, atol=1e-9 * scale
    )
