"""A safety shield any policy can wear: its commands projected onto one period of clearance.

``Shielded(policy, env, config)`` follows the policy protocol (:mod:`agents.protocol`):
``Shielded(policy, env)(observations)`` asks ``policy`` for its actions, then replaces each
command that would close on a tree, a wall or a neighbour faster than one control period
allows by the nearest one that does not (:mod:`swarm_env.shield`), reading the env's
``positions``, ``velocities``, ``sensing()``, ``forest.bounds`` and ``config``
(``agent_radius``, ``control_period``, ``max_speed``). Commands the shield leaves alone are
the policy's own, the same objects and bits. The paper's controller, the random policy, a
loaded SB3 or RLlib policy: any of them wears it the same way. ``act_arrays`` is the array
path (the wrapped policy's, shielded) for ``env.step_arrays``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents._observations import live_agents
from agents.protocol import actions_array
from swarm_env.shield import ShieldConfig, env_scene, shield_actions

__all__ = ["Shielded", "shield_env_actions", "wear_shield"]


def wear_shield(policy: Any, env: Any, config: ShieldConfig | None) -> Any:
    """``Shielded(policy, env, config)``, or ``policy`` itself when ``config`` is None (off).

    Off is the policy object unchanged, so an episode without the shield is bit for bit
    one run before the shield existed.
    """
    return policy if config is None else Shielded(policy, env, config)


def shield_env_actions(
    env: Any, actions: Any, config: ShieldConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Commands for every agent (n_agents, 2), shielded with the env's state now.

    Parameters
    ----------
    env : swarm_env.ForestEnv
        A reset env (``positions``, ``velocities``, ``sensing()``, ``forest.bounds``,
        ``config``).
    actions : array-like, shape (n_agents, 2)
        Commands in the action box, rows in ``env.possible_agents`` order.
    config : ShieldConfig

    Returns
    -------
    actions : ndarray of float32, shape (n_agents, 2)
    changed : ndarray of bool, shape (n_agents,)
        The rows the shield replaced; the others hold the given values.
    """
    return shield_actions(actions, **env_scene(env), config=config)


class Shielded:
    """``policy`` wearing the safety shield of :mod:`swarm_env.shield` in ``env``.

    Parameters
    ----------
    policy : callable
        Any policy of the protocol, ``policy(observations) -> actions``; an ``act_arrays``
        method, if it has one, gives this wrapper's array path.
    env : swarm_env.ForestEnv
        The env the policy acts in (read every step; forest_v1 may change its forest at
        each reset).
    config : ShieldConfig, optional
        The shield's settings (default ``ShieldConfig()``).
    """

    def __init__(self, policy: Any, env: Any, config: ShieldConfig | None = None) -> None:
        if not callable(policy):
            raise ValueError(f"policy must be callable (observations -> actions); got {policy!r}")
        self.policy = policy
        self.env = env
        self.config = ShieldConfig() if config is None else config
        if not isinstance(self.config, ShieldConfig):
            raise ValueError(f"config must be a ShieldConfig; got {config!r}")
        self._index = {a: i for i, a in enumerate(env.possible_agents)}
        #: The rows the shield replaced at the last call, (n_agents,) of bool (None before).
        self.last_changed: np.ndarray | None = None

    def act_arrays(self, observations: Any = None) -> np.ndarray:
        """The wrapped policy's ``act_arrays(observations)``, shielded, (n_agents, 2) float32.

        A wrapped policy without an array path (a policy file, any dict-in dict-out callable)
        is called with the rows of ``observations`` (n_agents, obs_dim) named by the env's
        agents, and its actions are stacked in that order.

        Raises
        ------
        ValueError
            If a policy without an array path is given no observations, or leaves an agent
            without an action.
        """
        chosen = actions_array(self.policy, self.env.possible_agents, observations)
        actions, self.last_changed = shield_env_actions(self.env, chosen, self.config)
        return actions

    def __call__(self, observations: dict[str, Any]) -> dict[str, np.ndarray]:
        """The wrapped policy's actions for the agents in ``observations``, shielded.

        The shield needs every agent's command; all agents of these envs live and end
        together, so the dict names them all (else a ValueError).
        """
        agents = live_agents(observations)
        actions = self.policy(observations)
        if not agents:
            return actions
        if len(agents) != len(self._index) or any(a not in self._index for a in agents):
            raise ValueError(
                f"the shield needs a command for every agent ({len(self._index)}); "
                f"observations name {len(agents)}"
            )
        order = sorted(agents, key=self._index.__getitem__)
        A = np.stack([np.asarray(actions[a]) for a in order])
        S, changed = shield_env_actions(self.env, A, self.config)
        self.last_changed = changed
        out = dict(actions)
        for i in np.flatnonzero(changed):
            out[order[i]] = S[i]
        return out
