"""Pictures of the swarm: matplotlib frames (trees, agents, planned density, goal), GIFs.

:class:`ForestRenderer` draws on one matplotlib figure that it keeps between frames and
returns an ``(height, width, 3)`` uint8 array (the env's ``rgb_array`` mode). In ``human``
mode it opens a pyplot window where the backend can show one, and otherwise warns once and
draws off screen. :func:`write_gif` writes frames to a GIF with Pillow;
:func:`record_episode` runs a policy in an ``rgb_array`` env and writes the GIF.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle as CirclePatch
from matplotlib.patches import Ellipse as EllipsePatch

from planners.validation import check_float, check_int, check_seed
from swarm_env.forests import Forest

__all__ = ["ForestRenderer", "forest_figure", "record_episode", "write_gif"]

#: Colours of the pictures.
TREE_COLOUR = "#3b7a3b"
AGENT_COLOUR = "#1f4e9c"
GOAL_COLOUR = "#d9480f"
DENSITY_CMAP = "Oranges"


def _interactive_backend() -> bool:
    backend = matplotlib.get_backend().lower()
    return backend not in {"agg", "pdf", "ps", "svg", "cairo", "template"} and "inline" not in (
        backend
    )


def _draw_goal_regions(ax: Any, forest: Forest, **style: Any) -> None:
    """Dashed 2- and 3-sigma ellipses of each goal component (3 sigma: the success region)."""
    for mean, cov in zip(forest.goal.means_, forest.goal.covariances_, strict=True):
        vals, vecs = np.linalg.eigh(cov)
        angle = np.degrees(np.arctan2(vecs[1, 0], vecs[0, 0]))
        for sigmas in (2.0, 3.0):
            w, h = 2 * sigmas * np.sqrt(vals)
            ax.add_patch(
                EllipsePatch(
                    mean, w, h, angle=angle, fill=False, ls="--", color=GOAL_COLOUR, **style
                )
            )


class ForestRenderer:
    """Draws a forest, its agents, the planned density and the goal region.

    Parameters
    ----------
    forest : Forest
    human : bool
        Show frames in a pyplot window (when the backend has a display).
    width_inches : float
        Figure width; the height follows the workspace's aspect ratio.
    dpi : int
    """

    def __init__(
        self, forest: Forest, *, human: bool = False, width_inches: float = 6.0, dpi: int = 80
    ):
        self.forest = forest
        (x0, y0), (x1, y1) = forest.bounds
        self.extent = (x0, x1, y0, y1)
        height = width_inches * (y1 - y0) / (x1 - x0) + 0.4
        self.human = human and _interactive_backend()
        if human and not self.human:
            warnings.warn(
                f"render_mode='human' needs an interactive matplotlib backend; the backend is "
                f"{matplotlib.get_backend()!r}, so frames are drawn off screen",
                stacklevel=3,
            )
        if self.human:
            import matplotlib.pyplot as plt

            self.figure = plt.figure(figsize=(width_inches, height), dpi=dpi)
        else:
            self.figure = Figure(figsize=(width_inches, height), dpi=dpi)
            FigureCanvasAgg(self.figure)
        ax = self.figure.add_axes((0.02, 0.02, 0.96, 0.88))
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        self.axes = ax
        self._image = ax.imshow(
            np.zeros((2, 2)),
            extent=self.extent,
            origin="lower",
            cmap=matplotlib.colormaps[DENSITY_CMAP].with_extremes(bad=(0, 0, 0, 0)),
            alpha=0.8,
            vmin=0.0,
            vmax=1.0,
            zorder=0,
            visible=False,
        )
        for tree in forest.trees:
            ax.add_patch(CirclePatch(tree.center, tree.radius, color=TREE_COLOUR, zorder=2))
        _draw_goal_regions(ax, forest, lw=1.0, zorder=3)
        # Agents drawn as markers of their true diameter in points.
        points_per_metre = (
            self.figure.get_figwidth() * 0.96 * 72.0 / (x1 - x0)
        )  # axes width in points / workspace width
        diameter = max(2.0 * forest.agent_radius * points_per_metre, 1.5)
        self._agents = ax.scatter(
            [], [], s=diameter**2, c=AGENT_COLOUR, edgecolors="none", zorder=4
        )
        self._title = ax.set_title("", fontsize=9)

    def draw(
        self, positions: np.ndarray, reference: np.ndarray | None = None, title: str = ""
    ) -> np.ndarray:
        """Draw one frame and return it.

        Parameters
        ----------
        positions : ndarray, shape (n_agents, 2)
        reference : ndarray, shape (ny, nx), optional
            The planned density on an even grid over the workspace (row 0 at y_min).
        title : str

        Returns
        -------
        ndarray, shape (height, width, 3) of uint8
        """
        self._agents.set_offsets(np.asarray(positions))
        if reference is not None:
            top = float(np.max(reference))
            scaled = np.asarray(reference) / (top if top > 0 else 1.0)
            # Below 1% of the peak is left transparent, so the background stays white.
            self._image.set_data(np.ma.masked_less(scaled, 0.01))
            self._image.set_visible(True)
        else:
            self._image.set_visible(False)
        self._title.set_text(title)
        canvas = self.figure.canvas
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()

    def show(self) -> None:
        """Refresh the window (human mode)."""
        if self.human:
            import matplotlib.pyplot as plt

            plt.pause(0.001)

    def close(self) -> None:
        """Release the figure."""
        if self.human:
            import matplotlib.pyplot as plt

            plt.close(self.figure)
        self.figure = None


def write_gif(frames: Sequence[np.ndarray], path: str | Path, fps: float = 10.0) -> Path:
    """Write RGB frames to an animated GIF with Pillow.

    Parameters
    ----------
    frames : sequence of ndarray, each shape (height, width, 3) uint8
    path : str or Path
    fps : float, > 0

    Returns
    -------
    Path
    """
    from PIL import Image

    if len(frames) == 0:
        raise ValueError("write_gif needs at least one frame")
    fps = check_float(fps, "fps", low=0.0, low_open=True)
    images = []
    for i, frame in enumerate(frames):
        arr = np.asarray(frame)
        if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
            raise ValueError(
                f"frames[{i}] must be an (height, width, 3) uint8 array; got shape "
                f"{arr.shape} and dtype {arr.dtype}"
            )
        images.append(Image.fromarray(arr))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return path


def record_episode(
    env: Any,
    policy: Callable[[dict[str, np.ndarray]], dict[str, Any]],
    path: str | Path,
    *,
    seed: int | None = None,
    every: int = 1,
    max_frames: int = 500,
    fps: float = 10.0,
) -> Path:
    """Run one episode of an ``rgb_array`` env with a policy and write it as a GIF.

    Parameters
    ----------
    env : ForestEnv
        Made with ``render_mode="rgb_array"``.
    policy : callable
        ``actions = policy(observations)``.
    path : str or Path
    seed : int, optional
    every : int, >= 1
        Keep one frame every ``every`` control periods.
    max_frames : int, >= 1
    fps : float, > 0

    Returns
    -------
    Path
    """
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError("record_episode needs an env made with render_mode='rgb_array'")
    # Checked before the episode is run, not after.
    every = check_int(every, "every", low=1)
    max_frames = check_int(max_frames, "max_frames", low=1)
    check_float(fps, "fps", low=0.0, low_open=True)
    observations, _ = env.reset(seed=seed)
    frames = [env.render()]
    step = 0
    while env.agents and len(frames) < max_frames:
        observations, *_ = env.step(policy(observations))
        step += 1
        if step % every == 0 or not env.agents:
            frames.append(env.render())
    return write_gif(frames, path, fps=fps)


def forest_figure(
    forests: Sequence[Forest],
    path: str | Path,
    *,
    n_samples: int = 300,
    seed: int = 0,
    dpi: int = 100,
) -> Path:
    """Draw forests side by side with start samples and goal regions; write a PNG.

    Each panel shows the trees, ``n_samples`` points drawn from the start mixture (the
    swarm's initial distribution) and the goal component's 2- and 3-sigma ellipses.

    Parameters
    ----------
    forests : sequence of Forest
    path : str or Path
    n_samples : int, >= 1
    seed : int, >= 0
    dpi : int, >= 1

    Returns
    -------
    Path
    """
    if not forests:
        raise ValueError("forest_figure needs at least one forest")
    n_samples = check_int(n_samples, "n_samples", low=1)
    seed = check_seed(seed, allow_none=False)
    dpi = check_int(dpi, "dpi", low=1)
    figure = Figure(figsize=(4.2 * len(forests), 3.1), dpi=dpi)
    FigureCanvasAgg(figure)
    for i, forest in enumerate(forests):
        ax = figure.add_subplot(1, len(forests), i + 1)
        (x0, y0), (x1, y1) = forest.bounds
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_title(f"{forest.name}: {len(forest.trees)} trees", fontsize=9)
        ax.tick_params(labelsize=7)
        for tree in forest.trees:
            ax.add_patch(CirclePatch(tree.center, tree.radius, color=TREE_COLOUR))
        X, _ = forest.start.sample(n_samples, random_state=seed)
        ax.scatter(X[:, 0], X[:, 1], s=1.5, c=AGENT_COLOUR, edgecolors="none")
        _draw_goal_regions(ax, forest, lw=0.8)
    figure.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    return path
