"""The env's rendering figure: drawn on demand, closed by ``close``, never pickled.

:class:`RenderSupport` is a mixin of :class:`~swarm_env.forest_env.ForestEnv`. ``render``
opens a :class:`~swarm_env.rendering.ForestRenderer` at its first call (matplotlib is
imported then, not with the env) and draws the agents and the planned density on it;
``close`` shuts it; a pickled or deep-copied env leaves it behind, and the copy opens its
own when it first renders. The env supplies ``render_mode``, ``forest``, ``world``, ``t``,
``config``, ``trajectory``, ``_pull_field``, ``_renderer`` (None until the first render),
``_require_reset`` and ``_reference_index``.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

__all__ = ["RenderSupport"]


class RenderSupport:
    """``render`` and ``close`` over one lazily opened figure, which pickling drops."""

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """An RGB image (rgb_array) or a window (human); see :mod:`swarm_env.rendering`.

        ``mode`` is accepted and ignored (RLlib's ``ParallelPettingZooEnv.render()`` passes
        one): the env renders in its ``render_mode``.
        """
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; returning None")
            return None
        self._require_reset()
        if self._renderer is None:
            from swarm_env.rendering import ForestRenderer

            self._renderer = ForestRenderer(self.forest, human=self.render_mode == "human")
        frame = self._renderer.draw(
            self.world.positions,
            reference=self._reference_grid(),
            title=f"{self.forest.name}   t = {self.t * self.config.control_period:.1f} s",
        )
        if self.render_mode == "human":
            self._renderer.show()
            return None
        return frame

    def _reference_grid(self):
        if self.trajectory is None:
            return None
        return self._pull_field.density_grid(self._reference_index(self.t))

    def close(self) -> None:
        """Close the rendering window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- pickling -------------------------------------------------------------------------

    def __getstate__(self) -> dict[str, Any]:
        """Everything but the rendering figure, which the copy recreates when it renders."""
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state
