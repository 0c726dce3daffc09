"""The :class:`Forest`: a walled workspace, its trees, the swarm's start mixture and its goal.

A :class:`Forest` checks on construction that its layout is possible: every tree lies
inside the workspace, no tree touches the start or goal region (the 2-sigma ellipse of a
component, see :func:`~swarm_env.passages.component_region`), and some passage wider than
an agent joins every start component to every goal component (see
:func:`~swarm_env.passages.passage_exists`). It saves to and loads from JSON. The named
layouts and the random ones are in :mod:`swarm_env.forests`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planners.obstacles import Circle
from planners.occupancy import OccupancyMap
from planners.serialization import load_json, save_json
from planners.snmm import SkewNormalMixture
from planners.validation import check_float
from swarm_env.passages import (
    PASSAGE_RESOLUTION,
    REGION_SIGMAS,
    passage_exists,
    trees_in_region,
)
from swarm_env.world import AGENT_RADIUS

__all__ = [
    "GOAL_COVARIANCE",
    "GOAL_MEAN",
    "QUADRATURE_RESOLUTION",
    "START_COVARIANCES",
    "START_MEANS",
    "START_WEIGHTS",
    "WORKSPACE",
    "Forest",
    "load",
]

Bounds = tuple[tuple[float, float], tuple[float, float]]

#: The workspace ((x_min, y_min), (x_max, y_max)) in metres.
WORKSPACE: Bounds = ((0.0, 0.0), (30.0, 20.0))
#: Weights of the start mixture's two components.
START_WEIGHTS = (0.5, 0.5)
#: Means of the start mixture's components, metres.
START_MEANS = ((4.0, 7.0), (4.0, 13.0))
#: Covariances of the start mixture's components, m^2.
START_COVARIANCES = (((1.0, 0.0), (0.0, 1.5)), ((1.0, 0.0), (0.0, 1.5)))
#: Mean of the goal component, metres.
GOAL_MEAN = (26.0, 10.0)
#: Covariance of the goal component, m^2.
GOAL_COVARIANCE = ((1.0, 0.0), (0.0, 2.0))
#: Grid spacing (m) of the quadrature on which the start and goal mixtures are normalised.
QUADRATURE_RESOLUTION = 0.1


def _mixture_parameters(model: SkewNormalMixture) -> dict[str, list]:
    return {
        "weights": np.asarray(model.weights_, dtype=np.float64).tolist(),
        "means": np.asarray(model.means_, dtype=np.float64).tolist(),
        "covariances": np.asarray(model.covariances_, dtype=np.float64).tolist(),
    }


@dataclass(frozen=True, eq=False)
class Forest:
    """A workspace with trees, the swarm's start mixture and its goal.

    Build one with :meth:`from_parameters` (or :func:`forest_i`, :func:`forest_ii`,
    :func:`random_forest`, :func:`load`); the mixtures then share the trees' occupancy map.

    Parameters
    ----------
    bounds : ((x_min, y_min), (x_max, y_max))
        The walled workspace, metres.
    trees : tuple of Circle
        The trees, each wholly inside the workspace.
    start : SkewNormalMixture
        The swarm's initial distribution, on the map ``OccupancyMap(trees, bounds)``.
    goal : SkewNormalMixture
        The target distribution (the paper's single BRF-SN), on the same map.
    name : str
        A label for figures and tables.
    agent_radius : float
        The agent radius for which the passage check was made, metres.

    Raises
    ------
    ValueError
        If a tree leaves the workspace, a tree overlaps the region of a start or goal
        component (its 2-sigma ellipse), a component's mean lies outside the workspace, the
        mixtures are not on this forest's map, or no passage wider than an agent joins
        every start mean to every goal mean.
    """

    bounds: Bounds
    trees: tuple[Circle, ...]
    start: SkewNormalMixture
    goal: SkewNormalMixture
    name: str = "forest"
    agent_radius: float = AGENT_RADIUS

    def __post_init__(self) -> None:
        occupancy = OccupancyMap(tuple(self.trees), self.bounds)  # validates bounds, trees
        object.__setattr__(self, "bounds", occupancy.bounds)
        object.__setattr__(self, "trees", occupancy.obstacles)
        if not isinstance(self.name, str):
            raise ValueError(f"Forest.name must be a string; got {self.name!r}")
        radius = check_float(self.agent_radius, "Forest.agent_radius", low=0.0, low_open=True)
        object.__setattr__(self, "agent_radius", radius)
        (x0, y0), (x1, y1) = self.bounds
        for i, tree in enumerate(self.trees):
            if not isinstance(tree, Circle):
                raise ValueError(f"Forest.trees[{i}] must be a planners.Circle; got {tree!r}")
            (lx, ly), (hx, hy) = tree.bounding_box()
            if lx < x0 or ly < y0 or hx > x1 or hy > y1:
                raise ValueError(
                    f"Forest.trees[{i}] (center {tree.center}, radius {tree.radius}) reaches "
                    f"outside the workspace {self.bounds}"
                )
        for role in ("start", "goal"):
            model = getattr(self, role)
            if not isinstance(model, SkewNormalMixture):
                raise ValueError(
                    f"Forest.{role} must be a planners.SkewNormalMixture; got {model!r}"
                )
            occ = model.occupancy
            if (
                tuple(occ.obstacles) != self.trees
                or tuple(occ.bounds) != self.bounds
                or occ.softness != 0.0
                or occ.is_grid
            ):
                raise ValueError(
                    f"Forest.{role} must be defined on this forest's occupancy map "
                    "(its trees and bounds, binary Q); build forests with Forest.from_parameters"
                )
            # to_dict (which is also the plan cache's key) records no resolution: it is fixed.
            if model.resolution != QUADRATURE_RESOLUTION:
                raise ValueError(
                    f"Forest.{role} must be normalised on the forest's grid "
                    f"(resolution={QUADRATURE_RESOLUTION}); got resolution={model.resolution!r}"
                )
            means = np.asarray(model.means_, dtype=np.float64)
            covs = np.asarray(model.covariances_, dtype=np.float64)
            for k, (mean, cov) in enumerate(zip(means, covs, strict=True)):
                if not occupancy.in_bounds(mean)[0]:
                    raise ValueError(
                        f"Forest.{role} component {k} has its mean {mean.tolist()} outside "
                        f"the workspace {self.bounds}"
                    )
                hits = trees_in_region(self.trees, mean, cov)
                if hits.size:
                    t = self.trees[hits[0]]
                    raise ValueError(
                        f"Forest.trees[{hits[0]}] (center {t.center}, radius {t.radius}) "
                        f"overlaps the {role} region: the {REGION_SIGMAS:g}-sigma ellipse of "
                        f"{role} component {k} (mean {mean.tolist()}); {hits.size} tree(s) "
                        "overlap it"
                    )
        if not passage_exists(self.trees, self.bounds, self.start.means_, self.goal.means_, radius):
            raise ValueError(
                f"Forest {self.name!r}: no passage wider than an agent (radius {radius} m, "
                f"grid {PASSAGE_RESOLUTION} m) joins every start mean to every goal mean"
            )

    # -- construction -------------------------------------------------------------------

    @classmethod
    def from_parameters(
        cls,
        *,
        trees: Any,
        start_means: Any = START_MEANS,
        start_covariances: Any = START_COVARIANCES,
        start_weights: Any = START_WEIGHTS,
        goal_means: Any = (GOAL_MEAN,),
        goal_covariances: Any = (GOAL_COVARIANCE,),
        goal_weights: Any = (1.0,),
        bounds: Any = WORKSPACE,
        name: str = "forest",
        agent_radius: float = AGENT_RADIUS,
    ) -> Forest:
        """A forest whose start and goal mixtures live on the trees' occupancy map.

        Parameters
        ----------
        trees : sequence of Circle
        start_means : array-like, shape (K, 2)
        start_covariances : array-like, shape (K, 2, 2)
        start_weights : array-like, shape (K,)
        goal_means : array-like, shape (K_goal, 2)
        goal_covariances : array-like, shape (K_goal, 2, 2)
        goal_weights : array-like, shape (K_goal,)
        bounds : ((x_min, y_min), (x_max, y_max))
        name : str
        agent_radius : float

        Returns
        -------
        Forest
        """
        trees = tuple(trees)
        for i, tree in enumerate(trees):
            if not isinstance(tree, Circle):
                raise ValueError(f"trees[{i}] must be a planners.Circle; got {tree!r}")
        occupancy = OccupancyMap(trees, bounds)
        mixtures = {}
        for role, weights, means, covariances in (
            ("start", start_weights, start_means, start_covariances),
            ("goal", goal_weights, goal_means, goal_covariances),
        ):
            try:
                mixtures[role] = SkewNormalMixture.from_parameters(
                    weights,
                    means,
                    covariances,
                    occupancy=occupancy,
                    resolution=QUADRATURE_RESOLUTION,
                )
            except ValueError as exc:
                raise ValueError(f"Forest.{role} on these trees and bounds: {exc}") from exc
        start, goal = mixtures["start"], mixtures["goal"]
        return cls(
            bounds=occupancy.bounds,
            trees=trees,
            start=start,
            goal=goal,
            name=name,
            agent_radius=agent_radius,
        )

    # -- queries ------------------------------------------------------------------------

    @property
    def occupancy(self) -> OccupancyMap:
        """The trees' occupancy map (binary skewing function), shared by start and goal."""
        return self.start.occupancy

    @property
    def tree_centers(self) -> np.ndarray:
        """Tree centres, shape (n_trees, 2)."""
        return np.array([t.center for t in self.trees], dtype=np.float64).reshape(-1, 2)

    @property
    def tree_radii(self) -> np.ndarray:
        """Tree radii, shape (n_trees,)."""
        return np.array([t.radius for t in self.trees], dtype=np.float64)

    # -- serialisation ------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description; :meth:`from_dict` reads it back."""
        return {
            "name": self.name,
            "bounds": [list(self.bounds[0]), list(self.bounds[1])],
            "agent_radius": self.agent_radius,
            "trees": [t.to_dict() for t in self.trees],
            "start": _mixture_parameters(self.start),
            "goal": _mixture_parameters(self.goal),
        }

    @classmethod
    def from_dict(cls, data: Any) -> Forest:
        """Read the dictionary written by :meth:`to_dict`.

        Raises
        ------
        ValueError
            On missing or unknown keys, trees that are not circles, or an impossible layout.
        """
        if not isinstance(data, dict):
            raise ValueError(f"a forest must be a JSON object; got {type(data).__name__}")
        required = {"bounds", "trees", "start", "goal"}
        known = required | {"name", "agent_radius"}
        missing, unknown = required - set(data), set(data) - known
        if missing:
            raise ValueError(f"a forest needs the keys {sorted(missing)}")
        if unknown:
            raise ValueError(f"unknown forest keys {sorted(unknown)}; expected {sorted(known)}")
        if not isinstance(data["trees"], list):
            raise ValueError(f"forest 'trees' must be a list; got {data['trees']!r}")
        trees = []
        for i, t in enumerate(data["trees"]):
            if not isinstance(t, dict) or t.get("kind") != "circle":
                raise ValueError(f"forest trees[{i}] must be a circle object; got {t!r}")
            fields = {k: v for k, v in t.items() if k != "kind"}
            if set(fields) != {"center", "radius"}:
                raise ValueError(
                    f"forest trees[{i}] needs exactly 'center' and 'radius'; got {sorted(fields)}"
                )
            trees.append(Circle(**fields))
        mixtures = {}
        for role in ("start", "goal"):
            m = data[role]
            if not isinstance(m, dict) or set(m) != {"weights", "means", "covariances"}:
                raise ValueError(
                    f"forest '{role}' must be an object with exactly 'weights', 'means' and "
                    f"'covariances'; got {m!r}"
                )
            mixtures[role] = m
        return cls.from_parameters(
            trees=trees,
            start_means=mixtures["start"]["means"],
            start_covariances=mixtures["start"]["covariances"],
            start_weights=mixtures["start"]["weights"],
            goal_means=mixtures["goal"]["means"],
            goal_covariances=mixtures["goal"]["covariances"],
            goal_weights=mixtures["goal"]["weights"],
            bounds=data["bounds"],
            name=data.get("name", "forest"),
            agent_radius=data.get("agent_radius", AGENT_RADIUS),
        )

    def save(self, path: str | Path) -> None:
        """Write the layout to ``path`` as JSON (atomically)."""
        save_json(path, self.to_dict(), indent=1)

    @classmethod
    def load(cls, path: str | Path) -> Forest:
        """Read a layout written by :meth:`save` (see :func:`load`)."""
        return load(path)


def load(path: str | Path) -> Forest:
    """Read a forest layout written by :meth:`Forest.save`.

    Raises
    ------
    ValueError
        Naming the file (and the field at fault): it cannot be read, is not strict UTF-8
        JSON (:func:`planners.serialization.read_json`), or is not a possible forest.
    """
    return load_json(path, "forest", Forest.from_dict)
