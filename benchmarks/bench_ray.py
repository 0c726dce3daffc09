"""Ray: RLlib training throughput against the native SB3 path, and the benchmark as Ray tasks.

Usage: ``python benchmarks/bench_ray.py [--part training|suite|both] [--n-agents 20]
[--iterations 4] [--repeats 2] [--suite-layouts 8] [--suite-agents 300]
[--suite-policy pretrained] [--json PATH]``. Needs the distributed extra (it says so and
exits 0 without it, so ``make bench`` runs everywhere).

**training**: the same PPO run as ``snmm-swarm train`` (forest_v1, a random training layout
per reset, SNMM-DI reference, ``--n-agents`` agents, episodes of 200 control periods,
``n_steps`` 128 per agent, 4 epochs, minibatch a quarter of the rollout, 2 x 64) on four
routes: **SB3** (``snmm_swarm.train``: ``SwarmVecEnv`` and stable-baselines3 PPO in this
process) and **RLlib** with 0, 1 and 2 env runners (``snmm_swarm.train_rllib.build_config``
on a local Ray of 2 CPUs). One iteration is one rollout of ``128 x n_agents x max(N, 1)``
agent-steps and its update. Each measurement times ``iterations`` iterations after one
warm-up iteration (which plans the first layouts and starts the runners); agent-steps/s is
agent-steps over that wall time. Routes alternate ``repeats`` times; the table gives
medians over the repeats.

**suite**: ``agents.benchmark.run_suite`` on the first ``suite-layouts`` layouts of
forest-suite-v1 (both episode seeds) with ``suite-agents`` agents and ``suite-policy``:
serially in this process (each episode timed), as Ray tasks on a local Ray of 2 CPUs (the
wall time includes starting Ray), and in 2 worker processes. The rows of the three runs must
be equal. From the serial per-episode costs the script estimates the wall time of the whole
suite on W one-CPU workers: the longest-processing-time-first schedule of the 48 episodes
(costs of the layouts not measured drawn from the measured ones in turn) plus the measured
start of Ray (a local Ray, a first task on each of 2 workers importing the package, the
shutdown).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

N_STEPS = 128
MAX_STEPS = 200
N_EPOCHS = 4


def _settings(n_agents):
    from snmm_swarm.train_settings import EnvSettings, PPOSettings

    env = EnvSettings(env="forest_v1", forest="random", n_agents=n_agents, max_steps=MAX_STEPS)
    return env, PPOSettings(n_steps=N_STEPS, n_epochs=N_EPOCHS, net_arch=(64, 64))


def _sb3(n_agents, iterations, seed):
    from stable_baselines3 import PPO

    from snmm_swarm.train import make_vec_env

    env, ppo = _settings(n_agents)
    vec = make_vec_env(env)
    model = PPO("MlpPolicy", vec, seed=seed, device="cpu", **ppo.kwargs(env.n_slots))
    rollout = N_STEPS * env.n_slots
    model.learn(total_timesteps=rollout)  # warm-up
    t0 = time.perf_counter()
    model.learn(total_timesteps=rollout * iterations, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    vec.close()
    return {"agent_steps": rollout * iterations, "wall": wall}


def _rllib(n_agents, iterations, seed, runners):
    from snmm_swarm.train_rllib import _agent_steps, build_config

    env, ppo = _settings(n_agents)
    algo = build_config(env, ppo, seed=seed, num_env_runners=runners).build_algo()
    try:
        warm = algo.train()  # warm-up
        results, t0 = [], time.perf_counter()
        for _ in range(iterations):
            results.append(algo.train())
        wall = time.perf_counter() - t0
    finally:
        algo.stop()
    steps = _agent_steps(results[-1]) - _agent_steps(warm)
    return {"agent_steps": steps, "wall": wall}


def training(args):
    import ray

    routes = ["SB3", "RLlib N=0", "RLlib N=1", "RLlib N=2"]
    runs = {r: [] for r in routes}
    ray.init(
        address="local",
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        logging_level="ERROR",
    )
    try:
        for rep in range(args.repeats):
            for route in routes:
                seed = rep
                if route == "SB3":
                    m = _sb3(args.n_agents, args.iterations, seed)
                else:
                    m = _rllib(args.n_agents, args.iterations, seed, int(route[-1]))
                m["rate"] = m["agent_steps"] / m["wall"]
                runs[route].append(m)
                print(f"  {route:10s} repeat {rep}: {m['rate']:.0f} agent-steps/s", flush=True)
    finally:
        ray.shutdown()
    ref = statistics.median(m["rate"] for m in runs["SB3"])
    rows = []
    for route in routes:
        rate = statistics.median(m["rate"] for m in runs[route])
        rows.append({"route": route, "agent_steps_per_s": rate, "x_sb3": rate / ref})
    print(f"\nPPO, forest_v1 random layouts, {args.n_agents} agents, n_steps {N_STEPS}, ", end="")
    print(f"{args.iterations} iterations after a warm-up, median of {args.repeats}")
    print("| route | agent-steps/s | x SB3 |")
    print("|---|---|---|")
    for r in rows:
        print(f"| {r['route']} | {r['agent_steps_per_s']:.0f} | {r['x_sb3']:.2f} |")
    return {"routes": rows, "runs": runs}


def _lpt(costs, workers):
    loads = [0.0] * workers
    for c in sorted(costs, reverse=True):
        i = loads.index(min(loads))
        loads[i] += c
    return max(loads)


def _import_package():
    import agents.benchmark  # noqa: F401  (what an episode task imports first)

    return True


def _ray_start():
    """Seconds to start a local Ray, run a first task on each of 2 workers, and stop it."""
    from agents.ray_session import ray_session

    t0 = time.perf_counter()
    with ray_session(quiet=True) as ray:
        task = ray.remote(num_cpus=1)(_import_package)
        ray.get([task.remote() for _ in range(2)])
    return time.perf_counter() - t0


def suite(args):
    from agents.benchmark import SUITE, BenchmarkSuite, _episode, run_suite

    small = BenchmarkSuite(
        name=SUITE.name,
        layouts=SUITE.layouts[: args.suite_layouts],
        episode_seeds=SUITE.episode_seeds,
    )
    episodes = small.episodes()
    costs, serial_rows = [], []
    t0 = time.perf_counter()
    for i, s in episodes:
        e0 = time.perf_counter()
        serial_rows.append(_episode(small, i, s, args.suite_policy, args.suite_agents, None))
        costs.append(time.perf_counter() - e0)
    serial = time.perf_counter() - t0
    print(f"  serial: {serial:.1f} s for {len(episodes)} episodes", flush=True)
    start = _ray_start()
    print(f"  ray start (init, 2 workers importing the package, shutdown): {start:.1f} s")
    t0 = time.perf_counter()
    ray_rows = run_suite(
        args.suite_policy, n_agents=args.suite_agents, progress=False, suite=small, ray=True
    )
    ray_wall = time.perf_counter() - t0
    print(f"  ray:    {ray_wall:.1f} s", flush=True)
    t0 = time.perf_counter()
    pool_rows = run_suite(
        args.suite_policy, n_agents=args.suite_agents, progress=False, suite=small, workers=2
    )
    pool_wall = time.perf_counter() - t0
    print(f"  pool:   {pool_wall:.1f} s", flush=True)
    equal = serial_rows == ray_rows == pool_rows
    overhead = start
    full = [costs[k % len(costs)] for k in range(len(SUITE.episodes()))]
    estimate = {w: _lpt(full, w) + (overhead if w > 1 else 0.0) for w in (1, 2, 4, 8, 16, 24, 48)}
    print(
        f"\nsuite: {len(episodes)} episodes of {small.name} ({args.suite_agents} agents, ", end=""
    )
    print(f"policy {args.suite_policy}); rows equal across the three runs: {equal}")
    print("| run | wall [s] | speedup vs serial |")
    print("|---|---|---|")
    for name, wall in (("serial", serial), ("Ray, 2 CPUs", ray_wall), ("2 processes", pool_wall)):
        print(f"| {name} | {serial if name == 'serial' else wall:.1f} | {serial / wall:.2f} |")
    print(
        f"\nper-episode cost: median {statistics.median(costs):.1f} s, "
        f"min {min(costs):.1f}, max {max(costs):.1f}; Ray start {overhead:.1f} s; "
        f"2-CPU schedule of the measured costs {_lpt(costs, 2):.1f} s"
    )
    print("| workers (1 CPU each) | full-suite wall estimate [s] | speedup |")
    print("|---|---|---|")
    for w, t in estimate.items():
        print(f"| {w} | {t:.0f} | {estimate[1] / t:.1f} |")
    return {
        "episodes": len(episodes),
        "costs": costs,
        "serial": serial,
        "ray": ray_wall,
        "pool": pool_wall,
        "rows_equal": equal,
        "overhead": overhead,
        "estimate": estimate,
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--part", choices=("training", "suite", "both"), default="both")
    p.add_argument("--n-agents", type=int, default=20)
    p.add_argument("--iterations", type=int, default=4)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--suite-layouts", type=int, default=8)
    p.add_argument("--suite-agents", type=int, default=300)
    p.add_argument("--suite-policy", default="pretrained")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    try:
        import ray.rllib  # noqa: F401
    except ImportError:
        print("bench_ray: needs the distributed extra (pip install 'snmm-swarm[distributed]')")
        return 0
    out = {"load_average": os.getloadavg()}
    if args.part in ("training", "both"):
        out["training"] = training(args)
    if args.part in ("suite", "both"):
        out["suite"] = suite(args)
    out["load_average_end"] = os.getloadavg()
    print(f"\nload average at start {out['load_average']}, at end {out['load_average_end']}")
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
