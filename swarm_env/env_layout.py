"""The layout a forest env's episode runs on: set, checked, and drawn anew at a reset.

A mixin of :class:`swarm_env.forest_env.ForestEnv`: ``_set_forest`` makes a
:class:`~swarm_env.forests.Forest` the env's layout (its tree index, goal region and no plan
yet); ``_next_forest`` draws the next episode's layout with ``forest="random"``, every
``layout_reuse``-th reset since the last seeded one (the manual's ``forest`` entry).
"""

from __future__ import annotations

from swarm_env.egocentric import PlannedComponents
from swarm_env.forests import Forest
from swarm_env.layouts import RandomForestSpec, sample_training_forest
from swarm_env.reference import Regions
from swarm_env.scenario import GOAL_REGION_SIGMAS
from swarm_env.sensing import TreeIndex

__all__ = ["LayoutSupport"]


class LayoutSupport:
    """The layout's part of :class:`swarm_env.forest_env.ForestEnv` (module notes)."""

    @property
    def random_layouts(self) -> bool:
        """``forest="random"``: a new layout at every reset."""
        return self.config.random_layouts

    @property
    def forest_spec(self) -> RandomForestSpec | None:
        """The ranges random layouts are drawn from (None for a fixed layout)."""
        return self.config.forest_spec

    def _check_forest(self, forest: Forest) -> None:
        if self.config.agent_radius > forest.agent_radius:
            raise ValueError(
                f"agent_radius={self.config.agent_radius} is larger than the radius "
                f"{forest.agent_radius} the forest {forest.name!r} was checked for"
            )

    def _set_forest(self, forest: Forest) -> None:
        """Make ``forest`` the env's layout: its tree index, goal region, no plan yet."""
        self.forest: Forest = forest
        self.trees = TreeIndex.from_trees(
            forest.trees, forest.bounds, k=max(self.config.n_tree_obs, 1)
        )
        goal = forest.goal
        self._goal_regions = Regions(goal.means_, goal.covariances_, GOAL_REGION_SIGMAS)
        self._goal_components = PlannedComponents.from_parameters(
            goal.weights_, goal.means_, goal.covariances_, goal.log_normalizers_
        )
        self.planned_trajectory = None
        self.trajectory = None
        self._pull_field = None
        self._reference_cache = None
        self._components_cache = None
        self._here_cache = None  # StateViews' views now
        self._observed_view = None  # the view the last observation read (sensing noise)

    def _next_forest(self) -> None:
        """With ``forest="random"``, draw this episode's layout from ``self.np_random``.

        Every ``layout_reuse``-th episode since the last seeded reset (see the manual).
        """
        if not self.config.random_layouts:
            return
        uses, self._layout_uses = self._layout_uses, self._layout_uses + 1
        if uses % self.config.layout_reuse:
            return
        forest = sample_training_forest(self.config.forest_spec, self.np_random)
        self._check_forest(forest)
        self.close()  # a figure drawn for the previous layout
        self._set_forest(forest)
        if self._observation.space(self) != self._observation_space:
            raise ValueError(
                f"the observation {self._observation!r:.100} has another space on the layout "
                f"{forest.name!r} than on the first: it cannot be used with forest='random'"
            )
        if self._slots() != (self.k_trees, self.k_neighbours):
            self.k_trees, self.k_neighbours = self._slots()
