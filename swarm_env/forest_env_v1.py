"""forest_v1: forest_v0's world and rewards, an egocentric observation, a layout per reset.

:class:`ForestEnvV1` is :class:`~swarm_env.forest_env.ForestEnv` with other defaults and
nothing else: the observation of :class:`~swarm_env.egocentric.EgocentricObservation`,
``forest="random"`` (a new forest drawn at every reset by
:func:`swarm_env.layouts.sample_training_forest`) and ``reference="snmm-di"``. Use it
through ``swarm_env.make("forest_v1")`` or ``swarm_env.forest_v1``.
"""

from __future__ import annotations

from types import MappingProxyType

from swarm_env.config import RANDOM
from swarm_env.egocentric import EgocentricObservation
from swarm_env.forest_env import PLACEHOLDER_SEED, ForestEnv

__all__ = ["PLACEHOLDER_SEED", "RANDOM", "ForestEnvV1"]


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

    ``ForestEnvV1(**arguments)``: every argument of forest_v0's ``ForestEnv`` (the fields
    of :class:`swarm_env.config.EnvConfig`: ``start``, ``retime_speed`` and the scenario's
    parts too), all keyword-only, with three other defaults (:attr:`defaults`):
    ``forest="random"``, ``reference="snmm-di"``, ``observation=EgocentricObservation()``;
    ``forest_v1.parallel_env(**kwargs)`` and ``swarm_env.make("forest_v1", **kwargs)`` take
    the same.

    - ``forest``: ``"random"``, or anything forest_v0 takes (a registered name, a
      :class:`~swarm_env.forests.Forest`): a fixed layout.
    - ``forest_spec``: a :class:`swarm_env.layouts.RandomForestSpec` (tree count, radius,
      gap and x ranges; default ``RandomForestSpec()``), only with ``forest="random"``.
      Before the first reset a random env holds the layout drawn from
      :data:`PLACEHOLDER_SEED`.

    ## Version History

    * v1: egocentric observation; ``forest="random"`` draws a layout per reset;
      ``reference="snmm-di"`` by default. Later, without changing any episode: every
      forest_v0 argument (``start``, ``retime_speed``, ``max_cycles``), the scenario's parts
      as arguments, ``info["cost"]``.
    * v0: first version (:class:`~swarm_env.forest_env.ForestEnv`).
    """

    metadata = {**ForestEnv.metadata, "name": "forest_v1"}  # noqa: RUF012
    #: How forest_v1's defaults differ from forest_v0's (:class:`~swarm_env.config.EnvConfig`).
    defaults = MappingProxyType(
        {"forest": RANDOM, "reference": "snmm-di", "observation": EgocentricObservation()}
    )
