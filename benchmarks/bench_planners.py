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
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT, ROOT / "examples"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import plan as plan_script  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

TARGETS_SECONDS = {"snmm-di": 1.0, "snmm-apf": 60.0}  # on Forest-I, this 2-core machine


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--resolution", type=float, default=None)
    args = parser.parse_args(argv)
    rows = []
    with threadpool_limits(limits=1):
        for forest_name in ("forest-i", "forest-ii"):
            forest = plan_script.make_forest(forest_name, 0)
            res = args.resolution or forest.start.resolution
            forest.occupancy.quadrature(res)  # build the cached grid outside the timings
            times = {}
            for planner in plan_script.PLANNERS:
                runs = []
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    traj = plan_script.plan(forest, planner, resolution=res, verbose=False)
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
            paper = {"forest-i": 54.69 / 64.25, "forest-ii": 57.18 / 22.35}[row[0]]
            print(f"{row[0]:<10}SNMM-APF / GMM-APF time: {row[2]:.2f} (paper: {paper:.2f})")
            continue
        forest_name, planner, steps, t, ok, dist, mass, stop = row
        p_steps, p_min = plan_script.PAPER_TABLE[(forest_name, planner)]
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
