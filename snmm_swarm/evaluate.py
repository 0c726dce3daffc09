"""Evaluate a controller in a registered env: the paper's Table I columns and more, per episode.

Usage::

    snmm-swarm evaluate --forest forest-i --reference snmm-di --policy baseline
        [--env ID] [--trust-pickle] [--shield] [--torch-threads N] [--episodes E] [--seed S]
        [--n-agents N] [--max-steps T] [--json PATH] [--gif PATH] [--quiet]

``--policy`` is ``baseline`` (the paper's potential-field controller,
:class:`agents.PotentialFieldPolicy`), ``random`` (:class:`agents.RandomPolicy`), ``orca`` or
``hl`` (navground's behaviours, :class:`agents.navground_policy.NavgroundPolicy`, the ``orca``
extra),
``pretrained`` (the policy shipped in the package) or the path of a trained policy file or
RLlib checkpoint (e.g. from ``snmm-swarm train``), resolved by :func:`agents.make_policy`.
``--env`` is a registered env id; without it, the env the policy records
(:func:`agents.policy_env_id`: ``pretrained`` and ``snmm-swarm train``'s output name
theirs), else forest_v0. A policy file from elsewhere that unpickles loads only with
``--trust-pickle``. ``--forest`` is a registered forest (``forest-i``, ``forest-ii``),
``random-SEED`` or the path of a forest JSON written by ``Forest.save``. ``--reference`` is
a registered planner (``snmm-di``, ``snmm-apf``, ``gmm-apf``) or ``none`` (the agents then
follow the goal density directly). See :mod:`agents.evaluation` for the columns.

``--shield``: the policy wears the safety shield (:class:`agents.Shielded`,
``swarm_env.shield.ShieldConfig()``); rows name it ``POLICY+shield``. ``--torch-threads N``:
torch's threads for a torch policy (default: the rule of :mod:`agents.torch_threads` for one
process, every core).

Episode ``e`` is seeded ``seed + e``. With ``--json PATH`` the rows are written as a list of
objects with the keys of ``agents.evaluation.ROW_KEYS`` plus ``max_tree_penetration``;
with ``--gif PATH`` the first episode is drawn.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from agents.evaluation import DEFAULT_ENV, make_env, make_policy, run_episode
from snmm_swarm.output import write_atomic, write_json

__all__ = ["add_arguments", "command", "evaluate", "format_rows", "run"]


def evaluate(
    forest: str,
    reference: str,
    policy: str = "baseline",
    *,
    episodes: int = 1,
    seed: int = 0,
    n_agents: int = 300,
    max_steps: int | None = None,
    gif: Path | None = None,
    verbose: bool = True,
    env: str | None = None,
    trust_pickle: bool = False,
    shield: bool = False,
    torch_threads: int | None = None,
) -> list[dict[str, Any]]:
    """Run ``episodes`` seeded episodes of one policy and return their rows.

    Parameters
    ----------
    forest, reference : str
        Names for :func:`agents.evaluation.make_env`.
    policy : str
        ``baseline``, ``random``, ``pretrained`` or a policy file (loaded once, reused by
        every episode).
    episodes : int
    seed : int
        Episode ``e`` is reset with ``seed + e``.
    n_agents : int
    max_steps : int, optional
    gif : Path, optional
        Where to write the first episode as a GIF (written as soon as it ends).
    verbose : bool
        Progress bars.
    env : str, optional
        A registered env id; None: :func:`env_for` the policy.
    trust_pickle : bool
        Let a foreign policy file unpickle (only for files you trust).
    shield : bool
        The policy wears the safety shield (``ShieldConfig()``); rows say ``POLICY+shield``.
    torch_threads : int >= 1, optional
        torch's threads if the policy runs torch; None: the rule for one process
        (:func:`agents.set_torch_threads`).

    Raises
    ------
    ValueError
        For an unknown name, a policy file that does not fit, or an episode that cannot start.
    """
    from agents.benchmark import start_worker
    from agents.policies import reusable
    from swarm_env import write_gif
    from swarm_env.shield import ShieldConfig

    env_id = env_for(policy) if env is None else env
    env = make_env(forest, reference, n_agents, max_steps, render=gif is not None, env_id=env_id)
    start_worker(policy, torch_threads, 1)
    ready = make_policy(policy, env, trust_pickle=trust_pickle) if reusable(policy) else None
    config = ShieldConfig() if shield else None
    rows = []
    for e in range(episodes):
        frames = [] if (gif is not None and e == 0) else None
        row, _ = run_episode(
            env,
            policy,
            seed + e,
            policy=ready,
            frames=frames,
            verbose=verbose,
            forest_label=forest,
            shield=config,
        )
        rows.append(row)
        if frames is not None:
            write_atomic(gif, lambda tmp, frames=frames: write_gif(frames, tmp))
    env.close()
    return rows


def env_for(policy: str) -> str:
    """The env to evaluate ``policy`` in: the one it records, else :data:`DEFAULT_ENV`.

    ``agents.policy_env_id`` reads a policy file's manifest (no weights, no unpickling):
    ``pretrained`` and the output of ``snmm-swarm train`` name their env; ``baseline``,
    ``random`` and files without a record name none.
    """
    from agents import policy_env_id

    env_id = policy_env_id(policy)
    return DEFAULT_ENV if env_id is None else env_id


def format_rows(rows: list[dict[str, Any]]) -> str:
    """A fixed-width table of evaluation rows."""
    head = (
        f"{'forest':<10} {'reference':<9} {'policy':<16} {'seed':>4} {'Step':>5} "
        f"{'Time s':>7} {'Length m':>14} {'Success':>7} {'ep.steps':>8} {'tree c.':>8} "
        f"{'agent c.':>8} {'pen. mm':>7} {'dist m':>7}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        step = "-" if r["steps"] is None else str(r["steps"])
        secs = "-" if r["planning_seconds"] is None else f"{r['planning_seconds']:.2f}"
        policy = r["policy"] if len(r["policy"]) <= 16 else "..." + r["policy"][-13:]
        lines.append(
            f"{r['forest']:<10} {r['reference']:<9} {policy:<16} {r['seed']:>4} {step:>5} "
            f"{secs:>7} {r['length_mean']:>6.2f} ± {r['length_std']:<5.2f} "
            f"{'yes' if r['success'] else 'no':>7} {r['episode_steps']:>8} "
            f"{r['tree_contacts']:>8} {r['agent_contacts']:>8} "
            f"{1e3 * r['max_tree_penetration']:>7.1f} {r['final_distance']:>7.2f}"
        )
    return "\n".join(lines)


def command(
    *,
    forest: str = "forest-i",
    reference: str = "snmm-di",
    policy: str = "baseline",
    episodes: int = 1,
    seed: int = 0,
    n_agents: int = 300,
    max_steps: int | None = None,
    json_path: Path | None = None,
    gif: Path | None = None,
    quiet: bool = False,
    env: str | None = None,
    trust_pickle: bool = False,
    shield: bool = False,
    torch_threads: int | None = None,
) -> list[dict[str, Any]]:
    """``snmm-swarm evaluate``: run the episodes, print the table, write the JSON rows."""
    t0 = time.perf_counter()
    rows = evaluate(
        forest,
        reference,
        policy,
        episodes=episodes,
        seed=seed,
        n_agents=n_agents,
        max_steps=max_steps,
        gif=gif,
        verbose=not quiet,
        env=env,
        trust_pickle=trust_pickle,
        shield=shield,
        torch_threads=torch_threads,
    )
    print(format_rows(rows))
    if not quiet:
        print(f"({len(rows)} episode(s) in {time.perf_counter() - t0:.1f} s)")
    if json_path is not None:
        write_json(json_path, rows, indent=1)
    return rows


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``snmm-swarm evaluate`` options."""
    from agents.evaluation import REFERENCES
    from snmm_swarm import arguments as types
    from snmm_swarm.options import (
        add_env,
        add_forest,
        add_json,
        add_policy,
        add_quiet,
        add_shield,
        add_torch_threads,
    )

    add_env(
        p,
        None,
        "the env (default: the one the policy was trained on, else forest_v0)",
    )
    add_forest(p, "forest-i")
    p.add_argument("--reference", choices=REFERENCES, default="snmm-di")
    add_policy(p)
    add_shield(p)
    add_torch_threads(p, "1")
    p.add_argument("--episodes", type=types.int_at_least(1), default=1)
    p.add_argument("--seed", type=types.seed, default=0, help="seed of the first episode")
    p.add_argument("--n-agents", type=types.agent_count(1), default=300)
    p.add_argument("--max-steps", type=types.int_at_least(1), default=None)
    add_json(p, "write the rows")
    p.add_argument("--gif", type=types.gif_file, help="draw the first episode into this .gif")
    add_quiet(p)


def run(args: argparse.Namespace) -> list[dict[str, Any]]:
    """``snmm-swarm evaluate`` from its parsed arguments (the memory checked first)."""
    from snmm_swarm.options import check_swarm_memory, options

    check_swarm_memory(args.n_agents)
    return command(**options(args))
