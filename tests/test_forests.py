import json

import numpy as np
import pytest

from planners import Circle, OccupancyMap, SkewNormalMixture
from swarm_env import Forest, forest_i, forest_ii, load, random_forest
from swarm_env.forests import (
    FOREST_II_MIN_GAP,
    FOREST_II_RADIUS,
    FOREST_II_TREES,
    GOAL_MEAN,
    START_MEANS,
    WORKSPACE,
    passage_exists,
)


def _surface_gaps(forest):
    c, r = forest.tree_centers, forest.tree_radii
    d = np.linalg.norm(c[:, None, :] - c[None, :, :], axis=2) - r[:, None] - r[None, :]
    np.fill_diagonal(d, np.inf)
    return d


def test_forest_i_layout():
    f = forest_i()
    assert f.name == "forest-i"
    assert len(f.trees) == 14
    assert all(t.radius == 1.0 for t in f.trees)
    x = f.tree_centers[:, 0]
    assert x.min() - 1.0 >= 10.0 and x.max() + 1.0 <= 20.0
    # Four staggered columns of 4, 3, 4, 3 trees.
    columns, counts = np.unique(np.round(x, 6), return_counts=True)
    assert counts.tolist() == [4, 3, 4, 3]
    ys = [set(np.round(f.tree_centers[x == c, 1], 6)) for c in columns]
    assert ys[0].isdisjoint(ys[1]) and ys[1].isdisjoint(ys[2])
    assert _surface_gaps(f).min() > 1.0
    assert f.bounds == WORKSPACE
    np.testing.assert_allclose(f.start.weights_, [0.5, 0.5])
    np.testing.assert_allclose(f.start.means_, START_MEANS)
    np.testing.assert_allclose(f.goal.means_, [GOAL_MEAN])
    assert isinstance(f.start, SkewNormalMixture) and f.goal.n_components == 1


def test_forest_ii_layout_is_fixed_and_has_gaps():
    f, g = forest_ii(), forest_ii()
    assert f.trees == g.trees
    assert len(f.trees) == 50
    assert all(t.radius == 0.4 for t in f.trees)
    x = f.tree_centers[:, 0]
    assert x.min() >= 9.0 and x.max() <= 21.0
    assert _surface_gaps(f).min() >= FOREST_II_MIN_GAP
    y = f.tree_centers[:, 1]
    assert (y - 0.4).min() >= FOREST_II_MIN_GAP and (20 - y - 0.4).min() >= FOREST_II_MIN_GAP


def test_occupancy_is_shared_and_binary():
    f = forest_i()
    occ = f.occupancy
    assert occ is f.start.occupancy and occ is f.goal.occupancy
    assert occ.free_probability([f.trees[0].center])[0] == 0.0
    assert occ.free_probability([[5.0, 10.0]])[0] == 1.0


def test_start_samples_avoid_trees():
    f = forest_ii()
    X, _ = f.start.sample(2000, random_state=0)
    assert np.all(f.occupancy.signed_distance(X) > 0)


def test_random_forest_deterministic_and_seed_dependent():
    a = random_forest(20, 0.5, seed=7)
    b = random_forest(20, 0.5, seed=7)
    c = random_forest(20, 0.5, seed=8)
    assert a.trees == b.trees
    assert a.trees != c.trees
    assert a.name == "random-7"
    assert _surface_gaps(a).min() >= FOREST_II_MIN_GAP


def test_random_forest_too_dense_is_rejected():
    with pytest.raises(ValueError, match="could not place 200 trees"):
        random_forest(200, 0.8, seed=0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_trees": -1}, "n_trees"),
        ({"n_trees": 2.5}, "n_trees"),
        ({"radius": 0.0}, "radius"),
        ({"radius": float("nan")}, "radius"),
        ({"seed": "a"}, "seed"),
        ({"seed": -1}, r"seed must be an integer >= 0; got -1"),
        ({"min_gap": -1}, "min_gap"),
        ({"x_range": (5, 4)}, "x_range"),
    ],
)
def test_random_forest_bad_arguments(kwargs, match):
    args = {"n_trees": 5, "radius": 0.4, "seed": 0} | kwargs
    with pytest.raises(ValueError, match=match):
        random_forest(**args)


def test_tree_outside_bounds_rejected():
    with pytest.raises(ValueError, match=r"trees\[0\].*outside the workspace"):
        Forest.from_parameters(trees=[Circle((29.8, 15.0), 0.5)])


@pytest.mark.parametrize(("center", "role"), [((4.0, 7.0), "start"), ((26.0, 10.0), "goal")])
def test_tree_over_start_or_goal_rejected(center, role):
    with pytest.raises(ValueError, match=f"overlaps the {role} region"):
        Forest.from_parameters(trees=[Circle(center, 0.3)])


def test_region_boundary_is_the_two_sigma_ellipse():
    # The start component at (4, 7) has sigma_x = 1: its 2-sigma ellipse reaches x = 6.
    r = 0.3
    Forest.from_parameters(trees=[Circle((6.0 + r + 0.01, 7.0), r)])
    with pytest.raises(ValueError, match="overlaps the start region"):
        Forest.from_parameters(trees=[Circle((6.0 + r - 0.01, 7.0), r)])


