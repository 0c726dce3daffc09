"""The grid numerics of the planners: one home for log φ, log-sum-exp and normalisers.

Everything here is pure, works on plain arrays in the plane and is vectorised over
components. Components are Gaussians N(μ_k, Σ_k) parametrised by ``L_k``, the
lower-triangular Cholesky factor of the precision, Σ_k^-1 = L_k L_k^T (the paper's eq.
cholesky_inverse_Covariance). With d = x - μ_k and z = L_k^T d:

    m_k(x)^2      = |L_k^T (x - μ_k)|^2                      squared Mahalanobis distance
    log φ_k(x)    = -log 2π + log |L_k,00 L_k,11| - m_k(x)^2 / 2      (2-D)
    logsumexp(a)  = t + log Σ_j exp(a_j - t),  t = max_j a_j       (-inf for an all -inf row)
    γ_nk          = exp(a_nk - logsumexp_k a_nk)                   responsibilities

A BRF-SN component f_k = φ_k Q / c_k is normalised over the workspace by quadrature on an
even grid of cell centres ξ_m with cell area ΔA (the paper's auxiliary samples D_A):

    c_k = ∫ φ_k Q dx ≈ Σ_m φ_k(ξ_m) Q(ξ_m) ΔA,
    log c_k = logsumexp_m(log φ_k(ξ_m) + log Q(ξ_m)) + log ΔA.

Only grid nodes with Q > 0 enter (:func:`free_nodes`). The planners' potentials, the fitted
mixtures, the density trajectories, the environment's pull field and the controller all call
these functions, so that the same parameters give the same bits everywhere.

The grid functions work through the nodes in blocks that stay in the processor's cache, so
that no temporary array of the grid's size is made per operation (a large workspace's grid
has millions of nodes). Every value is computed by the same operations as on the whole
grid, and :func:`grid_log_normalizers` (which keeps no array of the grid's size at all) adds
its runs' sums in the order of numpy's own pairwise sum over a row
(:func:`planners.grid_sums.blocked_logsumexp`), so the results are the whole-grid results
bit for bit. :func:`separable_log_normalizers` (from :mod:`planners.grid_sums`) sums
axis-aligned components on a binary grid by factors.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from planners.grid_sums import (
    BLOCK_VALUES,
    blocked_logsumexp,
    separable_log_normalizers,
    separable_where_exact,
)
from planners.validation import check_array

__all__ = [
    "GRID_CHUNK",
    "check_covariances",
    "check_free_mass",
    "cholesky_to_covariance",
    "free_nodes",
    "grid_log_densities",
    "grid_log_normalizers",
    "grid_masses",
    "log_gaussian",
    "log_gaussian_from_squared",
    "logsumexp_rows",
    "moments_about",
    "precision_cholesky",
    "responsibilities",
    "separable_log_normalizers",
    "separable_where_exact",
    "squared_mahalanobis",
]

_LOG_2PI = math.log(2.0 * math.pi)

#: Components whose grid normalisers are formed at once by :func:`grid_log_normalizers`:
#: memory stays at a few arrays of GRID_CHUNK x (grid nodes) floats for any number of
#: components (a re-timed trajectory has T x K of them).
GRID_CHUNK = 64


#: A component with log c_k below this has no free mass on the grid (c_k < 1e-304).
_LOG_NO_MASS = -700.0


# -- covariances and their Cholesky factors ------------------------------------------------


def check_covariances(covariances: Any, n_components: int | None = None, name: str = "covariances"):
    """Validate a stack of covariance matrices.

    Parameters
    ----------
    covariances : array-like, shape (K, d, d)
        Real numbers (bools, strings and complex numbers are refused).
    n_components : int, optional
        The expected K.
    name : str
        The name used in error messages.

    Returns
    -------
    ndarray of float64, shape (K, d, d)
        The symmetrised matrices ``(C + C^T) / 2``.

    Raises
    ------
    ValueError
        If the matrices are not finite, not symmetric, or not positive definite; the
        message names the component and its smallest eigenvalue.
    """
    C = check_array(covariances, name)
    if C.ndim != 3 or C.shape[1] != C.shape[2]:
        raise ValueError(f"{name} must have shape (K, d, d); got {C.shape}")
    if n_components is not None and C.shape[0] != n_components:
        raise ValueError(f"{name} must hold {n_components} matrices; got {C.shape[0]}")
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

    Raises
    ------
    numpy.linalg.LinAlgError
        If a matrix is not positive definite.
    """
    precisions = np.linalg.inv(covariances)
    precisions = 0.5 * (precisions + np.swapaxes(precisions, 1, 2))
    return np.linalg.cholesky(precisions)


