"""The BRF-SN mixture on a quadrature grid: likelihood, E-step, truncated moments, gradients.

A BRF-SN component (the paper's Definition 3) is a Gaussian skewed by the skewing function:

    f_i(x) = φ(x | μ_i, Σ_i) Q(x) / c_i,    c_i = E_φi[Q(X)] = ∫ φ(x | μ_i, Σ_i) Q(x) dx,

and the BRF-SNMM is p(x) = Σ_i ω_i f_i(x). In log space

    log p(x) = log Q(x) + logsumexp_i(log ω_i + log φ_i(x) - log c_i),

so Q enters the parameters only through the normalisers c_i; log p = -inf where Q = 0.

Integrals over the workspace are sums over an even grid of cell centres ξ_j times the cell
area ΔxΔy (the paper's auxiliary samples D_A): ``∫ g dx ≈ Σ_j g(ξ_j) ΔxΔy``. Only the cells
with Q > 0 contribute.

Everything here is pure and vectorised over components. Components are parametrised either
by covariances Σ_i or by ``L_i``, the lower-triangular Cholesky factor of the precision,
Σ_i^-1 = L_i L_i^T (the paper's eq. (cholesky_inverse_Covariance)). log φ, log-sum-exp,
the grid normalisers and the responsibilities come from :mod:`planners.numerics`.
"""

from __future__ import annotations

import math

import numpy as np

from planners import numerics
from planners.numerics import log_gaussian, precision_cholesky
from planners.occupancy import OccupancyMap, Quadrature
from planners.windowed import window_moments

__all__ = [
    "MAX_REJECTION_DRAWS",
    "component_log_densities",
    "log_density",
    "log_normalizers",
    "m_step_gradients",
    "nll_gradients",
    "rejection_sample",
    "responsibilities",
    "truncated_moments",
]

#: :func:`rejection_sample` refuses a component whose rejection sampling would need more
#: Gaussian draws than this on average.
MAX_REJECTION_DRAWS = 10**8


def _build_node_constants(quadrature: Quadrature) -> tuple:
    _, nodes, log_q = numerics.free_nodes(quadrature)
    nodes = np.ascontiguousarray(nodes)
    centre = 0.5 * (quadrature.points.min(axis=0) + quadrature.points.max(axis=0))
    xc, yc = (nodes - centre).T
    F = np.stack([xc * xc, xc * yc, yc * yc, xc, yc])
    return nodes, log_q, centre, F


def _node_cache(quadrature: Quadrature) -> tuple:
    """Per-grid constants, kept with the grid (:meth:`Quadrature.derived`) while it lives.

    Returns ``(nodes (m, 2), log_q (m,), centre (2,), F (5, m))``: the nodes with Q > 0,
    log Q there, the grid's centre, and the moment features
    ``F = [x'^2, x'y', y'^2, x', y']`` of the centred nodes x' = ξ - centre (centred to keep
    the moment sums well conditioned).
    """
    return quadrature.derived("brfsn.nodes", _build_node_constants)


def _free_nodes(quadrature: Quadrature, means: np.ndarray) -> tuple:
    """:func:`_node_cache`, refusing a grid with no free node or means that are not 2-D."""
    cached = _node_cache(quadrature)
    if cached[0].shape[0] == 0:
        raise ValueError("the workspace has no free cell (Q = 0 on every grid node)")
    if means.ndim != 2 or means.shape[1] != 2:
        raise ValueError(f"means must have shape (K, 2); got {means.shape}")
    return cached


