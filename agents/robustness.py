"""The robustness suite ``forest-robustness-v1``: held-out layouts under disturbances.

:data:`ROBUSTNESS_SUITE` crosses three layouts of the held-out suite
(:data:`agents.benchmark.SUITE`: Forest-II and two random forests of
:data:`~agents.benchmark.HELD_OUT_LAYOUTS`, with the same held-out seeds and episode seeds)
with each disturbance of :mod:`swarm_env.disturbances` at two strengths
(:data:`STRENGTHS`). The strengths were chosen on the validation layouts
(:data:`agents.benchmark.VALIDATION_SUITE`) only, never on these (see BENCHMARKS.md for
what was tried). Every case is run by each controller of :data:`CONTROLLERS`: the paper's
controller (``baseline``) and the shipped learned policy (``pretrained``), each open loop
(``replan_every=0``) and closed loop (``replan_every=20``).

The env is :data:`~agents.benchmark.SUITE_ENV` (forest_v1) with SNMM-DI, as the held-out
suite's, or the variant of it a policy records (:func:`agents.benchmark.suite_env`: the
shipped residual policy's ``forest_residual_v1``). A row (:func:`robustness_episode`)
measures: ``success`` (at least 95% of the working agents in the goal region),
``episode_steps``, ``tree_contacts`` and ``agent_contacts`` (agent-periods of contact, summed
over agents), ``safety_rate`` (the fraction of agents that never touched a tree or another
agent), ``final_w2`` (the W2 distance of the swarm's fitted Gaussian to the goal at the end,
the moved goal when it moved; :func:`agents.evaluation.swarm_goal_distance`) and
``working_in_goal`` (the fraction of working agents inside the goal region at the end).
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.benchmark import (
    EPISODE_SEEDS,
    SUITE,
    SUITE_REFERENCE,
    VALIDATION_SUITE,
    SuiteLayout,
)
from swarm_env.disturbances import (
    FailureConfig,
    GoalShiftConfig,
    MovingTreesConfig,
    SensingNoiseConfig,
    WindConfig,
)
from swarm_env.shield import ShieldConfig

__all__ = [
    "CONTROLLERS",
    "REPLAN_EVERY",
    "ROBUSTNESS_METRICS",
    "ROBUSTNESS_SUITE",
    "SHIELD_LABEL",
    "STRENGTHS",
    "RobustnessCase",
    "RobustnessSuite",
    "disturbance",
    "robustness_episode",
    "run_robustness",
    "summarise_robustness",
]

#: The closed loop's re-planning period (control periods).
REPLAN_EVERY = 20
#: Appended to a controller's label when it wears the safety shield.
SHIELD_LABEL = " +shield"
#: The controllers ranked: (label, policy name, replan_every).
CONTROLLERS: tuple[tuple[str, str, int], ...] = (
    ("paper open loop", "baseline", 0),
    ("paper closed loop", "baseline", REPLAN_EVERY),
    ("learned open loop", "pretrained", 0),
    ("learned closed loop", "pretrained", REPLAN_EVERY),
)
#: Each disturbance's two strengths (weak, strong), in the units of its config's first field:
#: wind speed (m/s, gusts of a third of it), failing fraction, moving-tree fraction (0.3 m/s),
#: sensing noise (m), goal shift (m). Chosen with the paper's controller open loop on
#: validation layouts (300 agents, seed 7): wind 0.5 / 0.7 / 0.85 m/s succeeded on 12/12,
#: 9/12 and 0/12 of the 12 validation layouts (benchmarks/robustness_validation.py), so the
#: strong wind is 0.7 m/s (75% < 80%, slower than the agents' 1 m/s); failures 0.3 succeeded
#: on 3/3 layouts and 0.6 on 0/2, a 4 m goal shift on 0/3. Moving trees and sensing noise
#: were not calibrated.
STRENGTHS: dict[str, tuple[float, float]] = {
    "wind": (0.5, 0.7),
    "failures": (0.3, 0.6),
    "moving_trees": (0.2, 0.5),
    "sensing_noise": (0.05, 0.2),
    "goal_shift": (2.0, 4.0),
}
#: Summary metrics: name -> (row key, reduction over episodes).
ROBUSTNESS_METRICS: dict[str, tuple[str, str]] = {
    "success_rate": ("success", "mean"),
    "episode_steps": ("episode_steps", "median"),
    "tree_contacts": ("tree_contacts", "median"),
    "agent_contacts": ("agent_contacts", "median"),
    "safety_rate": ("safety_rate", "mean"),
    "final_w2": ("final_w2", "mean"),
    "working_in_goal": ("working_in_goal", "mean"),
}


def disturbance(name: str, strength: float) -> dict[str, Any]:
    """The env argument of disturbance ``name`` at ``strength`` (see :data:`STRENGTHS`)."""
    if name == "wind":
        return {"wind": WindConfig(speed=strength, gust=strength / 3.0)}
    if name == "failures":
        return {"failures": FailureConfig(strength, first=20, last=200)}
    if name == "moving_trees":
        return {"moving_trees": MovingTreesConfig(strength, speed=0.3)}
    if name == "sensing_noise":
        return {"sensing_noise": SensingNoiseConfig(strength)}
    if name == "goal_shift":
        return {"goal_shift": GoalShiftConfig(strength, first=50, last=150)}
    raise ValueError(f"disturbance must be one of {sorted(STRENGTHS)}; got {name!r}")


@dataclass(frozen=True)
class RobustnessCase:
    """One layout under one disturbance at one strength."""

    layout: SuiteLayout
    disturbance: str
    strength: float


@dataclass(frozen=True)
class RobustnessSuite:
    """A named set of cases and the episode seeds run on each."""

    name: str
    cases: tuple[RobustnessCase, ...]
    episode_seeds: tuple[int, ...] = EPISODE_SEEDS

    def subset(self, disturbances=None, strengths=None, seeds=None) -> RobustnessSuite:
        """The suite on some disturbances, strength indices (0 weak, 1 strong) and seeds."""
        cases = tuple(
            c
            for c in self.cases
            if (disturbances is None or c.disturbance in disturbances)
            and (
                strengths is None or STRENGTHS[c.disturbance].index(c.strength) in tuple(strengths)
            )
        )
        return RobustnessSuite(self.name, cases, self.episode_seeds if seeds is None else seeds)


def _cases(layouts: tuple[SuiteLayout, ...]) -> tuple[RobustnessCase, ...]:
    return tuple(
        RobustnessCase(layout, name, strength)
        for layout in layouts
        for name, pair in STRENGTHS.items()
        for strength in pair
    )


#: The held-out layouts of the robustness suite: Forest-II and two random forests of SUITE.
ROBUSTNESS_LAYOUTS = (SUITE.layouts[1], SUITE.layouts[9], SUITE.layouts[16])
#: The robustness suite, version 1.
ROBUSTNESS_SUITE = RobustnessSuite("forest-robustness-v1", _cases(ROBUSTNESS_LAYOUTS))
#: The same cases on validation layouts (training seeds): where the strengths were chosen.
ROBUSTNESS_VALIDATION = RobustnessSuite(
    "forest-robustness-validation-v1",
    _cases(VALIDATION_SUITE.layouts),
    VALIDATION_SUITE.episode_seeds,
)


def _goal_now(env: Any) -> Any:
    loop = getattr(env, "_loop", None)
    return env.forest.goal if loop is None or loop.goal is None else loop.goal


def _torch_threads_now(policy_name: str) -> int | None:
    """Torch's intra-op threads in this process, for a policy that runs torch (else None)."""
    from agents.policies import uses_torch

    if not uses_torch(policy_name):
        return None
    import torch

    return int(torch.get_num_threads())


