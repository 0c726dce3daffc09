"""Very large scale: 10,000 agents cross a scaled forest with SNMM-DI and the paper's controller.

Usage::

    snmm-swarm vlsr [--n-agents 10000] [--seed 0] [--forest-seed 0] [--max-steps T]
        [--frames 40] [--figure PATH] [--gif PATH] [--json PATH] [--quiet]

The forest is Forest-II's density of trees and agents scaled up
(:func:`swarm_env.scaled_forest`): ``round(50 n / 300)`` trees of radius 0.4 m with gaps of
at least 0.5 m, on a workspace, start and goal stretched by ``sqrt(n / 300)``, so that
``n`` agents are as crowded as the paper's 300 (``--forest-seed 2`` at 300 agents is
Forest-II itself). forest_v0 plans the swarm's density with SNMM-DI at reset and the paper's
controller (:class:`agents.PotentialFieldPolicy`, through its array path
``act_arrays``) drives every agent each control period, with ``env.step_arrays``: no dict
of 10,000 entries on the way. The run ends at the env's success test or after
``--max-steps`` control periods (default :func:`default_max_steps`).

It writes a figure of six snapshots of the swarm on the forest (``--figure``), a GIF of the
run (``--gif``, at most ``--frames`` frames, drawn by the env's ``rgb_array`` render) and a
JSON summary (``--json``): success, control periods, the planner's steps and time, the
reset time, the wall time per control period of the controller and of ``env.step``
(median, mean and 90th percentile, ms), contacts, path lengths, the final distance to the
goal and the process's peak RSS. Rendering and the penetration check are outside the
timings.
"""

from __future__ import annotations

import argparse
import math
import resource
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation import DEFAULT_ENV
from snmm_swarm.output import save_figure, write_atomic, write_json

__all__ = [
    "DEFAULT_FIGURE",
    "DEFAULT_GIF",
    "DEFAULT_JSON",
    "DEFAULT_N_AGENTS",
    "add_arguments",
    "command",
    "default_max_steps",
    "format_summary",
    "plot_snapshots",
    "run",
    "run_swarm",
]

DEFAULT_N_AGENTS = 10_000
DEFAULT_FIGURE = Path("results") / "vlsr.png"
DEFAULT_GIF = Path("results") / "vlsr.gif"
DEFAULT_JSON = Path("results") / "vlsr.json"
#: The default step budget: this many control periods per unit of scale (the crossing's
#: length grows with the scale; 300 agents cross Forest-II in about 250).
STEPS_PER_SCALE = 600
#: Snapshots in the figure.
SNAPSHOTS = 6
#: Frames per second of the GIF.
GIF_FPS = 8.0


def default_max_steps(n_agents: int) -> int:
    """``ceil(600 sqrt(n / 300))`` control periods: 600 for 300 agents, 3,465 for 10,000."""
    from swarm_env.forests import SCALE_AGENTS

    return math.ceil(STEPS_PER_SCALE * math.sqrt(n_agents / SCALE_AGENTS))


def _percentiles(seconds: list[float]) -> dict[str, float]:
    """Median, mean and 90th percentile of per-step times, in ms."""
    ms = 1e3 * np.asarray(seconds, dtype=np.float64)
    if ms.size == 0:
        return {"median": math.nan, "mean": math.nan, "p90": math.nan}
    return {
        "median": float(np.median(ms)),
        "mean": float(ms.mean()),
        "p90": float(np.percentile(ms, 90)),
    }


def _even(items: list, count: int) -> list:
    """At most ``count`` items spread evenly over ``items``, the first and the last kept."""
    if len(items) <= count:
        return list(items)
    picks = np.unique(np.round(np.linspace(0, len(items) - 1, count)).astype(int))
    return [items[i] for i in picks]


