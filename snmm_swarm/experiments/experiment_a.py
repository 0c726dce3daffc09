"""Experiment A of the paper: learning a 2-component BRF-SNMM from 300 samples near an obstacle.

N = 300 samples are drawn from the paper's BRF-SNMM (w = (.5, .5), μ1 = (9, 12),
Σ1 = [[1, .3], [.3, .7]], μ2 = (9, 7), Σ2 = [[1, -.3], [-.3, .7]]) skewed by one rectangular
obstacle with a binary Q. Three models are fitted for N_C = 1..5:

- GMM: scikit-learn's GaussianMixture (EM);
- SNMM-GMM: the GMM's parameters put into the BRF-SNMM form (``from_parameters``);
- SNMM: :class:`planners.SkewNormalMixture` fitted from the GMM start, with the default solver
  (L-BFGS on the exact gradient) and, unless ``--no-em``, the paper's Algorithm 1
  (``solver="em"``).

``snmm-swarm experiment-a`` prints the table of total negative log-likelihoods J over the 300
samples (and the ground truth's), and writes a figure like the paper's Fig. 2: left, the
samples, the obstacle and the fitted 2-component SNMM density; right, the NLL against N_C.

Usage::

    snmm-swarm experiment-a [--seed S] [--json PATH] [--figure PATH] [--dpi D]
        [--max-components K] [--no-em] [--quiet]
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.mixture import GaussianMixture

from planners import OccupancyMap, Rectangle, SkewNormalMixture
from planners.snmm import CoarseGridWarning, ConvergenceWarning
from snmm_swarm.output import save_figure, write_json

__all__ = [
    "DEFAULT_FIGURE",
    "N_SAMPLES",
    "OBSTACLE",
    "RESOLUTION",
    "TRUE_COVARIANCES",
    "TRUE_MEANS",
    "TRUE_WEIGHTS",
    "WORKSPACE_BOUNDS",
    "add_arguments",
    "command",
    "format_table",
    "ground_truth",
    "occupancy_map",
    "plot",
    "run",
    "run_experiment",
]

#: The paper's ground-truth BRF-SNMM.
TRUE_WEIGHTS = (0.5, 0.5)
TRUE_MEANS = ((9.0, 12.0), (9.0, 7.0))
TRUE_COVARIANCES = (((1.0, 0.3), (0.3, 0.7)), ((1.0, -0.3), (-0.3, 0.7)))
N_SAMPLES = 300

#: The obstacle (the paper's figure is lost, so this is our choice): a wall to the right of
#: both means, x in [9.5, 12], y in [5, 14]. Its left edge lies half a standard deviation
#: (σ_x = 1) right of μ_x = 9, so it removes about 30% of each Gaussian's mass, the part of
#: each component facing it.
OBSTACLE = Rectangle((9.5, 5.0), (12.0, 14.0))

#: The workspace: 5 to 6 standard deviations around the data in every direction, so that
#: the walls cut off a negligible mass (< 1e-8) of any reasonable fit.
WORKSPACE_BOUNDS = ((4.0, 2.0), (15.0, 17.0))

#: Quadrature grid cell size; the bounds and the obstacle lie on this lattice.
RESOLUTION = 0.1

DEFAULT_FIGURE = Path("results") / "experiment_a.png"


def occupancy_map() -> OccupancyMap:
    """The workspace with Experiment A's obstacle and a binary skewing function."""
    return OccupancyMap([OBSTACLE], bounds=WORKSPACE_BOUNDS)


def ground_truth(occupancy: OccupancyMap) -> SkewNormalMixture:
    """The paper's 2-component BRF-SNMM on ``occupancy``."""
    return SkewNormalMixture.from_parameters(
        TRUE_WEIGHTS, TRUE_MEANS, TRUE_COVARIANCES, occupancy=occupancy, resolution=RESOLUTION
    )


