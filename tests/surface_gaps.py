"""A test oracle: the distance from points to tree surfaces, by a plain loop over trees."""

import numpy as np


def brute_tree_gaps(points, centers, radii):
    """``|x_n - c_j| - R_j`` for every point and tree, shape (n, m), one tree at a time."""
    P = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    out = np.empty((P.shape[0], len(radii)))
    for j, (c, r) in enumerate(zip(np.asarray(centers).reshape(-1, 2), radii, strict=True)):
        out[:, j] = np.linalg.norm(P - c, axis=1) - r
    return out
