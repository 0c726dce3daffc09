"""The paper's controller as a ``swarm_env.forest_v0`` policy: the env adapter.

:class:`PotentialFieldPolicy` reads what the controller needs from the env (every agent's
position, the plan now, the forest and the agents' physics) and answers the live agents.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents._observations import live_agents
from agents.config import PotentialFieldConfig
from agents.controller import PotentialFieldController
from planners import PlannedMixture

__all__ = ["PotentialFieldPolicy"]


class PotentialFieldPolicy:
    """The paper's microscopic controller as a policy for ``swarm_env.forest_v0``.

    ``policy = PotentialFieldPolicy(env)``, then every step ``actions = policy(observations)``
    (the :class:`agents.protocol.Policy` protocol). The KDE term needs every agent's position,
    so the policy reads the env's global state (``env.positions``, rows in
    ``env.possible_agents`` order) and the planned density now (``env.trajectory`` at
    ``env.t``; the forest's goal when the env has no reference), and at construction
    ``env.forest`` (``trees``, ``bounds``, ``occupancy``, ``goal``) and
    ``env.config.agent_radius``, ``max_speed``, ``control_period``; the observations only give
    the live agents' names. All agents are computed together: no loop over agents.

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
