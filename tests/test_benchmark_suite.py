"""The held-out benchmark suite, the training-layout sampler, pretrained loading, the command."""

import json
import math

import numpy as np
import pytest

from agents import benchmark as bench
from agents import loading
from agents.benchmark import (
    HELD_OUT_LAYOUTS,
    SUITE,
    BenchmarkSuite,
    SuiteLayout,
    run_suite,
    summarise,
)
from agents.evaluation import run_episode
from snmm_swarm.cli import main
from swarm_env import forest_v1
from swarm_env.forests import FOREST_II_SEED, FORESTS
from swarm_env.layouts import (
    HELD_OUT_SEEDS,
    TRAINING_SEEDS,
    RandomForestSpec,
    held_out_forest,
    layout_name,
    sample_training_forest,
)


class ScriptedGenerator(np.random.Generator):
    """A Generator whose ``integers`` returns the scripted values in turn."""

    def __init__(self, values):
        super().__init__(np.random.PCG64(0))
        self.values = list(values)

    def integers(self, *args, **kwargs):
        return self.values.pop(0)


# -- seed ranges and layouts --------------------------------------------------------------


def test_training_and_held_out_seed_ranges_are_disjoint():
    assert TRAINING_SEEDS.step == HELD_OUT_SEEDS.step == 1
    assert TRAINING_SEEDS.stop <= HELD_OUT_SEEDS.start or HELD_OUT_SEEDS.stop <= (
        TRAINING_SEEDS.start
    )
    assert len(TRAINING_SEEDS) > 0 and len(HELD_OUT_SEEDS) > 0


def test_every_suite_layout_is_named_or_held_out_and_builds():
    named = [x for x in SUITE.layouts if x.seed is None]
    random_ = [x for x in SUITE.layouts if x.seed is not None]
    assert SUITE.name == "forest-suite-v1"
    assert sorted(x.name for x in named) == ["forest-i", "forest-ii"]
    assert len(random_) >= 20
    assert len({x.seed for x in random_}) == len(random_)
    assert len({x.name for x in SUITE.layouts}) == len(SUITE.layouts)
    spec = RandomForestSpec()
    for layout in SUITE.layouts:
        forest = layout.build()
        assert forest.name == layout.name
        if layout.seed is None:
            assert layout.name in FORESTS
            continue
        assert layout.seed in HELD_OUT_SEEDS and layout.seed not in TRAINING_SEEDS
        assert len(forest.trees) == layout.n_trees
        assert np.all(forest.tree_radii == layout.radius)
        # inside the training distribution's ranges, only the seed is new
        assert spec.n_trees[0] <= layout.n_trees <= spec.n_trees[1]
        assert spec.radius[0] <= layout.radius <= spec.radius[1]
        assert spec.coverage(layout.n_trees, layout.radius) <= spec.max_coverage
    counts = {n for n, _, _ in HELD_OUT_LAYOUTS}
    radii = {r for _, r, _ in HELD_OUT_LAYOUTS}
    assert min(counts) <= 15 and max(counts) >= 50  # the suite spans counts and radii
    assert min(radii) <= 0.35 and max(radii) >= 0.9


def test_held_out_forest_refuses_any_other_seed():
    for seed in (0, FOREST_II_SEED, HELD_OUT_SEEDS.start - 1, HELD_OUT_SEEDS.stop):
        with pytest.raises(ValueError, match=f"held-out layout seed.*got {seed}"):
            held_out_forest(10, 0.5, seed)
    with pytest.raises(ValueError, match="radius must be a multiple"):
        held_out_forest(10, 0.505, HELD_OUT_SEEDS.start)
    with pytest.raises(ValueError, match="n_trees"):
        held_out_forest(True, 0.5, HELD_OUT_SEEDS.start)
    forest = held_out_forest(10, 0.5, HELD_OUT_SEEDS.start)
    assert forest.name == f"random-n10-r0.50-s{HELD_OUT_SEEDS.start}"


