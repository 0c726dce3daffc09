"""Fitting the BRF-SN mixture by maximum likelihood: the fitting loop and its two solvers.

:func:`fit` starts from scikit-learn's GaussianMixture (or the user's start), ``n_init``
times, and keeps the best of:

- :func:`fit_lbfgs`: scipy's L-BFGS-B on the negative log-likelihood
  J = -Σ_n log p(x_n) and its analytic gradient (:func:`planners.brfsn.nll_gradients`);
- :func:`fit_em`: the paper's Algorithm 1, EM whose M-step is gradient descent on μ_i and
  L_i (Σ_i^-1 = L_i L_i^T) with fixed learning rates
  (:func:`planners.brfsn.m_step_gradients`).

Both read their hyperparameters from the :class:`~planners.snmm.SkewNormalMixture` they fit.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
from scipy.optimize import minimize
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture
from tqdm.auto import tqdm

from planners import brfsn
from planners._inputs import check_weights
from planners.numerics import check_covariances, cholesky_to_covariance, precision_cholesky
from planners.obstacles import MAX_COORDINATE
from planners.validation import check_array, check_points, check_seed

__all__ = [
    "MAX_STD_PER_DIAGONAL",
    "MIN_CELLS_PER_STD",
    "check_random_state",
    "check_start",
    "fit",
    "fit_em",
    "fit_lbfgs",
]

#: The grid is too coarse for a component whose smallest standard deviation is below this
#: many grid cells; :func:`fit_lbfgs` keeps every component above it.
MIN_CELLS_PER_STD = 2.0

#: A fitted component whose largest standard deviation exceeds the workspace's diagonal
#: draws a ConvergenceWarning; :func:`fit_em` (which has no bounds) refuses one beyond this
#: many diagonals, the scale at which :func:`fit_lbfgs`'s bounds stop a component.
MAX_STD_PER_DIAGONAL = 10.0


def check_random_state(value: Any, name: str = "random_state") -> np.random.Generator:
    """A numpy Generator from None, an integer >= 0 or a Generator (passed through)."""
    if isinstance(value, np.random.Generator):
        return value
    try:
        return np.random.default_rng(check_seed(value, name))
    except ValueError:
        raise ValueError(
            f"{name} must be None, an integer >= 0 or a numpy.random.Generator; got {value!r}"
        ) from None


def fit(model: Any, X: Any) -> Any:
    """Estimate the parameters by maximum likelihood, starting from a Gaussian mixture.

    Parameters
    ----------
    model : SkewNormalMixture
        Its hyperparameters say how; the fitted parameters are set on it.
    X : array-like, shape (n_samples, 2)
        Training points, all where Q > 0.

    Returns
    -------
    model

    Raises
    ------
    ValueError
        On bad hyperparameters or data (see :func:`_check_training_data`), or when a
        component's free mass vanishes during fitting; for ``solver="em"`` also when
        Algorithm 1 diverges or runs off (see :func:`fit_em`). Every message says what to
        change.

    Warns
    -----
    ConvergenceWarning
        When the best start did not converge within ``max_iter``; when the samples lie
        at one point or on one line (no 2-D covariance can be estimated from them); when a
        fitted component's largest standard deviation exceeds the workspace's diagonal
        (the data are near-uniform for this many components).
    CoarseGridWarning
        When the grid is too coarse for a fitted component.
    """
    model._check_hyperparameters()
    X, log_q = _check_training_data(X, model.occupancy, model.n_components)
    _warn_degenerate_data(X, stacklevel=4)
    rng = check_random_state(model.random_state)
    quad = model._quadrature()
    best = None
    given = check_start(model)
    if given is None and X.shape[0] < 2:
        raise ValueError(
            f"X has {X.shape[0]} sample; the Gaussian-mixture start needs at least 2 "
            "(or give weights_init, means_init and covariances_init)"
        )
    for _ in range(model.n_init):
        seed = int(rng.integers(2**31 - 1))
        if given is not None:
            start = given
        else:
            gmm = GaussianMixture(
                model.n_components,
                covariance_type="full",
                reg_covar=model.reg_covar,
                random_state=seed,
            ).fit(X)
            start = (gmm.weights_, gmm.means_, gmm.covariances_)
        if model.solver == "lbfgs":
            result = fit_lbfgs(model, X, log_q, quad, *start)
        else:
            result = fit_em(model, X, log_q, quad, *start)
        if best is None or result[0] < best[0]:
            best = result
    nll, w, m, C, converged, n_iter = best
    model._set_parameters(w, m, C, stacklevel=5)
    _warn_wide_components(model, C, stacklevel=4)
    model.converged_ = converged
    model.n_iter_ = n_iter
    model.lower_bound_ = -nll / X.shape[0]
    if not converged:
        hint = (
            "increase max_iter, or raise tol"
            if model.solver == "lbfgs"
            else "increase max_iter or inner_iter, raise the learning rates if the NLL "
            "falls steadily but slowly (lower them if it oscillates), or use "
            "solver='lbfgs'"
        )
        warnings.warn(
            f"SkewNormalMixture (solver={model.solver!r}) did not converge in "
            f"max_iter={model.max_iter} iterations (tol={model.tol:g}): {hint}.",
            ConvergenceWarning,
            stacklevel=3,
        )
    return model


def check_start(model: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The user's start (weights, means, covariances), validated, or None."""
    init = (model.weights_init, model.means_init, model.covariances_init)
    if all(v is None for v in init):
        return None
    if any(v is None for v in init):
        raise ValueError(
            "give all of weights_init, means_init and covariances_init, or none of them"
        )
    K = model.n_components
    w = check_weights(model.weights_init, "weights_init")
    if w.shape[0] != K:
        raise ValueError(f"weights_init must have shape ({K},); got {w.shape}")
    m = check_array(model.means_init, "means_init", shape=(K, 2), max_abs=MAX_COORDINATE)
    C = check_covariances(model.covariances_init, K, "covariances_init")
    if C.shape[1] != 2:
        raise ValueError(f"covariances_init must have shape ({K}, 2, 2); got {C.shape}")
    return w, m, C


