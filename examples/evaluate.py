"""Evaluate a controller on forest_v0: the paper's Table I columns and more, per episode.

Usage::

    python examples/evaluate.py --forest forest-i --reference snmm-di --policy baseline
        [--episodes E] [--seed S] [--n-agents N] [--max-steps T] [--json PATH] [--gif PATH]
        [--quiet]

``--policy`` is ``baseline`` (the paper's potential-field controller,
:class:`agents.PotentialFieldPolicy`), ``random`` (:class:`agents.RandomPolicy`) or the path
of a trained stable-baselines3 zip (:func:`agents.load_policy`, e.g. from
``examples/train_ppo.py``). ``--forest`` is ``forest-i``, ``forest-ii``, ``random-SEED``
(a random forest of 40 trees of radius 0.5 m from that seed) or the path of a forest JSON
written by ``Forest.save``. ``--reference`` is ``snmm-di``, ``snmm-apf``, ``gmm-apf`` or
``none`` (the agents then follow the goal density directly).

Per episode it prints: the planner's Step and planning Time (the paper's columns; the env
plans once and caches, so later episodes report the same plan), path Length mean ± std over
agents, Success (the env's test: 95% of the agents within 3 standard deviations of the goal
before ``max_steps``), the episode's steps, tree and agent-agent contacts (agent-steps spent
touching), the deepest penetration into a tree, and the final distance between the swarm
and the goal: the 2-Wasserstein distance between the Gaussian fitted to the agents'
positions and the goal's Gaussian (its BRF-SN's μ, Σ, before the skewing; GMM-OT MW2 for
a goal of several components), in metres.

With ``--json PATH`` it writes a list of rows with the keys ``forest, reference, policy,
seed, steps, planning_seconds, episode_steps, length_mean, length_std, success,
tree_contacts, agent_contacts, final_distance`` (plus ``max_tree_penetration``).
Bad arguments (an unknown forest or planner, a missing or misfitting policy file) print
one clear message and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script from a checkout
    sys.path.insert(0, str(ROOT))

from agents import PotentialFieldPolicy, RandomPolicy, load_policy  # noqa: E402
from planners import PlannedMixture  # noqa: E402

REFERENCES = ("snmm-di", "snmm-apf", "gmm-apf", "none")
NAMED_FORESTS = ("forest-i", "forest-ii")
#: Trees and radius of ``random-SEED`` forests.
RANDOM_FOREST_TREES = 40
RANDOM_FOREST_RADIUS = 0.5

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


def resolve_forest(name: str) -> Any:
    """A forest name for ``forest_v0.parallel_env``: a named forest, ``random-SEED`` or a file.

    Raises
    ------
    ValueError
        For anything else, naming the accepted forms.
    """
    from swarm_env.forests import load, random_forest

    if name in NAMED_FORESTS:
        return name
    if name.startswith("random-"):
        try:
            seed = int(name.removeprefix("random-"))
        except ValueError:
            seed = None
        if seed is not None:
            return random_forest(RANDOM_FOREST_TREES, RANDOM_FOREST_RADIUS, seed)
    if name.endswith(".json"):
        return load(name)
    raise ValueError(
        f"unknown forest {name!r}: use one of {list(NAMED_FORESTS)}, random-SEED (an integer "
        "seed) or the path of a forest .json file"
    )


def resolve_reference(name: str) -> str | None:
    """The env's ``reference`` argument for a planner name (``none`` -> None)."""
    if name not in REFERENCES:
        raise ValueError(f"unknown planner {name!r}: use one of {list(REFERENCES)}")
    return None if name == "none" else name


def make_env(
    forest: str,
    reference: str,
    n_agents: int = 300,
    max_steps: int | None = None,
    render: bool = False,
) -> Any:
    """Build ``forest_v0.parallel_env`` from the command-line names (ValueError if unknown)."""
    from swarm_env import forest_v0

    kwargs: dict[str, Any] = {
        "n_agents": n_agents,
        "forest": resolve_forest(forest),
        "reference": resolve_reference(reference),
    }
    if max_steps is not None:
        kwargs["max_steps"] = max_steps
    if render:
        kwargs["render_mode"] = "rgb_array"
    return forest_v0.parallel_env(**kwargs)


def make_policy(name: str, env: Any, seed: int) -> Any:
    """``baseline`` / ``random`` / a policy file path -> a callable ``policy(observations)``."""
    if name == "baseline":
        return PotentialFieldPolicy(env)
    if name == "random":
        return RandomPolicy(env, seed)
    return load_policy(name, env)


