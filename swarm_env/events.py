"""A step's events, formed once: contacts with trees and agents, the goal, and their cost.

:class:`Events` is what every part of a step reads (the observation, the reward, the
episode's counters, ``info["cost"]``); :class:`ContactEvents`, the default ``events=`` of
every forest env (a :class:`~swarm_env.seam.EventDetector`), forms it from the step's
sensing (:meth:`~swarm_env.forest_env.ForestEnv.sensing`: one tree query and one k-d tree
of the agents a step) and the goal region.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_env.scenario import CONTACT_TOLERANCE

__all__ = ["ContactEvents", "Events"]


@dataclass(frozen=True)
class Events:
    """What happened on one step (or at reset), for every agent.

    Attributes
    ----------
    touching_tree, touching_agent : ndarray, shape (n,) of bool
        A gap below :data:`~swarm_env.scenario.CONTACT_TOLERANCE` to a tree surface /
        another agent's disc, now.
    in_goal : ndarray, shape (n,) of bool
        Inside the goal region now.
    success : bool
        At least ``success_fraction`` of the working agents (those that have not failed)
        in the goal region.
    start : object or None
        The env's views at the step's start (its positions and time; its
        ``target_distance()`` is D_t(x_t)); None at reset.
    """

    touching_tree: np.ndarray
    touching_agent: np.ndarray
    in_goal: np.ndarray
    success: bool
    start: Any = None

    @property
    def cost(self) -> np.ndarray:
        """The step's contacts, Safety-Gymnasium's cost: ``touching_tree + touching_agent``.

        Shape (n,), float64: 0, 1 or 2 per agent.
        """
        return self.touching_tree.astype(np.float64) + self.touching_agent


@dataclass(frozen=True)
class ContactEvents:
    """The forest envs' events: contacts from the step's sensing, the goal region's test."""

    def __call__(self, env: Any, start: Any = None) -> Events:
        """The events at the env's state now; ``start``: the views at the step's start."""
        sensed = env.sensing()
        n = env.n_agents
        r = env.config.agent_radius
        touching_tree = touching_agent = np.zeros(n, dtype=bool)
        if env.trees.k:
            touching_tree = sensed.tree_gaps[:, 0] <= r + CONTACT_TOLERANCE
        if n > 1:
            touching_agent = sensed.neighbour_distances[:, 0] <= 2.0 * r + CONTACT_TOLERANCE
        in_goal = env.in_goal()
        working = env.working()  # failed agents leave the success count
        if working.all():
            success = bool(in_goal.mean() >= env.config.success_fraction)
        else:
            success = bool(working.any() and in_goal[working].mean() >= env.config.success_fraction)
        return Events(touching_tree, touching_agent, in_goal, success, start)
