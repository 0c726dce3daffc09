"""Very large swarms: forest, reset, env.step, controller and bare pymunk from 300 to 30,000.

Usage: ``python benchmarks/bench_scale.py [--sizes 300 1000 3000 10000 30000]
[--max-agents N] [--steps 20] [--physics-threads 1] [--episode N] [--json PATH]``.

Every size runs in a fresh process (so that each reads its own peak resident memory, and no
plan or grid cached by a smaller size helps a larger one) on
``swarm_env.scaled_forest(n)``: Forest-II's densities of trees and of agents for n agents
(``random_forest(round(50 n / 300), 0.4, 2, min_gap=0.5, scale=sqrt(n / 300))``),
``reference="snmm-di"`` and the paper's controller (``agents.PotentialFieldPolicy``, its
array path ``act_arrays``). The figures of one size:

- **imports**: importing the controller and POT (which the plan's re-timing imports on
  first use, and which imports torch); paid once per process, kept out of the reset;
- **forest**: building the layout (placing the trees, the start and goal mixtures on the
  0.1 m quadrature grid, the passage check); **env**: constructing the env (tree index);
- **reset**: ``env.reset_arrays(seed=0)`` in a process that has never planned: SNMM-DI's
  plan and its re-timing, the start positions, the pymunk space, the first observation;
  **controller init**: ``PotentialFieldPolicy(env)``;
- **controller** and **env.step**: the median over ``--steps`` control periods of the
  closed loop ``A = policy.act_arrays(obs); env.step_arrays(A)``, each timed on its own;
- **bare pymunk**: a copy of the same pymunk space, stepped with the same commanded
  velocities (set through ``pymunk.batch``, then the same sub-steps, positions read back
  through ``pymunk.batch``): the physics any env on pymunk pays. The copy's positions are
  checked to equal the env's after each step. Blocks of env steps and bare steps alternate,
  so that other load on the machine hits both alike;
- **threaded**: bare physics in a crowd (every agent driven towards its start component's
  mean for 20 control periods, then 10 more timed) with pymunk's threaded solver
  (``physics_threads=2``) against one thread, the crowd's contacts, and whether two
  threaded runs with the same commands stay bit-identical (and equal the one-thread run);
  and the same for pymunk's SIMD contact solver (``space.solver_mode = SolverMode.AUTO``);
- **neighbours**: after each timed env step, ``swarm_env.sensing.nearest_neighbours`` (the
  ``scipy.spatial.cKDTree`` build and k-nearest query the observation makes) timed again on
  its own at the same positions: the part of env.step no numpy work can shed;
- **peak RSS**: ``resource.getrusage`` of the process at the end.

The parent prints a table, the cost per agent-step (env.step plus controller over n) at
each size relative to 300, env.step over bare pymunk, and each cost's scaling exponent b
(least squares of log cost = a + b log n over the sizes run). ``--episode N`` also runs the
size N to the end of its episode (success or ``ceil(600 sqrt(n / 300))`` control periods)
and reports its length, success and mean times.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

SIZES = (300, 1000, 3000, 10000, 30000)
#: Control periods per episode per unit of scale (as ``snmm-swarm vlsr``).
STEPS_PER_SCALE = 600
#: Costs whose scaling exponent is fitted, and their labels.
COSTS = {
    "forest_s": "forest",
    "reset_s": "reset",
    "env_step_ms": "env.step",
    "controller_ms": "controller",
    "bare_ms": "bare pymunk",
    "neighbours_ms": "neighbours",
    "peak_rss_mb": "peak RSS",
}


# -- one size, in its own process ---------------------------------------------------------


def _bare_stepper(world):
    """A function stepping ``world``'s space with pymunk alone: batch I/O and sub-steps."""
    import pymunk.batch as pb

    space, dt, substeps = world.space, world._dt, world.substeps
    ids = pb.Buffer()
    pb.get_space_bodies(space, pb.BodyFields.BODY_ID, ids)
    order = {body.id: i for i, body in enumerate(world.bodies)}
    rows = np.array([order.get(int(i), -1) for i in np.frombuffer(ids.int_buf(), np.uintp)])
    agent_rows = np.flatnonzero(rows >= 0)
    records = np.zeros((rows.size, 2))
    write, read = pb.Buffer(), pb.Buffer()
    write.set_float_buf(records)
    fields = pb.BodyFields.POSITION | pb.BodyFields.VELOCITY

    def step(velocities: np.ndarray) -> np.ndarray:
        records[agent_rows] = velocities[rows[agent_rows]]
        pb.set_space_bodies(space, pb.BodyFields.VELOCITY, write)
        for _ in range(substeps):
            space.step(dt)
        read.clear()
        pb.get_space_bodies(space, fields, read)
        out = np.frombuffer(read.float_buf(), np.float64).reshape(-1, 4)[agent_rows]
        positions = np.empty((len(world.bodies), 2))
        positions[rows[agent_rows]] = out[:, :2]
        return positions

    return step