def swarm_goal_distance(positions: np.ndarray, goal: Any) -> float:
    """W2 between the Gaussian fitted to the positions and the goal mixture (MW2), metres.

    ``sqrt(Σ_j w_j W2^2(N(m, C), N(μ_j, Σ_j)))`` with (m, C) the positions' mean and
    covariance (ddof=1) and (w_j, μ_j, Σ_j) the goal's parameters (its Gaussians, before the
    skewing by Q); POT's ``ot.gmm.dist_bures_squared`` gives the Bures-Wasserstein terms.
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
) -> tuple[dict[str, Any], list[tuple[int, np.ndarray, PlannedMixture | None]]]:
    """Run one seeded episode and measure it.

    Parameters
    ----------
    env : ForestEnv
    policy_name : str
        ``baseline``, ``random`` or a path (used to build the policy unless ``policy`` is given).
    seed : int
        ``env.reset(seed=seed)``; also the random policy's seed.
    policy : callable, optional
        A ready policy (a loaded file is reused across episodes).
    snapshot_steps : tuple of int
        Control periods at which to keep (t, positions, planned density); the last state is
        always kept too.
    frames : list, optional
        If given (and the env renders), ``env.render()`` frames are appended every
        ``frame_every`` steps.
    verbose : bool
        A tqdm bar over the episode's steps.

    Returns
    -------
    row : dict
        The keys of :data:`ROW_KEYS` plus ``max_tree_penetration`` (m, >= 0).
    snapshots : list of (t, positions (n, 2), PlannedMixture or None)
    """
    from tqdm.auto import tqdm

    from swarm_env.world import tree_gaps

    observations, infos = env.reset(seed=seed)
    if policy is None:
        policy = make_policy(policy_name, env, seed)
    forest = env.forest
    centers, radii = forest.tree_centers, forest.tree_radii
    radius = env.config.agent_radius
    wanted = set(int(s) for s in snapshot_steps)
    snapshots: list[tuple[int, np.ndarray, PlannedMixture | None]] = []

    def reference_now() -> PlannedMixture | None:
        if env.trajectory is None:
            return None
        return PlannedMixture.from_trajectory(env.trajectory, env.t)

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
        if radii.size:
            gap = float(tree_gaps(env.positions, centers, radii).min()) - radius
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
    planned = env.planned_trajectory
    row = {
        "forest": forest_label or forest.name,
        "reference": reference_label or (env.config.reference or "none"),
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
    }
    return row, snapshots


def format_rows(rows: list[dict[str, Any]]) -> str:
    """A fixed-width table of evaluation rows."""
    head = (
        f"{'forest':<10} {'reference':<9} {'policy':<10} {'seed':>4} {'Step':>5} "
        f"{'Time s':>7} {'Length m':>14} {'Success':>7} {'ep.steps':>8} {'tree c.':>8} "
        f"{'agent c.':>8} {'pen. mm':>7} {'dist m':>7}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        step = "-" if r["steps"] is None else str(r["steps"])
        secs = "-" if r["planning_seconds"] is None else f"{r['planning_seconds']:.2f}"
        policy = r["policy"] if len(r["policy"]) <= 10 else "..." + r["policy"][-7:]
        lines.append(
            f"{r['forest']:<10} {r['reference']:<9} {policy:<10} {r['seed']:>4} {step:>5} "
            f"{secs:>7} {r['length_mean']:>6.2f} ± {r['length_std']:<5.2f} "
            f"{'yes' if r['success'] else 'no':>7} {r['episode_steps']:>8} "
            f"{r['tree_contacts']:>8} {r['agent_contacts']:>8} "
            f"{1e3 * r['max_tree_penetration']:>7.1f} {r['final_distance']:>7.2f}"
        )
    return "\n".join(lines)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--forest", default="forest-i", help="forest-i, forest-ii, random-SEED, or a .json"
    )
    parser.add_argument("--reference", default="snmm-di", help=f"one of {', '.join(REFERENCES)}")
    parser.add_argument("--policy", default="baseline", help="baseline, random, or a policy .zip")
    parser.add_argument("--episodes", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-agents", type=int, default=300)
    parser.add_argument("--max-steps", type=int, default=None)
    parser.add_argument("--json", type=Path, default=None, help="write the rows here")
    parser.add_argument("--gif", type=Path, default=None, help="write the first episode here")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.episodes < 1:
        print(f"error: --episodes must be >= 1; got {args.episodes}", file=sys.stderr)
        return 2
    try:
        env = make_env(
            args.forest, args.reference, args.n_agents, args.max_steps, render=args.gif is not None
        )
        policy = None
        if args.policy not in ("baseline", "random"):
            policy = load_policy(args.policy, env)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = []
    t0 = time.perf_counter()
    for e in range(args.episodes):
        frames = [] if (args.gif is not None and e == 0) else None
        try:  # the env plans and places the agents at reset: too many agents, a failed plan
            row, _ = run_episode(
                env,
                args.policy,
                args.seed + e,
                policy=policy,
                frames=frames,
                verbose=not args.quiet,
                forest_label=args.forest,
            )
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        rows.append(row)
        if frames is not None:
            from swarm_env import write_gif

            write_gif(frames, args.gif)
    print(format_rows(rows))
    if not args.quiet:
        print(f"({len(rows)} episode(s) in {time.perf_counter() - t0:.1f} s)")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
