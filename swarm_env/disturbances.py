"""Disturbances an episode can run under: wind, failures, moving trees, noise, a moved goal.

Each disturbance is a frozen config (validated on construction, ``ValueError`` naming the
field) and a small object an env drives through two hooks, all randomness from the numpy
``Generator`` the env passes (its ``np_random``):

- ``reset(rng, world, forest)`` after the :class:`~swarm_env.world.SwarmWorld` is built;
- ``before_physics(t, rng, world)`` before the physics of control period t (t = 0 the first).

:class:`Disturbances` holds the ones switched on, drives them in a fixed order, and answers
what the env asks of them (the velocities to step with, the working agents, the trees and
goal now, the noisy observation). A config at zero strength is off, and off is absent: no
draw from the generator, no change to any array, so an episode is the same bit for bit.

- Wind (:class:`WindConfig`; m/s, s): every working agent's velocity is its command plus
  the wind ``w(t) = speed (cos θ, sin θ) + g(t)``, the same everywhere, ``g`` an
  Ornstein-Uhlenbeck gust drawn anew each control period. A controller sees this period's
  gust only in its velocity a period later, so it cannot command it away at once; a wind
  faster than the agents cannot be resisted at all.
- Failures (:class:`FailureConfig`; fraction, control periods): agents chosen at reset stop
  for good at a step drawn for each and become kinematic obstacles
  (:meth:`~swarm_env.world.SwarmWorld.freeze`).
- Moving trees (:class:`MovingTreesConfig`, :mod:`swarm_env.moving_trees`; fraction, m/s,
  m): trees move back and forth along a segment centred where they stand, as kinematic
  bodies, in directions drawn at reset so that every swept disc keeps a clearance from the
  walls, the other trees' sweeps and the start and goal regions; a tree turns back rather
  than reach a failed agent. They start where the layout has them (never on an agent) and
  move continuously.
- Sensing noise (:class:`SensingNoiseConfig`; m): Gaussian noise on each observed
  coordinate of positions and offsets, drawn anew at every observation; the physics, the
  contacts and the rewards see the truth.
- A moved goal (:class:`GoalShiftConfig`; m, control periods): at a step drawn at reset the
  goal mixture moves by a distance, in a direction drawn among those that leave a possible
  forest (:class:`~swarm_env.forest_layout.Forest`'s checks).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from planners.obstacles import Circle
from planners.occupancy import OccupancyMap
from planners.snmm import SkewNormalMixture
from planners.validation import check_float, check_int
from swarm_env.forest_layout import QUADRATURE_RESOLUTION, Forest
from swarm_env.moving_trees import MovingTrees, MovingTreesConfig, shuffled_directions
from swarm_env.world import SwarmWorld

__all__ = [
    "GUST_CAP",
    "Disturbances",
    "FailureConfig",
    "Failures",
    "GoalShift",
    "GoalShiftConfig",
    "MovingTrees",
    "MovingTreesConfig",
    "SensingNoise",
    "SensingNoiseConfig",
    "Wind",
    "WindConfig",
]

#: A gust's length is capped at this many of its per-component standard deviations.
GUST_CAP = 4.0


def _window(first: Any, last: Any, owner: str) -> tuple[int, int]:
    first = check_int(first, f"{owner}.first", low=0)
    last = check_int(last, f"{owner}.last", low=first + 1)
    return first, last


# -- wind ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class WindConfig:
    """A uniform wind with gusts (see the module table).

    Parameters
    ----------
    speed : float, >= 0
        The mean wind's speed, m/s.
    direction : float or None
        The mean wind's direction, radians from +x; None: drawn uniformly at each reset.
    gust : float, >= 0
        Stationary standard deviation of each gust component, m/s.
    gust_time : float, > 0
        Correlation time of the gusts, s.
    """

    speed: float = 0.0
    direction: float | None = None
    gust: float = 0.0
    gust_time: float = 2.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "speed", check_float(self.speed, "wind.speed", low=0.0))
        if self.direction is not None:
            object.__setattr__(self, "direction", check_float(self.direction, "wind.direction"))
        object.__setattr__(self, "gust", check_float(self.gust, "wind.gust", low=0.0))
        gust_time = check_float(self.gust_time, "wind.gust_time", low=0.0, low_open=True)
        object.__setattr__(self, "gust_time", gust_time)

    @property
    def active(self) -> bool:
        """Whether the wind blows at all."""
        return self.speed > 0.0 or self.gust > 0.0

    @property
    def top_speed(self) -> float:
        """The fastest the wind can blow, m/s: ``speed + GUST_CAP gust``."""
        return self.speed + GUST_CAP * self.gust


class Wind:
    """The wind of one episode: ``w(t) = speed (cos θ, sin θ) + g(t)``.

    The gust is the exact discretisation of an Ornstein-Uhlenbeck process over a control
    period dt: ``g(t+1) = a g(t) + gust sqrt(1 - a^2) ξ``, ``a = exp(-dt / gust_time)``,
    ``ξ ~ N(0, I)``, from ``g(0) ~ N(0, gust^2 I)``, its length capped at ``GUST_CAP gust``.
    """

    def __init__(self, config: WindConfig) -> None:
        self.config = config
        self.mean = np.zeros(2)
        self.gust = np.zeros(2)
        self._decay = 0.0

    def reset(self, rng: np.random.Generator, world: SwarmWorld, forest: Forest) -> None:
        """Draw the direction (if not given) and the first gust."""
        cfg = self.config
        theta = rng.uniform(0.0, 2.0 * math.pi) if cfg.direction is None else cfg.direction
        self.mean = cfg.speed * np.array([math.cos(theta), math.sin(theta)])
        self._decay = math.exp(-world.control_period / cfg.gust_time)
        self.gust = self._capped(cfg.gust * rng.standard_normal(2))

    def _capped(self, g: np.ndarray) -> np.ndarray:
        cap = GUST_CAP * self.config.gust
        norm = float(np.hypot(g[0], g[1]))
        return g * (cap / norm) if norm > cap else g

    def before_physics(self, t: int, rng: np.random.Generator, world: SwarmWorld) -> np.ndarray:
        """The wind during control period t, shape (2,), m/s (the gust moves on after t = 0)."""
        if t > 0:
            a, s = self._decay, self.config.gust
            self.gust = self._capped(
                a * self.gust + s * math.sqrt(1.0 - a * a) * rng.standard_normal(2)
            )
        return self.mean + self.gust


# -- failures -----------------------------------------------------------------------------


@dataclass(frozen=True)
class FailureConfig:
    """Agents that stop for good (see the module table).

    Parameters
    ----------
    fraction : float, in [0, 1]
        The fraction of agents that fail, rounded to a count.
    first, last : int
        Each failing agent stops at a step drawn uniformly in ``[first, last)``.
    """

    fraction: float = 0.0
    first: int = 50
    last: int = 500

    def __post_init__(self) -> None:
        fraction = check_float(self.fraction, "failures.fraction", low=0.0, high=1.0)
        object.__setattr__(self, "fraction", fraction)
        first, last = _window(self.first, self.last, "failures")
        object.__setattr__(self, "first", first)
        object.__setattr__(self, "last", last)

    @property
    def active(self) -> bool:
        """Whether this disturbance is on (a zero strength is off)."""
        return self.fraction > 0.0


class Failures:
    """Which agents fail and when; the world freezes them."""

    def __init__(self, config: FailureConfig) -> None:
        self.config = config
        self.times = np.zeros(0, dtype=np.int64)  # (n_agents,), -1: never

    def reset(self, rng: np.random.Generator, world: SwarmWorld, forest: Forest) -> None:
        """Choose the failing agents and their steps."""
        n = world.n_agents
        count = round(self.config.fraction * n)
        chosen = rng.permutation(n)[:count]
        self.times = np.full(n, -1, dtype=np.int64)
        self.times[chosen] = rng.integers(self.config.first, self.config.last, size=count)

    def before_physics(self, t: int, rng: np.random.Generator, world: SwarmWorld) -> None:
        """Freeze the agents whose step is t."""
        failing = np.flatnonzero(self.times == t)
        if failing.size:
            world.freeze(failing)


# -- sensing noise ------------------------------------------------------------------------


@dataclass(frozen=True)
class SensingNoiseConfig:
    """Noise on what agents observe of positions and offsets.

    Parameters
    ----------
    std : float, >= 0
        Standard deviation of the noise on each observed coordinate, m.
    """

    std: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "std", check_float(self.std, "sensing_noise.std", low=0.0))

    @property
    def active(self) -> bool:
        """Whether this disturbance is on (a zero strength is off)."""
        return self.std > 0.0


class SensingNoise:
    """Gaussian noise an observation applies to what it reports (not to the physics)."""

    def __init__(self, config: SensingNoiseConfig) -> None:
        self.config = config

    def reset(self, rng: np.random.Generator, world: SwarmWorld, forest: Forest) -> None:
        """Nothing to draw at reset."""

    def before_physics(self, t: int, rng: np.random.Generator, world: SwarmWorld) -> None:
        """Nothing to do before the physics."""

    def apply(self, rng: np.random.Generator, values: np.ndarray) -> np.ndarray:
        """``values`` plus independent N(0, std^2) noise on every entry (a new array).

        Parameters
        ----------
        values : ndarray, any shape, metres
            Observed positions (n, 2) or offsets (n, k, 2) or (n, 2 k).
        """
        values = np.asarray(values, dtype=np.float64)
        return values + self.config.std * rng.standard_normal(values.shape)


# -- the moved goal -----------------------------------------------------------------------


@dataclass(frozen=True)
class GoalShiftConfig:
    """A goal that moves once mid-episode (see the module table).

    Parameters
    ----------
    distance : float, >= 0
        How far the goal mixture moves, m.
    first, last : int
        It moves at a step drawn uniformly in ``[first, last)``.
    """

    distance: float = 0.0
    first: int = 100
    last: int = 400

    def __post_init__(self) -> None:
        distance = check_float(self.distance, "goal_shift.distance", low=0.0)
        object.__setattr__(self, "distance", distance)
        first, last = _window(self.first, self.last, "goal_shift")
        object.__setattr__(self, "first", first)
        object.__setattr__(self, "last", last)

    @property
    def active(self) -> bool:
        """Whether this disturbance is on (a zero strength is off)."""
        return self.distance > 0.0


class GoalShift:
    """When and where the goal moves.

    Attributes
    ----------
    time : int
        The step at which the goal moves: control period ``time`` runs under the new goal.
    shift : ndarray, shape (2,)
        The displacement of every goal component's mean, m.
    shifted : Forest
        The forest with the moved goal (its checks passed).
    """

    def __init__(self, config: GoalShiftConfig) -> None:
        self.config = config
        self.time = -1
        self.shift = np.zeros(2)
        self.forest: Forest | None = None
        self.shifted: Forest | None = None

    def reset(self, rng: np.random.Generator, world: SwarmWorld, forest: Forest) -> None:
        """Draw the step and the direction (the first of shuffled even directions that fits).

        Raises
        ------
        ValueError
            If no direction leaves a possible forest (naming the distance).
        """
        cfg = self.config
        self.time = int(rng.integers(cfg.first, cfg.last))
        goal = forest.goal
        for u in shuffled_directions(rng):
            shift = cfg.distance * u
            try:
                moved = SkewNormalMixture.from_parameters(
                    goal.weights_,
                    np.asarray(goal.means_) + shift,
                    goal.covariances_,
                    occupancy=forest.occupancy,
                    resolution=QUADRATURE_RESOLUTION,
                )
                shifted = dataclasses.replace(forest, goal=moved)
            except ValueError:
                continue
            self.forest, self.shifted, self.shift = forest, shifted, shift
            return
        raise ValueError(
            f"goal_shift.distance={cfg.distance!r}: no direction moves the goal of forest "
            f"{forest.name!r} that far and leaves it in the workspace, clear of the trees and "
            "reachable; use a shorter distance"
        )

    def before_physics(self, t: int, rng: np.random.Generator, world: SwarmWorld) -> None:
        """Nothing to do: :meth:`goal_at` answers by the step."""

    def goal_at(self, t: int) -> SkewNormalMixture:
        """The goal during control period t, on the forest's occupancy map."""
        return (self.shifted if t >= self.time else self.forest).goal


