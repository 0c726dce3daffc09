import json

import numpy as np
import pytest

from agents import evaluation
from planners import OccupancyMap, SkewNormalMixture
from snmm_swarm.cli import main

TINY = ["--forest", "forest-i", "--reference", "none", "--n-agents", "12", "--max-steps", "25"]


def evaluate(*args):
    return main(["evaluate", *TINY, *args])


def test_main_writes_rows_with_the_documented_keys(tmp_path, capsys):
    out = tmp_path / "rows.json"
    assert evaluate("--episodes", "2", "--seed", "3", "--json", str(out), "--quiet") == 0
    rows = json.loads(out.read_text())
    assert len(rows) == 2
    for seed, row in zip((3, 4), rows, strict=True):
        assert set(evaluation.ROW_KEYS) <= set(row)
        assert row["seed"] == seed
        assert row["forest"] == "forest-i" and row["reference"] == "none"
        assert row["policy"] == "baseline"
        assert row["steps"] is None and row["planning_seconds"] is None
        assert row["episode_steps"] == 25 and row["success"] is False  # far from the goal
        assert row["length_mean"] > 0 and row["length_std"] >= 0
        assert row["max_tree_penetration"] < 0.01
        assert row["final_distance"] > 10  # still near the start, 22 m from the goal
    printed = capsys.readouterr().out
    assert "Length m" in printed and "forest-i" in printed


def test_same_seed_same_row():
    env = evaluation.make_env("forest-i", "none", n_agents=10, max_steps=15)
    a, _ = evaluation.run_episode(env, "baseline", 5, verbose=False)
    b, _ = evaluation.run_episode(env, "baseline", 5, verbose=False)
    c, _ = evaluation.run_episode(env, "random", 5, verbose=False)
    assert a == b
    assert c["length_mean"] != a["length_mean"]


def test_snapshots_at_requested_steps():
    env = evaluation.make_env("forest-i", "none", n_agents=10, max_steps=12)
    _, snaps = evaluation.run_episode(env, "random", 1, snapshot_steps=(0, 5), verbose=False)
    assert [s[0] for s in snaps] == [0, 5, 12]
    assert all(s[1].shape == (10, 2) for s in snaps)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--forest", "forest-iii"], "argument --forest: unknown forest 'forest-iii'"),
        (["--forest", "random-x"], "argument --forest: unknown forest 'random-x'"),
        (["--reference", "snmm-xx"], "argument --reference: invalid choice: 'snmm-xx'"),
        (["--policy", "no/such/policy.zip"], "'no/such/policy.zip' does not exist"),
        (["--episodes", "0"], "argument --episodes: must be an integer >= 1; got 0"),
    ],
)
def test_bad_arguments_give_a_message_and_status_2(args, message, capsys):
    assert evaluate(*args, "--quiet") == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("forest-iii", "unknown forest 'forest-iii'"),
        ("random--1", "unknown forest 'random--1'"),
        (3, "forest must be a name or a path"),
    ],
)
def test_resolve_forest_refuses_unknown_names(name, message):
    with pytest.raises(ValueError, match=message):
        evaluation.resolve_forest(name)


def test_resolve_forest_forms(tmp_path):
    from swarm_env import FORESTS, forest_ii

    assert [evaluation.resolve_forest(n) for n in FORESTS] == list(FORESTS)
    forest = evaluation.resolve_forest("random-7")
    assert forest.name == "random-7"
    assert len(forest.trees) == 50 and set(forest.tree_radii) == {0.4}  # Forest-II's
    path = tmp_path / "f2.json"
    forest_ii().save(path)
    loaded = evaluation.resolve_forest(str(path))
    np.testing.assert_array_equal(loaded.tree_centers, forest_ii().tree_centers)


def test_references_are_the_registered_planners_and_none():
    from planners import PLANNERS

    assert evaluation.REFERENCES == (*PLANNERS, "none")
    assert [evaluation.resolve_reference(n) for n in PLANNERS] == list(PLANNERS)
    assert evaluation.resolve_reference("none") is None
    with pytest.raises(ValueError, match="unknown planner 'rrt'"):
        evaluation.resolve_reference("rrt")


