"""forest_v0's observation: the agent's position and velocity, the pull, nearest trees and agents.

:class:`AbsoluteObservation` is forest_v0's ``observation=`` (a
:class:`~swarm_env.seam.Observation`); its table is in
:class:`~swarm_env.forest_env.ForestEnv`'s Observation Space section. It holds absolute
positions, so its bounds are the forest's workspace and its length depends on the forest's
tree count (``k_t = min(n_tree_obs, n_trees)``) and the swarm's size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

__all__ = ["AbsoluteObservation"]


@dataclass(frozen=True)
class AbsoluteObservation:
    """forest_v0's observation, ``6 + 2 k_t + 2 k_n + 1`` numbers per agent.

    It reads the env's ``positions``, ``velocities``, ``reference_pull()``, ``sensing()``,
    ``t``, ``forest``, ``n_agents`` and ``config`` (``n_tree_obs``, ``n_neighbour_obs``,
    ``max_speed``, ``max_steps``).
    """

    def slots(self, env: Any) -> tuple[int, int]:
        """``k_t = min(n_tree_obs, n_trees)``, ``k_n = min(n_neighbour_obs, n_agents - 1)``."""
        cfg = env.config
        return min(cfg.n_tree_obs, len(env.forest.trees)), min(
            cfg.n_neighbour_obs, cfg.n_agents - 1
        )

    def space(self, env: Any) -> gymnasium.spaces.Box:
        """Bounds: the workspace, ±2 max_speed, [-1, 1], ±(W, H) per slot, [0, 1]."""
        k_trees, k_neighbours = self.slots(env)
        (x0, y0), (x1, y1) = env.forest.bounds
        width, height = x1 - x0, y1 - y0
        vmax = 2.0 * env.config.max_speed
        low = [x0, y0, -vmax, -vmax, -1.0, -1.0]
        high = [x1, y1, vmax, vmax, 1.0, 1.0]
        low += [-width, -height] * (k_trees + k_neighbours) + [0.0]
        high += [width, height] * (k_trees + k_neighbours) + [1.0]
        return gymnasium.spaces.Box(
            np.array(low, dtype=np.float32), np.array(high, dtype=np.float32), dtype=np.float32
        )

    def __call__(self, env: Any, events: Any = None) -> np.ndarray:
        """Observations, shape (n, 6 + 2 k_t + 2 k_n + 1), float32, clipped to the space."""
        k_trees, k_neighbours = self.slots(env)
        space = env.observation_space(None)
        P = env.positions
        n = P.shape[0]
        out = np.zeros((n, space.shape[0]), dtype=np.float32)
        out[:, 0:2] = P  # float32: every value rounds once, as ``astype`` would
        out[:, 2:4] = env.velocities
        pull = env.reference_pull()
        if pull is not None:
            out[:, 4:6] = pull
        col = 6
        sensed = env.sensing()
        k = k_trees
        if k:  # nearest first
            out[:, col : col + 2 * k] = sensed.tree_offsets(k).reshape(n, 2 * k)
            col += 2 * k
        k = k_neighbours
        if n > 1 and k:  # x and y of each neighbour's offset, interleaved
            idx = sensed.neighbour_index[:, :k]
            x, y = P[:, 0], P[:, 1]
            out[:, col : col + 2 * k : 2] = x.take(idx) - x[:, None]
            out[:, col + 1 : col + 2 * k : 2] = y.take(idx) - y[:, None]
        out[:, -1] = env.t / env.config.max_steps
        return np.clip(out, space.low, space.high)
