"""The arguments of a forest env, written once: :class:`EnvConfig`, validated into a frozen record.

:class:`EnvConfig` is the only list of the env's arguments: every env version's signature
(:func:`signature`), its validation and its defaults come from it, each version stating
only the defaults it changes (``ForestEnvV1.defaults``). The arguments are described in
:class:`~swarm_env.forest_env.ForestEnv`'s manual. Numbers are checked with
:mod:`planners.validation` (a bool is not a number) and stored as plain ``int`` / ``float``
(``np.int64(3)`` becomes ``3``, ``1`` becomes ``1.0``), so that the plan cache's key does
not depend on how a number was spelled.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from planners.registry import PLANNERS
from planners.validation import check_bool, check_choice, check_float, check_int
from swarm_env import reference as reference_module
from swarm_env.absolute import AbsoluteObservation
from swarm_env.disturbances import (
    FailureConfig,
    GoalShiftConfig,
    MovingTreesConfig,
    SensingNoiseConfig,
    WindConfig,
)
from swarm_env.events import ContactEvents
from swarm_env.forests import FORESTS, Forest
from swarm_env.layouts import RandomForestSpec
from swarm_env.learned_start import START_MODES
from swarm_env.replanning import ReplanConfig
from swarm_env.rewards import V0_REWARD_WEIGHTS, ProgressReward, RewardWeights
from swarm_env.seam import EventDetector, Observation, Reward
from swarm_env.shield import ShieldConfig
from swarm_env.world import AGENT_RADIUS, CONTROL_PERIOD, MAX_THREADS, SUBSTEPS

__all__ = [
    "DEFAULT_MAX_STEPS",
    "RANDOM",
    "RENDER_MODES",
    "V0_REWARD_WEIGHTS",
    "EnvConfig",
    "RewardWeights",
    "configure",
    "signature",
]

#: The render modes of the forest envs (``render_mode=None`` renders nothing).
RENDER_MODES = ("rgb_array", "human")
#: The ``forest`` value that draws a new layout at every reset.
RANDOM = "random"
#: The episode limit without ``max_steps`` or ``max_cycles``.
DEFAULT_MAX_STEPS = 1500
#: The default scenario parts (stateless: one instance serves every env).
ABSOLUTE = AbsoluteObservation()
PROGRESS = ProgressReward()
CONTACTS = ContactEvents()


@dataclass(frozen=True)
class EnvConfig:
    """The arguments of a forest env (:class:`~swarm_env.forest_env.ForestEnv`), validated once.

    Defaults are forest_v0's; ``max_steps`` (None: ``max_cycles``, else 1500) and
    ``forest_spec`` (None with ``forest="random"``: ``RandomForestSpec()``) are resolved here.

    Raises
    ------
    ValueError
        Naming the field and the value received, on any invalid argument.
    """

    n_agents: int = 300
    forest: str | Forest = "forest-i"
    forest_spec: RandomForestSpec | None = None
    layout_reuse: int = 1
    reference: str | None = None
    max_steps: int | None = None
    max_cycles: int | None = None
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
    observation: Observation = ABSOLUTE
    reward: Reward = PROGRESS
    events: EventDetector = CONTACTS
    replan_every: int = 0
    replan: ReplanConfig | None = None
    wind: WindConfig | None = None
    failures: FailureConfig | None = None
    moving_trees: MovingTreesConfig | None = None
    sensing_noise: SensingNoiseConfig | None = None
    goal_shift: GoalShiftConfig | None = None
    shield: ShieldConfig | None = None

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        for name, low in (
            ("n_agents", 1),
            ("substeps", 1),
            ("n_tree_obs", 0),
            ("n_neighbour_obs", 0),
        ):
            put(name, check_int(getattr(self, name), name, low=low))
        self._resolve_max_steps()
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
        self._check_forest()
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
        if self.shield is not None and not isinstance(self.shield, ShieldConfig):
            raise ValueError(
                f"shield must be a swarm_env.shield.ShieldConfig or None; got {self.shield!r:.200}"
            )
        self._check_closed_loop()
        for name, protocol in (
            ("observation", Observation),
            ("reward", Reward),
            ("events", EventDetector),
        ):
            if not isinstance(getattr(self, name), protocol):
                raise ValueError(
                    f"{name} must be a swarm_env.seam.{protocol.__name__}; got "
                    f"{getattr(self, name)!r:.200}"
                )

    def _check_closed_loop(self) -> None:
        put = object.__setattr__
        put(self, "replan_every", check_int(self.replan_every, "replan_every", low=0))
        if self.replan is not None and not isinstance(self.replan, ReplanConfig):
            raise ValueError(
                f"replan must be a swarm_env.replanning.ReplanConfig or None; got "
                f"{self.replan!r:.200}"
            )
        if self.replan_every > 0 and self.reference is None:
            raise ValueError(
                f"replan_every={self.replan_every} re-plans the reference: it needs a reference"
            )
        for name, kind in (
            ("wind", WindConfig),
            ("failures", FailureConfig),
            ("moving_trees", MovingTreesConfig),
            ("sensing_noise", SensingNoiseConfig),
            ("goal_shift", GoalShiftConfig),
        ):
            value = getattr(self, name)
            if value is not None and not isinstance(value, kind):
                raise ValueError(
                    f"{name} must be a swarm_env.disturbances.{kind.__name__} or None; got "
                    f"{value!r:.200}"
                )
        if self.wind is not None and self.wind.active:
            top = self.max_speed + self.wind.top_speed
            step = top * self.control_period / self.substeps
            if step > self.agent_radius:
                raise ValueError(
                    f"wind={self.wind!r}: an agent at max_speed={self.max_speed} in a wind of up "
                    f"to {self.wind.top_speed:.3g} m/s moves {step:.3g} m per physics step, more "
                    f"than agent_radius={self.agent_radius}: raise substeps"
                )

    @property
    def random_layouts(self) -> bool:
        """``forest="random"``: a new layout at every reset."""
        return isinstance(self.forest, str) and self.forest == RANDOM

    def _resolve_max_steps(self) -> None:
        steps, cycles = self.max_steps, self.max_cycles
        if steps is not None:
            steps = check_int(steps, "max_steps", low=1)
        if cycles is not None:
            cycles = check_int(cycles, "max_cycles", low=1)
        if cycles is not None and steps is not None and cycles != steps:
            raise ValueError(
                f"max_cycles is PettingZoo's name for max_steps: give one, or both equal; got "
                f"max_steps={steps!r}, max_cycles={cycles!r}"
            )
        steps = steps if steps is not None else cycles if cycles is not None else None
        object.__setattr__(self, "max_steps", DEFAULT_MAX_STEPS if steps is None else steps)
        object.__setattr__(self, "max_cycles", self.max_steps)

    def _check_forest(self) -> None:
        if not isinstance(self.forest, Forest) and not (
            isinstance(self.forest, str) and self.forest in (RANDOM, *FORESTS)
        ):
            raise ValueError(
                f"forest must be one of {list(FORESTS)}, {RANDOM!r} or a Forest; got "
                f"{self.forest!r:.200}"
            )
        reuse = check_int(self.layout_reuse, "layout_reuse", low=1)
        if reuse != 1 and not self.random_layouts:
            raise ValueError(
                f"layout_reuse is only used with forest={RANDOM!r}; got layout_reuse={reuse} "
                f"with forest={self.forest!r:.200}"
            )
        object.__setattr__(self, "layout_reuse", reuse)
        spec = self.forest_spec
        if spec is not None and not self.random_layouts:
            raise ValueError(
                f"forest_spec is only used with forest={RANDOM!r}; got forest={self.forest!r:.200}"
            )
        if self.random_layouts:
            if spec is None:
                spec = RandomForestSpec()
            if not isinstance(spec, RandomForestSpec):
                raise ValueError(
                    f"forest_spec must be a swarm_env.layouts.RandomForestSpec or None; got "
                    f"{spec!r:.200}"
                )
            object.__setattr__(self, "forest_spec", spec)


#: The names of every env argument, in the signature's order.
FIELDS = tuple(f.name for f in dataclasses.fields(EnvConfig))


def signature(defaults: Mapping[str, Any]) -> inspect.Signature:
    """An env version's signature: every field keyword-only, ``defaults`` over EnvConfig's."""
    fields = {f.name: f for f in dataclasses.fields(EnvConfig)}
    return inspect.Signature(
        [
            inspect.Parameter(
                name,
                inspect.Parameter.KEYWORD_ONLY,
                default=defaults.get(name, field.default),
                annotation=field.type,
            )
            for name, field in fields.items()
        ]
    )


def configure(defaults: Mapping[str, Any], arguments: Mapping[str, Any]) -> EnvConfig:
    """The :class:`EnvConfig` of a version's ``defaults`` and a user's ``arguments``.

    Raises
    ------
    ValueError
        For an unknown argument (naming it and the known ones) or an invalid one.
    """
    unknown = sorted(set(arguments) - set(FIELDS))
    if unknown:
        raise ValueError(f"unknown argument(s) {unknown}; expected some of {sorted(FIELDS)}")
    return EnvConfig(**{**defaults, **arguments})
