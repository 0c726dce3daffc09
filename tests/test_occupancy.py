"""The skewing function Q(x) and the quadrature grid, against closed forms."""

import json
import math

import numpy as np
import pytest

from planners import Circle, Ellipse, OccupancyMap, Polygon, Rectangle


def test_binary_skewing_function():
    occ = OccupancyMap([Circle((5, 5), 1.0), Rectangle((7, 0), (8, 3))], ((0, 0), (10, 10)))
    X = np.array([[5, 5], [5, 6.5], [7.5, 1], [9, 9], [-1, 5], [5, 10.5]])
    np.testing.assert_array_equal(occ.free_probability(X), [0, 1, 0, 1, 0, 0])
    np.testing.assert_array_equal(occ.is_free(X), [False, True, False, True, False, False])


def test_soft_skewing_function_is_logistic_of_distance():
    occ = OccupancyMap([Circle((0, 0), 1.0)], ((-5, -5), (5, 5)), softness=0.2)
    r = np.linspace(0, 4, 41)
    X = np.stack([r, np.zeros_like(r)], 1)
    expected = 1.0 / (1.0 + np.exp(-(r - 1.0) / 0.2))
    np.testing.assert_allclose(occ.free_probability(X), expected, rtol=1e-12)


def test_quadrature_integrates_free_area():
    # Free area = box minus disc: exact value known in closed form.
    occ = OccupancyMap([Circle((5, 5), 2.0)], ((0, 0), (10, 8)))
    q = occ.quadrature(0.02)
    assert q.shape == (400, 500)
    assert q.points.shape == (400 * 500, 2)
    np.testing.assert_allclose(q.integrate(q.free), 80 - math.pi * 4, rtol=1e-3)
    assert occ.quadrature(0.02) is q  # cached


def test_from_grid_reproduces_grid_and_interpolates():
    occ = OccupancyMap([Circle((5, 5), 2.0)], ((0, 0), (10, 10)), softness=0.5)
    q = occ.quadrature(0.1)
    grid = OccupancyMap.from_grid(q.free.reshape(q.shape), occ.bounds)
    np.testing.assert_allclose(grid.free_probability(q.points), q.free, atol=1e-12)
    # Between cell centres the interpolation stays close to the smooth original.
    X = np.random.default_rng(1).uniform(0.5, 9.5, size=(500, 2))
    np.testing.assert_allclose(grid.free_probability(X), occ.free_probability(X), atol=5e-3)
    # The distance transform agrees with the exact distance to within a cell or so.
    np.testing.assert_allclose(grid.signed_distance(X), occ.signed_distance(X), atol=0.15)
    again = OccupancyMap.from_dict(json.loads(json.dumps(grid.to_dict())))
    np.testing.assert_allclose(again.free_probability(X), grid.free_probability(X), atol=1e-12)


def test_occupancy_json_round_trip():
    shapes = [
        Circle((1.0, 2.0), 0.7),
        Rectangle((0.0, 0.0), (2.0, 1.0)),
        Polygon([(0, 0), (3, 0.5), (2, 2), (0.2, 1.5)]),
        Ellipse((0.5, -0.5), (2.0, 0.6), 0.4),
    ]
    occ = OccupancyMap(shapes, ((-3, -3), (5, 5)), softness=0.1)
    again = OccupancyMap.from_dict(json.loads(json.dumps(occ.to_dict())))
    assert again.obstacles == occ.obstacles and again.bounds == occ.bounds
    assert again.softness == occ.softness


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: OccupancyMap([], ((0, 0), (0, 1))), "bounds"),
        (lambda: OccupancyMap([], ((0, 0), (1, True))), "OccupancyMap.bounds"),
        (lambda: OccupancyMap([], ((0, 0), (1, 1)), softness=-1), "softness"),
        (lambda: OccupancyMap([], ((0, 0), (1, 1)), softness=True), "softness"),
        (lambda: OccupancyMap(["tree"], ((0, 0), (1, 1))), r"obstacles\[0\]"),
        (lambda: OccupancyMap.from_grid([[0.5, 2.0], [0, 1]], ((0, 0), (1, 1))), r"\[0, 1\]"),
        (lambda: OccupancyMap.from_grid([[0.5, np.nan], [0, 1]], ((0, 0), (1, 1))), "finite"),
        (lambda: OccupancyMap.from_grid([0.5, 0.5], ((0, 0), (1, 1))), "probabilities"),
        (lambda: OccupancyMap.from_dict({"bounds": [[0, 0], [1, 1]], "walls": 1}), "walls"),
        (lambda: OccupancyMap([], ((0, 0), (1, 1))).quadrature(0.0), "resolution"),
        (lambda: OccupancyMap([], ((0, 0), (1, 1))).quadrature(True), "resolution"),
        (lambda: OccupancyMap([], ((0, 0), (1, 1))).free_probability([[0, np.nan]]), "X holds"),
        (lambda: OccupancyMap([], ((0, 0), (1, 1))).in_bounds([[0, 0, 0]]), r"\(n, 2\)"),
        # A single obstacle for the list, a dict, None: named, not "not iterable".
        (
            lambda: OccupancyMap(Circle((0.5, 0.5), 0.1), ((0, 0), (1, 1))),
            r"OccupancyMap.obstacles must be a list .*\(wrap a single obstacle in a list\)",
        ),
        (lambda: OccupancyMap(None, ((0, 0), (1, 1))), "OccupancyMap.obstacles must be a list"),
        (lambda: OccupancyMap({}, ((0, 0), (1, 1))), "OccupancyMap.obstacles must be a list"),
        (lambda: OccupancyMap([], ((0, 0), (1e300, 1))), "OccupancyMap.bounds .*MAX_COORDINATE"),
        (
            lambda: OccupancyMap.from_dict(
                {
                    "bounds": [[0, 0], [1, 1]],
                    "obstacles": [],
                    "free_grid": [[1, 1], [1, 1]],
                    "softness": 0.5,
                }
            ),
            "free_grid",
        ),
        (
            lambda: OccupancyMap.from_dict({"bounds": [[0, 0], [1, 1]], "obstacles": "abc"}),
            "'obstacles' must be a list",
        ),
    ],
)
def test_bad_input_names_the_field(make, match):
    with pytest.raises(ValueError, match=match):
        make()
