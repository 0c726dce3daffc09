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

__all__ = ["PACKING_FRACTION", "peak_density", "spread_floor"]

#: The packing fraction of the spread floor: a component's peak agent density
#: ``ω_i n / (2π sqrt(det Σ_i))`` is held at most ``η / (π r²)``, every agent a disc of
#: radius ``r / sqrt(η)`` (twice its own at η = 1/4) to itself where the swarm is densest.
PACKING_FRACTION = 0.25


def peak_density(weights: np.ndarray, covariances: np.ndarray, n: float) -> np.ndarray:
    """Agents per m² at each component's centre, ``ω_i n / (2π sqrt(det Σ_i))``, shape (K,)."""
    det = np.linalg.det(np.asarray(covariances, dtype=np.float64))
    return np.asarray(weights, dtype=np.float64) * n / (2.0 * np.pi * np.sqrt(det))


def spread_floor(weights: np.ndarray, covariances: np.ndarray, n: float, cap: float) -> np.ndarray:
    """The covariances widened so that no component's peak density exceeds ``cap``.

    Component i of a mixture of n agents holds ``ω_i n`` of them with peak density
    :func:`peak_density` ρ_i. Where ρ_i > cap, sqrt(det Σ_i) must grow by ``s = ρ_i / cap``
    (its peak density is then cap), its axes kept: with eigenvalues ``λ_1 >= λ_2``, the
    minor one grows first, ``λ_2' = min(λ_1, λ_2 s²)``, and only a component made round
    grows along both, each eigenvalue times ``sqrt(λ_2 s² / λ_2')`` (the determinant is
    ``λ_1 λ_2 s²`` either way). The others are returned as they are.

    Parameters
    ----------
    weights : ndarray, shape (K,)
    covariances : ndarray, shape (K, 2, 2)
    n : float
        Agents the mixture stands for.
    cap : float, > 0
        Agents per m².

    Returns
    -------
    ndarray, shape (K, 2, 2)
    """
    covariances = np.asarray(covariances, dtype=np.float64)
    scale = peak_density(weights, covariances, n) / cap
    over = scale > 1.0
    if not over.any():
        return covariances
    lam, vec = np.linalg.eigh(covariances[over])  # ascending: lam[:, 0] is the minor axis
    s2 = scale[over] ** 2
    minor = np.minimum(lam[:, 1], lam[:, 0] * s2)
    both = lam[:, 0] * s2 / minor  # 1 unless the component was made round
    lam = np.stack([minor * np.sqrt(both), lam[:, 1] * np.sqrt(both)], axis=1)
    out = covariances.copy()
    widened = (vec * lam[:, None, :]) @ np.swapaxes(vec, 1, 2)
    out[over] = 0.5 * (widened + np.swapaxes(widened, 1, 2))
    return out
