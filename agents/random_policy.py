"""The floor: every agent commands a uniformly random velocity in the action box."""

from __future__ import annotations

from typing import Any

import numpy as np

from agents._observations import live_agents
from planners.validation import check_seed

__all__ = ["RandomPolicy"]


class RandomPolicy:
    """Uniform random commands in [-1, 1]^2 for every live agent, from an explicit seed.

    Parameters
    ----------
    env : ParallelEnv
        The environment; its ``action_space(agent)`` bounds the commands.
    seed : int >= 0 or numpy.random.Generator, optional
        Same seed, same sequence of actions (a bool is not a seed).
    """

    def __init__(self, env: Any, seed: int | np.random.Generator | None = None) -> None:
        self.env = env
        if not isinstance(seed, np.random.Generator):
            seed = check_seed(seed)
        self.rng = np.random.default_rng(seed)

    def __call__(self, observations: dict[str, Any]) -> dict[str, np.ndarray]:
        """One random command of shape (2,) float32 per agent in ``observations``."""
        agents = live_agents(observations)
        if not agents:
            return {}
        space = self.env.action_space(agents[0])
        low = np.asarray(space.low, dtype=np.float64)
        high = np.asarray(space.high, dtype=np.float64)
        A = self.rng.uniform(low, high, size=(len(agents), *low.shape)).astype(np.float32)
        return dict(zip(agents, A, strict=True))
