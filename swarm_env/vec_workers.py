"""Env copies stepped in worker processes: the cores a rollout can use, same bits.

:class:`swarm_env.vec_env.SwarmVecEnv` steps its copies one after another in its own process.
On a machine with more than one core the copies can step side by side instead:
``make_vec_env(id, n_envs, workers=W)`` splits the copies into ``W`` contiguous groups
(copies ``0 .. n-1`` in order, as even as the counts allow) and runs each group in its own
process. The main process sends each group its slice of the actions, every group steps (and,
at an episode's end, resets) its copies, and the main process gathers the results in copy
order. Each copy is built, seeded and stepped exactly as in the main process, so a rollout
through workers is the in-process rollout bit for bit (tests/test_vec_workers.py).

The protocol is one request and one reply per group and call, over a
``multiprocessing.Pipe``, on numpy arrays and small dicts. The pipe carries pickles between
this package's own processes (never a file a user passed). Processes start by ``fork``
where the platform has it (Linux; as torch's own DataLoader workers do), else by ``spawn``.
A worker runs numpy and pymunk only (never torch), and the workers start when the VecEnv is
built, before training's first forward pass. (stable-baselines3's ``SubprocVecEnv`` uses
``forkserver``, whose workers import the main script again: 5-15 s each here.)

A copy's error in a worker (an argument the env refuses, bad actions) comes back as the
same exception type with the same one-line message, raised in the main process; the workers
stay usable (the main process's own checks run before any group steps, so no copy steps on
bad actions). A worker that dies (killed, out of memory) is a ``RuntimeError`` naming it.

Costs: a round trip per group and step (about 0.1 ms for 100 agents' arrays, measured in
BENCHMARKS.md beside the step itself), and one process per group (its memory is the copies'
own and one import of the package).
"""

from __future__ import annotations

import itertools
import multiprocessing
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = ["CopyStep", "LocalCopies", "WorkerCopies", "split_copies"]

#: What one copy's step gives back: (obs, rewards, terminated, truncated, info, reset), where
#: ``reset`` is ``(first observation, reset info)`` of the next episode when this one ended,
#: else None.
CopyStep = tuple[np.ndarray, np.ndarray, bool, bool, dict[str, np.ndarray], Any]


def step_copy(env: Any, actions: np.ndarray) -> CopyStep:
    """Step one copy; reset it at once when its episode ended (``DummyVecEnv``'s rule)."""
    obs, rewards, terminated, truncated, info = env.step_arrays(actions)
    reset = env.reset_arrays() if terminated or truncated else None
    return obs, rewards, bool(terminated), bool(truncated), info, reset


def describe(env: Any) -> dict[str, Any]:
    """What :class:`swarm_env.vec_env.SwarmVecEnv` checks and stacks of one copy."""
    first = env.possible_agents[0]
    return {
        "n_agents": int(env.n_agents),
        "observation_space": env.observation_space(first),
        "action_space": env.action_space(first),
        "render_mode": getattr(env, "render_mode", None),
        "type": type(env).__name__,
    }


class LocalCopies:
    """The copies in this process (what ``SwarmVecEnv(envs)`` steps by default)."""

    def __init__(self, envs: Sequence[Any]) -> None:
        self.envs = list(envs)

    def describe(self) -> list[dict[str, Any]]:
        """:func:`describe` of each copy, in copy order."""
        return [describe(env) for env in self.envs]

    def reset(self, seeds: Sequence[int | None], options: Sequence[Any]) -> list[Any]:
        """Reset copy j with ``seeds[j]`` and ``options[j]``; ``(obs, info)`` of each."""
        return [
            env.reset_arrays(seed=s, options=o)
            for env, s, o in zip(self.envs, seeds, options, strict=True)
        ]

    def step(self, actions: Sequence[np.ndarray]) -> list[CopyStep]:
        """Step copy j with ``actions[j]`` (its rows); a :data:`CopyStep` of each."""
        return [step_copy(env, a) for env, a in zip(self.envs, actions, strict=True)]

    def call(self, j: int, kind: str, name: str, args: tuple, kwargs: dict) -> Any:
        """Copy j's attribute ``name`` (``kind`` "get"), set it ("set") or call it."""
        return _call(self.envs[j], kind, name, args, kwargs)

    def close(self) -> None:
        """Close every copy."""
        for env in self.envs:
            env.close()


def _call(env: Any, kind: str, name: str, args: tuple, kwargs: dict) -> Any:
    if kind == "get":
        return getattr(env, name)
    if kind == "set":
        setattr(env, name, args[0])
        return None
    return getattr(env, name)(*args, **kwargs)


def split_copies(n_copies: int, workers: int) -> list[range]:
    """Contiguous groups of copy indices, as even as possible, none empty.

    ``split_copies(4, 2) == [range(0, 2), range(2, 4)]``; ``split_copies(5, 2) == [range(0,
    3), range(3, 5)]``. More workers than copies gives one copy a worker.
    """
    workers = max(1, min(int(workers), int(n_copies)))
    bounds = np.linspace(0, n_copies, workers + 1).round().astype(int)
    return [range(int(a), int(b)) for a, b in itertools.pairwise(bounds)]


