"""forest_v1's env: forest_v0's world and rewards, an egocentric observation, a layout per reset.

:class:`ForestEnvV1` is :class:`~swarm_env.forest_env.ForestEnv` with two changes, made
through its hooks (``_next_forest``, called by every reset, and ``_observe``, called by
every reset and step, the dict and the array versions alike): the observation of
:class:`~swarm_env.egocentric.EgocentricObserver`, and, with ``forest="random"``, a new
forest drawn at every reset by :func:`swarm_env.layouts.sample_training_forest`. Use it
through ``swarm_env.forest_v1``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from planners import PlannedMixture
from swarm_env.config import RewardWeights
from swarm_env.egocentric import EgocentricObserver, PlannedComponents
from swarm_env.forest_env import _DEFAULT, ForestEnv
from swarm_env.forests import Forest
from swarm_env.layouts import RandomForestSpec, sample_training_forest
from swarm_env.reference import Regions
from swarm_env.scenario import GOAL_REGION_SIGMAS
from swarm_env.sensing import TreeIndex

__all__ = ["PLACEHOLDER_SEED", "RANDOM", "ForestEnvV1"]

#: The ``forest`` value that draws a new layout at every reset.
RANDOM = "random"
#: Seed of the generator that draws the layout a ``forest="random"`` env holds before its
#: first reset (every reset replaces it).
PLACEHOLDER_SEED = 0


class ForestEnvV1(ForestEnv):
    r"""forest_v0's swarm, with an egocentric observation and (by default) a forest per reset.

    ## Description

    The world, actions, rewards (with ``reward_weights`` to weigh the contacts otherwise),
    episode end and infos are forest_v0's
    (:class:`~swarm_env.forest_env.ForestEnv`, whose manual applies). What changes:

    - the observation holds no absolute position: offsets, velocities and distances, each
      scaled to a fixed range (table below), and its length does not depend on the
      forest's tree count or the swarm's size, so one policy runs on any layout and any
      ``n_agents``;
    - ``forest="random"`` (the default) draws a new valid forest from ``self.np_random`` at
      every reset with :func:`swarm_env.layouts.sample_training_forest` (layout seeds from
      :data:`swarm_env.layouts.TRAINING_SEEDS` only, never a held-out one), and plans the
      reference for it. The same reset seed gives the same layout, bit for bit, in any
      process;
    - ``reference="snmm-di"`` by default (planned per layout; plans are cached by layout,
      the :data:`~swarm_env.reference.PLAN_CACHE_SIZE` most recent per process).

    ## Observation Space

    ``Box(low, high, (13 + 2 k_t + 2 k_n,), float32)`` per agent with ``k_t = n_tree_obs``
    and ``k_n = n_neighbour_obs`` (defaults 4 and 4: 29 numbers) whatever the forest and
    ``n_agents``. R = :data:`~swarm_env.egocentric.SENSING_RANGE` (2 m). "Clipped to R"
    means ``r / max(|r|, R)``: the vector in units of R within range, the unit vector
    towards it beyond (a length of 1 reads "nothing nearer than R").

    | Index               | Observation                                           | Range    |
    |---------------------|-------------------------------------------------------|----------|
    | 0, 1                | velocity v / max_speed                                | [-2, 2]  |
    | 2, 3                | offset to the mean of the agent's responsible         | [-1, 1]  |
    |                     | component (largest responsibility γ_i(x) in the       |          |
    |                     | planned density at t; in the goal without reference), |          |
    |                     | in its units: z = Σ_i^{-1/2} (μ_i - x) (symmetric     |          |
    |                     | root), read z / max(|z|, 5) (5 = OFFSET_SIGMAS)       |          |
    | 4, 5                | reference pull g / max(1, ‖g‖), as in forest_v0; 0    | [-1, 1]  |
    |                     | without reference                                     |          |
    | 6, 7                | that component's planned velocity dμ_i/dt / max_speed | [-1, 1]  |
    |                     | (the forward difference of the re-timed plan, as the  |          |
    |                     | controller's feed-forward; 0 after the plan ends and  |          |
    |                     | without reference)                                    |          |
    | 8 ... 8+2k_t-1      | nearest point on each of the k_t nearest trees'       | [-1, 1]  |
    |                     | surfaces minus the agent's centre, clipped to R,      |          |
    |                     | nearest first                                         |          |
    | ... +2k_n           | the k_n nearest other agents' centres minus the       | [-1, 1]  |
    |                     | agent's, clipped to R, nearest first                  |          |
    | next 4              | distance from the centre to the left, right, bottom,  | [0, 1]   |
    |                     | top wall, min(d, R) / R                               |          |
    | last                | plan progress t / (T - 1), T the re-timed plan's      | [0, 1]   |
    |                     | length, capped at 1; 1 without reference              |          |

    A tree or neighbour slot with nothing in it (fewer trees than k_t, fewer other agents
    than k_n) reads as a thing at the range in the direction of the farthest present one
    (a unit vector), or ``(1, 0)`` when there is none. ``state()`` is forest_v0's global
    state (absolute positions: for centralised critics, not for the agents).

    ## Arguments

    ``ForestEnvV1(*, n_agents=300, forest="random", forest_spec=None,
    reference="snmm-di", ...)`` with the other arguments of forest_v0's ``ForestEnv``,
    all keyword-only; ``forest_v1.parallel_env(**kwargs)`` takes the same.

    - ``forest``: ``"random"``, or anything forest_v0 takes (a registered name, a
      :class:`~swarm_env.forests.Forest`): a fixed layout.
    - ``forest_spec``: a :class:`swarm_env.layouts.RandomForestSpec` (tree count, radius,
      gap and x ranges; default ``RandomForestSpec()``), only with ``forest="random"``.
      Before the first reset a random env holds the layout drawn from
      :data:`PLACEHOLDER_SEED`.

    ## Version History

    * v1: egocentric observation; ``forest="random"`` draws a layout per reset;
      ``reference="snmm-di"`` by default.
    * v0: first version (:class:`~swarm_env.forest_env.ForestEnv`).
    """

    metadata = {**ForestEnv.metadata, "name": "forest_v1"}  # noqa: RUF012

    def __init__(
        self,
        *,
        n_agents: int = _DEFAULT.n_agents,
        forest: str | Forest = RANDOM,
        forest_spec: RandomForestSpec | None = None,
        reference: str | None = "snmm-di",
        max_steps: int | None = None,
        render_mode: str | None = _DEFAULT.render_mode,
        agent_radius: float = _DEFAULT.agent_radius,
        agent_collisions: bool = _DEFAULT.agent_collisions,
        max_speed: float = _DEFAULT.max_speed,
        control_period: float = _DEFAULT.control_period,
        substeps: int = _DEFAULT.substeps,
        n_tree_obs: int = _DEFAULT.n_tree_obs,
        n_neighbour_obs: int = _DEFAULT.n_neighbour_obs,
        success_fraction: float = _DEFAULT.success_fraction,
        planner_kwargs: dict[str, Any] | None = _DEFAULT.planner_kwargs,
        verbose: bool = _DEFAULT.verbose,
        max_cycles: int | None = None,
        reward_weights: RewardWeights = _DEFAULT.reward_weights,
        physics_threads: int = _DEFAULT.physics_threads,
    ) -> None:
        self.random_layouts = isinstance(forest, str) and forest == RANDOM
        if forest_spec is not None and not self.random_layouts:
            raise ValueError(
                f"forest_spec is only used with forest={RANDOM!r}; got forest={forest!r}"
            )
        if self.random_layouts:
            if forest_spec is None:
                forest_spec = RandomForestSpec()
            if not isinstance(forest_spec, RandomForestSpec):
                raise ValueError(
                    f"forest_spec must be a swarm_env.layouts.RandomForestSpec or None; got "
                    f"{forest_spec!r:.200}"
                )
            forest = sample_training_forest(forest_spec, np.random.default_rng(PLACEHOLDER_SEED))
        self.forest_spec = forest_spec
        super().__init__(
            n_agents=n_agents,
            forest=forest,
            reference=reference,
            max_steps=max_steps,
            render_mode=render_mode,
            agent_radius=agent_radius,
            agent_collisions=agent_collisions,
            max_speed=max_speed,
            control_period=control_period,
            substeps=substeps,
            n_tree_obs=n_tree_obs,
            n_neighbour_obs=n_neighbour_obs,
            success_fraction=success_fraction,
            planner_kwargs=planner_kwargs,
            verbose=verbose,
            max_cycles=max_cycles,
            reward_weights=reward_weights,
            physics_threads=physics_threads,
        )
        cfg = self.config
        self._egocentric = EgocentricObserver(
            n_agents=cfg.n_agents,
            agent_radius=cfg.agent_radius,
            max_speed=cfg.max_speed,
            n_tree_obs=cfg.n_tree_obs,
            n_neighbour_obs=cfg.n_neighbour_obs,
        )
        self.k_trees = self._egocentric.k_trees
        self.k_neighbours = self._egocentric.k_neighbours
        self._observation_space = self._egocentric.space
        self.observation_spaces = dict.fromkeys(self.possible_agents, self._observation_space)
        self._components_cache: tuple[int, PlannedComponents] | None = None
        self._goal_components = self._goal_planned_components()

    # -- layouts --------------------------------------------------------------------------

    def _next_forest(self) -> None:
        """With ``forest="random"``, draw this episode's layout from ``self.np_random``."""
        if self.random_layouts:
            self._use_forest(sample_training_forest(self.forest_spec, self.np_random))

    def _use_forest(self, forest: Forest) -> None:
        """Make ``forest`` the env's layout: its tree index, goal region, no plan yet."""
        if self.config.agent_radius > forest.agent_radius:
            raise ValueError(
                f"agent_radius={self.config.agent_radius} is larger than the radius "
                f"{forest.agent_radius} the forest {forest.name!r} was checked for"
            )
        self.close()  # a figure drawn for the previous layout
        self.forest = forest
        self.trees = TreeIndex.from_trees(
            forest.trees, forest.bounds, k=max(self.config.n_tree_obs, 1)
        )
        goal = forest.goal
        self._goal_regions = Regions(goal.means_, goal.covariances_, GOAL_REGION_SIGMAS)
        self._goal_components = self._goal_planned_components()
        self.planned_trajectory = None
        self.trajectory = None
        self._pull_field = None
        self._reference_cache = None
        self._components_cache = None

    def _goal_planned_components(self) -> PlannedComponents:
        goal = self.forest.goal
        return PlannedComponents.from_parameters(
            goal.weights_, goal.means_, goal.covariances_, goal.log_normalizers_
        )

    # -- observation ----------------------------------------------------------------------

    def _observe(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Egocentric observations (n, obs_dim) float32 and this step's contacts (n,) bool."""
        return self._egocentric.observe(
            self.world.positions,
            self.world.velocities,
            trees=self.trees,
            bounds=self.forest.bounds,
            components=self._components(),
            pull=self._reference_pull(),
            sensed=self.sensing(),
            progress=self.plan_progress(),
        )

    def plan_progress(self) -> float:
        """``min(1, t / (T - 1))`` with T the re-timed plan's length; 1 without a plan."""
        if self.trajectory is None:
            return 1.0
        T = self.trajectory.means.shape[0]
        return 1.0 if T <= 1 else min(1.0, self.t / (T - 1))

    def _components(self) -> PlannedComponents:
        """The planned density's components now (the goal's without a reference)."""
        if self.trajectory is None:
            return self._goal_components
        k = self._reference_index(self.t)
        if self._components_cache is None or self._components_cache[0] != k:
            planned = PlannedMixture.from_trajectory(self.trajectory, k)
            components = PlannedComponents.from_parameters(
                planned.weights,
                planned.means,
                planned.covariances,
                self._pull_field.log_normalizers(k),
                planned.mean_velocities,
            )
            self._components_cache = (k, components)
        return self._components_cache[1]
