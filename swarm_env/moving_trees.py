"""Trees that drift back and forth as kinematic bodies (a disturbance, see swarm_env.disturbances).

Each moving tree sweeps a segment centred where the layout has it, at a constant speed,
turning at the segment's ends. Its direction is drawn at reset so that the swept disc keeps
a clearance from the walls, from every other tree's sweep (a point for a tree that stays) and
from the start and goal regions; kinematic bodies collide with nothing but dynamic ones in
pymunk, so this is what keeps a moving tree out of walls and trees, and keeps room for an
agent between trees. A tree turns back (or waits) rather than reach a failed agent, the
other kinematic body it would pass through.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planners import numerics
from planners.numerics import precision_cholesky
from planners.validation import check_float
from swarm_env.forest_layout import Forest
from swarm_env.passages import REGION_SIGMAS
from swarm_env.world import SwarmWorld

__all__ = ["MovingTrees", "MovingTreesConfig", "shuffled_directions"]

_DIRECTION_TRIES = 64  # directions tried per moving tree and for the moved goal
_SWEEP_SAMPLES = 9  # discs along a tree's segment checked against the start and goal regions


def shuffled_directions(rng: np.random.Generator) -> np.ndarray:
    """:data:`_DIRECTION_TRIES` unit vectors, evenly spaced from a random angle, shuffled."""
    angles = rng.uniform(0.0, 2.0 * math.pi) + 2.0 * math.pi * np.arange(_DIRECTION_TRIES) / (
        _DIRECTION_TRIES
    )
    angles = angles[rng.permutation(_DIRECTION_TRIES)]
    return np.stack([np.cos(angles), np.sin(angles)], axis=1)


@dataclass(frozen=True)
class MovingTreesConfig:
    """Trees that drift back and forth (see the module table).

    Parameters
    ----------
    fraction : float, in [0, 1]
        The fraction of the trees asked to move (fewer move if no direction fits them).
    speed : float, > 0
        Their speed, m/s.
    travel : float, > 0
        The length of the segment each sweeps, m.
    clearance : float, >= 0
        The gap kept between a swept disc and the walls, other trees' sweeps and the start
        and goal regions, m (wide enough for agents, so none is crushed between trees).
    """

    fraction: float = 0.0
    speed: float = 0.2
    travel: float = 2.0
    clearance: float = 0.3

    def __post_init__(self) -> None:
        fraction = check_float(self.fraction, "moving_trees.fraction", low=0.0, high=1.0)
        object.__setattr__(self, "fraction", fraction)
        for name in ("speed", "travel"):
            value = check_float(getattr(self, name), f"moving_trees.{name}", low=0.0, low_open=True)
            object.__setattr__(self, name, value)
        clearance = check_float(self.clearance, "moving_trees.clearance", low=0.0)
        object.__setattr__(self, "clearance", clearance)

    @property
    def active(self) -> bool:
        """Whether this disturbance is on (a zero strength is off)."""
        return self.fraction > 0.0


def _point_segment(p: np.ndarray, s0: np.ndarray, s1: np.ndarray) -> np.ndarray:
    """Distances from points p to segments s0-s1, all (..., 2) (a segment may be a point)."""
    d = s1 - s0
    length2 = np.sum(d * d, axis=-1)
    u = np.sum((p - s0) * d, axis=-1) / np.where(length2 > 0.0, length2, 1.0)
    u = np.clip(np.where(length2 > 0.0, u, 0.0), 0.0, 1.0)
    e = p - s0 - u[..., None] * d
    return np.hypot(e[..., 0], e[..., 1])


def _cross(o: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    return (p[..., 0] - o[..., 0]) * (q[..., 1] - o[..., 1]) - (p[..., 1] - o[..., 1]) * (
        q[..., 0] - o[..., 0]
    )


def _segment_gaps(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Distances between segments a0-a1 (D, 2) and segments b0-b1 (N, 2), shape (D, N)."""
    shape = (a0.shape[0], b0.shape[0], 2)
    A0, A1 = np.broadcast_to(a0[:, None], shape), np.broadcast_to(a1[:, None], shape)
    B0, B1 = np.broadcast_to(b0[None], shape), np.broadcast_to(b1[None], shape)
    crossing = (_cross(A0, A1, B0) * _cross(A0, A1, B1) < 0.0) & (
        _cross(B0, B1, A0) * _cross(B0, B1, A1) < 0.0
    )
    gaps = np.minimum.reduce(
        [
            _point_segment(A0, B0, B1),
            _point_segment(A1, B0, B1),
            _point_segment(B0, A0, A1),
            _point_segment(B1, A0, A1),
        ]
    )
    return np.where(crossing, 0.0, gaps)


