"""The scenario seam: the parts a forest env is built from, and which a user can replace.

As PettingZoo's MPE splits a scenario (``make_world``, ``observation``, ``reward``) from its
``SimpleEnv`` and VMAS its ``BaseScenario`` from its ``Environment``, a forest env is
plumbing (physics, the plan, the episode's bookkeeping, the PettingZoo API) around three
parts, each an env argument:

- ``events=`` an :class:`EventDetector`: what happened on the step (contacts, the goal),
  formed once per step into an :class:`~swarm_env.events.Events` that everything else
  reads: the observation, the reward, the counters of :class:`~swarm_env.episode.Episode`
  and ``info["cost"]``. Default :class:`~swarm_env.events.ContactEvents`.
- ``observation=`` an :class:`Observation`: each agent's observation and its space.
  forest_v0's default is :class:`~swarm_env.absolute.AbsoluteObservation`, forest_v1's
  :class:`~swarm_env.egocentric.EgocentricObservation`.
- ``reward=`` a :class:`Reward`: each agent's reward for the step. Default
  :class:`~swarm_env.rewards.ProgressReward` (weighted by ``reward_weights``).

Each part is called with the env, whose read-only views it may use: ``positions``,
``velocities``, ``sensing()`` (nearest trees and neighbours, formed once per step),
``reference`` / ``reference_pull()`` / ``components()`` / ``plan_progress()`` (the plan now),
``target_distance()``, ``in_goal()``, ``forest``, ``trees``, ``config``, ``t`` and
``episode`` (the running state). A part is shared by every env built from the same
arguments (vector envs, copies): keep it stateless (a frozen dataclass) and keep running
state in the env's ``episode.extras`` (fresh at every reset), never on the part.

>>> import gymnasium, numpy as np, swarm_env
>>> class Speed:                        # an observation: each agent's speed, one number
...     def space(self, env):
...         return gymnasium.spaces.Box(0.0, np.inf, (1,), np.float32)
...     def __call__(self, env, events):
...         return np.linalg.norm(env.velocities, axis=1, keepdims=True).astype(np.float32)
>>> env = swarm_env.make("forest_v1", observation=Speed())  # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import gymnasium
import numpy as np

from swarm_env.events import Events

__all__ = ["EventDetector", "Observation", "Reward"]


@runtime_checkable
class EventDetector(Protocol):
    """Forms a step's :class:`~swarm_env.events.Events` (once per step and at reset)."""

    def __call__(self, env: Any, start: Any = None) -> Events:
        """The events at the env's state now; ``start``: the step's start views (None at reset)."""
        ...


@runtime_checkable
class Observation(Protocol):
    """Every agent's observation, one array, and one agent's observation space."""

    def space(self, env: Any) -> gymnasium.spaces.Box:
        """One agent's space; asked at construction and after a new layout (must not change)."""
        ...

    def __call__(self, env: Any, events: Events) -> np.ndarray:
        """Observations, shape (n_agents, obs_dim), the space's dtype, inside the space."""
        ...


@runtime_checkable
class Reward(Protocol):
    """Every agent's reward for one step."""

    def __call__(self, env: Any, events: Events) -> np.ndarray:
        """Rewards, shape (n_agents,), float64."""
        ...
