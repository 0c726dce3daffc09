"""The one check every policy makes of what it is handed."""

from __future__ import annotations

from typing import Any


def live_agents(observations: Any) -> list[str]:
    """The agents named by a ParallelEnv observation dict, in its order.

    Raises
    ------
    ValueError
        If ``observations`` is not a dict of agent name to observation.
    """
    if not isinstance(observations, dict):
        raise ValueError(
            f"observations must be a dict of agent to observation; got {type(observations)}"
        )
    return list(observations)