def _check_training_data(
    X: Any, occupancy: Any, n_components: int
) -> tuple[np.ndarray, np.ndarray]:
    """Training points (n, 2) and log Q there; a ValueError for too few or blocked points."""
    X = check_points(X)
    K = n_components
    if X.shape[0] < K:
        raise ValueError(
            f"X has {X.shape[0]} samples, fewer than n_components={K}; "
            "give more samples or fewer components"
        )
    distinct = np.unique(X, axis=0).shape[0]
    if distinct < K:
        raise ValueError(
            f"X has {distinct} distinct point(s) among its {X.shape[0]} samples, fewer "
            f"than n_components={K}; give more varied samples or fewer components"
        )
    q = occupancy.free_probability(X)
    bad = np.flatnonzero(q <= 0.0)
    if bad.size:
        raise ValueError(
            f"{bad.size} of {X.shape[0]} training samples lie where Q = 0 (inside an "
            f"obstacle or outside the workspace bounds {occupancy.bounds}), e.g. "
            f"rows {bad[:5].tolist()} at {X[bad[:5]].tolist()}; their likelihood is 0"
        )
    return X, np.log(q)


def fit_lbfgs(model: Any, X, log_q, quad, weights, means, covariances) -> tuple:
    """Minimise the mean NLL with L-BFGS-B on the analytic gradient.

    Over softmax weight logits, the means and the lower triangle of L_i (log diagonal),
    with box bounds that keep each component's smallest standard deviation at least
    :data:`MIN_CELLS_PER_STD` grid cells, its mean in the workspace and its precision
    invertible.

    Parameters
    ----------
    model : SkewNormalMixture
        Gives ``n_components``, ``occupancy``, ``max_iter``, ``tol`` and ``verbose``.
    X : ndarray, shape (n, 2)
    log_q : ndarray, shape (n,)
        log Q(x_n).
    quad : Quadrature
    weights, means, covariances : ndarray, shapes (K,), (K, 2), (K, 2, 2)
        The start.

    Returns
    -------
    (nll, weights, means, covariances, converged, n_iter)
    """
    K, n = model.n_components, X.shape[0]
    window = model.window_sigmas
    rows, cols = np.tril_indices(2)
    diag = rows == cols
    L0 = precision_cholesky(covariances)
    tri0 = L0[:, rows, cols].copy()
    tri0[:, diag] = np.log(tri0[:, diag])  # the diagonal of a Cholesky factor is > 0
    # Keep every component's smallest standard deviation at least MIN_CELLS_PER_STD grid
    # cells, where the quadrature is accurate (and the likelihood's singularities, a
    # component collapsing onto a few samples, are out of reach): bounding each entry
    # of L by b gives trace(L L^T) <= 3 b^2, so the largest precision is <= 1 / s_min^2.
    s_min = MIN_CELLS_PER_STD * quad.resolution
    b = 1.0 / (math.sqrt(3.0) * s_min)
    # Keep the means in the workspace and the diagonal of L at least 1 / (10 D), D the
    # workspace's diagonal: det(L L^T) >= (10 D)^-4 keeps the precision invertible. On
    # near-uniform data the likelihood otherwise improves without end as a component's
    # mean runs off and its variance diverges (the truncated Gaussian tends to a tilted
    # plane), until the covariance is singular or the free mass vanishes.
    (x0, y0), (x1, y1) = model.occupancy.bounds
    log_l_min = min(-math.log(10.0 * math.hypot(x1 - x0, y1 - y0)), math.log(b) - 1.0)
    tri_bounds = [(log_l_min, math.log(b)) if dg else (-b, b) for dg in diag]
    bounds = [(None, None)] * K + [(x0, x1), (y0, y1)] * K + tri_bounds * K
    lower = np.array([-np.inf if lo is None else lo for lo, _ in bounds])
    upper = np.array([np.inf if hi is None else hi for _, hi in bounds])
    theta0 = np.concatenate([np.log(weights) - np.log(weights).mean(), means.ravel(), tri0.ravel()])
    theta0 = np.clip(theta0, lower, upper)

    def unpack(theta):
        logits = theta[:K]
        w = np.exp(logits - logits.max())
        w /= w.sum()
        mu = theta[K : 3 * K].reshape(K, 2)
        tri = theta[3 * K :].reshape(K, 3)
        L = np.zeros((K, 2, 2))
        L[:, rows, cols] = np.where(diag, np.exp(tri), tri)
        return w, mu, L

    def objective(theta):
        w, mu, L = unpack(theta)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            nll, g_w, g_mu, g_L = brfsn.nll_gradients(X, log_q, quad, w, mu, L, window=window)
        if not np.isfinite(nll):
            return np.inf, np.zeros_like(theta)
        Nk = -g_w * w  # N_k
        g_logits = -(Nk - n * w)
        g_tri = g_L[:, rows, cols] * np.where(diag, L[:, rows, cols], 1.0)
        grad = np.concatenate([g_logits, g_mu.ravel(), g_tri.ravel()]) / n
        return nll / n, grad

    bar = tqdm(total=model.max_iter, disable=not model.verbose, desc="SNMM L-BFGS")
    res = minimize(
        objective,
        theta0,
        jac=True,
        method="L-BFGS-B",
        bounds=bounds,
        callback=lambda *_: bar.update(1),
        options={"maxiter": model.max_iter, "ftol": model.tol * 1e-3, "gtol": 1e-8},
    )
    bar.close()
    w, mu, L = unpack(res.x)
    C = cholesky_to_covariance(L)
    # status 1: the iteration limit; status 2 (line search stalls) happens at the optimum
    # when the grid's round-off dominates the remaining decrease.
    converged = res.status != 1 and bool(np.isfinite(res.fun))
    return float(res.fun) * n, w, mu, C, converged, int(res.nit)


