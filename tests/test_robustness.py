"""The robustness suite (agents.robustness): its cases, and one short episode's row."""

import numpy as np
import pytest

from agents.benchmark import SUITE, VALIDATION_SUITE
from agents.robustness import (
    CONTROLLERS,
    ROBUSTNESS_SUITE,
    STRENGTHS,
    disturbance,
    robustness_episode,
    summarise_robustness,
)
from swarm_env.shield import ShieldConfig


def test_the_suite_crosses_held_out_layouts_with_every_disturbance_at_two_strengths():
    layouts = {c.layout for c in ROBUSTNESS_SUITE.cases}
    assert 2 <= len(layouts) <= 3 and layouts <= set(SUITE.layouts)
    assert not layouts & set(VALIDATION_SUITE.layouts)
    assert ROBUSTNESS_SUITE.episode_seeds == SUITE.episode_seeds
    assert len(ROBUSTNESS_SUITE.cases) == len(layouts) * 2 * len(STRENGTHS)
    for name, (weak, strong) in STRENGTHS.items():
        assert 0 < weak < strong
        (config,) = disturbance(name, strong).values()
        assert config.active
    strong = ROBUSTNESS_SUITE.subset(disturbances=("wind",), strengths=(1,))
    assert {c.strength for c in strong.cases} == {STRENGTHS["wind"][1]}
    with pytest.raises(ValueError, match="disturbance"):
        disturbance("hail", 1.0)


def test_a_row_counts_safety_and_working_agents_from_the_episode():
    case = ROBUSTNESS_SUITE.subset(disturbances=("failures",), strengths=(1,)).cases[0]
    row = robustness_episode(case, 3, CONTROLLERS[1], n_agents=30, max_steps=40)
    assert row["episode_steps"] == 40 and not row["success"]
    assert 0.0 <= row["safety_rate"] <= 1.0 and 0.0 <= row["working_in_goal"] <= 1.0
    assert row["replan_seconds"] > 0  # re-planned at 20 and 40
    summary = summarise_robustness([row, {**row, "success": True, "final_w2": 0.0}])
    (only,) = summary
    assert only["episodes"] == 2 and only["success_rate"] == 0.5
    np.testing.assert_allclose(only["final_w2"], row["final_w2"] / 2)


def test_the_learned_rows_run_the_shipped_policy_in_the_env_it_records():
    case = ROBUSTNESS_SUITE.subset(disturbances=("goal_shift",), strengths=(1,)).cases[0]
    learned = [c for c in CONTROLLERS if c[1] == "pretrained"]
    assert len(learned) == 2
    for controller in learned:  # open loop and closed loop, with the shield and without
        row = robustness_episode(case, 3, controller, n_agents=12, max_steps=5)
        assert row["env"] == "forest_residual_v1" and row["episode_steps"] == 5
        row = robustness_episode(case, 3, controller, 12, 5, shield=ShieldConfig())
        assert row["shield"] and row["episode_steps"] == 5


def test_the_workers_set_torch_s_threads_by_the_rule_or_as_asked():
    from agents.robustness import RobustnessSuite, run_robustness
    from agents.torch_threads import torch_threads

    case = ROBUSTNESS_SUITE.subset(disturbances=("sensing_noise",), strengths=(0,)).cases[0]
    suite = RobustnessSuite("tiny", (case,), (3,))
    controllers = (CONTROLLERS[0], CONTROLLERS[2])  # the paper's (no torch), the shipped
    kw = dict(n_agents=12, max_steps=3, progress=False)
    asked = run_robustness(suite, controllers, workers=2, torch_threads=1, **kw)
    assert [r["torch_threads"] for r in asked] == [None, 1]
    import torch

    before = torch.get_num_threads()
    try:  # one process: the rule gives it every core
        rule = run_robustness(suite, controllers[1:], workers=1, **kw)
    finally:
        torch.set_num_threads(before)
    assert rule[0]["torch_threads"] == torch_threads(None, workers=1)


def test_a_failed_episode_stops_the_suite_naming_it():
    from agents.robustness import RobustnessSuite, run_robustness

    case = ROBUSTNESS_SUITE.subset(disturbances=("wind",), strengths=(0,)).cases[0]
    suite = RobustnessSuite("tiny", (case,), (3, 4, 5))
    broken = ("nobody", "no-such-policy", 0)
    with pytest.raises(ValueError, match=r"tiny: the episode .* / wind 0.5 / seed \d / nobody"):
        run_robustness(suite, (broken,), workers=2, n_agents=12, max_steps=3, progress=False)


def test_the_command_knows_the_suite_by_its_name():
    from snmm_swarm.benchmark import ROBUSTNESS
    from snmm_swarm.robustness import format_ranking

    assert ROBUSTNESS == ROBUSTNESS_SUITE.name
    row = dict(disturbance="wind", strength=0.6, controller="paper open loop")
    table = format_ranking(
        [
            {
                **row,
                **dict.fromkeys(
                    [
                        "success_rate",
                        "episode_steps",
                        "tree_contacts",
                        "agent_contacts",
                        "safety_rate",
                        "final_w2",
                        "working_in_goal",
                    ],
                    0.5,
                ),
            }
        ]
    )
    assert "paper open loop" in table and "0.500" in table


def test_a_shielded_row_says_so_and_the_paper_s_rows_run_alone():
    from snmm_swarm.robustness import controllers_for
    from swarm_env.shield import ShieldConfig

    case = ROBUSTNESS_SUITE.subset(disturbances=("wind",), strengths=(0,)).cases[0]
    bare = robustness_episode(case, 3, CONTROLLERS[0], n_agents=30, max_steps=15)
    worn = robustness_episode(
        case, 3, CONTROLLERS[0], n_agents=30, max_steps=15, shield=ShieldConfig()
    )
    assert not bare["shield"] and bare["controller"] == "paper open loop"
    assert worn["shield"] and worn["controller"] == "paper open loop +shield"
    learned, paper = controllers_for("baseline", learned=False)
    assert learned == "pretrained" and [c[1] for c in paper] == ["baseline", "baseline"]
    _, both = controllers_for("my.zip")
    assert [c[1] for c in both] == ["baseline", "baseline", "my.zip", "my.zip"]
