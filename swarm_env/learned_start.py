"""The learned start: the plan's start mixture fitted to where the agents actually start.

The paper initialises the start SNMM of its path planners by learning it from the agents
(Experiment B: "the SNMMs are also initialized by the GMM's parameter learning algorithm
like Section A"), so its planners start from the BRF-SNMM that best explains the agents'
positions, not from the mixture that generated them. An env made with ``start="learned"``
does the same at every reset: after the agents are placed, :func:`fit_start` fits a
BRF-SNMM with as many components as the forest's start mixture to their positions (the
project's fitting, :class:`planners.SkewNormalMixture`: scikit-learn's Gaussian mixture as
the start, then maximum likelihood), and the reference is planned from that mixture.
``start="nominal"`` (the default) plans from the forest's own start mixture, as forest_v0
always did.

The fit is deterministic: its seed is one integer drawn from the env's generator after the
positions, and it runs with one BLAS thread (a threaded BLAS sums the grid integrals in an
order that depends on the thread count). The same reset seed gives the same learned start,
bit for bit, in any process.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from threadpoolctl import ThreadpoolController

from planners.occupancy import OccupancyMap
from planners.snmm import SkewNormalMixture
from planners.validation import check_choice, check_points
from swarm_env.forest_layout import QUADRATURE_RESOLUTION, Forest

__all__ = [
    "START_MODES",
    "blas_libraries",
    "fit_positions",
    "fit_start",
    "one_blas_thread",
    "planning_forest",
]

#: The values of the env's ``start`` argument.
START_MODES = ("nominal", "learned")

_THREADPOOLS: list[ThreadpoolController] = []


def blas_libraries() -> ThreadpoolController:
    """The process's thread pools (threadpoolctl), looked up once per process.

    The lookup reads the process's memory maps (about 15 ms); a re-planning env makes it
    when it is built rather than in its first re-plan. Nothing is limited by this call.
    """
    if not _THREADPOOLS:
        _THREADPOOLS.append(ThreadpoolController())
    return _THREADPOOLS[0]


def one_blas_thread():
    """A context with one BLAS thread, the libraries from :func:`blas_libraries`.

    Use it in a ``with`` statement only: threadpoolctl applies the limit when the context is
    made and restores the previous one when it exits. (``threadpoolctl.threadpool_limits``
    looks the libraries up on every call: about 6 ms, more than a windowed fit.)
    """
    return blas_libraries().limit(limits=1, user_api="blas")


def fit_start(forest: Forest, positions: np.ndarray, rng: np.random.Generator) -> SkewNormalMixture:
    """The BRF-SNMM fitted to the agents' start positions on the forest's map.

    Maximum likelihood of ``p(x) = Σ_i ω_i φ(x | μ_i, Σ_i) Q(x) / c_i`` over the positions,
    with K = the forest's start components, Q the forest's binary skewing function and the
    forest's quadrature grid (:data:`~swarm_env.forest_layout.QUADRATURE_RESOLUTION`). At the
    optimum the mixture's mean and covariance are the positions' (moment matching).

    Parameters
    ----------
    forest : Forest
    positions : array-like, shape (n_agents, 2)
        Where the agents start.
    rng : numpy.random.Generator
        One integer is drawn from it to seed the fit's initial Gaussian mixture.

    Returns
    -------
    SkewNormalMixture
        Fitted, on ``forest.occupancy``.

    Raises
    ------
    ValueError
        On malformed positions, or fewer positions than components.
    """
    X = check_points(positions, "positions")
    n_components = int(forest.start.weights_.size)
    if X.shape[0] < n_components:
        raise ValueError(
            f"a learned start of {n_components} components needs at least {n_components} "
            f"positions; got {X.shape[0]}"
        )
    seed = int(rng.integers(np.iinfo(np.int32).max))
    return fit_positions(X, forest.occupancy, n_components, seed)


def fit_positions(
    X: np.ndarray,
    occupancy: OccupancyMap,
    n_components: int,
    seed: int,
    init: SkewNormalMixture | None = None,
    *,
    window_sigmas: float | None = None,
    tol: float = 1e-6,
    warn_wide: bool = True,
) -> SkewNormalMixture:
    """The BRF-SNMM of ``n_components`` fitted to points X (n, 2) on ``occupancy``.

    The project's fitting (:class:`planners.SkewNormalMixture`, L-BFGS) on the forest's
    quadrature grid (:data:`~swarm_env.forest_layout.QUADRATURE_RESOLUTION`), with one BLAS
    thread so that the result does not depend on the thread count. It starts from
    scikit-learn's Gaussian mixture seeded by ``seed``, or from ``init``'s parameters (a warm
    start; ``seed`` is then unused). ``window_sigmas`` and ``tol`` are the mixture's (the
    defaults: the whole grid, and ``start="learned"``'s tolerance). ``warn_wide=False``: no
    ConvergenceWarning for a component wider than the workspace (for a caller that drops
    such components itself).
    """
    start = {}
    if init is not None:
        start = {
            "weights_init": init.weights_,
            "means_init": init.means_,
            "covariances_init": init.covariances_,
        }
    model = SkewNormalMixture(
        n_components,
        occupancy=occupancy,
        resolution=QUADRATURE_RESOLUTION,
        random_state=seed,
        window_sigmas=window_sigmas,
        tol=tol,
        **start,
    )
    if not warn_wide:
        model._quiet_wide = True  # read by planners.fitting's warning of wide components
    with one_blas_thread():
        return model.fit(X)


def planning_forest(
    forest: Forest, positions: np.ndarray, rng: np.random.Generator, start: str
) -> Forest:
    """The forest the reference is planned on: its own start, or the learned one.

    Parameters
    ----------
    forest : Forest
    positions : array-like, shape (n_agents, 2)
        Where the agents start (used only for ``start="learned"``).
    rng : numpy.random.Generator
        The env's generator (drawn from only for ``start="learned"``).
    start : {"nominal", "learned"}

    Returns
    -------
    Forest
        ``forest`` itself for ``"nominal"``; for ``"learned"`` the same layout and goal with
        ``start`` replaced by :func:`fit_start`'s mixture.

    Raises
    ------
    ValueError
        If the learned start is not a possible start of this forest (a fitted component's
        region reaches a tree), or on :func:`fit_start`'s errors.
    """
    if check_choice(start, "start", START_MODES) == "nominal":
        return forest
    learned = fit_start(forest, positions, rng)
    try:
        return dataclasses.replace(forest, start=learned)
    except ValueError as exc:
        raise ValueError(f"the learned start of forest {forest.name!r} is refused: {exc}") from exc
