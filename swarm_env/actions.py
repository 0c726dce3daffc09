"""forest_v0's actions: velocity commands (a dict or an array), checked, turned into velocities."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["velocity_array", "velocity_commands"]


def velocity_commands(
    actions: Any, live: list[str], possible: list[str], max_speed: float
) -> np.ndarray:
    """Check the actions dict and turn it into velocities, shape (len(possible), 2).

    Each command ``a`` is clipped to ``[-1, 1]^2`` and set as the velocity
    ``max_speed * a / max(1, |a|)``: its direction, at most ``max_speed``.

    Parameters
    ----------
    actions : dict of agent to array-like, shape (2,)
        One command for every live agent.
    live : list of str
        The live agents (all of ``possible`` while an episode runs).
    possible : list of str
        Every agent, in row order.
    max_speed : float
        Top speed, m/s.

    Raises
    ------
    ValueError
        On a non-dict, missing or extra agents, a command that is not 2 real numbers (bools
        and strings are not), or NaN / infinite values; the message names the first
        offending agent.
    """
    if not isinstance(actions, dict):
        raise ValueError(f"actions must be a dict of agent to action; got {type(actions)}")
    if len(actions) != len(live) or actions.keys() != set(live):
        order = {a: i for i, a in enumerate(possible)}
        missing = sorted(set(live) - set(actions), key=order.get)
        extra = sorted(set(actions) - set(live), key=str)
        raise ValueError(
            f"actions must hold exactly the live agents: missing {missing[:5]}"
            f"{' ...' if len(missing) > 5 else ''} ({len(missing)}), unexpected "
            f"{extra[:5]}{' ...' if len(extra) > 5 else ''} ({len(extra)})"
        )
    values = [actions[a] for a in possible]
    try:
        A = np.array(values)
        A = A.astype(np.float64) if A.dtype.kind in "iuf" else None
    except (TypeError, ValueError):
        A = None
    if A is None or A.shape != (len(possible), 2):
        for a, v in zip(possible, values, strict=True):
            try:
                arr = np.asarray(v)
            except (TypeError, ValueError):
                arr = None
            # Not cast to float first: that turns None into NaN and drops an imaginary
            # part. A bool is not a number (planners.validation's rule).
            if arr is None or arr.shape != (2,) or arr.dtype.kind not in "iuf":
                raise ValueError(
                    f"actions[{a!r}] must be 2 numbers (a velocity command of shape (2,)); "
                    f"got {v!r}"
                )
        raise ValueError(f"actions must stack to shape ({len(possible)}, 2)")
    return _velocities(A, max_speed, possible)


def velocity_array(actions: Any, n_agents: int, max_speed: float) -> np.ndarray:
    """Check an array of commands, one row per agent, and turn it into velocities.

    The array path of :func:`velocity_commands` (same clipping, same velocities bit for
    bit); row ``i`` is ``agent_i``.

    Parameters
    ----------
    actions : array-like, shape (n_agents, 2)
        Real numbers (integers or floats; bools are not numbers).
    n_agents : int
    max_speed : float
        Top speed, m/s.

    Returns
    -------
    ndarray, shape (n_agents, 2), float64
        The velocities, m/s.

    Raises
    ------
    ValueError
        On a wrong shape or dtype, or NaN / infinite values (naming the first bad row).
    """
    try:
        A = np.asarray(actions)
    except (TypeError, ValueError):
        A = None
    if A is None or A.shape != (n_agents, 2) or A.dtype.kind not in "iuf":
        got = "an unreadable value" if A is None else f"shape {A.shape}, dtype {A.dtype}"
        raise ValueError(f"actions must be real numbers of shape ({n_agents}, 2); got {got}")
    return _velocities(A.astype(np.float64), max_speed, None)


def _velocities(A: np.ndarray, max_speed: float, names: list[str] | None) -> np.ndarray:
    """Velocities from float64 commands A (n, 2), modified in place; refuses NaN / inf."""
    if not np.isfinite(A).all():
        bad = np.flatnonzero(~np.isfinite(A).all(axis=1))
        first = f"agent_{bad[0]}" if names is None else names[bad[0]]
        raise ValueError(
            f"actions hold NaN or infinite values for {bad.size} agent(s), first "
            f"{first!r}: {A[bad[0]].tolist()}"
        )
    np.clip(A, -1.0, 1.0, out=A)
    norm = np.sqrt(np.sum(A * A, axis=1))
    return A * (max_speed / np.maximum(norm, 1.0))[:, None]
