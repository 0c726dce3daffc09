"""forest_v0's actions: a dict of velocity commands, checked and turned into velocities."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["velocity_commands"]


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
    finite = np.isfinite(A).all(axis=1)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        raise ValueError(
            f"actions hold NaN or infinite values for {bad.size} agent(s), first "
            f"{possible[bad[0]]!r}: {A[bad[0]].tolist()}"
        )
    np.clip(A, -1.0, 1.0, out=A)
    norm = np.sqrt(np.sum(A * A, axis=1))
    return A * (max_speed / np.maximum(norm, 1.0))[:, None]
