"""The re-plan's spread floor: a fitted mixture no denser than its agents can pack.

A fit is as tight as the swarm is, and planning from a swarm packed against a gap keeps it
packed: :mod:`swarm_env.replanning` plans from the fit with each component's peak agent
density held under a cap (:func:`spread_floor`), the packing's (:data:`PACKING_FRACTION`)
and the plan in force's. Widening a component keeps its axes and grows its minor one first:
a swarm strung out in a line through a gap is floored to a band of the same length, not to a
longer line whose plan would first pull its ends outwards (BENCHMARKS.md).
"""

from __future__ import annotations

import numpy as np

from planners.validation import check_float

__all__ = ["PACKING_FRACTION", "peak_density", "spread_floor"]

#: The packing fraction of the spread floor: a component's peak agent density
#: ``ω_i n / (2π sqrt(det Σ_i))`` is held at most ``η / (π r²)``, every agent a disc of
#: radius ``r / sqrt(η)`` (twice its own at η = 1/4) to itself where the swarm is densest.
PACKING_FRACTION = 0.25


def peak_density(weights: np.ndarray, covariances: np.ndarray, n: float) -> np.ndarray:
    """Agents per m² at each component's centre, ``ω_i n / (2π sqrt(det Σ_i))``, shape (K,).

    A singular covariance (det Σ_i <= 0 up to rounding) has an infinite peak.
    """
    det = np.maximum(np.linalg.det(np.asarray(covariances, dtype=np.float64)), 0.0)
    with np.errstate(divide="ignore"):
        return np.asarray(weights, dtype=np.float64) * n / (2.0 * np.pi * np.sqrt(det))


def spread_floor(weights: np.ndarray, covariances: np.ndarray, n: float, cap: float) -> np.ndarray:
    """The covariances widened so that no component's peak density exceeds ``cap``.

    Component i of a mixture of n agents holds ``ω_i n`` of them with peak density
    :func:`peak_density` ρ_i. Where ρ_i > cap, sqrt(det Σ_i) must become
    ``t_i = ω_i n / (2π cap)`` (its peak density is then cap), its axes kept: with
    eigenvalues ``λ_1 >= λ_2``, the minor one grows first, to ``min(λ_1, t_i² / λ_1)``, and
    only a component made round grows along both, to ``t_i`` each. The others are returned as
    they are (a copy).

    Parameters
    ----------
    weights : ndarray, shape (K,)
        The components' weights ω_i.
    covariances : ndarray, shape (K, 2, 2)
        Their covariances Σ_i, symmetric positive semi-definite (m²).
    n : float
        Agents the mixture stands for.
    cap : float, > 0
        Agents per m².

    Returns
    -------
    ndarray, shape (K, 2, 2)

    Raises
    ------
    ValueError
        If ``cap`` is not a positive finite number.
    """
    cap = check_float(cap, "cap", low=0.0, low_open=True)
    covariances = np.array(covariances, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    over = peak_density(weights, covariances, n) > cap  # a singular one's is infinite
    if not over.any():
        return covariances
    lam, vec = np.linalg.eigh(covariances[over])  # ascending: lam[:, 1] is the major axis
    major = np.maximum(lam[:, 1], 0.0)
    t = weights[over] * n / (2.0 * np.pi * cap)  # the floored sqrt(det Σ)
    round_ = major <= t  # widening the minor axis to the major one is not enough
    new_major = np.where(round_, t, major)
    new_minor = np.where(round_, t, t * t / np.where(round_, 1.0, major))
    lam = np.stack([new_minor, new_major], axis=1)
    widened = (vec * lam[:, None, :]) @ np.swapaxes(vec, 1, 2)
    widened = 0.5 * (widened + np.swapaxes(widened, 1, 2))
    # one made round is t I exactly (not V t I V^T, off the diagonal by rounding): an
    # axis-aligned component, whose normalisers the env and the controller sum by factors
    widened[round_] = t[round_, None, None] * np.eye(2)
    covariances[over] = widened
    return covariances
