"""Sweep of GMM-APF's attraction weights against its repulsion, to see whether it gets stuck.

Usage::

    snmm-swarm repulsion-sweep [--forest forest-ii] [--gamma-sn G ...] [--gamma-cs G ...]
        [--gamma-rep G ...] [--eta 0.05] [--max-steps 3000] [--workers 2] [--json PATH]
        [--figure PATH] [--quiet]

The paper's GMM-APF fails on Forest-II: its descent on U_GMM = γ_SN U_SN + γ_CS U_CS +
γ_Rep 1(U_Rep >= η) ln U_Rep is "stuck in the local minimum" and uses the whole 3000-step
budget. The paper sets γ_Rep = 1 and η = 5% but not γ_SN and γ_CS, which must be the same
as SNMM-APF's; ours are 1 and 1 (:class:`planners.APFSettings`). This sweep lowers γ_SN and
γ_CS against γ_Rep = 1, which gives the repulsion a larger share of the descent direction,
and plans GMM-APF (the planner alone, no agents) from the forest's start to its goal for
every pair; by default every pair is planned again with γ_Rep = 0, the control that says
whether a failure is the repulsion's doing. Each result records:

- ``converged``, ``termination`` (``converged``; ``max_steps``: the budget ran out;
  ``stalled``: no step lowers U, a local minimum; ``diverged``: a component left the
  workspace or grew wider than it), ``steps``, and ``stuck``: the budget ran out or the
  descent stalled short of the goal, the paper's failure;
- ``final_distance`` (δ, the relative L2 density distance to the goal), ``final_mw2`` (the
  GMM-OT parameter distance to the goal, m) and ``final_mean_x`` (the mixture's mean x at
  the end, m: inside the forest's x range when the plan stops among the trees);
- ``max_obstacle_mass``: the largest mass over trees along the plan (max U_Rep);
- ``repulsion_share`` at mid-forest (the first iterate whose mixture mean x reaches the
  trees' mean x, else the last): ``|∇_μ R| / (|∇_μ A| + |∇_μ R|)`` with A = γ_SN U_SN +
  γ_CS U_CS and R = γ_Rep 1(U_Rep >= η) ln U_Rep, the gradients taken over all component
  means (0 where the repulsion is off).

Lowering γ_SN and γ_CS also slows the descent (the learning rates are fixed), so a plan can
run out of steps without being in a local minimum: ``termination`` and ``final_mean_x`` tell
the two apart. The figure has one heatmap of the final MW2 distance (annotated with the
steps and how the plan ended) and one of the largest obstacle mass, a row per γ_Rep.
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from planners import APFSettings
from planners.apf import PlannerDivergenceWarning
from snmm_swarm.experiments.sweeps import grid, run_grid
from snmm_swarm.output import save_figure, write_json

__all__ = [
    "DEFAULT_FIGURE",
    "GAMMA_CS",
    "GAMMA_REP",
    "GAMMA_SN",
    "add_arguments",
    "command",
    "format_table",
    "plan",
    "plot",
    "repulsion_share",
    "run",
    "run_sweep",
]

#: The default grid: γ_Rep (the paper's 1, and 0 as the control), γ_SN and γ_CS; η = 5%.
GAMMA_REP = (1.0, 0.0)
GAMMA_SN = (1.0, 0.3, 0.1)
GAMMA_CS = (1.0, 0.5, 0.3, 0.1)
DEFAULT_FIGURE = Path("results") / "repulsion_sweep.png"


def repulsion_share(forest: Any, trajectory: Any, settings: APFSettings, k: int) -> float:
    """The repulsion's share of GMM-APF's mean gradient at iterate ``k`` of a plan.

    ``|∇_μ R| / (|∇_μ A| + |∇_μ R|)``, A = γ_SN U_SN + γ_CS U_CS, R = γ_Rep 1(U_Rep >= η)
    ln U_Rep, the gradients over all component means (Frobenius norms of (K, 2) arrays), from
    :class:`planners.potentials.GridPotential` with and without the repulsive term.

    Parameters
    ----------
    forest : swarm_env.Forest
    trajectory : planners.DensityTrajectory
        A GMM-APF plan on ``forest`` made with ``settings``.
    settings : APFSettings
    k : int
        The iterate.

    Returns
    -------
    float
        In [0, 1]; 0 where U_Rep < η.
    """
    from planners.numerics import precision_cholesky
    from planners.potentials import GridPotential

    goal = forest.goal
    quad = forest.occupancy.quadrature(trajectory.resolution)
    common = dict(skewed=False, gamma_sn=settings.gamma_sn, gamma_cs=settings.gamma_cs)
    args = (quad, trajectory.weights[k], goal.weights_, goal.means_, goal.covariances_)
    full = GridPotential(*args, **common, gamma_rep=settings.gamma_rep, eta=settings.eta)
    attraction = GridPotential(*args, **common, gamma_rep=0.0)
    mu, L = trajectory.means[k], precision_cholesky(trajectory.covariances[k])
    g_full, g_att = full(mu, L).grad_means, attraction(mu, L).grad_means
    rep = float(np.linalg.norm(g_full - g_att))
    att = float(np.linalg.norm(g_att))
    return rep / (att + rep) if rep > 0 else 0.0


def plan(
    setting: dict[str, float], *, forest: str = "forest-ii", max_steps: int = 3000
) -> dict[str, Any]:
    """GMM-APF from the forest's start to its goal with one setting; what it did.

    Parameters
    ----------
    setting : dict
        ``gamma_sn``, ``gamma_cs``, ``gamma_rep``, ``eta``.
    forest : str
        A forest name (``swarm_env.make_forest``).
    max_steps : int
        The planner's step budget (the paper's: 3000).

    Returns
    -------
    dict
        The keys listed in the module docstring.
    """
    from planners import plan_gmm_apf
    from swarm_env import make_forest

    layout = make_forest(forest)
    settings = APFSettings(max_steps=max_steps, **setting)
    with warnings.catch_warnings():  # a divergence is recorded as the termination
        warnings.simplefilter("ignore", PlannerDivergenceWarning)
        trajectory = plan_gmm_apf(layout.start, layout.goal, settings, verbose=False)
    mean_x = np.einsum("tk,tk->t", trajectory.weights, trajectory.means[:, :, 0])
    middle = float(layout.tree_centers[:, 0].mean()) if layout.trees else float(mean_x[-1])
    reached = np.flatnonzero(mean_x >= middle)
    k = int(reached[0]) if reached.size else trajectory.n_steps
    return {
        "converged": bool(trajectory.converged),
        "stuck": trajectory.termination in ("max_steps", "stalled"),
        "termination": trajectory.termination,
        "steps": trajectory.n_steps,
        "final_distance": float(trajectory.final_distance),
        "final_mw2": float(trajectory.diagnostics["MW2"][-1]),
        "final_mean_x": float(mean_x[-1]),
        "max_obstacle_mass": float(np.max(trajectory.diagnostics["U_Rep"])),
        "mid_forest_step": k,
        "repulsion_share": repulsion_share(layout, trajectory, settings, k),
        "planning_seconds": float(trajectory.planning_seconds),
    }


class _Plan:
    """``plan`` with fixed keyword arguments, picklable for the worker processes."""

    def __init__(self, **kwargs: Any) -> None:
        self.kwargs = kwargs

    def __call__(self, setting: dict[str, float]) -> dict[str, Any]:
        return plan(setting, **self.kwargs)


def run_sweep(
    *,
    forest: str = "forest-ii",
    gamma_sn: tuple[float, ...] = GAMMA_SN,
    gamma_cs: tuple[float, ...] = GAMMA_CS,
    gamma_rep: tuple[float, ...] = GAMMA_REP,
    eta: float = 0.05,
    max_steps: int = 3000,
    workers: int = 2,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Every (γ_Rep, γ_SN, γ_CS) of the grid planned (see :func:`plan`), in grid order.

    Raises
    ------
    ValueError
        For an unknown forest, an empty or repeated axis, or a setting APFSettings refuses.
    """
    from swarm_env import make_forest

    make_forest(forest)  # an unknown forest fails before any worker starts
    settings = grid(gamma_rep=gamma_rep, gamma_sn=gamma_sn, gamma_cs=gamma_cs, eta=(eta,))
    for s in settings:  # a bad value fails here, not in a worker
        APFSettings(max_steps=max_steps, **s)
    job = _Plan(forest=forest, max_steps=max_steps)
    return run_grid(job, settings, workers=workers, progress=progress, desc="GMM-APF")


