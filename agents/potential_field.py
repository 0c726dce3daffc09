"""The paper's microscopic control: each agent descends U_MC = g_Att U_Att + g_CA U_CA.

The paper (Section IV-C, eqs. for U_MC, U_Att and U_CA) steers every agent down the potential

    U_MC(t) = g_Att U_Att(t) + g_CA U_CA(t),
    U_Att(t) = ∫_W [p̂(x, t) - p(x, t)]^2 dx,
    U_CA(t) = Σ_n (1/ρ_n - 1/ρ_0)^2 1[ρ_n <= ρ_0],

with p̂ a Gaussian kernel density estimate (KDE) of the agents' positions,
p̂(ξ) = (1/N) Σ_n K_h(ξ - x_n), K_h the isotropic Gaussian of bandwidth h, p the planned
density at time t, and ρ_n the distance from agent n to the nearest obstacle surface or other
agent.

Gradients (derived here; the paper gives none):

    ∂U_Att/∂x_n = (2/N) ∫ (p̂ - p)(ξ) K_h(ξ - x_n) (ξ - x_n) / h^2 dξ = (2/N) ∇(r * K_h)(x_n),

with r = p̂ - p the residual and * a convolution (K_h is symmetric), and

    ∂U_CA/∂x_n = Σ_m φ'(ρ_m) ∂ρ_m/∂x_n,   φ(ρ) = (1/ρ - 1/ρ_0)^2 1[ρ <= ρ_0],
    φ'(ρ) = -2 (1/ρ - 1/ρ_0) / ρ^2,

where ρ_m depends on x_n when n is agent m itself or agent m's nearest neighbour.

Evaluation: on an even grid (the occupancy map's quadrature grid), p̂ is the agents binned by
cloud-in-cell (bilinear) deposit and smoothed with ``scipy.ndimage.gaussian_filter``; the
gradient field ∇(r * K_h) is a Gaussian derivative filter of the residual, interpolated
bilinearly at the agents. The cost is a few image filters per step, independent of N, plus
O(N log N) for the nearest neighbours: no Python loop over agents.

Our readings and choices where the paper is silent (documented in :class:`PotentialFieldConfig`):

- ρ_n is measured surface to surface: agent disc to tree surface (centre distance minus tree
  radius minus agent radius), agent disc to agent disc (centre distance minus twice the
  radius), and agent disc to the workspace walls. Below ``rho_min`` the potential continues
  linearly (the repulsion saturates instead of diverging), so overlapping discs still get a
  finite push apart.
- The attraction is scaled by N (we descend N g_Att U_Att) so that a gain means the same
  thing for 30 or 3000 agents.
- Beyond the paper: a mean-flow term pulls an agent that is far from every planned component
  (beyond ``flow_radius`` Mahalanobis units of the component responsible for it) back toward
  that component's ellipse. The KDE attraction vanishes where the planned density is zero, so
  without this term agents left behind (behind a tree, say) never rejoin. Set
  ``flow_gain=0`` for the paper's controller alone.
- Beyond the paper: a feed-forward term adds the planned components' own velocity,
  Σ_i γ_ni dμ_i/dt, so agents move with the plan rather than only being pulled after it.
  Set ``feedforward_gain=0`` to drop it. Ablation (Forest-I, SNMM-DI, 300 agents, seed 0):
  the paper's terms alone leave 19% of the agents in the goal after 1500 steps; with the
  feed-forward only, 80%; with the mean flow only, success after 278 steps; with both (the
  default), success after 252 steps.
- The descent direction is a velocity in m/s; it is divided by the top speed and saturated
  to the unit disc keeping its direction, which is the env's action space [-1, 1]^2.
- Beyond the paper, two discrete-time safeguards (the paper's control is continuous):
  the repulsion may carry an agent at most back to ρ_0 within one control period (a step
  limit, so the descent does not overshoot and oscillate), and a safety filter
  (:func:`safety_filter`) cuts the velocity toward the nearest tree or wall so that one
  period keeps ``safety_margin`` of clearance, leaving the tangential part: agents slide
  around trees.

Tuning (pymunk physics, 300 agents, Forest-I/II and random forests, SNMM-DI): the defaults of
:class:`PotentialFieldConfig` reach the env's success test with no agent more than a few
millimetres inside a tree. A larger ρ_0 or g_CA makes the packed swarm jitter at the goal
(agents bounce between repulsion and attraction every period), which lengthens paths.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from agents._observations import live_agents
from planners.gaussian import check_covariances, log_gaussian, precision_cholesky
from planners.occupancy import Circle, Obstacle, Quadrature, as_points
from planners.potentials import grid_log_densities

__all__ = [
    "PlannedMixture",
    "PotentialFieldConfig",
    "PotentialFieldController",
    "PotentialFieldPolicy",
    "attraction_gradient",
    "avoidance_gradient",
    "avoidance_potential",
    "kde_on_grid",
    "mean_flow",
    "nearest_surface",
    "planned_density_on_grid",
    "responsibilities",
    "safety_filter",
    "saturate",
]


@dataclass(frozen=True)
class PotentialFieldConfig:
    """Parameters of the microscopic controller, validated once.

    Parameters
    ----------
    attraction_gain : float, >= 0
        g_Att, the weight of the KDE attraction (per agent, after scaling U_Att by N);
        units m^4/s, so that ``attraction_gain * N * ∂U_Att/∂x_n`` is a velocity in m/s.
    avoidance_gain : float, >= 0
        g_CA, the weight of the collision-avoidance potential; units m^4/s (U_CA is in
        1/m^2, its gradient in 1/m^3).
    bandwidth : float, > 0
        h, the KDE bandwidth in metres.
    rho_0 : float, > 0
        ρ_0, the distance (surface to surface, metres) within which the repulsion acts.
    rho_min : float, > 0
        Below this distance the repulsive potential continues linearly (finite force).
        Must be smaller than ``rho_0``.
    resolution : float, > 0
        Largest cell size of the grid on which U_Att and its gradient are evaluated, metres.
    flow_gain : float, >= 0
        Our addition beyond the paper: the rate (1/s) of the pull toward the responsible
        planned component for agents outside its ``flow_radius`` ellipse. 0 disables it.
    flow_radius : float, > 0
        Mahalanobis radius of the ellipse inside which the mean-flow term is zero.
    feedforward_gain : float, >= 0
        Our addition beyond the paper: the weight of the planned components' own velocity
        (Σ_i γ_ni dμ_i/dt, from consecutive re-timed iterates), so that agents move with the
        plan instead of only being pulled after it. 0 disables it.
    safety_margin : float, > 0
        Our addition beyond the paper: a safety filter. After saturation, the velocity
        component toward the nearest tree or wall is cut so that one control period at that
        velocity leaves at least this clearance (metres): inward speed <= (ρ - margin) / dt.
        Tangential motion is kept, so agents slide around trees instead of into them.
    """

    attraction_gain: float = 50.0
    avoidance_gain: float = 6e-5
    bandwidth: float = 0.5
    rho_0: float = 0.08
    rho_min: float = 0.005
    resolution: float = 0.2
    flow_gain: float = 1.0
    flow_radius: float = 2.5
    feedforward_gain: float = 1.0
    safety_margin: float = 0.02

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            try:
                if isinstance(value, bool):  # float(True) is 1.0: a flag is not a number here
                    raise TypeError(value)
                v = float(value)
            except (TypeError, ValueError) as exc:
                raise ValueError(
                    f"PotentialFieldConfig.{f.name} must be a number; got {value!r}"
                ) from exc
            nonneg = f.name in (
                "attraction_gain",
                "avoidance_gain",
                "flow_gain",
                "feedforward_gain",
            )
            if not math.isfinite(v) or (v < 0 if nonneg else v <= 0):
                kind = ">= 0" if nonneg else "> 0"
                raise ValueError(
                    f"PotentialFieldConfig.{f.name} must be a finite number {kind}; got {value!r}"
                )
            object.__setattr__(self, f.name, v)
        if self.rho_min >= self.rho_0:
            raise ValueError(
                f"PotentialFieldConfig.rho_min must be smaller than rho_0={self.rho_0}; "
                f"got {self.rho_min}"
            )

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PotentialFieldConfig:
        """A config from a mapping; unknown keys are an error."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(
                f"unknown PotentialFieldConfig key(s) {unknown}; known: {sorted(known)}"
            )
        return cls(**data)


