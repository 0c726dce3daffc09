"""Contracts of the public constructors and loaders, on arbitrary input (hypothesis).

For any input a constructor or loader gives either a valid object (no NaN in it) or a
ValueError / TypeError whose one-line message names the field at fault (or the file);
never a raw low-level exception (OverflowError, RecursionError, UnicodeDecodeError,
OSError, numpy's LinAlgError, KeyError, ...).
"""

import copy
import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planners import (
    Circle,
    DensityTrajectory,
    Ellipse,
    OccupancyMap,
    Polygon,
    Rectangle,
    SkewNormalMixture,
)
from planners.obstacles import obstacle_from_dict
from planners.serialization import MAX_JSON_DEPTH, parse_json
from swarm_env import Forest, forest_i
from swarm_env import load as load_forest
from swarm_env.config import EnvConfig

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SLOWER = settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# -- arbitrary values ----------------------------------------------------------------------

_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.sampled_from([10**400, -(10**400), 2**63, 0, -1]),
    st.floats(),  # NaN and infinities included
    st.floats(min_value=-1e12, max_value=1e12),
    st.sampled_from([1e-300, 5e-324, 1.7e308, -1.7e308, 1e9, 1e10]),
    st.text(max_size=4),
    st.complex_numbers(max_magnitude=10),
)
#: Anything a caller might pass (or a JSON document might hold, and then some).
ANYTHING = st.recursive(
    _scalars,
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.tuples(inner, inner)
        | st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=8,
)
_coordinate = st.one_of(st.floats(-20, 20), st.floats(-1e10, 1e10), _scalars)
#: Mostly plausible points (a pair of finite floats), sometimes anything at all.
_point = st.one_of(
    st.tuples(st.floats(-20, 20), st.floats(-20, 20)),
    st.tuples(_coordinate, _coordinate),
    ANYTHING,
)
_length = st.one_of(st.floats(1e-3, 10), st.floats(1e-300, 1e12), _scalars)


def _one_line(exc: BaseException) -> str:
    text = str(exc)
    assert text and "\n" not in text, f"not one line: {text!r}"
    return text


def _no_nan(*arrays) -> None:
    for a in arrays:
        assert not np.isnan(np.asarray(a, dtype=np.float64)).any()


def _expect(build, *, names):
    """``build()``: the object, or None after a ValueError/TypeError naming one of ``names``."""
    try:
        return build()
    except (ValueError, TypeError) as exc:
        assert type(exc) in (ValueError, TypeError), f"a {type(exc).__name__} escaped: {exc}"
        text = _one_line(exc)
        assert any(n in text for n in names), f"no field named in: {text}"
        return None


# -- obstacles -----------------------------------------------------------------------------

_QUERY = np.array([[0.0, 0.0], [3.0, -2.0], [1e6, 1e6], [-1e300, 1e300], [1.7e308, -1.7e308]])


def _check_shape(ob) -> None:
    d = ob.signed_distance(_QUERY)
    assert d.shape == (len(_QUERY),) and not np.isnan(d).any()
    assert np.isfinite(d[:4]).all()  # only the last point's distance exceeds the float range


@FAST
@given(center=_point, radius=_length)
def test_circle_contract(center, radius):
    ob = _expect(lambda: Circle(center, radius), names=("Circle.",))
    if ob is not None:
        assert ob.radius > 0 and math.isfinite(ob.radius)
        _check_shape(ob)


@FAST
@given(lower=_point, upper=_point)
def test_rectangle_contract(lower, upper):
    ob = _expect(lambda: Rectangle(lower, upper), names=("Rectangle.",))
    if ob is not None:
        _check_shape(ob)


@FAST
@given(
    vertices=st.one_of(
        st.lists(st.tuples(st.floats(-1e10, 1e10), st.floats(-1e10, 1e10)), max_size=6),
        st.lists(_point, max_size=5),
        ANYTHING,
    )
)
def test_polygon_contract(vertices):
    ob = _expect(lambda: Polygon(vertices), names=("Polygon.",))
    if ob is not None:
        _check_shape(ob)


@FAST
@given(
    center=_point,
    axes=st.one_of(
        st.tuples(
            st.floats(1e-300, 1e12, allow_subnormal=False),
            st.floats(1e-300, 1e12, allow_subnormal=False),
        ),
        _point,
    ),
    angle=_scalars,
)
def test_ellipse_contract(center, axes, angle):
    ob = _expect(lambda: Ellipse(center, axes, angle), names=("Ellipse.",))
    if ob is not None:
        _check_shape(ob)


@FAST
@given(
    data=st.one_of(
        ANYTHING,
        st.fixed_dictionaries(
            {"kind": st.sampled_from(["circle", "rectangle", "polygon", "ellipse"])},
            optional={
                "center": _point,
                "radius": _length,
                "lower": _point,
                "upper": _point,
                "vertices": ANYTHING,
                "semi_axes": _point,
                "angle": _scalars,
                "colour": _scalars,
            },
        ),
    )
)
def test_obstacle_from_dict_contract(data):
    ob = _expect(
        lambda: obstacle_from_dict(data),
        names=("obstacle", "Circle.", "Rectangle.", "Polygon.", "Ellipse."),
    )
    if ob is not None:
        _check_shape(ob)