def run_swarm(
    n_agents: int = DEFAULT_N_AGENTS,
    *,
    seed: int = 0,
    forest_seed: int = 0,
    max_steps: int | None = None,
    frames: int = 40,
    verbose: bool = True,
    env_id: str = DEFAULT_ENV,
) -> tuple[dict[str, Any], list[np.ndarray]]:
    """One episode of ``n_agents`` agents through ``swarm_env.scaled_forest``, measured.

    Parameters
    ----------
    n_agents : int, >= 2
    seed : int, >= 0
        The episode's seed (``env.reset_arrays(seed=seed)``).
    forest_seed : int, >= 0
        The layout's seed.
    max_steps : int, optional
        The step budget; default :func:`default_max_steps`.
    frames : int, >= 1
        The most frames kept (the reset's, evenly spaced ones, and the last).
    verbose : bool
        Progress lines and a bar over the control periods.
    env_id : str
        The registered env the swarm runs in (the paper's forest_v0).

    Returns
    -------
    summary : dict
        The JSON summary (see the module docstring).
    frames : list of ndarray, each (height, width, 3) uint8
        The env's ``rgb_array`` frames, titled with the time.

    Raises
    ------
    ValueError
        For a bad argument, or a swarm that cannot start (too many agents for the start
        region).
    """
    from tqdm.auto import tqdm

    from agents import PotentialFieldPolicy
    from agents.evaluation import make_env, swarm_goal_distance
    from planners.validation import check_int
    from snmm_swarm.limits import MAX_AGENTS
    from swarm_env import scaled_forest

    n = check_int(n_agents, "n_agents", low=2, high=MAX_AGENTS)
    frames = check_int(frames, "frames", low=1)
    budget = default_max_steps(n) if max_steps is None else check_int(max_steps, "max_steps", low=1)

    def say(text: str) -> None:
        if verbose:
            print(text, flush=True)

    say(f"building the scaled forest for {n} agents ...")
    t0 = time.perf_counter()
    forest = scaled_forest(n, forest_seed)
    forest_seconds = time.perf_counter() - t0
    (x0, y0), (x1, y1) = forest.bounds
    size = f"{x1 - x0:.0f} m x {y1 - y0:.0f} m"
    say(f"  {len(forest.trees)} trees on {size} in {forest_seconds:.1f} s")
    env = make_env(forest, "snmm-di", n, budget, render=True, env_id=env_id)
    say("planning with SNMM-DI and placing the agents ...")
    t0 = time.perf_counter()
    observations, info = env.reset_arrays(seed=seed)
    reset_seconds = time.perf_counter() - t0
    say(f"  reset in {reset_seconds:.1f} s")
    policy = PotentialFieldPolicy(env)
    # Frames every `every` control periods: about `frames` of them over the planned crossing.
    planned_periods = env.trajectory.means.shape[0]
    every = max(1, math.ceil(min(budget, planned_periods) / frames))
    kept = [env.render()]
    radius = env.config.agent_radius
    controller_seconds: list[float] = []
    step_seconds: list[float] = []
    penetration = 0.0
    success = truncated = False
    bar = tqdm(total=budget, disable=not verbose, desc=f"vlsr {n} agents", unit="step")
    while not (success or truncated):
        t0 = time.perf_counter()
        actions = policy.act_arrays(observations)
        t1 = time.perf_counter()
        observations, _, success, truncated, info = env.step_arrays(actions)
        t2 = time.perf_counter()
        controller_seconds.append(t1 - t0)
        step_seconds.append(t2 - t1)
        if env.trees.k:
            gap = float(env.trees.query(env.positions, 1)[0].min()) - radius
            penetration = max(penetration, -gap)
        if env.t % every == 0 or success or truncated:
            kept.append(env.render())
        bar.update(1)
        bar.set_postfix(ms=f"{1e3 * (controller_seconds[-1] + step_seconds[-1]):.0f}")
    bar.close()
    planned = env.planned_trajectory
    lengths = info["path_length"]
    total = [a + b for a, b in zip(controller_seconds, step_seconds, strict=True)]
    dt = env.config.control_period
    summary = {
        "n_agents": n,
        "n_trees": len(forest.trees),
        "forest": forest.name,
        "bounds": [[x0, y0], [x1, y1]],
        "seed": int(seed),
        "forest_seed": int(forest_seed),
        "reference": "snmm-di",
        "policy": "baseline",
        "success": bool(success),
        "steps": int(env.t),
        "max_steps": budget,
        "planner_steps": int(planned.n_steps),
        "planning_seconds": float(planned.planning_seconds),
        "forest_seconds": forest_seconds,
        "reset_seconds": reset_seconds,
        "control_period_seconds": dt,
        "controller_ms": _percentiles(controller_seconds),
        "env_step_ms": _percentiles(step_seconds),
        "step_ms": _percentiles(total),
        "real_time_factor": float(dt / np.median(total)),
        "in_goal": float(np.mean(info["in_goal"])),
        "tree_contacts": int(np.sum(info["tree_contacts"])),
        "agent_contacts": int(np.sum(info["agent_contacts"])),
        "max_tree_penetration": float(penetration),
        "length_mean": float(np.mean(lengths)),
        "length_std": float(np.std(lengths)),
        "final_distance": swarm_goal_distance(env.positions, forest.goal),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }
    env.close()
    return summary, _even(kept, frames)