def fit_em(model: Any, X, log_q, quad, weights, means, covariances) -> tuple:
    """The paper's Algorithm 1: EM with gradient-descent M-steps on μ_i and L_i.

    The inner loops of the components (the algorithm's ``for i = 1 to N_C``) are run
    side by side: given Γ, component i's gradients depend only on (μ_i, L_i), so this is
    the same computation. The M-step matches the weighted scatter plus ``reg_covar`` on
    its diagonal (:func:`planners.brfsn.m_step_gradients`), as scikit-learn's
    GaussianMixture regularises its covariances. Parameters and result as for
    :func:`fit_lbfgs`; the model also gives ``inner_iter``, the learning rates and
    ``reg_covar``.

    Raises
    ------
    ValueError
        Saying what to change, when an iterate diverges (non-finite parameters, a singular
        or indefinite covariance), a component's free mass vanishes (it collapsed between
        the grid's nodes or ran into the obstacles), or the fit runs off: a component's
        standard deviation beyond :data:`MAX_STD_PER_DIAGONAL` workspace diagonals.
    """
    n = X.shape[0]
    window = model.window_sigmas
    lr_mu, lr_L = model.learning_rate_mean, model.learning_rate_precision
    reg = float(model.reg_covar)
    w, mu, C = weights.copy(), means.copy(), covariances.copy()
    prev = np.inf
    converged = False
    bar = tqdm(total=model.max_iter, disable=not model.verbose, desc="SNMM EM")
    n_iter = 0
    try:
        for n_iter in range(1, model.max_iter + 1):
            L = precision_cholesky(C)
            log_c = brfsn.log_normalizers(quad, mu, prec_chol=L, window=window)
            _check_em_step(model, log_c, mu, C, n_iter, n)
            log_prob, resp = brfsn.responsibilities(
                X, model.occupancy, w, mu, None, log_c, prec_chol=L
            )
            nll = -float(np.sum(log_prob))
            if abs(prev - nll) / n < model.tol:
                converged = True
                break
            prev = nll
            w = resp.mean(axis=0)  # eq. cal_omega_k
            for _ in range(model.inner_iter):
                L = precision_cholesky(C)
                _, g_mu, g_L = brfsn.m_step_gradients(
                    X, resp, quad, mu, L, reg_covar=reg, window=window
                )
                mu = mu - lr_mu * g_mu / n  # eq. update_mu
                L = L - lr_L * g_L / n
                C = cholesky_to_covariance(L)  # eq. update_Sigma
                if not np.all(np.linalg.eigvalsh(C)[:, 0] > 0):
                    raise ValueError(
                        f"Algorithm 1 at iteration {n_iter} produced a covariance that is not "
                        f"positive definite: {_failure_advice(model, n)}"
                    )
            bar.update(1)
        L = precision_cholesky(C)
    except np.linalg.LinAlgError as exc:
        raise ValueError(
            f"Algorithm 1 at iteration {n_iter}: a covariance became singular ({exc}): "
            f"{_failure_advice(model, n)}"
        ) from None
    finally:
        bar.close()
    log_c = brfsn.log_normalizers(quad, mu, prec_chol=L, window=window)
    _check_em_step(model, log_c, mu, C, n_iter, n)
    _check_em_spread(model, C, n)
    log_prob = brfsn.log_density(X, model.occupancy, w, mu, None, log_c, prec_chol=L)
    return -float(np.sum(log_prob)), w, mu, C, converged, n_iter