def cholesky_to_covariance(L: np.ndarray) -> np.ndarray:
    """Σ = (L L^T)^-1 for each component, symmetrised.

    Parameters
    ----------
    L : ndarray, shape (K, d, d)
        Lower-triangular factors of the precisions.

    Returns
    -------
    ndarray, shape (K, d, d)
    """
    precision = L @ np.swapaxes(L, 1, 2)
    cov = np.linalg.inv(precision)
    return 0.5 * (cov + np.swapaxes(cov, 1, 2))


# -- Gaussians at points -------------------------------------------------------------------


def _squared_mahalanobis_kn(X: np.ndarray, means: np.ndarray, L: np.ndarray) -> np.ndarray:
    """|z|^2 with z = L_k^T (x_n - μ_k) = (L00 dx + L10 dy, L11 dy), shape (K, n).

    Evaluated in place (this is the planners' innermost loop), every operation rounding as
    in ``z0 * z0 + z1 * z1`` with ``z0 = l00 * dx + l10 * dy`` and ``z1 = l11 * dy``.
    """
    l00, l10, l11 = L[:, 0, 0, None], L[:, 1, 0, None], L[:, 1, 1, None]
    z1 = np.ascontiguousarray(X[:, 1])[None, :] - means[:, 1, None]  # dy
    z0 = np.ascontiguousarray(X[:, 0])[None, :] - means[:, 0, None]  # dx
    z0 *= l00
    z0 += l10 * z1
    z1 *= l11
    z0 *= z0
    z1 *= z1
    z0 += z1
    return z0


def _log_gaussian_kn(X: np.ndarray, means: np.ndarray, L: np.ndarray) -> np.ndarray:
    """The log Gaussian log φ(x_n | μ_k, Σ_k), shape (K, n): components along rows."""
    return _log_gaussian_from_squared(_squared_mahalanobis_kn(X, means, L), L, out=True)


def _log_gaussian_from_squared(sq: np.ndarray, L: np.ndarray, out: bool = False) -> np.ndarray:
    """``-log 2π + log |L_00 L_11| - sq / 2`` from squared Mahalanobis distances sq (K, n).

    With ``out`` the result overwrites ``sq``; else sq is kept (a caller reusing it).
    """
    half = np.multiply(sq, 0.5, out=sq if out else None)
    return np.subtract(
        -_LOG_2PI + np.log(np.abs(L[:, 0, 0, None] * L[:, 1, 1, None])), half, out=half
    )


