"""What controllers and scenario parts read of the env: positions, the plan now, sensing, goal.

:class:`StateViews` is a mixin of :class:`~swarm_env.forest_env.ForestEnv`: read-only
views of the running episode (``positions``, ``velocities``, ``reference``, ``state()``,
``in_goal()``, ``working()``, ``sensing()``, ``reference_pull()``, ``target_distance()``,
``plan_index()``, ``components()``, ``plan_progress()``), computed from the env's
``world``, ``episode``, ``trajectory``, ``trees``, ``config``, ``forest``, ``_pull_field``,
``_goal_regions`` and ``_goal_components``; the env supplies those and ``_require_reset``,
``_reference_index``, ``_reference_cache``, ``_components_cache`` and ``_here_cache``
(None until first used).
What a step needs at the agents' positions now (the sensing, the reference pull, the target
distance) is formed once per step and reset (:class:`Here`) and shared by the observation,
the events, the reward and a controller.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium
import numpy as np

from planners import PlannedMixture
from swarm_env.egocentric import PlannedComponents
from swarm_env.reference import FieldAt, Regions
from swarm_env.sensing import Sensed, TreeIndex, sense

__all__ = ["Here", "StateViews", "observed_view", "state_space"]


@dataclasses.dataclass
class Here:
    """The env at one step's positions, its values formed once (lazily).

    The observation's pull and the reward's target distance share the field's one pass,
    and the step's start (``Events.start``) keeps the previous step's Here: its
    ``target_distance()`` is D_t(x_t), formed once for both steps (once for each region and
    lead asked for).
    """

    positions: np.ndarray  # the world's (read-only) array of that step
    t: int
    field: FieldAt | None  # None without a reference
    goal_regions: Regions
    pull: np.ndarray | None = None
    distances: dict[tuple[float | None, int], np.ndarray] = dataclasses.field(default_factory=dict)
    sensed: Sensed | None = None

    def target_distance(self, sigmas: float | None = None, lead: int = 0) -> np.ndarray:
        """D_t(x): how far each agent lies outside the target's region, shape (n,).

        ``D(x) = min_i max(0, m_i(x) - s) * scale_i``
        (:meth:`~swarm_env.reference.Regions.outside_distance`), with m_i the Mahalanobis
        distance to component i of the plan at index ``min(k + lead, T - 1)`` (k the
        plan's index now, T its length) and s ``sigmas`` (default the target's own region,
        :data:`~swarm_env.scenario.GOAL_REGION_SIGMAS`). Without a reference the target is
        the goal, which does not move: ``lead`` is ignored.
        """
        key = (sigmas, lead)
        distance = self.distances.get(key)
        if distance is None:
            at = self.field
            if at is None:
                distance = self.goal_regions.outside_distance(self.positions, sigmas)
            else:
                if lead:
                    last = at.field.means.shape[0] - 1
                    at = at.field.at(self.positions, min(at.k + lead, last))
                distance = at.outside_distance(sigmas)
            self.distances[key] = distance
        return distance


def observed_view(env: Any) -> Any:
    """``env.observed()`` where the env has it (:meth:`StateViews.observed`), else the env.

    What a controller that reads the env rather than the observation reads positions and
    sensing from, so that under sensing noise it decides on what the agents observed.
    """
    observed = getattr(env, "observed", None)
    return env if observed is None else observed()


def state_space(bounds: np.ndarray, n_agents: int, max_speed: float) -> gymnasium.spaces.Box:
    """The global state's space, shape ``(4 n_agents + 1,)``: positions, velocities, time."""
    (x0, y0), (x1, y1) = bounds
    vmax = 2.0 * max_speed
    n = n_agents
    low = np.concatenate([np.tile([x0, y0], n), np.full(2 * n, -vmax), [0.0]])
    high = np.concatenate([np.tile([x1, y1], n), np.full(2 * n, vmax), [1.0]])
    return gymnasium.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)


