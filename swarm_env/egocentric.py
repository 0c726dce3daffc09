"""forest_v1's egocentric observation: what an agent sees, with no absolute position in it.

Beside :class:`swarm_env.absolute.AbsoluteObservation` (forest_v0's observation, which holds
the agent's position), :class:`EgocentricObservation` builds every agent's observation from
offsets, velocities and distances only, each scaled to a documented range, so that a policy
cannot memorise a layout by where things are. The table of its columns is in
:class:`~swarm_env.forest_env_v1.ForestEnvV1`'s docstring.

Two readings recur:

- a vector clipped to a range ``R`` reads ``r / max(|r|, R)``: the vector in units of R
  while ``|r| < R``, and the unit vector towards it from R on. A length of 1 therefore
  means "nothing nearer than R in this slot";
- a slot with nothing in it (a forest with fewer trees than slots, a swarm with fewer other
  agents) reads as a thing at the range in the direction of the farthest present one (a
  unit vector), or ``(1, 0)`` when there is none at all.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

from planners import numerics
from planners.validation import check_array
from swarm_env.sensing import Sensed, TreeIndex

__all__ = [
    "OFFSET_SIGMAS",
    "SENSING_RANGE",
    "VELOCITY_LIMIT",
    "EgocentricObservation",
    "PlannedComponents",
    "clip_to_range",
    "egocentric_observations",
]

#: Range (m) of the tree, neighbour and wall readings: farther reads as at the range.
SENSING_RANGE = 2.0
#: Mahalanobis length at which the offset to the responsible component saturates.
OFFSET_SIGMAS = 5.0
#: The velocity reads ``v / max_speed`` clipped to ±VELOCITY_LIMIT (collisions can push an
#: agent faster than its top speed).
VELOCITY_LIMIT = 2.0
#: Number of observation columns besides the tree and neighbour slots.
_FIXED_COLUMNS = 2 + 2 + 2 + 2 + 4 + 1


def clip_to_range(r: np.ndarray, limit: float) -> np.ndarray:
    """``r / max(|r|, limit)`` over the last axis: length below 1 inside the range, 1 beyond.

    Parameters
    ----------
    r : ndarray, shape (..., 2)
    limit : float, > 0

    Returns
    -------
    ndarray, shape (..., 2)
    """
    length = np.sqrt(np.sum(r * r, axis=-1, keepdims=True))
    return r / np.maximum(length, limit)


def _fill_absent(slots: np.ndarray, present: int) -> None:
    """Give the slots ``present:`` of (n, k, 2) readings the documented "nothing" reading."""
    k = slots.shape[1]
    if present >= k:
        return
    if present == 0:
        slots[:, :, 0] = 1.0
        slots[:, :, 1] = 0.0
        return
    last = slots[:, present - 1, :]
    length = np.sqrt(np.sum(last * last, axis=1))
    unit = np.where(
        length[:, None] > 0.0, last / np.maximum(length, 1e-300)[:, None], np.array([1.0, 0.0])
    )
    slots[:, present:, :] = unit[:, None, :]


def _inverse_sqrt(covariances: np.ndarray) -> np.ndarray:
    """The symmetric Σ^{-1/2} of each covariance, shape (K, 2, 2)."""
    values, vectors = np.linalg.eigh(covariances)
    return np.einsum("kij,kj,klj->kil", vectors, 1.0 / np.sqrt(values), vectors)


@dataclass(frozen=True, eq=False)
class PlannedComponents:
    """The components of the planned density at one time, as the observation reads them.

    Parameters
    ----------
    means : ndarray, shape (K, 2)
        μ_i, metres.
    inverse_sqrt : ndarray, shape (K, 2, 2)
        The symmetric Σ_i^{-1/2}: ``Σ_i^{-1/2} (μ_i - x)`` is the offset in the component's
        units (its length is the Mahalanobis distance).
    mean_velocities : ndarray, shape (K, 2)
        dμ_i/dt, m/s (zero once the plan has ended, and for a goal).
    precisions_cholesky : ndarray, shape (K, 2, 2)
        Lower-triangular L_i with Σ_i^-1 = L_i L_i^T.
    log_mix : ndarray, shape (K,)
        ``log ω_i - log c_i`` (weights over normalisers): the responsibilities are
        ``γ_i(x) ∝ exp(log φ(x | μ_i, Σ_i) + log_mix_i)``.
    """

    means: np.ndarray
    inverse_sqrt: np.ndarray
    mean_velocities: np.ndarray
    precisions_cholesky: np.ndarray
    log_mix: np.ndarray

    @classmethod
    def from_parameters(
        cls,
        weights: np.ndarray,
        means: np.ndarray,
        covariances: np.ndarray,
        log_normalizers: np.ndarray,
        mean_velocities: np.ndarray | None = None,
    ) -> PlannedComponents:
        """From weights (K,), means (K, 2), covariances (K, 2, 2), log c (K,), dμ/dt (K, 2).

        ``mean_velocities=None`` reads as zero.
        """
        weights = check_array(weights, "weights").reshape(-1)
        k = weights.shape[0]
        means = check_array(means, "means", shape=(k, 2))
        covariances = check_array(covariances, "covariances", shape=(k, 2, 2))
        log_c = np.asarray(log_normalizers, dtype=np.float64).reshape(k)
        if mean_velocities is None:
            mean_velocities = np.zeros((k, 2))
        mean_velocities = check_array(mean_velocities, "mean_velocities", shape=(k, 2))
        with np.errstate(divide="ignore"):
            log_mix = np.log(weights) - log_c
        return cls(
            means,
            _inverse_sqrt(covariances),
            mean_velocities,
            numerics.precision_cholesky(covariances),
            log_mix,
        )

    def responsible(self, X: np.ndarray) -> np.ndarray:
        """Each point's component of largest responsibility γ_i(x), shape (n,) of int.

        On a tie the lower index; one component: all 0.
        """
        if self.means.shape[0] == 1:
            return np.zeros(X.shape[0], dtype=np.intp)
        joint = numerics.log_gaussian(X, self.means, self.precisions_cholesky) + self.log_mix
        return np.argmax(joint, axis=1)


@dataclass(frozen=True)
class EgocentricObservation:
    """forest_v1's observation (a :class:`~swarm_env.seam.Observation`): offsets only.

    Its length, ``13 + 2 n_tree_obs + 2 n_neighbour_obs``, depends on the env's
    ``n_tree_obs`` and ``n_neighbour_obs`` only, not on the forest or the swarm's size. The
    table of its columns is in :class:`~swarm_env.forest_env_v1.ForestEnvV1`'s docstring.
    It reads the env's ``velocities``, ``positions``, ``components()`` (the planned density
    now, the goal's without a reference), ``reference_pull()``, ``sensing()``,
    ``plan_progress()``, ``trees`` and ``forest.bounds``.
    """

    def slots(self, env: Any) -> tuple[int, int]:
        """The tree-surface and neighbour slots: ``n_tree_obs``, ``n_neighbour_obs``."""
        return env.config.n_tree_obs, env.config.n_neighbour_obs

    def space(self, env: Any) -> gymnasium.spaces.Box:
        """``Box(low, high, (13 + 2 k_t + 2 k_n,), float32)``."""
        low, high = _egocentric_bounds(*self.slots(env))
        return gymnasium.spaces.Box(low.copy(), high.copy(), dtype=np.float32)

    def __call__(self, env: Any, events: Any = None) -> np.ndarray:
        """Observations, shape (n, 13 + 2 k_t + 2 k_n), float32, clipped to the space."""
        k_trees, k_neighbours = self.slots(env)
        low, high = _egocentric_bounds(k_trees, k_neighbours)  # its own, also when wrapped
        return egocentric_observations(
            env.positions,
            env.velocities,
            max_speed=env.config.max_speed,
            k_trees=k_trees,
            k_neighbours=k_neighbours,
            trees=env.trees,
            bounds=env.forest.bounds,
            components=env.components(),
            pull=env.reference_pull(),
            progress=env.plan_progress(),
            sensed=env.sensing(),
            low=low,
            high=high,
        )


@functools.lru_cache(maxsize=64)
def _egocentric_bounds(k_trees: int, k_neighbours: int) -> tuple[np.ndarray, np.ndarray]:
    """The space's low and high, float32, for k_t tree and k_n neighbour slots (read only)."""
    slots = 2 * (k_trees + k_neighbours)
    v = VELOCITY_LIMIT
    low = [-v, -v] + [-1.0] * 6 + [-1.0] * slots + [0.0] * 4 + [0.0]
    high = [v, v] + [1.0] * 6 + [1.0] * slots + [1.0] * 4 + [1.0]
    low, high = np.array(low, dtype=np.float32), np.array(high, dtype=np.float32)
    low.flags.writeable = high.flags.writeable = False
    return low, high


