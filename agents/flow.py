"""Our additions beyond the paper: the mean flow and the feed-forward of the plan.

The KDE attraction vanishes where the planned density is zero, so agents left behind (behind
a tree, say) would never rejoin, and the attraction only pulls agents after the plan once it
has moved. Two terms, weighted by γ_ni ∝ w_i φ(x_n | μ_i, Σ_i), the responsibility of planned
Gaussian component i for agent n, address this:

- the mean flow pulls an agent that is beyond ``flow_radius`` Mahalanobis units of its
  components back to their ellipses,

      flow_n = -Σ_i γ_ni (x_n - μ_i) max(0, 1 - radius / d_ni),   d_ni = ||x_n - μ_i||_{Σ_i^-1};

- the feed-forward adds the planned components' own velocity,

      ff_n = Σ_i γ_ni dμ_i/dt,

  so that agents move with the plan rather than only being pulled after it.

Set ``flow_gain=0`` and ``feedforward_gain=0`` in :class:`agents.PotentialFieldConfig` for the
paper's controller alone.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from planners import numerics
from planners.validation import check_points

__all__ = ["feedforward", "mean_flow", "responsibilities"]


def responsibilities(positions: Any, weights: Any, means: Any, covariances: Any) -> np.ndarray:
    """γ_ni ∝ w_i φ(x_n | μ_i, Σ_i): which planned Gaussian component each agent follows, (N, K)."""
    X = check_points(positions, "positions")
    mu, L = _components(means, covariances)
    return _responsibilities(X, weights, mu, L)


def _components(means: Any, covariances: Any) -> tuple[np.ndarray, np.ndarray]:
    """Means (K, 2) and precision factors L (K, 2, 2), Σ^-1 = L L^T, factored once.

    A covariance that is not SPD fails in the factorisation, at no extra cost.
    """
    mu = np.asarray(means, dtype=np.float64).reshape(-1, 2)
    cov = np.asarray(covariances, dtype=np.float64).reshape(-1, 2, 2)
    try:
        return mu, numerics.precision_cholesky(cov)
    except np.linalg.LinAlgError as exc:
        raise ValueError(f"covariances must be positive definite; got {cov.tolist()}") from exc


def _responsibilities(X: np.ndarray, weights: Any, mu: np.ndarray, L: np.ndarray) -> np.ndarray:
    """:func:`responsibilities` from checked points, means and precision factors L."""
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    joint = numerics.log_gaussian(X, mu, L) + np.log(np.maximum(w, 1e-300))[None, :]
    return numerics.responsibilities(joint)[1]


def mean_flow(
    positions: Any,
    weights: Any,
    means: Any,
    covariances: Any,
    radius: float,
) -> np.ndarray:
    """A pull toward the responsible planned component, zero inside its ``radius`` ellipse.

    With γ_ni the responsibility of Gaussian component i for agent n (weights w_i, means
    μ_i, covariances Σ_i of the planned mixture) and d_ni = ||x_n - μ_i||_{Σ_i^-1} the
    Mahalanobis distance, the flow is

        v_n = -Σ_i γ_ni (x_n - μ_i) max(0, 1 - radius / d_ni),

    which moves an agent straight to the boundary of the ellipse d = radius and is zero
    inside. This term is not in the paper.

    Returns
    -------
    ndarray, shape (N, 2)
        A displacement in metres; multiplied by ``flow_gain`` (1/s) it is a velocity.
    """
    X = check_points(positions, "positions")
    mu, L = _components(means, covariances)  # once, for the responsibilities and distances
    return _mean_flow(X, _responsibilities(X, weights, mu, L), mu, L, radius)


def _mean_flow(
    X: np.ndarray, gamma: np.ndarray, mu: np.ndarray, L: np.ndarray, radius: float
) -> np.ndarray:
    """:func:`mean_flow` from checked points, responsibilities (N, K), means and factors."""
    diff = X[:, None, :] - mu[None, :, :]
    d = np.sqrt(numerics.squared_mahalanobis(X, mu, L))
    scale = np.maximum(0.0, 1.0 - radius / np.maximum(d, 1e-12))
    return -np.einsum("nk,nkd->nd", gamma * scale, diff)


def feedforward(
    positions: Any,
    weights: Any,
    means: Any,
    covariances: Any,
    mean_velocities: Any,
) -> np.ndarray:
    """The planned components' own velocity at each agent, ff_n = Σ_i γ_ni dμ_i/dt.

    Parameters
    ----------
    positions : array-like, shape (N, 2)
    weights : array-like, shape (K,)
    means : array-like, shape (K, 2)
    covariances : array-like, shape (K, 2, 2)
    mean_velocities : array-like, shape (K, 2)
        dμ_i/dt of the plan now, m/s.

    Returns
    -------
    ndarray, shape (N, 2)
        A velocity in m/s; multiplied by ``feedforward_gain`` it enters the command.
    """
    gamma = responsibilities(positions, weights, means, covariances)
    return gamma @ mean_velocities
