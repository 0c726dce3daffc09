"""Grid integrals of a Gaussian over the window where it has mass: the re-plan's quadrature.

The BRF-SN normaliser and truncated moments (:mod:`planners.brfsn`) are sums over every free
node of the quadrature grid, ``c_i ≈ Σ_m φ_i(ξ_m) Q(ξ_m) ΔA``. Almost all of those terms are
negligible: a node outside component i's window

    W_i = [μ_x ± s σ_x] x [μ_y ± s σ_y],   σ_x^2 = Σ_i,xx, σ_y^2 = Σ_i,yy,

lies at Mahalanobis distance at least s from μ_i, and the Gaussian's mass outside W_i is at
most ``P(|X - μ_x| > s σ_x) + P(|Y - μ_y| > s σ_y) = 4 Φ(-s)`` (3.9e-9 at the default
s = :data:`WINDOW_SIGMAS` = 6). :func:`window_moments` sums only over W_i, one of two ways:

- **complement** (a binary Q and σ at least :data:`ALIAS_CELLS` grid cells):
  ``Σ_grid φ Q ΔA = Σ_lattice φ ΔA - Σ_{blocked m} φ(ξ_m) ΔA - Σ_{lattice off the grid} φ ΔA``.
  By Poisson summation the lattice sum of a Gaussian and of its first and second moments
  equals the integral up to terms ``exp(-2π² λ_min(Σ) / h²)`` (below 1e-19 at 1.5 cells), so
  c_i = 1 - (the blocked nodes of W_i's rows) - (W_i's lattice off the grid); the mean is
  ``μ - Σ φ (ξ - μ) ΔA / c_i`` and the scatter about μ ``(Σ - Σ φ (ξ - μ)(ξ - μ)^T ΔA) / c_i``
  over the same nodes. The off-grid part is whole lattice rows below and above the grid and
  whole columns left and right of it, each line's sum its marginal density (the conditional
  Gaussian along a whole line sums to 1, up to aliasing), less the corners both count. It is
  used where it has fewer terms than the window's grid nodes and where
  c_i >= :data:`COMPLEMENT_MIN_FREE` (the subtraction then loses at most 3 digits);
- **direct**: the sum over W_i ∩ grid of ``φ Q``, as the whole-grid sum restricted to W_i.

Either differs from the whole-grid sum of :func:`planners.brfsn.truncated_moments` by at most
the mass outside W_i, ``4 Φ(-s)`` in c_i (tests/test_windowed.py checks the bound on forests
and smooth maps). The cost is the window's nodes (direct) or its rows' blocked nodes and a
few lines (complement) instead of the grid's: on Forest-II's 60,000-node grid a fitted
component costs a few thousand terms. :func:`window_log_normalizers` makes the complement's
normalisers of many components at once (a plan's, over a run of time indices).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from planners.occupancy import Quadrature

__all__ = [
    "ALIAS_CELLS",
    "COMPLEMENT_MIN_FREE",
    "WINDOW_SIGMAS",
    "window_log_normalizers",
    "window_moments",
]

#: The window's half-width in marginal standard deviations: 4 Φ(-6) = 3.9e-9 of the mass lies
#: outside it.
WINDOW_SIGMAS = 6.0
#: The complement sum needs the smallest standard deviation at least this many grid cells
#: (the lattice sum's aliasing terms, ``exp(-2π² (σ/h)²)``, are then below 1e-19).
ALIAS_CELLS = 1.5
#: The complement sum is used only where at least this share of the mass is free.
COMPLEMENT_MIN_FREE = 1e-3

_LOG_2PI = math.log(2.0 * math.pi)
_BLOCK_VALUES = 1 << 18  # component x node values summed at once


class _Grid(NamedTuple):
    xs: np.ndarray  # (nx,) node x
    ys: np.ndarray  # (ny,) node y
    dx: float
    dy: float
    cell_area: float
    log_q: np.ndarray  # (ny, nx), -inf where Q = 0
    binary: bool
    blocked: np.ndarray  # (B, 2) node coordinates where Q = 0, row by row
    row_start: np.ndarray  # (ny + 1,) blocked[row_start[i]:row_start[i + 1]] is row i's


def _build(quadrature: Quadrature) -> _Grid:
    ny, nx = quadrature.shape
    points = quadrature.points.reshape(ny, nx, 2)
    xs, ys = points[0, :, 0].copy(), points[:, 0, 1].copy()
    q = quadrature.free.reshape(ny, nx)
    with np.errstate(divide="ignore"):
        log_q = np.log(q)
    binary = bool(np.all((q == 0.0) | (q == 1.0)))
    rows, cols = np.nonzero(q == 0.0)  # row-major: sorted by row
    blocked = np.column_stack([xs[cols], ys[rows]])
    row_start = np.searchsorted(rows, np.arange(ny + 1))
    dx, dy = quadrature.spacing
    return _Grid(xs, ys, dx, dy, quadrature.cell_area, log_q, binary, blocked, row_start)


def _grid(quadrature: Quadrature) -> _Grid:
    """The grid's axes, log Q image and blocked nodes, kept with the grid."""
    return quadrature.derived("windowed.grid", _build)


