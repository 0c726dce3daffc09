"""The seam every policy in ``agents`` follows: observations in, actions out, for the live agents.

A policy is a callable

    policy(observations: dict[agent, obs]) -> dict[agent, action],

where ``observations`` is what ``swarm_env.forest_v0``'s ``reset`` or ``step`` returned
(the live agents only, a ParallelEnv dict) and the answer holds one action of shape (2,) in
the action box [-1, 1]^2 for exactly the agents given, in their order. A policy refuses
anything but a dict (``agents._observations.live_agents`` is the one check). It is built for
one env:

- ``PotentialFieldPolicy(env, config=None)``: the paper's controller;
- ``RandomPolicy(env, seed=None)``: uniform commands in ``env.action_space(agent)``;
- ``load_policy(path, env)`` returns an ``SB3Policy`` (a trained shared stable-baselines3
  model of the algorithm its zip holds; ``SB3Policy(model)`` wraps a model already in hand)
  or, for an RLlib checkpoint directory, an ``RLlibPolicy``; either is checked against
  ``env``'s per-agent spaces when loaded.

A policy may also have an array path, ``policy.act_arrays(observations) -> actions``, for
``env.reset_arrays`` / ``env.step_arrays``: the observations of every agent as one
(n_agents, obs_dim) array in, one (n_agents, 2) float32 array of actions out, row i for
``agent_i``, with no dict of n_agents entries on the way. ``PotentialFieldPolicy`` has one
(its dict answer is that array plus the conversion); :func:`actions_array` gives any policy's
actions as that array (its own array path, or its dict path row by row).

What a policy reads beyond the observations:

- ``SB3Policy`` and ``RLlibPolicy`` nothing: they see only the observations, as trained.
- ``RandomPolicy`` only ``env.action_space(agent)``, the bounds of its commands.
- ``PotentialFieldPolicy`` the env's global state, because the KDE attraction needs every
  agent's position (including those not in ``observations``) and the planned density now:
  ``env.positions`` (all agents, ``env.possible_agents`` order; of ``env.observed()``, the
  view the last observation was formed from, where the env has it: under sensing noise the
  noisy positions, and the nearest trees and neighbours sensed there) and ``env.possible_agents``
  (to map names to rows), ``env.trajectory`` at ``env.plan_index()`` (the re-timed plan in
  force and the control period it has reached: ``t``, or the steps since the last re-plan in
  a closed loop; the forest's goal when ``env.trajectory`` is None), ``env.forest``
  (``trees``, ``bounds``, ``occupancy``, ``goal``: the map the controller avoids and its
  quadrature grid) and ``env.config.agent_radius``, ``max_speed`` and ``control_period``
  (the agents' discs, the speed a command of norm 1 means, and the period the safety filter
  plans for).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Policy", "actions_array"]


@runtime_checkable
class Policy(Protocol):
    """Anything callable as ``policy(observations) -> actions`` (see the module docstring)."""

    def __call__(self, observations: dict[str, Any]) -> dict[str, np.ndarray]:
        """One action of shape (2,) per agent in ``observations``, in the same order."""
        ...


def actions_array(policy: Any, agents: list[str], observations: Any) -> np.ndarray:
    """Every agent's action as one array, row i for ``agents[i]``: the policy's array path.

    ``policy.act_arrays(observations)`` where the policy has one; otherwise the policy is
    called with the rows of ``observations`` (n_agents, obs_dim) named by ``agents`` and its
    actions are stacked in that order, float32 (n_agents, 2).

    Raises
    ------
    ValueError
        If a policy without an array path is given no observations, observations without
        one row per agent, or leaves an agent without an action.
    """
    act = getattr(policy, "act_arrays", None)
    if act is not None:
        return act(observations)
    name = type(policy).__name__
    if observations is None:
        raise ValueError(
            f"the policy {name} has no act_arrays: give the observations (n_agents, obs_dim)"
        )
    if np.ndim(observations) < 1 or len(observations) != len(agents):
        raise ValueError(
            f"observations must have one row per agent ({len(agents)}); got shape "
            f"{np.shape(observations)}"
        )
    out = policy({a: observations[i] for i, a in enumerate(agents)})
    missing = [a for a in agents if a not in out]
    if missing:
        raise ValueError(f"the policy {name} gave no action for {missing[:3]}")
    return np.stack([np.asarray(out[a], dtype=np.float32) for a in agents])
