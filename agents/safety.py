"""Discrete-time safeguards and the action box: our additions beyond the paper.

The paper's control is continuous; ours acts once per control period dt. Three steps keep
the discrete commands safe and inside the env's action space [-1, 1]^2:

- :func:`limit_step`: the repulsion may carry an agent at most back to ρ_0 within one period
  (half the gap to a neighbour moving the other way), |v_n| <= max(ρ_0 - ρ_n, 0) / (2 dt),
  so the discrete-time descent does not overshoot and oscillate;
- :func:`safety_filter`: the velocity toward the nearest tree or wall is cut so that one
  period keeps ``margin`` of clearance, inward speed <= max(0, ρ_n - margin) / dt, leaving
  the tangential part: agents slide around trees;
- :func:`saturate`: the velocity is divided by the top speed and shrunk to the unit disc
  keeping its direction.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.avoidance import nearest_surface
from swarm_env.shield import project_one

__all__ = ["limit_step", "safety_filter", "saturate"]


def limit_step(repulsion: np.ndarray, rho: np.ndarray, rho_0: float, dt: float) -> np.ndarray:
    """The repulsion shrunk, keeping its direction, to |v_n| <= max(ρ_0 - ρ_n, 0) / (2 dt).

    Parameters
    ----------
    repulsion : ndarray, shape (N, 2)
        Repulsive velocities, m/s (modified in place and returned).
    rho : ndarray, shape (N,)
        Distance to the nearest surface (trees, walls and other agents), metres.
    rho_0 : float
        ρ_0, metres.
    dt : float
        Control period, seconds.

    Returns
    -------
    ndarray, shape (N, 2)
    """
    cap = np.maximum(rho_0 - rho, 0.0) / (2.0 * dt)
    norm = np.linalg.norm(repulsion, axis=1)
    repulsion *= (np.minimum(norm, cap) / np.maximum(norm, 1e-300))[:, None]
    return repulsion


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
    This filter is our addition, not the paper's. It is the one-constraint closed form of
    the shield (:func:`swarm_env.shield.project_one`) for the nearest tree or wall, with
    gain 1 and no request to move away (bound -max(ρ_n - margin, 0) / dt <= 0); the
    shield (:mod:`swarm_env.shield`) constrains several trees, walls and agents at once.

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
    bound = np.where(np.isfinite(rho), -(np.maximum(rho - margin, 0.0) / dt), -np.inf)
    return project_one(v, normal, bound)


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