def robustness_episode(
    case: RobustnessCase,
    seed: int,
    controller: tuple[str, str, int],
    n_agents: int = 300,
    max_steps: int | None = None,
    shield: ShieldConfig | None = None,
) -> dict[str, Any]:
    """One episode of ``case`` with ``controller``, in a fresh env, on arrays; its row.

    With ``shield`` the controller wears the safety shield
    (:func:`agents.shielded.wear_shield`); the row's ``controller`` then ends in
    ``" +shield"`` and its ``shield`` is True.
    """
    import swarm_env
    from agents.benchmark import suite_env
    from agents.evaluation import swarm_goal_distance
    from agents.policies import make_policy
    from agents.protocol import actions_array
    from agents.shielded import wear_shield

    label, policy_name, replan_every = controller
    env_id = suite_env(policy_name)  # forest_v1, or the variant the policy records
    kwargs: dict[str, Any] = dict(
        n_agents=n_agents,
        forest=case.layout.build(),
        reference=SUITE_REFERENCE,
        replan_every=replan_every,
        **disturbance(case.disturbance, case.strength),
    )
    if max_steps is not None:
        kwargs["max_steps"] = max_steps
    env = swarm_env.make(env_id, **kwargs)
    try:
        obs, info = env.reset_arrays(seed=seed)
        policy = wear_shield(make_policy(policy_name, env, seed), env, shield)
        agents = env.possible_agents
        touched = np.zeros(n_agents, dtype=bool)
        terminated = truncated = False
        replans = 0.0
        while not (terminated or truncated):
            actions = actions_array(policy, agents, obs)
            obs, _, terminated, truncated, info = env.step_arrays(actions)
            touched |= info["cost"] > 0
            if "replan_step" in info and info["replan_step"][0] == env.t:
                replans += float(info["replan_seconds"][0])
        working = info.get("working", np.ones(n_agents, dtype=bool))
        goal = _goal_now(env)
        in_goal = info["in_goal"][working].mean() if working.any() else 0.0
        return {
            "suite": ROBUSTNESS_SUITE.name,
            "env": env_id,
            "layout": case.layout.name,
            "disturbance": case.disturbance,
            "strength": case.strength,
            "controller": label if shield is None else label + SHIELD_LABEL,
            "policy": policy_name,
            "shield": shield is not None,
            "replan_every": replan_every,
            "seed": int(seed),
            "n_agents": n_agents,
            "success": bool(terminated),
            "episode_steps": int(env.t),
            "tree_contacts": int(info["tree_contacts"].sum()),
            "agent_contacts": int(info["agent_contacts"].sum()),
            "safety_rate": float(1.0 - touched.mean()),
            "final_w2": swarm_goal_distance(env.positions[working], goal),
            "working_in_goal": float(in_goal),
            "replan_seconds": replans,
            "torch_threads": _torch_threads_now(policy_name),
        }
    finally:
        env.close()


