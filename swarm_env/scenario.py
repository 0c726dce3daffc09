"""The forest-crossing scenario: where the agents start, what each one sees, what it earns.

Kept apart from the PettingZoo plumbing of :mod:`swarm_env.forest_env`, as PettingZoo's MPE
keeps each scenario apart from its ``SimpleEnv``: this module knows the forest, the tree
index and the agents' positions, and nothing of agent names, dicts or episodes. The tables
of the observation and the reward terms are in :class:`~swarm_env.forest_env.ForestEnv`.
"""

from __future__ import annotations

import math

import gymnasium
import numpy as np
from scipy.spatial import cKDTree

from swarm_env.config import V0_REWARD_WEIGHTS, EnvConfig, RewardWeights
from swarm_env.forests import REGION_SIGMAS, Forest
from swarm_env.sensing import Sensed, TreeIndex, sense

__all__ = [
    "AGENT_CONTACT_PENALTY",
    "CONTACT_TOLERANCE",
    "DISC_PACKING",
    "GOAL_REGION_SIGMAS",
    "START_CLEARANCE",
    "SUCCESS_BONUS",
    "TREE_CONTACT_PENALTY",
    "Observer",
    "check_start_capacity",
    "closeness",
    "reward",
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


class Observer:
    """Every agent's observation as one array, and the observation space.

    Parameters
    ----------
    forest : Forest
    trees : TreeIndex
        The forest's trees, with ``k >= min(n_tree_obs, n_trees)``.
    config : EnvConfig

    Attributes
    ----------
    k_trees : int
        Tree surfaces observed, ``min(n_tree_obs, n_trees)``.
    k_neighbours : int
        Neighbours observed, ``min(n_neighbour_obs, n_agents - 1)``.
    space : gymnasium.spaces.Box
        One agent's observation space, shape ``(6 + 2 k_trees + 2 k_neighbours + 1,)``.
    state_space : gymnasium.spaces.Box
        The global state's space, shape ``(4 n_agents + 1,)``.
    """

    def __init__(self, forest: Forest, trees: TreeIndex, config: EnvConfig) -> None:
        self.trees = trees
        self.agent_radius = config.agent_radius
        self.max_steps = config.max_steps
        self.k_trees = min(config.n_tree_obs, len(forest.trees))
        self.k_neighbours = min(config.n_neighbour_obs, config.n_agents - 1)
        obs_dim = 6 + 2 * (self.k_trees + self.k_neighbours) + 1
        self._buffer = np.zeros((config.n_agents, obs_dim), dtype=np.float32)
        self._no_contacts = np.zeros(config.n_agents, dtype=bool)
        (x0, y0), (x1, y1) = forest.bounds
        width, height = x1 - x0, y1 - y0
        vmax = 2.0 * config.max_speed
        low = [x0, y0, -vmax, -vmax, -1.0, -1.0]
        high = [x1, y1, vmax, vmax, 1.0, 1.0]
        low += [-width, -height] * (self.k_trees + self.k_neighbours) + [0.0]
        high += [width, height] * (self.k_trees + self.k_neighbours) + [1.0]
        self.low = np.array(low, dtype=np.float32)
        self.high = np.array(high, dtype=np.float32)
        self.space = gymnasium.spaces.Box(self.low, self.high, dtype=np.float32)
        n = config.n_agents
        state_low = np.concatenate([np.tile([x0, y0], n), np.full(2 * n, -vmax), [0.0]])
        state_high = np.concatenate([np.tile([x1, y1], n), np.full(2 * n, vmax), [1.0]])
        self.state_space = gymnasium.spaces.Box(
            state_low.astype(np.float32), state_high.astype(np.float32), dtype=np.float32
        )
        self._vmax = vmax

    def state(self, positions: np.ndarray, velocities: np.ndarray, t: int) -> np.ndarray:
        """The global state ``[positions.ravel(), velocities.ravel(), t / max_steps]``.

        Velocities are clipped to ±2 max_speed. Returns float32, shape (4 n + 1,).
        """
        v = np.clip(velocities, -self._vmax, self._vmax)
        return np.concatenate([positions.ravel(), v.ravel(), [t / self.max_steps]]).astype(
            np.float32
        )

    def observe(
        self,
        positions: np.ndarray,
        velocities: np.ndarray,
        pull: np.ndarray | None,
        t: int,
        sensed: Sensed | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Observations and this step's contacts.

        Parameters
        ----------
        positions, velocities : ndarray, shape (n, 2)
        pull : ndarray, shape (n, 2), or None
            The reference pull at each agent (zero without a reference).
        t : int
            Control periods since reset.
        sensed : Sensed, optional
            :func:`~swarm_env.sensing.sense` at ``positions`` with this observer's trees and
            at least ``k_trees`` (1 if 0) trees and ``k_neighbours`` (1 if 0) neighbours;
            sensed here if not given.

        Returns
        -------
        observations : ndarray, shape (n, obs_dim), float32
            Clipped to the observation space.
        touching_tree, touching_agent : ndarray, shape (n,) of bool
            A gap below :data:`CONTACT_TOLERANCE` to a tree surface / another agent's disc.
        """
        P = positions
        n = P.shape[0]
        r = self.agent_radius
        out = self._buffer  # float32: every value rounds once, as ``astype`` would
        out[:, 0:2] = P
        out[:, 2:4] = velocities
        if pull is not None:
            out[:, 4:6] = pull
        col = 6
        if sensed is None:
            sensed = sense(self.trees, P, self.trees.k, max(self.k_neighbours, 1))
        touching_tree = self._no_contacts
        k = self.k_trees
        if k:  # nearest first
            out[:, col : col + 2 * k] = sensed.tree_offsets(k).reshape(n, 2 * k)
            col += 2 * k
        if self.trees.k:
            touching_tree = sensed.tree_gaps[:, 0] <= r + CONTACT_TOLERANCE
        touching_agent = self._no_contacts
        if n > 1:
            touching_agent = sensed.neighbour_distances[:, 0] <= 2.0 * r + CONTACT_TOLERANCE
            k = self.k_neighbours
            if k:  # x and y of each neighbour's offset, interleaved
                idx = sensed.neighbour_index[:, :k]
                x, y = P[:, 0], P[:, 1]
                out[:, col : col + 2 * k : 2] = x.take(idx) - x[:, None]
                out[:, col + 1 : col + 2 * k : 2] = y.take(idx) - y[:, None]
        out[:, -1] = t / self.max_steps
        return np.clip(out, self.low, self.high), touching_tree, touching_agent


def closeness(
    positions: np.ndarray,
    trees: TreeIndex,
    agent_radius: float,
    margin: float,
    sensed: Sensed | None = None,
) -> np.ndarray:
    """How close each agent is to its nearest tree and its nearest neighbour, shape (n,).

    ``clip(1 - g_tree / margin, 0, 1) + clip(1 - g_agent / margin, 0, 1)`` with ``g_tree``
    the free distance from the agent's disc to the nearest tree surface and ``g_agent`` to
    the nearest other agent's disc (a term is 0 without trees or other agents): 0 with a
    margin's room, 1 per neighbour touching. ``sensed``: :func:`~swarm_env.sensing.sense`
    at ``positions`` with ``trees`` (sensed here if not given).
    """
    n = positions.shape[0]
    if sensed is None:
        sensed = sense(trees, positions, 1, 1)
    out = np.zeros(n)
    if trees.k:
        out += np.clip(1.0 - (sensed.tree_gaps[:, 0] - agent_radius) / margin, 0.0, 1.0)
    if n > 1:
        dist = sensed.neighbour_distances[:, 0]
        out += np.clip(1.0 - (dist - 2.0 * agent_radius) / margin, 0.0, 1.0)
    return out


def reward(
    progress: np.ndarray,
    touching_tree: np.ndarray,
    touching_agent: np.ndarray,
    success: bool,
    weights: RewardWeights = V0_REWARD_WEIGHTS,
    near: np.ndarray | None = None,
) -> np.ndarray:
    """Every agent's reward for one control period, shape (n,).

    ``clip(progress, -1, 1) - w.tree_contact [touching a tree]
    - w.agent_contact [touching an agent] - w.clearance near + w.success [success]``, with
    ``progress = (D_t(x_t) - D_{t+1}(x_{t+1})) / (max_speed dt)`` (see ForestEnv),
    ``w = weights`` and ``near`` the :func:`closeness` (needed when ``w.clearance > 0``).
    """
    rewards = (
        np.clip(progress, -1.0, 1.0)
        - weights.tree_contact * touching_tree
        - weights.agent_contact * touching_agent
    )
    if weights.clearance:
        if near is None:
            raise ValueError("reward weights with clearance > 0 need the closeness `near`")
        rewards = rewards - weights.clearance * near
    if success:
        rewards = rewards + weights.success
    return rewards
