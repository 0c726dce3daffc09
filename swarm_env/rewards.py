"""The reward of the forest scenario: progress towards the moving target, contacts, success.

:class:`ProgressReward` is the default ``reward=`` of every forest env (a
:class:`~swarm_env.seam.Reward`): it weighs its terms by the env's ``reward_weights``
(:class:`RewardWeights`). The terms are tabled in :class:`~swarm_env.forest_env.ForestEnv`'s
Rewards section.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from planners.validation import check_float, check_int
from swarm_env.sensing import Sensed, TreeIndex, sense

if TYPE_CHECKING:
    from swarm_env.events import Events

__all__ = ["V0_REWARD_WEIGHTS", "ProgressReward", "RewardWeights", "closeness", "reward"]


@dataclass(frozen=True)
class RewardWeights:
    """The weights of the reward's terms (see :func:`reward`).

    Parameters
    ----------
    tree_contact : float, >= 0
        Reward lost per control period in contact with a tree.
    agent_contact : float, >= 0
        Reward lost per control period in contact with another agent.
    success : float, >= 0
        Reward given to every agent on the step the swarm reaches the goal.
    clearance : float, >= 0
        Reward lost per control period and per unit of closeness: the closeness to the
        nearest tree plus that to the nearest other agent, each ``clip(1 - gap / margin, 0,
        1)`` with ``gap`` the free distance between the surfaces.
    clearance_margin : float, > 0
        The ``margin`` of the closeness, metres.
    progress_sigmas : float, > 0, or None
        The region the progress term measures ``D_t`` from, in Mahalanobis units of the
        target's components: None is the target's own region
        (:data:`~swarm_env.scenario.GOAL_REGION_SIGMAS`, the one success counts); a smaller
        value keeps pulling an agent in until it lies that close to a component's mean.
    progress_lead : int, >= 0
        The progress term's target is the plan this many steps ahead of the plan's time
        (its last step at most): an agent is paid for running ahead of the plan. 0 (the
        default) is the plan now; without a reference (the target is the goal) it has no
        effect.

    Notes
    -----
    The defaults are forest_v0's rewards (no clearance term); forest_v1 takes others for
    training.
    """

    tree_contact: float = 0.5
    agent_contact: float = 0.1
    success: float = 10.0
    clearance: float = 0.0
    clearance_margin: float = 0.1
    progress_sigmas: float | None = None
    progress_lead: int = 0

    def __post_init__(self) -> None:
        for name in ("tree_contact", "agent_contact", "success", "clearance"):
            value = check_float(getattr(self, name), name, low=0.0)
            object.__setattr__(self, name, value)
        margin = check_float(self.clearance_margin, "clearance_margin", low=0.0, low_open=True)
        object.__setattr__(self, "clearance_margin", margin)
        if self.progress_sigmas is not None:
            sigmas = check_float(self.progress_sigmas, "progress_sigmas", low=0.0, low_open=True)
            object.__setattr__(self, "progress_sigmas", sigmas)
        lead = check_int(self.progress_lead, "progress_lead", low=0)
        object.__setattr__(self, "progress_lead", lead)


#: forest_v0's reward weights.
V0_REWARD_WEIGHTS = RewardWeights()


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


@dataclass(frozen=True)
class ProgressReward:
    """The forest envs' reward (:func:`reward`), weighted by the env's ``reward_weights``.

    ``progress = (D_t(x_t) - D_{t+1}(x_{t+1})) / (max_speed dt)``: the target distance at
    the step's start (``events.start``) less that now (``env.target_distance()``), where
    ``D_t(x) = min_i max(0, m_i(x) - s) * scale_i`` over the components of the plan at index
    ``min(t + L, T - 1)``, s = ``reward_weights.progress_sigmas`` (default the target's
    region) and L = ``reward_weights.progress_lead``
    (:meth:`~swarm_env.env_state.Here.target_distance`).
    """

    def __call__(self, env: Any, events: Events) -> np.ndarray:
        """The step's rewards, shape (n_agents,) float64."""
        cfg = env.config
        weights = cfg.reward_weights
        sigmas, lead = weights.progress_sigmas, weights.progress_lead
        start, now = events.start.target_distance(sigmas, lead), env.target_distance(sigmas, lead)
        progress = (start - now) / (cfg.max_speed * cfg.control_period)
        near = None
        if weights.clearance:
            near = closeness(
                env.positions, env.trees, cfg.agent_radius, weights.clearance_margin,
                env.sensing(),
            )  # fmt: skip
        return reward(
            progress, events.touching_tree, events.touching_agent, events.success, weights, near
        )
