"""The distribution path planners by name: the one list the env, the scripts and the command read.

``PLANNERS[name](start, goal, ...)`` plans from a start mixture to a goal mixture and returns
a :class:`~planners.trajectory.DensityTrajectory` whose ``planner`` field is ``name``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any

from planners.apf import plan_gmm_apf, plan_snmm_apf
from planners.displacement import plan_displacement_interpolation
from planners.validation import check_choice

__all__ = ["PLANNERS", "get_planner"]

#: Planner name -> planner function, in the paper's order (SNMM-DI, SNMM-APF, GMM-APF).
PLANNERS: Mapping[str, Callable[..., Any]] = MappingProxyType(
    {
        "snmm-di": plan_displacement_interpolation,
        "snmm-apf": plan_snmm_apf,
        "gmm-apf": plan_gmm_apf,
    }
)


def get_planner(name: Any) -> Callable[..., Any]:
    """The planner function registered as ``name``; a ValueError naming the choices if none."""
    return PLANNERS[check_choice(name, "planner", PLANNERS)]
