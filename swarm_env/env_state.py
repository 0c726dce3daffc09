"""What controllers read of the env: positions, velocities, the plan now, state, goal.

:class:`StateViews` is a mixin of :class:`~swarm_env.forest_env.ForestEnv`: read-only
views of the running episode (``positions``, ``velocities``, ``reference``, ``state()``,
``in_goal()``), computed from the env's ``world``, ``t``, ``trajectory``, ``_observer`` and
``_goal_regions``; the env supplies those and ``_require_reset``, ``_reference_index`` and
``_reference_cache`` (None until the first ``reference``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["StateViews"]


class StateViews:
    """Read-only views of the episode for controllers and centralised critics."""

    @property
    def positions(self) -> np.ndarray:
        """Agent centres, shape (n_agents, 2), metres (read-only)."""
        self._require_reset()
        return self.world.positions

    @property
    def velocities(self) -> np.ndarray:
        """Agent velocities, shape (n_agents, 2), m/s (read-only)."""
        self._require_reset()
        return self.world.velocities

    @property
    def reference(self):
        """The planned density at the current time (a SkewNormalMixture), or None."""
        if self.trajectory is None:
            return None
        k = self._reference_index(self.t)
        if self._reference_cache is None or self._reference_cache[0] != k:
            self._reference_cache = (k, self.trajectory.at(k))
        return self._reference_cache[1]

    def state(self) -> np.ndarray:
        """Global state ``[positions.ravel(), velocities.ravel(), t / max_steps]``, float32."""
        self._require_reset()
        return self._observer.state(self.world.positions, self.world.velocities, self.t)

    def in_goal(self) -> np.ndarray:
        """Whether each agent lies in the goal region now, shape (n_agents,) of bool."""
        self._require_reset()
        return self._goal_regions.inside(self.world.positions)
