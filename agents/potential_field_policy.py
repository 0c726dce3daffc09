"""The paper's controller as a ``swarm_env.forest_v0`` policy: the env adapter.

:class:`PotentialFieldPolicy` reads what the controller needs from the env (every agent's
position, the plan now, the forest and the agents' physics) and answers the live agents:
as arrays (:meth:`PotentialFieldPolicy.act_arrays`, for ``env.step_arrays``) or as the
ParallelEnv dict (calling the policy), which is the array answer plus the conversion.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents._observations import live_agents
from agents.config import PotentialFieldConfig
from agents.controller import PotentialFieldController
from planners import PlannedMixture
from swarm_env.env_state import observed_view

__all__ = ["PotentialFieldPolicy"]


class PotentialFieldPolicy:
    """The paper's microscopic controller as a policy for ``swarm_env.forest_v0``.

    ``policy = PotentialFieldPolicy(env)``, then every step ``actions = policy(observations)``
    (the :class:`agents.protocol.Policy` protocol). The KDE term needs every agent's position,
    so the policy reads the env's global state (``env.positions``, rows in
    ``env.possible_agents`` order; of ``env.observed()`` where the env has it, which under
    sensing noise is the view the last observation was formed from, so that the controller
    decides on what the agents sensed) and the planned density now (``env.trajectory`` at
    ``env.t``; the forest's goal when the env has no reference), and at construction
    ``env.forest`` (``trees``, ``bounds``, ``occupancy``, ``goal``) and
    ``env.config.agent_radius``, ``max_speed``, ``control_period``; the observations only give
    the live agents' names. All agents are computed together: no loop over agents. An env
    with ``sensing()`` (``swarm_env.ForestEnv``) has already found every agent's nearest
    trees and neighbours for its observation; the controller uses them instead of searching
    again (the same commands; on the forest it was built for only).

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
        self._forest = forest
        self._goal = PlannedMixture.from_mixture(forest.goal)
        self._index = {a: i for i, a in enumerate(env.possible_agents)}

    def reference(self) -> PlannedMixture:
        """The planned density the controller follows now."""
        trajectory = getattr(self.env, "trajectory", None)
        if trajectory is None:
            return self._goal
        index = getattr(self.env, "plan_index", None)  # a re-planned env's clock
        return PlannedMixture.from_trajectory(trajectory, self.env.t if index is None else index())

    def act_arrays(self, observations: Any = None) -> np.ndarray:
        """Commands for every agent, row i for ``agent_i``: what ``env.step_arrays`` takes.

        The array path of the policy, with no dict on the way: with ``env.reset_arrays`` and
        ``env.step_arrays`` a whole episode runs on arrays.

        Parameters
        ----------
        observations : ndarray, shape (n_agents, obs_dim), optional
            What ``env.reset_arrays`` or ``env.step_arrays`` returned. Only its number of
            rows is checked: the controller reads every agent's position from the env.

        Returns
        -------
        ndarray of float32, shape (n_agents, 2)
            Commands in the action box [-1, 1]^2 (norm at most 1), rows in
            ``env.possible_agents`` order.

        Raises
        ------
        ValueError
            If ``observations`` does not have one row per agent.
        """
        n = len(self._index)
        if observations is not None and np.shape(observations)[:1] != (n,):
            raise ValueError(
                f"observations must have one row per agent ({n}); got shape "
                f"{np.shape(observations)}"
            )
        # The env's nearest trees and neighbours of this step, if it is still on the forest
        # the controller was built for (forest_v1 may draw a new one each reset).
        # Under sensing noise the controller decides on what the agents observed
        # (env.observed(): the noisy view of the last observation), as a learned policy does.
        view = observed_view(self.env)
        sensing = getattr(view, "sensing", None)
        sensed = sensing() if sensing is not None and self.env.forest is self._forest else None
        return self.controller.commands(view.positions, self.reference(), sensed)

    def __call__(self, observations: dict[str, Any]) -> dict[str, np.ndarray]:
        """Actions for the agents in ``observations`` (the live agents), each shape (2,).

        :meth:`act_arrays`, then one row per agent named.
        """
        unknown = [a for a in live_agents(observations) if a not in self._index]
        if unknown:
            raise ValueError(f"observations name unknown agents {unknown[:5]}")
        A = self.act_arrays()
        return {a: A[self._index[a]] for a in observations}