def log_normalizers(
    quadrature: Quadrature,
    means: np.ndarray,
    covariances: np.ndarray | None = None,
    *,
    prec_chol: np.ndarray | None = None,
    window: float | None = None,
) -> np.ndarray:
    """Log of each component's free mass c_i = ∫ φ(x | μ_i, Σ_i) Q(x) dx (Definition 3).

    Parameters
    ----------
    quadrature : Quadrature
        From ``OccupancyMap.quadrature(resolution)``.
    means : ndarray, shape (K, 2)
    covariances : ndarray, shape (K, 2, 2), positive definite, optional
        Give either these or ``prec_chol``.
    prec_chol : ndarray, shape (K, 2, 2), optional
        Lower-triangular L_i with Σ_i^-1 = L_i L_i^T.
    window : float, optional
        Sum each component over its window of ``window`` marginal standard deviations only
        (:func:`planners.windowed.window_moments`: within ``4 Φ(-window)`` of the whole
        grid's c_i); None (the default) sums the whole grid.

    Returns
    -------
    ndarray, shape (K,)
        ``log c_i ≈ log Σ_j φ_i(ξ_j) Q(ξ_j) ΔxΔy`` (:func:`planners.numerics.grid_log_normalizers`).
    """
    if prec_chol is None:
        prec_chol = precision_cholesky(covariances)
    if window is not None:
        _free_nodes(quadrature, means)
        return window_moments(quadrature, means, prec_chol, sigmas=window, moments=False)[0]
    nodes, log_q = _free_nodes(quadrature, means)[:2]
    return numerics.grid_log_normalizers(nodes, log_q, quadrature.cell_area, means, prec_chol)


