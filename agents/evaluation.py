"""The evaluation harness: an env from names, one seeded episode, and the metrics of a row.

What ``snmm-swarm evaluate`` (and Table I, the ablation, the PPO comparison) measure, as a
library. :func:`make_env` builds a registered env (``swarm_env.make``; forest_v0 unless told
another) from the names a user types (:func:`env_arguments`, :func:`resolve_forest`,
:func:`resolve_reference`); :func:`make_policy` turns ``baseline``,
``random`` or a policy file into a callable ``policy(observations) -> actions``;
:func:`run_episode` runs one seeded episode with it and returns one row:

- ``steps``, ``planning_seconds``: the planner's Step and planning Time (the paper's Table I
  columns; None without a reference). The env plans once and caches, so later episodes
  report the same plan;
- ``episode_steps``: control periods until the env's success test held or ``max_steps``;
- ``length_mean``, ``length_std``: path length over agents, metres;
- ``success``: the env's test (95% of the agents within 3 standard deviations of the goal);
- ``tree_contacts``, ``agent_contacts``: agent-steps spent touching a tree / another agent;
- ``max_tree_penetration``: the deepest any agent went inside a tree, metres (>= 0);
- ``safety_rate``: the fraction of agents that never touched a tree or another agent in the
  episode (GCBF+'s safety rate), from each agent's contact counters at the end;
- ``final_distance``: :func:`swarm_goal_distance` at the end, metres.

A row also names its ``forest``, ``reference``, ``policy`` and ``seed`` (:data:`ROW_KEYS`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from planners import PLANNERS, PlannedMixture

__all__ = [
    "DEFAULT_ENV",
    "NO_REFERENCE",
    "POLICIES",
    "REFERENCES",
    "ROW_KEYS",
    "SHIELD_SUFFIX",
    "env_arguments",
    "make_env",
    "make_policy",
    "resolve_forest",
    "resolve_reference",
    "run_episode",
    "swarm_goal_distance",
]

#: The reference name for "no planner": the agents then follow the goal density directly.
NO_REFERENCE = "none"
#: Accepted reference names: the registered planners (``planners.PLANNERS``) and ``none``.
REFERENCES: tuple[str, ...] = (*PLANNERS, NO_REFERENCE)
#: The env :func:`make_env` builds unless told another: the paper's reproduction.
DEFAULT_ENV = "forest_v0"
#: Built-in policy names built for each episode (``pretrained`` aside, registered names of
#: :mod:`agents.policies`); anything else is ``pretrained`` or a trained policy file.
POLICIES = ("baseline", "random", "orca", "hl")
#: What a row's policy name gains when the policy wears the shield (``pretrained+shield``).
SHIELD_SUFFIX = "+shield"

#: The keys every row has (a row also has ``max_tree_penetration`` and ``safety_rate``).
ROW_KEYS = (
    "forest",
    "reference",
    "policy",
    "seed",
    "steps",
    "planning_seconds",
    "episode_steps",
    "length_mean",
    "length_std",
    "success",
    "tree_contacts",
    "agent_contacts",
    "final_distance",
)


def resolve_forest(name: Any) -> Any:
    """The ``forest`` argument of the env for a forest name.

    Parameters
    ----------
    name : str or swarm_env.Forest
        Any name ``swarm_env.make_forest`` reads: a registered forest (``swarm_env.FORESTS``:
        ``forest-i``, ``forest-ii``), returned as is; ``random-SEED`` (a random forest of
        Forest-II's parameters from that seed) or the path of a forest ``.json``, built.
        ``"random"`` (forest_v1's new layout per reset) and a ``Forest`` are returned as
        they are: the env decides whether it takes them.

    Returns
    -------
    str or swarm_env.Forest

    Raises
    ------
    ValueError
        For anything else (naming the accepted forms), or a file that is not a forest.
    """
    from swarm_env.forest_env_v1 import RANDOM
    from swarm_env.forests import Forest, make_forest, parse_forest_name

    if isinstance(name, Forest) or name == RANDOM:
        return name
    kind, _ = parse_forest_name(name)
    return name if kind == "registered" else make_forest(name)


def resolve_reference(name: str) -> str | None:
    """The env's ``reference`` argument for a planner name (:data:`NO_REFERENCE` -> None).

    Raises
    ------
    ValueError
        If ``name`` is not in :data:`REFERENCES`.
    """
    if not isinstance(name, str) or name not in REFERENCES:
        raise ValueError(f"unknown planner {name!r}: use one of {list(REFERENCES)}")
    return None if name == NO_REFERENCE else name


def env_arguments(
    forest: Any,
    reference: str,
    n_agents: int = 300,
    max_steps: int | None = None,
    render: bool = False,
    **config: Any,
) -> dict[str, Any]:
    """The env's keyword arguments from the names a user types.

    Parameters
    ----------
    forest : str or swarm_env.Forest
        See :func:`resolve_forest`.
    reference : str
        See :func:`resolve_reference`.
    n_agents : int
    max_steps : int, optional
        The episode limit (the env's default when None).
    render : bool
        ``render_mode="rgb_array"``.
    **config
        Any other argument of the env, passed on as it is (``start``, ``retime_speed``,
        ``reward_weights``, ...).

    Raises
    ------
    ValueError
        For an unknown forest or planner name.
    """
    kwargs: dict[str, Any] = {
        "n_agents": n_agents,
        "forest": resolve_forest(forest),
        "reference": resolve_reference(reference),
    }
    if max_steps is not None:
        kwargs["max_steps"] = max_steps
    if render:
        kwargs["render_mode"] = "rgb_array"
    return {**kwargs, **config}


def make_env(
    forest: Any,
    reference: str,
    n_agents: int = 300,
    max_steps: int | None = None,
    render: bool = False,
    *,
    env_id: str = DEFAULT_ENV,
    **config: Any,
) -> Any:
    """``swarm_env.make(env_id, ...)`` from the names a user types (:func:`env_arguments`).

    Parameters
    ----------
    forest, reference, n_agents, max_steps, render, **config
        See :func:`env_arguments`.
    env_id : str, default :data:`DEFAULT_ENV`
        A registered env id (``swarm_env.registered_envs()``).

    Raises
    ------
    ValueError
        For an unknown env id, forest or planner name, or a setting the env refuses.
    """
    from swarm_env import make

    return make(env_id, **env_arguments(forest, reference, n_agents, max_steps, render, **config))


def make_policy(name: str, env: Any, seed: int | None = None, *, trust_pickle: bool = False) -> Any:
    """A callable ``policy(observations) -> actions`` for a policy name.

    The policy registry's (:func:`agents.policies.make_policy`): ``baseline``
    (:class:`agents.PotentialFieldPolicy`, the paper's controller), ``random``
    (:class:`agents.RandomPolicy` seeded with ``seed``), ``pretrained`` or the path of a saved
    policy (:func:`agents.load_policy`; pickle-based kinds only with ``trust_pickle``).

    Raises
    ------
    ValueError
        For a missing, refused or misfitting policy file.
    """
    from agents.policies import make_policy as registry_make_policy

    return registry_make_policy(name, env, seed, trust_pickle=trust_pickle)


def swarm_goal_distance(positions: np.ndarray, goal: Any) -> float:
    """W2 between the Gaussian fitted to the positions and the goal mixture (MW2), metres.

    ``sqrt(Σ_j w_j W2^2(N(m, C), N(μ_j, Σ_j)))`` with (m, C) the positions' mean and
    covariance (ddof=1) and (w_j, μ_j, Σ_j) the goal's parameters (its Gaussians, before the
    skewing by Q); POT's ``ot.gmm.dist_bures_squared`` gives the Bures-Wasserstein terms
    ``W2^2 = |m - μ|^2 + tr(C + Σ - 2 (Σ^1/2 C Σ^1/2)^1/2)``.

    Parameters
    ----------
    positions : array-like, shape (n_agents, 2)
    goal : SkewNormalMixture
        Reads ``weights_`` (K,), ``means_`` (K, 2), ``covariances_`` (K, 2, 2).
    """
    from ot.gmm import dist_bures_squared

    X = np.asarray(positions, dtype=np.float64)
    m = X.mean(axis=0, keepdims=True)
    C = np.cov(X.T).reshape(1, 2, 2) if X.shape[0] > 1 else np.zeros((1, 2, 2))
    d2 = dist_bures_squared(m, np.asarray(goal.means_), C, np.asarray(goal.covariances_))
    return float(math.sqrt(max(float(np.asarray(goal.weights_) @ d2[0]), 0.0)))


def run_episode(
    env: Any,
    policy_name: str,
    seed: int,
    *,
    policy: Any = None,
    snapshot_steps: tuple[int, ...] = (),
    frames: list | None = None,
    frame_every: int = 5,
    verbose: bool = True,
    forest_label: str | None = None,
    reference_label: str | None = None,
    trust_pickle: bool = False,
    shield: Any = None,
) -> tuple[dict[str, Any], list[tuple[int, np.ndarray, PlannedMixture | None]]]:
    """Run one seeded episode and measure it.

    Parameters
    ----------
    env : ForestEnv
    policy_name : str
        A policy name or path (used to build the policy with
        :func:`make_policy` unless ``policy`` is given; recorded in the row).
    seed : int
        ``env.reset(seed=seed)``; also the random policy's seed.
    policy : callable, optional
        A ready policy (a loaded file is reused across episodes).
    snapshot_steps : tuple of int
        Control periods at which to keep (t, positions, planned density); the last state is
        always kept too.
    frames : list, optional
        If given (and the env renders), ``env.render()`` frames are appended at the reset and
        every ``frame_every`` steps.
    verbose : bool
        A tqdm bar over the episode's steps.
    forest_label, reference_label : str, optional
        The row's ``forest`` / ``reference`` (default: the env's forest name and reference).
    trust_pickle : bool
        Passed to :func:`make_policy` when it builds the policy.
    shield : swarm_env.shield.ShieldConfig, optional
        The policy wears the safety shield (:func:`agents.shielded.wear_shield`) with these
        settings; the row's ``policy`` is then ``policy_name + "+shield"``. None: off, the
        episode bit for bit as without it.

    Returns
    -------
    row : dict
        The keys of :data:`ROW_KEYS` plus ``max_tree_penetration`` (m, >= 0) and
        ``safety_rate`` (in [0, 1]: agents whose ``tree_contacts`` and ``agent_contacts``
        are both 0 at the end, over all agents).
    snapshots : list of (t, positions (n_agents, 2), PlannedMixture or None)
    """
    from tqdm.auto import tqdm

    observations, infos = env.reset(seed=seed)
    if policy is None:
        policy = make_policy(policy_name, env, seed, trust_pickle=trust_pickle)
    if shield is not None:
        from agents.shielded import wear_shield

        policy = wear_shield(policy, env, shield)
        policy_name = policy_name + SHIELD_SUFFIX
    forest = env.forest
    radius = env.config.agent_radius
    wanted = set(int(s) for s in snapshot_steps)
    snapshots: list[tuple[int, np.ndarray, PlannedMixture | None]] = []

    def reference_now() -> PlannedMixture | None:
        if env.trajectory is None:
            return None
        return PlannedMixture.from_trajectory(env.trajectory, env.plan_index())

    def keep() -> None:
        snapshots.append((env.t, np.array(env.positions), reference_now()))

    if 0 in wanted:
        keep()
    if frames is not None:
        frames.append(env.render())
    penetration = 0.0
    success = False
    bar = tqdm(total=env.config.max_steps, disable=not verbose, desc="episode", leave=False)
    while env.agents:
        actions = policy(observations)
        observations, _, terminations, _, infos = env.step(actions)
        bar.update(1)
        if env.trees.k:  # the env's index of tree surfaces
            gap = float(env.trees.query(env.positions, 1)[0].min()) - radius
            penetration = max(penetration, -gap)
        if env.t in wanted:
            keep()
        if frames is not None and env.t % frame_every == 0:
            frames.append(env.render())
        success = success or any(terminations.values())
    bar.close()
    if not snapshots or snapshots[-1][0] != env.t:
        keep()
    lengths = np.array([info["path_length"] for info in infos.values()])
    touched = np.array([info["tree_contacts"] + info["agent_contacts"] for info in infos.values()])
    planned = env.planned_trajectory
    row = {
        "forest": forest_label or forest.name,
        "reference": reference_label or (env.config.reference or NO_REFERENCE),
        "policy": policy_name,
        "seed": int(seed),
        "steps": None if planned is None else int(planned.n_steps),
        "planning_seconds": None if planned is None else float(planned.planning_seconds),
        "episode_steps": int(env.t),
        "length_mean": float(lengths.mean()),
        "length_std": float(lengths.std()),
        "success": bool(success),
        "tree_contacts": int(sum(info["tree_contacts"] for info in infos.values())),
        "agent_contacts": int(sum(info["agent_contacts"] for info in infos.values())),
        "final_distance": swarm_goal_distance(env.positions, forest.goal),
        "max_tree_penetration": float(penetration),
        "safety_rate": float(np.mean(touched == 0)),
    }
    return row, snapshots