def _context() -> Any:
    """The start method: fork where the platform has it, else spawn.

    fork on Linux (a worker starts in milliseconds, as torch's DataLoader workers do); spawn
    on macOS and Windows (each worker imports the package again).
    """
    if "fork" in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("spawn")


def _serve(conn: Any, factories: Sequence[Callable[[], Any]]) -> None:
    """A worker: build the group's copies, then answer requests until ``close``."""
    try:
        envs = [factory() for factory in factories]
        local = LocalCopies(envs)
        conn.send(("ok", local.describe()))
    except Exception as exc:  # reported to the main process, which raises it
        conn.send(("error", _error(exc)))
        conn.close()
        return
    while True:
        try:
            command, payload = conn.recv()
        except EOFError:  # the main process is gone
            break
        if command == "close":
            local.close()
            conn.send(("ok", None))
            break
        try:
            if command == "step":
                reply = local.step(payload)
            elif command == "reset":
                reply = local.reset(*payload)
            else:  # "call"
                reply = local.call(*payload)
            conn.send(("ok", reply))
        except Exception as exc:
            conn.send(("error", _error(exc)))
    conn.close()


def _error(exc: Exception) -> tuple[str, str, str]:
    kind = type(exc).__name__ if isinstance(exc, ValueError | TypeError) else "RuntimeError"
    return kind, str(exc), traceback.format_exc()


def _raise(error: tuple[str, str, str], where: str) -> None:
    kind, message, _ = error
    raise {"ValueError": ValueError, "TypeError": TypeError}.get(kind, RuntimeError)(
        message if kind in ("ValueError", "TypeError") else f"{where}: {message}"
    )


class WorkerCopies:
    """The copies in worker processes, one process a group (module notes).

    Parameters
    ----------
    factories : sequence of zero-argument callables
        One per copy, in copy order; each builds its copy in the worker (picklable: e.g.
        ``functools.partial(swarm_env.registry.env_spec(id).make, **config)``).
    workers : int >= 1
        Processes (at most one per copy).
    """

    def __init__(self, factories: Sequence[Callable[[], Any]], workers: int) -> None:
        context = _context()
        self.groups = split_copies(len(factories), workers)
        self._conns: list[Any] = []
        self._processes: list[Any] = []
        for group in self.groups:
            parent, child = context.Pipe()
            process = context.Process(
                target=_serve, args=(child, [factories[j] for j in group]), daemon=True
            )
            process.start()
            child.close()
            self._conns.append(parent)
            self._processes.append(process)
        try:
            self._descriptions = [d for g in range(len(self.groups)) for d in self._receive(g)]
        except BaseException:
            self.close()
            raise

    def _receive(self, g: int) -> Any:
        try:
            status, reply = self._conns[g].recv()
        except (EOFError, ConnectionError, OSError):
            self.close()
            raise RuntimeError(
                f"env worker {g} (copies {self.groups[g].start}..{self.groups[g].stop - 1}) "
                "died (killed or out of memory)"
            ) from None
        if status == "error":
            _raise(reply, f"env worker {g}")
        return reply

    def _all(self, requests: Sequence[tuple[str, Any]]) -> list[Any]:
        """Send each group its request, then gather the replies in group order."""
        for conn, request in zip(self._conns, requests, strict=True):
            conn.send(request)
        replies, first_error = [], None
        for g in range(len(self.groups)):
            try:
                replies.append(self._receive(g))
            except (ValueError, TypeError) as exc:  # keep the pipes in step: read every reply
                first_error = first_error or exc
        if first_error is not None:
            raise first_error
        return replies

    def describe(self) -> list[dict[str, Any]]:
        """:func:`describe` of each copy, in copy order (sent by the workers at start)."""
        return list(self._descriptions)

    def reset(self, seeds: Sequence[int | None], options: Sequence[Any]) -> list[Any]:
        """:meth:`LocalCopies.reset`, each group in its worker, side by side."""
        requests = [
            ("reset", ([seeds[j] for j in g], [options[j] for j in g])) for g in self.groups
        ]
        return [item for reply in self._all(requests) for item in reply]

    def step(self, actions: Sequence[np.ndarray]) -> list[CopyStep]:
        """:meth:`LocalCopies.step`, each group in its worker, side by side."""
        requests = [("step", [actions[j] for j in g]) for g in self.groups]
        return [item for reply in self._all(requests) for item in reply]

    def call(self, j: int, kind: str, name: str, args: tuple, kwargs: dict) -> Any:
        """:meth:`LocalCopies.call` on copy j, in its worker (the value comes back pickled)."""
        g = next(i for i, group in enumerate(self.groups) if j in group)
        self._conns[g].send(("call", (j - self.groups[g].start, kind, name, args, kwargs)))
        return self._receive(g)

    def close(self) -> None:
        """Close every copy and stop the workers (those that do not stop are terminated)."""
        for conn in self._conns:
            try:
                conn.send(("close", None))
                conn.recv()
            except (EOFError, BrokenPipeError, ConnectionError, OSError):
                pass
            conn.close()
        for process in self._processes:
            process.join(timeout=5)
            if process.is_alive():
                process.terminate()
        self._conns, self._processes = [], []