# -- all of them --------------------------------------------------------------------------


class Disturbances:
    """The disturbances switched on for an env, driven in one fixed order.

    Parameters
    ----------
    wind, failures, moving_trees, sensing_noise, goal_shift : config or None
        None or a config at zero strength: that disturbance is absent.

    The order of the hooks (and so of the draws from the generator) is: moving trees,
    failures, wind, goal shift at reset; failures, moving trees, wind before each physics.
    """

    def __init__(
        self,
        *,
        wind: WindConfig | None = None,
        failures: FailureConfig | None = None,
        moving_trees: MovingTreesConfig | None = None,
        sensing_noise: SensingNoiseConfig | None = None,
        goal_shift: GoalShiftConfig | None = None,
    ) -> None:
        def made(config, kind, cls, name):
            if config is None:
                return None
            if not isinstance(config, kind):
                raise ValueError(f"{name} must be a {kind.__name__} or None; got {config!r:.100}")
            return cls(config) if config.active else None

        self.moving_trees = made(moving_trees, MovingTreesConfig, MovingTrees, "moving_trees")
        self.failures = made(failures, FailureConfig, Failures, "failures")
        self.wind = made(wind, WindConfig, Wind, "wind")
        self.goal_shift = made(goal_shift, GoalShiftConfig, GoalShift, "goal_shift")
        self.sensing_noise = made(sensing_noise, SensingNoiseConfig, SensingNoise, "sensing_noise")
        self._forest: Forest | None = None
        self._occupancy: tuple[Any, OccupancyMap] | None = None

    @property
    def active(self) -> bool:
        """Whether any disturbance is on."""
        return any(
            d is not None
            for d in (
                self.moving_trees,
                self.failures,
                self.wind,
                self.goal_shift,
                self.sensing_noise,
            )
        )

    def reset(self, rng: np.random.Generator, world: SwarmWorld, forest: Forest) -> None:
        """Call each disturbance's ``reset`` (after the world is built)."""
        self._forest, self._occupancy = forest, None
        for d in (self.moving_trees, self.failures, self.wind, self.goal_shift):
            if d is not None:
                d.reset(rng, world, forest)

    def before_physics(
        self, t: int, rng: np.random.Generator, world: SwarmWorld, velocities: np.ndarray
    ) -> np.ndarray:
        """Apply the disturbances of control period t; the velocities to step the world with.

        Parameters
        ----------
        velocities : ndarray, shape (n_agents, 2)
            The commanded velocities, m/s; not modified.

        Returns
        -------
        ndarray, shape (n_agents, 2)
            ``velocities`` itself without wind, else a new array with the wind added (a
            frozen agent's row is ignored by the world).
        """
        for d in (self.failures, self.moving_trees):
            if d is not None:
                d.before_physics(t, rng, world)
        if self.wind is None:
            return velocities
        return velocities + self.wind.before_physics(t, rng, world)

    def working(self, world: SwarmWorld) -> np.ndarray:
        """The agents that have not failed, shape (n_agents,) of bool."""
        return ~world.frozen

    def goal_at(self, t: int) -> SkewNormalMixture:
        """The goal during control period t."""
        if self.goal_shift is None:
            return self._forest.goal
        return self.goal_shift.goal_at(t)

    def trees_now(self, world: SwarmWorld) -> tuple:
        """The trees where they are now (tuple of Circle)."""
        return world.current_trees() if self.moving_trees is not None else self._forest.trees

    def occupancy_now(self, world: SwarmWorld, failed_agents: bool = True) -> OccupancyMap:
        """The occupancy map a re-plan sees now: the trees where they are, the failed agents.

        With ``failed_agents`` each failed agent is a disc of the agents' radius where it
        stopped (an obstacle the others collide with, as the physics has it). The forest's
        own map while no tree moves and no agent has failed; a new map only when either
        changes.
        """
        moving = self.moving_trees is not None and bool(self.moving_trees.indices.size)
        failed = world.frozen if self.failures is not None and failed_agents else None
        if not moving and (failed is None or not failed.any()):
            return self._forest.occupancy
        trees = world.current_trees() if moving else self._forest.trees
        if failed is not None and failed.any():
            r = world.agent_radius
            stopped = world.positions[failed]
            trees = tuple(trees) + tuple(Circle((float(x), float(y)), r) for x, y in stopped)
        if self._occupancy is None or self._occupancy[0] != trees:
            self._occupancy = (trees, OccupancyMap(trees, self._forest.bounds))
        return self._occupancy[1]

    def observed(self, rng: np.random.Generator, values: np.ndarray) -> np.ndarray:
        """What agents observe of positions or offsets: ``values`` itself without noise."""
        if self.sensing_noise is None:
            return values
        return self.sensing_noise.apply(rng, values)