def test_the_validation_suite_holds_training_layouts_only():
    from agents.benchmark import SUITES, VALIDATION_SUITE
    from swarm_env.layouts import training_forest

    assert SUITES == {"forest-suite-v1": SUITE, "forest-validation-v1": VALIDATION_SUITE}
    suite_seeds = {x.seed for x in SUITE.layouts} | set(SUITE.episode_seeds)
    for layout in VALIDATION_SUITE.layouts:
        assert not layout.held_out and layout.seed in TRAINING_SEEDS
        assert layout.seed not in suite_seeds and layout.seed != FOREST_II_SEED
        forest = layout.build()
        assert forest.name == layout.name and len(forest.trees) == layout.n_trees
    assert all(s in TRAINING_SEEDS for s in VALIDATION_SUITE.episode_seeds)
    # the first 12 draws of the training sampler from default_rng(2026), as documented
    rng = np.random.default_rng(2026)
    drawn = [sample_training_forest(RandomForestSpec(), rng).name for _ in range(12)]
    assert drawn == [x.name for x in VALIDATION_SUITE.layouts]
    for seed in (HELD_OUT_SEEDS.start, FOREST_II_SEED):
        with pytest.raises(ValueError, match="training layout seed"):
            training_forest(10, 0.5, seed)


# -- the training sampler -----------------------------------------------------------------


def test_the_training_sampler_never_draws_a_held_out_seed(monkeypatch):
    import swarm_env.layouts as layouts

    drawn = []

    def record(spec, n_trees, radius, seed):
        drawn.append((n_trees, radius, seed))
        return seed

    monkeypatch.setattr(layouts, "_build", record)
    rng = np.random.default_rng(7)
    spec = RandomForestSpec(max_coverage=1.0)
    for _ in range(5000):
        layouts.sample_training_forest(spec, rng)
    seeds = np.array([s for _, _, s in drawn])
    assert np.all((seeds >= TRAINING_SEEDS.start) & (seeds < TRAINING_SEEDS.stop))
    suite_seeds = {x.seed for x in SUITE.layouts if x.seed is not None} | {FOREST_II_SEED}
    assert not suite_seeds & set(seeds.tolist())
    n = np.array([d[0] for d in drawn])
    r = np.array([d[1] for d in drawn])
    assert n.min() == 10 and n.max() == 60  # both ends of the inclusive range are drawn
    assert r.min() == 0.3 and r.max() == 1.0
    assert np.allclose(r * 100, np.round(r * 100))


def test_the_training_sampler_redraws_forest_ii_seed_and_dense_draws():
    # (n_trees index, radius index, seed) per draw: Forest-II's seed, too dense, then fine
    rng = ScriptedGenerator([20, 40, FOREST_II_SEED, 60, 100, 5, 12, 45, 77])
    forest = sample_training_forest(RandomForestSpec(), rng)
    assert forest.name == layout_name(12, 0.45, 77) == "random-n12-r0.45-s77"
    assert len(forest.trees) == 12 and np.all(forest.tree_radii == 0.45)
    assert rng.values == []


def test_training_forests_are_reproducible_and_follow_the_spec():
    spec = RandomForestSpec(n_trees=(5, 30), radius=(0.3, 0.6), min_gap=0.6)
    first = [sample_training_forest(spec, np.random.default_rng(3)) for _ in range(2)]
    rng = np.random.default_rng(3)
    again = [sample_training_forest(spec, rng) for _ in range(6)]
    assert first[0].name == first[1].name == again[0].name
    assert np.array_equal(first[0].tree_centers, again[0].tree_centers)
    suite_names = {x.name for x in SUITE.layouts}
    for forest in again:
        _, n, r, s = forest.name.split("-")
        n, r, s = int(n[1:]), float(r[1:]), int(s[1:])
        assert s in TRAINING_SEEDS and s not in HELD_OUT_SEEDS and forest.name not in suite_names
        assert len(forest.trees) == n and 5 <= n <= 30
        assert np.all(forest.tree_radii == r) and 0.3 <= r <= 0.6
        assert spec.coverage(n, r) <= spec.max_coverage
        c, rad = forest.tree_centers, forest.tree_radii
        if len(c) > 1:
            d = np.linalg.norm(c[:, None] - c[None], axis=-1) - rad[:, None] - rad[None]
            assert d[~np.eye(len(c), dtype=bool)].min() >= spec.min_gap - 1e-12
        assert np.all((c[:, 0] >= 9.0) & (c[:, 0] <= 21.0))


