"""Parameter sweeps: a grid of settings, one job per setting, in worker processes.

What ``snmm-swarm paper-controller-sweep`` and ``snmm-swarm repulsion-sweep`` share:
:func:`grid` spells a grid out as a list of settings (the last axis varying fastest) and
:func:`run_grid` runs a picklable function on every setting, in spawned worker processes
with a progress bar, returning the results in the grid's order whatever order the workers
finish in, so that the same grid gives the same results for any number of workers.
"""

from __future__ import annotations

import itertools
import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from planners.validation import check_bool, check_float, check_int

__all__ = ["grid", "run_grid"]


def grid(**axes: Sequence[float]) -> list[dict[str, float]]:
    """Every combination of the axes' values, as settings ``{axis: value}``.

    Parameters
    ----------
    **axes : sequence of float
        Each axis's values, in order; every axis must have at least one value, and the
        values are checked to be numbers (a bool is not a number).

    Returns
    -------
    list of dict
        ``len = prod(len(values))``, the last axis varying fastest.

    Raises
    ------
    ValueError
        For an empty axis, a repeated value or a value that is not a finite number.
    """
    names = list(axes)
    values = []
    for name in names:
        column = [check_float(v, name) for v in axes[name]]
        if not column:
            raise ValueError(f"the sweep's {name} axis needs at least one value")
        if len(set(column)) != len(column):
            raise ValueError(f"the sweep's {name} axis repeats a value: {column}")
        values.append(column)
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*values)]


def run_grid(
    func: Callable[[dict[str, float]], dict[str, Any]],
    settings: list[dict[str, float]],
    *,
    workers: int = 1,
    progress: bool = True,
    desc: str = "sweep",
) -> list[dict[str, Any]]:
    """``[{**setting, **func(setting)} for setting in settings]``, in worker processes.

    Parameters
    ----------
    func : callable
        A module-level function (workers are spawned, so it must pickle by name).
    settings : list of dict
    workers : int, >= 1
        Worker processes; 1 runs every job in this process.
    progress : bool
        A tqdm bar over the jobs.
    desc : str
        The bar's label.

    Returns
    -------
    list of dict
        One per setting, in the order of ``settings``.
    """
    from tqdm.auto import tqdm

    workers = check_int(workers, "workers", low=1)
    progress = check_bool(progress, "progress")
    results: dict[int, dict[str, Any]] = {}
    bar = tqdm(total=len(settings), disable=not progress, desc=desc, unit="run")
    try:
        if workers == 1 or len(settings) <= 1:
            for i, setting in enumerate(settings):
                results[i] = func(setting)
                bar.update(1)
        else:
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
                futures = {pool.submit(func, s): i for i, s in enumerate(settings)}
                for future in as_completed(futures):
                    results[futures[future]] = future.result()
                    bar.update(1)
    finally:
        bar.close()
    return [{**settings[i], **results[i]} for i in range(len(settings))]