def truncated_moments(
    quadrature: Quadrature,
    means: np.ndarray,
    covariances: np.ndarray | None = None,
    *,
    prec_chol: np.ndarray | None = None,
    window: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normaliser, mean and scatter about μ_i of each BRF-SN component f_i = φ_i Q / c_i.

    These are the integrals in the paper's gradients (eqs. partial_tilde_J_mu and
    partial_tilde_J_L): ``E_φ[X Q(X)] / E_φ[Q(X)] = E_fi[X]`` and
    ``E_φ[(X - μ)(X - μ)^T Q(X)] / E_φ[Q(X)] = E_fi[(X - μ_i)(X - μ_i)^T]``.

    Parameters
    ----------
    quadrature : Quadrature
    means : ndarray, shape (K, 2)
    covariances : ndarray, shape (K, 2, 2), optional
        Give either these or ``prec_chol``.
    prec_chol : ndarray, shape (K, 2, 2), optional
        Lower-triangular L_i with Σ_i^-1 = L_i L_i^T.
    window : float, optional
        As for :func:`log_normalizers`: each component summed over its window only.

    Returns
    -------
    log_c : ndarray, shape (K,)
    mean : ndarray, shape (K, 2)
        E_fi[X].
    scatter : ndarray, shape (K, 2, 2)
        E_fi[(X - μ_i)(X - μ_i)^T], about the Gaussian's μ_i (not about E_fi[X]).
    """
    if prec_chol is None:
        prec_chol = precision_cholesky(covariances)
    if window is not None:
        _free_nodes(quadrature, means)
        return window_moments(quadrature, means, prec_chol, sigmas=window)
    nodes, log_q, centre, F = _free_nodes(quadrature, means)
    log_c, w = numerics.grid_masses(nodes, log_q, quadrature.cell_area, means, prec_chol)
    M = w @ F.T  # (K, 5): E[x'^2], E[x'y'], E[y'^2], E[x'], E[y'] with x' = X - centre
    raw = np.column_stack([np.ones(len(M)), M[:, 3], M[:, 4], M[:, 0], M[:, 1], M[:, 2]])
    m1, scatter = numerics.moments_about(raw, means - centre)  # about μ' = μ - centre
    return log_c, m1 + centre, scatter


def component_log_densities(
    X: np.ndarray,
    occupancy: OccupancyMap,
    weights: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray | None,
    log_c: np.ndarray,
    *,
    prec_chol: np.ndarray | None = None,
) -> np.ndarray:
    """``log ω_i + log f_i(x_n)`` for each point and component.

    Parameters
    ----------
    X : ndarray, shape (n, 2)
    occupancy : OccupancyMap
        Gives Q(x).
    weights : ndarray, shape (K,)
    means : ndarray, shape (K, 2)
    covariances : ndarray, shape (K, 2, 2) or None
        None when ``prec_chol`` is given.
    log_c : ndarray, shape (K,)
        From :func:`log_normalizers` on the model's grid.
    prec_chol : ndarray, shape (K, 2, 2), optional

    Returns
    -------
    ndarray, shape (n, K)
        ``log ω_i + log φ_i(x_n) + log Q(x_n) - log c_i``; -inf where Q(x_n) = 0.
    """
    if prec_chol is None:
        prec_chol = precision_cholesky(covariances)
    with np.errstate(divide="ignore"):
        log_q = np.log(occupancy.free_probability(X))
        log_weights = np.log(weights)
    out = log_gaussian(X, means, prec_chol) + (log_weights - log_c)[None, :]
    return out + log_q[:, None]


def log_density(
    X: np.ndarray,
    occupancy: OccupancyMap,
    weights: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray | None,
    log_c: np.ndarray,
    *,
    prec_chol: np.ndarray | None = None,
) -> np.ndarray:
    """Log density of the BRF-SNMM, log p(x) = log Q(x) + logsumexp_i(log ω_i φ_i(x) / c_i).

    Parameters are those of :func:`component_log_densities`.

    Returns
    -------
    ndarray, shape (n,)
        -inf where Q(x) = 0 (inside obstacles and outside the workspace).
    """
    joint = component_log_densities(
        X, occupancy, weights, means, covariances, log_c, prec_chol=prec_chol
    )
    return numerics.logsumexp_rows(joint)


def responsibilities(
    X: np.ndarray,
    occupancy: OccupancyMap,
    weights: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray | None,
    log_c: np.ndarray,
    *,
    prec_chol: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """E-step: γ_ni = ω_i f_i(x_n) / Σ_k ω_k f_k(x_n) (the paper's eq. gamma_n_i).

    Parameters are those of :func:`component_log_densities`.

    Returns
    -------
    log_prob : ndarray, shape (n,)
        log p(x_n).
    resp : ndarray, shape (n, K)
        γ_ni; rows sum to 1. Rows of points where p = 0 (Q = 0) are NaN-free: uniform 1/K.
    """
    joint = component_log_densities(
        X, occupancy, weights, means, covariances, log_c, prec_chol=prec_chol
    )
    return numerics.responsibilities(joint)


def _data_moments(
    X: np.ndarray, resp: np.ndarray, means: np.ndarray, reg_covar: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """N_i = Σ_n γ_ni, μ̂_i and Σ̂_i(μ_i) = Σ_n γ_ni (x_n - μ_i)(x_n - μ_i)^T / N_i + r I.

    Shapes (K,), (K, 2), (K, 2, 2); components with N_i = 0 get μ̂_i = 0 and Σ̂_i = r I.
    ``reg_covar`` r is added to the scatter's diagonal as scikit-learn's GaussianMixture
    adds it to its M-step covariances.
    """
    Nk = resp.sum(axis=0)
    safe = np.maximum(Nk, 1e-300)
    mu_hat = (resp.T @ X) / safe[:, None]
    diff = X[None, :, :] - means[:, None, :]  # (K, n, 2)
    weighted = diff * resp.T[:, :, None]
    sigma_hat = np.matmul(np.swapaxes(weighted, 1, 2), diff) / safe[:, None, None]
    if reg_covar:
        sigma_hat = sigma_hat + reg_covar * np.eye(X.shape[1])
    return Nk, mu_hat, sigma_hat


def m_step_gradients(
    X: np.ndarray,
    resp: np.ndarray,
    quadrature: Quadrature,
    means: np.ndarray,
    prec_chol: np.ndarray,
    *,
    reg_covar: float = 0.0,
    window: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gradients of the M-step objective J̃(Γ, Θ) with respect to μ_i and L_i.

    With N_i = Σ_n γ_ni (the paper's ω_i N), the responsibility-weighted sample mean
    μ̂_i and scatter Σ̂_i(μ_i) = Σ_n γ_ni (x_n - μ_i)(x_n - μ_i)^T / N_i:

        dJ̃/dμ_i = N_i Σ_i^-1 (E_fi[X] - μ̂_i)                       (partial_tilde_J_mu)
        dJ̃/dL_i = -N_i (E_fi[(X - μ_i)(X - μ_i)^T] - Σ̂_i(μ_i)) L_i    (partial_tilde_J_L)

    restricted to the lower triangle of L_i (its free entries). With ``reg_covar`` r > 0
    the scatter is Σ̂_i(μ_i) + r I, as scikit-learn's GaussianMixture regularises its
    M-step: the stationary point then matches E_fi[(X - μ_i)(X - μ_i)^T] = Σ̂_i(μ_i) + r I,
    which keeps a component on few (or identical) points from collapsing.

    Parameters
    ----------
    X : ndarray, shape (n, 2)
    resp : ndarray, shape (n, K)
        γ from the E-step.
    quadrature : Quadrature
    means : ndarray, shape (K, 2)
    prec_chol : ndarray, shape (K, 2, 2)
        Lower-triangular L_i.
    reg_covar : float, >= 0
        r, added to the diagonal of the weighted scatter.
    window : float, optional
        As for :func:`log_normalizers`.

    Returns
    -------
    log_c : ndarray, shape (K,)
    grad_means : ndarray, shape (K, 2)
    grad_prec_chol : ndarray, shape (K, 2, 2), lower triangular
    """
    log_c, t_mean, t_scatter = truncated_moments(
        quadrature, means, prec_chol=prec_chol, window=window
    )
    _, grad_means, grad_L = _theta_gradients(
        X, resp, means, prec_chol, t_mean, t_scatter, reg_covar
    )
    return log_c, grad_means, grad_L


def _theta_gradients(
    X: np.ndarray,
    resp: np.ndarray,
    means: np.ndarray,
    prec_chol: np.ndarray,
    t_mean: np.ndarray,
    t_scatter: np.ndarray,
    reg_covar: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """N_i (K,), dJ̃/dμ_i (K, 2) and the lower triangle of dJ̃/dL_i (K, 2, 2).

    The paper's eqs. partial_tilde_J_mu and partial_tilde_J_L, given the truncated mean
    E_fi[X] and scatter E_fi[(X - μ_i)(X - μ_i)^T] from :func:`truncated_moments`
    (``reg_covar``: see :func:`m_step_gradients`).
    """
    Nk, mu_hat, sigma_hat = _data_moments(X, resp, means, reg_covar)
    precision = prec_chol @ np.swapaxes(prec_chol, 1, 2)
    grad_means = Nk[:, None] * np.einsum("kij,kj->ki", precision, t_mean - mu_hat)
    grad_L = -Nk[:, None, None] * ((t_scatter - sigma_hat) @ prec_chol)
    return Nk, grad_means, np.tril(grad_L)


def nll_gradients(
    X: np.ndarray,
    log_q: np.ndarray,
    quadrature: Quadrature,
    weights: np.ndarray,
    means: np.ndarray,
    prec_chol: np.ndarray,
    *,
    window: float | None = None,
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """The negative log-likelihood J = -Σ_n log p(x_n) and its gradient.

    The gradient with respect to μ_i and L_i is that of :func:`m_step_gradients` evaluated
    at the current responsibilities (at Γ = Γ(Θ) the bound J̃ touches J, so their
    gradients agree); with respect to the weights it is dJ/dω_i = -N_i / ω_i.

    Parameters
    ----------
    X : ndarray, shape (n, 2)
        Training points, all with Q > 0.
    log_q : ndarray, shape (n,)
        log Q(x_n).
    quadrature : Quadrature
    weights : ndarray, shape (K,)
    means : ndarray, shape (K, 2)
    prec_chol : ndarray, shape (K, 2, 2)
    window : float, optional
        As for :func:`log_normalizers`.

    Returns
    -------
    nll : float
    grad_weights : ndarray, shape (K,)
    grad_means : ndarray, shape (K, 2)
    grad_prec_chol : ndarray, shape (K, 2, 2), lower triangular
    """
    log_c, t_mean, t_scatter = truncated_moments(
        quadrature, means, prec_chol=prec_chol, window=window
    )
    with np.errstate(divide="ignore"):
        log_weights = np.log(weights)
    joint = log_gaussian(X, means, prec_chol) + (log_weights - log_c)[None, :]
    log_mix, resp = numerics.responsibilities(joint)
    nll = -float(np.sum(log_mix + log_q))
    Nk, grad_means, grad_L = _theta_gradients(X, resp, means, prec_chol, t_mean, t_scatter)
    grad_weights = -Nk / np.maximum(weights, 1e-300)
    return nll, grad_weights, grad_means, grad_L


def rejection_sample(
    rng: np.random.Generator,
    n_samples: int,
    occupancy: OccupancyMap,
    weights: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    log_c: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Draw points from a BRF-SNMM by rejection.

    Component counts are multinomial in ω; component i draws Gaussian points from
    N(μ_i, Σ_i) and accepts each with probability Q(x), which samples f_i = φ_i Q / c_i
    with acceptance rate c_i, so points never fall where Q = 0.

    Parameters
    ----------
    rng : numpy.random.Generator
    n_samples : int, >= 1
    occupancy : OccupancyMap
        Gives Q(x).
    weights : ndarray, shape (K,)
    means : ndarray, shape (K, 2)
    covariances : ndarray, shape (K, 2, 2)
    log_c : ndarray, shape (K,)
        log c_i, from :func:`log_normalizers`.

    Returns
    -------
    X : ndarray, shape (n_samples, 2)
    labels : ndarray, shape (n_samples,) of int
        The component of each point, sorted by component like scikit-learn's.

    Raises
    ------
    ValueError
        If rejection would need more than :data:`MAX_REJECTION_DRAWS` Gaussian draws on
        average for a component (it lies almost entirely inside the obstacles).
    """
    counts = rng.multinomial(n_samples, weights)
    expected_draws = counts / np.exp(log_c)
    for k in np.flatnonzero(expected_draws > MAX_REJECTION_DRAWS):
        raise ValueError(
            f"component {k} (mean {means[k].tolist()}) has free mass "
            f"c = {math.exp(log_c[k]):.3g}: rejection sampling of its "
            f"{counts[k]} points would need about {expected_draws[k]:.3g} Gaussian draws "
            f"(more than MAX_REJECTION_DRAWS = {MAX_REJECTION_DRAWS:g}). It lies almost "
            "entirely inside the obstacles or outside the workspace."
        )
    chunks, labels = [], []
    for k, count in enumerate(counts):
        if count == 0:
            continue
        accept_rate = math.exp(log_c[k])
        got: list[np.ndarray] = []
        have = 0
        for _ in range(10_000):
            batch = int(min(1.2 * (count - have) / accept_rate + 16, 1_000_000))
            draws = rng.multivariate_normal(means[k], covariances[k], size=batch)
            keep = rng.random(batch) < occupancy.free_probability(draws)
            got.append(draws[keep])
            have += int(keep.sum())
            if have >= count:
                break
        else:  # pragma: no cover - only with a wildly wrong normaliser
            raise RuntimeError(f"rejection sampling of component {k} did not finish")
        chunks.append(np.concatenate(got)[:count])
        labels.append(np.full(count, k, dtype=np.int64))
    return np.concatenate(chunks), np.concatenate(labels)
