"""The running state of one episode: time, path lengths, contact counters.

An env holds one :class:`Episode`, made fresh at every reset (``env.episode``); the step
updates it from the step's :class:`~swarm_env.events.Events`, and the infos are read from
it. Everything that changes over an episode and is not the physics (the pymunk world) or the
plan lives here, so that a scenario part needing running state keeps it here too.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm_env.events import Events

__all__ = ["Episode"]


@dataclass
class Episode:
    """One episode's running state for ``n`` agents.

    Attributes
    ----------
    t : int
        Control periods since reset.
    path_length : ndarray, shape (n,), float64
        Metres travelled so far.
    tree_contacts, agent_contacts : ndarray, shape (n,), int64
        Control periods so far spent touching a tree / another agent.
    events : Events or None
        The last step's (or the reset's) events.
    cost : ndarray, shape (n,), float64
        The last step's cost, ``events.cost`` (zeros at reset: no step yet).
    extras : dict
        Room for the running state of a scenario part (a part itself is stateless and shared
        by envs): e.g. ``env.episode.extras.setdefault("mine", ...)``; empty at reset.
    """

    n: int
    t: int = 0
    path_length: np.ndarray = field(init=False)
    tree_contacts: np.ndarray = field(init=False)
    agent_contacts: np.ndarray = field(init=False)
    events: Events | None = None
    cost: np.ndarray = field(init=False)
    extras: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.cost = np.zeros(self.n)
        self.path_length = np.zeros(self.n)
        self.tree_contacts = np.zeros(self.n, dtype=np.int64)
        self.agent_contacts = np.zeros(self.n, dtype=np.int64)

    def moved(self, before: np.ndarray, after: np.ndarray) -> None:
        """One control period passed with the agents moving from ``before`` to ``after`` (n, 2)."""
        self.t += 1
        self.path_length += np.sqrt(np.sum((after - before) ** 2, axis=1))

    def record(self, events: Events, step: bool = True) -> None:
        """Keep ``events``; on a step (not at reset), count its contacts."""
        self.events = events
        if step:
            self.cost = events.cost
            self.tree_contacts += events.touching_tree
            self.agent_contacts += events.touching_agent

    def info(self) -> dict[str, np.ndarray]:
        """The info arrays (fresh copies, each shape (n,)): the Info section's keys."""
        return {
            "tree_contacts": self.tree_contacts.copy(),
            "agent_contacts": self.agent_contacts.copy(),
            "path_length": self.path_length.copy(),
            "in_goal": self.events.in_goal,
            "cost": self.cost,
        }
