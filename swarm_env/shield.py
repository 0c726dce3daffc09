"""A safety shield for any controller: each command projected onto one period of clearance.

Every control period each agent's commanded velocity u_n (m/s) is replaced by the nearest
velocity, in the Euclidean norm, that keeps one control period dt of clearance from the
trees, the walls and the neighbours:

    minimise |u - u_n|^2  subject to  a_k . u >= b_k (every constraint k),  |u| <= max_speed.

The constraints are discrete-time control barrier functions. With h the gap between the
agent's disc and a surface and m the margin to keep, the one-period model x' = x + u dt and
its first-order gap h' = h + dt a . u (a the unit normal pointing away from the surface) ask

    h' - m >= (1 - γ) (h - m),   that is   a . u >= -γ (h - m) / dt,

with γ in (0, 1] the class-K gain: only the approaching component of u is removed, at most
what brings the gap to m within one period when γ = 1 (closer than m the constraint asks to
move away at γ (m - h) / dt). For a tree the true predicted gap |x' - c| - R - r is never
smaller than the first-order one (the distance to a disc is convex), for a wall they are
equal. Between agents i and j (a = n_ij, the unit vector from j to i, h = |x_i - x_j| - 2r)
the pair's constraint a . (u_i - u_j) >= B = -γ (h - m_a) / dt is split as ORCA splits it:
each agent predicts the other at its current velocity v (the env's) and takes half of the
change the pair needs, a . u_i >= (B + a . (v_i + v_j)) / 2. When both agents wear the
shield their two constraints add up to the pair's.

The projection is exact: in two dimensions the minimiser lies at u_n, at the projection onto
one constraint's line, at two lines' intersection, on the speed circle, or where a line
crosses the circle; :func:`project` enumerates these candidates for all agents at once and
keeps the nearest feasible one. A command that already satisfies every constraint is returned
unchanged (the same bits). When the constraints admit no velocity (an agent pressed between
surfaces closer than their margins), the requests to move away (b_k > 0) are scaled by the
largest common factor θ in [0, 1] that admits one (θ = 0 always does: u = 0), found to
within 1/256, and the command is projected onto that set: the nearest velocity that approaches
no surface too close and moves away as much as the others allow. Tangential motion survives
by construction: the projection removes only components along the constraints' normals.

:func:`project_one` is the closed form for one constraint; :func:`shield_velocities` builds
the constraints from a step's :class:`~swarm_env.sensing.Sensed` and projects.
:func:`shield_actions` does the same for the env's action commands.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from planners.validation import check_float, check_int
from swarm_env.actions import velocity_array
from swarm_env.env_state import observed_view
from swarm_env.sensing import Sensed

__all__ = [
    "ShieldConfig",
    "agent_constraints",
    "env_scene",
    "project",
    "project_one",
    "shield_actions",
    "shield_step",
    "shield_velocities",
    "tree_constraints",
    "wall_constraints",
]

#: The common factor θ of infeasible rows: a grid of this many values a round ...
THETA_GRID = 16
#: ... and this many rounds, each refining the last: θ to within 16**-2 = 1/256.
THETA_ROUNDS = 2


@dataclasses.dataclass(frozen=True)
class ShieldConfig:
    """The shield's settings.

    Parameters
    ----------
    margin : float, >= 0
        Clearance m to keep from trees and walls after one period, metres.
    agent_margin : float, >= 0
        Clearance m_a to keep between two agents' discs, metres.
    gain : float, in (0, 1]
        γ, the class-K gain: the gap above the margin may shrink by at most this fraction a
        period (1: all the way to the margin). 0.5 was chosen over 1 on validation layouts
        (``agents.benchmark.VALIDATION_SUITE``), never on the held-out suite.
    k_trees : int, >= 0
        Nearest trees constrained (at most the env's sensed trees).
    k_agents : int, >= 0
        Nearest other agents constrained (at most the env's sensed neighbours).
    walls : bool
        Whether the workspace walls are constrained (the nearer wall in x and in y).
    """

    margin: float = 0.02
    agent_margin: float = 0.01
    gain: float = 0.5
    k_trees: int = 2
    k_agents: int = 2
    walls: bool = True

    def __post_init__(self) -> None:
        check_float(self.margin, "margin", low=0.0)
        check_float(self.agent_margin, "agent_margin", low=0.0)
        check_float(self.gain, "gain", low=0.0, high=1.0, low_open=True)
        check_int(self.k_trees, "k_trees", low=0)
        check_int(self.k_agents, "k_agents", low=0)
        if not isinstance(self.walls, bool):
            raise ValueError(f"walls must be a bool; got {self.walls!r}")


def _unit(d: np.ndarray, norm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors d / norm (last axis), and where norm is too small to give a direction."""
    degenerate = norm < 1e-12
    return d / np.where(degenerate, 1.0, norm)[..., None], degenerate


def tree_constraints(
    sensed: Sensed, agent_radius: float, dt: float, margin: float, gain: float, k: int
) -> tuple[np.ndarray, np.ndarray]:
    """Constraints a . u >= b of the k nearest trees: a = (x - c) / |x - c|, b = -γ (h - m) / dt.

    h = |x - c| - R - r. A tree whose centre is the agent's own gives no direction and no
    constraint (a = 0, b = -inf).

    Returns
    -------
    a : ndarray, shape (n, k, 2)
    b : ndarray, shape (n, k)
    """
    k = min(k, sensed.tree_gaps.shape[1])
    a, degenerate = _unit(sensed.tree_away[:, :k], sensed.tree_distances[:, :k])
    h = sensed.tree_gaps[:, :k] - agent_radius
    b = -gain * (h - margin) / dt
    return _drop(a, b, degenerate)


def wall_constraints(
    positions: np.ndarray, bounds: Any, agent_radius: float, dt: float, margin: float, gain: float
) -> tuple[np.ndarray, np.ndarray]:
    """Constraints a . u >= b of the nearer wall in x and in y (the far ones never bind).

    Returns
    -------
    a : ndarray, shape (n, 2, 2)
        Inward wall normals.
    b : ndarray, shape (n, 2)
        -γ (h - m) / dt with h the disc's gap to that wall.
    """
    (x0, y0), (x1, y1) = np.asarray(bounds, dtype=np.float64)
    X = positions
    n = X.shape[0]
    a = np.zeros((n, 2, 2))
    h = np.empty((n, 2))
    for axis, (lo, hi) in enumerate(((x0, x1), (y0, y1))):
        low_gap, high_gap = X[:, axis] - lo, hi - X[:, axis]
        low = low_gap <= high_gap
        a[:, axis, axis] = np.where(low, 1.0, -1.0)
        h[:, axis] = np.where(low, low_gap, high_gap) - agent_radius
    return a, -gain * (h - margin) / dt


def agent_constraints(
    positions: np.ndarray,
    velocities: np.ndarray,
    sensed: Sensed,
    agent_radius: float,
    dt: float,
    margin: float,
    gain: float,
    k: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Constraints a . u_i >= b of the k nearest agents j: agent i's half of each pair's.

    a = (x_i - x_j) / |x_i - x_j|, B = -γ (|x_i - x_j| - 2r - m_a) / dt and
    b = (B + a . (v_i + v_j)) / 2 (see the module notes). Coincident agents give no
    direction and no constraint.

    Returns
    -------
    a : ndarray, shape (n, k, 2)
    b : ndarray, shape (n, k)
    """
    k = min(k, sensed.neighbour_index.shape[1])
    j = sensed.neighbour_index[:, :k]
    d = sensed.neighbour_distances[:, :k]
    a, degenerate = _unit(positions[:, None, :] - positions[j], d)
    B = -gain * (d - 2.0 * agent_radius - margin) / dt
    b = 0.5 * (B + np.sum(a * (velocities[:, None, :] + velocities[j]), axis=2))
    return _drop(a, b, degenerate)


def _drop(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Constraints under ``mask`` become a = 0, b = -inf (always satisfied)."""
    if mask.any():
        a = np.where(mask[..., None], 0.0, a)
        b = np.where(mask, -np.inf, b)
    return a, b


def project_one(u: Any, a: Any, b: Any, max_speed: float | None = None) -> np.ndarray:
    """The closed form for one constraint: the nearest v to u with a . v >= b (and |v| <= V).

    Without a speed limit, v = u + max(b - a . u, 0) a (a a unit vector). With one, if
    that point lies outside the disc |v| <= V the answer is the end of the chord
    {a . v = b, |v| <= V} on u's side, b a + sqrt(V^2 - b^2) s t with t ⊥ a and s the sign
    of u . t; if the line misses the disc (b > V), V a, the feasible-most velocity (the
    request scaled by θ = V / b, as in :func:`project`).

    Parameters
    ----------
    u : array-like, shape (n, 2)
        Commanded velocities, m/s, inside the disc when ``max_speed`` is given.
    a : array-like, shape (n, 2)
        Unit normals (or zero: no constraint).
    b : array-like, shape (n,)
    max_speed : float, optional
        V, m/s.

    Returns
    -------
    ndarray, shape (n, 2)
    """
    u = np.asarray(u, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    excess = np.maximum(b - np.sum(a * u, axis=1), 0.0)
    v = u + excess[:, None] * a
    if max_speed is None:
        return v
    V = float(max_speed)
    outside = (excess > 0.0) & (np.sum(v * v, axis=1) > V * V)
    if outside.any():
        bb = np.minimum(b[outside], V)
        t = np.stack([-a[outside, 1], a[outside, 0]], axis=1)
        side = np.where(np.sum(u[outside] * t, axis=1) < 0.0, -1.0, 1.0)
        half = np.sqrt(np.maximum(V * V - bb * bb, 0.0))
        v[outside] = bb[:, None] * a[outside] + (side * half)[:, None] * t
    return v


def _candidates(u: np.ndarray, a: np.ndarray, b: np.ndarray, V: float) -> np.ndarray:
    """Every point where the minimiser can lie, shape (n, C, 2) (NaN: none there)."""
    K = b.shape[1]
    dot = np.einsum("nkd,nd->nk", a, u)
    norm = np.sqrt(np.sum(u * u, axis=1))
    parts = [u[:, None, :], (u * np.minimum(1.0, V / np.maximum(norm, 1e-300))[:, None])[:, None]]
    finite = np.isfinite(b)
    bf = np.where(finite, b, 0.0)
    on_line = u[:, None, :] + (bf - dot)[..., None] * a  # the foot of u on each line
    parts.append(np.where(finite[..., None], on_line, np.nan))
    if K >= 2:
        k, l = np.triu_indices(K, 1)
        ak, al, bk, bl = a[:, k], a[:, l], bf[:, k], bf[:, l]
        det = ak[..., 0] * al[..., 1] - ak[..., 1] * al[..., 0]
        ok = (np.abs(det) > 1e-12) & finite[:, k] & finite[:, l]
        det = np.where(ok, det, 1.0)
        x = (bk * al[..., 1] - bl * ak[..., 1]) / det
        y = (ak[..., 0] * bl - al[..., 0] * bk) / det
        parts.append(np.where(ok[..., None], np.stack([x, y], axis=-1), np.nan))
    t = np.stack([-a[..., 1], a[..., 0]], axis=-1)
    half2 = V * V - bf * bf
    ok = finite & (half2 >= 0.0) & (np.sum(a * a, axis=2) > 0.5)
    half = np.sqrt(np.maximum(half2, 0.0))[..., None]
    foot = bf[..., None] * a
    for s in (1.0, -1.0):
        parts.append(np.where(ok[..., None], foot + s * half * t, np.nan))
    return np.concatenate(parts, axis=1)


def _nearest_feasible(
    u: np.ndarray, a: np.ndarray, b: np.ndarray, V: float
) -> tuple[np.ndarray, np.ndarray]:
    """The exact projection where the set is not empty; (n, 2) and whether it was found."""
    c = _candidates(u, a, b, V)  # (n, C, 2)
    tol = 1e-9 * max(1.0, V)
    slack = np.einsum("nkd,ncd->nck", a, c) - b[:, None, :]  # (n, C, K)
    with np.errstate(invalid="ignore"):
        ok = (slack >= -tol).all(axis=2) & (np.sum(c * c, axis=2) <= (V + tol) ** 2)
    ok &= np.isfinite(c).all(axis=2)
    distance = np.where(ok, np.sum((np.where(ok[..., None], c, 0.0) - u[:, None]) ** 2, 2), np.inf)
    best = np.argmin(distance, axis=1)
    found = ok.any(axis=1)
    return c[np.arange(u.shape[0]), best], found


def project(u: Any, a: Any, b: Any, max_speed: float) -> tuple[np.ndarray, np.ndarray]:
    """The nearest velocity to each u_n with a_nk . v >= b_nk for all k and |v| <= V.

    Exact (see the module notes). Rows whose command already satisfies everything are
    returned bit for bit. Rows where no velocity does are solved with the requests to move
    away scaled by the largest θ in [0, 1] that admits one, b_k(θ) = min(b_k, θ b_k).

    Parameters
    ----------
    u : array-like, shape (n, 2)
        Commanded velocities, m/s.
    a : array-like, shape (n, K, 2)
        Unit normals (a zero row is no constraint).
    b : array-like, shape (n, K)
        Bounds, m/s (-inf: no constraint).
    max_speed : float, > 0
        V, m/s.

    Returns
    -------
    v : ndarray, shape (n, 2)
        The shielded velocities.
    feasible : ndarray, shape (n,) of bool
        Whether the constraints admitted a velocity as given (False: θ < 1 was used).
    """
    u = np.array(u, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    V = check_float(max_speed, "max_speed", low=0.0, low_open=True)
    n = u.shape[0]
    feasible = np.ones(n, dtype=bool)
    if n == 0 or b.shape[1] == 0:
        rows = np.flatnonzero(np.sum(u * u, axis=1) > V * V)
    else:
        with np.errstate(invalid="ignore"):
            violated = (np.einsum("nkd,nd->nk", a, u) < b).any(axis=1)
        rows = np.flatnonzero(violated | (np.sum(u * u, axis=1) > V * V))
    if rows.size == 0:
        return u, feasible
    ur, ar, br = u[rows], a[rows], b[rows]
    # Only constraints that can bind: a . v >= -V holds for every |v| <= V.
    live = br > -V
    width = int(live.sum(axis=1).max()) if br.size else 0
    order = np.argsort(~live, axis=1, kind="stable")[:, :width]
    ar = np.take_along_axis(ar, order[..., None], axis=1)
    br = np.take_along_axis(np.where(live, br, -np.inf), order, axis=1)
    v, found = _nearest_feasible(ur, ar, br, V)
    if not found.all():
        bad = np.flatnonzero(~found)
        v[bad] = _least_violating(ur[bad], ar[bad], br[bad], V)
        feasible[rows[bad]] = False
    u[rows] = v
    return u, feasible


def _least_violating(u: np.ndarray, a: np.ndarray, b: np.ndarray, V: float) -> np.ndarray:
    """Rows with no feasible velocity: the largest θ (a grid search), then the projection.

    The set shrinks as θ grows, so the feasible θ of a grid of :data:`THETA_GRID` values are
    the first ones; :data:`THETA_ROUNDS` rounds, each on the last feasible value's cell,
    find θ to within ``THETA_GRID ** -THETA_ROUNDS`` in that many calls.
    """
    m, g = u.shape[0], THETA_GRID
    stay, away = np.minimum(b, 0.0), np.maximum(b, 0.0)  # b(θ) = stay + θ away
    lo, width = np.zeros(m), 1.0
    steps = np.arange(1, g + 1) / g
    for _ in range(THETA_ROUNDS):
        theta = lo[:, None] + width * steps  # (m, g)
        bt = stay[:, None] + theta[..., None] * away[:, None]  # (m, g, K)
        _, found = _nearest_feasible(
            np.repeat(u, g, axis=0), np.repeat(a, g, axis=0), bt.reshape(m * g, -1), V
        )
        lo = lo + width * found.reshape(m, g).sum(axis=1) / g
        width /= g
    v, found = _nearest_feasible(u, a, stay + lo[:, None] * away, V)
    # θ = 0 is feasible in exact arithmetic (v = 0); should rounding say otherwise, stop.
    return np.where(found[:, None], v, 0.0)


def shield_velocities(
    velocity: Any,
    positions: Any,
    velocities: Any,
    sensed: Sensed,
    bounds: Any,
    *,
    agent_radius: float,
    control_period: float,
    max_speed: float,
    config: ShieldConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Commanded velocities (n, 2) projected onto one period of clearance (module notes).

    Parameters
    ----------
    velocity : array-like, shape (n, 2)
        The commanded velocities, m/s.
    positions, velocities : array-like, shape (n, 2)
        Every agent's centre (m) and current velocity (m/s): ``env.positions``,
        ``env.velocities``.
    sensed : swarm_env.sensing.Sensed
        The nearest trees and agents at ``positions`` (``env.sensing()``).
    bounds : ((x_min, y_min), (x_max, y_max))
        The walls.
    agent_radius, control_period, max_speed : float
        r (m), dt (s), V (m/s).
    config : ShieldConfig

    Returns
    -------
    v : ndarray, shape (n, 2)
    feasible : ndarray, shape (n,) of bool
        See :func:`project`.
    """
    if not isinstance(config, ShieldConfig):
        raise ValueError(f"config must be a ShieldConfig; got {config!r}")
    X = np.asarray(positions, dtype=np.float64)
    dt, r, c = control_period, agent_radius, config
    parts = [tree_constraints(sensed, r, dt, c.margin, c.gain, c.k_trees)]
    if c.walls:
        parts.append(wall_constraints(X, bounds, r, dt, c.margin, c.gain))
    if c.k_agents:
        Vn = np.asarray(velocities, dtype=np.float64)
        parts.append(agent_constraints(X, Vn, sensed, r, dt, c.agent_margin, c.gain, c.k_agents))
    a = np.concatenate([p[0] for p in parts], axis=1)
    b = np.concatenate([p[1] for p in parts], axis=1)
    return project(velocity, a, b, max_speed)


def shield_actions(
    actions: Any,
    positions: Any,
    velocities: Any,
    sensed: Sensed,
    bounds: Any,
    *,
    agent_radius: float,
    control_period: float,
    max_speed: float,
    config: ShieldConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """The env's action commands (n, 2) shielded: changed rows only, the rest untouched.

    A command ``a`` means the velocity ``max_speed * clip(a) / max(1, |clip(a)|)`` (the
    env's rule, :func:`swarm_env.actions.velocity_array`); that velocity is shielded with
    :func:`shield_velocities`, and rows it changed become the command ``v / max_speed``
    (norm at most 1). Rows it left alone keep the caller's values.

    Returns
    -------
    actions : ndarray of float32, shape (n, 2)
    changed : ndarray of bool, shape (n,)
        The rows the shield replaced.
    """
    A = np.asarray(actions)
    u = velocity_array(A, A.shape[0] if A.ndim == 2 else -1, max_speed)
    v, _ = shield_velocities(
        u,
        positions,
        velocities,
        sensed,
        bounds,
        agent_radius=agent_radius,
        control_period=control_period,
        max_speed=max_speed,
        config=config,
    )
    out = np.array(A, dtype=np.float32)
    changed = (v != u).any(axis=1)
    out[changed] = (v[changed] / max_speed).astype(np.float32)
    return out, changed


def env_scene(env: Any) -> dict[str, Any]:
    """The keyword arguments of :func:`shield_velocities` / :func:`shield_actions` for an env now.

    ``positions``, ``sensed`` of :func:`~swarm_env.env_state.observed_view` (under sensing
    noise what the agents observed), ``velocities``, ``bounds``, the agents' physics.
    """
    cfg = env.config
    view = observed_view(env)
    return {
        "positions": view.positions,
        "velocities": env.velocities,
        "sensed": view.sensing(),
        "bounds": env.forest.bounds,
        "agent_radius": cfg.agent_radius,
        "control_period": cfg.control_period,
        "max_speed": cfg.max_speed,
    }


def shield_step(env: Any, velocity: np.ndarray, config: ShieldConfig) -> np.ndarray:
    """The env's checked velocities (n, 2) shielded at the step's start, before the physics.

    What a forest env with ``shield=ShieldConfig(...)`` does to the commands of every step
    (``EnvConfig.shield``): :func:`shield_velocities` with the env's state at the step's
    start (:func:`env_scene`). Rows already keeping their clearance come back with the same
    bits.

    Parameters
    ----------
    env : swarm_env.ForestEnv
        A live env (the step's start).
    velocity : ndarray, shape (n_agents, 2)
        The step's velocities, m/s (``swarm_env.actions.velocity_array``'s).
    config : ShieldConfig

    Returns
    -------
    ndarray, shape (n_agents, 2)
        The velocities the physics executes.
    """
    v, _ = shield_velocities(velocity, **env_scene(env), config=config)
    return v
