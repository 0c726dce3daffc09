"""forest_residual_v1: forest_v1 whose observation also holds the paper's controller's command.

A residual policy (:class:`agents.residual_policy.ResidualActorCriticPolicy`) acts with the
paper's command plus a learned correction. So that the policy stays a function of what the
agent sees, the command reaches it through the observation: :class:`PaperCommandObservation`
is a :class:`swarm_env.seam.Observation` that appends to another observation (forest_v1's
egocentric one by default) the two numbers of the agent's command from the paper's
controller (:class:`agents.PotentialFieldPolicy`, its defaults: the KDE attraction, the mean
flow, the feed-forward and the collision avoidance with its safety filter), in the action
box [-1, 1]^2.

| Index        | Observation                                                  | Range   |
|--------------|--------------------------------------------------------------|---------|
| 0 ... d - 1  | the base observation (forest_v1's table)                     | its own |
| d, d + 1     | the paper's command for this agent now, a / max_speed units  | [-1, 1] |

``forest_residual_v1`` is registered with :mod:`swarm_env.registry` when :mod:`agents` is
imported (a third-party registration, as Gymnasium's): ``swarm_env.make("forest_residual_v1",
...)`` takes every argument forest_v1 takes. The controller is built for each new forest (a
reset of a random layout) and kept in ``env.episode.extras``, so the part itself is stateless
and shared. Its cost is one controller call per step (about the env step's own at 300 agents).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import gymnasium
import numpy as np

from agents.config import PotentialFieldConfig
from agents.potential_field_policy import PotentialFieldPolicy
from swarm_env.egocentric import EgocentricObservation
from swarm_env.forest_env_v1 import ForestEnvV1
from swarm_env.registry import register, registered_envs

__all__ = ["ENV_ID", "ForestResidualEnv", "PaperCommandObservation", "register_residual_env"]

#: The registered id of forest_v1 with the paper's command in the observation.
ENV_ID = "forest_residual_v1"
_EXTRAS_KEY = "paper_command_policy"


@dataclass(frozen=True)
class PaperCommandObservation:
    """``base``'s observation with the paper's command for each agent appended (2 columns).

    Parameters
    ----------
    base : swarm_env.seam.Observation
        The observation it extends (default forest_v1's egocentric one).
    controller : PotentialFieldConfig
        The paper's controller's settings (default: its defaults, as ``--policy baseline``).
    """

    base: Any = field(default_factory=EgocentricObservation)
    controller: PotentialFieldConfig = field(default_factory=PotentialFieldConfig)

    def command_index(self, env: Any) -> int:
        """The index of the command's x component (y follows): the base's length."""
        return int(self.base.space(env).shape[0])

    def space(self, env: Any) -> gymnasium.spaces.Box:
        """The base space with two more columns in [-1, 1]."""
        base = self.base.space(env)
        low = np.concatenate([base.low, np.full(2, -1.0, np.float32)])
        high = np.concatenate([base.high, np.full(2, 1.0, np.float32)])
        return gymnasium.spaces.Box(low, high, dtype=np.float32)

    def commands(self, env: Any) -> np.ndarray:
        """The paper's controller's commands now, float32 (n_agents, 2), norm at most 1."""
        extras = env.episode.extras
        policy = extras.get(_EXTRAS_KEY)
        if policy is None or policy._forest is not env.forest:
            # on the env itself (a noisy view lasts one observation); the policy reads the
            # view of each observation through env.observed()
            policy = PotentialFieldPolicy(env.unwrapped, self.controller)
            extras[_EXTRAS_KEY] = policy
        return policy.act_arrays()

    def __call__(self, env: Any, events: Any = None) -> np.ndarray:
        """Observations, shape (n_agents, d + 2), float32."""
        base = self.base(env, events)
        return np.concatenate([base, self.commands(env)], axis=1, dtype=np.float32)


class ForestResidualEnv(ForestEnvV1):
    """forest_v1 with :class:`PaperCommandObservation` (see the module docstring)."""

    metadata = {**ForestEnvV1.metadata, "name": ENV_ID}  # noqa: RUF012
    #: forest_v1's defaults, with the paper's command appended to its observation.
    defaults = MappingProxyType({**ForestEnvV1.defaults, "observation": PaperCommandObservation()})


def register_residual_env() -> None:
    """Register :data:`ENV_ID` once (importing :mod:`agents` does)."""
    if ENV_ID not in registered_envs():
        register(ENV_ID, ForestResidualEnv, "forest_v1 with the paper's command observed")


register_residual_env()
