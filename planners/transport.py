"""Gaussian optimal transport: Bures-Wasserstein geodesics and the mixture W2 distance.

For two Gaussians N(μ_0, Σ_0) and N(μ_1, Σ_1) the optimal transport map is x ↦ A (x - μ_0) + μ_1
with

    A = Σ_0^-1/2 (Σ_0^1/2 Σ_1 Σ_0^1/2)^1/2 Σ_0^-1/2,

and the W2 geodesic (displacement interpolation, the paper's Section IV-A with
s = t / (t_f - t_0)) is

    μ(s) = (1 - s) μ_0 + s μ_1,
    Σ(s) = ((1 - s) I + s A) Σ_0 ((1 - s) I + s A),      s ∈ [0, 1],

along which W2(N(s), N(0)) = s W2(N(1), N(0)). Between Gaussian mixtures we use the
GMM-OT distance of Delon & Desolneux (2020): the discrete OT between components with
squared Bures-Wasserstein costs (POT's ``ot.gmm``), whose plan pairs the components.

POT is imported inside the functions that use it: it loads torch when torch is installed,
which takes seconds, and ``import planners`` should not.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "bures_map",
    "gaussian_geodesic",
    "mixture_distance",
    "mixture_distances",
    "mixture_transport_plan",
]


def _sqrtm_spd(C: np.ndarray) -> np.ndarray:
    """Symmetric square roots of a stack of SPD matrices, shape (..., d, d), by eigh."""
    vals, vecs = np.linalg.eigh(C)
    vals = np.sqrt(np.maximum(vals, 0.0))
    return (vecs * vals[..., None, :]) @ np.swapaxes(vecs, -1, -2)


def bures_map(C0: np.ndarray, C1: np.ndarray) -> np.ndarray:
    """The linear part A of the optimal transport map from N(·, Σ_0) to N(·, Σ_1).

    Parameters
    ----------
    C0, C1 : ndarray, shape (..., d, d)
        Positive-definite covariances.

    Returns
    -------
    ndarray, shape (..., d, d)
        ``A = Σ_0^-1/2 (Σ_0^1/2 Σ_1 Σ_0^1/2)^1/2 Σ_0^-1/2``, symmetric positive definite, with
        ``A Σ_0 A = Σ_1``.
    """
    r0 = _sqrtm_spd(C0)
    r0_inv = np.linalg.inv(r0)
    middle = r0 @ C1 @ r0
    middle = 0.5 * (middle + np.swapaxes(middle, -1, -2))
    A = r0_inv @ _sqrtm_spd(middle) @ r0_inv
    return 0.5 * (A + np.swapaxes(A, -1, -2))


def gaussian_geodesic(
    means0: np.ndarray,
    covariances0: np.ndarray,
    means1: np.ndarray,
    covariances1: np.ndarray,
    s: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Points on the Bures-Wasserstein geodesics between pairs of Gaussians.

    The paper's displacement interpolation (Section IV-A).

    Parameters
    ----------
    means0, means1 : ndarray, shape (K, d)
    covariances0, covariances1 : ndarray, shape (K, d, d)
        Component k goes from (means0[k], covariances0[k]) to (means1[k], covariances1[k]).
    s : ndarray, shape (S,)
        Interpolation parameters in [0, 1].

    Returns
    -------
    means : ndarray, shape (S, K, d)
    covariances : ndarray, shape (S, K, d, d)
    """
    s = np.asarray(s, dtype=np.float64).reshape(-1)
    A = bures_map(covariances0, covariances1)  # (K, d, d)
    d = means0.shape[-1]
    eye = np.eye(d)
    means = (1.0 - s)[:, None, None] * means0 + s[:, None, None] * means1
    T = (1.0 - s)[:, None, None, None] * eye + s[:, None, None, None] * A  # (S, K, d, d)
    covs = T @ covariances0 @ T
    covs = 0.5 * (covs + np.swapaxes(covs, -1, -2))
    # The end points exactly, not up to rounding in A.
    covs[s == 0.0] = covariances0
    covs[s == 1.0] = covariances1
    return means, covs


def mixture_transport_plan(
    weights0: np.ndarray,
    means0: np.ndarray,
    covariances0: np.ndarray,
    weights1: np.ndarray,
    means1: np.ndarray,
    covariances1: np.ndarray,
) -> np.ndarray:
    """The GMM-OT plan between two Gaussian mixtures (POT's ``ot.gmm.gmm_ot_plan``).

    Parameters
    ----------
    weights0 : ndarray, shape (K,)
    means0 : ndarray, shape (K, d)
    covariances0 : ndarray, shape (K, d, d)
    weights1 : ndarray, shape (J,)
    means1 : ndarray, shape (J, d)
    covariances1 : ndarray, shape (J, d, d)

    Returns
    -------
    ndarray, shape (K, J)
        Plan P with row sums weights0 and column sums weights1, minimising
        Σ_kj P_kj W2^2(N_k, N_j).
    """
    from ot.gmm import gmm_ot_plan

    return np.asarray(
        gmm_ot_plan(means0, means1, covariances0, covariances1, weights0, weights1), dtype=float
    )


def mixture_distance(
    weights0: np.ndarray,
    means0: np.ndarray,
    covariances0: np.ndarray,
    weights1: np.ndarray,
    means1: np.ndarray,
    covariances1: np.ndarray,
) -> float:
    """The GMM-OT distance MW2 between two Gaussian mixtures, in the units of the means.

    Parameters
    ----------
    weights0 : ndarray, shape (K,)
    means0 : ndarray, shape (K, d)
    covariances0 : ndarray, shape (K, d, d)
    weights1 : ndarray, shape (J,)
    means1 : ndarray, shape (J, d)
    covariances1 : ndarray, shape (J, d, d)

    Returns
    -------
    float
        ``sqrt(min_P Σ_kj P_kj W2^2(N_k, N_j))`` (Delon & Desolneux 2020); for a
        one-component goal ``sqrt(Σ_k w_k W2^2(N_k, N_goal))``.
    """
    from ot.gmm import gmm_ot_loss

    loss = gmm_ot_loss(means0, means1, covariances0, covariances1, weights0, weights1)
    return float(np.sqrt(max(float(loss), 0.0)))


def mixture_distances(
    weights: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    goal_weights: np.ndarray,
    goal_means: np.ndarray,
    goal_covariances: np.ndarray,
) -> np.ndarray:
    """:func:`mixture_distance` from each mixture of a sequence to one goal mixture.

    Parameters
    ----------
    weights : ndarray, shape (T, K)
    means : ndarray, shape (T, K, d)
    covariances : ndarray, shape (T, K, d, d)
    goal_weights : ndarray, shape (J,)
    goal_means : ndarray, shape (J, d)
    goal_covariances : ndarray, shape (J, d, d)

    Returns
    -------
    ndarray, shape (T,)
    """
    from ot.gmm import dist_bures_squared
    from ot.lp import emd2

    T, K, d = means.shape
    cost = dist_bures_squared(
        means.reshape(T * K, d), goal_means, covariances.reshape(T * K, d, d), goal_covariances
    ).reshape(T, K, -1)
    if cost.shape[2] == 1:
        sq = np.sum(weights * cost[:, :, 0], axis=1)
    else:
        sq = np.array([float(emd2(weights[t], goal_weights, cost[t])) for t in range(T)])
    return np.sqrt(np.maximum(sq, 0.0))