def run_robustness(
    suite: RobustnessSuite = ROBUSTNESS_SUITE,
    controllers: tuple[tuple[str, str, int], ...] = CONTROLLERS,
    *,
    n_agents: int = 300,
    workers: int = 2,
    max_steps: int | None = None,
    progress: bool = True,
    shield: ShieldConfig | None = None,
    torch_threads: int | None = None,
) -> list[dict[str, Any]]:
    """Every (case, seed, controller) episode, in spawned worker processes; rows in order.

    Parameters
    ----------
    suite : RobustnessSuite
    controllers : tuple of (label, policy name, replan_every)
    n_agents, max_steps : int
        Each episode's agents, and its step limit (None: the env's).
    workers : int
        Spawned worker processes; 1 runs the episodes in this process (and sets torch's
        threads in it for good).
    progress : bool
        A tqdm bar over the episodes.
    shield : ShieldConfig, optional
        Every controller wears it (:func:`robustness_episode`).
    torch_threads : int, optional
        Torch's threads in each process that runs a torch policy (None: the rule of
        :mod:`agents.torch_threads` for ``workers`` processes side by side; set at each
        worker's start, :func:`agents.benchmark.start_worker`).

    Raises
    ------
    ValueError
        At the first episode that fails (naming it); the episodes not yet started are
        dropped.
    """
    from tqdm.auto import tqdm

    from agents.benchmark import start_worker
    from agents.policies import uses_torch

    learned = next((name for _, name, _ in controllers if uses_torch(name)), "baseline")

    jobs = [
        (case, seed, controller)
        for case in suite.cases
        for seed in suite.episode_seeds
        for controller in controllers
    ]
    rows: dict[int, dict[str, Any]] = {}
    bar = tqdm(total=len(jobs), disable=not progress, desc=suite.name, unit="episode")
    if workers == 1:
        start_worker(learned, torch_threads, 1)
        for k, job in enumerate(jobs):
            rows[k] = robustness_episode(
                *job, n_agents=n_agents, max_steps=max_steps, shield=shield
            )
            bar.update(1)
    else:
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            max_workers=workers,
            mp_context=context,
            initializer=start_worker,
            initargs=(learned, torch_threads, workers),
        ) as pool:
            futures = {
                pool.submit(robustness_episode, *job, n_agents, max_steps, shield): k
                for k, job in enumerate(jobs)
            }
            for future in as_completed(futures):
                k = futures[future]
                try:
                    rows[k] = future.result()
                except Exception as exc:  # stop at once: the queued episodes are dropped
                    pool.shutdown(wait=False, cancel_futures=True)
                    bar.close()
                    case, seed, (label, _, _) = jobs[k]
                    raise ValueError(
                        f"{suite.name}: the episode {case.layout.name} / {case.disturbance} "
                        f"{case.strength:g} / seed {seed} / {label} failed: {exc}"
                    ) from exc
                bar.update(1)
    bar.close()
    return [rows[k] for k in range(len(jobs))]


def summarise_robustness(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One summary row per (disturbance, strength, controller): each metric over episodes."""
    groups: dict[tuple[str, float, str], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["disturbance"], row["strength"], row["controller"]), []).append(row)
    out = []
    for (name, strength, label), members in groups.items():
        summary: dict[str, Any] = {
            "disturbance": name,
            "strength": strength,
            "controller": label,
            "episodes": len(members),
        }
        for metric, (key, how) in ROBUSTNESS_METRICS.items():
            values = np.array([m[key] for m in members], dtype=float)
            summary[metric] = float(values.mean() if how == "mean" else np.median(values))
        out.append(summary)
    return out
