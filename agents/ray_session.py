"""A Ray session for the work the package sends to Ray: join a cluster or start a local Ray.

:func:`ray_session` is the one place that decides where Ray work runs, for RLlib training
(``snmm-swarm train --engine rllib``) and the benchmark's episodes as Ray tasks
(``snmm-swarm benchmark --ray``): ``address`` (``HOST:PORT`` of a head started with
``ray start --head``, or ``"auto"``: the one ``ray start`` runs on this machine), else
the ``RAY_ADDRESS`` variable, else a new local Ray started for the block and stopped after
it (never a cluster some ``ray start`` left on this machine unnamed). A Ray already
initialised in this process is used as it is and left running. Needs the ``distributed``
extra.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
from collections.abc import Iterator
from typing import Any

__all__ = ["CONNECT_TIMEOUT", "check_reachable", "cluster_cpus", "ray_session"]

#: Seconds :func:`check_reachable` waits for a cluster's port to answer.
CONNECT_TIMEOUT = 10.0


def check_reachable(address: str, timeout: float = CONNECT_TIMEOUT) -> None:
    """Fail fast if a ``HOST:PORT`` address (``ray://`` too) does not accept a TCP connection.

    ``ray.init`` retries an unreachable address for minutes; this answers in ``timeout``
    seconds. Addresses without a port (``auto``, ``local``) are left to Ray.

    Raises
    ------
    ValueError
        Naming the address and why it could not be reached.
    """
    text = address.split("://", 1)[-1]
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        return
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except OSError as exc:
        raise ValueError(
            f"no Ray cluster answers at {address!r} ({exc.strerror or exc}): start one with "
            "ray start --head, or give its address"
        ) from None


@contextlib.contextmanager
def ray_session(
    address: str | None = None, *, quiet: bool = False, num_cpus: int | None = None
) -> Iterator[Any]:
    """Within the block Ray is initialised; yields the ``ray`` module.

    Parameters
    ----------
    address : str, optional
        The cluster to join; None: ``RAY_ADDRESS`` if set, else a local Ray.
    quiet : bool
        Keep the workers' output and Ray's warnings off the terminal.
    num_cpus : int, optional
        CPUs of a local Ray (default: the machine's); not used when joining a cluster.

    Raises
    ------
    ValueError
        If Ray is not installed, or the cluster cannot be reached (one line).
    """
    try:
        import ray
    except ImportError as exc:
        raise ValueError(
            f"this needs Ray ({exc}): install the distributed extra: "
            "pip install 'snmm-swarm[distributed]'"
        ) from None
    if quiet:
        logging.getLogger("ray").setLevel(logging.ERROR)
    started = not ray.is_initialized()
    if started:
        target = address if address is not None else os.environ.get("RAY_ADDRESS")
        kwargs: dict[str, Any] = {}
        if target:
            check_reachable(target)
        else:  # a new local Ray, not one a `ray start` on this machine may have left
            target = "local"
            if num_cpus is not None:
                kwargs["num_cpus"] = num_cpus
        try:
            ray.init(
                address=target,
                include_dashboard=False,
                log_to_driver=not quiet,
                logging_level=logging.ERROR if quiet else logging.WARNING,
                **kwargs,
            )
        except (ConnectionError, RuntimeError, ValueError) as exc:
            reason = " ".join(str(exc).split())[:300]
            raise ValueError(f"cannot start or join Ray (address {address!r}): {reason}") from None
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def cluster_cpus() -> float:
    """The CPUs of the Ray cluster this process is connected to."""
    import ray

    return float(ray.cluster_resources().get("CPU", 0.0))
