"""forest_v0: a swarm of disc agents crossing a forest (PettingZoo Parallel API).

``parallel_env(**kwargs)`` builds the :class:`~swarm_env.forest_env.ForestEnv` (its
docstring is the manual: observations, actions, rewards, episode end, arguments);
``env(**kwargs)`` wraps it in PettingZoo's AEC API.
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec

from swarm_env.forest_env import ForestEnv

__all__ = ["ForestEnv", "env", "parallel_env", "raw_env"]


def parallel_env(**kwargs: Any) -> ForestEnv:
    """The ParallelEnv; see :class:`~swarm_env.forest_env.ForestEnv` for the arguments."""
    return ForestEnv(**kwargs)


def raw_env(**kwargs: Any):
    """The AEC version of :func:`parallel_env`, without extra wrappers."""
    return parallel_to_aec(parallel_env(**kwargs))


def env(**kwargs: Any):
    """The AEC version of :func:`parallel_env` (PettingZoo's ``env()`` convention)."""
    return raw_env(**kwargs)
