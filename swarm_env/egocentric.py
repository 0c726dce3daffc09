"""forest_v1's egocentric observation: what an agent sees, with no absolute position in it.

Beside :class:`swarm_env.scenario.Observer` (forest_v0's observation, which holds the
agent's position), :class:`EgocentricObserver` builds every agent's observation from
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

from dataclasses import dataclass

import gymnasium
import numpy as np

from planners import numerics
from planners.validation import check_array, check_float, check_int
from swarm_env.scenario import CONTACT_TOLERANCE
from swarm_env.sensing import Sensed, TreeIndex, sense

__all__ = [
    "OFFSET_SIGMAS",
    "SENSING_RANGE",
    "VELOCITY_LIMIT",
    "EgocentricObserver",
    "PlannedComponents",
    "clip_to_range",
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


class EgocentricObserver:
    """Every agent's egocentric observation as one array, and the observation space.

    Parameters
    ----------
    n_agents : int, >= 1
    agent_radius : float, > 0
        For the contact test.
    max_speed : float, > 0
        Velocities and planned velocities read in units of it.
    n_tree_obs, n_neighbour_obs : int, >= 0
        Tree-surface and neighbour slots: the observation's length does not depend on the
        forest or the swarm's size.

    Attributes
    ----------
    k_trees, k_neighbours : int
        The slots.
    space : gymnasium.spaces.Box
        One agent's observation space, shape ``(13 + 2 k_trees + 2 k_neighbours,)``.
    low, high : ndarray, float32
        Its bounds.
    """

    def __init__(
        self,
        *,
        n_agents: int,
        agent_radius: float,
        max_speed: float,
        n_tree_obs: int,
        n_neighbour_obs: int,
    ) -> None:
        self.n_agents = check_int(n_agents, "n_agents", low=1)
        self.agent_radius = check_float(agent_radius, "agent_radius", low=0.0, low_open=True)
        self.max_speed = check_float(max_speed, "max_speed", low=0.0, low_open=True)
        self.k_trees = check_int(n_tree_obs, "n_tree_obs", low=0)
        self.k_neighbours = check_int(n_neighbour_obs, "n_neighbour_obs", low=0)
        slots = 2 * (self.k_trees + self.k_neighbours)
        v = VELOCITY_LIMIT
        low = [-v, -v] + [-1.0] * 6 + [-1.0] * slots + [0.0] * 4 + [0.0]
        high = [v, v] + [1.0] * 6 + [1.0] * slots + [1.0] * 4 + [1.0]
        self.low = np.array(low, dtype=np.float32)
        self.high = np.array(high, dtype=np.float32)
        self.space = gymnasium.spaces.Box(self.low, self.high, dtype=np.float32)
        self._no_contacts = np.zeros(self.n_agents, dtype=bool)

    @property
    def obs_dim(self) -> int:
        """Length of one observation."""
        return _FIXED_COLUMNS + 2 * (self.k_trees + self.k_neighbours)

    def observe(
        self,
        positions: np.ndarray,
        velocities: np.ndarray,
        *,
        trees: TreeIndex,
        bounds: np.ndarray,
        components: PlannedComponents,
        pull: np.ndarray | None,
        progress: float,
        sensed: Sensed | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Observations and this step's contacts.

        Parameters
        ----------
        positions, velocities : ndarray, shape (n, 2)
        trees : TreeIndex
            The forest's trees (any k; the slots beyond its k read as absent).
        bounds : array-like, shape (2, 2)
            The walled workspace ((x_min, y_min), (x_max, y_max)).
        components : PlannedComponents
            The planned density now (the goal without a reference); each agent reads its
            component of largest responsibility.
        pull : ndarray, shape (n, 2), or None
            The reference pull (zero without a reference).
        progress : float
            Plan progress in [0, 1].
        sensed : Sensed, optional
            :func:`~swarm_env.sensing.sense` at ``positions`` with ``trees``, at least
            ``trees.k`` trees and ``k_neighbours`` (1 if 0) neighbours; sensed here if not
            given.

        Returns
        -------
        observations : ndarray, shape (n, obs_dim), float32
            Clipped to the space's bounds.
        touching_tree, touching_agent : ndarray, shape (n,) of bool
            A gap below :data:`~swarm_env.scenario.CONTACT_TOLERANCE` to a tree surface /
            another agent's disc (as in forest_v0).
        """
        P = positions
        n = P.shape[0]
        r = self.agent_radius
        R = SENSING_RANGE
        out = np.zeros((n, self.obs_dim))
        out[:, 0:2] = velocities / self.max_speed
        responsible = components.responsible(P)
        z = np.einsum(
            "nij,nj->ni",
            components.inverse_sqrt[responsible],
            components.means[responsible] - P,
        )
        out[:, 2:4] = clip_to_range(z, OFFSET_SIGMAS)
        if pull is not None:
            out[:, 4:6] = pull
        out[:, 6:8] = components.mean_velocities[responsible] / self.max_speed
        col = 8

        if sensed is None:
            sensed = sense(trees, P, trees.k, max(self.k_neighbours, 1))
        touching_tree = self._no_contacts[:n]
        k = self.k_trees
        present = min(k, trees.k)
        slots = np.zeros((n, k, 2))
        if present:  # nearest first
            slots[:, :present] = clip_to_range(sensed.tree_offsets(present), R)
        if trees.k:
            touching_tree = sensed.tree_gaps[:, 0] <= r + CONTACT_TOLERANCE
        _fill_absent(slots, present)
        out[:, col : col + 2 * k] = slots.reshape(n, 2 * k)
        col += 2 * k

        touching_agent = self._no_contacts[:n]
        k = self.k_neighbours
        present = min(k, n - 1)
        slots = np.zeros((n, k, 2))
        if n > 1:
            touching_agent = sensed.neighbour_distances[:, 0] <= 2.0 * r + CONTACT_TOLERANCE
            if present:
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
        np.clip(obs, self.low, self.high, out=obs)
        return obs, touching_tree, touching_agent
