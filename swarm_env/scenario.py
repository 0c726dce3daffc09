"""The forest scenario's start and constants: where the agents start, what counts as contact.

The scenario's replaceable parts (:mod:`swarm_env.seam`) live beside it: the observations
(:mod:`swarm_env.absolute`, :mod:`swarm_env.egocentric`), the reward
(:mod:`swarm_env.rewards`) and the step's events (:mod:`swarm_env.events`). This module
knows the forest, the tree index and the agents' positions, and nothing of agent names,
dicts or episodes.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from swarm_env.forests import REGION_SIGMAS, Forest
from swarm_env.rewards import V0_REWARD_WEIGHTS
from swarm_env.sensing import TreeIndex

__all__ = [
    "AGENT_CONTACT_PENALTY",
    "CONTACT_TOLERANCE",
    "DISC_PACKING",
    "GOAL_REGION_SIGMAS",
    "START_CLEARANCE",
    "SUCCESS_BONUS",
    "TREE_CONTACT_PENALTY",
    "check_start_capacity",
    "start_capacity",
    "start_positions",
]

#: Two discs (or a disc and a tree) closer than this beyond touching count as a contact, m.
CONTACT_TOLERANCE = 5e-3
#: Reward lost per control period in contact with a tree (forest_v0's weight).
TREE_CONTACT_PENALTY = V0_REWARD_WEIGHTS.tree_contact
#: Reward lost per control period in contact with another agent (forest_v0's weight).
AGENT_CONTACT_PENALTY = V0_REWARD_WEIGHTS.agent_contact
#: Reward given to every agent on the step the swarm reaches the goal (forest_v0's weight).
SUCCESS_BONUS = V0_REWARD_WEIGHTS.success
#: The goal region: points within this Mahalanobis distance of a goal component's mean.
GOAL_REGION_SIGMAS = 3.0
#: Distance (m) kept between a starting agent and any tree, wall or other agent.
START_CLEARANCE = 0.01
_START_ROUNDS = 200
#: The densest packing of equal discs in the plane (hexagonal): pi / (2 sqrt 3) of it covered.
DISC_PACKING = math.pi / (2.0 * math.sqrt(3.0))


def start_capacity(forest: Forest, agent_radius: float) -> int:
    """The most agents the forest's start region can hold: an upper bound, checked early.

    The start region is the union of the start components' :data:`REGION_SIGMAS`-sigma
    ellipses (the regions trees keep out of), of area at most
    ``A = Σ_i π s^2 sqrt(det Σ_i)``. Starting agents keep :data:`START_CLEARANCE` apart, so
    each holds a disc of radius ``r + START_CLEARANCE / 2`` to itself, and discs cover at
    most :data:`DISC_PACKING` of the plane: the region holds at most
    ``floor(DISC_PACKING A / (π (r + START_CLEARANCE / 2)^2))``. Fewer may fit in practice,
    since :func:`start_positions` draws from the start distribution (whose tails reach past
    the region) rather than packing it.

    Parameters
    ----------
    forest : Forest
    agent_radius : float
        Metres.

    Returns
    -------
    int
    """
    covariances = np.asarray(forest.start.covariances_, dtype=np.float64)
    area = float(np.sum(math.pi * REGION_SIGMAS**2 * np.sqrt(np.linalg.det(covariances))))
    disc = math.pi * (agent_radius + 0.5 * START_CLEARANCE) ** 2
    return math.floor(DISC_PACKING * area / disc)


def check_start_capacity(forest: Forest, n_agents: int, agent_radius: float) -> None:
    """Refuse, before anything is allocated, more agents than the start region can hold.

    Raises
    ------
    ValueError
        If ``n_agents`` exceeds :func:`start_capacity`, naming the capacity.
    """
    capacity = start_capacity(forest, agent_radius)
    if n_agents > capacity:
        raise ValueError(
            f"could not place {n_agents} agents of radius {agent_radius} m in the start "
            f"region of {forest.name!r}: its {REGION_SIGMAS:g}-sigma ellipses hold at most "
            f"{capacity} agents {START_CLEARANCE} m apart at the densest packing (fewer fit "
            "when drawn from the start distribution); use fewer agents or a forest with a "
            "wider start, e.g. random_forest(..., scale=k) holds k**2 times as many"
        )


def start_positions(
    forest: Forest, trees: TreeIndex, n: int, agent_radius: float, rng: np.random.Generator
) -> np.ndarray:
    """Draws from the start mixture, redrawn until nothing overlaps (vectorised rounds).

    A draw closer than ``agent_radius + START_CLEARANCE`` to a wall or a tree surface, or
    closer than ``2 agent_radius + START_CLEARANCE`` to an earlier agent's centre, is drawn
    again, for at most ``_START_ROUNDS`` rounds.

    Parameters
    ----------
    forest : Forest
    trees : TreeIndex
        The forest's trees.
    n : int
    agent_radius : float
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (n, 2)

    Raises
    ------
    ValueError
        If the agents do not fit in the start region.
    """
    keep = agent_radius + START_CLEARANCE
    (x0, y0), (x1, y1) = forest.bounds
    X, _ = forest.start.sample(n, random_state=rng)
    X = X[rng.permutation(n)]
    for _ in range(_START_ROUNDS):
        bad = (X[:, 0] - x0 < keep) | (x1 - X[:, 0] < keep) | (X[:, 1] - y0 < keep)
        bad |= y1 - X[:, 1] < keep
        if trees.k:
            bad |= trees.query(X, 1)[0][:, 0] < keep
        pairs = cKDTree(X).query_pairs(2 * agent_radius + START_CLEARANCE, output_type="ndarray")
        if pairs.size:
            bad[pairs.max(axis=1)] = True
        if not bad.any():
            return X
        X[bad] = forest.start.sample(int(bad.sum()), random_state=rng)[0]
    raise ValueError(
        f"could not place {n} agents of radius {agent_radius} without overlaps in the "
        f"start distribution of {forest.name!r} after {_START_ROUNDS} rounds: too "
        "many agents for the start region"
    )