# -- occupancy maps --------------------------------------------------------------------------


@FAST
@given(
    obstacles=st.one_of(ANYTHING, st.just([Circle((1.0, 1.0), 0.5)]), st.just(Circle((1, 1), 1))),
    bounds=st.one_of(st.just(((0.0, 0.0), (4.0, 3.0))), ANYTHING, st.tuples(_point, _point)),
    softness=st.one_of(st.just(0.0), _length),
)
def test_occupancy_map_contract(obstacles, bounds, softness):
    occ = _expect(lambda: OccupancyMap(obstacles, bounds, softness), names=("OccupancyMap.",))
    if occ is not None:
        q = occ.free_probability(_QUERY[:4])
        assert ((q >= 0) & (q <= 1)).all()


@FAST
@given(grid=ANYTHING, bounds=st.one_of(st.just([[0, 0], [1, 1]]), ANYTHING))
def test_occupancy_grid_contract(grid, bounds):
    occ = _expect(
        lambda: OccupancyMap.from_grid(grid, bounds), names=("probabilities", "OccupancyMap.")
    )
    if occ is not None:
        assert not np.isnan(occ.free_probability([[0.5, 0.5]])).any()


# -- JSON documents: a valid one with one value replaced or one key removed ------------------

OCC = OccupancyMap([Circle((5.0, 5.0), 1.0)], bounds=((0.0, 0.0), (10.0, 10.0)))
MIXTURE = SkewNormalMixture.from_parameters(
    [0.4, 0.6],
    [[2.0, 2.0], [7.0, 7.5]],
    [[[1.0, 0.2], [0.2, 0.8]], [[0.5, 0.0], [0.0, 0.6]]],
    occupancy=OCC,
    resolution=0.2,
)
TRAJECTORY = DensityTrajectory(
    planner="snmm-di",
    weights=[[0.4, 0.6]] * 3,
    means=[[[2.0, 2.0], [7.0, 7.5]], [[3.0, 2.5], [7.5, 7.5]], [[4.0, 3.0], [8.0, 7.5]]],
    covariances=[[[[1.0, 0.2], [0.2, 0.8]], [[0.5, 0.0], [0.0, 0.6]]]] * 3,
    occupancy=OCC,
    resolution=0.2,
    goal_weights=[1.0],
    goal_means=[[8.0, 8.0]],
    goal_covariances=[[[0.5, 0.0], [0.0, 0.5]]],
    converged=True,
    planning_seconds=0.5,
    distances=[0.9, 0.5, 0.1],
    tolerance=0.2,
    termination="converged",
    diagnostics={"U": [1.0, -np.inf, np.nan], "planner_segment": np.arange(3)},
)


def _paths(doc, prefix=()):
    """Every (path to a value) in a JSON-like document."""
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, (*prefix, i))


def _mutations(doc):
    """A strategy of (mutated copy, path): one value replaced by anything, or a key dropped."""
    paths = [p for p in _paths(doc) if p]

    def mutate(path, value, drop):
        out = copy.deepcopy(doc)
        target = out
        for key in path[:-1]:
            target = target[key]
        if drop and isinstance(target, dict):
            del target[path[-1]]
        else:
            target[path[-1]] = value
        return out, path

    return st.builds(mutate, st.sampled_from(paths), ANYTHING, st.booleans())


def _names_along(path):
    keys = [str(k) for k in path if isinstance(k, str)]
    return (*keys, *(k.rstrip("s") for k in keys), "format", "version")


@FAST
@given(case=_mutations(MIXTURE.to_dict()))
def test_mixture_from_dict_contract(case):
    data, path = case
    model = _expect(lambda: SkewNormalMixture.from_dict(data), names=_names_along(path))
    if model is not None:
        _no_nan(model.weights_, model.means_, model.covariances_, model.log_normalizers_)


@FAST
@given(case=_mutations(TRAJECTORY.to_dict()))
def test_trajectory_from_dict_contract(case):
    data, path = case
    traj = _expect(lambda: DensityTrajectory.from_dict(data), names=_names_along(path))
    if traj is not None:
        _no_nan(traj.weights, traj.means, traj.covariances, traj.goal_means)
        assert traj.planning_seconds >= 0 and isinstance(traj.skewed, bool)


@SLOWER
@given(case=_mutations(forest_i().to_dict()))
def test_forest_from_dict_contract(case):
    data, path = case
    forest = _expect(
        lambda: Forest.from_dict(data), names=(*_names_along(path), "Forest", "forest")
    )
    if forest is not None:
        _no_nan(forest.tree_centers, forest.start.means_, forest.goal.covariances_)


