"""Sums over a quadrature grid at scale: block by block in numpy's order, or by factors.

The helpers behind the grid normalisers of :mod:`planners.numerics` (which re-exports
:func:`separable_log_normalizers`), for grids of millions of nodes:

- :func:`blocked_logsumexp` forms ``log Σ_m exp(a_km)`` from blocks of values made on
  demand, in two passes (the rows' maxima, then the shifted sums) over blocks that stay in
  the processor's cache, adding the blocks' sums in numpy's own pairwise order
  (:func:`pairwise_run_sums`): the result is that of the whole (K, M) array, bit for bit,
  which is never held;
- :func:`separable_log_normalizers` sums axis-aligned Gaussians on a whole grid with a
  binary skewing function by factors, in O(nx + ny + blocked nodes) instead of O(nx ny).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

__all__ = [
    "BLOCK_VALUES",
    "PAIRWISE_LEAF",
    "SEPARABLE_MIN_FREE",
    "blocked_logsumexp",
    "pairwise_run_sums",
    "separable_log_normalizers",
    "separable_where_exact",
]

_LOG_2PI = math.log(2.0 * math.pi)

#: Values (components x nodes) per block: a block's temporaries stay in the processor's cache.
BLOCK_VALUES = 1 << 16
#: numpy's pairwise summation adds runs of at most this many numbers directly.
PAIRWISE_LEAF = 128
#: Below this share of its grid mass on free nodes a component's factored sum loses too
#: many digits to its subtraction (:func:`separable_where_exact` leaves it to the direct sum).
SEPARABLE_MIN_FREE = 1e-3


def pairwise_run_sums(terms: Callable[[int, int], np.ndarray], M: int, leaf: int) -> np.ndarray:
    """``Σ_m t_km`` for each row of values produced run by run, in numpy's pairwise order.

    numpy sums a row pairwise: a run of at most :data:`PAIRWISE_LEAF` numbers with 8
    accumulators, a longer run of n as its first ``h = n // 2 - (n // 2) % 8`` numbers plus
    the rest. Runs longer than ``leaf`` (at least :data:`PAIRWISE_LEAF`) are split here the
    same way; each shorter run is a subtree of numpy's, its values ``terms(start, stop)``
    (K, n) are made and summed by numpy, and the partial sums are added as numpy adds its
    subtrees: the result equals, bit for bit, numpy's sum of the whole rows (K, M).
    """

    def run(start: int, n: int) -> np.ndarray:
        if n <= leaf:
            return terms(start, start + n).sum(axis=1)
        half = n // 2
        half -= half % 8
        return run(start, half) + run(start + half, n - half)

    return run(0, M)


def blocked_logsumexp(log_terms: Callable[[int, int], np.ndarray], K: int, M: int) -> np.ndarray:
    """``log Σ_m exp(a_km)`` for each of K rows of M values made block by block, shape (K,).

    ``log_terms(start, stop)`` returns fresh values ``a[:, start:stop]`` (K, stop - start).
    A first pass finds each row's maximum t_k (0 where it is not finite), a second sums
    ``exp(a_km - t_k)`` run by run (:func:`pairwise_run_sums`) and returns
    ``log(sum) + t_k``: bit for bit ``np.log(np.exp(a - t).sum(axis=1)) + t[:, 0]`` of the
    whole array, which is never held (each block of about :data:`BLOCK_VALUES` values is
    made twice). A row of all -inf gives -inf.
    """
    step = max(PAIRWISE_LEAF, BLOCK_VALUES // max(K, 1))
    top = np.full((K, 1), -np.inf)
    for b in range(0, M, step):
        np.maximum(top, log_terms(b, b + step).max(axis=1, keepdims=True), out=top)
    top = np.where(np.isfinite(top), top, 0.0)

    def shifted_exp(start: int, stop: int) -> np.ndarray:
        a = log_terms(start, stop)
        a -= top
        return np.exp(a, out=a)

    with np.errstate(divide="ignore"):
        return np.log(pairwise_run_sums(shifted_exp, M, step)) + top[:, 0]


def separable_log_normalizers(
    xs: np.ndarray,
    ys: np.ndarray,
    blocked: np.ndarray,
    cell_area: float,
    means: np.ndarray,
    prec_chol: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Log free mass of axis-aligned components on a whole grid with a binary Q, by factors.

    The grid's nodes are ``ξ_ij = (xs[j], ys[i])``, Q = 0 at the ``blocked`` nodes and 1 at
    every other. For a diagonal Σ_k (``L_k,10 = 0``) the Gaussian factorises,
    ``φ_k(ξ_ij) = C_k g_kj h_ki`` with ``C_k = L_k,00 L_k,11 / 2π``,
    ``g_kj = exp(-(L_k,00 (x_j - μ_kx))^2 / 2)`` and ``h_ki = exp(-(L_k,11 (y_i - μ_ky))^2 / 2)``,
    so the quadrature of :func:`grid_log_normalizers` over the free nodes is

        c_k = C_k ΔA Σ_i h_ki (Σ_j g_kj - Σ_{j: (i, j) blocked} g_kj),

    which costs O(nx + ny + n_blocked) per component instead of O(nx ny). g and h are scaled
    by their largest values (log-space shifts), so no factor underflows near its peak.

    Parameters
    ----------
    xs : ndarray, shape (nx,)
        The grid's node x, increasing.
    ys : ndarray, shape (ny,)
        The grid's node y, increasing.
    blocked : ndarray, shape (n_blocked, 2) of int
        (row i, column j) of the nodes with Q = 0.
    cell_area : float
        ΔA.
    means : ndarray, shape (K, 2)
    prec_chol : ndarray, shape (K, 2, 2)
        Lower-triangular L_k with Σ_k^-1 = L_k L_k^T and ``L_k,10 = 0``.

    Returns
    -------
    log_c : ndarray, shape (K,)
        As :func:`grid_log_normalizers` over the free nodes, up to rounding; -inf for a
        component with no free mass.
    free_fraction : ndarray, shape (K,)
        The share of each component's grid mass on free nodes. The subtraction loses about
        ``-log2(free_fraction)`` bits: a caller may want the direct sum where it is small.

    Raises
    ------
    ValueError
        If a component's covariance is not diagonal (``L_k,10 != 0``).
    """
    L = np.asarray(prec_chol, dtype=np.float64)
    skew = np.flatnonzero(L[:, 1, 0] != 0.0)
    if skew.size:
        raise ValueError(
            f"component {int(skew[0])} has a non-diagonal covariance: its Gaussian does not "
            "factorise on the grid's axes"
        )
    ux = 0.5 * (L[:, 0, 0, None] * (xs[None, :] - means[:, 0, None])) ** 2  # (K, nx)
    uy = 0.5 * (L[:, 1, 1, None] * (ys[None, :] - means[:, 1, None])) ** 2  # (K, ny)
    sx, sy = ux.min(axis=1, keepdims=True), uy.min(axis=1, keepdims=True)
    g, h = np.exp(sx - ux), np.exp(sy - uy)
    rows, cols = blocked[:, 0], blocked[:, 1]
    whole_rows = g.sum(axis=1, keepdims=True)  # (K, 1)
    lost = np.stack([np.bincount(rows, weights=gk[cols], minlength=ys.size) for gk in g])
    row_free = np.maximum(whole_rows - lost, 0.0)  # (K, ny)
    total = np.einsum("ki,ki->k", h, row_free)
    whole = whole_rows[:, 0] * h.sum(axis=1)
    log_scale = -_LOG_2PI + np.log(np.abs(L[:, 0, 0] * L[:, 1, 1])) + math.log(cell_area)
    with np.errstate(divide="ignore"):
        log_c = np.log(total) - sx[:, 0] - sy[:, 0] + log_scale
    return log_c, total / whole


def separable_where_exact(
    xs: np.ndarray,
    ys: np.ndarray,
    blocked: np.ndarray,
    cell_area: float,
    means: np.ndarray,
    prec_chol: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`separable_log_normalizers` for the components it suits; which ones it did.

    A component is summed by factors when its covariance is axis-aligned (``L_k,10 = 0``)
    and at least :data:`SEPARABLE_MIN_FREE` of its grid mass lies on free nodes; the caller
    sums the others directly.

    Returns
    -------
    log_c : ndarray, shape (K,)
        The factored log normalisers where ``done``; unset (NaN) elsewhere.
    done : ndarray, shape (K,) of bool
    """
    L = np.asarray(prec_chol, dtype=np.float64)
    log_c = np.full(L.shape[0], np.nan)
    done = L[:, 1, 0] == 0.0
    if done.any():
        sep, free = separable_log_normalizers(
            xs, ys, blocked, cell_area, np.asarray(means)[done], L[done]
        )
        log_c[done] = sep
        done[done] = free >= SEPARABLE_MIN_FREE
    return log_c, done