def _threaded_probe(forest, positions, steps):
    """Bare physics with one and two solver threads in a crowd, from the same positions.

    Every agent is driven towards the mean of its nearest start component for ``2 steps``
    control periods (on one thread) to make a crowd with many contacts; from there
    one-thread and two-thread worlds take ``steps`` more periods with the same commands.
    Returns the contacts in the crowd, ms per period with 1 thread and with 2, whether two
    2-thread runs agreed bit for bit, and whether a 2-thread run agreed with the 1-thread
    run; and the same for pymunk's SIMD contact solver (``solver_mode=AUTO``, one thread)
    where pymunk has it.
    """
    import pymunk
    from scipy.spatial import cKDTree

    from swarm_env.world import SwarmWorld

    means = np.asarray(forest.start.means_)

    def towards_centroid(P):  # of the agent's nearest start component
        nearest = np.argmin(((P[:, None, :] - means[None]) ** 2).sum(axis=2), axis=1)
        d = means[nearest] - P
        return d / np.maximum(1e-9, np.linalg.norm(d, axis=1, keepdims=True))

    world = SwarmWorld(forest.trees, forest.bounds, positions)
    for _ in range(2 * steps):
        world.step(towards_centroid(world.positions))
    crowd = world.positions.copy()
    r = world.agent_radius
    contacts = len(cKDTree(crowd).query_pairs(2 * r + 1e-3))
    commands = []
    for _ in range(steps):
        commands.append(towards_centroid(world.positions))
        world.step(commands[-1])

    def run(threads, accelerated=False):
        world = SwarmWorld(forest.trees, forest.bounds, crowd, threads=threads)
        if accelerated:  # pymunk >= 7.4: its AVX2 (or other SIMD) contact solver if built
            world.space.solver_mode = pymunk.SolverMode.AUTO
        t0 = time.perf_counter()
        for v in commands:
            world.step(v)
        return (time.perf_counter() - t0) / steps, world.positions.copy()

    one, p1 = run(1)
    two, p2 = run(2)
    _, p2b = run(2)
    out = {
        "crowd_contacts": contacts,
        "bare_ms": {"1": 1e3 * one, "2": 1e3 * two},
        "repeatable": bool(np.array_equal(p2, p2b)),
        "equals_one_thread": bool(np.array_equal(p1, p2)),
    }
    if hasattr(pymunk, "SolverMode"):
        simd, p3 = run(1, accelerated=True)
        _, p3b = run(1, accelerated=True)
        out["simd_solver"] = {
            "bare_ms": 1e3 * simd,
            "repeatable": bool(np.array_equal(p3, p3b)),
            "equals_baseline": bool(np.array_equal(p1, p3)),
        }
    return out