# -- the attraction: KDE on a grid ---------------------------------------------------------


def _grid_coordinates(X: np.ndarray, grid: Quadrature) -> tuple[np.ndarray, np.ndarray]:
    """Fractional (column, row) indices of points on the grid's cell centres, shape (n,)."""
    dx, dy = grid.spacing
    x0 = grid.points[0, 0]
    y0 = grid.points[0, 1]
    return (X[:, 0] - x0) / dx, (X[:, 1] - y0) / dy


def _sigma(grid: Quadrature, bandwidth: float) -> tuple[float, float]:
    dx, dy = grid.spacing
    return (bandwidth / dy, bandwidth / dx)


def kde_on_grid(positions: Any, grid: Quadrature, bandwidth: float) -> np.ndarray:
    """The Gaussian KDE p̂(ξ) = (1/N) Σ_n K_h(ξ - x_n) on the grid's cell centres.

    Agents are deposited on the four nearest cell centres with bilinear (cloud-in-cell)
    weights and the counts are smoothed by a Gaussian of standard deviation h
    (``scipy.ndimage.gaussian_filter``, zero outside the grid). An agent in the half cell
    between the outermost cell centres and the wall is deposited on the two outermost rows
    or columns with linearly extrapolated weights (one of them negative), which keep its
    whole mass and its mean position. Agents outside the workspace are dropped, and kernel
    mass beyond the walls is lost, as it is for the integral over W.

    Parameters
    ----------
    positions : array-like, shape (N, 2)
        Agent positions x_n.
    grid : Quadrature
        The even grid (``OccupancyMap.quadrature(resolution)``).
    bandwidth : float
        h, metres.

    Returns
    -------
    ndarray, shape grid.shape = (ny, nx)
        p̂ at the cell centres, in 1/m^2.
    """
    X = as_points(positions, "positions")
    ny, nx = grid.shape
    u, v = _grid_coordinates(X, grid)
    # the workspace is u in [-1/2, nx - 1/2], v in [-1/2, ny - 1/2] (cell centres at integers)
    ok = (u >= -0.5) & (u <= nx - 0.5) & (v >= -0.5) & (v <= ny - 0.5)
    u, v = u[ok], v[ok]
    i0 = np.clip(np.floor(u), 0, nx - 2).astype(np.int64)
    j0 = np.clip(np.floor(v), 0, ny - 2).astype(np.int64)
    fu = u - i0  # in [-1/2, 3/2]: outside [0, 1] only in the half cell at a wall
    fv = v - j0
    counts = np.zeros(ny * nx)
    for di, wu in ((0, 1.0 - fu), (1, fu)):
        for dj, wv in ((0, 1.0 - fv), (1, fv)):
            counts += np.bincount((j0 + dj) * nx + i0 + di, weights=wu * wv, minlength=ny * nx)
    density = counts.reshape(ny, nx) / (X.shape[0] * grid.cell_area)
    return ndimage.gaussian_filter(density, _sigma(grid, bandwidth), mode="constant")


