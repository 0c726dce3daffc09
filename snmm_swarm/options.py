"""The options several subcommands share, each added to a parser by one function.

A subcommand module's ``add_arguments(parser)`` calls these for the options it has in
common with others, so that their names, types, defaults and help read alike everywhere:
``--env`` (a registered env id), ``--policy`` with ``--trust-pickle`` (the consent to
unpickle a foreign policy file), ``--forest``, ``--json``, ``--quiet``, ``--shield`` (the
policy wears the safety shield) and ``--torch-threads``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from snmm_swarm import arguments as types

__all__ = [
    "FOREST_HELP",
    "add_env",
    "add_forest",
    "add_json",
    "add_policy",
    "add_quiet",
    "add_shield",
    "add_torch_threads",
    "add_trust_pickle",
    "check_swarm_memory",
    "checked_path",
    "options",
]

FOREST_HELP = "forest-i, forest-ii, random-SEED, or a forest .json"


def add_env(p: argparse.ArgumentParser, default: str | None, what: str | None = None) -> None:
    """``--env ID``: one of ``swarm_env.registered_envs()`` (``default`` None: decided later)."""
    from swarm_env import registered_envs

    p.add_argument("--env", choices=registered_envs(), default=default, help=what)


def add_trust_pickle(p: argparse.ArgumentParser) -> None:
    """``--trust-pickle``: load a foreign policy or checkpoint file although it unpickles."""
    p.add_argument(
        "--trust-pickle",
        action="store_true",
        help="load a foreign stable-baselines3 zip, VecNormalize pickle or RLlib checkpoint: "
        "unpickling runs code from the file, so only for files you trust",
    )


def add_policy(p: argparse.ArgumentParser) -> None:
    """``--policy NAME`` (any name ``agents.make_policy`` resolves) and ``--trust-pickle``.

    ``types.suite_policy`` checks the name: ``baseline``, ``random``, ``orca``, ``hl``,
    ``pretrained`` or an existing path.
    """
    p.add_argument(
        "--policy",
        type=types.suite_policy,
        default="baseline",
        help="baseline, random, orca, hl (the orca extra), pretrained, a trained policy .zip "
        "or an RLlib checkpoint",
    )
    add_trust_pickle(p)


def add_forest(p: argparse.ArgumentParser, default: str, what: str | None = FOREST_HELP) -> None:
    """``--forest NAME``: a name ``swarm_env.make_forest`` reads (checked while parsing)."""
    p.add_argument("--forest", type=types.forest_name, default=default, help=what)


def add_json(p: argparse.ArgumentParser, what: str) -> None:
    """``--json PATH`` (checked before any work, stored as ``json_path``)."""
    p.add_argument("--json", dest="json_path", metavar="PATH", type=types.output_file, help=what)


def add_quiet(p: argparse.ArgumentParser, what: str = "no progress lines or bars") -> None:
    """``--quiet``."""
    p.add_argument("--quiet", action="store_true", help=what)


def add_shield(p: argparse.ArgumentParser) -> None:
    """``--shield``: the policy wears the safety shield (``agents.Shielded``, default settings)."""
    p.add_argument(
        "--shield",
        action="store_true",
        help="the policy wears the safety shield (swarm_env.shield.ShieldConfig's defaults); "
        "rows name it POLICY+shield",
    )


def add_torch_threads(p: argparse.ArgumentParser, workers: str) -> None:
    """``--torch-threads N``: torch's threads a process (default: the rule, cores // workers)."""
    p.add_argument(
        "--torch-threads",
        type=types.int_at_least(1),
        default=None,
        metavar="N",
        help=f"torch's threads in each process running a torch policy (default: cores // "
        f"{workers}, agents.set_torch_threads' rule)",
    )


def options(args: argparse.Namespace) -> dict[str, Any]:
    """The parsed options as keyword arguments of a ``command`` (the subcommand's name left out)."""
    return {k: v for k, v in vars(args).items() if k != "command"}


def checked_path(check: Callable[[Path], Path], path: Path, argument: str) -> Path:
    """``check(path)`` (an output-path check), its ``ValueError`` prefixed with the argument."""
    try:
        return check(path)
    except ValueError as exc:
        raise ValueError(f"argument {argument}: {exc}") from None


def check_swarm_memory(
    n_agents: int, *, processes: int = 1, processes_option: str | None = None
) -> None:
    """Refuse, before any work, ``processes`` processes of ``n_agents`` agents too big to fit.

    :func:`snmm_swarm.limits.check_memory` on :func:`snmm_swarm.limits.agents_demand`: one
    line naming ``--n-agents`` (and ``processes_option``), the estimate and the memory
    available.
    """
    from snmm_swarm.limits import agents_demand, check_memory

    check_memory(agents_demand(n_agents, processes=processes, processes_option=processes_option))