class StateViews:
    """Read-only views of the episode for controllers, scenario parts and critics."""

    trees: TreeIndex

    @property
    def t(self) -> int:
        """Control periods since reset (the episode's ``t``)."""
        return self.episode.t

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
        """Global state ``[positions.ravel(), velocities.ravel(), t / max_steps]``, float32.

        Velocities are clipped to ±2 max_speed.
        """
        self._require_reset()
        vmax = 2.0 * self.config.max_speed
        v = np.clip(self.world.velocities, -vmax, vmax)
        return np.concatenate(
            [self.world.positions.ravel(), v.ravel(), [self.t / self.config.max_steps]]
        ).astype(np.float32)

    def in_goal(self) -> np.ndarray:
        """Whether each agent lies in the goal region now, shape (n_agents,) of bool."""
        self._require_reset()
        return self._goal_regions.inside(self.world.positions)

    def working(self) -> np.ndarray:
        """The agents that have not failed (``failures=``), shape (n_agents,) of bool."""
        self._require_reset()
        return ~self.world.frozen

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

    def observed(self) -> Any:
        """The env as the agents observed it in the last observation: itself, or a view.

        With ``sensing_noise`` it is the :class:`swarm_env.closed_loop.NoisyView` the last
        observation was formed from (its ``positions``, ``sensing()`` and
        ``reference_pull()`` at the noisy positions, drawn once per observation); otherwise
        the env itself. A controller that reads the env rather than the observation
        (``agents.PotentialFieldPolicy``, the shield, ORCA) reads this, so that it decides
        on what the agents sensed, as a learned policy does.
        """
        self._require_reset()
        view = self._observed_view
        return self if view is None else view

    def _here(self) -> Here:
        """The env at the agents' positions now, formed once per step and reset."""
        P = self.world.positions
        here = self._here_cache
        if here is None or here.positions is not P or here.t != self.t:
            field = None
            if self._pull_field is not None:
                field = self._pull_field.at(P, self._reference_index(self.t))
            here = self._here_cache = Here(P, self.t, field, self._goal_regions)
        return here

    def reference_pull(self) -> np.ndarray | None:
        """The reference pull g / max(1, ‖g‖) at the agents now, (n, 2); None without a plan."""
        self._require_reset()
        here = self._here()
        if here.field is None:
            return None
        if here.pull is None:
            here.pull = here.field.pull()
        return here.pull

    def target_distance(self, sigmas: float | None = None, lead: int = 0) -> np.ndarray:
        """D_t(x_t): how far each agent lies outside the target's region now, shape (n,).

        ``sigmas``, ``lead``: another region, or the target further on the plan
        (:meth:`Here.target_distance`).
        """
        self._require_reset()
        return self._here().target_distance(sigmas, lead)

    def plan_index(self) -> int:
        """The index of the plan in force now: ``t``, or ``t`` minus the last re-plan's step.

        ``trajectory.at(plan_index())`` is the planned density now (``reference``); 0
        without a plan.
        """
        if self.trajectory is None:
            return 0
        return self._reference_index(self.t)

    def plan_progress(self) -> float:
        """``min(1, i / (T - 1))``, i the plan's index now, T its length; 1 without a plan."""
        if self.trajectory is None:
            return 1.0
        T = self.trajectory.means.shape[0]
        return 1.0 if T <= 1 else min(1.0, self.plan_index() / (T - 1))

    def components(self) -> PlannedComponents:
        """The planned density's components now (the goal's without a reference)."""
        if self.trajectory is None:
            return self._goal_components
        k = self._reference_index(self.t)
        if self._components_cache is None or self._components_cache[0] != k:
            planned = PlannedMixture.from_trajectory(self.trajectory, k)
            components = PlannedComponents.from_parameters(
                planned.weights,
                planned.means,
                planned.covariances,
                self._pull_field.log_normalizers(k),
                planned.mean_velocities,
            )
            self._components_cache = (k, components)
        return self._components_cache[1]
