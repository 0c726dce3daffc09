"""Numerics of the BRF-SN distribution and its mixture over a quadrature grid.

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
Σ_i^-1 = L_i L_i^T (the paper's eq. (cholesky_inverse_Covariance)).
"""

from __future__ import annotations

import weakref

import numpy as np
from scipy.special import logsumexp

from planners.gaussian import _LOG_2PI, log_gaussian_cholesky, precision_cholesky
from planners.occupancy import OccupancyMap, Quadrature

__all__ = [
    "component_log_densities",
    "log_density",
    "log_gaussian_cholesky",
    "log_normalizers",
    "m_step_gradients",
    "nll_gradients",
    "responsibilities",
    "truncated_moments",
]


def _logsumexp_rows(a: np.ndarray) -> np.ndarray:
    """Log-sum-exp: log Σ_j exp(a[k, j]) for each row of a finite (K, m) array."""
    top = a.max(axis=1)
    return top + np.log(np.sum(np.exp(a - top[:, None]), axis=1))


_NODE_CACHE: dict[int, tuple] = {}


def _node_cache(quadrature: Quadrature) -> tuple:
    """Per-grid constants, cached while the grid lives.

    Returns ``(nodes (m, 2), log_qa (m,), centre (2,), F (7, m))``: the nodes with Q > 0,
    log(Q ΔxΔy) there, the grid's centre, and the features
    ``F = [x'^2, x'y', y'^2, x', y', 1, log(Q ΔxΔy)]`` of the centred nodes x' = ξ - centre,
    so that a Gaussian's log weight on the grid is one product ``coef @ F``.
    """
    key = id(quadrature)
    hit = _NODE_CACHE.get(key)
    if hit is not None and hit[0]() is quadrature:
        return hit[1:]
    keep = quadrature.free > 0.0
    nodes = np.ascontiguousarray(quadrature.points[keep])
    log_qa = np.log(quadrature.free[keep] * quadrature.cell_area)
    centre = 0.5 * (quadrature.points.min(axis=0) + quadrature.points.max(axis=0))
    xc, yc = (nodes - centre).T
    F = np.stack([xc * xc, xc * yc, yc * yc, xc, yc, np.ones_like(xc), log_qa])
    if len(_NODE_CACHE) > 64:
        for k in [k for k, v in _NODE_CACHE.items() if v[0]() is None]:
            del _NODE_CACHE[k]
    _NODE_CACHE[key] = (weakref.ref(quadrature), nodes, log_qa, centre, F)
    return nodes, log_qa, centre, F