def format_table(results: list[dict[str, Any]]) -> str:
    """The results as plain text, one line per setting."""
    head = (
        f"{'g_SN':>6} {'g_CS':>6} {'g_Rep':>5} | {'converged':>9} {'ended':>10} {'steps':>5} "
        f"{'δ':>6} {'MW2 m':>6} {'mean x':>6} {'obst. mass':>10} {'rep. share':>10}"
    )
    lines = [head, "-" * len(head)]
    for r in results:
        lines.append(
            f"{r['gamma_sn']:>6g} {r['gamma_cs']:>6g} {r['gamma_rep']:>5g} | "
            f"{'yes' if r['converged'] else 'no':>9} {r['termination']:>10} {r['steps']:>5} "
            f"{r['final_distance']:>6.3f} {r['final_mw2']:>6.2f} {r['final_mean_x']:>6.2f} "
            f"{100 * r['max_obstacle_mass']:>9.1f}% {100 * r['repulsion_share']:>9.1f}%"
        )
    return "\n".join(lines)


def plot(results: list[dict[str, Any]], path: Path, title: str = "") -> None:
    """Heatmaps over (γ_SN, γ_CS), a row per γ_Rep: final MW2 distance, largest obstacle mass."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sns = sorted({r["gamma_sn"] for r in results})
    css = sorted({r["gamma_cs"] for r in results})
    reps = sorted({r["gamma_rep"] for r in results}, reverse=True)
    at = {(r["gamma_rep"], r["gamma_sn"], r["gamma_cs"]): r for r in results}
    panels = (
        ("final_mw2", "final MW2 distance to the goal (m)", "magma_r", 1.0),
        ("max_obstacle_mass", "largest mass over trees (%)", "viridis", 100.0),
    )
    fig, axes = plt.subplots(
        len(reps),
        2,
        figsize=(2 * (0.9 * len(css) + 1.8), len(reps) * (0.7 * len(sns) + 1.4) + 0.4),
        squeeze=False,
    )
    for (row, col), ax in np.ndenumerate(axes):
        rep = reps[row]
        key, label, cmap, scale = panels[col]
        cells = np.full((len(sns), len(css)), np.nan)
        for (i, j), _ in np.ndenumerate(cells):
            cells[i, j] = scale * at[rep, sns[i], css[j]][key]
        image = ax.imshow(cells, cmap=cmap, origin="lower")
        for (i, j), value in np.ndenumerate(cells):
            r = at[rep, sns[i], css[j]]
            text = f"{value:.2f}" if key == "final_mw2" else f"{value:.1f}"
            if key == "final_mw2":
                text += f"\n{r['steps']} {'ok' if r['converged'] else r['termination']}"
            red, green, blue, _ = image.cmap(image.norm(value))
            ink = "black" if 0.299 * red + 0.587 * green + 0.114 * blue > 0.5 else "white"
            ax.text(j, i, text, ha="center", va="center", fontsize=6, color=ink)
        ax.set_xticks(range(len(css)), [f"{c:g}" for c in css], fontsize=7)
        ax.set_yticks(range(len(sns)), [f"{s:g}" for s in sns], fontsize=7)
        ax.set_xlabel("gamma_CS", fontsize=8)
        ax.set_ylabel("gamma_SN", fontsize=8)
        ax.set_title(f"{label}, gamma_Rep = {rep:g}", fontsize=8)
        fig.colorbar(image, ax=ax, shrink=0.8)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def command(
    *,
    forest: str = "forest-ii",
    gamma_sn: list[float] | None = None,
    gamma_cs: list[float] | None = None,
    gamma_rep: list[float] | None = None,
    eta: float = 0.05,
    max_steps: int = 3000,
    workers: int = 2,
    json_path: Path | None = None,
    figure: Path = DEFAULT_FIGURE,
    quiet: bool = False,
) -> dict[str, Any]:
    """``snmm-swarm repulsion-sweep``: the grid planned, printed, drawn and written.

    Returns
    -------
    dict
        The JSON document: the settings, ``grid``, ``results`` (in grid order) and
        ``stuck`` (the settings whose plan ran out of steps or stalled short of the goal)
        and ``diverged``.
    """
    axes = {
        "gamma_rep": tuple(GAMMA_REP if gamma_rep is None else gamma_rep),
        "gamma_sn": tuple(GAMMA_SN if gamma_sn is None else gamma_sn),
        "gamma_cs": tuple(GAMMA_CS if gamma_cs is None else gamma_cs),
    }
    results = run_sweep(
        forest=forest,
        gamma_sn=axes["gamma_sn"],
        gamma_cs=axes["gamma_cs"],
        gamma_rep=axes["gamma_rep"],
        eta=eta,
        max_steps=max_steps,
        workers=workers,
        progress=not quiet,
    )
    keys = ("gamma_rep", "gamma_sn", "gamma_cs", "termination", "steps")
    stuck = [{k: r[k] for k in keys} for r in results if r["stuck"]]
    diverged = [{k: r[k] for k in keys} for r in results if r["termination"] == "diverged"]
    print(format_table(results))
    print(
        f"of {len(results)} settings: {len(stuck)} stuck short of the goal after {max_steps} "
        f"steps or stalled, {len(diverged)} diverged"
    )
    title = f"GMM-APF on {forest}, eta = {eta:g}, budget {max_steps}"
    plot(results, figure, title)
    print(f"figure: {figure}")
    document = {
        "forest": forest,
        "planner": "gmm-apf",
        "eta": eta,
        "max_steps": max_steps,
        "grid": {k: list(v) for k, v in axes.items()},
        "results": results,
        "stuck": stuck,
        "diverged": diverged,
    }
    if json_path is not None:
        write_json(json_path, document, indent=1)
    return document


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``snmm-swarm repulsion-sweep`` options."""
    from snmm_swarm import arguments as types
    from snmm_swarm.options import add_json, add_quiet

    p.add_argument("--forest", type=types.forest_name, default="forest-ii")
    weight = types.float_in(0.0)
    p.add_argument("--gamma-sn", type=weight, nargs="+", metavar="G", help=f"{GAMMA_SN}")
    p.add_argument("--gamma-cs", type=weight, nargs="+", metavar="G", help=f"{GAMMA_CS}")
    p.add_argument(
        "--gamma-rep",
        type=weight,
        nargs="+",
        metavar="G",
        help=f"the paper's 1; 0 a control {GAMMA_REP}",
    )
    p.add_argument("--eta", type=types.float_in(0.0, 1.0), default=0.05, help="the paper's 0.05")
    p.add_argument("--max-steps", type=types.int_at_least(1), default=3000, help="the paper's 3000")
    p.add_argument("--workers", type=types.int_at_least(1), default=2, help="worker processes")
    add_json(p, "write the grid and every result")
    p.add_argument("--figure", type=types.figure_file, default="results/repulsion_sweep.png")
    add_quiet(p, "no progress bar")


def run(args: argparse.Namespace) -> dict[str, Any]:
    """``snmm-swarm repulsion-sweep`` from its parsed arguments."""
    from snmm_swarm.options import options

    return command(**options(args))