def test_an_impossible_spec_is_a_clear_error_after_bounded_draws():
    spec = RandomForestSpec(n_trees=(60, 60), radius=(1.0, 1.0), max_coverage=0.01)
    with pytest.raises(ValueError, match="no possible forest in 100 draws"):
        sample_training_forest(spec, np.random.default_rng(0))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"n_trees": (True, 5)}, "n_trees"),
        ({"n_trees": (9, 3)}, "n_trees"),
        ({"n_trees": 5}, "n_trees"),
        ({"radius": (0.0, 0.5)}, "radius"),
        ({"radius": (0.301, 0.305)}, "radius"),
        ({"min_gap": -0.1}, "min_gap"),
        ({"min_gap": True}, "min_gap"),
        ({"x_range": (20.0, 10.0)}, "x_range"),
        ({"x_range": (-1.0, 10.0)}, "x_range"),
        ({"max_coverage": 0.0}, "max_coverage"),
        ({"max_coverage": 1.5}, "max_coverage"),
    ],
)
def test_a_bad_spec_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=f"RandomForestSpec.{field}"):
        RandomForestSpec(**kwargs)


def test_the_sampler_checks_its_arguments():
    with pytest.raises(ValueError, match="spec must be"):
        sample_training_forest({"n_trees": (1, 2)}, np.random.default_rng(0))
    with pytest.raises(ValueError, match="rng must be"):
        sample_training_forest(RandomForestSpec(), 0)


# -- running the suite --------------------------------------------------------------------

TINY = BenchmarkSuite(
    "tiny",
    (SuiteLayout("forest-ii"), SUITE.layouts[2]),
    episode_seeds=(0, 3),
)


def test_run_suite_in_two_processes_equals_one_and_an_independent_episode():
    kwargs = {"n_agents": 6, "progress": False, "suite": TINY, "max_steps": 15}
    serial = run_suite("random", workers=1, **kwargs)
    parallel = run_suite("random", workers=2, **kwargs)
    assert parallel == serial
    assert [(r["layout"], r["seed"]) for r in serial] == TINY.episodes()
    assert [r["forest"] for r in serial] == ["forest-ii"] * 2 + [TINY.layouts[1].name] * 2
    assert serial[0] != serial[1]  # the seed matters
    assert bench.SUITE_ENV == "forest_v1"
    env = forest_v1.parallel_env(
        n_agents=6, forest=TINY.layouts[1].build(), reference="snmm-di", max_steps=15
    )
    row, _ = run_episode(env, "random", 3, verbose=False)
    row.pop("planning_seconds")
    assert serial[3] == {"suite": "tiny", "env": "forest_v1", "layout": 1, **row}


def test_run_suite_checks_its_arguments():
    for kwargs, field in [
        ({"workers": 0}, "workers"),
        ({"n_agents": True}, "n_agents"),
        ({"progress": 1}, "progress"),
        ({"max_steps": 0}, "max_steps"),
        ({"suite": [1]}, "suite"),
    ]:
        with pytest.raises(ValueError, match=field):
            run_suite("baseline", **kwargs)


def _row(forest, seed, success, steps, length, tree, agent, w2, safe=1.0):
    return {
        "safety_rate": safe,
        "forest": forest,
        "seed": seed,
        "success": success,
        "episode_steps": steps,
        "length_mean": length,
        "tree_contacts": tree,
        "agent_contacts": agent,
        "final_distance": w2,
    }


