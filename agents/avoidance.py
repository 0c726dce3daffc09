"""The paper's collision-avoidance potential U_CA and the nearest surfaces it needs.

The paper (Section IV-C) repels each agent from the nearest obstacle surface or other agent:

    U_CA(t) = Σ_n φ(ρ_n),   φ(ρ) = (1/ρ - 1/ρ_0)^2 1[ρ <= ρ_0],

with ρ_n the distance from agent n to the nearest surface. Its gradient (derived here; the
paper gives none) is

    ∂U_CA/∂x_n = Σ_m φ'(ρ_m) ∂ρ_m/∂x_n,   φ'(ρ) = -2 (1/ρ - 1/ρ_0) / ρ^2,

where ρ_m depends on x_n when n is agent m itself or agent m's nearest neighbour.

Our readings where the paper is silent: ρ_n is measured surface to surface: agent disc to
tree surface (centre distance minus tree radius minus agent radius), agent disc to agent
disc (centre distance minus twice the radius), and agent disc to the workspace walls. Below
``rho_min`` the potential continues linearly (the repulsion saturates instead of
diverging), so overlapping discs still get a finite push apart. The nearest trees come from
the forest's spatial index of tree surfaces (:class:`swarm_env.sensing.TreeIndex`, built once
by the controller), the nearest agents from a k-d tree: O(N log N), no Python loop over
agents and no scan over every tree.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from planners.obstacles import Circle, Obstacle
from planners.validation import check_float, check_points
from swarm_env.sensing import TreeIndex

__all__ = ["avoidance_gradient", "avoidance_potential", "nearest_surface", "tree_index"]


def _split_obstacles(obstacles: Any) -> tuple[list[Circle], list[Obstacle]]:
    circles = [ob for ob in obstacles if isinstance(ob, Circle)]
    others = [ob for ob in obstacles if not isinstance(ob, Circle)]
    for i, ob in enumerate(others):
        if not isinstance(ob, Obstacle):
            raise ValueError(f"obstacles[{i}] must be a planners obstacle; got {ob!r}")
    return circles, others


def tree_index(obstacles: Any, bounds: Any) -> TreeIndex:
    """The spatial index of the circles among ``obstacles`` (k = 1: the nearest surface).

    ``bounds`` is the region its grid covers (the walls); None covers the circles' own
    bounding box. Queries off the grid are still exact, only slower.
    """
    circles, _ = _split_obstacles(obstacles)
    if bounds is None and circles:
        boxes = np.array([c.bounding_box() for c in circles], dtype=np.float64)
        bounds = (boxes[:, 0].min(axis=0), boxes[:, 1].max(axis=0))
    elif bounds is None:
        bounds = ((0.0, 0.0), (1.0, 1.0))
    return TreeIndex.from_trees(circles, bounds, k=1)


def nearest_surface(
    positions: Any,
    obstacles: Any,
    bounds: Any,
    agent_radius: float,
    agents: bool = True,
    start: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    trees: TreeIndex | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ρ_n, its gradient in x_n and the nearest agent (or -1), surface to surface.

    ρ_n = min( min_trees (|x_n - c| - R - r), min_m≠n (|x_n - x_m| - 2 r), walls - r ),
    r the agent radius. Circles (trees) are handled in closed form through their spatial
    index, ∂ρ/∂x = (x - c) / |x - c| for the nearest tree c; other obstacle shapes through
    their signed distance with a central-difference gradient (step 1e-5 m).

    Parameters
    ----------
    positions : array-like, shape (N, 2)
    obstacles : sequence of planners obstacles (trees)
    bounds : ((x_min, y_min), (x_max, y_max)) or None
        The walls; None for no walls.
    agent_radius : float, >= 0
    agents : bool, default True
        Whether other agents count as surfaces (False: trees and walls only).
    start : (rho, grad, neighbour), optional
        The result of an ``agents=False`` call for the same positions, obstacles and
        bounds: then only the other agents are added (the controller needs both).
    trees : swarm_env.sensing.TreeIndex, optional
        The index of the circles among ``obstacles`` (:func:`tree_index`); built for this
        call when omitted, so pass one when calling repeatedly.

    Returns
    -------
    rho : ndarray, shape (N,)
        Distance to the nearest surface, metres (negative when overlapping).
    grad : ndarray, shape (N, 2)
        ∂ρ_n/∂x_n, a unit vector pointing away from the nearest surface.
    neighbour : ndarray of int, shape (N,)
        Index m of the nearest agent when that agent is the nearest surface, else -1;
        then ∂ρ_n/∂x_m = -grad[n].
    """
    X = check_points(positions, "positions")
    r = check_float(agent_radius, "agent_radius", low=0.0)
    n = X.shape[0]
    if start is not None:
        start = tuple(np.array(a) for a in start)
        rho, grad, neighbour = start
        if rho.shape != (n,) or grad.shape != (n, 2) or neighbour.shape != (n,):
            raise ValueError("start must be an earlier result for the same positions")
        return _nearest_agents(X, r, start) if agents else start
    circles, others = _split_obstacles(obstacles)
    if circles and trees is None:
        trees = tree_index(circles, bounds)
    walls = None if bounds is None else np.asarray(bounds, dtype=np.float64)
    fixed = _nearest_fixed(X, r, trees if circles else None, others, walls)
    return _nearest_agents(X, r, fixed) if agents else fixed


Surface = tuple[np.ndarray, np.ndarray, np.ndarray]

#: Outward normals of the four walls: x = x_min, x = x_max, y = y_min, y = y_max.
_WALL_NORMALS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def _closer(best: Surface, gap: np.ndarray, direction: np.ndarray, who: Any) -> Surface:
    """The nearer of two surfaces per agent; a tie keeps ``best``."""
    rho, grad, neighbour = best
    better = gap < rho
    return (
        np.where(better, gap, rho),
        np.where(better[:, None], direction, grad),
        np.where(better, who, neighbour),
    )