def squared_mahalanobis(X: np.ndarray, means: np.ndarray, prec_chol: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distance of each point to each component's mean.

    ``m_nk^2 = (x_n - μ_k)^T Σ_k^-1 (x_n - μ_k) = |L_k^T (x_n - μ_k)|^2``.

    Parameters
    ----------
    X : ndarray, shape (n, 2)
    means : ndarray, shape (K, 2)
    prec_chol : ndarray, shape (K, 2, 2)
        Lower-triangular L_k with Σ_k^-1 = L_k L_k^T (:func:`precision_cholesky`).

    Returns
    -------
    ndarray, shape (n, K)
        Non-negative.
    """
    return _squared_mahalanobis_kn(X, means, prec_chol).T


def log_gaussian(X: np.ndarray, means: np.ndarray, prec_chol: np.ndarray) -> np.ndarray:
    """Log Gaussian density of each point under each component, from precision Choleskys.

    ``log φ(x | μ, Σ) = -log 2π + log |L_00 L_11| - 1/2 |L^T (x - μ)|^2`` with Σ^-1 = L L^T.

    Parameters
    ----------
    X : ndarray, shape (n, 2)
    means : ndarray, shape (K, 2)
    prec_chol : ndarray, shape (K, 2, 2)
        Lower-triangular L_k.

    Returns
    -------
    ndarray, shape (n, K)
    """
    return _log_gaussian_kn(X, means, prec_chol).T


def log_gaussian_from_squared(sq: np.ndarray, prec_chol: np.ndarray) -> np.ndarray:
    """:func:`log_gaussian` from the squared Mahalanobis distances, for a caller that has them.

    ``log φ = -log 2π + log |L_00 L_11| - sq / 2``, bit for bit :func:`log_gaussian` when
    ``sq`` is :func:`squared_mahalanobis` of the same points and components.

    Parameters
    ----------
    sq : ndarray, shape (n, K)
        Not modified.
    prec_chol : ndarray, shape (K, 2, 2)

    Returns
    -------
    ndarray, shape (n, K)
    """
    return _log_gaussian_from_squared(np.asarray(sq).T, prec_chol).T


# -- log-sum-exp and responsibilities ------------------------------------------------------


def _logsumexp_rows_exp(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row-wise logsumexp of a (K, M) array and ``exp(a - row max)`` for reuse.

    A row whose maximum is not finite (all -inf, or holding +inf) is shifted by 0, so an
    all -inf row gives -inf without a warning or NaN.
    """
    top = a.max(axis=1, keepdims=True)
    top = np.where(np.isfinite(top), top, 0.0)
    e = np.exp(a - top)
    with np.errstate(divide="ignore"):
        return np.log(e.sum(axis=1)) + top[:, 0], e


def logsumexp_rows(a: np.ndarray, *, return_exp: bool = False):
    """``log Σ_j exp(a[n, j])`` for each row, stable, and -inf for a row of all -inf.

    Parameters
    ----------
    a : ndarray, shape (n, m)
    return_exp : bool
        Also return ``exp(a - t)``, the shifted exponentials, for reuse.

    Returns
    -------
    lse : ndarray, shape (n,)
        ``t_n + log Σ_j exp(a[n, j] - t_n)`` with t_n the row's maximum (0 if it is not
        finite, so that an all -inf row gives -inf without a warning).
    e : ndarray, shape (n, m)
        ``exp(a[n, j] - t_n)``; only with ``return_exp``.
    """
    lse, e = _logsumexp_rows_exp(a)
    return (lse, e) if return_exp else lse


def responsibilities(joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The log density and the responsibilities from joint log densities.

    With ``a_nk = log ω_k + log f_k(x_n)``: ``log p(x_n) = logsumexp_k a_nk`` and
    ``γ_nk = exp(a_nk - log p(x_n))`` (the paper's eq. gamma_n_i).

    Parameters
    ----------
    joint : ndarray, shape (n, K)

    Returns
    -------
    log_prob : ndarray, shape (n,)
        -inf where every component has zero density.
    resp : ndarray, shape (n, K)
        Rows sum to 1; a row with p(x_n) = 0 is uniform, 1/K.
    """
    log_prob = logsumexp_rows(joint)
    ok = np.isfinite(log_prob)
    if ok.all():  # the usual case, without the masks' copies
        # C order whatever joint's (often a transposed view): the sums over it downstream
        # then round as they always have.
        resp = np.subtract(joint, log_prob[:, None], order="C")
        return log_prob, np.exp(resp, out=resp)
    resp = np.full(joint.shape, 1.0 / joint.shape[1])
    resp[ok] = np.exp(joint[ok] - log_prob[ok, None])
    return log_prob, resp


# -- normalisers and densities on a quadrature grid ---------------------------------------


def check_free_mass(log_c: np.ndarray, means: np.ndarray, name: str = "component") -> None:
    """Refuse components with no free mass on a quadrature grid (c_k < 1e-304).

    Parameters
    ----------
    log_c : ndarray, shape (K,)
        Their log normalisers.
    means : ndarray, shape (K, 2)
        Their means, for the message.
    name : str
        What a component is called in the message.

    Raises
    ------
    ValueError
        Naming the first such component and its mean.
    """
    bad = ~np.isfinite(log_c) | (log_c < _LOG_NO_MASS)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{name} {k} (mean {np.asarray(means)[k].tolist()}) has no free mass on the "
            "quadrature grid: it lies inside obstacles or outside the workspace"
        )


def free_nodes(quadrature: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grid nodes where Q > 0 and log Q there.

    Parameters
    ----------
    quadrature : planners.occupancy.Quadrature
        Anything with ``points`` (M, 2) and ``free`` (M,), the skewing function Q there.

    Returns
    -------
    keep : ndarray of bool, shape (M,)
    points : ndarray, shape (M', 2)
        ``quadrature.points[keep]``.
    log_q : ndarray, shape (M',)
        log Q at those points (finite).

    Notes
    -----
    For a :class:`~planners.occupancy.Quadrature` the three arrays are built once and kept
    with the grid (:meth:`~planners.occupancy.Quadrature.derived`), read-only.
    """
    derived = getattr(quadrature, "derived", None)
    if derived is None:
        return _free_nodes(quadrature)
    return derived("numerics.free_nodes", _free_nodes)


def _free_nodes(quadrature: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    keep = quadrature.free > 0.0
    out = keep, quadrature.points[keep], np.log(quadrature.free[keep])
    for a in out:
        a.setflags(write=False)
    return out


def _grid_log_terms(
    points: np.ndarray, log_q: np.ndarray | None, means: np.ndarray, L: np.ndarray
) -> np.ndarray:
    """``a_km = log φ_k(ξ_m) + log Q(ξ_m)``, shape (K, M), a block of nodes at a time.

    Each value is the one :func:`_log_gaussian_kn` of all the nodes at once gives. A block
    holds about :data:`BLOCK_VALUES` values (at least 1024 nodes), so its temporaries stay
    in the processor's cache whatever K is.
    """
    K, M = means.shape[0], points.shape[0]
    a = np.empty((K, M))
    step = max(1024, BLOCK_VALUES // max(K, 1))
    for s in range(0, M, step):
        part = _log_gaussian_kn(points[s : s + step], means, L)
        if log_q is not None:
            part += log_q[s : s + step]
        a[:, s : s + step] = part
    return a


def _row_shift(a: np.ndarray) -> np.ndarray:
    """Each row's maximum, (K, 1); 0 where it is not finite (as in :func:`logsumexp_rows`)."""
    top = a.max(axis=1, keepdims=True)
    return np.where(np.isfinite(top), top, 0.0)


def _grid_terms(
    points: np.ndarray,
    log_q: np.ndarray | None,
    cell_area: float,
    means: np.ndarray,
    L: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``a_km = log φ_k(ξ_m) + log Q(ξ_m)`` (K, M), ``exp(a - row max)`` (K, M) and log c_k."""
    log_g = _grid_log_terms(points, log_q, means, L)
    top = _row_shift(log_g)
    e = np.subtract(log_g, top)
    np.exp(e, out=e)
    with np.errstate(divide="ignore"):
        log_sum = np.log(e.sum(axis=1)) + top[:, 0]
    return log_g, e, log_sum + math.log(cell_area)


def grid_log_normalizers(
    points: np.ndarray,
    log_q: np.ndarray | None,
    cell_area: float,
    means: np.ndarray,
    prec_chol: np.ndarray,
    *,
    chunk: int = GRID_CHUNK,
) -> np.ndarray:
    """Log free mass of each component by quadrature, for any number of components.

    ``log c_k = logsumexp_m(log φ_k(ξ_m) + log Q(ξ_m)) + log ΔA``, ``chunk`` components at
    a time so that memory stays bounded.

    Parameters
    ----------
    points : ndarray, shape (M, 2)
        Grid nodes with Q > 0 (:func:`free_nodes`).
    log_q : ndarray, shape (M,), or None
        log Q at the nodes; None for Q ≡ 1.
    cell_area : float
        ΔA = Δx Δy.
    means : ndarray, shape (K, 2)
    prec_chol : ndarray, shape (K, 2, 2)
        Lower-triangular L_k with Σ_k^-1 = L_k L_k^T.
    chunk : int
        Components per pass.

    Returns
    -------
    ndarray, shape (K,)
        Not checked: a component far from every node gets a very negative value.
    """
    K = means.shape[0]
    out = np.empty(K)
    for s in range(0, K, chunk):
        part = slice(s, s + chunk)
        mu, L = means[part], prec_chol[part]

        def log_terms(start: int, stop: int, mu: np.ndarray = mu, L: np.ndarray = L):
            a = _log_gaussian_kn(points[start:stop], mu, L)
            if log_q is not None:
                a += log_q[start:stop]
            return a

        out[part] = blocked_logsumexp(log_terms, mu.shape[0], points.shape[0])
    out += math.log(cell_area)
    return out


def grid_masses(
    points: np.ndarray,
    log_q: np.ndarray | None,
    cell_area: float,
    means: np.ndarray,
    prec_chol: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The log normalisers log c_k and each component's share of its mass in each grid cell.

    ``w_km = φ_k(ξ_m) Q(ξ_m) ΔA / c_k``, so that ``E_fk[g(X)] ≈ Σ_m w_km g(ξ_m)`` for the
    BRF-SN f_k = φ_k Q / c_k. Parameters as for :func:`grid_log_normalizers`.

    Returns
    -------
    log_c : ndarray, shape (K,)
        Not checked (as in :func:`grid_log_normalizers`, bit for bit).
    w : ndarray, shape (K, M)
        Rows sum to 1.
    """
    _, e, log_c = _grid_terms(points, log_q, cell_area, means, prec_chol)
    return log_c, np.divide(e, e.sum(axis=1, keepdims=True), out=e)


def moments_about(raw: np.ndarray, about: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and scatter about a point of each density, from its raw moments.

    The truncated moments of the BRF-SN components on a grid (``planners.brfsn`` and the APF
    potentials both read them here): with ``raw[k] = ∫ [1, x, y, x^2, xy, y^2] f_k``
    (any positive scale: the moments are divided by the mass ``raw[k, 0]``),

    ``mean_k = E_fk[X]`` and ``scatter_k = E_fk[(X - a_k)(X - a_k)^T]``, computed as
    ``E_fk[X X^T] - a_k mean_k^T - mean_k a_k^T + a_k a_k^T``

    with ``a = about``, in that order of operations (the APF planners' step counts depend on
    the last bit). In centred coordinates the cancellation costs at most a few digits.

    Parameters
    ----------
    raw : ndarray, shape (K, 6)
        Mass, first and second raw moments [m0, m_x, m_y, m_xx, m_xy, m_yy].
    about : ndarray, shape (K, 2)
        The point a_k of each scatter (the Gaussian's μ_k for a BRF-SN component).

    Returns
    -------
    mean : ndarray, shape (K, 2)
    scatter : ndarray, shape (K, 2, 2)
    """
    m = raw / raw[:, :1]
    mean = m[:, 1:3]
    second = np.stack([m[:, 3], m[:, 4], m[:, 4], m[:, 5]], axis=1).reshape(-1, 2, 2)
    a = about
    scatter = (
        second
        - a[:, :, None] * mean[:, None, :]
        - mean[:, :, None] * a[:, None, :]
        + a[:, :, None] * a[:, None, :]
    )
    return mean, scatter


def grid_log_densities(
    points: np.ndarray,
    log_q: np.ndarray | None,
    cell_area: float,
    means: np.ndarray,
    prec_chol: np.ndarray,
    name: str = "component",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """BRF-SN components f_k = φ_k Q / c_k at the grid nodes, in log space and linear.

    Parameters
    ----------
    points : ndarray, shape (M, 2)
        Grid nodes with Q > 0 (:func:`free_nodes`).
    log_q : ndarray, shape (M,), or None
        log Q at the nodes (finite); None for Q ≡ 1.
    cell_area : float
        ΔA.
    means : ndarray, shape (K, 2)
    prec_chol : ndarray, shape (K, 2, 2)
        Lower-triangular precision factors, Σ_k^-1 = L_k L_k^T.
    name : str
        Used in error messages.

    Returns
    -------
    log_f : ndarray, shape (K, M)
        ``log f_k = log φ_k + log Q - log c_k`` at the nodes.
    f : ndarray, shape (K, M)
        f_k at the nodes; ``f.sum(axis=1) * cell_area`` is 1.
    log_c : ndarray, shape (K,)
        log c_k as in :func:`grid_log_normalizers` (bit for bit).

    Raises
    ------
    ValueError
        If a component has no free mass on the grid (c_k < 1e-304).
    """
    log_g, e, log_c = _grid_terms(points, log_q, cell_area, means, prec_chol)
    check_free_mass(log_c, means, name)
    f = np.divide(e, e.sum(axis=1, keepdims=True) * cell_area, out=e)
    log_g -= log_c[:, None]
    return log_g, f, log_c
