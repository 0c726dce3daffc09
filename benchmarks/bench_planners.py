"""Planning time of SNMM-DI, SNMM-APF and GMM-APF on Forest-I and Forest-II.

For each forest and planner: Table I's Step and Time beside the paper's (MATLAB), whether the
goal was reached, the final relative L2 distance to the goal density, and the largest mass the
planned density puts inside trees. The reference is GMM-APF timed in the same run: the ratio
SNMM-APF / GMM-APF of planning times (the paper: 54.69 / 64.25 = 0.85 on Forest-I).
One thread (threadpoolctl), median of ``--repeats`` plans, grid of the forests (0.1 m) unless
``--resolution``.

Usage: ``python benchmarks/bench_planners.py [--repeats R] [--resolution M]``
"""

import argparse
import statistics
import time

from threadpoolctl import threadpool_limits

from planners import PLANNERS
from snmm_swarm import plan as plan_command
from snmm_swarm.experiments.table_i import PAPER
from swarm_env import FORESTS, make_forest

TARGETS_SECONDS = {"snmm-di": 1.0, "snmm-apf": 60.0}  # on Forest-I, this 2-core machine


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--resolution", type=float, default=None)
    args = parser.parse_args(argv)
    rows = []
    with threadpool_limits(limits=1):
        for forest_name in FORESTS:
            forest = make_forest(forest_name)
            res = args.resolution or forest.start.resolution
            forest.occupancy.quadrature(res)  # build the cached grid outside the timings
            times = {}
            for planner in PLANNERS:
                runs = []
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    traj = plan_command.plan(forest, planner, resolution=res, verbose=False)
                    runs.append(time.perf_counter() - t0)
                times[planner] = statistics.median(runs)
                rows.append(
                    (
                        forest_name,
                        planner,
                        traj.n_steps,
                        times[planner],
                        traj.converged,
                        traj.final_distance,
                        float(traj.obstacle_mass().max()),
                        traj.termination,
                    )
                )
            rows.append((forest_name, "ratio", times["snmm-apf"] / times["gmm-apf"]))
    print(f"grid {res} m, 1 thread, median of {args.repeats}")
    header = (
        f"{'forest':<10}{'planner':<10}{'Step':>6}{'Time [s]':>10}{'paper Step':>12}"
        f"{'paper [min]':>12}{'reached':>9}{'final δ':>10}{'tree mass':>11}  stop"
    )
    print(header)
    for row in rows:
        if row[1] == "ratio":
            paper = PAPER[(row[0], "snmm-apf")][1] / PAPER[(row[0], "gmm-apf")][1]
            print(f"{row[0]:<10}SNMM-APF / GMM-APF time: {row[2]:.2f} (paper: {paper:.2f})")
            continue
        forest_name, planner, steps, t, ok, dist, mass, stop = row
        p_steps, p_min = PAPER[(forest_name, planner)][:2]
        print(
            f"{forest_name:<10}{planner:<10}{steps:>6}{t:>10.3f}{p_steps:>12}{p_min:>12.2f}"
            f"{ok!s:>9}{dist:>10.1e}{mass:>11.3f}  {stop}"
        )
    for planner, target in TARGETS_SECONDS.items():
        t = next(r[3] for r in rows if r[0] == "forest-i" and r[1] == planner)
        verdict = "met" if t < target else "MISSED"
        print(f"target {planner} on forest-i < {target:g} s: {t:.3f} s, {verdict}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