def egocentric_observations(
    positions: np.ndarray,
    velocities: np.ndarray,
    *,
    max_speed: float,
    k_trees: int,
    k_neighbours: int,
    trees: TreeIndex,
    bounds: np.ndarray,
    components: PlannedComponents,
    pull: np.ndarray | None,
    progress: float,
    sensed: Sensed,
    low: np.ndarray,
    high: np.ndarray,
) -> np.ndarray:
    """Every agent's egocentric observation, shape (n, 13 + 2 k_trees + 2 k_neighbours).

    Parameters
    ----------
    positions, velocities : ndarray, shape (n, 2)
    max_speed : float
        Velocities and planned velocities read in units of it.
    k_trees, k_neighbours : int
        The slots (those beyond the trees / other agents present read as absent).
    trees : TreeIndex
        The forest's trees.
    bounds : array-like, shape (2, 2)
        The walled workspace ((x_min, y_min), (x_max, y_max)).
    components : PlannedComponents
        The planned density now (the goal without a reference); each agent reads its
        component of largest responsibility.
    pull : ndarray, shape (n, 2), or None
        The reference pull (zero without a reference).
    progress : float
        Plan progress in [0, 1].
    sensed : Sensed
        :func:`~swarm_env.sensing.sense` at ``positions`` with ``trees``, at least
        ``trees.k`` trees and ``k_neighbours`` (1 if 0) neighbours.
    low, high : ndarray, float32
        The space's bounds, which the observations are clipped to.

    Returns
    -------
    ndarray, float32
    """
    P = positions
    n = P.shape[0]
    R = SENSING_RANGE
    out = np.zeros((n, _FIXED_COLUMNS + 2 * (k_trees + k_neighbours)))
    out[:, 0:2] = velocities / max_speed
    responsible = components.responsible(P)
    z = np.einsum(
        "nij,nj->ni",
        components.inverse_sqrt[responsible],
        components.means[responsible] - P,
    )
    out[:, 2:4] = clip_to_range(z, OFFSET_SIGMAS)
    if pull is not None:
        out[:, 4:6] = pull
    out[:, 6:8] = components.mean_velocities[responsible] / max_speed
    col = 8

    k = k_trees
    present = min(k, trees.k)
    slots = np.zeros((n, k, 2))
    if present:  # nearest first
        slots[:, :present] = clip_to_range(sensed.tree_offsets(present), R)
    _fill_absent(slots, present)
    out[:, col : col + 2 * k] = slots.reshape(n, 2 * k)
    col += 2 * k

    k = k_neighbours
    present = min(k, n - 1)
    slots = np.zeros((n, k, 2))
    if n > 1 and present:
        idx = sensed.neighbour_index[:, :present]
        slots[:, :present] = clip_to_range(P[idx] - P[:, None, :], R)
    _fill_absent(slots, present)
    out[:, col : col + 2 * k] = slots.reshape(n, 2 * k)
    col += 2 * k

    (x0, y0), (x1, y1) = np.asarray(bounds, dtype=np.float64)
    walls = np.stack([P[:, 0] - x0, x1 - P[:, 0], P[:, 1] - y0, y1 - P[:, 1]], axis=1)
    out[:, col : col + 4] = np.clip(walls, 0.0, R) / R
    out[:, col + 4] = progress
    obs = out.astype(np.float32)
    np.clip(obs, low, high, out=obs)
    return obs
