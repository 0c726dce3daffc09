"""Arithmetic in a fixed order: the same bits under every BLAS kernel of a machine.

A matrix product or a LAPACK call goes through the BLAS library, and OpenBLAS picks its
kernel for the processor it runs on (Haswell with fused multiply-adds, Sandybridge without,
SSE kernels on older ones); each kernel sums in its own order and rounds its own way, so
the last bits of ``a @ b``, ``np.linalg.inv`` or ``np.linalg.cholesky`` differ between
machines. An iterative computation that accepts or rejects a step by comparing two values
(the APF planners' descent) turns such differences into a different number of steps.

The functions here form the same quantities from numpy's element-wise operations, its
pairwise sums and its einsum only, which round identically whatever BLAS kernel is loaded. They are
written for the plane (2 x 2 matrices), closed form:

    Σ = [[a, b], [b, c]],  det Σ = a c - b^2,
    Σ^-1 = L L^T,  L = [[sqrt(c / det Σ), 0], [-b / sqrt(c det Σ), 1 / sqrt(c)]],
    (L L^T)^-1 = [[(l10^2 + l11^2) / (l00 l11)^2, -l10 / (l00 l11^2)], [., 1 / l11^2]].

What still differs between machines is the math library (``exp`` and ``log`` of glibc have
variants with and without fused multiply-adds): results agree across machines within a
tolerance, across BLAS kernels on one machine bit for bit.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "cholesky_to_covariance_2d",
    "matvec_2d",
    "mixture_rows",
    "moment_features",
    "precision_cholesky_2d",
    "raw_moments",
    "tril_product_2d",
]


def precision_cholesky_2d(covariances: np.ndarray) -> np.ndarray:
    """The lower-triangular L with Σ^-1 = L L^T for each 2 x 2 Σ, without LAPACK.

    Parameters
    ----------
    covariances : ndarray, shape (K, 2, 2)
        Symmetric positive definite (validated by the caller).

    Returns
    -------
    ndarray, shape (K, 2, 2)
        ``L = [[sqrt(c / det), 0], [-b / sqrt(c det), 1 / sqrt(c)]]`` with
        ``Σ = [[a, b], [b, c]]`` and ``det = a c - b^2``: the factor
        :func:`planners.numerics.precision_cholesky` computes through LAPACK, within a few
        units in the last place.
    """
    C = np.asarray(covariances, dtype=np.float64)
    a, b, c = C[:, 0, 0], 0.5 * (C[:, 0, 1] + C[:, 1, 0]), C[:, 1, 1]
    det = a * c - b * b
    L = np.zeros(C.shape)
    L[:, 0, 0] = np.sqrt(c / det)
    L[:, 1, 0] = -b / np.sqrt(c * det)
    L[:, 1, 1] = 1.0 / np.sqrt(c)
    return L


def cholesky_to_covariance_2d(L: np.ndarray) -> np.ndarray:
    """Σ = (L L^T)^-1 for each lower-triangular 2 x 2 L, closed form, exactly symmetric.

    Parameters
    ----------
    L : ndarray, shape (K, 2, 2)

    Returns
    -------
    ndarray, shape (K, 2, 2)
        ``Σ_00 = (l10^2 + l11^2) / (l00 l11)^2``, ``Σ_01 = Σ_10 = -l10 / (l00 l11^2)``,
        ``Σ_11 = 1 / l11^2``.
    """
    l00, l10, l11 = L[:, 0, 0], L[:, 1, 0], L[:, 1, 1]
    l11_sq = l11 * l11
    out = np.empty(L.shape)
    out[:, 0, 0] = (l10 * l10 + l11_sq) / (l00 * l00 * l11_sq)
    out[:, 0, 1] = out[:, 1, 0] = -l10 / (l00 * l11_sq)
    out[:, 1, 1] = 1.0 / l11_sq
    return out


def matvec_2d(A: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``A_k v_k`` for each of K 2 x 2 matrices and 2-vectors, shape (K, 2).

    ``(A v)_i = A_i0 v_0 + A_i1 v_1``, each product rounded, then the sum.
    """
    out = np.empty(v.shape)
    out[:, 0] = A[:, 0, 0] * v[:, 0] + A[:, 0, 1] * v[:, 1]
    out[:, 1] = A[:, 1, 0] * v[:, 0] + A[:, 1, 1] * v[:, 1]
    return out


def tril_product_2d(M: np.ndarray, L: np.ndarray) -> np.ndarray:
    """``tril(M_k L_k)`` for 2 x 2 matrices M_k and lower-triangular L_k, shape (K, 2, 2).

    ``[[M00 l00 + M01 l10, 0], [M10 l00 + M11 l10, M11 l11]]``.
    """
    out = np.zeros(M.shape)
    out[:, 0, 0] = M[:, 0, 0] * L[:, 0, 0] + M[:, 0, 1] * L[:, 1, 0]
    out[:, 1, 0] = M[:, 1, 0] * L[:, 0, 0] + M[:, 1, 1] * L[:, 1, 0]
    out[:, 1, 1] = M[:, 1, 1] * L[:, 1, 1]
    return out


def mixture_rows(weights: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``Σ_k w_k rows_k``, the rows added in order, shape (M,).

    Parameters
    ----------
    weights : ndarray, shape (K,)
    rows : ndarray, shape (K, M)
    """
    out = weights[0] * rows[0]
    for k in range(1, weights.shape[0]):
        out += weights[k] * rows[k]
    return out


def moment_features(points: np.ndarray) -> np.ndarray:
    """The raw moment features ``[1, x, y, x^2, xy, y^2]`` of the nodes, shape (6, M).

    Parameters
    ----------
    points : ndarray, shape (M, 2)
        The nodes (x, y).
    """
    x, y = points[:, 0], points[:, 1]
    return np.ascontiguousarray(np.stack([np.ones_like(x), x, y, x * x, x * y, y * y]))


def raw_moments(values: np.ndarray, features: np.ndarray) -> np.ndarray:
    """``Σ_m v_km φ_jm`` for each row of values and each feature row, shape (K, 6).

    Parameters
    ----------
    values : ndarray, shape (K, M)
        Values at the grid nodes (a density times the cell area gives its raw moments).
    features : ndarray, shape (6, M)
        :func:`moment_features` of the nodes.

    Notes
    -----
    Each moment is ``np.einsum("km,m->k", ...)``: numpy's own sum of products (einsum
    without ``optimize`` never calls BLAS), where ``values @ features.T`` through BLAS
    would sum in the kernel's order. About twice BLAS's time, a quarter of forming the
    products as arrays and summing them.
    """
    out = np.empty((values.shape[0], features.shape[0]))
    for j, feature in enumerate(features):
        out[:, j] = np.einsum("km,m->k", values, feature)
    return out
