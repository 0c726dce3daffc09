"""Saturation and the safety filter (agents.safety): bounds, directions, a worked case."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.safety import saturate
from planners import Circle


@settings(max_examples=25, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=1, max_size=20),
    st.floats(0.1, 5.0),
)
def test_saturate_keeps_direction_and_bounds_norm(vs, speed):
    v = np.array(vs, dtype=np.float64)
    a = saturate(v, speed).astype(np.float64)
    assert np.all(np.linalg.norm(a, axis=1) <= 1.0 + 1e-6)
    scaled = v / speed
    small = np.linalg.norm(scaled, axis=1) <= 1.0
    np.testing.assert_allclose(a[small], scaled[small], atol=1e-6)
    big = ~small
    cross = a[big, 0] * scaled[big, 1] - a[big, 1] * scaled[big, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-4 * (1 + np.abs(scaled[big]).max(initial=0)))


def test_safety_filter_cuts_only_the_inward_speed():
    from agents.safety import safety_filter

    tree = [Circle((5.0, 5.0), 1.0)]
    X = np.array([[3.9, 5.0], [3.9, 5.0], [2.0, 2.0]])  # clearance 0.05 to the tree
    v = np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 0.0]])
    out = safety_filter(v, X, tree, None, 0.05, 0.1, 0.02)
    # inward speed limited to (0.05 - 0.02) / 0.1 = 0.3 m/s, tangential part kept
    np.testing.assert_allclose(out[0], [0.3, 0.0], atol=1e-12)
    np.testing.assert_allclose(out[1], [0.3, 1.0], atol=1e-12)
    np.testing.assert_allclose(out[2], v[2])  # far away: unchanged
    assert np.all(np.linalg.norm(out, axis=1) <= np.linalg.norm(v, axis=1) + 1e-12)
