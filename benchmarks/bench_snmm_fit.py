"""Fit time of SkewNormalMixture (N_C = 2) against scikit-learn's GaussianMixture.

Data: Experiment A's 300 samples (seed 0). One thread each (threadpoolctl), the same run,
median of ``--repeats`` fits. The SNMM's time includes its own GaussianMixture start.

Usage: ``python benchmarks/bench_snmm_fit.py [--repeats R]``
"""

import argparse
import statistics
import time
import warnings

from sklearn.mixture import GaussianMixture
from threadpoolctl import threadpool_limits

from planners import SkewNormalMixture
from snmm_swarm.experiments import experiment_a


def timed(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)
    occ = experiment_a.occupancy_map()
    X, _ = experiment_a.ground_truth(occ).sample(experiment_a.N_SAMPLES, random_state=0)
    n = X.shape[0]
    res = experiment_a.RESOLUTION
    occ.quadrature(res)  # build the cached grid outside the timings
    rows = []
    with threadpool_limits(limits=1), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t_gmm, gmm = timed(lambda: GaussianMixture(2, random_state=0).fit(X), args.repeats)
        rows.append(("sklearn GaussianMixture", t_gmm, -gmm.score(X) * n, gmm.n_iter_))
        for label, solver in (("SNMM, L-BFGS (default)", "lbfgs"), ("SNMM, Algorithm 1", "em")):
            t, model = timed(
                lambda s=solver: SkewNormalMixture(
                    2, occupancy=occ, resolution=res, solver=s, random_state=0
                ).fit(X),
                args.repeats,
            )
            rows.append((label, t, -model.score(X) * n, model.n_iter_))
    print(
        f"N = {n} samples, N_C = 2, grid {res} ({occ.quadrature(res).points.shape[0]} cells), "
        f"1 thread, median of {args.repeats}"
    )
    print(f"{'model':<26}{'fit [ms]':>10}{'x sklearn':>11}{'NLL J':>10}{'iters':>7}")
    for label, t, nll, it in rows:
        print(f"{label:<26}{t * 1e3:10.1f}{t / t_gmm:11.1f}{nll:10.2f}{it:7d}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
