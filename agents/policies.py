"""The policy registry: every policy name a command accepts, resolved in one place.

A name is a registered policy (:func:`registered_policies`: ``baseline``, the paper's
potential-field controller; ``random``; ``pretrained``, the policy file shipped in the
package (``pretrained-ppo``: the one shipped before it); ``orca`` and ``hl``, navground's
ORCA and human-like behaviours on the paper's attraction,
:class:`agents.navground_policy.NavgroundPolicy`, the ``orca`` extra) or else
the path of a saved policy (:func:`agents.load_policy`: a policy file, or with
``trust_pickle`` a stable-baselines3 zip or an RLlib checkpoint directory). Every command
(evaluate, benchmark and its workers, the experiments) builds its policy with
:func:`make_policy`, so a new kind of controller is one :func:`register_policy` call.

:func:`policy_env_id` says which env a name was trained on without loading any weights (a
policy file's manifest, read as JSON); :func:`reusable` says whether a built policy may act in
many episodes (a loaded file: load it once per process) or must be built per episode (the
random policy takes the episode's seed; the baseline binds the env it plans in);
:func:`uses_torch` whether it runs torch (then its process sets torch's threads by the rule
of :mod:`agents.torch_threads`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "PolicySpec",
    "make_policy",
    "policy_env_id",
    "register_policy",
    "registered_policies",
    "reusable",
    "uses_torch",
]


@dataclass(frozen=True)
class PolicySpec:
    """One registered policy name.

    Parameters
    ----------
    name : str
        What a user types (``--policy NAME``).
    build : callable
        ``build(env, seed, trust_pickle) -> policy``.
    summary : str
        One line: what it is.
    env_id : callable, optional
        ``env_id() -> str | None``: the env it was trained on (None: it acts in any env).
    per_episode : bool
        Whether it must be built afresh for every episode (it takes the episode's seed or
        binds the env).
    torch : bool
        Whether it runs torch (a saved policy file always does).
    """

    name: str
    build: Callable[[Any, int | None, bool], Any]
    summary: str
    env_id: Callable[[], str | None] | None = None
    per_episode: bool = True
    torch: bool = False


_REGISTRY: dict[str, PolicySpec] = {}


def register_policy(spec: PolicySpec) -> PolicySpec:
    """Register a policy name (a second registration of a name is an error).

    Raises
    ------
    ValueError
        If the name is taken or empty.
    """
    if not isinstance(spec.name, str) or not spec.name.strip():
        raise ValueError(f"a policy name is a non-empty string; got {spec.name!r}")
    if spec.name in _REGISTRY:
        raise ValueError(f"policy {spec.name!r} is already registered")
    _REGISTRY[spec.name] = spec
    return spec


def registered_policies() -> tuple[str, ...]:
    """The registered policy names, in registration order."""
    return tuple(_REGISTRY)


def make_policy(name: str, env: Any, seed: int | None = None, *, trust_pickle: bool = False) -> Any:
    """A callable ``policy(observations) -> actions`` for a policy name, acting in ``env``.

    Parameters
    ----------
    name : str
        A registered name (:func:`registered_policies`) or the path of a saved policy
        (:func:`agents.load_policy`).
    env : ParallelEnv
    seed : int, optional
        The random policy's seed.
    trust_pickle : bool, default False
        Allow pickle-based files (an SB3 zip, an RLlib checkpoint), which can run code.

    Raises
    ------
    ValueError
        In one line, for an empty name, a missing, refused or misfitting policy file.
    """
    spec = _REGISTRY.get(name) if isinstance(name, str) else None
    if spec is not None:
        return spec.build(env, seed, trust_pickle)
    from agents.loading import load_policy

    return load_policy(name, env, trust_pickle=trust_pickle)


def reusable(name: str) -> bool:
    """Whether a policy built for ``name`` may act in many episodes (a file: yes)."""
    spec = _REGISTRY.get(name) if isinstance(name, str) else None
    return spec is None or not spec.per_episode


def uses_torch(name: str) -> bool:
    """Whether a policy built for ``name`` runs torch (a file: yes; ``baseline``: no)."""
    spec = _REGISTRY.get(name) if isinstance(name, str) else None
    return spec is None or spec.torch


def policy_env_id(name: str) -> str | None:
    """The env id a policy records, read from its manifest (no weights, never unpickled).

    ``pretrained`` -> its env id (``"forest_residual_v1"``); ``baseline`` and ``random`` -> None
    (they act in any env); a policy file -> its manifest's ``env_id``; an RLlib checkpoint
    directory -> its marker's env (JSON); anything else (a foreign SB3 zip records none) ->
    None.

    Raises
    ------
    ValueError
        For a policy file whose manifest cannot be read.
    """
    spec = _REGISTRY.get(name) if isinstance(name, str) else None
    if spec is not None:
        return None if spec.env_id is None else spec.env_id()
    from agents.policy_file import is_policy_file, read_manifest

    path = Path(name)
    if is_policy_file(path):
        return read_manifest(path).get("env_id")
    if path.is_dir():
        from agents.rllib_policy import is_rllib_checkpoint, read_marker

        if is_rllib_checkpoint(path):
            env = read_marker(path).get("env_settings", {}).get("env")
            return env if isinstance(env, str) else None
    return None


def _baseline(env: Any, seed: int | None, trust_pickle: bool) -> Any:
    from agents.potential_field_policy import PotentialFieldPolicy

    return PotentialFieldPolicy(env)


def _random(env: Any, seed: int | None, trust_pickle: bool) -> Any:
    from agents.random_policy import RandomPolicy

    return RandomPolicy(env, seed)


def _shipped(name: str) -> Callable[[Any, int | None, bool], Any]:
    def build(env: Any, seed: int | None, trust_pickle: bool) -> Any:
        from agents.loading import load_policy

        return load_policy(name, env)

    return build


def _navground(behavior: str) -> Callable[[Any, int | None, bool], Any]:
    def build(env: Any, seed: int | None, trust_pickle: bool) -> Any:
        from agents.navground_policy import NavgroundConfig, NavgroundPolicy

        return NavgroundPolicy(env, NavgroundConfig(behavior=behavior))

    return build


def _shipped_env_id(name: str) -> Callable[[], str | None]:
    def env_id() -> str | None:
        from importlib import resources

        from agents.loading import NO_PRETRAINED, pretrained_resource
        from agents.policy_file import read_manifest

        resource = pretrained_resource(name)
        if not resource.is_file():
            raise ValueError(NO_PRETRAINED)
        with resources.as_file(resource) as file:
            return read_manifest(file).get("env_id")

    return env_id


def _shipped_spec(name: str, summary: str) -> PolicySpec:
    """A policy file shipped in the package (:data:`agents.loading.SHIPPED`), loaded once."""
    return PolicySpec(
        name, _shipped(name), summary, env_id=_shipped_env_id(name), per_episode=False, torch=True
    )


register_policy(PolicySpec("baseline", _baseline, "the paper's potential-field controller"))
register_policy(PolicySpec("random", _random, "uniform random actions, seeded per episode"))
register_policy(
    _shipped_spec(
        "pretrained", "the residual PPO policy shipped in the package (trained wearing the shield)"
    )
)
register_policy(PolicySpec("orca", _navground("orca"), "navground's ORCA (the orca extra)"))
register_policy(PolicySpec("hl", _navground("hl"), "navground's HL (the orca extra)"))
register_policy(_shipped_spec("pretrained-ppo", "the PPO policy shipped before the residual one"))