def window_moments(
    quadrature: Quadrature,
    means: np.ndarray,
    prec_chol: np.ndarray,
    *,
    sigmas: float = WINDOW_SIGMAS,
    moments: bool = True,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Log normaliser, truncated mean and scatter about μ of each component, by windows.

    The quantities of :func:`planners.brfsn.truncated_moments`: ``log c_i`` with
    ``c_i = Σ_m φ_i(ξ_m) Q(ξ_m) ΔA``, ``E_fi[X]`` and ``E_fi[(X - μ_i)(X - μ_i)^T]``, each
    summed over component i's window only (see the module docstring): within ``4 Φ(-s)`` of
    the whole-grid values in c_i.

    Parameters
    ----------
    quadrature : Quadrature
    means : ndarray, shape (K, 2)
    prec_chol : ndarray, shape (K, 2, 2)
        Lower-triangular L_i with Σ_i^-1 = L_i L_i^T.
    sigmas : float, > 0
        s, the window's half-width in marginal standard deviations.
    moments : bool
        Also return the mean and scatter (else None, None).

    Returns
    -------
    log_c : ndarray, shape (K,)
        -inf for a component with no free node in its window.
    mean : ndarray, shape (K, 2), or None
    scatter : ndarray, shape (K, 2, 2), or None
    """
    g = _grid(quadrature)
    means = np.asarray(means, dtype=np.float64)
    L = np.asarray(prec_chol, dtype=np.float64)
    K = means.shape[0]
    P = L @ np.swapaxes(L, 1, 2)  # precisions
    det_l = np.abs(L[:, 0, 0] * L[:, 1, 1])
    cov = np.empty_like(P)  # Σ = P^-1 in closed form
    cov[:, 0, 0], cov[:, 1, 1] = P[:, 1, 1], P[:, 0, 0]
    cov[:, 0, 1] = cov[:, 1, 0] = -P[:, 0, 1]
    cov /= (det_l**2)[:, None, None]
    lam_min = 0.5 * (cov[:, 0, 0] + cov[:, 1, 1]) - np.hypot(
        0.5 * (cov[:, 0, 0] - cov[:, 1, 1]), cov[:, 0, 1]
    )
    aliased = lam_min < (ALIAS_CELLS * max(g.dx, g.dy)) ** 2
    log_norm = np.log(det_l) - _LOG_2PI + math.log(g.cell_area)  # log(ΔA |L| / 2π)
    log_c = np.empty(K)
    mean = np.empty((K, 2)) if moments else None
    scatter = np.empty((K, 2, 2)) if moments else None
    nx, ny = g.xs.size, g.ys.size
    for k in range(K):
        mx, my = means[k]
        hx, hy = sigmas * math.sqrt(cov[k, 0, 0]), sigmas * math.sqrt(cov[k, 1, 1])
        J = _index_range(mx - hx, mx + hx, g.xs[0], g.dx)  # the window's lattice columns
        I = _index_range(my - hy, my + hy, g.ys[0], g.dy)  # and rows, unclipped
        j = (min(max(J[0], 0), nx), min(max(J[1], 0), nx))
        i = (min(max(I[0], 0), ny), min(max(I[1], 0), ny))
        inside = (j[1] - j[0]) * (i[1] - i[0])
        off_rows = (I[1] - I[0]) - (i[1] - i[0])
        off_cols = (J[1] - J[0]) - (j[1] - j[0])
        # The complement's terms: the band's blocked nodes, the off-grid lines, the corners.
        terms = int(g.row_start[i[1]] - g.row_start[i[0]]) + off_rows + off_cols
        terms += off_rows * off_cols
        done = False
        if g.binary and not aliased[k] and 2 * terms < inside:
            done = _complement(g, k, I, J, i, j, means, P, cov, log_norm, log_c, mean, scatter)
        if not done:
            _direct(g, k, i, j, means, P, cov, log_norm, log_c, mean, scatter)
    return log_c, mean, scatter


def window_log_normalizers(
    quadrature: Quadrature,
    means: np.ndarray,
    prec_chol: np.ndarray,
    *,
    sigmas: float = WINDOW_SIGMAS,
) -> np.ndarray:
    """:func:`window_moments`'s ``log c_i`` alone, many components summed at once.

    The complement's sums (see the module docstring) of every component whose window crosses
    at most one pair of the grid's edges are made together, over the blocked nodes of the
    rows any of their windows covers and over the off-grid lattice lines; the others (and
    any with too little free mass) go through :func:`window_moments`. Within ``4 Φ(-s)`` of
    the whole grid's c_i, as :func:`window_moments` (the same terms, and blocked nodes
    farther out that add at most rounding). For many components of a plan at once (the
    pull field's normalisers at a run of time indices).

    Parameters
    ----------
    quadrature : Quadrature
    means : ndarray, shape (K, 2)
    prec_chol : ndarray, shape (K, 2, 2)
    sigmas : float

    Returns
    -------
    ndarray, shape (K,)
    """
    g = _grid(quadrature)
    means = np.asarray(means, dtype=np.float64)
    L = np.asarray(prec_chol, dtype=np.float64)
    P = L @ np.swapaxes(L, 1, 2)
    det_l = np.abs(L[:, 0, 0] * L[:, 1, 1])
    var_x, var_y = P[:, 1, 1] / det_l**2, P[:, 0, 0] / det_l**2
    cov_xy = -P[:, 0, 1] / det_l**2
    lam_min = 0.5 * (var_x + var_y) - np.hypot(0.5 * (var_x - var_y), cov_xy)
    aliased = lam_min < (ALIAS_CELLS * max(g.dx, g.dy)) ** 2
    log_norm = np.log(det_l) - _LOG_2PI + math.log(g.cell_area)
    nx, ny = g.xs.size, g.ys.size

    def lattice(centre, half, first, step, n):
        lo = np.ceil((centre - half - first) / step - 1e-9).astype(np.int64)
        hi = np.maximum(lo, np.floor((centre + half - first) / step + 1e-9).astype(np.int64) + 1)
        return lo, hi, np.clip(lo, 0, n), np.clip(hi, 0, n)

    J0, J1, j0, j1 = lattice(means[:, 0], sigmas * np.sqrt(var_x), g.xs[0], g.dx, nx)
    I0, I1, i0, i1 = lattice(means[:, 1], sigmas * np.sqrt(var_y), g.ys[0], g.dy, ny)
    off_rows, off_cols = (i0 - I0) + (I1 - i1), (j0 - J0) + (J1 - j1)
    terms = g.row_start[i1] - g.row_start[i0] + off_rows + off_cols
    fast = g.binary & ~aliased & (2 * terms < (j1 - j0) * (i1 - i0))
    fast &= (off_rows == 0) | (off_cols == 0)  # no corner counted twice
    log_c = np.empty(means.shape[0])
    idx = np.flatnonzero(fast)
    slow = np.flatnonzero(~fast)
    if idx.size:
        mu, p = means[idx], P[idx]
        lost = np.zeros(idx.size)
        band = g.blocked[g.row_start[i0[idx].min()] : g.row_start[i1[idx].max()]]
        step = max(1, _BLOCK_VALUES // max(band.shape[0], 1))
        for s in range(0, idx.size, step):
            part = slice(s, s + step)
            u = band[None, :, 0] - mu[part, 0, None]
            v = band[None, :, 1] - mu[part, 1, None]
            q = u * (p[part, 0, 0, None] * u + 2.0 * p[part, 0, 1, None] * v)
            q += p[part, 1, 1, None] * v * v
            q *= -0.5
            q += log_norm[idx[part], None]
            lost[part] += np.exp(q, out=q).sum(axis=1)
        # Whole lattice lines off the grid: rows below and above, columns left and right
        # (each line's sum its marginal density, as in _lattice_lines).
        for (n_lo, n_hi, edge_lo, edge_hi), first, cell, var, centre in (
            ((i0 - I0, I1 - i1, i0, i1), g.ys[0], g.dy, var_y[idx], mu[:, 1]),
            ((j0 - J0, J1 - j1, j0, j1), g.xs[0], g.dx, var_x[idx], mu[:, 0]),
        ):
            for count, lines in (
                (n_lo[idx], lambda r, e=edge_lo[idx]: e[:, None] - 1 - r[None, :]),
                (n_hi[idx], lambda r, e=edge_hi[idx]: e[:, None] + r[None, :]),
            ):
                if not count.any():
                    continue
                r = np.arange(int(count.max()))
                d = first + lines(r) * cell - centre[:, None]
                w = np.exp(-0.5 * d * d / var[:, None])
                w *= (cell / np.sqrt(2.0 * np.pi * var))[:, None]
                lost += np.where(r[None, :] < count[:, None], w, 0.0).sum(axis=1)
        c = 1.0 - lost
        ok = c >= COMPLEMENT_MIN_FREE
        log_c[idx[ok]] = np.log(c[ok])
        slow = np.sort(np.concatenate([slow, idx[~ok]]))
    if slow.size:
        log_c[slow] = window_moments(
            quadrature, means[slow], L[slow], sigmas=sigmas, moments=False
        )[0]
    return log_c


def _index_range(lo: float, hi: float, first: float, step: float) -> tuple[int, int]:
    """Lattice indices [i0, i1) of the nodes ``first + i step`` in [lo, hi] (any sign)."""
    i0 = math.ceil((lo - first) / step - 1e-9)
    return i0, max(i0, math.floor((hi - first) / step + 1e-9) + 1)


def _sums(e: np.ndarray, dxs: np.ndarray, dys: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Σ e, Σ e (dx, dy) and Σ e (dx, dy)(dx, dy)^T of an image e (rows dys, columns dxs)."""
    col, row = e.sum(axis=0), e.sum(axis=1)
    sxy = float(dys @ (e @ dxs))
    s2 = np.array([[col @ dxs**2, sxy], [sxy, row @ dys**2]])
    return float(col.sum()), np.array([col @ dxs, row @ dys]), s2


def _exponent(p: np.ndarray, dxs: np.ndarray, dys: np.ndarray) -> np.ndarray:
    """``-(ξ - μ)^T P (ξ - μ) / 2`` on the image of offsets dxs (columns) and dys (rows)."""
    a = np.multiply.outer(-p[0, 1] * dys, dxs)
    a += -0.5 * p[0, 0] * dxs**2
    a += (-0.5 * p[1, 1] * dys**2)[:, None]
    return a


def _complement(g, k, I, J, i, j, means, P, cov, log_norm, log_c, mean, scatter) -> bool:
    """Component k as 1 - (its window's blocked nodes and lattice nodes off the grid).

    False (nothing set) where less than :data:`COMPLEMENT_MIN_FREE` of it is free.
    """
    p, mu, C = P[k], means[k], cov[k]
    band = slice(g.row_start[i[0]], g.row_start[i[1]])
    u, v = g.blocked[band, 0] - mu[0], g.blocked[band, 1] - mu[1]
    e = np.exp(log_norm[k] - 0.5 * (u * (p[0, 0] * u + 2.0 * p[0, 1] * v) + p[1, 1] * v * v))
    eu, ev = e * u, e * v
    s0 = float(e.sum())
    s1 = np.array([eu.sum(), ev.sum()])
    s2 = np.array([[eu @ u, eu @ v], [eu @ v, ev @ v]])
    # The lattice off the grid: whole lattice rows below and above it, whole lattice columns
    # left and right of it (each a 1-D sum, exact up to aliasing), less the corners that
    # both count (2-D sums).
    rows = np.concatenate([np.arange(I[0], i[0]), np.arange(i[1], I[1])])
    cols = np.concatenate([np.arange(J[0], j[0]), np.arange(j[1], J[1])])
    for axis, idx in ((1, rows), (0, cols)):
        if idx.size:
            t0, t1, t2 = _lattice_lines(g, axis, idx, mu, C)
            s0, s1, s2 = s0 + t0, s1 + t1, s2 + t2
    for r0, r1 in ((I[0], i[0]), (i[1], I[1])):
        for c0, c1 in ((J[0], j[0]), (j[1], J[1])):
            if r1 > r0 and c1 > c0:
                dxs = g.xs[0] + np.arange(c0, c1) * g.dx - mu[0]
                dys = g.ys[0] + np.arange(r0, r1) * g.dy - mu[1]
                a = _exponent(p, dxs, dys)
                a += log_norm[k]
                t0, t1, t2 = _sums(np.exp(a, out=a), dxs, dys)
                s0, s1, s2 = s0 - t0, s1 - t1, s2 - t2
    c = 1.0 - s0
    if not c >= COMPLEMENT_MIN_FREE:
        return False
    log_c[k] = math.log(c)
    if mean is not None:
        mean[k] = mu - s1 / c
        scatter[k] = (C - s2) / c
    return True


def _lattice_lines(g, axis: int, idx: np.ndarray, mu: np.ndarray, C: np.ndarray):
    """Σ φ ΔA and its first and second moments about μ over whole lattice lines.

    ``axis=1``: the rows ``y = ys[0] + idx dy``, every lattice column; ``axis=0``: the columns
    ``x = xs[0] + idx dx``, every lattice row. Along a whole line the lattice sum of the
    conditional Gaussian (standard deviation at least :data:`ALIAS_CELLS` cells) is 1, its
    mean and second moment the conditional's, up to aliasing: what is left is a 1-D sum of
    the line's marginal density.
    """
    o = 1 - axis  # the coordinate along the line
    step = g.dy if axis == 1 else g.dx
    first = g.ys[0] if axis == 1 else g.xs[0]
    d = first + idx * step - mu[axis]  # offsets of the lines across them
    var = C[axis, axis]
    b = C[o, axis] / var  # the conditional mean's slope
    s2c = C[o, o] - b * C[o, axis]  # the conditional variance
    w = np.exp(-0.5 * d * d / var) * (step / math.sqrt(2.0 * math.pi * var))
    t0 = float(w.sum())
    wd, wdd = float(w @ d), float(w @ (d * d))
    t1 = np.empty(2)
    t1[axis], t1[o] = wd, b * wd
    t2 = np.empty((2, 2))
    t2[axis, axis] = wdd
    t2[o, axis] = t2[axis, o] = b * wdd
    t2[o, o] = s2c * t0 + b * b * wdd
    return t0, t1, t2


def _direct(g, k, i, j, means, P, cov, log_norm, log_c, mean, scatter) -> None:
    """Component k by the sum of φ Q over its window's nodes on the grid."""
    dxs = g.xs[j[0] : j[1]] - means[k, 0]
    dys = g.ys[i[0] : i[1]] - means[k, 1]
    a = _exponent(P[k], dxs, dys)
    a += g.log_q[i[0] : i[1], j[0] : j[1]]
    top = float(a.max()) if a.size else -math.inf
    if not math.isfinite(top):
        log_c[k] = -math.inf
        if mean is not None:
            mean[k], scatter[k] = means[k], cov[k]
        return
    a -= top
    total, s1, s2 = _sums(np.exp(a, out=a), dxs, dys)
    log_c[k] = math.log(total) + top + log_norm[k]
    if mean is not None:
        mean[k] = means[k] + s1 / total
        scatter[k] = s2 / total