def _two_tree_wall(gap):
    # Two trees tangent to the bottom and top walls at x = 15 leave a single gap of `gap`.
    R = (20.0 - gap) / 4.0
    return [Circle((15.0, R), R), Circle((15.0, 20.0 - R), R)]


def test_passage_wider_than_an_agent_accepted():
    f = Forest.from_parameters(trees=_two_tree_wall(0.25))
    assert len(f.trees) == 2


def test_no_passage_rejected():
    # 0.0625 m is narrower than an agent's diameter (0.1 m).
    with pytest.raises(ValueError, match="no passage wider than an agent"):
        Forest.from_parameters(trees=_two_tree_wall(0.0625))


def test_passage_exists_against_a_direct_geometric_answer():
    bounds = WORKSPACE
    for gap, expected in [(0.5, True), (0.25, True), (0.0625, False), (0.09375, False)]:
        trees = tuple(_two_tree_wall(gap))
        got = passage_exists(trees, bounds, START_MEANS, [GOAL_MEAN], agent_radius=0.05)
        assert got is expected, gap
    # A bigger agent does not fit through 0.25 m.
    trees = tuple(_two_tree_wall(0.25))
    assert not passage_exists(trees, bounds, START_MEANS, [GOAL_MEAN], agent_radius=0.15)


def test_json_round_trip(tmp_path):
    f = forest_ii()
    path = tmp_path / "forest.json"
    f.save(path)
    g = load(path)
    assert g.trees == f.trees and g.name == f.name and g.bounds == f.bounds
    np.testing.assert_array_equal(g.start.means_, f.start.means_)
    np.testing.assert_array_equal(g.goal.covariances_, f.goal.covariances_)
    assert Forest.load(path).trees == f.trees
    assert json.loads(path.read_text()) == f.to_dict()


def test_bad_json_rejected(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load(path)
    with pytest.raises(ValueError, match="cannot read forest file"):
        load(tmp_path / "missing.json")


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d.pop("trees"), "needs the keys"),
        (lambda d: d.update(colour="green"), "unknown forest keys"),
        (
            lambda d: d["trees"].append({"kind": "rectangle", "lower": [1, 1], "upper": [2, 2]}),
            "must be a circle",
        ),
        (lambda d: d["trees"][0].update(height=3), "exactly 'center' and 'radius'"),
        (lambda d: d["start"].pop("weights"), "'start' must be an object"),
        (lambda d: d["trees"][0].update(center=[100.0, 5.0]), "outside the workspace"),
    ],
)
def test_bad_forest_dict_rejected(edit, match):
    data = forest_i().to_dict()
    edit(data)
    with pytest.raises(ValueError, match=match):
        Forest.from_dict(data)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d["trees"][0].update(radius="1"), r"Circle.radius .* got '1'"),
        (lambda d: d["trees"][0].update(center=[True, 5.0]), "Circle.center .* bool"),
        (lambda d: d.update(agent_radius=True), "Forest.agent_radius .* got True"),
        (lambda d: d.update(name=5), "Forest.name must be a string"),
        (lambda d: d["bounds"][1].__setitem__(0, "30"), "OccupancyMap.bounds .* str"),
        (lambda d: d["start"]["weights"].__setitem__(0, None), "weights must hold real numbers"),
    ],
)
def test_a_bad_forest_file_names_the_file_and_the_field(tmp_path, edit, match):
    data = forest_i().to_dict()
    edit(data)
    path = tmp_path / "forest.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=match) as info:
        load(path)
    assert str(info.value).startswith(f"forest file {str(path)!r}: ")


def test_bad_agent_radius_is_named_with_its_value():
    with pytest.raises(
        ValueError, match=r"Forest.agent_radius must be a finite number > 0; got 'x'"
    ):
        Forest.from_parameters(trees=[], agent_radius="x")


def test_forest_checks_mixture_map():
    f = forest_i()
    with pytest.raises(ValueError, match="this forest's occupancy map"):
        Forest(bounds=f.bounds, trees=f.trees[:-1], start=f.start, goal=f.goal)


def test_random_forest_scale_keeps_densities():
    f = random_forest(40, 0.4, seed=3, scale=2.0)
    assert f.bounds == ((0.0, 0.0), (60.0, 40.0))
    np.testing.assert_allclose(f.start.means_, np.asarray(START_MEANS) * 2.0)
    np.testing.assert_allclose(f.goal.covariances_[0], np.diag([4.0, 8.0]))
    x = f.tree_centers[:, 0]
    assert x.min() >= 18.0 and x.max() <= 42.0
    with pytest.raises(ValueError, match="scale"):
        random_forest(5, 0.4, seed=0, scale=0.0)