def attraction_gradient(
    positions: Any, planned: np.ndarray, grid: Quadrature, bandwidth: float
) -> tuple[np.ndarray, float]:
    """∂U_Att/∂x_n for all agents, and U_Att itself.

    Implements ∂U_Att/∂x_n = (2/N) ∇(r * K_h)(x_n), r = p̂ - p, with
    U_Att = ∫_W (p̂ - p)^2 dx (the paper's attractive potential).

    Parameters
    ----------
    positions : array-like, shape (N, 2)
        Agent positions.
    planned : ndarray, shape grid.shape = (ny, nx)
        The planned density p at the grid's cell centres (0 inside obstacles), 1/m^2.
    grid : Quadrature
        The even grid.
    bandwidth : float
        KDE bandwidth h, metres.

    Returns
    -------
    gradient : ndarray, shape (N, 2)
        ∂U_Att/∂x_n, in 1/m^3.
    potential : float
        U_Att, in 1/m^2.
    """
    X = as_points(positions, "positions")
    planned = np.asarray(planned, dtype=np.float64)
    if planned.shape != grid.shape:
        raise ValueError(f"planned must have the grid's shape {grid.shape}; got {planned.shape}")
    if not np.isfinite(planned).all():
        raise ValueError("planned holds NaN or infinite values")
    sigma = _sigma(grid, bandwidth)
    residual = kde_on_grid(X, grid, bandwidth) - planned
    potential = float(np.sum(residual**2) * grid.cell_area)
    dx, dy = grid.spacing
    gx = ndimage.gaussian_filter(residual, sigma, order=(0, 1), mode="constant") / dx
    gy = ndimage.gaussian_filter(residual, sigma, order=(1, 0), mode="constant") / dy
    u, v = _grid_coordinates(X, grid)
    coords = np.stack([v, u])
    # "nearest": in the half cell between the outermost cell centres and a wall the field is
    # that of the outermost centres ("constant" would give 0 there: no attraction at all)
    grad = np.empty_like(X)
    grad[:, 0] = ndimage.map_coordinates(gx, coords, order=1, mode="nearest")
    grad[:, 1] = ndimage.map_coordinates(gy, coords, order=1, mode="nearest")
    return grad * (2.0 / X.shape[0]), potential


# -- collision avoidance -------------------------------------------------------------------


