"""snmm-swarm vlsr (snmm_swarm.experiments.vlsr): a scaled forest crossed on the array path."""

import json
import math

import pytest

from snmm_swarm.cli import main
from snmm_swarm.experiments.vlsr import default_max_steps


def test_the_step_budget_grows_with_the_crossing():
    assert default_max_steps(300) == 600 and default_max_steps(1200) == 1200


def test_300_agents_cross_to_success_and_the_outputs_agree(tmp_path, capsys):
    """The whole command at the paper's size: success, and a JSON consistent with itself."""
    from PIL import Image

    paths = {k: tmp_path / "out" / f"vlsr.{k}" for k in ("png", "gif", "json")}
    argv = ["vlsr", "--n-agents", "300", "--frames", "3", "--quiet"]
    for flag, key in (("--figure", "png"), ("--gif", "gif"), ("--json", "json")):
        argv += [flag, str(paths[key])]
    assert main(argv) == 0
    out = capsys.readouterr().out
    s = json.loads(paths["json"].read_text())
    assert f"success: yes after {s['steps']} control periods" in out
    assert (s["n_agents"], s["n_trees"], s["max_steps"]) == (300, 50, 600)
    assert s["success"] is True and s["in_goal"] >= 0.95 and s["steps"] < s["max_steps"]
    assert s["planner_steps"] > 0 and s["reset_seconds"] > 0
    for key in ("controller_ms", "env_step_ms", "step_ms"):
        t = s[key]
        assert 0 < t["median"] <= t["p90"] and t["mean"] > 0
    assert s["step_ms"]["median"] >= s["controller_ms"]["median"]
    assert s["real_time_factor"] == pytest.approx(100.0 / s["step_ms"]["median"])
    assert s["tree_contacts"] >= 0 and s["agent_contacts"] >= 0
    assert s["max_tree_penetration"] < 0.01
    assert 0 < s["length_mean"] <= s["steps"] * 0.1 * 1.0  # at most 1 m/s
    assert math.isfinite(s["final_distance"]) and s["peak_rss_mb"] > 0
    with Image.open(paths["gif"]) as gif:
        assert gif.n_frames == s["frames"] == 3
    with Image.open(paths["png"]) as png:
        assert png.size[0] > 600