def test_mixtures_on_a_soft_map_or_another_grid_are_refused():
    # to_dict (also the plan cache's key) records neither softness nor resolution, so a
    # forest whose mixtures differ there would save wrongly and share another's cached plan.
    base = forest_i()
    soft = OccupancyMap(base.trees, base.bounds, softness=0.1)
    start = SkewNormalMixture.from_parameters(
        base.start.weights_, base.start.means_, base.start.covariances_, occupancy=soft
    )
    with pytest.raises(ValueError, match="binary Q"):
        Forest(bounds=base.bounds, trees=base.trees, start=start, goal=base.goal)
    coarse = SkewNormalMixture.from_parameters(
        base.goal.weights_,
        base.goal.means_,
        base.goal.covariances_,
        occupancy=base.occupancy,
        resolution=0.2,
    )
    with pytest.raises(ValueError, match="resolution"):
        Forest(bounds=base.bounds, trees=base.trees, start=base.start, goal=coarse)
    assert OccupancyMap.from_grid([[1, 1], [1, 1]], base.bounds).is_grid
    assert not base.occupancy.is_grid


def test_make_forest_reads_every_form_of_a_name(tmp_path):
    from swarm_env import make_forest

    assert make_forest("forest-i").name == "forest-i"
    random_2 = make_forest("random-2")  # Forest-II's parameters: seed 2 is Forest-II
    assert random_2.name == "random-2"
    np.testing.assert_array_equal(random_2.tree_centers, forest_ii().tree_centers)
    np.testing.assert_array_equal(random_2.tree_radii, forest_ii().tree_radii)
    assert len(make_forest("random-7").trees) == 50
    path = tmp_path / "f.json"
    forest_i().save(path)
    np.testing.assert_array_equal(make_forest(str(path)).tree_centers, forest_i().tree_centers)


@pytest.mark.parametrize(
    ("name", "match"),
    [
        ("forest-iii", "unknown forest 'forest-iii'"),
        ("random", "unknown forest 'random'"),
        ("random--1", "unknown forest 'random--1'"),
        ("random-²", "unknown forest 'random-²'"),
        ("nowhere.json", "forest file 'nowhere.json' does not exist"),
        (True, "forest must be a name or a path; got True"),
    ],
)
def test_make_forest_refuses_other_names(name, match):
    from swarm_env import make_forest

    with pytest.raises(ValueError, match=match):
        make_forest(name)


def test_the_harness_and_the_parser_read_one_random_forest():
    import argparse

    from agents.evaluation import resolve_forest
    from snmm_swarm.arguments import forest_name

    expected = random_forest(FOREST_II_TREES, FOREST_II_RADIUS, 5)
    np.testing.assert_array_equal(resolve_forest("random-5").tree_centers, expected.tree_centers)
    assert forest_name("random-5") == "random-5"
    with pytest.raises(argparse.ArgumentTypeError, match="unknown forest 'random-x'"):
        forest_name("random-x")


def _all_pairs_place_trees(rng, n_trees, radius, x_range, bounds, min_gap, keep_out):
    """The tree sampler written the plain way: every candidate against every placed centre."""
    (_, y0), (_, y1) = bounds
    lo = np.array([x_range[0], y0 + radius + min_gap])
    hi = np.array([x_range[1], y1 - radius - min_gap])
    centers = np.empty((0, 2))
    while len(centers) < n_trees:
        batch = rng.uniform(lo, hi, size=(1024, 2))
        clear = np.ones(1024, dtype=bool)
        for region in keep_out:
            clear &= region.signed_distance(batch) >= radius
        for c in batch[clear]:
            if len(centers) == n_trees:
                break
            if np.all(np.sum((centers - c) ** 2, axis=1) >= (2 * radius + min_gap) ** 2):
                centers = np.vstack([centers, c])
    return [tuple(c) for c in centers.tolist()]


@pytest.mark.parametrize(
    ("n_trees", "radius", "min_gap", "seed"),
    [(50, 0.4, 0.5, 2), (200, 0.3, 0.2, 5), (900, 0.15, 0.05, 8)],
)
def test_tree_placement_matches_the_all_pairs_sampler(n_trees, radius, min_gap, seed):
    from swarm_env.forests import START_COVARIANCES, START_MEANS, component_region
    from swarm_env.generation import place_trees

    keep_out = [component_region(m, c) for m, c in zip(START_MEANS, START_COVARIANCES, strict=True)]
    args = (n_trees, radius, (9.0, 21.0), ((0.0, 0.0), (30.0, 20.0)), min_gap, keep_out)
    got = place_trees(np.random.default_rng(seed), *args)
    want = _all_pairs_place_trees(np.random.default_rng(seed), *args)
    assert [t.center for t in got] == want


def test_scaled_forest_is_forest_ii_at_300_agents_and_keeps_its_densities():
    from swarm_env.forests import scaled_forest

    base = forest_ii()
    assert scaled_forest(300).trees == base.trees
    big = scaled_forest(2700)
    assert len(big.trees) == 450 and big.name == "scaled-2700-2"
    area = np.prod(np.subtract(*big.bounds[::-1]))
    assert area == pytest.approx(9.0 * np.prod(np.subtract(*base.bounds[::-1])))
    np.testing.assert_allclose(big.start.covariances_, 9.0 * np.asarray(base.start.covariances_))
