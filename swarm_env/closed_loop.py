"""The closed loop inside a forest env: disturbances on, the plan re-made during the episode.

:class:`ClosedLoop` is what :class:`~swarm_env.forest_env.ForestEnv` holds when
``replan_every > 0`` or a disturbance is on (``wind``, ``failures``, ``moving_trees``,
``sensing_noise``, ``goal_shift``); with every one of them at its default the env holds
None and runs exactly the open-loop episode (no call, no draw from the generator). The env
calls it at four points of an episode, in this order:

- :meth:`ClosedLoop.reset`, after the world is built: the disturbances draw their episode
  (:meth:`swarm_env.disturbances.Disturbances.reset`), the goal of step 0 is set;
- :meth:`ClosedLoop.before_physics`, before the physics of control period t: failures,
  moving trees, and the wind added to the commands;
- :meth:`ClosedLoop.after_physics`, after the physics and before the step's events: the
  goal of step t+1 (a moved goal) and the trees where they are now (the tree index that
  sensing, contacts and the observation read is rebuilt when trees move);
- :meth:`ClosedLoop.after_reward`, after the step's reward and before its observation:
  when a re-plan is due (t+1 = K, 2K, ...), the working agents' mixture is fitted where they
  are, planned to the goal now on the trees now, and re-timed from step t+1
  (:func:`swarm_env.replanning.replan`); the pull and the reward's reference switch to it.
  The step's progress term was computed on the plan in force during the step, so no reward
  mixes two plans; the observation returned and the next step's D_t(x_t) are on the new one.

With ``sensing_noise`` the observation is formed from :class:`NoisyView`: each agent's
position is read with Gaussian noise (std m, per coordinate, drawn anew each observation),
and its tree offsets, neighbour offsets and reference pull are formed at that noisy
position; the physics, the contacts, the rewards, and a controller reading the env directly
(``agents.PotentialFieldPolicy``) see the truth.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from swarm_env.disturbances import Disturbances
from swarm_env.egocentric import PlannedComponents
from swarm_env.learned_start import blas_libraries
from swarm_env.reference import Regions
from swarm_env.replanning import Replan, ReplanConfig, replan
from swarm_env.scenario import GOAL_REGION_SIGMAS
from swarm_env.sensing import Sensed, TreeIndex, sense

__all__ = ["ClosedLoop", "NoisyView", "closed_loop"]


def closed_loop(config: Any) -> ClosedLoop | None:
    """The :class:`ClosedLoop` of an :class:`~swarm_env.config.EnvConfig`; None: open loop."""
    disturbances = Disturbances(
        wind=config.wind,
        failures=config.failures,
        moving_trees=config.moving_trees,
        sensing_noise=config.sensing_noise,
        goal_shift=config.goal_shift,
    )
    replanning = dataclasses.replace(config.replan or ReplanConfig(), every=config.replan_every)
    if not disturbances.active and not replanning.active:
        return None
    return ClosedLoop(disturbances, replanning)


class ClosedLoop:
    """One env's disturbances and re-planning, and their per-episode state.

    Parameters
    ----------
    disturbances : Disturbances
    replanning : ReplanConfig
        ``every`` is the env's ``replan_every``.

    Attributes
    ----------
    last : Replan or None
        The last re-plan of this episode (None before the first).
    goal : SkewNormalMixture or None
        The goal now.
    """

    def __init__(self, disturbances: Disturbances, replanning: ReplanConfig) -> None:
        self.disturbances = disturbances
        self.replanning = replanning
        self.last: Replan | None = None
        self.skipped = 0
        self.goal = None
        self._previous = None
        if replanning.active:
            # the BLAS libraries looked up now, once per process (threadpoolctl reads the
            # process's maps: about 15 ms), not in the first re-plan of an episode
            blas_libraries()

    # -- the env's hooks ------------------------------------------------------------------

    def begin(self, env: Any) -> None:
        """At reset, before the start positions: the layout's trees and goal, no re-plan.

        A re-planned episode's plan is dropped (the reset plans again, from the plan cache).
        """
        if self.last is not None:
            self.last = None
            env.trajectory = None
        self.skipped = 0
        self.goal = None
        self._set_goal(env, env.forest.goal)
        if self.disturbances.moving_trees is not None:
            env.trees = TreeIndex.from_trees(
                env.forest.trees, env.forest.bounds, k=max(env.config.n_tree_obs, 1)
            )

    def reset(self, env: Any, start: Any) -> None:
        """After the world is built; ``start`` is the mixture the reset's plan started from."""
        self.disturbances.reset(env.np_random, env.world, env.forest)
        self._previous = start
        self._set_goal(env, self.disturbances.goal_at(0))
        if self.disturbances.moving_trees is not None:
            self._set_trees(env)

    def before_physics(self, env: Any, velocities: np.ndarray) -> np.ndarray:
        """The velocities (n, 2) to step the world with in control period ``env.t``."""
        return self.disturbances.before_physics(env.t, env.np_random, env.world, velocities)

    def after_physics(self, env: Any) -> None:
        """The goal and the trees of step ``env.t`` (just reached), before its events."""
        self._set_goal(env, self.disturbances.goal_at(env.t))
        if self.disturbances.moving_trees is not None:
            self._set_trees(env)

    def after_reward(self, env: Any) -> None:
        """Re-plan at step ``env.t`` if one is due (after the reward, before the observation).

        Skipped (the plan kept) when fewer agents work than the fit has components, and when
        the fit or the planner refuses (a ValueError: e.g. a fitted component that went flat,
        mostly outside the workspace); ``skipped`` counts the latter in the episode.
        """
        t = env.t
        if env.trajectory is None or not self.replanning.due(t):
            return
        working = self.disturbances.working(env.world)
        K = int(np.asarray(self._previous.weights_).size)
        if int(working.sum()) < K:
            return
        cfg = env.config
        field, index = env._pull_field, env._reference_index(t)
        try:
            record = replan(
                env.world.positions[working],
                self.disturbances.occupancy_now(env.world, self.replanning.failed_obstacles),
                self.goal,
                self._previous,
                t,
                env.np_random,
                reference=cfg.reference,
                max_speed=cfg.max_speed if cfg.retime_speed is None else cfg.retime_speed,
                dt=cfg.control_period,
                sigmas=GOAL_REGION_SIGMAS,
                planner_kwargs=cfg.planner_kwargs,
                config=self.replanning,
                agent_radius=cfg.agent_radius,
                plan_now=(field.weights[index], field.covariances[index]),
            )
        except ValueError:
            self.skipped += 1
            return
        self.last, self._previous = record, record.fitted
        env.planned_trajectory = record.planned
        env.trajectory = record.trajectory
        env._pull_field = record.field
        env._reference_cache = env._components_cache = env._here_cache = None

    # -- what the env reads ---------------------------------------------------------------

    def reference_index(self, t: int, length: int) -> int:
        """The plan's time index at step t: from the last re-plan's step, else from 0."""
        if self.last is not None:
            return self.last.index(t)
        return min(t, length - 1)

    def working(self, env: Any) -> np.ndarray:
        """The agents that have not failed, (n,) of bool."""
        return self.disturbances.working(env.world)

    def info(self, env: Any) -> dict[str, np.ndarray]:
        """Info arrays, each (n,): ``replan_step``, ``replan_seconds``, ``working``, skips."""
        n = env.n_agents
        step, seconds = (-1, 0.0) if self.last is None else (self.last.t, self.last.seconds)
        return {
            "replan_step": np.full(n, step, dtype=np.int64),
            "replan_seconds": np.full(n, seconds),
            "working": self.working(env),
            "replan_skipped": np.full(n, self.skipped, dtype=np.int64),
        }

    def observed_env(self, env: Any) -> Any:
        """What the observation reads: the env itself, or a :class:`NoisyView` of it."""
        if self.disturbances.sensing_noise is None:
            return env
        return NoisyView(env, self.disturbances.observed(env.np_random, env.world.positions))

    # -- helpers --------------------------------------------------------------------------

    def _set_goal(self, env: Any, goal: Any) -> None:
        if goal is self.goal:
            return
        self.goal = goal
        env._goal_regions = Regions(goal.means_, goal.covariances_, GOAL_REGION_SIGMAS)
        env._goal_components = PlannedComponents.from_parameters(
            goal.weights_, goal.means_, goal.covariances_, goal.log_normalizers_
        )
        env._here_cache = env._components_cache = None

    def _set_trees(self, env: Any) -> None:
        env.trees = TreeIndex.from_trees(
            self.disturbances.trees_now(env.world),
            env.forest.bounds,
            k=max(env.config.n_tree_obs, 1),
        )
        env._here_cache = None


class NoisyView:
    """The env as an observation sees it under sensing noise: noisy positions, the rest true.

    ``positions`` are the true ones plus the noise; ``sensing()`` (tree and neighbour
    offsets) and ``reference_pull()`` are formed at those positions; every other attribute is
    the env's (velocities, time, the plan, the config).
    """

    def __init__(self, env: Any, positions: np.ndarray) -> None:
        self._env = env
        self.positions = positions
        self._sensed: Sensed | None = None

    def __getattr__(self, name: str) -> Any:
        if name == "_env":  # not yet set (a copy being built): no recursion
            raise AttributeError(name)
        return getattr(self._env, name)

    def sensing(self) -> Sensed:
        """:func:`swarm_env.sensing.sense` at the noisy positions."""
        if self._sensed is None:
            env = self._env
            self._sensed = sense(
                env.trees, self.positions, env.trees.k, max(1, env.config.n_neighbour_obs)
            )
        return self._sensed

    def reference_pull(self) -> np.ndarray | None:
        """The reference pull at the noisy positions, (n, 2); None without a plan."""
        env = self._env
        if env._pull_field is None:
            return None
        return env._pull_field.at(self.positions, env._reference_index(env.t)).pull()
