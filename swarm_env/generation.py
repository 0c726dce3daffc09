"""Random tree layouts: trees of one radius placed by rejection sampling from a seed.

:func:`place_trees` is the sampler behind :func:`swarm_env.forests.random_forest` (and so
behind Forest-II). Accepted centres sit in a grid of buckets one spacing wide, so each
candidate is measured against the few centres near it: placing m trees costs O(m), not
O(m^2).
"""

from __future__ import annotations

import math

import numpy as np

from planners.obstacles import Circle, Ellipse

__all__ = ["place_trees"]

Bounds = tuple[tuple[float, float], tuple[float, float]]

_MAX_ATTEMPTS_PER_TREE = 500
_CANDIDATE_BATCH = 1024


def place_trees(
    rng: np.random.Generator,
    n_trees: int,
    radius: float,
    x_range: tuple[float, float],
    bounds: Bounds,
    min_gap: float,
    keep_out: list[Ellipse],
) -> list[Circle]:
    """Tree centres by rejection sampling, uniform in the x range and the workspace height.

    Candidates are drawn in batches from ``rng`` and accepted in the order drawn when they
    keep ``radius`` from every ``keep_out`` region and ``2 radius + min_gap`` from every
    accepted centre, so the layout depends only on the generator's state.

    Parameters
    ----------
    rng : numpy.random.Generator
    n_trees : int
    radius : float
        Tree radius, metres.
    x_range : (float, float)
        Range of the centres' x, metres.
    bounds : ((x_min, y_min), (x_max, y_max))
        The workspace; centres keep ``radius + min_gap`` from its top and bottom.
    min_gap : float
        Smallest gap between two tree surfaces, metres.
    keep_out : list of Ellipse
        Regions no tree may touch.

    Returns
    -------
    list of Circle

    Raises
    ------
    ValueError
        If the trees do not fit, or cannot be placed within the attempt budget.
    """
    (_, y0), (_, y1) = bounds
    lo = np.array([x_range[0], y0 + radius + min_gap])
    hi = np.array([x_range[1], y1 - radius - min_gap])
    if np.any(hi <= lo):
        raise ValueError(
            f"trees of radius {radius} with gap {min_gap} do not fit in x {x_range}, y ({y0}, {y1})"
        )
    budget = _MAX_ATTEMPTS_PER_TREE * max(n_trees, 1)
    spacing = 2 * radius + min_gap
    placed = _Placed(spacing)
    attempts = 0
    while len(placed) < n_trees:
        if attempts >= budget:
            raise ValueError(
                f"could not place {n_trees} trees of radius {radius} with gaps of at least "
                f"{min_gap} m in x {x_range} after {attempts} attempts (placed "
                f"{len(placed)}); use fewer or smaller trees or a smaller gap"
            )
        batch = rng.uniform(lo, hi, size=(_CANDIDATE_BATCH, 2))
        attempts += _CANDIDATE_BATCH
        clear = np.ones(_CANDIDATE_BATCH, dtype=bool)
        for region in keep_out:
            clear &= region.signed_distance(batch) >= radius
        # Candidates are accepted in the order drawn, so the layout depends only on the seed.
        for x, y in batch[clear].tolist():
            if len(placed) == n_trees:
                break
            placed.add_if_clear(x, y)
    return [Circle((x, y), radius) for x, y in placed.centers]


class _Placed:
    """Accepted tree centres in a grid of buckets, for the gap test against near ones only.

    A candidate is clear when ``dx^2 + dy^2 >= spacing^2`` for every accepted centre (the
    test, and its rounding, of measuring every centre). Buckets are a little wider than
    ``spacing``, so every centre closer than ``spacing`` lies in the 3 x 3 buckets around
    the candidate's.
    """

    def __init__(self, spacing: float) -> None:
        self.limit = spacing**2
        self.width = spacing * (1.0 + 1e-6)
        self.centers: list[tuple[float, float]] = []
        self._buckets: dict[tuple[int, int], list[tuple[float, float]]] = {}

    def __len__(self) -> int:
        return len(self.centers)

    def add_if_clear(self, x: float, y: float) -> bool:
        """Accept (x, y) if it keeps the spacing from every accepted centre."""
        i, j = math.floor(x / self.width), math.floor(y / self.width)
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                for cx, cy in self._buckets.get((i + di, j + dj), ()):
                    dx, dy = cx - x, cy - y
                    if not dx * dx + dy * dy >= self.limit:
                        return False
        self.centers.append((x, y))
        self._buckets.setdefault((i, j), []).append((x, y))
        return True