@FAST
@given(
    weights=st.one_of(st.just([0.5, 0.5]), ANYTHING),
    means=st.one_of(st.just([[2.0, 2.0], [7.0, 7.0]]), ANYTHING),
    covariances=st.one_of(st.just([np.eye(2).tolist()] * 2), ANYTHING),
    resolution=st.one_of(st.just(0.2), _scalars),
)
def test_mixture_from_parameters_contract(weights, means, covariances, resolution):
    model = _expect(
        lambda: SkewNormalMixture.from_parameters(
            weights, means, covariances, occupancy=OCC, resolution=resolution
        ),
        names=("weights", "means", "covariances", "resolution", "component"),
    )
    if model is not None:
        _no_nan(model.weights_, model.means_, model.covariances_, model.log_normalizers_)


# -- swarm_env's EnvConfig -------------------------------------------------------------------

_FIELDS = [f.name for f in dataclasses.fields(EnvConfig)]


@FAST
@given(name=st.sampled_from(_FIELDS), value=ANYTHING)
def test_env_config_contract(name, value):
    config = _expect(lambda: EnvConfig(**{name: value}), names=(name, "planner_kwargs"))
    if config is not None:
        for f in _FIELDS:
            v = getattr(config, f)
            assert not (isinstance(v, float) and math.isnan(v))


# -- the strict JSON reader and the three file loaders ---------------------------------------


@FAST
@given(raw=st.one_of(st.binary(max_size=40), st.text(max_size=40).map(str.encode)))
def test_parse_json_contract(raw):
    try:
        parse_json(raw, "doc")
    except ValueError as exc:
        assert type(exc) is ValueError and _one_line(exc).startswith("doc")


def _mixture_file(path):
    MIXTURE.save(path)


def _trajectory_file(path):
    TRAJECTORY.save(path)


def _forest_file(path):
    forest_i().save(path)


LOADERS = {
    "mixture": (_mixture_file, SkewNormalMixture.load),
    "trajectory": (_trajectory_file, DensityTrajectory.load),
    "forest": (_forest_file, load_forest),
}

_deep = "[" * 200_000 + "]" * 200_000
FAULTS = {
    "missing": lambda p: p.unlink(),
    "directory": lambda p: (p.unlink(), p.mkdir()),
    "empty": lambda p: p.write_bytes(b""),
    "non-UTF-8": lambda p: p.write_bytes(b'{"format": "\xff\xfe"}'),
    "latin-1 inside": lambda p: p.write_bytes(p.read_bytes().replace(b'"', b'"\xe9', 1)),
    "truncated": lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]),
    "deep nesting": lambda p: p.write_text(_deep),
    "deep but parseable": lambda p: p.write_text(
        "[" * (MAX_JSON_DEPTH + 1) + "]" * (MAX_JSON_DEPTH + 1)
    ),
    "huge integer": lambda p: p.write_text(p.read_text().replace("0.", "1" + "0" * 5000 + ".", 1)),
    "integer beyond float": lambda p: _replace_first_number(p, "1" + "0" * 400),
    "float beyond range": lambda p: _replace_first_number(p, "1e999"),
    "NaN": lambda p: _replace_first_number(p, "NaN"),
    "Infinity": lambda p: _replace_first_number(p, "-Infinity"),
    "repeated key": lambda p: p.write_text(p.read_text().replace("{", '{"a": 1, "a": 2, ', 1)),
    "not an object": lambda p: p.write_text("[1, 2, 3]"),
}


def _replace_first_number(path, literal):
    """Replace the first float literal of the document (a coordinate or weight)."""
    import re

    text = path.read_text()
    match = re.search(r"(?<![\w.])\d+\.\d+(?:e-?\d+)?", text)
    path.write_text(text[: match.start()] + literal + text[match.end() :])


@pytest.mark.parametrize("fault", sorted(FAULTS))
@pytest.mark.parametrize("what", sorted(LOADERS))
def test_a_faulty_file_is_one_value_error_naming_the_file(tmp_path, what, fault):
    write, load = LOADERS[what]
    path = tmp_path / f"{what}.json"
    write(path)
    FAULTS[fault](path)
    with pytest.raises(ValueError) as info:
        load(path)
    assert type(info.value) is ValueError
    assert str(path) in _one_line(info.value)


@pytest.mark.parametrize("what", sorted(LOADERS))
def test_files_round_trip_through_strict_json(tmp_path, what):
    write, load = LOADERS[what]
    path = tmp_path / f"{what}.json"
    write(path)
    json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"bare {c} written"))
    load(path)
    assert not list(tmp_path.glob(".*.tmp"))  # the atomic write left nothing behind


@SLOWER
@given(cut=st.integers(0, 10_000), what=st.sampled_from(sorted(LOADERS)))
def test_a_file_cut_anywhere_loads_or_names_the_file(tmp_path_factory, cut, what):
    write, load = LOADERS[what]
    path = tmp_path_factory.mktemp("cut") / f"{what}.json"
    write(path)
    raw = path.read_bytes()
    path.write_bytes(raw[: cut % (len(raw) + 1)])
    try:
        load(path)
    except ValueError as exc:
        assert type(exc) is ValueError and str(path) in _one_line(exc)
