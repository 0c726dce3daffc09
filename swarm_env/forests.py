"""Forest layouts: the workspace, its trees, the swarm's start mixture and its goal.

The paper's Experiment B moves 300 agents through two forests whose figures are lost, so
the layouts here are ours:

- the workspace is ``[0, 30] x [0, 20]`` m with walls;
- the start is a 2-component BRF-SN mixture on the left, means ``(4, 7)`` and ``(4, 13)``;
- the goal is one BRF-SN component on the right, mean ``(26, 10)``;
- Forest-I (:func:`forest_i`): 14 trees of radius 1 m, staggered in four columns across
  ``x in [10, 20]``;
- Forest-II (:func:`forest_ii`): 50 trees of radius 0.4 m placed at random with a fixed seed
  in ``x in [9, 21]``, at least :data:`FOREST_II_MIN_GAP` apart;
- :func:`random_forest` builds other layouts from a seed, and :func:`scaled_forest` Forest-II's
  densities of trees and agents for a larger swarm.

:func:`make_forest` is the one reading of "a forest by name" (the env, the evaluation
harness, the command's arguments and ``snmm-swarm plan`` all call it or
:func:`parse_forest_name`): a registered name (:data:`FORESTS`), ``random-SEED`` (a random
forest of Forest-II's parameters, :data:`RANDOM_FOREST_TREES` trees of radius
:data:`RANDOM_FOREST_RADIUS`, so ``random-2`` has Forest-II's trees), or the path of a forest
``.json`` written by :meth:`Forest.save`.

The :class:`~swarm_env.forest_layout.Forest` class (a layout, its checks and its JSON) lives
in :mod:`swarm_env.forest_layout`; its names are re-exported here. Random layouts come from
:func:`~swarm_env.generation.place_trees`. :data:`FORESTS` registers the named forests.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from planners.obstacles import Circle
from planners.occupancy import OccupancyMap
from planners.validation import check_array, check_float, check_int, check_seed
from swarm_env.forest_layout import (
    GOAL_COVARIANCE,
    GOAL_MEAN,
    QUADRATURE_RESOLUTION,
    START_COVARIANCES,
    START_MEANS,
    START_WEIGHTS,
    WORKSPACE,
    Forest,
    load,
)
from swarm_env.generation import place_trees
from swarm_env.passages import (
    PASSAGE_RESOLUTION,
    REGION_SIGMAS,
    component_region,
    passage_exists,
)
from swarm_env.world import AGENT_RADIUS

__all__ = [
    "AGENT_RADIUS",
    "FORESTS",
    "FOREST_II_MIN_GAP",
    "FOREST_II_SEED",
    "GOAL_COVARIANCE",
    "GOAL_MEAN",
    "PASSAGE_RESOLUTION",
    "QUADRATURE_RESOLUTION",
    "RANDOM_FOREST_PREFIX",
    "RANDOM_FOREST_RADIUS",
    "RANDOM_FOREST_TREES",
    "REGION_SIGMAS",
    "SCALE_AGENTS",
    "START_COVARIANCES",
    "START_MEANS",
    "START_WEIGHTS",
    "WORKSPACE",
    "Forest",
    "component_region",
    "forest_i",
    "forest_ii",
    "load",
    "make_forest",
    "parse_forest_name",
    "passage_exists",
    "random_forest",
    "scaled_forest",
]

Bounds = tuple[tuple[float, float], tuple[float, float]]

#: Forest-I: x of the four tree columns, metres.
FOREST_I_COLUMNS = (11.0, 13.0 + 2.0 / 3.0, 16.0 + 1.0 / 3.0, 19.0)
#: Forest-I: y of the trees in the columns with four trees and in those with three.
FOREST_I_ROWS = ((2.5, 7.5, 12.5, 17.5), (5.0, 10.0, 15.0))
#: Forest-I: tree radius, metres.
FOREST_I_RADIUS = 1.0

#: Forest-II: number of trees, their radius (m), the x range of their centres (m).
FOREST_II_TREES = 50
FOREST_II_RADIUS = 0.4
FOREST_II_X_RANGE = (9.0, 21.0)
#: Forest-II: the seed of its layout.
FOREST_II_SEED = 2
#: Forest-II: smallest gap between two tree surfaces, or a tree and a wall, metres.
FOREST_II_MIN_GAP = 0.5

#: A ``random-SEED`` forest (:func:`make_forest`): Forest-II's parameters with another seed
#: (its x range :data:`FOREST_II_X_RANGE` and gap :data:`FOREST_II_MIN_GAP` too).
RANDOM_FOREST_PREFIX = "random-"
RANDOM_FOREST_TREES = FOREST_II_TREES
RANDOM_FOREST_RADIUS = FOREST_II_RADIUS

#: The swarm of :func:`scaled_forest` at scale 1: the paper's 300 agents in Forest-II.
SCALE_AGENTS = 300


def forest_i() -> Forest:
    """Forest-I: 14 trees of radius 1 m in four staggered columns across x in [10, 20].

    Columns at :data:`FOREST_I_COLUMNS` alternate four trees (y = 2.5, 7.5, 12.5, 17.5)
    and three (y = 5, 10, 15): straight gaps of 3 m within a column, diagonal gaps of about
    1.66 m between columns.
    """
    trees = []
    for c, x in enumerate(FOREST_I_COLUMNS):
        for y in FOREST_I_ROWS[c % 2]:
            trees.append(Circle((x, y), FOREST_I_RADIUS))
    return Forest.from_parameters(trees=trees, name="forest-i")


def random_forest(
    n_trees: int,
    radius: float,
    seed: int,
    *,
    x_range: tuple[float, float] = FOREST_II_X_RANGE,
    min_gap: float = FOREST_II_MIN_GAP,
    bounds: Any = WORKSPACE,
    name: str | None = None,
    agent_radius: float = AGENT_RADIUS,
    scale: float = 1.0,
) -> Forest:
    """A forest of ``n_trees`` trees of one radius placed at random from ``seed``.

    Centres are uniform in ``x_range`` times the workspace height (keeping ``min_gap`` from
    the walls), rejected when closer than ``2 radius + min_gap`` to another centre or when
    the tree would touch a start or goal region. The start and goal are the defaults.

    Parameters
    ----------
    n_trees : int, >= 0
    radius : float, > 0
        Tree radius, metres.
    seed : int, >= 0
        Seed of ``numpy.random.default_rng``.
    x_range : (float, float)
        Range of the tree centres' x, metres.
    min_gap : float, >= 0
        Smallest gap between tree surfaces and between a tree and a wall, metres. A gap
        wider than an agent's diameter leaves passages.
    bounds : ((x_min, y_min), (x_max, y_max))
    name : str, optional
        Defaults to ``"random-{seed}"``.
    agent_radius : float
    scale : float, > 0
        Stretches the workspace, ``x_range`` and the start and goal means by ``scale`` and
        their covariances by ``scale**2``, keeping tree and agent sizes: with
        ``scale**2`` times the trees (and agents) the densities stay those of the unscaled
        layout (the benchmarks' large swarms).

    Returns
    -------
    Forest

    Raises
    ------
    ValueError
        On bad arguments, or when the trees cannot be placed.
    """
    n_trees = check_int(n_trees, "n_trees", low=0)
    radius = check_float(radius, "radius", low=0.0, low_open=True)
    seed = check_seed(seed, allow_none=False)
    min_gap = check_float(min_gap, "min_gap", low=0.0)
    xr = check_array(x_range, "x_range", shape=(2,))
    if not xr[0] < xr[1]:
        raise ValueError(f"x_range must be two numbers with low < high; got {x_range!r}")
    k = check_float(scale, "scale", low=0.0, low_open=True)
    occupancy = OccupancyMap((), np.asarray(bounds, dtype=np.float64) * k)
    start_means = np.asarray(START_MEANS) * k
    start_covs = np.asarray(START_COVARIANCES) * k**2
    goal_means = np.asarray([GOAL_MEAN]) * k
    goal_covs = np.asarray([GOAL_COVARIANCE]) * k**2
    keep_out = [component_region(m, c) for m, c in zip(start_means, start_covs, strict=True)]
    keep_out.append(component_region(goal_means[0], goal_covs[0]))
    rng = np.random.default_rng(seed)
    xr = (float(xr[0]) * k, float(xr[1]) * k)
    trees = place_trees(rng, n_trees, radius, xr, occupancy.bounds, min_gap, keep_out)
    return Forest.from_parameters(
        trees=trees,
        start_means=start_means,
        start_covariances=start_covs,
        goal_means=goal_means,
        goal_covariances=goal_covs,
        bounds=occupancy.bounds,
        name=name if name is not None else f"random-{seed}",
        agent_radius=agent_radius,
    )


def scaled_forest(n_agents: int, seed: int = FOREST_II_SEED) -> Forest:
    """Forest-II's density of trees for ``n_agents`` agents at Forest-II's density of agents.

    ``random_forest(round(50 n / 300), 0.4, seed, min_gap=0.5, scale=sqrt(n / 300))``:
    Forest-II's tree count, radius, gap and x range with the workspace, the start and the
    goal stretched by ``sqrt(n / 300)`` (:data:`SCALE_AGENTS` agents is scale 1), so trees
    per square metre and agents per square metre of the start stay those of 300 agents in
    Forest-II. With 300 agents and the default seed the layout is Forest-II's. Named
    ``scaled-N-SEED``. The large-swarm benchmark (``benchmarks/bench_scale.py``) uses it.

    Parameters
    ----------
    n_agents : int, >= 1
    seed : int, >= 0

    Returns
    -------
    Forest
    """
    n = check_int(n_agents, "n_agents", low=1)
    seed = check_seed(seed, allow_none=False)
    return random_forest(
        round(FOREST_II_TREES * n / SCALE_AGENTS),
        FOREST_II_RADIUS,
        seed,
        x_range=FOREST_II_X_RANGE,
        min_gap=FOREST_II_MIN_GAP,
        scale=math.sqrt(n / SCALE_AGENTS),
        name=f"scaled-{n}-{seed}",
    )


def forest_ii() -> Forest:
    """Forest-II: 50 trees of radius 0.4 m at random (seed :data:`FOREST_II_SEED`).

    Centres in x in [9, 21] with gaps of at least :data:`FOREST_II_MIN_GAP` m between tree
    surfaces, five times an agent's diameter.
    """
    return random_forest(
        FOREST_II_TREES,
        FOREST_II_RADIUS,
        FOREST_II_SEED,
        x_range=FOREST_II_X_RANGE,
        min_gap=FOREST_II_MIN_GAP,
        name="forest-ii",
    )


#: Named forests: name -> a function of no arguments that builds the layout.
FORESTS: Mapping[str, Callable[[], Forest]] = MappingProxyType(
    {"forest-i": forest_i, "forest-ii": forest_ii}
)


def parse_forest_name(name: Any) -> tuple[str, Any]:
    """Which forest a name means, without building it: what :func:`make_forest` reads.

    Parameters
    ----------
    name : str
        A registered forest (:data:`FORESTS`); ``random-SEED`` with SEED an integer >= 0;
        or the path of an existing forest ``.json`` file.

    Returns
    -------
    ("registered", str) or ("random", int) or ("file", pathlib.Path)

    Raises
    ------
    ValueError
        For anything else, naming the accepted forms; for a ``.json`` path that is not a file.
    """
    if not isinstance(name, str):
        raise ValueError(f"forest must be a name or a path; got {name!r}")
    if name in FORESTS:
        return "registered", name
    seed = name.removeprefix(RANDOM_FOREST_PREFIX)
    if name.startswith(RANDOM_FOREST_PREFIX) and seed.isascii() and seed.isdigit():
        return "random", int(seed)
    if name.endswith(".json"):
        if not Path(name).is_file():
            raise ValueError(f"forest file {name!r} does not exist")
        return "file", Path(name)
    raise ValueError(
        f"unknown forest {name!r}: use one of {', '.join(FORESTS)}, {RANDOM_FOREST_PREFIX}SEED "
        "(an integer seed >= 0) or the path of a forest .json file"
    )


def make_forest(name: Any) -> Forest:
    """The forest a name means (see :func:`parse_forest_name` for the accepted forms).

    A registered name builds that forest; ``random-SEED`` builds
    ``random_forest(RANDOM_FOREST_TREES, RANDOM_FOREST_RADIUS, SEED)`` (Forest-II's x range
    and gap, named ``random-SEED``); a ``.json`` path is :func:`load`-ed.

    Raises
    ------
    ValueError
        For a name of no accepted form, or a file that is not a possible forest.
    """
    kind, value = parse_forest_name(name)
    if kind == "registered":
        return FORESTS[value]()
    if kind == "random":
        return random_forest(
            RANDOM_FOREST_TREES,
            RANDOM_FOREST_RADIUS,
            value,
            x_range=FOREST_II_X_RANGE,
            min_gap=FOREST_II_MIN_GAP,
        )
    return load(value)
