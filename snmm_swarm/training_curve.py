"""The learning curve a training run leaves, for either engine.

The files beside a checkpoint (``NAME.curve.json``, ``NAME.log.jsonl``), the curve's JSON
and figure, and :func:`fit_and_report`, the tail both ``snmm-swarm train`` engines share
(:mod:`snmm_swarm.train`, :mod:`snmm_swarm.train_rllib`): train, write the curve, say what
was trained, exit 130 after Ctrl-C.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from snmm_swarm.output import save_figure, write_json

__all__ = [
    "INTERRUPTED",
    "curve_path",
    "fit_and_report",
    "log_path",
    "read_curve",
    "write_curve",
    "write_figure",
]

#: Exit status after Ctrl-C (128 + SIGINT), once the final checkpoint is saved.
INTERRUPTED = 130


def curve_path(checkpoint: Path) -> Path:
    """The learning-curve JSON written beside a checkpoint."""
    return Path(checkpoint).with_suffix(".curve.json")


def log_path(checkpoint: Path) -> Path:
    """The default training log beside a checkpoint: ``NAME.log.jsonl``."""
    return Path(checkpoint).with_suffix(".log.jsonl")


def read_curve(path: Path) -> list[tuple[int, float, float]]:
    """A curve :func:`write_curve` wrote ([] if the file does not exist)."""
    if not Path(path).is_file():
        return []
    rows = json.loads(Path(path).read_text())
    return [(int(r["timesteps"]), float(r["mean_return"]), float(r["seconds"])) for r in rows]


def write_curve(curve: list[tuple[int, float, float]], path: Path) -> None:
    """The learning curve as JSON: ``[{"timesteps", "mean_return", "seconds"}, ...]``."""
    rows = [{"timesteps": t, "mean_return": r, "seconds": s} for t, r, s in curve]
    write_json(path, rows, indent=1)


def write_figure(curve: list[tuple[int, float, float]], path: Path, title: str = "") -> None:
    """Mean agent-episode return per rollout against agent-steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    if curve:
        x, y = [c[0] for c in curve], [c[1] for c in curve]
        ax.plot(x, y, marker="o", markersize=3)
    else:
        ax.text(0.5, 0.5, "no episode finished yet", ha="center", transform=ax.transAxes)
    ax.set_xlabel("agent-steps")
    ax.set_ylabel("mean episode return")
    ax.set_title(title or "PPO, one policy shared by every agent")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def fit_and_report(
    fit: Callable[[], tuple[Any, list[tuple[int, float, float]], bool]],
    *,
    steps: Callable[[Any], int],
    out: Path,
    figure: Path,
    curve_json: Path | None,
    title: str,
    quiet: bool,
    detail: str = "",
    hint: str = "",
) -> Any:
    """A training command's tail, for either engine: fit, then the curve's figure and JSON.

    ``fit()`` trains and returns (result, curve, interrupted), having saved a final
    checkpoint on a first Ctrl-C; a second Ctrl-C meanwhile exits 130 with ``out``'s last
    checkpoint as it was. Then the figure (and ``curve_json``) are written, a line says how
    many agent-steps (``steps(result)``) were trained, ``detail`` added, and ``hint`` how to
    judge the policy; an interrupted run exits 130 after all that. Returns the result.
    """
    t0 = time.perf_counter()
    try:
        result, curve, interrupted = fit()
    except KeyboardInterrupt:
        print(f"\ninterrupted again: {out} holds the last checkpoint", flush=True)
        raise SystemExit(INTERRUPTED) from None
    write_figure(curve, Path(figure), title)
    if curve_json is not None:
        write_curve(curve, Path(curve_json))
    if not quiet:
        print(
            f"{'stopped' if interrupted else 'trained'} at {steps(result)} agent-steps{detail}; "
            f"saved {out} and {figure} in {time.perf_counter() - t0:.1f} s"
        )
        print(hint)
    if interrupted:
        raise SystemExit(INTERRUPTED)
    return result
