"""forest_v1: forest_v0 with egocentric observations and a random forest per reset.

``parallel_env(**kwargs)`` builds the :class:`~swarm_env.forest_env_v1.ForestEnvV1` (its
docstring is the manual: observations, actions, rewards, episode end, arguments);
``raw_env(**kwargs)`` is its AEC version as PettingZoo's ``parallel_to_aec_wrapper`` makes it,
unwrapped, and ``env(**kwargs)`` adds PettingZoo's usual ``OrderEnforcingWrapper`` (no
``ClipOutOfBoundsWrapper``: the env clips commands to the action box itself, silently, as its
manual says). All three build through the registry (``swarm_env.make("forest_v1", ...)``); an
unknown argument is a ``ValueError`` naming it.
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from swarm_env.forest_env_v1 import ForestEnvV1
from swarm_env.registry import make

__all__ = ["ForestEnvV1", "env", "parallel_env", "raw_env"]


def parallel_env(**kwargs: Any) -> ForestEnvV1:
    """The ParallelEnv; see :class:`~swarm_env.forest_env_v1.ForestEnvV1` for the arguments."""
    return make("forest_v1", **kwargs)


def raw_env(**kwargs: Any) -> parallel_to_aec_wrapper:
    """The AEC version of :func:`parallel_env`, without wrappers."""
    return parallel_to_aec_wrapper(parallel_env(**kwargs))


def env(**kwargs: Any) -> OrderEnforcingWrapper:
    """The AEC version with PettingZoo's ``OrderEnforcingWrapper`` (its ``env()`` convention)."""
    return OrderEnforcingWrapper(raw_env(**kwargs))
