"""What controllers read of the env: positions, velocities, the plan now, state, goal.

:class:`StateViews` is a mixin of :class:`~swarm_env.forest_env.ForestEnv`: read-only
views of the running episode (``positions``, ``velocities``, ``reference``, ``state()``,
``in_goal()``, ``sensing()``), computed from the env's ``world``, ``t``, ``trajectory``,
``trees``, ``config``, ``_observer``, ``_pull_field`` and ``_goal_regions``; the env supplies
those and ``_require_reset``, ``_reference_index``, ``_reference_cache`` and
``_here_cache`` (None until first used). What the step needs at the agents' positions now
(the sensing, the reference pull, the target distance) is formed once per step and reset
(:class:`_Here`) and shared by the observation, the rewards and a controller.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from swarm_env.reference import FieldAt
from swarm_env.sensing import Sensed, sense

__all__ = ["StateViews"]


@dataclasses.dataclass
class _Here:
    """The reference at one step's positions, formed once.

    The observation's pull and the reward's target distance share it, and the next step's
    D_t(x_t) is this step's D_{t+1}(x_{t+1}).
    """

    positions: np.ndarray  # the world's (read-only) array of that step
    t: int
    field: FieldAt | None  # None without a reference
    pull: np.ndarray | None = None
    target_distance: np.ndarray | None = None
    sensed: Sensed | None = None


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

    def sensing(self) -> Sensed:
        """The nearest tree surfaces and other agents of every agent now.

        :func:`swarm_env.sensing.sense` with ``trees.k`` trees and ``max(1, n_neighbour_obs)``
        neighbours, formed once per step (and reset): the observation, the contacts, the
        clearance term and a controller reading the env (``agents.PotentialFieldPolicy``)
        share one tree query and one k-d tree of the agents.
        """
        self._require_reset()
        here = self._here()
        if here.sensed is None:
            k_neighbours = max(1, self.config.n_neighbour_obs)
            here.sensed = sense(self.trees, here.positions, self.trees.k, k_neighbours)
        return here.sensed

    def _here(self) -> _Here:
        """The reference at the agents' positions now, formed once per step and reset."""
        P = self.world.positions
        here = self._here_cache
        if here is None or here.positions is not P or here.t != self.t:
            field = None
            if self._pull_field is not None:
                field = self._pull_field.at(P, self._reference_index(self.t))
            here = self._here_cache = _Here(P, self.t, field)
        return here

    def _reference_pull(self) -> np.ndarray | None:
        """The reference pull at the agents now, (n, 2), or None without a reference."""
        here = self._here()
        if here.field is None:
            return None
        if here.pull is None:
            here.pull = here.field.pull()
        return here.pull

    def _target_distance(self) -> np.ndarray:
        """D_t(x_t): how far each agent lies outside the target's region now, shape (n,)."""
        here = self._here()
        if here.target_distance is None:
            if here.field is None:
                here.target_distance = self._goal_regions.outside_distance(here.positions)
            else:
                here.target_distance = here.field.outside_distance()
        return here.target_distance
