"""A registered env as an RLlib multi-agent env: the registration RLlib's env runners build.

RLlib's new API stack samples from a ``MultiAgentEnv``; PettingZoo's ParallelEnv reaches it
through RLlib's own ``ParallelPettingZooEnv`` wrapper. :class:`ForestMultiAgentEnv` is that
wrapper with two changes for this env:

- it builds no episode when constructed (RLlib's wrapper resets once to read the agents,
  which for ``forest="random"`` draws and plans a layout that is thrown away): the agents
  and their spaces are the env's ``possible_agents`` and per-agent spaces, which do not
  depend on a reset;
- copy j of the env runner with index w first resets with the seed
  ``seed + w * n + j`` (n copies per runner), not RLlib's ``seed + w + j``, which repeats a
  seed across runners once n > 1. Later resets pass no seed, so the env's own generator
  draws the next start positions and, with ``forest="random"``, the next training layout
  (:func:`swarm_env.layouts.sample_training_forest`: training layout seeds only).

All agents end together (the env's success test or its time limit), so ``__all__`` in the
termination and truncation dicts is the env's episode end; a time limit arrives as a
truncation, which PPO bootstraps.

Register once per process that builds an ``Algorithm`` (:func:`register_env`); RLlib ships
the creator to its env runners. This module imports Ray; nothing else in ``swarm_env`` does.
"""

from __future__ import annotations

from typing import Any

import gymnasium
from ray.rllib.env.multi_agent_env import MultiAgentEnv
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

__all__ = ["COPIES_KEY", "ENV_KEY", "ENV_NAME", "ForestMultiAgentEnv", "make_env", "register_env"]

#: The name :func:`register_env` registers the creator under (``config.environment(ENV_NAME)``).
ENV_NAME = "snmm_swarm_forest"
#: ``env_config`` key: the registered env id (``swarm_env.registered_envs()``; default
#: ``forest_v1``).
ENV_KEY = "env_id"
#: ``env_config`` key: env copies per env runner (``num_envs_per_env_runner``; default 1).
COPIES_KEY = "copies_per_env_runner"


class ForestMultiAgentEnv(ParallelPettingZooEnv):
    """RLlib's ``ParallelPettingZooEnv`` over a forest env (see the module docstring).

    Parameters
    ----------
    env : ForestEnv
        A ``forest_v1`` (or ``forest_v0``) ParallelEnv, not yet reset.
    seed_offset : int, default 0
        Added to the seed of a seeded reset (``w * (n - 1)`` for runner w of n copies each).
    """

    def __init__(self, env: Any, seed_offset: int = 0) -> None:
        MultiAgentEnv.__init__(self)
        self.par_env = env
        self.seed_offset = int(seed_offset)
        self.possible_agents = list(env.possible_agents)
        self.agents = list(env.possible_agents)
        self._agent_ids = set(self.possible_agents)
        self.observation_spaces = {a: env.observation_space(a) for a in self.possible_agents}
        self.action_spaces = {a: env.action_space(a) for a in self.possible_agents}
        self.observation_space = gymnasium.spaces.Dict(self.observation_spaces)
        self.action_space = gymnasium.spaces.Dict(self.action_spaces)

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """The env's reset (its seed shifted by ``seed_offset``); every agent is live again."""
        if seed is not None:
            seed = int(seed) + self.seed_offset
        observations, infos = super().reset(seed=seed, options=options)
        self.agents = list(self.par_env.agents)
        return observations, infos

    def step(self, action_dict: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """The env's step with ``__all__`` added to the termination and truncation dicts."""
        out = super().step(action_dict)
        self.agents = list(self.par_env.agents)
        return out

    def render(self) -> Any:
        """The env's ``render()`` in its own ``render_mode``."""
        return self.par_env.render()


def make_env(config: Any) -> ForestMultiAgentEnv:
    """The env creator RLlib calls on every env runner.

    Parameters
    ----------
    config : dict or ray.rllib.env.EnvContext
        The env's keyword arguments (``swarm_env.make(id, **config)``), plus :data:`ENV_KEY`
        and :data:`COPIES_KEY` (both optional). An ``EnvContext`` also carries the runner's
        ``worker_index`` (0 for the local runner).

    Raises
    ------
    ValueError
        For an unknown env id (naming the registered ones), or an argument the env refuses.
    """
    from swarm_env.registry import make

    kwargs = dict(config)
    env_id = kwargs.pop(ENV_KEY, "forest_v1")
    copies = int(kwargs.pop(COPIES_KEY, 1))
    worker = int(getattr(config, "worker_index", 0) or 0)
    return ForestMultiAgentEnv(make(env_id, **kwargs), seed_offset=worker * (copies - 1))


def register_env(name: str = ENV_NAME) -> str:
    """Register :func:`make_env` with RLlib (``ray.tune.registry.register_env``) as ``name``."""
    from ray.tune.registry import register_env as register

    register(name, make_env)
    return name