def test_swarm_goal_distance_closed_form():
    occ = OccupancyMap((), ((0.0, 0.0), (30.0, 20.0)))
    goal = SkewNormalMixture.from_parameters(
        [1.0], [[20.0, 10.0]], [[[1.0, 0.0], [0.0, 2.0]]], occupancy=occ
    )
    # four points whose sample mean and (ddof=1) covariance are exactly the goal's
    a, b = np.sqrt(1.5), np.sqrt(3.0)
    X = np.array([[a, 0.0], [-a, 0.0], [0.0, b], [0.0, -b]]) + np.array([20.0, 10.0])
    assert evaluation.swarm_goal_distance(X, goal) == pytest.approx(0.0, abs=1e-6)
    assert evaluation.swarm_goal_distance(X + np.array([3.0, 4.0]), goal) == pytest.approx(
        5.0, rel=1e-9
    )
    # a point swarm: W2^2 = |m - mu|^2 + tr(Sigma)
    P = np.full((5, 2), [20.0, 10.0])
    assert evaluation.swarm_goal_distance(P, goal) == pytest.approx(np.sqrt(3.0), rel=1e-6)


def test_an_episode_that_cannot_start_is_a_message(capsys):
    """More agents than the start region holds: the env's ValueError at reset, no traceback."""
    args = ["--forest", "forest-i", "--reference", "none", "--n-agents", "3000"]
    assert main(["evaluate", *args, "--max-steps", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("snmm-swarm evaluate: error: could not place 3000 agents")
    assert err.count("\n") == 1


def test_row_numbers_match_an_independent_replay():
    """Each measure of a row recomputed from the positions of a replay of the same episode."""
    from scipy.linalg import sqrtm
    from scipy.spatial.distance import cdist

    from agents import PotentialFieldPolicy
    from swarm_env.forest_env import CONTACT_TOLERANCE, GOAL_REGION_SIGMAS

    env = evaluation.make_env("forest-i", "snmm-di", n_agents=60, max_steps=400)
    row, _ = evaluation.run_episode(env, "baseline", 3, verbose=False)

    obs, _ = env.reset(seed=3)
    policy = PotentialFieldPolicy(env)
    P = [np.array(env.positions)]
    while env.agents:
        obs, *_ = env.step(policy(obs))
        P.append(np.array(env.positions))
    P = np.array(P)  # (T + 1, n, 2)
    forest, r = env.forest, env.config.agent_radius
    lengths = np.linalg.norm(np.diff(P, axis=0), axis=2).sum(axis=0)
    centre_gaps = np.array(
        [np.linalg.norm(p[:, None] - forest.tree_centers[None], axis=2) for p in P[1:]]
    )
    tree_gap = (centre_gaps - forest.tree_radii).min(axis=2) - r  # (T, n)
    pair = np.array([cdist(p, p) + np.diag(np.full(len(p), np.inf)) for p in P[1:]])
    agent_gap = pair.min(axis=2) - 2 * r
    g = forest.goal
    d = P[-1] - g.means_[0]
    maha = np.sqrt(np.einsum("ni,ij,nj->n", d, np.linalg.inv(g.covariances_[0]), d))
    m, C, S = P[-1].mean(axis=0), np.cov(P[-1].T), g.covariances_[0]
    root = sqrtm(S)
    w2 = np.sum((m - g.means_[0]) ** 2) + np.trace(C + S - 2 * np.real(sqrtm(root @ C @ root)))

    assert row["episode_steps"] == len(P) - 1 < 400
    assert row["success"] is bool(np.mean(maha <= GOAL_REGION_SIGMAS) >= 0.95) is True
    assert row["length_mean"] == pytest.approx(lengths.mean(), rel=1e-9)
    assert row["length_std"] == pytest.approx(lengths.std(), rel=1e-9)
    assert row["tree_contacts"] == int(np.sum(tree_gap <= CONTACT_TOLERANCE)) > 0
    assert row["agent_contacts"] == int(np.sum(agent_gap <= CONTACT_TOLERANCE)) > 0
    assert row["max_tree_penetration"] == pytest.approx(max(0.0, -tree_gap.min()), abs=1e-12)
    assert row["final_distance"] == pytest.approx(np.sqrt(w2), rel=1e-6)


def test_gif_of_the_first_episode(tmp_path):
    from PIL import Image

    path = tmp_path / "ep.gif"
    assert evaluate("--max-steps", "10", "--gif", str(path), "--quiet") == 0
    with Image.open(path) as gif:
        assert gif.n_frames == 3  # the reset, then every 5th of the 10 steps