def _workspace_diagonal(model: Any) -> float:
    (x0, y0), (x1, y1) = model.occupancy.bounds
    return math.hypot(x1 - x0, y1 - y0)


def _largest_std(C: np.ndarray) -> np.ndarray:
    """The largest standard deviation of each covariance, shape (K,)."""
    return np.sqrt(np.maximum(np.linalg.eigvalsh(C)[:, -1], 0.0))


def _common_advice(model: Any, n: int) -> str:
    return (
        f"give more samples (now {n}) or fewer components (now "
        f"n_components={model.n_components}), or use solver='lbfgs', whose bounds keep "
        "every component on the grid and in the workspace"
    )


def _diverged_advice(model: Any, n: int) -> str:
    """What to change when Algorithm 1's fixed gradient steps overshoot."""
    return (
        f"Lower learning_rate_mean (now {model.learning_rate_mean:g}) and "
        f"learning_rate_precision (now {model.learning_rate_precision:g}) (fixed steps "
        f"overshoot on narrow components), {_common_advice(model, n)}."
    )


def _failure_advice(model: Any, n: int) -> str:
    """Why an iterate's covariance broke down, and what to change."""
    return (
        "its fixed gradient steps overshot, or a component flattened beyond the workspace "
        "(on near-uniform data the likelihood keeps rising as it does). "
        f"{_diverged_advice(model, n)}"
    )


