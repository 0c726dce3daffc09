"""The arguments of a forest_v0 environment, validated once into a frozen record.

:class:`EnvConfig` holds every argument of :class:`~swarm_env.forest_env.ForestEnv` (whose
docstring describes them). Numbers are checked with :mod:`planners.validation` (a bool is not
a number) and stored as plain ``int`` / ``float`` (``np.int64(3)`` becomes ``3``, ``1``
becomes ``1.0``), so that the plan cache's key does not depend on how a number was spelled.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from planners.registry import PLANNERS
from planners.validation import check_bool, check_choice, check_float, check_int
from swarm_env import reference as reference_module
from swarm_env.forests import FORESTS, Forest
from swarm_env.learned_start import START_MODES
from swarm_env.world import AGENT_RADIUS, CONTROL_PERIOD, MAX_THREADS, SUBSTEPS

__all__ = ["RENDER_MODES", "V0_REWARD_WEIGHTS", "EnvConfig", "RewardWeights"]

#: The render modes of forest_v0 (``render_mode=None`` renders nothing).
RENDER_MODES = ("rgb_array", "human")


@dataclass(frozen=True)
class RewardWeights:
    """The weights of the reward's terms (see :func:`swarm_env.scenario.reward`).

    Parameters
    ----------
    tree_contact : float, >= 0
        Reward lost per control period in contact with a tree.
    agent_contact : float, >= 0
        Reward lost per control period in contact with another agent.
    success : float, >= 0
        Reward given to every agent on the step the swarm reaches the goal.
    clearance : float, >= 0
        Reward lost per control period and per unit of closeness: the closeness to the
        nearest tree plus that to the nearest other agent, each ``clip(1 - gap / margin, 0,
        1)`` with ``gap`` the free distance between the surfaces.
    clearance_margin : float, > 0
        The ``margin`` of the closeness, metres.

    Notes
    -----
    The defaults are forest_v0's rewards (no clearance term); forest_v1 takes others for
    training.
    """

    tree_contact: float = 0.5
    agent_contact: float = 0.1
    success: float = 10.0
    clearance: float = 0.0
    clearance_margin: float = 0.1

    def __post_init__(self) -> None:
        for name in ("tree_contact", "agent_contact", "success", "clearance"):
            value = check_float(getattr(self, name), name, low=0.0)
            object.__setattr__(self, name, value)
        margin = check_float(self.clearance_margin, "clearance_margin", low=0.0, low_open=True)
        object.__setattr__(self, "clearance_margin", margin)


#: forest_v0's reward weights.
V0_REWARD_WEIGHTS = RewardWeights()


@dataclass(frozen=True)
class EnvConfig:
    """The arguments of :class:`~swarm_env.forest_env.ForestEnv`, validated once.

    Raises
    ------
    ValueError
        Naming the field and the value received, on any invalid argument.
    """

    n_agents: int = 300
    forest: str | Forest = "forest-i"
    reference: str | None = None
    max_steps: int = 1500
    render_mode: str | None = None
    agent_radius: float = AGENT_RADIUS
    agent_collisions: bool = True
    max_speed: float = 1.0
    control_period: float = CONTROL_PERIOD
    substeps: int = SUBSTEPS
    n_tree_obs: int = 4
    n_neighbour_obs: int = 4
    success_fraction: float = 0.95
    planner_kwargs: dict[str, Any] | None = None
    verbose: bool = False
    reward_weights: RewardWeights = V0_REWARD_WEIGHTS
    start: str = "nominal"
    retime_speed: float | None = None
    physics_threads: int = 1

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        for name, low in (
            ("n_agents", 1),
            ("max_steps", 1),
            ("substeps", 1),
            ("n_tree_obs", 0),
            ("n_neighbour_obs", 0),
        ):
            put(name, check_int(getattr(self, name), name, low=low))
        put(
            "physics_threads",
            check_int(self.physics_threads, "physics_threads", low=1, high=MAX_THREADS),
        )
        for name in ("agent_radius", "max_speed", "control_period"):
            put(name, check_float(getattr(self, name), name, low=0.0, low_open=True))
        put(
            "success_fraction",
            check_float(self.success_fraction, "success_fraction", low=0.0, high=1.0),
        )
        if not isinstance(self.forest, Forest):
            try:
                check_choice(self.forest, "forest", FORESTS)
            except ValueError:
                raise ValueError(
                    f"forest must be one of {list(FORESTS)} or a Forest; got {self.forest!r}"
                ) from None
        check_choice(self.reference, "reference", [None, *PLANNERS])
        check_choice(self.render_mode, "render_mode", [None, *RENDER_MODES])
        put("agent_collisions", check_bool(self.agent_collisions, "agent_collisions"))
        put("verbose", check_bool(self.verbose, "verbose"))
        if not isinstance(self.reward_weights, RewardWeights):
            raise ValueError(
                "reward_weights must be a swarm_env.RewardWeights; got "
                f"{self.reward_weights!r:.200}"
            )
        if self.planner_kwargs is not None and not isinstance(self.planner_kwargs, dict):
            raise ValueError(f"planner_kwargs must be a dict or None; got {self.planner_kwargs!r}")
        if self.planner_kwargs and self.reference is None:
            raise ValueError("planner_kwargs given but reference is None")
        if self.planner_kwargs:
            reference_module._check_planner_kwargs(self.reference, self.planner_kwargs)
        check_choice(self.start, "start", START_MODES)
        if self.start == "learned" and self.reference is None:
            raise ValueError("start='learned' fits the plan's start mixture: it needs a reference")
        if self.retime_speed is not None:
            speed = check_float(
                self.retime_speed, "retime_speed", low=0.0, high=self.max_speed, low_open=True
            )
            put("retime_speed", speed)
        step = self.max_speed * self.control_period / self.substeps
        if step > self.agent_radius:
            raise ValueError(
                f"an agent at max_speed={self.max_speed} with control_period="
                f"{self.control_period} moves {step:.3g} m per physics step, "
                f"more than agent_radius={self.agent_radius}: raise substeps"
            )
