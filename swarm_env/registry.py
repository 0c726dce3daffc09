"""The env registry: one id per env version, one way to build each (``swarm_env.make``).

As ``gymnasium.make`` does for Gymnasium: every env version is registered once, under a
versioned id (``"forest_v0"``, ``"forest_v1"``), with the class that builds it; commands,
vector envs, RLlib's env creator and the benchmark all build envs through :func:`make` (the
ParallelEnv) or :func:`make_aec` (the AEC form with PettingZoo's ``OrderEnforcingWrapper``).
An unknown id is a ``ValueError`` naming the registered ones; an unknown argument is a
``ValueError`` naming it and the env's arguments.

>>> import swarm_env
>>> swarm_env.registered_envs()
('forest_v0', 'forest_v1')
>>> env = swarm_env.make("forest_v1", n_agents=20)  # doctest: +SKIP
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

__all__ = ["EnvSpec", "env_spec", "make", "make_aec", "register", "registered_envs"]


@dataclass(frozen=True)
class EnvSpec:
    """One registered env version.

    Parameters
    ----------
    id : str
        The versioned id, ``NAME_vN``.
    entry_point : callable
        Builds the ParallelEnv from keyword arguments (the env class).
    summary : str
        One line: what this version is.
    """

    id: str
    entry_point: Callable[..., Any]
    summary: str

    def arguments(self) -> tuple[str, ...]:
        """The keyword arguments the entry point takes, in its order."""
        return tuple(inspect.signature(self.entry_point).parameters)

    def make(self, **config: Any) -> Any:
        """The ParallelEnv built with ``config``; unknown arguments are a ``ValueError``."""
        known = self.arguments()
        unknown = sorted(set(config) - set(known))
        if unknown:
            raise ValueError(
                f"unknown argument(s) {unknown} for env {self.id!r}; expected some of "
                f"{sorted(known)}"
            )
        return self.entry_point(**config)


_REGISTRY: dict[str, EnvSpec] = {}


def register(id: str, entry_point: Callable[..., Any], summary: str) -> EnvSpec:
    """Register an env version under ``id`` (a second registration of an id is an error).

    Raises
    ------
    ValueError
        If ``id`` is already registered or is not of the form ``NAME_vN``.
    """
    name, _, version = id.rpartition("_v")
    if not name or not version.isdigit():
        raise ValueError(f"an env id is NAME_vN (e.g. 'forest_v2'); got {id!r}")
    if id in _REGISTRY:
        raise ValueError(f"env id {id!r} is already registered")
    spec = EnvSpec(id=id, entry_point=entry_point, summary=summary)
    _REGISTRY[id] = spec
    return spec


def registered_envs() -> tuple[str, ...]:
    """The registered env ids, sorted."""
    _register_builtins()
    return tuple(sorted(_REGISTRY))


def env_spec(id: str) -> EnvSpec:
    """The :class:`EnvSpec` of a registered id.

    Raises
    ------
    ValueError
        For an unknown id, naming the registered ones.
    """
    _register_builtins()
    if not isinstance(id, str) or id not in _REGISTRY:
        raise ValueError(f"unknown env id {id!r}; registered: {list(registered_envs())}")
    return _REGISTRY[id]


def make(id: str, **config: Any) -> Any:
    """The ParallelEnv of a registered id, built with ``config`` (its manual lists them).

    Parameters
    ----------
    id : str
        One of :func:`registered_envs`.
    **config
        The env's keyword arguments (``help(swarm_env.ForestEnv)``).

    Raises
    ------
    ValueError
        For an unknown id (naming the registered ones), an unknown argument (naming the
        env's), or an argument the env refuses.
    """
    return env_spec(id).make(**config)


def make_aec(id: str, **config: Any) -> OrderEnforcingWrapper:
    """The AEC form of :func:`make`, with PettingZoo's ``OrderEnforcingWrapper``."""
    return OrderEnforcingWrapper(parallel_to_aec_wrapper(make(id, **config)))


def _register_builtins() -> None:
    """Register the package's own versions (once; imported late to keep this module light)."""
    if "forest_v0" in _REGISTRY:
        return
    from swarm_env.forest_env import ForestEnv
    from swarm_env.forest_env_v1 import ForestEnvV1

    register("forest_v0", ForestEnv, "the paper's reproduction: absolute observations")
    register(
        "forest_v1",
        ForestEnvV1,
        "for learning: egocentric observations, a random forest per reset",
    )