def _split_obstacles(obstacles: Any) -> tuple[np.ndarray, np.ndarray, list[Obstacle]]:
    circles = [ob for ob in obstacles if isinstance(ob, Circle)]
    others = [ob for ob in obstacles if not isinstance(ob, Circle)]
    for i, ob in enumerate(others):
        if not isinstance(ob, Obstacle):
            raise ValueError(f"obstacles[{i}] must be a planners obstacle; got {ob!r}")
    centers = np.array([c.center for c in circles], dtype=np.float64).reshape(-1, 2)
    radii = np.array([c.radius for c in circles], dtype=np.float64)
    return centers, radii, others


def nearest_surface(
    positions: Any,
    obstacles: Any,
    bounds: Any,
    agent_radius: float,
    agents: bool = True,
    start: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ρ_n, its gradient in x_n and the nearest agent (or -1), surface to surface.

    ρ_n = min( min_trees (|x_n - c| - R - r), min_m≠n (|x_n - x_m| - 2 r), walls - r ),
    r the agent radius. Circles are handled in closed form; other obstacle shapes through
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
    X = as_points(positions, "positions")
    n = X.shape[0]
    r = float(agent_radius)
    if not (math.isfinite(r) and r >= 0):
        raise ValueError(f"agent_radius must be a finite number >= 0; got {agent_radius!r}")
    if start is None:
        rho = np.full(n, np.inf)
        grad = np.zeros((n, 2))
        neighbour = np.full(n, -1, dtype=np.int64)
    else:
        rho, grad, neighbour = (np.array(a) for a in start)
        if rho.shape != (n,) or grad.shape != (n, 2) or neighbour.shape != (n,):
            raise ValueError("start must be an earlier result for the same positions")

    def take(candidate: np.ndarray, direction: np.ndarray, who: np.ndarray | None) -> None:
        better = candidate < rho
        rho[better] = candidate[better]
        grad[better] = direction[better]
        neighbour[better] = -1 if who is None else who[better]

    centers, radii, others = _split_obstacles(obstacles if start is None else ())
    if centers.shape[0]:
        diff = X[:, None, :] - centers[None, :, :]
        dist = np.sqrt(np.einsum("ntd,ntd->nt", diff, diff))
        k = np.argmin(dist - radii[None, :], axis=1)
        rows = np.arange(n)
        d = dist[rows, k]
        unit = diff[rows, k] / np.maximum(d, 1e-12)[:, None]
        take(d - radii[k] - r, unit, None)
    h = 1e-5
    for ob in others:
        sd = ob.signed_distance(X)
        ex, ey = np.array([h, 0.0]), np.array([0.0, h])
        gx = (ob.signed_distance(X + ex) - ob.signed_distance(X - ex)) / (2 * h)
        gy = (ob.signed_distance(X + ey) - ob.signed_distance(X - ey)) / (2 * h)
        take(sd - r, np.stack([gx, gy], axis=1), None)
    if bounds is not None and start is None:
        (x0, y0), (x1, y1) = np.asarray(bounds, dtype=np.float64)
        walls = np.stack([X[:, 0] - x0, x1 - X[:, 0], X[:, 1] - y0, y1 - X[:, 1]], axis=1)
        normals = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        k = np.argmin(walls, axis=1)
        take(walls[np.arange(n), k] - r, normals[k], None)
    if agents and n > 1:
        dist, idx = cKDTree(X).query(X, k=2)
        # the nearest other agent (column 0 is usually the agent itself, unless two coincide)
        other = idx[:, 0] != np.arange(n)
        m = np.where(other, idx[:, 0], idx[:, 1])
        d = np.where(other, dist[:, 0], dist[:, 1])
        diff = X - X[m]
        unit = diff / np.maximum(d, 1e-12)[:, None]
        take(d - 2 * r, unit, m)
    return rho, grad, neighbour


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
    X = as_points(positions, "positions")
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


# -- our addition: the mean flow toward the planned components ----------------------------


def responsibilities(positions: Any, weights: Any, means: Any, covariances: Any) -> np.ndarray:
    """γ_ni ∝ w_i φ(x_n | μ_i, Σ_i): which planned Gaussian component each agent follows, (N, K)."""
    X = as_points(positions, "positions")
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    mu = np.asarray(means, dtype=np.float64).reshape(-1, 2)
    cov = np.asarray(covariances, dtype=np.float64).reshape(-1, 2, 2)
    try:  # Cholesky of the precisions: a covariance that is not SPD fails there, at no cost
        log_phi = log_gaussian(X, mu, cov)
    except np.linalg.LinAlgError as exc:
        raise ValueError(f"covariances must be positive definite; got {cov.tolist()}") from exc
    logp = log_phi + np.log(np.maximum(w, 1e-300))[None, :]
    logp -= logp.max(axis=1, keepdims=True)
    gamma = np.exp(logp)
    return gamma / gamma.sum(axis=1, keepdims=True)


def mean_flow(
    positions: Any,
    weights: Any,
    means: Any,
    covariances: Any,
    radius: float,
) -> np.ndarray:
    """A pull toward the responsible planned component, zero inside its ``radius`` ellipse.

    With γ_ni the responsibility of Gaussian component i for agent n (weights w_i, means
    μ_i, covariances Σ_i of the planned mixture) and d_ni = ||x_n - μ_i||_{Σ_i^-1} the
    Mahalanobis distance, the flow is

        v_n = -Σ_i γ_ni (x_n - μ_i) max(0, 1 - radius / d_ni),

    which moves an agent straight to the boundary of the ellipse d = radius and is zero
    inside. This term is not in the paper (see the module notes).

    Returns
    -------
    ndarray, shape (N, 2)
        A displacement in metres; multiplied by ``flow_gain`` (1/s) it is a velocity.
    """
    X = as_points(positions, "positions")
    mu = np.asarray(means, dtype=np.float64).reshape(-1, 2)
    cov = np.asarray(covariances, dtype=np.float64).reshape(-1, 2, 2)
    gamma = responsibilities(X, weights, mu, cov)
    diff = X[:, None, :] - mu[None, :, :]
    prec = np.linalg.inv(cov)
    d = np.sqrt(np.maximum(np.einsum("nki,kij,nkj->nk", diff, prec, diff), 0.0))
    scale = np.maximum(0.0, 1.0 - radius / np.maximum(d, 1e-12))
    return -np.einsum("nk,nkd->nd", gamma * scale, diff)


def safety_filter(
    velocity: Any,
    positions: Any,
    obstacles: Any,
    bounds: Any,
    agent_radius: float,
    dt: float,
    margin: float,
    surface: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Cut the velocity toward the nearest tree or wall so one period keeps ``margin``.

    With ρ_n the clearance to the nearest tree or wall and n̂_n the unit normal pointing
    away from it, the inward speed s_n = -v_n · n̂_n is limited to max(0, ρ_n - margin) / dt
    by adding the excess along n̂_n; tangential motion is unchanged, so |v| never grows.
    This filter is our addition, not the paper's.

    Parameters
    ----------
    velocity : array-like, shape (N, 2)
        Velocities, m/s.
    positions : array-like, shape (N, 2)
    obstacles, bounds, agent_radius
        As for :func:`nearest_surface`.
    dt : float, > 0
        Control period, seconds.
    margin : float, >= 0
        Clearance to keep, metres.
    surface : (rho, grad, neighbour), optional
        A ready ``nearest_surface(..., agents=False)`` result for these positions.

    Returns
    -------
    ndarray, shape (N, 2)
    """
    v = np.array(velocity, dtype=np.float64)
    if surface is None:
        surface = nearest_surface(positions, obstacles, bounds, agent_radius, agents=False)
    rho, normal, _ = surface
    if not np.isfinite(rho).any():
        return v
    inward = -np.sum(v * normal, axis=1)
    allowed = np.maximum(rho - margin, 0.0) / dt
    excess = np.where(np.isfinite(rho), np.maximum(inward - allowed, 0.0), 0.0)
    return v + excess[:, None] * normal


def saturate(velocity: Any, max_speed: float) -> np.ndarray:
    """Commands in the unit disc: velocity / max_speed, shrunk to norm 1 keeping direction.

    Parameters
    ----------
    velocity : array-like, shape (N, 2)
        Desired velocities, m/s.
    max_speed : float, > 0
        The agents' top speed, m/s.

    Returns
    -------
    ndarray of float32, shape (N, 2)
        Commands with norm at most 1 (so inside the action box [-1, 1]^2).
    """
    v = np.asarray(velocity, dtype=np.float64) / float(max_speed)
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    v = v / np.maximum(norm, 1.0)
    return np.clip(v, -1.0, 1.0).astype(np.float32)


# -- the controller ------------------------------------------------------------------------


def _skewing_on(reference: Any, grid: Quadrature) -> np.ndarray:
    """Q of the reference's own occupancy map at the grid points, shape (M,).

    The reference may live on a different map than the controller (GMM-APF plans plain
    Gaussians on the obstacle-free map); its quadrature grid is cached per map, so this is
    free after the first call when both grids coincide.
    """
    occupancy = getattr(reference, "occupancy", None)
    if occupancy is None:
        return np.ones(grid.points.shape[0])
    quad = occupancy.quadrature(grid.resolution)
    if quad.shape == grid.shape and np.allclose(quad.points[[0, -1]], grid.points[[0, -1]]):
        return quad.free
    return occupancy.free_probability(grid.points)


def planned_density_on_grid(reference: Any, grid: Quadrature) -> np.ndarray:
    """The planned density p at the grid's cell centres, shape grid.shape (0 in trees).

    Parameters
    ----------
    reference : SkewNormalMixture
        The planned density now (anything with ``score_samples(X)`` returning log p).
    grid : Quadrature

    Returns
    -------
    ndarray, shape (ny, nx)
    """
    if all(hasattr(reference, a) for a in ("weights_", "means_", "covariances_")) and hasattr(
        reference, "log_normalizers_"
    ):
        # p = Q Σ_i w_i φ_i / c_i (the BRF-SNMM), with Q cached on the grid: no signed
        # distances per step.
        w = np.asarray(reference.weights_, dtype=np.float64)
        means = np.asarray(reference.means_, dtype=np.float64)
        log_terms = log_gaussian(grid.points, means, np.asarray(reference.covariances_))
        log_terms += np.log(w)[None, :] - np.asarray(reference.log_normalizers_)[None, :]
        top = log_terms.max(axis=1, keepdims=True)
        p = np.exp(top[:, 0]) * np.exp(log_terms - top).sum(axis=1) * _skewing_on(reference, grid)
        return p.reshape(grid.shape)
    logp = np.asarray(reference.score_samples(grid.points), dtype=np.float64)
    if logp.shape != (grid.points.shape[0],) or np.isnan(logp).any():
        raise ValueError(
            "reference.score_samples must return one finite or -inf log density per grid "
            f"point; got shape {logp.shape}"
        )
    return np.exp(logp).reshape(grid.shape)


@dataclass(frozen=True, eq=False)
class PlannedMixture:
    """The planned density at one time, by its parameters: p = Q Σ_i w_i φ_i / c_i.

    Reading the parameters straight from a re-timed ``DensityTrajectory`` avoids building a
    ``SkewNormalMixture`` (and its fine-grid normalisers) every control period; the
    controller normalises on its own grid.

    Parameters
    ----------
    weights : ndarray, shape (K,)
    means : ndarray, shape (K, 2)
    covariances : ndarray, shape (K, 2, 2)
    skewed : bool
        True for a BRF-SNMM (Q of the map's obstacles); False for a plain Gaussian mixture
        on the workspace (GMM-APF).
    mean_velocities : ndarray, shape (K, 2), optional
        dμ_i/dt of the plan now, m/s (zero when the plan has ended); None if unknown.
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    skewed: bool = True
    mean_velocities: np.ndarray | None = None

    def __post_init__(self) -> None:
        w = np.asarray(self.weights, dtype=np.float64).reshape(-1)
        mu = np.asarray(self.means, dtype=np.float64)
        cov = np.asarray(self.covariances, dtype=np.float64)
        k = w.shape[0]
        if mu.shape != (k, 2) or cov.shape != (k, 2, 2):
            raise ValueError(
                f"PlannedMixture needs weights (K,), means (K, 2), covariances (K, 2, 2); got "
                f"{w.shape}, {mu.shape}, {cov.shape}"
            )
        if not (np.isfinite(w).all() and np.isfinite(mu).all() and np.isfinite(cov).all()):
            raise ValueError("PlannedMixture parameters hold NaN or infinite values")
        cov = check_covariances(cov, k, "PlannedMixture.covariances")
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "means", mu)
        object.__setattr__(self, "covariances", cov)
        object.__setattr__(self, "skewed", bool(self.skewed))
        if self.mean_velocities is not None:
            v = np.asarray(self.mean_velocities, dtype=np.float64)
            if v.shape != (k, 2) or not np.isfinite(v).all():
                raise ValueError(
                    f"PlannedMixture.mean_velocities must be finite of shape ({k}, 2); got "
                    f"shape {v.shape}"
                )
            object.__setattr__(self, "mean_velocities", v)

    @classmethod
    def from_trajectory(cls, trajectory: Any, t: int) -> PlannedMixture:
        """The density of a re-timed trajectory after ``t`` control periods (held at the end).

        ``mean_velocities`` is the forward difference (μ(t+1) - μ(t)) / (time(t+1) - time(t))
        when the trajectory carries ``times``, zero once the plan has ended.
        """
        T = trajectory.means.shape[0]
        k = min(int(t), T - 1)
        velocities = None
        times = getattr(trajectory, "times", None)
        if times is not None:
            if k + 1 < T and times[k + 1] > times[k]:
                span = float(times[k + 1] - times[k])
                velocities = (trajectory.means[k + 1] - trajectory.means[k]) / span
            else:
                velocities = np.zeros_like(trajectory.means[k])
        return cls(
            trajectory.weights[k],
            trajectory.means[k],
            trajectory.covariances[k],
            skewed=trajectory.skewed,
            mean_velocities=velocities,
        )

    @classmethod
    def from_mixture(cls, mixture: Any) -> PlannedMixture:
        """The parameters of a fitted ``SkewNormalMixture``.

        ``skewed`` is whether the mixture's own map blocks anything (on its quadrature grid):
        False for a mixture on an obstacle-free map, such as GMM-APF's
        ``trajectory.at(k)`` or ``env.reference``. A skewed density is then skewed by the
        controller's map, which must be the same.
        """
        free = mixture.occupancy.quadrature(mixture.resolution).free
        skewed = bool(np.any(free < 1.0))
        return cls(mixture.weights_, mixture.means_, mixture.covariances_, skewed=skewed)

    def density_on_grid(self, grid: Quadrature) -> np.ndarray:
        """P on the grid's cell centres, normalised on that grid, shape grid.shape.

        c_i = Σ_grid φ_i Q ΔA (the paper's quadrature), Q the grid's skewing function when
        ``skewed`` and 1 otherwise; evaluated by the planners' own
        ``planners.potentials.grid_log_densities``.

        Raises
        ------
        ValueError
            If a component has no mass on the free part of the grid.
        """
        if self.skewed:
            keep = grid.free > 0
            points, log_q = grid.points[keep], np.log(grid.free[keep])
        else:
            keep, points, log_q = slice(None), grid.points, None
        _, f, _ = grid_log_densities(
            points,
            log_q,
            grid.cell_area,
            self.means,
            precision_cholesky(self.covariances),
            name="planned component",
        )
        out = np.zeros(grid.points.shape[0])
        out[keep] = self.weights @ f
        return out.reshape(grid.shape)


class PotentialFieldController:
    """The microscopic controller on a known map: positions and a planned density in, commands out.

    Parameters
    ----------
    obstacles : sequence of planners obstacles
        The trees.
    bounds : ((x_min, y_min), (x_max, y_max))
        The walled workspace; its quadrature grid carries U_Att.
    agent_radius : float, >= 0
        Radius of an agent's disc, metres.
    max_speed : float, > 0
        Top speed, m/s: a descent velocity of this size is a command of norm 1.
    control_period : float, > 0
        Seconds between commands (for the safety filter).
    config : PotentialFieldConfig, optional
    occupancy : OccupancyMap, optional
        The map whose quadrature grid to use; built from ``obstacles`` and ``bounds`` if
        omitted.
    """

    def __init__(
        self,
        obstacles: Any,
        bounds: Any,
        agent_radius: float,
        max_speed: float,
        control_period: float,
        config: PotentialFieldConfig | None = None,
        occupancy: Any = None,
    ) -> None:
        from planners.occupancy import OccupancyMap

        self.config = PotentialFieldConfig() if config is None else config
        if not isinstance(self.config, PotentialFieldConfig):
            raise ValueError(f"config must be a PotentialFieldConfig; got {config!r}")
        self.obstacles = tuple(obstacles)
        self.occupancy = OccupancyMap(self.obstacles, bounds) if occupancy is None else occupancy
        self.bounds = self.occupancy.bounds
        r = float(agent_radius)
        if not (math.isfinite(r) and r >= 0):
            raise ValueError(f"agent_radius must be a finite number >= 0; got {agent_radius!r}")
        self.agent_radius = r
        s = float(max_speed)
        if not (math.isfinite(s) and s > 0):
            raise ValueError(f"max_speed must be a positive number; got {max_speed!r}")
        self.max_speed = s
        dt = float(control_period)
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"control_period must be a positive number; got {control_period!r}")
        self.control_period = dt
        self.grid = self.occupancy.quadrature(self.config.resolution)

    def velocities(self, positions: Any, reference: Any) -> np.ndarray:
        """The descent velocity of every agent, before saturation, shape (N, 2), m/s.

        ``reference`` is the planned density now: a :class:`PlannedMixture` or a fitted
        ``planners.SkewNormalMixture``.

        v_n = -g_Att N ∂U_Att/∂x_n - g_CA ∂U_CA/∂x_n + g_flow flow_n + g_ff Σ_i γ_ni dμ_i/dt
        (see the module notes).
        """
        X = as_points(positions, "positions")
        return self._velocities(X, reference, self._surfaces(X))

    def _surfaces(self, X: np.ndarray) -> tuple[tuple, tuple]:
        """Nearest tree-or-wall surfaces, and nearest surfaces including other agents."""
        fixed = nearest_surface(X, self.obstacles, self.bounds, self.agent_radius, agents=False)
        full = nearest_surface(X, self.obstacles, self.bounds, self.agent_radius, start=fixed)
        return fixed, full

    def _velocities(self, X: np.ndarray, reference: Any, surfaces: tuple) -> np.ndarray:
        c = self.config
        v = np.zeros_like(X)
        if isinstance(reference, PlannedMixture):
            weights, means, covariances = reference.weights, reference.means, reference.covariances
        else:
            weights, means = reference.weights_, reference.means_
            covariances = reference.covariances_
        if c.attraction_gain > 0:
            planned = (
                reference.density_on_grid(self.grid)
                if isinstance(reference, PlannedMixture)
                else planned_density_on_grid(reference, self.grid)
            )
            grad, _ = attraction_gradient(X, planned, self.grid, c.bandwidth)
            v -= c.attraction_gain * X.shape[0] * grad
        if c.avoidance_gain > 0:
            repulsion = -c.avoidance_gain * avoidance_gradient(
                X,
                self.obstacles,
                self.bounds,
                self.agent_radius,
                c.rho_0,
                c.rho_min,
                surface=surfaces[1],
            )
            # Step limit: within one control period the repulsion may carry an agent at
            # most back to ρ_0 (half the gap to a neighbour moving the other way), so the
            # discrete-time descent does not overshoot and oscillate.
            rho = surfaces[1][0]
            cap = np.maximum(c.rho_0 - rho, 0.0) / (2.0 * self.control_period)
            norm = np.linalg.norm(repulsion, axis=1)
            repulsion *= (np.minimum(norm, cap) / np.maximum(norm, 1e-300))[:, None]
            v += repulsion
        if c.flow_gain > 0:
            v += c.flow_gain * mean_flow(X, weights, means, covariances, c.flow_radius)
        mean_velocities = getattr(reference, "mean_velocities", None)
        if c.feedforward_gain > 0 and mean_velocities is not None:
            gamma = responsibilities(X, weights, means, covariances)
            v += c.feedforward_gain * gamma @ mean_velocities
        return v

    def commands(self, positions: Any, reference: Any) -> np.ndarray:
        """Actions in [-1, 1]^2, shape (N, 2) float32.

        The descent velocity is saturated at top speed keeping its direction, passed
        through :func:`safety_filter`, and divided by the top speed.
        """
        X = as_points(positions, "positions")
        surfaces = self._surfaces(X)
        v = self._velocities(X, reference, surfaces)
        v = saturate(v, self.max_speed) * self.max_speed
        v = safety_filter(
            v,
            X,
            self.obstacles,
            self.bounds,
            self.agent_radius,
            self.control_period,
            self.config.safety_margin,
            surface=surfaces[0],
        )
        return saturate(v, self.max_speed)


class PotentialFieldPolicy:
    """The paper's microscopic controller as a policy for ``swarm_env.forest_v0``.

    ``policy = PotentialFieldPolicy(env)``, then every step ``actions = policy(observations)``.
    The KDE term needs every agent's position, so the policy reads the env's global state
    (``env.positions``) and the planned density now (``env.trajectory`` at ``env.t``; the
    forest's goal when the env has no reference); the observations only give the live
    agents' names. All agents are computed together: no loop over agents.

    Parameters
    ----------
    env : swarm_env.forest_env.ForestEnv
        A reset environment (the policy reads its forest and configuration at construction).
    config : PotentialFieldConfig, optional
        Gains, bandwidth, ρ_0, grid resolution; the defaults are tuned for Experiment B.
    """

    def __init__(self, env: Any, config: PotentialFieldConfig | None = None) -> None:
        self.env = env
        forest = env.forest
        cfg = env.config
        self.controller = PotentialFieldController(
            forest.trees,
            forest.bounds,
            agent_radius=cfg.agent_radius,
            max_speed=cfg.max_speed,
            control_period=cfg.control_period,
            config=config,
            occupancy=forest.occupancy,
        )
        self.config = self.controller.config
        self._goal = PlannedMixture.from_mixture(forest.goal)
        self._index = {a: i for i, a in enumerate(env.possible_agents)}

    def reference(self) -> PlannedMixture:
        """The planned density the controller follows now."""
        trajectory = getattr(self.env, "trajectory", None)
        if trajectory is None:
            return self._goal
        return PlannedMixture.from_trajectory(trajectory, self.env.t)

    def actions(self) -> np.ndarray:
        """Commands for all agents in ``env.possible_agents`` order, shape (n_agents, 2)."""
        return self.controller.commands(self.env.positions, self.reference())

    def __call__(self, observations: dict[str, Any]) -> dict[str, np.ndarray]:
        """Actions for the agents in ``observations`` (the live agents), each shape (2,)."""
        unknown = [a for a in live_agents(observations) if a not in self._index]
        if unknown:
            raise ValueError(f"observations name unknown agents {unknown[:5]}")
        A = self.actions()
        return {a: A[self._index[a]] for a in observations}
