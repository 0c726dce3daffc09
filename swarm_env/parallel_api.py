"""PettingZoo's per-agent dicts over the env's arrays: ``reset``, ``step`` and the spaces.

:class:`PerAgentDicts` is a mixin of :class:`~swarm_env.forest_env.ForestEnv`: its
``reset`` and ``step`` are the env's ``reset_arrays`` and ``step_arrays`` with the actions
stacked from a dict and the arrays turned into dicts keyed by agent (row i is
``possible_agents[i]``), bit for bit. The env supplies ``possible_agents``, ``agents``,
``config``, ``_observation_space``, ``_action_space``, ``reset_arrays``, ``_require_live``
and ``_advance``.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from swarm_env.actions import velocity_commands

__all__ = ["PerAgentDicts"]


class PerAgentDicts:
    """The PettingZoo ParallelEnv API (dicts keyed by agent) over the array API."""

    # -- spaces ---------------------------------------------------------------------------

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """The observation space, the same object for every agent."""
        return self._observation_space

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        """The action space, the same object for every agent."""
        return self._action_space

    # -- reset and step -------------------------------------------------------------------

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode: a fresh pymunk space, agents drawn from the start mixture.

        :meth:`reset_arrays` with its arrays turned into per-agent dicts.

        Parameters
        ----------
        seed : int, optional
            Seeds ``self.np_random``; the same seed gives the same episode.
        options : dict, optional
            Ignored (PettingZoo's API test passes some).

        Returns
        -------
        observations : dict of agent to ndarray, shape (obs_dim,)
        infos : dict of agent to dict
        """
        obs, info = self.reset_arrays(seed=seed, options=options)
        return self._per_agent(obs), self._infos(info)

    def step(self, actions: dict[str, Any]):
        """Apply one velocity command per agent for one control period.

        :meth:`step_arrays` with the actions stacked from a dict and its arrays turned into
        per-agent dicts.

        Parameters
        ----------
        actions : dict of agent to array-like, shape (2,)
            One command for every live agent (see the Action Space table).

        Returns
        -------
        observations, rewards, terminations, truncations, infos : dicts keyed by agent

        Raises
        ------
        ValueError
            On missing or extra agents, non-finite values or wrong shapes; the environment
            is then unchanged.
        """
        self._require_live()
        velocities = velocity_commands(
            actions, self.agents, self.possible_agents, self.config.max_speed
        )
        agents = self.agents
        obs, rewards, terminated, truncated, info = self._advance(velocities)
        return (
            self._per_agent(obs),
            dict(zip(agents, rewards.tolist(), strict=True)),
            dict.fromkeys(agents, terminated),
            dict.fromkeys(agents, truncated),
            self._infos(info),
        )

    # -- arrays to dicts ------------------------------------------------------------------

    def _per_agent(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        return dict(zip(self.possible_agents, obs, strict=True))

    def _infos(self, info: dict[str, np.ndarray]) -> dict[str, dict[str, Any]]:
        return {
            a: {
                "tree_contacts": tc,
                "agent_contacts": ac,
                "path_length": pl,
                "in_goal": g,
                "cost": c,
            }
            for a, tc, ac, pl, g, c in zip(
                self.possible_agents,
                info["tree_contacts"].tolist(),
                info["agent_contacts"].tolist(),
                info["path_length"].tolist(),
                info["in_goal"].tolist(),
                info["cost"].tolist(),
                strict=True,
            )
        }
