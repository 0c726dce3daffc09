"""The paper's microscopic control: each agent descends U_MC = g_Att U_Att + g_CA U_CA.

The paper (Section IV-C, eqs. for U_MC, U_Att and U_CA) steers every agent down the potential

    U_MC(t) = g_Att U_Att(t) + g_CA U_CA(t),

with U_Att the attraction of a kernel density estimate of the agents to the planned density
(:mod:`agents.attraction`) and U_CA the repulsion from the nearest obstacle or agent surface
(:mod:`agents.avoidance`). :class:`PotentialFieldController` commands, for every agent n,

    v_n = -g_Att N ∂U_Att/∂x_n - g_CA ∂U_CA/∂x_n + g_flow flow_n + g_ff Σ_i γ_ni dμ_i/dt,

where the last two terms are our additions beyond the paper (:mod:`agents.flow`): a mean flow
toward the planned components for agents left far behind, and a feed-forward of the plan's
own velocity. The attraction is scaled by N so that a gain means the same thing for 30 or
3000 agents. The repulsion is step-limited, the descent velocity (m/s) is saturated at top
speed keeping its direction and passed through a safety filter, and divided by the top speed,
which is the env's action space [-1, 1]^2 (:mod:`agents.safety`; the paper's control is
continuous, ours discrete). All agents are computed together: no loop over agents.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.attraction import _attraction, _kde_window
from agents.avoidance import (
    _nearest_agents,
    _nearest_fixed,
    _split_obstacles,
    avoidance_gradient,
    tree_index,
)
from agents.config import PotentialFieldConfig
from agents.flow import _components, _mean_flow, _responsibilities
from agents.planned_density import planned_density_on_grid
from agents.safety import limit_step, safety_filter, saturate
from planners import PlannedMixture
from planners.occupancy import OccupancyMap
from planners.validation import check_float, check_points

__all__ = ["PotentialFieldController"]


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

    Notes
    -----
    The spatial index of the trees (``trees``, a :class:`swarm_env.sensing.TreeIndex`) is
    built once here; each step's nearest tree surfaces come from it. Each step costs
    O(N log N) in the agents (a k-d tree of them) plus the grid cells near them
    (:func:`agents.attraction.kde_window`) and near the planned components' means
    (their normalisers), whatever the size of the workspace.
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
        self.config = PotentialFieldConfig() if config is None else config
        if not isinstance(self.config, PotentialFieldConfig):
            raise ValueError(f"config must be a PotentialFieldConfig; got {config!r}")
        self.obstacles = tuple(obstacles)
        self.occupancy = OccupancyMap(self.obstacles, bounds) if occupancy is None else occupancy
        self.bounds = self.occupancy.bounds
        self.agent_radius = check_float(agent_radius, "agent_radius", low=0.0)
        self.max_speed = check_float(max_speed, "max_speed", low=0.0, low_open=True)
        self.control_period = check_float(control_period, "control_period", low=0.0, low_open=True)
        self.grid = self.occupancy.quadrature(self.config.resolution)
        self.trees = tree_index(self.obstacles, self.bounds)
        circles, self._others = _split_obstacles(self.obstacles)
        self._has_circles = bool(circles)
        self._walls = np.asarray(self.bounds, dtype=np.float64)

    def velocities(self, positions: Any, reference: Any) -> np.ndarray:
        """The descent velocity of every agent, before saturation, shape (N, 2), m/s.

        ``reference`` is the planned density now: a :class:`PlannedMixture` or a fitted
        ``planners.SkewNormalMixture``.

        v_n = -g_Att N ∂U_Att/∂x_n - g_CA ∂U_CA/∂x_n + g_flow flow_n + g_ff Σ_i γ_ni dμ_i/dt
        (the equation of the module docstring).
        """
        X = check_points(positions, "positions")
        return self._velocities(X, reference, self._surfaces(X))

    def _surfaces(self, X: np.ndarray, sensed: Any = None) -> tuple[tuple, tuple]:
        """Nearest tree-or-wall surfaces, and nearest surfaces including other agents.

        Other agents are looked for within ρ_0 only: beyond it the repulsion (φ' = 0) and
        its step limit (cap 0) do not depend on which surface is nearest, so the commands
        are those of the exact search. ``sensed`` (see :meth:`commands`) replaces the
        nearest-tree query and the k-d tree of the agents.
        """
        trees = self.trees if self._has_circles else None
        nearest_tree = nearest_agent = None
        if sensed is not None:
            if trees is not None:
                dist = np.maximum(sensed.tree_distances[:, 0], 1e-12)[:, None]
                nearest_tree = sensed.tree_gaps[:, 0], sensed.tree_away[:, 0] / dist
            if X.shape[0] > 1:
                nearest_agent = sensed.neighbour_distances[:, 0], sensed.neighbour_index[:, 0]
        r = self.agent_radius
        fixed = _nearest_fixed(X, r, trees, self._others, self._walls, nearest_tree)
        return fixed, _nearest_agents(X, r, fixed, self.config.rho_0, nearest_agent)

    def _attraction_gradient(self, X: np.ndarray, reference: Any) -> np.ndarray:
        """∂U_Att/∂x_n (N, 2) on the cells near the agents (:func:`agents.kde_window`)."""
        h = self.config.bandwidth
        window = _kde_window(X, self.grid, h)
        planned = planned_density_on_grid(reference, self.grid, window)
        return _attraction(X, planned, self.grid, h, window)[0]

    def _velocities(self, X: np.ndarray, reference: Any, surfaces: tuple) -> np.ndarray:
        c = self.config
        v = np.zeros_like(X)
        if X.shape[0] == 0:
            return v
        if isinstance(reference, PlannedMixture):
            weights, means, covariances = reference.weights, reference.means, reference.covariances
        else:
            weights, means = reference.weights_, reference.means_
            covariances = reference.covariances_
        if c.attraction_gain > 0:
            v -= c.attraction_gain * X.shape[0] * self._attraction_gradient(X, reference)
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
            v += limit_step(repulsion, surfaces[1][0], c.rho_0, self.control_period)
        mean_velocities = getattr(reference, "mean_velocities", None)
        feedforward = c.feedforward_gain > 0 and mean_velocities is not None
        if c.flow_gain > 0 or feedforward:
            mu, L = _components(means, covariances)
            gamma = _responsibilities(X, weights, mu, L)
            if c.flow_gain > 0:
                v += c.flow_gain * _mean_flow(X, gamma, mu, L, c.flow_radius)
            if feedforward:
                v += c.feedforward_gain * (gamma @ mean_velocities)
        return v

    def commands(self, positions: Any, reference: Any, sensed: Any = None) -> np.ndarray:
        """Actions in [-1, 1]^2, shape (N, 2) float32.

        The descent velocity is saturated at top speed keeping its direction, passed
        through :func:`safety_filter`, and divided by the top speed.

        ``sensed``, optional: a :class:`swarm_env.sensing.Sensed` at ``positions`` on these
        trees (``env.sensing()``, which an env forms for its observation anyway): its
        nearest tree surface and nearest other agent (column 0) stand in for this
        controller's own searches, with the same commands.
        """
        X = check_points(positions, "positions")
        surfaces = self._surfaces(X, sensed)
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
