"""U_CA, its gradient and the nearest surfaces (agents.avoidance) against brute force and FD."""

import numpy as np
import pytest
from field_checks import BOUNDS, OBSTACLES, crowd, finite_differences

from agents.avoidance import avoidance_gradient, avoidance_potential, nearest_surface


def test_nearest_surface_matches_brute_force():
    X = crowd(12)
    r = 0.05
    rho, grad, _ = nearest_surface(X, OBSTACLES, BOUNDS, r)
    trees = np.min([ob.signed_distance(X) for ob in OBSTACLES], axis=0) - r
    pair = np.linalg.norm(X[:, None] - X[None], axis=-1) + np.diag(np.full(len(X), np.inf))
    walls = np.min([X[:, 0], 10 - X[:, 0], X[:, 1], 8 - X[:, 1]], axis=0) - r
    expected = np.minimum(np.minimum(trees, pair.min(axis=1) - 2 * r), walls)
    np.testing.assert_allclose(rho, expected, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(grad, axis=1), 1.0, atol=1e-6)
    # in two passes (trees and walls, then the agents added), as the controller does
    fixed = nearest_surface(X, OBSTACLES, BOUNDS, r, agents=False)
    np.testing.assert_allclose(fixed[0], np.minimum(trees, walls), atol=1e-9)
    two = nearest_surface(X, OBSTACLES, BOUNDS, r, start=fixed)
    for a, b in zip(two, nearest_surface(X, OBSTACLES, BOUNDS, r), strict=True):
        np.testing.assert_array_equal(a, b)


def test_avoidance_gradient_matches_finite_differences():
    X = crowd(13)
    args = (OBSTACLES, BOUNDS, 0.05, 0.3, 0.02)
    grad = avoidance_gradient(X, *args)
    fd = finite_differences(lambda Y: avoidance_potential(Y, *args), X, 1e-6)
    assert np.count_nonzero(fd) > 100  # many agents are within rho_0 of something
    np.testing.assert_allclose(grad, fd, rtol=1e-4, atol=1e-3)


def test_avoidance_is_finite_and_pushes_apart_when_discs_overlap():
    X = np.array([[5.0, 2.0], [5.05, 2.0]])  # 0.05 apart, radius 0.05: overlapping
    grad = avoidance_gradient(X, [], None, 0.05, 0.3, 0.02)
    assert np.isfinite(grad).all()
    assert -grad[0, 0] < 0 < -grad[1, 0]


def test_bad_agent_radius():
    with pytest.raises(ValueError, match="agent_radius"):
        nearest_surface(np.zeros((3, 2)), [], None, -1.0)


@pytest.mark.parametrize("radius", [True, "0.05", float("nan")])
def test_agent_radius_is_a_number_not_a_bool(radius):
    with pytest.raises(ValueError, match="agent_radius"):
        nearest_surface(np.zeros((3, 2)), [], None, radius)
