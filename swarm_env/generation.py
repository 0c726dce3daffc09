"""Random tree layouts: trees of one radius placed by rejection sampling from a seed.

:func:`place_trees` is the sampler behind :func:`swarm_env.forests.random_forest` (and so
behind Forest-II).
"""

from __future__ import annotations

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
    centers = np.empty((0, 2))
    attempts = 0
    while centers.shape[0] < n_trees:
        if attempts >= budget:
            raise ValueError(
                f"could not place {n_trees} trees of radius {radius} with gaps of at least "
                f"{min_gap} m in x {x_range} after {attempts} attempts (placed "
                f"{centers.shape[0]}); use fewer or smaller trees or a smaller gap"
            )
        batch = rng.uniform(lo, hi, size=(_CANDIDATE_BATCH, 2))
        attempts += _CANDIDATE_BATCH
        clear = np.ones(_CANDIDATE_BATCH, dtype=bool)
        for region in keep_out:
            clear &= region.signed_distance(batch) >= radius
        # Candidates are accepted in the order drawn, so the layout depends only on the seed.
        for c in batch[clear]:
            if centers.shape[0] == n_trees:
                break
            d2 = np.sum((centers - c) ** 2, axis=1)
            if np.all(d2 >= (2 * radius + min_gap) ** 2):
                centers = np.vstack([centers, c])
    return [Circle((float(x), float(y)), radius) for x, y in centers]
