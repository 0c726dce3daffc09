"""The layouts a learned controller sees: random training forests and held-out forests.

Two disjoint ranges of layout seeds keep training and judging apart:

- :data:`TRAINING_SEEDS` (``range(0, 10**9)``): the only seeds :func:`sample_training_forest`
  draws (forest_v1's ``forest="random"`` draws its layouts through it), less Forest-II's
  seed (:data:`~swarm_env.forests.FOREST_II_SEED`), which it skips since the suite judges on
  Forest-II;
- :data:`HELD_OUT_SEEDS` (``range(10**9, 10**9 + 10**6)``): the only seeds
  :func:`held_out_forest` accepts; the benchmark suite (``agents.benchmark``) is built from
  them, so a policy is never judged on a layout it could have been trained on.

A :class:`RandomForestSpec` gives the ranges a training layout is drawn from: a tree count,
a tree radius (on a 1 cm grid, so a layout's name records it exactly), the smallest gap
between tree surfaces, the x range of the tree centres and the largest fraction of the tree
band (the x range times the workspace height) the trees may cover. The defaults span the
named forests: Forest-I (14 trees of 1 m) and Forest-II (50 trees of 0.4 m, its x range and
its gap).

Layouts are named ``random-n{n_trees}-r{radius:.2f}-s{seed}`` (e.g.
``random-n30-r0.50-s123``): with the spec's gap and x range, the name determines the layout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from planners.validation import check_array, check_float, check_int, check_seed
from swarm_env.forests import (
    FOREST_II_MIN_GAP,
    FOREST_II_SEED,
    FOREST_II_X_RANGE,
    WORKSPACE,
    Forest,
    random_forest,
)

__all__ = [
    "HELD_OUT_SEEDS",
    "MAX_LAYOUT_DRAWS",
    "TRAINING_SEEDS",
    "RandomForestSpec",
    "held_out_forest",
    "layout_name",
    "sample_training_forest",
    "training_forest",
]

#: Layout seeds :func:`sample_training_forest` draws from.
TRAINING_SEEDS = range(0, 10**9)
#: Layout seeds of held-out forests (:func:`held_out_forest`); disjoint from TRAINING_SEEDS.
HELD_OUT_SEEDS = range(10**9, 10**9 + 10**6)
#: How many (tree count, radius, seed) draws :func:`sample_training_forest` makes before it
#: gives up on a spec.
MAX_LAYOUT_DRAWS = 100

_RADIUS_STEP = 0.01  # the radius grid, metres: a name's "r0.50" is the radius exactly


def _check_range(value: Any, name: str, *, integer: bool, low: float) -> tuple:
    if not isinstance(value, tuple | list) or len(value) != 2:
        raise ValueError(f"{name} must be a pair (low, high); got {value!r}")
    if integer:
        lo = check_int(value[0], f"{name}[0]", low=int(low))
        hi = check_int(value[1], f"{name}[1]", low=int(low))
    else:
        lo = check_float(value[0], f"{name}[0]", low=low, low_open=True)
        hi = check_float(value[1], f"{name}[1]", low=low, low_open=True)
    if lo > hi:
        raise ValueError(f"{name} must have low <= high; got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class RandomForestSpec:
    """The ranges a random training forest is drawn from.

    Parameters
    ----------
    n_trees : (int, int)
        Inclusive range of the tree count, each >= 0.
    radius : (float, float)
        Inclusive range of the tree radius, metres, each > 0. Radii are drawn on a
        1 cm grid inside it; the range must contain a grid point.
    min_gap : float, >= 0
        Smallest gap between two tree surfaces, and between a tree and a wall, metres.
    x_range : (float, float)
        Range of the tree centres' x, metres, inside the workspace's x.
    max_coverage : float, in (0, 1]
        Largest fraction of the tree band (``x_range`` times the workspace height) the
        trees' discs may cover; denser draws are redrawn without being built.

    Raises
    ------
    ValueError
        Naming the field and the value received.
    """

    n_trees: tuple[int, int] = (10, 60)
    radius: tuple[float, float] = (0.3, 1.0)
    min_gap: float = FOREST_II_MIN_GAP
    x_range: tuple[float, float] = FOREST_II_X_RANGE
    max_coverage: float = 0.2

    def __post_init__(self) -> None:
        n = _check_range(self.n_trees, "RandomForestSpec.n_trees", integer=True, low=0)
        r = _check_range(self.radius, "RandomForestSpec.radius", integer=False, low=0.0)
        if math.ceil(r[0] / _RADIUS_STEP - 1e-9) > math.floor(r[1] / _RADIUS_STEP + 1e-9):
            raise ValueError(
                f"RandomForestSpec.radius must contain a multiple of {_RADIUS_STEP} m; "
                f"got {self.radius!r}"
            )
        gap = check_float(self.min_gap, "RandomForestSpec.min_gap", low=0.0)
        xr = check_array(self.x_range, "RandomForestSpec.x_range", shape=(2,))
        (x0, _), (x1, _) = WORKSPACE
        if not x0 <= xr[0] < xr[1] <= x1:
            raise ValueError(
                f"RandomForestSpec.x_range must be (low, high) with {x0:g} <= low < high <= "
                f"{x1:g}; got {self.x_range!r}"
            )
        cover = check_float(
            self.max_coverage, "RandomForestSpec.max_coverage", low=0.0, high=1.0, low_open=True
        )
        object.__setattr__(self, "n_trees", n)
        object.__setattr__(self, "radius", r)
        object.__setattr__(self, "min_gap", gap)
        object.__setattr__(self, "x_range", (float(xr[0]), float(xr[1])))
        object.__setattr__(self, "max_coverage", cover)

    @property
    def band_area(self) -> float:
        """Area of the tree band, m^2: ``x_range`` times the workspace height."""
        (_, y0), (_, y1) = WORKSPACE
        return (self.x_range[1] - self.x_range[0]) * (y1 - y0)

    def coverage(self, n_trees: int, radius: float) -> float:
        """Fraction of the tree band that ``n_trees`` discs of ``radius`` cover."""
        return n_trees * math.pi * radius**2 / self.band_area


def layout_name(n_trees: int, radius: float, seed: int) -> str:
    """The name of a random layout: ``random-n{n_trees}-r{radius:.2f}-s{seed}``."""
    return f"random-n{n_trees}-r{radius:.2f}-s{seed}"


def _build(spec: RandomForestSpec, n_trees: int, radius: float, seed: int) -> Forest:
    return random_forest(
        n_trees,
        radius,
        seed,
        x_range=spec.x_range,
        min_gap=spec.min_gap,
        name=layout_name(n_trees, radius, seed),
    )


def sample_training_forest(spec: RandomForestSpec, rng: np.random.Generator) -> Forest:
    """A random training forest: parameters from ``spec``, layout seed from TRAINING_SEEDS.

    Each draw takes, from ``rng`` and in this order, a tree count (uniform integer in
    ``spec.n_trees``), a radius (uniform on the 1 cm grid in ``spec.radius``) and a layout
    seed (uniform in :data:`TRAINING_SEEDS`). A draw of Forest-II's seed, a draw covering more than
    ``spec.max_coverage`` of the tree band, or whose layout is impossible (the trees do
    not fit, or :class:`~swarm_env.forests.Forest` refuses it), is replaced by the next
    draw, so the result depends only on ``spec`` and the generator's state.

    Parameters
    ----------
    spec : RandomForestSpec
    rng : numpy.random.Generator
        Advanced by the draws (three numbers a draw).

    Returns
    -------
    Forest
        Named by :func:`layout_name`.

    Raises
    ------
    ValueError
        If ``spec`` or ``rng`` has the wrong type, or no possible layout came in
        :data:`MAX_LAYOUT_DRAWS` draws.
    """
    if not isinstance(spec, RandomForestSpec):
        raise ValueError(f"spec must be a RandomForestSpec; got {spec!r}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator; got {rng!r}")
    r_lo = math.ceil(spec.radius[0] / _RADIUS_STEP - 1e-9)
    r_hi = math.floor(spec.radius[1] / _RADIUS_STEP + 1e-9)
    last = "none tried"
    for _ in range(MAX_LAYOUT_DRAWS):
        n_trees = int(rng.integers(spec.n_trees[0], spec.n_trees[1], endpoint=True))
        radius = round(int(rng.integers(r_lo, r_hi, endpoint=True)) * _RADIUS_STEP, 2)
        seed = int(rng.integers(TRAINING_SEEDS.start, TRAINING_SEEDS.stop))
        if seed not in TRAINING_SEEDS or seed in HELD_OUT_SEEDS:  # by construction never
            raise AssertionError(f"drew layout seed {seed} outside TRAINING_SEEDS")
        if seed == FOREST_II_SEED:  # Forest-II's layout seed: the benchmark suite judges on it
            last = f"seed {seed} is Forest-II's"
            continue
        if spec.coverage(n_trees, radius) > spec.max_coverage:
            last = f"{n_trees} trees of {radius:.2f} m cover more than {spec.max_coverage:g}"
            continue
        try:
            return _build(spec, n_trees, radius, seed)
        except ValueError as exc:
            last = str(exc)
    raise ValueError(
        f"no possible forest in {MAX_LAYOUT_DRAWS} draws from {spec!r}; the last said: {last}"
    )


def held_out_forest(
    n_trees: int, radius: float, seed: int, spec: RandomForestSpec | None = None
) -> Forest:
    """A held-out forest: ``n_trees`` trees of ``radius`` placed from a held-out seed.

    Parameters
    ----------
    n_trees : int, >= 0
    radius : float, > 0
        Metres; a multiple of 1 cm (the name records it with two decimals).
    seed : int
        A layout seed in :data:`HELD_OUT_SEEDS`.
    spec : RandomForestSpec, optional
        Supplies the gap and the x range (default: ``RandomForestSpec()``).

    Returns
    -------
    Forest
        Named by :func:`layout_name`.

    Raises
    ------
    ValueError
        If ``seed`` is not in HELD_OUT_SEEDS, ``radius`` is not on the 1 cm grid, or the
        layout is impossible.
    """
    seed = check_seed(seed, allow_none=False)
    if seed not in HELD_OUT_SEEDS:
        raise ValueError(
            f"seed must be a held-out layout seed in [{HELD_OUT_SEEDS.start}, "
            f"{HELD_OUT_SEEDS.stop}); got {seed!r}"
        )
    return _seeded_forest(n_trees, radius, seed, spec)


def training_forest(
    n_trees: int, radius: float, seed: int, spec: RandomForestSpec | None = None
) -> Forest:
    """A forest :func:`sample_training_forest` can draw, from a seed in TRAINING_SEEDS.

    The same as :func:`held_out_forest` but for a layout seed in :data:`TRAINING_SEEDS`
    (not Forest-II's). For validation suites: settings are tuned on training layouts,
    never on held-out ones.

    Raises
    ------
    ValueError
        If ``seed`` is not in TRAINING_SEEDS or is Forest-II's, ``radius`` is not on the 1 cm
        grid, or the layout is impossible.
    """
    seed = check_seed(seed, allow_none=False)
    if seed not in TRAINING_SEEDS or seed == FOREST_II_SEED:
        raise ValueError(
            f"seed must be a training layout seed in [{TRAINING_SEEDS.start}, "
            f"{TRAINING_SEEDS.stop}) other than Forest-II's {FOREST_II_SEED}; got {seed!r}"
        )
    return _seeded_forest(n_trees, radius, seed, spec)


def _seeded_forest(n_trees: int, radius: float, seed: int, spec: RandomForestSpec | None) -> Forest:
    n_trees = check_int(n_trees, "n_trees", low=0)
    radius = check_float(radius, "radius", low=0.0, low_open=True)
    if abs(radius - round(radius, 2)) > 1e-12:
        raise ValueError(f"radius must be a multiple of {_RADIUS_STEP} m; got {radius!r}")
    spec = RandomForestSpec() if spec is None else spec
    if not isinstance(spec, RandomForestSpec):
        raise ValueError(f"spec must be a RandomForestSpec; got {spec!r}")
    return _build(spec, n_trees, round(radius, 2), seed)
