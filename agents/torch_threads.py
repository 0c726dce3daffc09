"""Torch's intra-op threads by one rule, wherever the package runs a torch policy.

torch starts one intra-op thread per core in every process. When several processes share
the cores (benchmark workers, parallel episodes, a sweep's trials) each one's thread pool
then contends with the others' and a small forward pass waits on its own threads. The rule:

    threads = requested                     if a number is requested (``--torch-threads``),
    threads = max(1, cores // workers)      otherwise,

with ``cores`` the CPUs this process may run on (``os.sched_getaffinity``) and ``workers``
the processes running torch side by side: one thread a worker when there are as many workers
as cores, all cores for a process alone (torch's own default then).
"""

from __future__ import annotations

import os

from planners.validation import check_int

__all__ = ["available_cores", "set_torch_threads", "torch_threads"]


def available_cores() -> int:
    """The CPUs this process may run on (its affinity mask; ``os.cpu_count()`` without one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on every platform
        return os.cpu_count() or 1


def torch_threads(requested: int | None, *, workers: int, cores: int | None = None) -> int:
    """The rule's number of threads (module notes), without setting anything.

    Parameters
    ----------
    requested : int >= 1 or None
        An explicit number (wins), or None for the rule.
    workers : int, >= 1
        Processes running torch side by side on these cores, this one included.
    cores : int >= 1, optional
        The cores they share (default :func:`available_cores`).

    Raises
    ------
    ValueError
        Naming the argument, for a non-integer or a value below 1.
    """
    workers = check_int(workers, "workers", low=1)
    if requested is not None:
        return check_int(requested, "torch_threads", low=1)
    cores = available_cores() if cores is None else check_int(cores, "cores", low=1)
    return max(1, cores // workers)


def set_torch_threads(requested: int | None = None, *, workers: int = 1) -> int:
    """Set torch's intra-op threads in this process by the rule; returns the number set.

    ``torch.set_num_threads(torch_threads(requested, workers=workers))``. Call it once in
    every process that runs a torch policy, before its first forward pass (in a worker
    process: at the worker's start). torch is imported here, not at module load.

    Parameters
    ----------
    requested : int >= 1 or None
        ``--torch-threads``; None for the rule.
    workers : int, >= 1
        Processes running torch side by side, this one included.

    Returns
    -------
    int
        The threads set (``torch.get_num_threads()`` afterwards).

    Raises
    ------
    ValueError
        For a bad ``requested`` or ``workers``.
    """
    n = torch_threads(requested, workers=workers)
    import torch

    torch.set_num_threads(n)
    return torch.get_num_threads()
