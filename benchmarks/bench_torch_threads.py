"""The shipped policy's 300-agent forward pass, two processes side by side: torch's default
threads against the rule of agents.torch_threads, in the same run.

Usage: ``python benchmarks/bench_torch_threads.py [--passes N] [--rounds R] [--workers W]``.

``W`` (default 2, what ``snmm-swarm benchmark`` runs) spawned processes each load
``agents.load_policy("pretrained", env)`` on a 300-agent ``forest_v1`` env (the suite's
first layout), then wait at a barrier and time ``N`` forward passes of the whole swarm's
observations (the policy's ``model.predict`` on one (300, obs_dim) batch) together. Rounds
alternate: torch's default threads (one per core in each process), then the rule
(``set_torch_threads(None, workers=W)``), ``R`` times each, so other load on the machine
hits both alike. Reported: the median forward pass of each round's slowest process, and the
ratio default / rule.
"""

from __future__ import annotations

import argparse
import multiprocessing
import statistics
import time


def _worker(mode: str, workers: int, passes: int, barrier, out) -> None:
    import numpy as np
    import torch

    from agents import load_policy
    from agents.benchmark import SUITE, _make_env
    from agents.torch_threads import set_torch_threads

    threads = set_torch_threads(None, workers=workers) if mode == "rule" else None
    threads = torch.get_num_threads() if threads is None else threads
    env = _make_env(SUITE.layouts[0].build(), 300, None)
    obs, _ = env.reset_arrays(seed=0)
    policy = load_policy("pretrained", env)
    batch = np.asarray(obs, dtype=np.float32)
    policy.model.predict(batch, deterministic=True)  # warm up
    barrier.wait()
    times = []
    for _ in range(passes):
        t0 = time.perf_counter()
        policy.model.predict(batch, deterministic=True)
        times.append(time.perf_counter() - t0)
    out.put((mode, threads, statistics.median(times)))


def _round(mode: str, workers: int, passes: int) -> tuple[int, float]:
    context = multiprocessing.get_context("spawn")
    barrier, out = context.Barrier(workers), context.Queue()
    procs = [
        context.Process(target=_worker, args=(mode, workers, passes, barrier, out))
        for _ in range(workers)
    ]
    for p in procs:
        p.start()
    results = [out.get() for _ in procs]
    for p in procs:
        p.join()
    return results[0][1], max(r[2] for r in results)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--passes", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    figures: dict[str, list[float]] = {"default": [], "rule": []}
    threads = {}
    for _ in range(args.rounds):
        for mode in ("default", "rule"):
            threads[mode], t = _round(mode, args.workers, args.passes)
            figures[mode].append(t)
            print(f"  {mode:>7}: {threads[mode]} thread(s), forward pass {t * 1e3:.2f} ms")
    d, r = statistics.median(figures["default"]), statistics.median(figures["rule"])
    print(
        f"{args.workers} processes side by side, 300 agents: default ({threads['default']} "
        f"threads) {d * 1e3:.2f} ms, rule ({threads['rule']}) {r * 1e3:.2f} ms: {d / r:.2f}x"
    )


if __name__ == "__main__":
    main()
