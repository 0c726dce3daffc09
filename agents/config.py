"""Configuration of the paper's microscopic controller: gains, bandwidth, ρ_0, grid.

One frozen dataclass, :class:`PotentialFieldConfig`, validated once at construction; the
controller (:mod:`agents.controller`) reads nothing else.

Why the defaults are small: a larger ρ_0 or g_CA makes the packed swarm jitter at the goal
(agents bounce between repulsion and attraction every control period), which lengthens
paths.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from planners.validation import check_float

__all__ = ["PotentialFieldConfig"]

#: The fields that may be 0 (a gain of 0 switches its term off); the others must be > 0.
_MAY_BE_ZERO = ("attraction_gain", "avoidance_gain", "flow_gain", "feedforward_gain")


@dataclass(frozen=True)
class PotentialFieldConfig:
    """Parameters of the microscopic controller, validated once.

    Parameters
    ----------
    attraction_gain : float, >= 0
        g_Att, the weight of the KDE attraction (per agent, after scaling U_Att by N);
        units m^4/s, so that ``attraction_gain * N * ∂U_Att/∂x_n`` is a velocity in m/s.
    avoidance_gain : float, >= 0
        g_CA, the weight of the collision-avoidance potential; units m^4/s (U_CA is in
        1/m^2, its gradient in 1/m^3).
    bandwidth : float, > 0
        h, the KDE bandwidth in metres.
    rho_0 : float, > 0
        ρ_0, the distance (surface to surface, metres) within which the repulsion acts.
    rho_min : float, > 0
        Below this distance the repulsive potential continues linearly (finite force).
        Must be smaller than ``rho_0``.
    resolution : float, > 0
        Largest cell size of the grid on which U_Att and its gradient are evaluated, metres.
    flow_gain : float, >= 0
        Our addition beyond the paper: the rate (1/s) of the pull toward the responsible
        planned component for agents outside its ``flow_radius`` ellipse. 0 disables it.
    flow_radius : float, > 0
        Mahalanobis radius of the ellipse inside which the mean-flow term is zero.
    feedforward_gain : float, >= 0
        Our addition beyond the paper: the weight of the planned components' own velocity
        (Σ_i γ_ni dμ_i/dt, from consecutive re-timed iterates), so that agents move with the
        plan instead of only being pulled after it. 0 disables it.
    safety_margin : float, > 0
        Our addition beyond the paper: a safety filter. After saturation, the velocity
        component toward the nearest tree or wall is cut so that one control period at that
        velocity leaves at least this clearance (metres): inward speed <= (ρ - margin) / dt.
        Tangential motion is kept, so agents slide around trees instead of into them.
    """

    attraction_gain: float = 50.0
    avoidance_gain: float = 6e-5
    bandwidth: float = 0.5
    rho_0: float = 0.08
    rho_min: float = 0.005
    resolution: float = 0.2
    flow_gain: float = 1.0
    flow_radius: float = 2.5
    feedforward_gain: float = 1.0
    safety_margin: float = 0.02

    def __post_init__(self) -> None:
        for f in fields(self):
            v = check_float(
                getattr(self, f.name),
                f"PotentialFieldConfig.{f.name}",
                low=0.0,
                low_open=f.name not in _MAY_BE_ZERO,
            )
            object.__setattr__(self, f.name, v)
        if self.rho_min >= self.rho_0:
            raise ValueError(
                f"PotentialFieldConfig.rho_min must be smaller than rho_0={self.rho_0}; "
                f"got {self.rho_min}"
            )

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PotentialFieldConfig:
        """A config from a mapping; unknown keys are an error."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(
                f"unknown PotentialFieldConfig key(s) {unknown}; known: {sorted(known)}"
            )
        return cls(**data)