def _nearest_fixed(
    X: np.ndarray,
    r: float,
    trees: TreeIndex | None,
    others: list[Obstacle],
    walls: np.ndarray | None,
    nearest_tree: tuple[np.ndarray, np.ndarray] | None = None,
) -> Surface:
    """:func:`nearest_surface` with ``agents=False`` for checked points (trees, shapes, walls).

    ``nearest_tree``: ``trees.nearest(X)`` (gap (n,), away (n, 2)) if already known.
    """
    n = X.shape[0]
    best = (np.full(n, np.inf), np.zeros((n, 2)), np.full(n, -1, dtype=np.int64))
    if trees is not None:
        gap, away = trees.nearest(X) if nearest_tree is None else nearest_tree
        best = _closer(best, gap - r, away, -1)
    h = 1e-5
    for ob in others:
        sd = ob.signed_distance(X)
        ex, ey = np.array([h, 0.0]), np.array([0.0, h])
        gx = (ob.signed_distance(X + ex) - ob.signed_distance(X - ex)) / (2 * h)
        gy = (ob.signed_distance(X + ey) - ob.signed_distance(X - ey)) / (2 * h)
        best = _closer(best, sd - r, np.stack([gx, gy], axis=1), -1)
    if walls is not None:
        (x0, y0), (x1, y1) = walls
        gaps = np.stack([X[:, 0] - x0, x1 - X[:, 0], X[:, 1] - y0, y1 - X[:, 1]], axis=1)
        k = np.argmin(gaps, axis=1)
        best = _closer(
            best, np.take_along_axis(gaps, k[:, None], 1)[:, 0] - r, _WALL_NORMALS[k], -1
        )
    return best


def _nearest_agents(
    X: np.ndarray,
    r: float,
    fixed: Surface,
    reach: float = np.inf,
    nearest: tuple[np.ndarray, np.ndarray] | None = None,
) -> Surface:
    """``fixed`` with the nearest other agent (a k-d tree) where that one is nearer.

    Agents farther than ``reach`` (surface to surface) are not looked for: the k-d tree
    stops there, and such an agent keeps its ``fixed`` surface. ``nearest``: each agent's
    nearest other agent, distance (n,) and index (n,), from an unbounded search made
    elsewhere (``swarm_env.sensing.sense``); those beyond reach are dropped as the bounded
    search drops them (its bound is strict), so the result is the same.
    """
    n = X.shape[0]
    if n < 2:
        return fixed
    bound = reach + 2 * r
    if nearest is None:
        dist, idx = cKDTree(X).query(X, k=2, distance_upper_bound=bound)
        # the nearest other agent (column 0 is usually the agent itself, unless two coincide)
        other = idx[:, 0] != np.arange(n)
        d = np.where(other, dist[:, 0], dist[:, 1])
        m = np.where(other, idx[:, 0], idx[:, 1])
    else:
        d, m = nearest
        beyond = ~(d < bound)
        d, m = np.where(beyond, np.inf, d), np.where(beyond, n, m)
    m = np.where(m < n, m, 0)  # none within reach: d is inf, any row will do
    unit = (X - X[m]) / np.maximum(d, 1e-12)[:, None]
    return _closer(fixed, d - 2 * r, unit, m)


def _phi(rho: np.ndarray, rho_0: float, rho_min: float) -> tuple[np.ndarray, np.ndarray]:
    """φ(ρ) = (1/ρ - 1/ρ_0)^2 1[ρ <= ρ_0], continued linearly below rho_min; and φ'(ρ)."""
    rc = np.maximum(rho, rho_min)
    inside = rho <= rho_0
    core = np.where(inside, 1.0 / rc - 1.0 / rho_0, 0.0)
    value = core**2
    slope = -2.0 * core / rc**2
    value = np.where(rho < rho_min, value + slope * (rho - rho_min), value)
    return value, slope


def avoidance_potential(
    positions: Any,
    obstacles: Any,
    bounds: Any,
    agent_radius: float,
    rho_0: float,
    rho_min: float,
) -> float:
    """U_CA = Σ_n (1/ρ_n - 1/ρ_0)^2 1[ρ_n <= ρ_0] (the paper's collision-avoidance term).

    Below ``rho_min`` each term continues linearly in ρ (see module notes).

    Returns
    -------
    float
        U_CA, in 1/m^2.
    """
    rho, _, _ = nearest_surface(positions, obstacles, bounds, agent_radius)
    return float(np.sum(_phi(rho, rho_0, rho_min)[0]))


def avoidance_gradient(
    positions: Any,
    obstacles: Any,
    bounds: Any,
    agent_radius: float,
    rho_0: float,
    rho_min: float,
    surface: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """∂U_CA/∂x_n = Σ_m φ'(ρ_m) ∂ρ_m/∂x_n, including the neighbours whose nearest is n.

    ``surface`` may pass a ready :func:`nearest_surface` result for these positions.

    Returns
    -------
    ndarray, shape (N, 2)
        The gradient, in 1/m^3.
    """
    X = check_points(positions, "positions")
    if surface is None:
        surface = nearest_surface(X, obstacles, bounds, agent_radius)
    rho, grad_rho, neighbour = surface
    _, slope = _phi(rho, rho_0, rho_min)
    own = slope[:, None] * grad_rho
    out = own.copy()
    pair = (neighbour >= 0) & (slope != 0)
    if pair.any():
        np.add.at(out, neighbour[pair], -own[pair])
    return out
