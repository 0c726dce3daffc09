"""Batched multivariate normal densities and covariance checks, shared by the models.

Everything here is pure and vectorised over components. With Σ^-1 = L L^T (the paper's
eq. for L, with L lower triangular: the Cholesky factor of the precision),

    log φ(x | μ, Σ) = -d/2 log 2π + Σ_j log L_jj - 1/2 |L^T (x - μ)|^2 .
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "check_covariances",
    "log_gaussian",
    "log_gaussian_cholesky",
    "precision_cholesky",
]

_LOG_2PI = float(np.log(2.0 * np.pi))


def check_covariances(covariances: Any, n_components: int | None = None, name: str = "covariances"):
    """Validate a stack of covariance matrices.

    Parameters
    ----------
    covariances : array-like, shape (K, d, d)
    n_components : int, optional
        The expected K.
    name : str
        The name used in error messages.

    Returns
    -------
    ndarray of float64, shape (K, d, d)

    Raises
    ------
    ValueError
        If the matrices are not finite, not symmetric, or not positive definite; the
        message names the component and its smallest eigenvalue.
    """
    try:
        C = np.asarray(covariances, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric (K, d, d) array; got {covariances!r}") from exc
    if C.ndim != 3 or C.shape[1] != C.shape[2]:
        raise ValueError(f"{name} must have shape (K, d, d); got {C.shape}")
    if n_components is not None and C.shape[0] != n_components:
        raise ValueError(f"{name} must hold {n_components} matrices; got {C.shape[0]}")
    if not np.isfinite(C).all():
        raise ValueError(f"{name} holds non-finite values")
    asym = np.abs(C - np.swapaxes(C, 1, 2)).max(axis=(1, 2))
    scale = np.abs(C).max(axis=(1, 2))
    for k in np.flatnonzero(asym > 1e-8 * np.maximum(scale, 1e-300)):
        raise ValueError(f"{name}[{k}] is not symmetric: {C[k].tolist()}")
    eig = np.linalg.eigvalsh(C)
    for k in np.flatnonzero(eig[:, 0] <= 1e-12 * np.maximum(eig[:, -1], 1e-300)):
        raise ValueError(
            f"{name}[{k}] is not positive definite (smallest eigenvalue {eig[k, 0]:.3g}): "
            f"{C[k].tolist()}"
        )
    return 0.5 * (C + np.swapaxes(C, 1, 2))


def precision_cholesky(covariances: np.ndarray) -> np.ndarray:
    """The lower-triangular L with Σ^-1 = L L^T, for each component.

    Parameters
    ----------
    covariances : ndarray, shape (K, d, d), positive definite

    Returns
    -------
    ndarray, shape (K, d, d)
    """
    precisions = np.linalg.inv(covariances)
    precisions = 0.5 * (precisions + np.swapaxes(precisions, 1, 2))
    return np.linalg.cholesky(precisions)


def log_gaussian_cholesky(X: np.ndarray, means: np.ndarray, prec_chol: np.ndarray) -> np.ndarray:
    """Log Gaussian density from the Cholesky factors of the precisions.

    ``log φ(x | μ, Σ) = -d/2 log 2π + Σ_j log |L_jj| - 1/2 |L^T (x - μ)|^2`` with Σ^-1 = L L^T.

    Parameters
    ----------
    X : ndarray, shape (n, d)
    means : ndarray, shape (K, d)
    prec_chol : ndarray, shape (K, d, d)
        Lower-triangular L_i.

    Returns
    -------
    ndarray, shape (n, K)
    """
    d = X.shape[1]
    log_det = np.sum(np.log(np.abs(np.diagonal(prec_chol, axis1=1, axis2=2))), axis=1)
    # z[k, n] = L_k^T (x_n - mu_k), computed as (x_n - mu_k)^T L_k
    z = np.matmul(X[None, :, :] - means[:, None, :], prec_chol)  # (K, n, d)
    log_kn = (-0.5 * d * _LOG_2PI + log_det)[:, None] - 0.5 * np.einsum("kni,kni->kn", z, z)
    return log_kn.T


def log_gaussian(X: np.ndarray, means: np.ndarray, covariances: np.ndarray) -> np.ndarray:
    """Log density of each point under each Gaussian component.

    Parameters
    ----------
    X : ndarray, shape (n, d)
    means : ndarray, shape (K, d)
    covariances : ndarray, shape (K, d, d), positive definite

    Returns
    -------
    ndarray, shape (n, K)
        ``log φ(x_n | μ_k, Σ_k)``.
    """
    return log_gaussian_cholesky(X, means, precision_cholesky(covariances))