def test_summarise_against_a_hand_computation():
    rows = [
        _row("a", 0, True, 100, 20.0, 4, 10, 0.5, 0.9),
        _row("a", 1, False, 300, 26.0, 8, 30, 2.5, 0.5),
        _row("b", 0, True, 200, 22.0, 0, 20, 1.0, 0.8),
        _row("c", 0, True, 150, 21.0, 2, 0, 0.7, 1.0),
        _row("c", 1, True, 250, 23.0, 6, 40, 0.9, 0.6),
    ]
    s = summarise(rows)
    assert s["episodes"] == 5 and s["layouts"] == 3
    # success: 4 of 5 episodes; per layout a 0.5, b 1, c 1
    assert s["success_rate"]["value"] == pytest.approx(0.8)
    assert s["success_rate"]["layout_min"] == 0.5 and s["success_rate"]["layout_max"] == 1.0
    # percentiles of (0.5, 1, 1): q25 at position 0.5 -> 0.75; q75 at 1.5 -> 1
    assert s["success_rate"]["layout_q25"] == pytest.approx(0.75)
    assert s["success_rate"]["layout_q75"] == pytest.approx(1.0)
    # steps: median of 100, 300, 200, 150, 250 is 200; per layout 200, 200, 200
    assert s["episode_steps"] == {
        "value": 200.0,
        "layout_q25": 200.0,
        "layout_q75": 200.0,
        "layout_min": 200.0,
        "layout_max": 200.0,
    }
    # path length: median 22; per layout 23, 22, 22 -> q25 22, q75 22.5
    assert s["path_length"]["value"] == pytest.approx(22.0)
    assert s["path_length"]["layout_q75"] == pytest.approx(22.5)
    assert s["path_length"]["layout_max"] == pytest.approx(23.0)
    # tree contacts: median of 4, 8, 0, 2, 6 is 4; per layout 6, 0, 4 -> q25 2, q75 5
    t = s["tree_contacts"]
    assert (t["value"], t["layout_q25"], t["layout_q75"]) == pytest.approx((4.0, 2.0, 5.0))
    assert (t["layout_min"], t["layout_max"]) == (0.0, 6.0)
    # agent contacts: median of 10, 30, 20, 0, 40 is 20; per layout 20, 20, 20
    assert s["agent_contacts"]["value"] == 20.0 and s["agent_contacts"]["layout_min"] == 20.0
    # W2: median of 0.5, 2.5, 1.0, 0.7, 0.9 is 0.9; per layout 1.5, 1.0, 0.8
    w = s["final_w2"]
    assert w["value"] == pytest.approx(0.9)
    assert (w["layout_min"], w["layout_max"]) == pytest.approx((0.8, 1.5))
    assert w["layout_q25"] == pytest.approx(0.9) and w["layout_q75"] == pytest.approx(1.25)
    # safety rate: the mean over episodes, 3.8 / 5; per layout 0.7, 0.8, 0.8
    r = s["safety_rate"]
    assert r["value"] == pytest.approx(0.76)
    assert (r["layout_min"], r["layout_max"]) == pytest.approx((0.7, 0.8))
    with pytest.raises(ValueError, match="at least one episode"):
        summarise([])


# -- the shipped policy -------------------------------------------------------------------