def measure(n: int, steps: int, blocks: int, threads: int, episode: bool) -> dict:
    """Every figure of one size (see the module docstring)."""
    t0 = time.perf_counter()
    import ot.gaussian  # noqa: F401  (the re-timing's import, paid here, not in the reset)

    from agents import PotentialFieldPolicy
    from swarm_env import forest_v0, scaled_forest
    from swarm_env.actions import velocity_array
    from swarm_env.sensing import nearest_neighbours

    out: dict = {"n_agents": n, "imports_s": time.perf_counter() - t0}
    t0 = time.perf_counter()
    forest = scaled_forest(n)
    out["forest_s"] = time.perf_counter() - t0
    out["n_trees"] = len(forest.trees)
    max_steps = math.ceil(STEPS_PER_SCALE * math.sqrt(n / 300))
    t0 = time.perf_counter()
    env = forest_v0.parallel_env(
        n_agents=n,
        forest=forest,
        reference="snmm-di",
        max_steps=max_steps,
        physics_threads=threads,
    )
    out["env_init_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    obs, _ = env.reset_arrays(seed=0)
    out["reset_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    policy = PotentialFieldPolicy(env)
    out["controller_init_s"] = time.perf_counter() - t0
    act = getattr(policy, "act_arrays", None) or (lambda _obs: policy.actions())
    max_speed = env.config.max_speed

    def closed_loop_step(obs):
        t0 = time.perf_counter()
        A = act(obs)
        t1 = time.perf_counter()
        obs, _, terminated, truncated, info = env.step_arrays(A)
        t2 = time.perf_counter()
        return obs, A, t1 - t0, t2 - t1, terminated or truncated, info

    for _ in range(2):  # warm up
        obs, *_ = closed_loop_step(obs)
    ctrl, env_t, bare, knn = [], [], [], []
    k_neighbours = max(env.k_neighbours, 1)
    same, ended, info = True, False, None
    per_block = max(1, steps // blocks)
    for _ in range(blocks):
        twin = copy.deepcopy(env.world)  # the same state, re-indexed alike (swarm_env.world)
        bare_step = _bare_stepper(twin)
        block = []
        for _ in range(per_block):
            obs, A, c, e, ended, info = closed_loop_step(obs)
            ctrl.append(c)
            env_t.append(e)
            t0 = time.perf_counter()
            nearest_neighbours(env.world.positions, k_neighbours)
            knn.append(time.perf_counter() - t0)
            block.append((velocity_array(A, n, max_speed), env.world.positions.copy()))
            if ended:
                break
        for velocities, positions in block:
            t0 = time.perf_counter()
            reached = bare_step(velocities)
            bare.append(time.perf_counter() - t0)
            same &= bool(np.array_equal(reached, positions))
        if ended:
            break
    out.update(
        steps_timed=len(env_t),
        controller_ms=1e3 * statistics.median(ctrl),
        env_step_ms=1e3 * statistics.median(env_t),
        bare_ms=1e3 * statistics.median(bare),
        neighbours_ms=1e3 * statistics.median(knn),
        bare_matches_env=same,
    )
    out["threaded"] = _threaded_probe(forest, env.world.positions.copy(), 10)
    if episode:
        t_start, step_times = time.perf_counter(), []
        while not ended:
            obs, _, c, e, ended, info = closed_loop_step(obs)
            step_times.append(c + e)
        out["episode"] = {
            "control_periods": int(env.t),
            "max_steps": max_steps,
            "success": bool(info["in_goal"].mean() >= env.config.success_fraction),
            "in_goal_fraction": float(info["in_goal"].mean()),
            "mean_step_ms": 1e3 * float(np.mean(step_times)),
            "wall_s": time.perf_counter() - t_start,
        }
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


# -- the parent: one process per size, the table, the fits ---------------------------------


def exponent(ns: list[int], costs: list[float]) -> float:
    """b of the least-squares fit log cost = a + b log n."""
    return float(np.polyfit(np.log(ns), np.log(costs), 1)[0])


def _run_size(n: int, args: argparse.Namespace) -> dict:
    command = [sys.executable, __file__, "--worker", str(n), "--steps", str(args.steps)]
    command += ["--blocks", str(args.blocks), "--physics-threads", str(args.physics_threads)]
    if args.episode == n:
        command.append("--run-episode")
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    done = subprocess.run(command, capture_output=True, text=True, env=env, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"size {n} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def summarise(rows: list[dict]) -> dict:
    """Ratios to the smallest size and the fitted exponents."""
    ns = [r["n_agents"] for r in rows]
    base = rows[0]
    per_agent = [(r["env_step_ms"] + r["controller_ms"]) / r["n_agents"] for r in rows]
    summary = {
        "per_agent_step_ratio": {
            str(r["n_agents"]): p / per_agent[0] for r, p in zip(rows, per_agent, strict=True)
        },
        "env_over_bare": {str(r["n_agents"]): r["env_step_ms"] / r["bare_ms"] for r in rows},
        "neighbours_over_bare": {
            str(r["n_agents"]): r["neighbours_ms"] / r["bare_ms"] for r in rows
        },
        "reference_size": base["n_agents"],
    }
    if len(rows) >= 2:
        summary["exponents"] = {k: exponent(ns, [r[k] for r in rows]) for k in COSTS}
    return summary


def table(rows: list[dict], summary: dict) -> str:
    """The printed table."""
    head = (
        f"{'agents':>7} {'trees':>6} {'forest s':>9} {'reset s':>8} {'env.step ms':>12} "
        f"{'ctrl ms':>8} {'bare ms':>8} {'env/bare':>9} {'k-NN/bare':>10} {'per agent-step':>15} "
        f"{'2 threads':>10} {'RSS MB':>7}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        n = str(r["n_agents"])
        th = r["threaded"]["bare_ms"]
        lines.append(
            f"{r['n_agents']:>7,} {r['n_trees']:>6,} {r['forest_s']:>9.2f} {r['reset_s']:>8.2f} "
            f"{r['env_step_ms']:>12.1f} {r['controller_ms']:>8.1f} {r['bare_ms']:>8.1f} "
            f"{summary['env_over_bare'][n]:>8.2f}x "
            f"{summary['neighbours_over_bare'][n]:>9.2f}x "
            f"{summary['per_agent_step_ratio'][n]:>14.2f}x "
            f"{th['1'] / th['2']:>9.2f}x {r['peak_rss_mb']:>7.0f}"
        )
    if "exponents" in summary:
        fits = ", ".join(f"{COSTS[k]} {b:.2f}" for k, b in summary["exponents"].items())
        lines.append(f"scaling exponents (cost ~ n^b): {fits}")
    lines.append(
        "per agent-step: (env.step + controller) / n relative to "
        f"{summary['reference_size']} agents; k-NN: the observation's neighbour search alone "
        "(cKDTree); 2 threads: bare pymunk's speed-up in a crowd with physics_threads=2"
    )
    for r in rows:
        th = r["threaded"]
        line = (
            f"crowd at {r['n_agents']:,} agents ({th['crowd_contacts']:,} contacts): 1 thread "
            f"{th['bare_ms']['1']:.1f} ms, 2 threads {th['bare_ms']['2']:.1f} ms "
            f"(repeatable: {th['repeatable']}, equal to 1 thread: {th['equals_one_thread']})"
        )
        simd = th.get("simd_solver")
        if simd:
            line += (
                f"; SIMD solver {simd['bare_ms']:.1f} ms (repeatable: {simd['repeatable']}, "
                f"equal to the baseline solver: {simd['equals_baseline']})"
            )
        lines.append(line)
    for r in rows:
        if not r["bare_matches_env"]:
            lines.append(f"WARNING: bare pymunk did not reproduce the env at {r['n_agents']}")
        ep = r.get("episode")
        if ep:
            lines.append(
                f"episode at {r['n_agents']:,} agents: {ep['control_periods']} control periods "
                f"(limit {ep['max_steps']}), success {ep['success']} "
                f"({100 * ep['in_goal_fraction']:.1f}% in the goal), "
                f"{ep['mean_step_ms']:.0f} ms per period, {ep['wall_s']:.0f} s"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    parser.add_argument("--max-agents", type=int, default=None, help="stop after this size")
    parser.add_argument("--steps", type=int, default=20, help="timed control periods a size")
    parser.add_argument("--blocks", type=int, default=4, help="env/bare alternations")
    parser.add_argument("--physics-threads", type=int, default=1, choices=(1, 2))
    parser.add_argument("--episode", type=int, default=None, help="run this size to the end")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--worker", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--run-episode", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker is not None:
        result = measure(
            args.worker, args.steps, args.blocks, args.physics_threads, args.run_episode
        )
        print(json.dumps(result))
        return 0
    sizes = sorted(n for n in args.sizes if args.max_agents is None or n <= args.max_agents)
    if args.episode is not None and args.episode not in sizes:
        parser.error(f"--episode {args.episode} is not among the sizes {sizes}")
    if args.json is not None:
        from snmm_swarm.output import check_output_file

        check_output_file(args.json)
    rows = []
    for n in sizes:
        print(f"{n:,} agents ...", file=sys.stderr, flush=True)
        rows.append(_run_size(n, args))
    summary = summarise(rows)
    print(table(rows, summary))
    if args.json is not None:
        from snmm_swarm.output import write_json

        settings = {k: v for k, v in vars(args).items() if k not in ("worker", "run_episode")}
        settings["json"] = str(args.json)
        write_json(
            args.json,
            {
                "settings": settings,
                "load_average": os.getloadavg(),
                "cpus": os.cpu_count(),
                "rows": rows,
                "summary": summary,
            },
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