def plot_snapshots(frames: list[np.ndarray], path: Path, title: str = "") -> None:
    """:data:`SNAPSHOTS` frames spread over the run, on a grid of panels, written to ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    chosen = _even(frames, SNAPSHOTS)
    cols = min(3, len(chosen))
    rows = math.ceil(len(chosen) / cols)
    height, width = chosen[0].shape[:2]
    fig = Figure(figsize=(cols * width / 100.0, rows * height / 100.0 + 0.4), dpi=100)
    FigureCanvasAgg(fig)
    for i, frame in enumerate(chosen):
        ax = fig.add_subplot(rows, cols, i + 1)
        ax.imshow(frame, interpolation="none")
        ax.set_axis_off()
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout(pad=0.3)
    save_figure(fig, path, dpi=100)


def format_summary(summary: dict[str, Any]) -> str:
    """The run in a few lines."""
    s = summary
    c, e, t = s["controller_ms"], s["env_step_ms"], s["step_ms"]
    return "\n".join(
        [
            f"{s['n_agents']} agents, {s['n_trees']} trees ({s['forest']}), SNMM-DI "
            f"({s['planner_steps']} planner steps, {s['planning_seconds']:.2f} s)",
            f"success: {'yes' if s['success'] else 'no'} after {s['steps']} control periods "
            f"({100 * s['in_goal']:.0f}% in the goal region); reset {s['reset_seconds']:.1f} s",
            f"per control period ({1e3 * s['control_period_seconds']:.0f} ms simulated), "
            f"median / mean / p90: controller {c['median']:.1f} / {c['mean']:.1f} / "
            f"{c['p90']:.1f} ms, env.step {e['median']:.1f} / {e['mean']:.1f} / {e['p90']:.1f} ms, "
            f"both {t['median']:.1f} / {t['mean']:.1f} / {t['p90']:.1f} ms "
            f"({s['real_time_factor']:.2f}x real time)",
            f"contacts (agent-steps): trees {s['tree_contacts']}, agents {s['agent_contacts']}; "
            f"deepest into a tree {1e3 * s['max_tree_penetration']:.1f} mm",
            f"path length {s['length_mean']:.2f} ± {s['length_std']:.2f} m; final W2 to the goal "
            f"{s['final_distance']:.2f} m; peak RSS {s['peak_rss_mb']:.0f} MB",
        ]
    )


def command(
    *,
    n_agents: int = DEFAULT_N_AGENTS,
    seed: int = 0,
    forest_seed: int = 0,
    max_steps: int | None = None,
    frames: int = 40,
    figure: Path = DEFAULT_FIGURE,
    gif: Path = DEFAULT_GIF,
    json_path: Path = DEFAULT_JSON,
    env: str = DEFAULT_ENV,
    quiet: bool = False,
) -> dict[str, Any]:
    """``snmm-swarm vlsr``: run, print the summary, write the figure, the GIF and the JSON.

    Raises
    ------
    ValueError
        For a bad argument or a swarm that cannot start.
    """
    from swarm_env import write_gif

    summary, kept = run_swarm(
        n_agents,
        seed=seed,
        forest_seed=forest_seed,
        max_steps=max_steps,
        frames=frames,
        verbose=not quiet,
        env_id=env,
    )
    print(format_summary(summary))
    verdict = "success" if summary["success"] else "no success"
    title = f"{summary['n_agents']} agents, SNMM-DI and the paper's controller: {verdict}"
    plot_snapshots(kept, figure, title)
    write_atomic(gif, lambda tmp: write_gif(kept, tmp, fps=GIF_FPS))
    summary["figure"], summary["gif"], summary["frames"] = str(figure), str(gif), len(kept)
    write_json(json_path, summary)
    print(f"figure: {figure}\ngif: {gif}\njson: {json_path}")
    return summary


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``snmm-swarm vlsr`` options."""
    from snmm_swarm import arguments as types
    from snmm_swarm.options import add_env, add_quiet

    p.add_argument("--n-agents", type=types.agent_count(2), default=10_000)
    p.add_argument("--seed", type=types.seed, default=0, help="the episode's seed")
    p.add_argument("--forest-seed", type=types.seed, default=0, help="the layout's seed")
    p.add_argument(
        "--max-steps",
        type=types.int_at_least(1),
        default=None,
        help="step budget (default 600 sqrt(n / 300))",
    )
    p.add_argument("--frames", type=types.int_at_least(1), default=40, help="GIF frames at most")
    p.add_argument("--figure", type=types.figure_file, default="results/vlsr.png")
    p.add_argument("--gif", type=types.gif_file, default="results/vlsr.gif")
    p.add_argument("--json", dest="json_path", type=types.output_file, default="results/vlsr.json")
    add_env(p, DEFAULT_ENV, "the env the swarm runs in (the paper's: forest_v0)")
    add_quiet(p)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """``snmm-swarm vlsr`` from its parsed arguments (the memory checked first)."""
    from snmm_swarm.options import check_swarm_memory, options

    check_swarm_memory(args.n_agents)
    return command(**options(args))