def run_experiment(
    seed: int = 0, max_components: int = 5, algorithm_1: bool = True, verbose: bool = True
) -> dict:
    """Draw the samples, fit every model for N_C = 1..max_components and collect NLLs.

    Returns
    -------
    dict
        The JSON result (see the module docstring) plus ``"samples"`` and ``"models"``
        (not serialised).
    """
    occ = occupancy_map()
    truth = ground_truth(occ)
    X, _ = truth.sample(N_SAMPLES, random_state=seed)
    ks = list(range(1, max_components + 1))
    nll: dict[str, list[float]] = {"gmm": [], "snmm_gmm": [], "snmm": []}
    seconds: dict[str, list[float]] = {"gmm": [], "snmm": []}
    bic: dict[str, list[float]] = {"gmm": [], "snmm": []}
    if algorithm_1:
        nll["snmm_em"], seconds["snmm_em"] = [], []
    notes: list[str] = []
    models = {}
    for k in ks:
        t0 = time.perf_counter()
        gmm = GaussianMixture(k, covariance_type="full", random_state=seed).fit(X)
        seconds["gmm"].append(time.perf_counter() - t0)
        nll["gmm"].append(-float(gmm.score(X)) * N_SAMPLES)
        bic["gmm"].append(float(gmm.bic(X)))
        snmm_gmm = SkewNormalMixture.from_parameters(
            gmm.weights_, gmm.means_, gmm.covariances_, occupancy=occ, resolution=RESOLUTION
        )
        nll["snmm_gmm"].append(-snmm_gmm.score(X) * N_SAMPLES)
        solvers = [("snmm", "lbfgs")] + ([("snmm_em", "em")] if algorithm_1 else [])
        for key, solver in solvers:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", ConvergenceWarning)
                warnings.simplefilter("always", CoarseGridWarning)
                t0 = time.perf_counter()
                # The paper's fair comparison: the SNMM starts from the GMM of the GMM column.
                model = SkewNormalMixture(
                    k,
                    occupancy=occ,
                    resolution=RESOLUTION,
                    solver=solver,
                    weights_init=gmm.weights_,
                    means_init=gmm.means_,
                    covariances_init=gmm.covariances_,
                    random_state=seed,
                ).fit(X)
                # Its time includes the GMM start it was given, as in the benchmark.
                seconds[key].append(time.perf_counter() - t0 + seconds["gmm"][-1])
            for w in caught:
                notes.append(f"{key} N_C={k}: {w.category.__name__}: {w.message}")
            nll[key].append(-model.score(X) * N_SAMPLES)
            if key == "snmm":
                bic["snmm"].append(model.bic(X))
            models[(key, k)] = model
        if verbose:
            row = "  ".join(f"{key}={nll[key][-1]:8.2f}" for key in nll)
            print(f"N_C={k}: {row}", flush=True)
    return {
        "seed": seed,
        "n_samples": N_SAMPLES,
        "obstacle": OBSTACLE.to_dict(),
        "bounds": [list(b) for b in WORKSPACE_BOUNDS],
        "resolution": RESOLUTION,
        "n_components": ks,
        "nll": nll,
        "truth_nll": -truth.score(X) * N_SAMPLES,
        "fit_seconds": seconds,
        "bic": bic,
        "bic_choice": {key: ks[int(np.argmin(v))] for key, v in bic.items()},
        "notes": notes,
        "samples": X,
        "models": models,
    }


def format_table(result: dict) -> str:
    """The NLL table as plain text."""
    keys = list(result["nll"])
    names = {"gmm": "GMM", "snmm_gmm": "SNMM-GMM", "snmm": "SNMM", "snmm_em": "SNMM (Alg. 1)"}
    lines = ["N_C  " + "".join(f"{names[k]:>15}" for k in keys)]
    for i, k in enumerate(result["n_components"]):
        lines.append(f"{k:<5}" + "".join(f"{result['nll'][key][i]:15.2f}" for key in keys))
    lines.append(f"ground truth NLL: {result['truth_nll']:.2f}  (seed {result['seed']})")
    choice = result["bic_choice"]
    lines.append(f"N_C chosen by BIC: GMM {choice['gmm']}, SNMM {choice['snmm']}")
    return "\n".join(lines)


