"""Draw one disturbed episode (a moved goal and wind) open loop beside closed loop.

Usage::

    PYTHONPATH=. python benchmarks/closed_loop_figure.py [--agents 120] [--seed 3]
        [--png docs/figures/closed_loop.png] [--gif docs/figures/closed_loop.gif]

Both envs are forest_v0 on Forest-I with SNMM-DI, the same seed and the same disturbances
(the goal moves 4 m at step 80; a 0.4 m/s wind with gusts); both are driven by the paper's
controller (``agents.PotentialFieldPolicy``); the right one re-plans every 20 control
periods. The planned density in force is drawn under the agents (the plan of the last
re-plan on the right), the goal region as it is now in red. The figure shows four moments
of the episode, the GIF every 10th step.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

import swarm_env
from agents import PotentialFieldPolicy
from snmm_swarm.output import write_atomic
from swarm_env.disturbances import GoalShiftConfig, WindConfig
from swarm_env.rendering import ForestRenderer, _draw_goal_regions, write_gif

DISTURBANCES = dict(
    goal_shift=GoalShiftConfig(4.0, first=80, last=81),
    wind=WindConfig(speed=0.4, gust=0.13),
)


def _env(n_agents: int, replan_every: int):
    return swarm_env.make(
        "forest_v0",
        n_agents=n_agents,
        forest="forest-i",
        reference="snmm-di",
        max_steps=500,
        replan_every=replan_every,
        **DISTURBANCES,
    )


def _frame(renderer: ForestRenderer, env, label: str, drawn: list) -> np.ndarray:
    goal = env._loop.goal
    if goal is not env.forest.goal and not drawn:  # the moved goal, once it has moved
        _draw_goal_regions(
            renderer.axes, dataclasses.replace(env.forest, goal=goal), lw=1.5, zorder=3
        )
        drawn.append(True)
    t = env.t * env.config.control_period
    in_goal = env.in_goal()[env.working()].mean()
    return renderer.draw(
        env.positions,
        reference=env._reference_grid(),
        title=f"{label}   t = {t:.0f} s   in goal {100 * in_goal:.0f}%",
    )


def run(n_agents: int, seed: int, every: int = 10) -> tuple[list, list]:
    """The frames of both episodes (every ``every`` steps) and their labels."""
    frames: list[list[np.ndarray]] = []
    for label, k in (("open loop", 0), ("closed loop (re-plan every 20)", 20)):
        env = _env(n_agents, k)
        env.reset_arrays(seed=seed)
        policy = PotentialFieldPolicy(env)
        renderer = ForestRenderer(env.forest, width_inches=4.0, dpi=70)
        drawn: list = []
        out = [_frame(renderer, env, label, drawn)]
        while env.agents:
            env.step_arrays(policy.act_arrays())
            if env.t % every == 0 or not env.agents:
                out.append(_frame(renderer, env, label, drawn))
        renderer.close()
        frames.append(out)
    return frames[0], frames[1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", type=int, default=120)
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--png", default="docs/figures/closed_loop.png")
    p.add_argument("--gif", default="docs/figures/closed_loop.gif")
    args = p.parse_args()
    left, right = run(args.agents, args.seed)
    n = max(len(left), len(right))
    pad = [f[min(i, len(f) - 1)] for f in (left, right) for i in range(n)]
    pairs = [np.concatenate([pad[i], pad[n + i]], axis=1) for i in range(n)]
    gif = [*pairs[::2], pairs[-1]]
    write_atomic(Path(args.gif), lambda tmp: write_gif(gif, tmp, fps=4))
    picks = [0, n // 4, n // 2, n - 1]
    figure = np.concatenate([pairs[i] for i in picks], axis=0)
    from PIL import Image

    write_atomic(Path(args.png), lambda tmp: Image.fromarray(figure).save(tmp, optimize=True))
    print(f"{args.png}: {len(picks)} moments; {args.gif}: {len(gif)} frames")


if __name__ == "__main__":
    main()
