import numpy as np
import pytest
from PIL import Image

from swarm_env import forest_i, forest_v0, record_episode, write_gif
from swarm_env.rendering import ForestRenderer


def test_write_gif_round_trip(tmp_path):
    frames = [np.full((10, 12, 3), v, dtype=np.uint8) for v in (0, 128, 255)]
    path = write_gif(frames, tmp_path / "a.gif", fps=5)
    with Image.open(path) as im:
        assert im.n_frames == 3
        assert im.size == (12, 10)
        im.seek(2)
        assert np.asarray(im.convert("RGB"))[0, 0].tolist() == [255, 255, 255]


@pytest.mark.parametrize(
    ("frames", "match"),
    [([], "at least one frame"), ([np.zeros((4, 4), dtype=np.uint8)], r"frames\[0\]")],
)
def test_write_gif_bad_frames(tmp_path, frames, match):
    with pytest.raises(ValueError, match=match):
        write_gif(frames, tmp_path / "b.gif")


def test_record_episode(tmp_path):
    env = forest_v0.parallel_env(n_agents=5, max_steps=6, render_mode="rgb_array")
    path = record_episode(
        env, lambda obs: {a: np.array([1.0, 0.0]) for a in obs}, tmp_path / "ep.gif", seed=0
    )
    with Image.open(path) as im:
        assert im.n_frames == 7  # the reset frame and one per step


def test_record_episode_needs_rgb_array(tmp_path):
    env = forest_v0.parallel_env(n_agents=2)
    with pytest.raises(ValueError, match="rgb_array"):
        record_episode(env, lambda obs: obs, tmp_path / "x.gif")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"every": 0}, "every must be an integer >= 1"),
        ({"every": 1.5}, "every must be an integer >= 1"),
        ({"max_frames": 0}, "max_frames must be an integer >= 1"),
        ({"fps": "fast"}, "fps must be a finite number > 0"),
        ({"fps": True}, "fps must be a finite number > 0"),
        ({"every": True}, "every must be an integer >= 1"),
    ],
)
def test_record_episode_bad_arguments(tmp_path, kwargs, match):
    env = forest_v0.parallel_env(n_agents=2, max_steps=3, render_mode="rgb_array")
    with pytest.raises(ValueError, match=match):
        record_episode(
            env, lambda obs: dict.fromkeys(obs, np.zeros(2)), tmp_path / "x.gif", **kwargs
        )
    assert not (tmp_path / "x.gif").exists()


def test_reference_density_is_drawn():
    renderer = ForestRenderer(forest_i())
    empty = renderer.draw(np.zeros((0, 2)))
    density = np.zeros((80, 120))
    density[30:50, 10:30] = 1.0  # a bright block on the left, away from the trees
    shown = renderer.draw(np.zeros((0, 2)), reference=density)
    assert empty.shape == shown.shape
    changed = np.any(empty != shown, axis=2)
    cols = np.flatnonzero(changed.any(axis=0))
    # The block spans x in [2.5, 7.5] m of 30 m: the changed pixels lie in the left quarter.
    assert changed.sum() > 100 and cols.max() < empty.shape[1] * 0.3


def test_forest_figure_writes_png(tmp_path):
    from swarm_env.rendering import forest_figure

    path = forest_figure([forest_i()], tmp_path / "f.png", n_samples=20)
    with Image.open(path) as im:
        assert im.format == "PNG" and im.size[0] > 100
    with pytest.raises(ValueError, match="at least one forest"):
        forest_figure([], tmp_path / "g.png")
    with pytest.raises(ValueError, match="n_samples must be an integer >= 1"):
        forest_figure([forest_i()], tmp_path / "g.png", n_samples=0)