def _grid_log_weights(
    quadrature: Quadrature, means: np.ndarray, prec_chol: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre (2,), log(φ_i(ξ_j) Q(ξ_j) ΔxΔy) of shape (K, m), and log c_i of shape (K,).

    With x' = ξ - centre, μ' = μ - centre and P = L L^T,
    ``log φ(ξ) = -1/2 x'^T P x' + (P μ')^T x' - 1/2 μ'^T P μ' + log|L| - log 2π``,
    a linear function of the node features.
    """
    nodes, _, centre, F = _node_cache(quadrature)
    if nodes.shape[0] == 0:
        raise ValueError("the workspace has no free cell (Q = 0 on every grid node)")
    if means.shape[1] != 2:
        raise ValueError(f"means must have shape (K, 2); got {means.shape}")
    P = prec_chol @ np.swapaxes(prec_chol, 1, 2)
    mu_c = means - centre
    Pmu = np.einsum("kij,kj->ki", P, mu_c)
    log_det = np.sum(np.log(np.abs(np.diagonal(prec_chol, axis1=1, axis2=2))), axis=1)
    const = -0.5 * np.sum(mu_c * Pmu, axis=1) + log_det - _LOG_2PI
    ones = np.ones_like(const)
    coef = np.stack(
        [-0.5 * P[:, 0, 0], -P[:, 0, 1], -0.5 * P[:, 1, 1], Pmu[:, 0], Pmu[:, 1], const, ones],
        axis=1,
    )
    log_w = coef @ F  # (K, m)
    return centre, log_w, _logsumexp_rows(log_w)


def log_normalizers(
    quadrature: Quadrature, means: np.ndarray, covariances: np.ndarray
) -> np.ndarray:
    """Log of each component's free mass c_i = ∫ φ(x | μ_i, Σ_i) Q(x) dx (Definition 3).

    Parameters
    ----------
    quadrature : Quadrature
        From ``OccupancyMap.quadrature(resolution)``.
    means : ndarray, shape (K, 2)
    covariances : ndarray, shape (K, 2, 2), positive definite

    Returns
    -------
    ndarray, shape (K,)
        ``log c_i ≈ log Σ_j φ_i(ξ_j) Q(ξ_j) ΔxΔy``.
    """
    return _grid_log_weights(quadrature, means, precision_cholesky(covariances))[2]


def truncated_moments(
    quadrature: Quadrature,
    means: np.ndarray,
    covariances: np.ndarray | None = None,
    *,
    prec_chol: np.ndarray | None = None,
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
    centre, log_w, log_c = _grid_log_weights(quadrature, means, prec_chol)
    w = np.exp(log_w - log_c[:, None])  # (K, m), rows sum to 1
    F = _node_cache(quadrature)[3]
    M = w @ F[:5].T  # (K, 5): E[x'^2], E[x'y'], E[y'^2], E[x'], E[y'] with x' = X - centre
    m1 = M[:, 3:5]
    second = np.stack([M[:, 0], M[:, 1], M[:, 1], M[:, 2]], axis=1).reshape(-1, 2, 2)
    d = means - centre
    # E[(X - μ)(X - μ)^T] = E[x'x'^T] - μ' E[x']^T - E[x'] μ'^T + μ'μ'^T
    scatter = (
        second
        - d[:, :, None] * m1[:, None, :]
        - m1[:, :, None] * d[:, None, :]
        + d[:, :, None] * d[:, None, :]
    )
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
    q = occupancy.free_probability(X)
    with np.errstate(divide="ignore"):
        log_q = np.log(q)
    with np.errstate(divide="ignore"):
        log_weights = np.log(weights)
    out = log_gaussian_cholesky(X, means, prec_chol) + (log_weights - log_c)[None, :]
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
    return _row_logsumexp(joint)


def _row_logsumexp(joint: np.ndarray) -> np.ndarray:
    """Log-sum-exp over axis 1 that returns -inf (not NaN, no warning) for all -inf rows."""
    top = np.max(joint, axis=1)
    finite = np.isfinite(top)
    out = np.full(joint.shape[0], -np.inf)
    if finite.any():
        out[finite] = logsumexp(joint[finite], axis=1)
    return out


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
    return _normalise_joint(joint)


def _normalise_joint(joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The log density (n,) and γ (n, K) from ``log ω_i f_i(x_n)`` (n, K); γ = 1/K if p = 0."""
    log_prob = _row_logsumexp(joint)
    resp = np.full(joint.shape, 1.0 / joint.shape[1])
    ok = np.isfinite(log_prob)
    resp[ok] = np.exp(joint[ok] - log_prob[ok, None])
    return log_prob, resp


def _data_moments(
    X: np.ndarray, resp: np.ndarray, means: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """N_i = Σ_n γ_ni, μ̂_i and Σ̂_i(μ_i) = Σ_n γ_ni (x_n - μ_i)(x_n - μ_i)^T / N_i.

    Shapes (K,), (K, 2), (K, 2, 2); components with N_i = 0 get μ̂_i = 0 and Σ̂_i = 0.
    """
    Nk = resp.sum(axis=0)
    safe = np.maximum(Nk, 1e-300)
    mu_hat = (resp.T @ X) / safe[:, None]
    diff = X[None, :, :] - means[:, None, :]  # (K, n, 2)
    weighted = diff * resp.T[:, :, None]
    sigma_hat = np.matmul(np.swapaxes(weighted, 1, 2), diff) / safe[:, None, None]
    return Nk, mu_hat, sigma_hat


def m_step_gradients(
    X: np.ndarray,
    resp: np.ndarray,
    quadrature: Quadrature,
    means: np.ndarray,
    prec_chol: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gradients of the M-step objective J̃(Γ, Θ) with respect to μ_i and L_i.

    With N_i = Σ_n γ_ni (the paper's ω_i N), the responsibility-weighted sample mean
    μ̂_i and scatter Σ̂_i(μ_i) = Σ_n γ_ni (x_n - μ_i)(x_n - μ_i)^T / N_i:

        dJ̃/dμ_i = N_i Σ_i^-1 (E_fi[X] - μ̂_i)                       (partial_tilde_J_mu)
        dJ̃/dL_i = -N_i (E_fi[(X - μ_i)(X - μ_i)^T] - Σ̂_i(μ_i)) L_i    (partial_tilde_J_L)

    restricted to the lower triangle of L_i (its free entries).

    Parameters
    ----------
    X : ndarray, shape (n, 2)
    resp : ndarray, shape (n, K)
        γ from the E-step.
    quadrature : Quadrature
    means : ndarray, shape (K, 2)
    prec_chol : ndarray, shape (K, 2, 2)
        Lower-triangular L_i.

    Returns
    -------
    log_c : ndarray, shape (K,)
    grad_means : ndarray, shape (K, 2)
    grad_prec_chol : ndarray, shape (K, 2, 2), lower triangular
    """
    log_c, t_mean, t_scatter = truncated_moments(quadrature, means, prec_chol=prec_chol)
    _, grad_means, grad_L = _theta_gradients(X, resp, means, prec_chol, t_mean, t_scatter)
    return log_c, grad_means, grad_L


def _theta_gradients(
    X: np.ndarray,
    resp: np.ndarray,
    means: np.ndarray,
    prec_chol: np.ndarray,
    t_mean: np.ndarray,
    t_scatter: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """N_i (K,), dJ̃/dμ_i (K, 2) and the lower triangle of dJ̃/dL_i (K, 2, 2).

    The paper's eqs. partial_tilde_J_mu and partial_tilde_J_L, given the truncated mean
    E_fi[X] and scatter E_fi[(X - μ_i)(X - μ_i)^T] from :func:`truncated_moments`.
    """
    Nk, mu_hat, sigma_hat = _data_moments(X, resp, means)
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

    Returns
    -------
    nll : float
    grad_weights : ndarray, shape (K,)
    grad_means : ndarray, shape (K, 2)
    grad_prec_chol : ndarray, shape (K, 2, 2), lower triangular
    """
    log_c, t_mean, t_scatter = truncated_moments(quadrature, means, prec_chol=prec_chol)
    with np.errstate(divide="ignore"):
        log_weights = np.log(weights)
    joint = log_gaussian_cholesky(X, means, prec_chol) + (log_weights - log_c)[None, :]
    log_mix = logsumexp(joint, axis=1)
    nll = -float(np.sum(log_mix + log_q))
    resp = np.exp(joint - log_mix[:, None])
    Nk, grad_means, grad_L = _theta_gradients(X, resp, means, prec_chol, t_mean, t_scatter)
    grad_weights = -Nk / np.maximum(weights, 1e-300)
    return nll, grad_weights, grad_means, grad_L