def _region_clearance(points: np.ndarray, mean: np.ndarray, covariance: np.ndarray) -> float:
    """A lower bound on the distance from points (N, 2) to a component's region, metres.

    The region is ``|x - μ|_Σ <= REGION_SIGMAS``; a point at Mahalanobis distance m lies at
    least ``(m - REGION_SIGMAS) sqrt(λ_min(Σ))`` from it.
    """
    m = np.sqrt(
        numerics.squared_mahalanobis(points, mean[None], precision_cholesky(covariance[None]))
    )
    return float((m[:, 0] - REGION_SIGMAS).min() * math.sqrt(np.linalg.eigvalsh(covariance)[0]))


class MovingTrees:
    """The trees that move in one episode, as kinematic bodies of the world.

    Attributes
    ----------
    indices : ndarray of int, shape (m,)
        The moving trees (indices into the forest's trees).
    directions : ndarray, shape (m, 2)
        Unit vectors of their segments.
    offsets : ndarray, shape (m,)
        Where each is along its segment, m from its home (in ``[-travel/2, travel/2]``).
    """

    def __init__(self, config: MovingTreesConfig) -> None:
        self.config = config
        self.indices = np.zeros(0, dtype=np.intp)
        self.directions = np.zeros((0, 2))
        self.offsets = np.zeros(0)
        self._signs = np.zeros(0)

    def reset(self, rng: np.random.Generator, world: SwarmWorld, forest: Forest) -> None:
        """Choose the moving trees and their directions; make them kinematic in the world."""
        cfg = self.config
        trees = forest.trees
        wanted = round(cfg.fraction * len(trees))
        (x0, y0), (x1, y1) = forest.bounds
        regions = [
            (np.asarray(m, dtype=np.float64), np.asarray(c, dtype=np.float64))
            for model in (forest.start, forest.goal)
            for m, c in zip(model.means_, model.covariances_, strict=True)
        ]
        radii = np.array([t.radius for t in trees], dtype=np.float64)
        # Each tree's swept segment (a point for the trees that stay).
        ends0 = np.array([t.center for t in trees], dtype=np.float64).reshape(-1, 2)
        ends1 = ends0.copy()
        chosen, directions = [], []
        half, gap = 0.5 * cfg.travel, cfg.clearance
        for j in rng.permutation(len(trees)):
            if len(chosen) >= wanted:
                break
            c, r = ends0[j].copy(), radii[j]
            others = np.arange(len(trees)) != j
            u = shuffled_directions(rng)  # (D, 2), tried in order
            a, b = c - half * u, c + half * u
            lo, hi = np.minimum(a, b) - r - gap, np.maximum(a, b) + r + gap
            fits = (lo[:, 0] >= x0) & (lo[:, 1] >= y0) & (hi[:, 0] <= x1) & (hi[:, 1] <= y1)
            gaps = _segment_gaps(a, b, ends0[others], ends1[others])
            fits &= (gaps >= r + radii[others][None, :] + gap).all(axis=1)
            for d in np.flatnonzero(fits):
                samples = a[d] + np.linspace(0.0, 1.0, _SWEEP_SAMPLES)[:, None] * (b[d] - a[d])
                if all(_region_clearance(samples, m, C) >= r + gap for m, C in regions):
                    ends0[j], ends1[j] = a[d], b[d]
                    chosen.append(int(j))
                    directions.append(u[d])
                    break
        self.indices = np.array(chosen, dtype=np.intp)
        self.directions = np.array(directions, dtype=np.float64).reshape(-1, 2)
        self.offsets = np.zeros(self.indices.size)
        self._signs = np.ones(self.indices.size)
        world.make_trees_kinematic(self.indices)

    def before_physics(self, t: int, rng: np.random.Generator, world: SwarmWorld) -> None:
        """Set the trees' velocities for control period t (turning at a segment's end)."""
        if not self.indices.size:
            return
        cfg, dt = self.config, world.control_period
        step = cfg.speed * dt
        half = 0.5 * cfg.travel
        ahead = self.offsets + self._signs * step
        self._signs = np.where(np.abs(ahead) > half + 1e-12, -self._signs, self._signs)
        moves = self._signs.copy()
        frozen = world.positions[world.frozen]
        if frozen.shape[0]:
            # Kinematic bodies do not collide: a tree turns back (or waits) a step before it
            # would come within an agent's width of a failed agent (room for a working one
            # between them), and may always move away from one.
            here = world.tree_positions
            for i, j in enumerate(self.indices):
                reach = world.trees[j].radius + 3.0 * world.agent_radius + 2.0 * step
                now = np.hypot(*(frozen - here[i]).T).min()
                for sign in (moves[i], -moves[i], 0.0):
                    nearest = np.hypot(*(frozen - here[i] - sign * step * self.directions[i]).T)
                    inside = abs(self.offsets[i] + sign * step) <= half + 1e-12
                    if sign == 0.0 or (inside and (nearest.min() >= reach or nearest.min() > now)):
                        moves[i] = sign
                        break
            self._signs = np.where(moves != 0.0, moves, self._signs)
        self.offsets = self.offsets + moves * step
        world.set_tree_velocities(moves[:, None] * cfg.speed * self.directions)
