"""Typed command-line arguments: argparse ``type=`` functions over ``planners.validation``.

Each function takes the text the user typed and returns the value, or raises
``argparse.ArgumentTypeError`` with a message that quotes the value; argparse prefixes the
argument's name, so every bad argument is refused in one line, before any work starts:
``snmm-swarm plan: error: argument --resolution: must be a finite number > 0; got inf``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from planners.validation import check_float, check_int
from snmm_swarm.output import check_output_dir, check_output_file

__all__ = [
    "agent_count",
    "figure_file",
    "float_in",
    "forest_name",
    "gif_file",
    "input_file",
    "int_at_least",
    "output_dir",
    "output_file",
    "path",
    "policy_name",
    "ray_address",
    "seed",
    "suite_policy",
]


def _refuse(exc: ValueError) -> argparse.ArgumentTypeError:
    # planners.validation names the field first ("value must be ..."); argparse names the
    # argument instead, so the message starts at "must".
    message = str(exc)
    return argparse.ArgumentTypeError(
        message[message.find("must") :] if "must" in message else message
    )


def int_at_least(low: int, high: int | None = None) -> Callable[[str], int]:
    """A ``type=`` for an integer >= ``low`` (and <= ``high``; ``1.5``, ``1e3`` are refused)."""

    def parse(text: str) -> int:
        try:
            value: Any = int(text)
        except ValueError:
            value = text
        try:
            return check_int(value, "value", low=low, high=high)
        except ValueError as exc:
            raise _refuse(exc) from None

    parse.__name__ = f"int_at_least_{low}"
    return parse


def agent_count(low: int = 1) -> Callable[[str], int]:
    """A ``type=`` for an agent count: an integer in ``[low, snmm_swarm.limits.MAX_AGENTS]``.

    The hard cap; :func:`snmm_swarm.limits.check_memory` then checks the count, with the
    options that multiply it, against the machine's memory.
    """
    from snmm_swarm.limits import MAX_AGENTS

    at_least = int_at_least(low)

    def parse(text: str) -> int:
        n = at_least(text)
        if n > MAX_AGENTS:
            raise argparse.ArgumentTypeError(
                f"{n} agents exceed the limit of {MAX_AGENTS} agents in one process "
                "(snmm_swarm.limits.MAX_AGENTS)"
            )
        return n

    parse.__name__ = f"agent_count_{low}"
    return parse


def seed(text: str) -> int:
    """A ``type=`` for a seed: an integer >= 0."""
    return int_at_least(0)(text)


def float_in(
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> Callable[[str], float]:
    """A ``type=`` for a finite number within bounds (``inf``, ``nan`` are refused)."""

    def parse(text: str) -> float:
        try:
            value: Any = float(text)
        except ValueError:
            value = text
        try:
            return check_float(
                value, "value", low=low, high=high, low_open=low_open, high_open=high_open
            )
        except ValueError as exc:
            raise _refuse(exc) from None

    parse.__name__ = "float_in"
    return parse


def path(text: str) -> Path:
    """A ``type=`` for a path checked later (e.g. with other options): refuses only ``""``.

    ``Path("")`` is the current directory, so an empty argument would otherwise be taken
    for it.
    """
    if text == "":
        raise argparse.ArgumentTypeError("empty path")
    return Path(text)


def input_file(text: str) -> Path:
    """A ``type=`` for a file to read: not empty, not a directory (whether it exists: later)."""
    found = path(text)
    if found.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a directory, not a file")
    return found


def output_file(text: str) -> Path:
    """A ``type=`` for a result file: writable, not a directory, its directory creatable."""
    try:
        return check_output_file(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def output_dir(text: str) -> Path:
    """A ``type=`` for a directory of result files: a writable directory, or creatable."""
    try:
        return check_output_dir(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def figure_file(text: str) -> Path:
    """A ``type=`` for a figure: :func:`output_file` in a format matplotlib writes."""
    path = output_file(text)
    formats = _figure_formats()
    suffix = path.suffix.removeprefix(".").lower()
    if suffix and suffix not in formats:
        raise argparse.ArgumentTypeError(
            f"{text!r}: matplotlib cannot write .{suffix} files; use one of "
            f"{', '.join('.' + f for f in sorted(formats))}"
        )
    return path


def _figure_formats() -> set[str]:
    from matplotlib.backend_bases import FigureCanvasBase

    return set(FigureCanvasBase.get_supported_filetypes())


def gif_file(text: str) -> Path:
    """A ``type=`` for an animation: :func:`output_file` ending in ``.gif``."""
    path = output_file(text)
    if path.suffix.lower() != ".gif":
        raise argparse.ArgumentTypeError(f"{text!r} must end in .gif")
    return path


def forest_name(text: str) -> str:
    """A ``type=`` for a forest: a name ``swarm_env.make_forest`` reads.

    A registered name, ``random-SEED`` or an existing forest ``.json``
    (``swarm_env.forests.parse_forest_name``). The file is read later (by ``make_forest``);
    here it must exist.
    """
    from swarm_env.forests import parse_forest_name

    if text == "":
        raise argparse.ArgumentTypeError(
            "empty path (give forest-i, forest-ii, random-SEED or a .json)"
        )
    try:
        parse_forest_name(text)
    except ValueError as exc:
        if Path(text).is_dir():
            raise argparse.ArgumentTypeError(
                f"{text!r} is a directory, not a forest .json file"
            ) from None
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _check_policy_text(text: str) -> None:
    if text == "":  # Path("") is the current directory, which would pass for a checkpoint
        raise argparse.ArgumentTypeError("empty path (give a policy name or a file)")


def policy_name(text: str) -> str:
    """A ``type=`` for a policy: a registered name (``agents.policies``) or an existing file."""
    from agents.evaluation import POLICIES
    from agents.policies import registered_policies

    _check_policy_text(text)
    if text in registered_policies() or Path(text).is_file() or Path(text).is_dir():
        return text
    raise argparse.ArgumentTypeError(
        f"policy file {text!r} does not exist (use {' or '.join(POLICIES)} or the path of a "
        "trained policy .zip or RLlib checkpoint)"
    )


def suite_policy(text: str) -> str:
    """A ``type=`` for ``benchmark --policy``: :func:`policy_name` or ``pretrained``.

    ``pretrained`` is refused when the installation ships no policy.
    """
    from agents.evaluation import POLICIES
    from agents.loading import NO_PRETRAINED, PRETRAINED, SHIPPED, pretrained_resource

    _check_policy_text(text)
    if text in SHIPPED:
        if not pretrained_resource(text).is_file():
            raise argparse.ArgumentTypeError(NO_PRETRAINED)
        return text
    if text in POLICIES or Path(text).is_file() or Path(text).is_dir():
        return text
    raise argparse.ArgumentTypeError(
        f"policy file {text!r} does not exist (use {', '.join(POLICIES)}, {PRETRAINED} or the "
        "path of a trained policy .zip or RLlib checkpoint)"
    )


def ray_address(text: str) -> str:
    """A ``type=`` for ``--address``: a Ray cluster's address (``HOST:PORT``, ``auto``)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"must be a Ray address like HOST:6379; got {text!r}")
    return text.strip()
