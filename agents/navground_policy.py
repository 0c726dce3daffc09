"""navground's ORCA and HL behaviours as a third reference controller (the ``orca`` extra).

The paper's controller (:class:`agents.PotentialFieldPolicy`) is two ideas: the KDE
attraction (with our mean flow and feed-forward) that makes the swarm follow the planned
density, and the potential-field collision avoidance U_CA with its safety filter. This
policy keeps the first and hands the second to a peer: each agent's *preferred* velocity is
the paper's controller's descent velocity with its avoidance switched off
(``avoidance_gain=0``), saturated at top speed, and navground's behaviour (ORCA, optimal
reciprocal collision avoidance, or HL, the human-like heuristic) turns it into a collision-
free command among the agent's nearest neighbours, trees and the four walls. The comparison
with the paper's controller and with learned controllers is then on the same reference, the
same sensing (the env's ``sensing()``: the k nearest trees and other agents) and the same
metrics.

navground (MIT, https://github.com/idsia-robotics/navground) is an optional dependency:
``pip install 'snmm-swarm[orca]'``. Each agent is one navground ``Behavior`` with
omnidirectional kinematics (top speed ``max_speed``); a step sets its position, velocity,
target velocity and environment state (neighbours as discs with their velocities, trees as
static discs, walls as line segments), and calls ``compute_cmd(control_period)``. The loop
over agents is Python calling navground's C++ core: linear in the agents.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from agents._observations import live_agents
from agents.config import PotentialFieldConfig
from agents.controller import PotentialFieldController
from planners import PlannedMixture
from planners.validation import check_choice, check_float, check_int
from swarm_env.env_state import observed_view

__all__ = ["BEHAVIORS", "NavgroundConfig", "NavgroundPolicy", "require_navground"]

#: navground behaviours this policy drives, by the names the policy registry uses.
BEHAVIORS = {"orca": "ORCA", "hl": "HL"}


def require_navground() -> Any:
    """The navground ``core`` module, or a one-line ``ValueError`` saying how to install it."""
    try:
        from navground import core
    except ImportError:
        raise ValueError(
            "the orca and hl policies need navground: pip install 'snmm-swarm[orca]'"
        ) from None
    return core


@dataclass(frozen=True)
class NavgroundConfig:
    """Settings of :class:`NavgroundPolicy`.

    Parameters
    ----------
    behavior : str
        ``"orca"`` or ``"hl"`` (a key of :data:`BEHAVIORS`).
    horizon : float, > 0
        How far ahead the behaviour looks, metres (navground's ``horizon``).
    time_horizon : float, > 0
        ORCA's time horizon for other agents, seconds (ignored by HL).
    static_time_horizon : float, > 0
        ORCA's time horizon for trees and walls, seconds (ignored by HL).
    safety_margin : float, >= 0
        Extra clearance navground keeps from every obstacle, metres.
    n_neighbours : int, >= 0
        Nearest other agents each agent avoids (at most the env's ``n_neighbour_obs``).
    n_trees : int, >= 0
        Nearest trees each agent avoids (at most the env's ``n_tree_obs``).
    """

    behavior: str = "orca"
    horizon: float = 2.0
    time_horizon: float = 1.0
    static_time_horizon: float = 0.5
    safety_margin: float = 0.02
    n_neighbours: int = 4
    n_trees: int = 4

    def __post_init__(self) -> None:
        check_choice(self.behavior, "behavior", list(BEHAVIORS))
        for name in ("horizon", "time_horizon", "static_time_horizon"):
            value = check_float(getattr(self, name), name, low=0.0, low_open=True)
            object.__setattr__(self, name, value)
        margin = check_float(self.safety_margin, "safety_margin", low=0.0)
        object.__setattr__(self, "safety_margin", margin)
        for name in ("n_neighbours", "n_trees"):
            object.__setattr__(self, name, check_int(getattr(self, name), name, low=0))


class NavgroundPolicy:
    """navground's ORCA or HL avoidance around the paper's attraction, for every agent.

    Parameters
    ----------
    env : swarm_env.ForestEnv
        A forest env (forest_v0 or forest_v1); the policy reads its positions, velocities,
        plan and ``sensing()`` each step.
    config : NavgroundConfig, optional
    attraction : PotentialFieldConfig, optional
        The attraction's settings; its ``avoidance_gain`` is set to 0 (navground avoids).

    Raises
    ------
    ValueError
        If navground is not installed (naming the extra), or on an invalid setting.
    """

    def __init__(
        self,
        env: Any,
        config: NavgroundConfig | None = None,
        attraction: PotentialFieldConfig | None = None,
    ) -> None:
        self._core = require_navground()
        self.env = env
        self.config = NavgroundConfig() if config is None else config
        if not isinstance(self.config, NavgroundConfig):
            raise ValueError(f"config must be an agents.NavgroundConfig; got {config!r:.200}")
        base = PotentialFieldConfig() if attraction is None else attraction
        self.attraction = replace(base, avoidance_gain=0.0)  # navground does the avoiding
        self._index = {a: i for i, a in enumerate(env.possible_agents)}
        self._forest = None
        self._behaviors: list[Any] = []

    # -- per-forest state ------------------------------------------------------------------

    def _prepare(self) -> None:
        """Build the attraction and one behaviour per agent for the env's current forest."""
        env, core, c = self.env, self._core, self.config
        forest, cfg = env.forest, env.config
        self._controller = PotentialFieldController(
            forest.trees,
            forest.bounds,
            agent_radius=cfg.agent_radius,
            max_speed=cfg.max_speed,
            control_period=cfg.control_period,
            config=self.attraction,
            occupancy=forest.occupancy,
        )
        self._goal = PlannedMixture.from_mixture(forest.goal)
        (x0, y0), (x1, y1) = np.asarray(forest.bounds, dtype=np.float64)
        corners = ((x0, y0), (x1, y0), (x1, y1), (x0, y1))
        walls = [core.LineSegment(corners[i], corners[(i + 1) % 4]) for i in range(4)]
        self._behaviors = []
        for _ in range(cfg.n_agents):
            b = core.Behavior.make_type(BEHAVIORS[c.behavior])
            kinematics = core.Kinematics.make_type("Omni")
            kinematics.max_speed = cfg.max_speed
            b.kinematics = kinematics
            b.radius = cfg.agent_radius
            b.horizon = c.horizon
            b.optimal_speed = cfg.max_speed
            b.safety_margin = c.safety_margin
            if c.behavior == "orca":
                b.time_horizon = c.time_horizon
                b.static_time_horizon = c.static_time_horizon
            b.environment_state.line_obstacles = walls
            self._behaviors.append(b)
        self._forest = forest

    def _ensure_prepared(self) -> None:
        if self.env.forest is not self._forest:  # forest_v1 may draw a new forest each reset
            self._prepare()

    def reference(self) -> PlannedMixture:
        """The planned density now (the goal without a plan)."""
        trajectory = getattr(self.env, "trajectory", None)
        if trajectory is None:
            return self._goal
        return PlannedMixture.from_trajectory(trajectory, self.env.t)

    # -- acting ----------------------------------------------------------------------------

    def preferred_velocities(self) -> np.ndarray:
        """The attraction's velocity of every agent, saturated at top speed, (n, 2) m/s."""
        self._ensure_prepared()
        v = self._controller.velocities(observed_view(self.env).positions, self.reference())
        speed = self.env.config.max_speed
        norm = np.sqrt(np.sum(v * v, axis=1, keepdims=True))
        return v * np.minimum(1.0, speed / np.maximum(norm, 1e-12))

    def act_arrays(self, observations: Any = None) -> np.ndarray:
        """Commands for every agent, row i for ``agent_i``, float32 (n, 2) in [-1, 1]^2.

        ``observations`` (optional) is only checked for one row per agent: positions and
        neighbours come from the env.
        """
        n = len(self._index)
        if observations is not None and np.shape(observations)[:1] != (n,):
            raise ValueError(
                f"observations must have one row per agent ({n}); got shape "
                f"{np.shape(observations)}"
            )
        env, core, c = self.env, self._core, self.config
        self._ensure_prepared()
        preferred = self.preferred_velocities()
        view = observed_view(env)
        X = np.asarray(view.positions, dtype=np.float64)
        V = np.asarray(env.velocities, dtype=np.float64)
        sensed = view.sensing()
        kn = min(c.n_neighbours, sensed.neighbour_index.shape[1])
        kt = min(c.n_trees, sensed.tree_gaps.shape[1])
        radius = env.config.agent_radius
        # Tree centres and radii from what the env sensed: c = x - (x - c), r = |x - c| - gap.
        centres = X[:, None, :] - sensed.tree_away[:, :kt]
        radii = sensed.tree_distances[:, :kt] - sensed.tree_gaps[:, :kt]
        neighbours = sensed.neighbour_index[:, :kn]
        dt = env.config.control_period
        out = np.empty((n, 2), dtype=np.float64)
        for i, b in enumerate(self._behaviors):
            b.position = X[i]
            b.velocity = V[i]
            b.target = core.Target.Velocity(preferred[i])
            state = b.environment_state
            state.neighbors = [
                core.Neighbor(X[j], radius, V[j], int(j)) for j in neighbours[i].tolist()
            ]
            state.static_obstacles = [
                core.Disc(centres[i, k], float(radii[i, k])) for k in range(kt)
            ]
            out[i] = b.compute_cmd(dt).velocity
        commands = out / env.config.max_speed
        norm = np.sqrt(np.sum(commands * commands, axis=1, keepdims=True))
        commands /= np.maximum(norm, 1.0)
        return commands.astype(np.float32)

    def __call__(self, observations: dict[str, Any]) -> dict[str, np.ndarray]:
        """Actions for the agents in ``observations`` (the live agents), each shape (2,)."""
        unknown = [a for a in live_agents(observations) if a not in self._index]
        if unknown:
            raise ValueError(f"observations name unknown agents {unknown[:5]}")
        A = self.act_arrays()
        return {a: A[self._index[a]] for a in observations}
