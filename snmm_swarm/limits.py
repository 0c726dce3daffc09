"""How big a run may be: hard caps, and a memory estimate checked before any work starts.

Every command that takes an agent count or a network's widths checks them twice, before it
builds anything: while parsing, against a hard cap (:data:`MAX_AGENTS` agents,
:data:`MAX_NET_WIDTH` and :data:`MAX_NET_DEPTH` for a network), and then, with the other
options that multiply them (env copies, worker processes, PPO's rollout), against the
machine's available memory (:func:`available_memory`). The estimate is a lower bound, so a
run it refuses cannot fit; one it accepts may still need more:

- a process: :data:`PROCESS_BYTES` (the interpreter, numpy, torch, pymunk) and
  :data:`AGENT_BYTES` for each agent of its envs (the physics, the observation, the reference
  density, the controller's arrays);
- a network trained by PPO (``net_arch`` hidden widths for both the policy and the value
  network, :func:`network_parameters`): 4 bytes a parameter for each of the weights, their
  gradients and Adam's two moments;
- a minibatch: its activations, 4 bytes for each hidden width of each row, both networks;
- PPO's rollout: ``n_steps x n_slots`` rows of an observation, an action and six scalars
  (reward, return, value, log-probability, advantage, episode start), 4 bytes a number.

A refusal is a ``ValueError`` naming the argument, its value and the limit, which the command
prints on one line with exit status 2.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "AGENT_BYTES",
    "MAX_AGENTS",
    "MAX_NET_DEPTH",
    "MAX_NET_WIDTH",
    "MIN_OBSERVATION",
    "PROCESS_BYTES",
    "Demand",
    "agents_demand",
    "available_memory",
    "check_memory",
    "check_net_arch",
    "format_bytes",
    "minibatch_demand",
    "network_demand",
    "network_parameters",
    "pool_processes",
    "rollout_demand",
]

#: The most agents one process steps (every env copy together): a hard cap, memory or not.
MAX_AGENTS = 1_000_000
#: The widest hidden layer a network may have.
MAX_NET_WIDTH = 65_536
#: The most hidden layers a network may have.
MAX_NET_DEPTH = 64
#: Bytes an agent costs at least: about half of what ``snmm-swarm vlsr``'s peak RSS grows by
#: per agent (BENCHMARKS.md's scale table), so that the estimate stays a lower bound.
AGENT_BYTES = 16 * 1024
#: Bytes a process costs at least before its first agent (imports, the interpreter).
PROCESS_BYTES = 256 * 1024**2
#: The fewest numbers an observation of a registered env holds (forest_v0 sensing no tree
#: and no neighbour: 6 + 1); the network estimate uses it as the input width.
MIN_OBSERVATION = 7
#: Numbers in an action (a velocity command).
ACTION_SIZE = 2
_FLOAT = 4  # bytes of a float32
_ADAM = 4  # weights, gradients and Adam's two moments


@dataclass(frozen=True)
class Demand:
    """Memory one part of a run needs: which option asks for it, and how much.

    Parameters
    ----------
    argument : str
        The option the demand grows with (``"--n-agents"``), named in a refusal.
    value : str
        What the user gave, as a refusal quotes it (``"500000 x --workers 2"``).
    nbytes : int
        Bytes, a lower bound.
    what : str
        What the bytes hold (``"agents"``, ``"network"``, ``"rollout"``).
    """

    argument: str
    value: str
    nbytes: int
    what: str


def format_bytes(nbytes: float) -> str:
    """``1536`` -> ``"1.5 KiB"``: binary units, three significant digits."""
    value = float(nbytes)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(value) < 1024 or unit == "PiB":
            return f"{value:.3g} {unit}" if unit != "B" else f"{int(value)} B"
        value /= 1024
    raise AssertionError("unreachable")  # pragma: no cover


def _meminfo_available(path: Path = Path("/proc/meminfo")) -> int | None:
    try:
        for line in path.read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _cgroup_available(root: Path = Path("/sys/fs/cgroup")) -> int | None:
    """What a cgroup v2 memory limit leaves (``memory.max - memory.current``), if one is set."""
    try:
        limit = (root / "memory.max").read_text().strip()
        if limit == "max":
            return None
        return max(0, int(limit) - int((root / "memory.current").read_text().strip()))
    except (OSError, ValueError):
        return None


def available_memory() -> int | None:
    """Bytes this machine can still give a new run; None when no source says.

    The kernel's ``MemAvailable`` (``/proc/meminfo``), else ``os.sysconf``'s available
    physical pages, each capped by what a cgroup v2 memory limit leaves.
    """
    found = _meminfo_available()
    if found is None:
        try:
            found = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (AttributeError, OSError, ValueError):
            found = None
    cgroup = _cgroup_available()
    if cgroup is not None:
        found = cgroup if found is None else min(found, cgroup)
    return found


def agents_demand(
    n_agents: int,
    *,
    argument: str = "--n-agents",
    copies: int = 1,
    copies_option: str | None = None,
    processes: int = 1,
    processes_option: str | None = None,
) -> Demand:
    """The processes' and their agents' memory: ``processes x (PROCESS + copies n AGENT)``.

    ``copies`` env copies of ``n_agents`` agents in each of ``processes`` processes; the
    options are named in the value a refusal quotes.
    """
    if n_agents * copies > MAX_AGENTS:
        times = f" x {copies_option} {copies}" if copies_option else ""
        raise ValueError(
            f"argument {argument}: {n_agents}{times} agents exceed the limit of {MAX_AGENTS} "
            "agents in one process (snmm_swarm.limits.MAX_AGENTS)"
        )
    value = str(n_agents)
    if copies_option:
        value += f" x {copies_option} {copies}"
    if processes_option and processes > 1:
        value += f" x {processes_option} {processes}"
    nbytes = processes * (PROCESS_BYTES + copies * n_agents * AGENT_BYTES)
    return Demand(argument, value, nbytes, "agents")


def pool_processes(workers: int, tasks: int) -> int:
    """Processes a pool of ``workers`` running ``tasks`` tasks starts: 1 (serial) or fewer.

    A ``ProcessPoolExecutor`` spawns a process only for a task no idle one can take, so at
    most ``min(workers, tasks)``; one worker or one task runs in the calling process.
    """
    if workers <= 1 or tasks <= 1:
        return 1
    return min(workers, tasks)


def check_net_arch(net_arch: Sequence[int], argument: str | None = "--net-arch") -> tuple[int, ...]:
    """``net_arch`` within :data:`MAX_NET_WIDTH` and :data:`MAX_NET_DEPTH`, as a tuple.

    Raises
    ------
    ValueError
        Naming the argument (unless None: argparse names it), the widths and the cap.
    """
    arch = tuple(net_arch)
    prefix = f"argument {argument}: " if argument else ""
    if len(arch) > MAX_NET_DEPTH:
        raise ValueError(
            f"{prefix}{len(arch)} hidden layers exceed the limit of {MAX_NET_DEPTH} "
            "(snmm_swarm.limits.MAX_NET_DEPTH)"
        )
    for width in arch:
        if width > MAX_NET_WIDTH:
            raise ValueError(
                f"{prefix}width {width} exceeds the limit of {MAX_NET_WIDTH} "
                "(snmm_swarm.limits.MAX_NET_WIDTH)"
            )
    return arch


def network_parameters(
    net_arch: Sequence[int], n_inputs: int = MIN_OBSERVATION, n_outputs: int = ACTION_SIZE
) -> int:
    """Parameters of PPO's actor-critic: two MLPs of ``net_arch``, their heads, a log std.

    ``2 Σ_l (w_{l-1} w_l + w_l)`` over the hidden layers (``w_0 = n_inputs``), the action
    head ``w_L n_outputs + n_outputs``, the value head ``w_L + 1`` and ``n_outputs`` log
    standard deviations (stable-baselines3's ``ActorCriticPolicy`` with
    ``net_arch=dict(pi=..., vf=...)``).
    """
    widths = [n_inputs, *net_arch]
    hidden = sum(a * b + b for a, b in itertools.pairwise(widths))
    last = widths[-1]
    return 2 * hidden + (last * n_outputs + n_outputs) + (last + 1) + n_outputs


def network_demand(net_arch: Sequence[int], *, argument: str = "--net-arch") -> Demand:
    """The network's weights, their gradients and Adam's two moments (4 bytes each)."""
    arch = check_net_arch(net_arch, argument)
    value = ",".join(str(w) for w in arch)
    return Demand(argument, value, _ADAM * _FLOAT * network_parameters(arch), "network")


def minibatch_demand(
    batch_size: int,
    net_arch: Sequence[int],
    *,
    argument: str = "--batch-size",
    default: bool = False,
) -> Demand:
    """A minibatch's activations: ``batch_size`` rows of every hidden width, both networks.

    ``default``: the size is the command's default (a quarter of the rollout), so said.
    """
    nbytes = 2 * _FLOAT * batch_size * sum(net_arch)
    value = f"{batch_size} rows" + (" (the default, a quarter of the rollout)" if default else "")
    return Demand(argument, value, nbytes, "minibatch")


def rollout_demand(n_steps: int, n_slots: int, *, argument: str = "--n-steps") -> Demand:
    """PPO's rollout buffer: ``n_steps x n_slots`` rows of float32 (observation, action, 6)."""
    row = _FLOAT * (MIN_OBSERVATION + ACTION_SIZE + 6)
    return Demand(argument, f"{n_steps} x {n_slots} agents", n_steps * n_slots * row, "rollout")


def check_memory(*demands: Demand, available: int | None = None) -> None:
    """Refuse a run whose demands, together, exceed the available memory.

    Parameters
    ----------
    *demands : Demand
    available : int, optional
        Bytes; default :func:`available_memory` (no check when it is unknown).

    Raises
    ------
    ValueError
        Naming the argument of the largest demand, its value, the estimate (each part when
        there are several) and the memory available.
    """
    if available is None:
        available = available_memory()
    total = sum(d.nbytes for d in demands)
    if available is None or total <= available:
        return
    largest = max(demands, key=lambda d: d.nbytes)
    parts = ""
    if len(demands) > 1:
        parts = " (" + ", ".join(f"{d.what} {format_bytes(d.nbytes)}" for d in demands) + ")"
    raise ValueError(
        f"argument {largest.argument}: {largest.value} would need at least "
        f"{format_bytes(total)} of memory{parts}, more than the {format_bytes(available)} "
        "available (snmm_swarm.limits' estimate)"
    )
