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
(its dict answer is that array plus the conversion).

What a policy reads beyond the observations:

- ``SB3Policy`` and ``RLlibPolicy`` nothing: they see only the observations, as trained.
- ``RandomPolicy`` only ``env.action_space(agent)``, the bounds of its commands.
- ``PotentialFieldPolicy`` the env's global state, because the KDE attraction needs every
  agent's position (including those not in ``observations``) and the planned density now:
  ``env.positions`` (all agents, ``env.possible_agents`` order) and ``env.possible_agents``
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

__all__ = ["Policy"]


@runtime_checkable
class Policy(Protocol):
    """Anything callable as ``policy(observations) -> actions`` (see the module docstring)."""

    def __call__(self, observations: dict[str, Any]) -> dict[str, np.ndarray]:
        """One action of shape (2,) per agent in ``observations``, in the same order."""
        ...