def _tiny_zip(env, path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    agent = env.possible_agents[0]

    class Spaces(gym.Env):
        observation_space = env.observation_space(agent)
        action_space = env.action_space(agent)

        def reset(self, *, seed=None, options=None):
            return self.observation_space.sample(), {}

        def step(self, action):
            return self.observation_space.sample(), 0.0, True, False, {}

    model = PPO("MlpPolicy", Spaces(), n_steps=8, batch_size=8, seed=0, device="cpu")
    model.save(path)
    return model


def test_pretrained_is_a_one_line_error_when_none_is_shipped(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(loading, "pretrained_resource", lambda *_: tmp_path / "absent.zip")
    env = forest_v1.parallel_env(n_agents=3, forest="forest-i")
    with pytest.raises(ValueError, match=r"^no pretrained policy shipped in this installation$"):
        loading.load_policy("pretrained", env)
    assert main(["benchmark", "--policy", "pretrained"]) == 2
    err = capsys.readouterr().err
    assert err == (
        "snmm-swarm benchmark: error: argument --policy: no pretrained policy shipped in "
        "this installation\n"
    )


def test_pretrained_loads_the_shipped_policy_file(monkeypatch, tmp_path):
    from snmm_swarm.checkpoints import save_checkpoint

    env = forest_v1.parallel_env(n_agents=3, forest="forest-i")
    model = _tiny_zip(env, tmp_path / "sb3.zip")
    shipped = tmp_path / "forest_v1_ppo.zip"
    save_checkpoint(model, shipped, manifest={"env_id": "forest_v1"})
    monkeypatch.setattr(loading, "pretrained_resource", lambda *_: shipped)
    policy = loading.load_policy("pretrained", env)
    observations, _ = env.reset(seed=0)
    actions = policy(observations)
    batch = np.stack([observations[a] for a in env.agents]).astype(np.float32)
    expected, _ = model.predict(batch, deterministic=True)
    assert np.array_equal(np.stack([actions[a] for a in env.agents]), expected)
    # A stable-baselines3 zip in its place is not a policy file: refused, never unpickled.
    monkeypatch.setattr(loading, "pretrained_resource", lambda *_: tmp_path / "sb3.zip")
    with pytest.raises(ValueError, match=r"has no manifest\.json$"):
        loading.load_policy("pretrained", env)


def test_the_package_names_the_shipped_file():
    resource = loading.pretrained_resource()
    assert resource.name == loading.PRETRAINED_FILE == "forest_residual_v1_ppo.zip"
    assert resource.parent.joinpath("__init__.py").is_file()
    assert loading.pretrained_resource("pretrained-ppo").name == "forest_v1_ppo.zip"
    for name in loading.SHIPPED:
        assert loading.pretrained_resource(name).is_file(), name


# -- the command --------------------------------------------------------------------------


def test_the_command_prints_the_summary_and_writes_the_json(monkeypatch, tmp_path, capsys):
    import snmm_swarm.benchmark as command

    seen = {}

    def tiny(policy, **kwargs):
        seen.update(kwargs)
        return run_suite(policy, n_agents=4, workers=1, progress=False, suite=TINY, max_steps=5)

    monkeypatch.setattr(command, "run_suite", tiny)
    out = tmp_path / "sub" / "bench.json"
    status = main(["benchmark", "--policy", "random", "--n-agents", "4", "--json", str(out)])
    assert status == 0
    assert seen == {
        "n_agents": 4,
        "workers": 2,
        "progress": True,
        "suite": SUITE,
        "ray": False,
        "address": None,
        "trust_pickle": False,
        "shield": None,
        "torch_threads": None,
    }
    text = capsys.readouterr().out
    assert "forest-suite-v1" in text and "success rate" in text and "final W2 m" in text
    assert "safety rate" in text
    document = json.loads(out.read_text())
    assert document["suite"] == "forest-suite-v1" and document["policy"] == "random"
    assert document["n_agents"] == 4 and len(document["layouts"]) == len(SUITE.layouts)
    assert len(document["rows"]) == 4
    assert document["summary"] == summarise(document["rows"])
    assert all(math.isfinite(r["final_distance"]) for r in document["rows"])


def test_no_training_run_resets_with_a_suite_episode_seed(tmp_path, capsys):
    from agents.benchmark import EPISODE_SEEDS
    from snmm_swarm.cli import main
    from swarm_env.layouts import HELD_OUT_SEEDS, TRAINING_SEEDS

    assert all(s in HELD_OUT_SEEDS and s not in TRAINING_SEEDS for s in EPISODE_SEEDS)
    # copy j of a training run resets with seed + j: the last copy must stay a training seed
    last = TRAINING_SEEDS[-1]
    for argv in (
        ["--seed", str(EPISODE_SEEDS[0])],
        ["--seed", str(last), "--n-envs", "2"],
    ):
        code = main(["train", *argv, "--out", str(tmp_path / "p.zip"), "--quiet"])
        assert code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "argument --seed" in err[0]