def plot(result: dict, path: Path, dpi: int = 100) -> None:
    """Left: samples, obstacle, fitted 2-component SNMM density. Right: NLL against N_C."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle as RectanglePatch

    X = result["samples"]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4.2))
    model = result["models"].get(("snmm", 2)) or result["models"][("snmm", 1)]
    (x0, y0), (x1, y1) = WORKSPACE_BOUNDS
    xs, ys = np.linspace(x0, x1, 221), np.linspace(y0, y1, 301)
    gx, gy = np.meshgrid(xs, ys)
    density = np.exp(model.score_samples(np.stack([gx.ravel(), gy.ravel()], 1))).reshape(gx.shape)
    levels = np.linspace(0.0, density.max(), 13)[1:]
    left.contourf(gx, gy, density, levels=levels, cmap="viridis", extend="neither")
    lo, hi = OBSTACLE.lower, OBSTACLE.upper
    left.add_patch(RectanglePatch(lo, hi[0] - lo[0], hi[1] - lo[1], color="0.35", label="obstacle"))
    left.scatter(X[:, 0], X[:, 1], s=4, c="tab:red", label=f"{X.shape[0]} samples")
    left.set(
        xlim=(x0 + 1, x1 - 1),
        ylim=(y0 + 1, y1 - 1),
        aspect="equal",
        xlabel="x",
        ylabel="y",
        title=f"SNMM fit, N_C = {model.weights_.shape[0]}",
    )
    left.legend(loc="lower left", fontsize=8)
    ks = result["n_components"]
    styles = {
        "gmm": ("GMM", "o-"),
        "snmm_gmm": ("SNMM-GMM", "s-"),
        "snmm": ("SNMM (L-BFGS)", "^-"),
        "snmm_em": ("SNMM (Algorithm 1)", "v--"),
    }
    for key, values in result["nll"].items():
        label, style = styles[key]
        right.plot(ks, values, style, label=label)
    right.axhline(result["truth_nll"], color="k", lw=1, ls=":", label="ground truth")
    right.set(xlabel="number of components N_C", ylabel="NLL J", xticks=ks, title="NLL")
    right.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=dpi)
    plt.close(fig)


def command(
    *,
    seed: int = 0,
    json_path: Path | None = None,
    figure: Path = DEFAULT_FIGURE,
    dpi: int = 100,
    max_components: int = 5,
    algorithm_1: bool = True,
    quiet: bool = False,
) -> dict:
    """``snmm-swarm experiment-a``: run, print the table, write the figure and the JSON.

    Returns
    -------
    dict
        What :func:`run_experiment` returns.
    """
    result = run_experiment(seed, max_components, algorithm_1, verbose=not quiet)
    if not quiet:
        print(format_table(result))
        for note in result["notes"]:
            print("note:", note)
    plot(result, figure, dpi)
    if json_path is not None:
        write_json(
            json_path,
            {k: v for k, v in result.items() if k not in ("samples", "models")},
            indent=2,
        )
    if not quiet:
        print(f"figure: {figure}" + (f", json: {json_path}" if json_path else ""))
    return result


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``snmm-swarm experiment-a`` options."""
    from snmm_swarm import arguments as types
    from snmm_swarm.options import add_json, add_quiet

    p.add_argument("--seed", type=types.seed, default=0, help="seed of the samples and fits")
    add_json(p, "write the results")
    p.add_argument("--figure", type=types.figure_file, default="results/experiment_a.png")
    p.add_argument("--dpi", type=types.int_at_least(1), default=100, help="figure resolution")
    p.add_argument(
        "--max-components",
        type=types.int_at_least(1, N_SAMPLES),  # no more components than samples
        default=5,
        help=f"fit N_C = 1..this (at most the {N_SAMPLES} samples)",
    )
    p.add_argument(
        "--no-em",
        dest="algorithm_1",
        action="store_false",
        help="skip the paper's Algorithm 1",
    )
    add_quiet(p, "print nothing")


def run(args: argparse.Namespace) -> Any:
    """``snmm-swarm experiment-a`` from its parsed arguments."""
    from snmm_swarm.options import options

    return command(**options(args))
