"""The benchmark suite's summary: one number a metric, and its spread over layouts.

:func:`summarise` reduces the rows of :func:`agents.benchmark.run_suite` (one per layout and
episode seed) by the reductions of :data:`METRICS`; ``agents.benchmark`` re-exports both.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["METRICS", "summarise"]

#: Summary metrics: name -> (row key, how the episodes are reduced).
METRICS: dict[str, tuple[str, str]] = {
    "success_rate": ("success", "mean"),
    "episode_steps": ("episode_steps", "median"),
    "path_length": ("length_mean", "median"),
    "tree_contacts": ("tree_contacts", "median"),
    "agent_contacts": ("agent_contacts", "median"),
    "final_w2": ("final_distance", "median"),
    "safety_rate": ("safety_rate", "mean"),
}


def _reduce(values: np.ndarray, how: str) -> float:
    return float(np.mean(values) if how == "mean" else np.median(values))


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The suite's summary: each metric over episodes, and its spread over layouts.

    For each metric of :data:`METRICS`: ``value`` reduces the episodes' values (success
    rate: the mean of ``success``; the others the median over episodes of the episode's
    ``episode_steps``, ``length_mean`` (path length averaged over agents),
    ``tree_contacts``, ``agent_contacts``, ``final_distance`` (final W2 to the goal)); the
    safety rate is the mean over episodes of each episode's ``safety_rate`` (the fraction of
    agents that never touched a tree or another agent). The
    spread is over layouts: the same reduction over each layout's episodes gives one value a
    layout, and ``layout_q25`` / ``layout_q75`` (numpy's linear percentiles, the IQR's ends),
    ``layout_min`` / ``layout_max`` are taken over those.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`agents.benchmark.run_suite` (each needs ``forest`` and the metrics' keys).

    Returns
    -------
    dict
        ``episodes``, ``layouts`` (counts) and, per metric name, a dict with ``value``,
        ``layout_q25``, ``layout_q75``, ``layout_min``, ``layout_max``.

    Raises
    ------
    ValueError
        If ``rows`` is empty.
    """
    if not rows:
        raise ValueError("rows must hold at least one episode; got none")
    layouts: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        layouts.setdefault(row["forest"], []).append(row)
    summary: dict[str, Any] = {"episodes": len(rows), "layouts": len(layouts)}
    for metric, (key, how) in METRICS.items():
        values = np.array([float(r[key]) for r in rows])
        per_layout = np.array(
            [_reduce(np.array([float(r[key]) for r in group]), how) for group in layouts.values()]
        )
        q25, q75 = np.percentile(per_layout, [25.0, 75.0])
        summary[metric] = {
            "value": _reduce(values, how),
            "layout_q25": float(q25),
            "layout_q75": float(q75),
            "layout_min": float(per_layout.min()),
            "layout_max": float(per_layout.max()),
        }
    return summary
