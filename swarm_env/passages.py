"""Whether a forest layout is possible: the start and goal regions, and a passage between.

:func:`component_region` is the region of a start or goal component that trees must not
touch; :func:`passage_exists` checks that a disc of the agents' radius can move from every
start mean to every goal mean; :func:`trees_in_region` lists the trees that touch a
region. :class:`~swarm_env.forests.Forest` runs these on construction.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import ndimage

from planners.obstacles import Circle, Ellipse
from swarm_env.world import AGENT_RADIUS

__all__ = [
    "PASSAGE_RESOLUTION",
    "REGION_SIGMAS",
    "component_region",
    "passage_exists",
    "trees_in_region",
]

Bounds = tuple[tuple[float, float], tuple[float, float]]

#: A component's region is its ellipse of this many standard deviations (Mahalanobis radius).
REGION_SIGMAS = 2.0
#: Grid spacing (m) of the passage check; passages must be wider than 2 r + this.
PASSAGE_RESOLUTION = 0.05


def component_region(mean: Any, covariance: Any, sigmas: float = REGION_SIGMAS) -> Ellipse:
    """The ellipse ``(x - mu)^T Sigma^-1 (x - mu) <= sigmas^2`` of one component.

    Parameters
    ----------
    mean : (2,) array-like
    covariance : (2, 2) array-like, positive definite
    sigmas : float
        Mahalanobis radius.

    Returns
    -------
    Ellipse
        Semi-axes ``sigmas * sqrt(eigenvalues)`` along the eigenvectors of Sigma.
    """
    C = np.asarray(covariance, dtype=np.float64)
    eigenvalues, eigenvectors = np.linalg.eigh(C)
    angle = math.atan2(eigenvectors[1, 0], eigenvectors[0, 0])
    return Ellipse(
        center=tuple(np.asarray(mean, dtype=np.float64)),
        semi_axes=tuple(sigmas * np.sqrt(eigenvalues)),
        angle=angle,
    )


def trees_in_region(
    trees: tuple[Circle, ...], mean: Any, covariance: Any, sigmas: float = REGION_SIGMAS
) -> np.ndarray:
    """The indices of the trees that overlap a component's region, shape (n_hits,) of int.

    Tree j overlaps when the signed distance from its centre to the region's ellipse
    (:func:`component_region`) is less than its radius.
    """
    if not trees:
        return np.zeros(0, dtype=np.intp)
    centers = np.array([t.center for t in trees], dtype=np.float64)
    radii = np.array([t.radius for t in trees], dtype=np.float64)
    region = component_region(mean, covariance, sigmas)
    return np.flatnonzero(region.signed_distance(centers) < radii)


def _passable_grid(
    trees: tuple[Circle, ...], bounds: Bounds, resolution: float, agent_radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cells whose centre is farther than ``agent_radius + cell / 2`` from trees and walls.

    Returns the (ny, nx) boolean grid and the cell centres' xs (nx,) and ys (ny,). Each tree
    only touches the window of cells around it, so the cost grows with the number of trees
    times their area, not with the grid size times the number of trees.
    """
    (x0, y0), (x1, y1) = bounds
    nx = max(2, math.ceil((x1 - x0) / resolution))
    ny = max(2, math.ceil((y1 - y0) / resolution))
    dx, dy = (x1 - x0) / nx, (y1 - y0) / ny
    xs = x0 + dx * (np.arange(nx) + 0.5)
    ys = y0 + dy * (np.arange(ny) + 0.5)
    keep = agent_radius + 0.5 * max(dx, dy)
    passable = np.ones((ny, nx), dtype=bool)
    passable[:, (xs - x0 <= keep) | (x1 - xs <= keep)] = False
    passable[(ys - y0 <= keep) | (y1 - ys <= keep), :] = False
    for tree in trees:
        (cx, cy), reach = tree.center, tree.radius + keep
        j0, j1 = np.searchsorted(xs, [cx - reach, cx + reach])
        i0, i1 = np.searchsorted(ys, [cy - reach, cy + reach])
        wx, wy = xs[j0:j1] - cx, ys[i0:i1] - cy
        inside = wx[None, :] ** 2 + wy[:, None] ** 2 <= reach**2
        passable[i0:i1, j0:j1] &= ~inside
    return passable, xs, ys


def passage_exists(
    trees: tuple[Circle, ...],
    bounds: Bounds,
    sources: Any,
    targets: Any,
    agent_radius: float = AGENT_RADIUS,
    resolution: float = PASSAGE_RESOLUTION,
) -> bool:
    """Whether a disc of ``agent_radius`` can move from every source to every target.

    The workspace is cut into cells of side at most ``resolution``; a cell is passable if
    its centre is farther than ``agent_radius + resolution / 2`` from every tree surface
    and wall. Two 4-adjacent passable cells are joined by a segment each point of which is
    within ``resolution / 2`` of a passable centre, so a disc of ``agent_radius`` moving
    along it touches nothing. Connected passable regions come from a flood fill
    (``scipy.ndimage.label``). The test is sufficient, not necessary: it may reject a
    passage only ``resolution`` wider than an agent's diameter.

    Parameters
    ----------
    trees : tuple of Circle
    bounds : ((x_min, y_min), (x_max, y_max))
    sources, targets : array-like, shape (n, 2)
        Points to be joined (for a forest: the start and goal means).
    agent_radius : float
    resolution : float

    Returns
    -------
    bool
    """
    passable, xs, ys = _passable_grid(trees, bounds, resolution, agent_radius)
    labels, _ = ndimage.label(passable)  # 4-connectivity

    (x0, y0), _ = bounds
    dx, dy = xs[1] - xs[0], ys[1] - ys[0]

    def label_of(point: np.ndarray) -> int:
        """The label of the passable cell nearest the point among the 3 x 3 around it."""
        i = int(np.clip((point[1] - y0) // dy, 0, ys.size - 1))
        j = int(np.clip((point[0] - x0) // dx, 0, xs.size - 1))
        for di in (0, -1, 1):
            for dj in (0, -1, 1):
                ii, jj = i + di, j + dj
                if 0 <= ii < ys.size and 0 <= jj < xs.size and labels[ii, jj]:
                    return int(labels[ii, jj])
        return 0

    src = [label_of(p) for p in np.asarray(sources, dtype=np.float64).reshape(-1, 2)]
    dst = [label_of(p) for p in np.asarray(targets, dtype=np.float64).reshape(-1, 2)]
    return all(s and s == d for s in src for d in dst)