def _grid_floor(model: Any) -> float:
    """The least standard deviation the quadrature grid resolves, metres."""
    return MIN_CELLS_PER_STD * model._quadrature().resolution


def _collapsed_advice(model: Any, n: int) -> str:
    """What to change when a component is narrower than the grid resolves."""
    return (
        f"Raise reg_covar (now {model.reg_covar:g}; {(1.25 * _grid_floor(model)) ** 2:.3g} "
        f"keeps the start and the M-step more than {MIN_CELLS_PER_STD:g} grid cells wide), "
        f"{_common_advice(model, n)}."
    )


def _check_em_step(
    model: Any, log_c: np.ndarray, mu: np.ndarray, C: np.ndarray, n_iter: int, n: int
) -> None:
    """A ValueError saying what to change if an EM iterate diverged or lost a component."""
    if not np.all(np.isfinite(mu)) or not np.all(np.isfinite(log_c)):
        raise ValueError(
            f"Algorithm 1 diverged at iteration {n_iter} (non-finite parameters): "
            f"{_diverged_advice(model, n)}"
        )
    try:
        model._check_free_mass(log_c, mu, C)
    except ValueError as exc:
        std = np.sqrt(np.maximum(np.linalg.eigvalsh(C)[:, 0], 0.0))
        if np.any(std < _grid_floor(model)):
            advice = _collapsed_advice(model, n)
        else:
            advice = f"If the fit diverged: {_diverged_advice(model, n)}"
        raise ValueError(f"Algorithm 1 at iteration {n_iter}: {exc} {advice}") from exc


def _check_em_spread(model: Any, C: np.ndarray, n: int) -> None:
    """A ValueError if Algorithm 1 ran off: a component far wider than the workspace."""
    diagonal = _workspace_diagonal(model)
    std = _largest_std(C)
    for k in np.flatnonzero(std > MAX_STD_PER_DIAGONAL * diagonal):
        raise ValueError(
            f"Algorithm 1 ran off: component {k} has standard deviation {std[k]:.3g} m, "
            f"more than {MAX_STD_PER_DIAGONAL:g} times the workspace's diagonal "
            f"({diagonal:.3g} m). On near-uniform data the likelihood keeps rising as a "
            "component flattens into a tilted plane, and Algorithm 1 has no bound to stop "
            f"it: {_common_advice(model, n)}."
        )


def _warn_wide_components(model: Any, C: np.ndarray, stacklevel: int) -> None:
    """A ConvergenceWarning for each component wider than the workspace.

    Not for a model whose ``_quiet_wide`` is True: a caller that handles such components
    itself (:func:`swarm_env.learned_start.fit_positions` with ``warn_wide=False``).
    """
    if getattr(model, "_quiet_wide", False):
        return
    diagonal = _workspace_diagonal(model)
    std = _largest_std(C)
    for k in np.flatnonzero(std > diagonal):
        warnings.warn(
            f"SkewNormalMixture component {k} has standard deviation {std[k]:.3g} m, wider "
            f"than the workspace (diagonal {diagonal:.3g} m): the data are close to uniform "
            "for this many components, so the likelihood rises as the component flattens "
            "and its covariance is set by where the solver stopped, not by the data. Use "
            "fewer components or more samples.",
            ConvergenceWarning,
            stacklevel=stacklevel,
        )


def _warn_degenerate_data(X: np.ndarray, stacklevel: int) -> None:
    """A ConvergenceWarning when the samples lie at one point or on one line."""
    if X.shape[0] < 2:
        return
    centred = X - X.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    spread = float(np.max(np.abs(centred))) if centred.size else 0.0
    if sv.size < 2 or sv[1] <= 1e-9 * max(sv[0], spread, 1e-300) * math.sqrt(X.shape[0]):
        where = "at one point" if sv[0] <= 1e-12 * max(spread, 1e-300) else "on one line"
        warnings.warn(
            f"the {X.shape[0]} samples lie {where}: a 2-D covariance cannot be estimated "
            "from them, so the fitted spread across them is set by reg_covar and the "
            "solver's bounds, not by the data. Give samples spread in 2-D.",
            ConvergenceWarning,
            stacklevel=stacklevel,
        )
