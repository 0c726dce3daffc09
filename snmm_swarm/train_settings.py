"""What both training engines share: the env and PPO settings, the defaults, the extras.

``snmm-swarm train`` trains with stable-baselines3 (:mod:`snmm_swarm.train`) or RLlib on Ray
(:mod:`snmm_swarm.train_rllib`); both read their options into an :class:`EnvSettings` (what
the policy trains on) and a :class:`PPOSettings`, and build every env copy from
:func:`env_kwargs`, the one place where the options become the env's keyword arguments
(:meth:`EnvSettings.env_config` is the same in JSON, what a checkpoint records). Neither
engine imports the other's module for these, so the two stay free of an import cycle.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from planners.validation import check_bool, check_choice, check_float, check_int

__all__ = [
    "DEFAULT_ENV",
    "DEFAULT_FIGURE",
    "DEFAULT_OUT",
    "DEFAULT_RLLIB_OUT",
    "ENGINES",
    "RANDOM_FOREST",
    "RESIDUAL_ENV",
    "EnvSettings",
    "PPOSettings",
    "env_kwargs",
    "require_distributed_extra",
    "require_learning_extra",
    "settings_from",
]

DEFAULT_OUT = Path("results") / "ppo_forest.zip"
#: The default checkpoint directory of ``--engine rllib`` (:mod:`snmm_swarm.train_rllib`).
DEFAULT_RLLIB_OUT = Path("results") / "ppo_forest_rllib"
#: Training engines: stable-baselines3 in this process, or RLlib on Ray.
ENGINES = ("sb3", "rllib")
DEFAULT_FIGURE = Path("results") / "train_ppo.png"
#: The env id ``snmm-swarm train`` trains on unless ``--env`` names another registered one.
DEFAULT_ENV = "forest_v1"
#: The env a residual policy trains on: forest_v1 with the paper's command observed.
RESIDUAL_ENV = "forest_residual_v1"
#: ``--forest`` value for a new training layout at every reset (forest_v1 only).
RANDOM_FOREST = "random"


def _require(modules: tuple[str, ...], what: str, extra: str) -> None:
    for module in modules:
        try:
            __import__(module)
        except ImportError as exc:
            raise ValueError(
                f"{what} needs {module} ({exc}); install the {extra} extra: "
                f"pip install 'snmm-swarm[{extra}]'"
            ) from None


def require_learning_extra() -> None:
    """A ValueError naming the missing package unless stable-baselines3 and torch import."""
    _require(("stable_baselines3", "torch"), "training", "learn")


def require_distributed_extra() -> None:
    """A ValueError naming the missing package unless ray[rllib] and torch import."""
    _require(("ray.rllib", "torch"), "--engine rllib", "distributed")


@dataclass(frozen=True)
class EnvSettings:
    """What the policy trains on; validated on construction.

    ``env`` is a registered env id (``swarm_env.registered_envs()``); ``forest``
    :data:`RANDOM_FOREST` (forest_v1 only) or a name ``swarm_env.make_forest`` reads;
    ``reference`` a planner name or ``"none"``; ``n_envs`` copies of ``n_agents`` agents,
    episodes of at most ``max_steps`` control periods; the penalties, the clearance margin,
    ``progress_sigmas`` and ``progress_lead`` are :class:`swarm_env.RewardWeights`' fields;
    ``normalize`` wraps the VecEnv in ``VecNormalize`` (observations and rewards); ``shield``
    trains with the env option ``shield=ShieldConfig()`` (every command projected by the
    safety shield before the physics, so the policy learns with it); ``layout_reuse``
    episodes on each random layout (the env argument: a layout drawn and planned serves
    that many resets).
    """

    env: str = DEFAULT_ENV
    forest: str = RANDOM_FOREST
    reference: str = "snmm-di"
    n_agents: int = 20
    max_steps: int = 400
    n_envs: int = 1
    normalize: bool = False
    tree_contact_penalty: float = 0.5
    agent_contact_penalty: float = 0.1
    clearance_penalty: float = 0.0
    clearance_margin: float = 0.1
    progress_sigmas: float | None = None
    progress_lead: int = 0
    shield: bool = False
    layout_reuse: int = 1

    def __post_init__(self) -> None:
        from agents.evaluation import REFERENCES
        from swarm_env import registered_envs
        from swarm_env.forests import parse_forest_name

        check_choice(self.env, "env", registered_envs())
        if self.forest == RANDOM_FOREST:
            if self.env == "forest_v0":
                raise ValueError("forest 'random' (a layout per reset) needs env forest_v1")
        else:
            parse_forest_name(self.forest)
        check_choice(self.reference, "reference", REFERENCES)
        check_int(self.n_agents, "n_agents", low=1)
        check_int(self.max_steps, "max_steps", low=1)
        check_int(self.n_envs, "n_envs", low=1)
        check_bool(self.normalize, "normalize")
        check_bool(self.shield, "shield")
        check_int(self.layout_reuse, "layout_reuse", low=1)
        if self.layout_reuse != 1 and self.forest != RANDOM_FOREST:
            raise ValueError(
                f"layout_reuse is for --forest {RANDOM_FOREST}; got {self.layout_reuse} with "
                f"--forest {self.forest}"
            )
        self.reward_weights()  # checks the penalties

    def reward_weights(self) -> Any:
        """The env's :class:`swarm_env.RewardWeights`: these penalties, v0's success bonus."""
        from swarm_env import RewardWeights

        return RewardWeights(**self.env_config()["reward_weights"])

    def env_config(self) -> dict[str, Any]:
        """One env copy's arguments as the user named them, in JSON (a checkpoint's record).

        ``{"n_agents", "forest", "reference", "max_steps", "reward_weights": {...}}``: the
        forest and the planner by name, the reward weights as the fields of
        :class:`swarm_env.RewardWeights`. :func:`env_kwargs` turns it into the env's keyword
        arguments.
        """
        return {
            "n_agents": self.n_agents,
            "forest": self.forest,
            "reference": self.reference,
            "max_steps": self.max_steps,
            "reward_weights": {
                "tree_contact": self.tree_contact_penalty,
                "agent_contact": self.agent_contact_penalty,
                "clearance": self.clearance_penalty,
                "clearance_margin": self.clearance_margin,
                "progress_sigmas": self.progress_sigmas,
                "progress_lead": self.progress_lead,
            },
            "shield": self.shield,
            "layout_reuse": self.layout_reuse,
        }

    @property
    def n_slots(self) -> int:
        """Agents over all copies: the VecEnv's ``num_envs``."""
        return self.n_agents * self.n_envs


def env_kwargs(settings: EnvSettings) -> dict[str, Any]:
    """The keyword arguments of ``swarm_env.make(settings.env, ...)`` for one env copy.

    :meth:`EnvSettings.env_config` with its names resolved
    (:func:`agents.evaluation.env_arguments`: a forest file or ``random-SEED`` built, the
    planner ``none`` as None) and the reward weights as a :class:`swarm_env.RewardWeights`.
    Both engines build every env copy from these.
    """
    from agents.evaluation import env_arguments
    from swarm_env.shield import ShieldConfig

    config = settings.env_config()
    config["reward_weights"] = settings.reward_weights()
    config["shield"] = ShieldConfig() if settings.shield else None  # the env's own, in training
    return env_arguments(**config)


@dataclass(frozen=True)
class PPOSettings:
    """PPO's settings; validated on construction.

    ``n_steps`` is the rollout length per slot (a rollout holds ``n_steps * n_slots``
    agent-steps), split into minibatches of ``batch_size`` (None: a quarter of the rollout
    when it divides by 4, else all of it) for ``n_epochs`` passes. ``net_arch`` are the
    hidden layer widths of both the policy and the value network. ``residual``: the
    policy is :class:`agents.ResidualActorCriticPolicy` (the paper's command, observed in
    :data:`RESIDUAL_ENV`, plus a correction of at most ``max_correction``); ``cost_limit``:
    PPO-Lagrangian keeping the expected episode cost of an agent under it
    (:mod:`snmm_swarm.lagrangian`).
    """

    n_steps: int = 128
    batch_size: int | None = None
    n_epochs: int = 4
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    ent_coef: float = 0.0
    net_arch: tuple[int, ...] = (64, 64)
    residual: bool = False
    max_correction: float = 0.5
    cost_limit: float | None = None

    def __post_init__(self) -> None:
        check_int(self.n_steps, "n_steps", low=1)
        check_bool(self.residual, "residual")
        check_float(self.max_correction, "max_correction", low=0.0, low_open=True)
        if self.cost_limit is not None:
            check_float(self.cost_limit, "cost_limit", low=0.0)
        if self.batch_size is not None:
            check_int(self.batch_size, "batch_size", low=1)
        check_int(self.n_epochs, "n_epochs", low=1)
        check_float(self.learning_rate, "learning_rate", low=0.0, low_open=True)
        check_float(self.gamma, "gamma", low=0.0, high=1.0, low_open=True)
        check_float(self.gae_lambda, "gae_lambda", low=0.0, high=1.0)
        check_float(self.ent_coef, "ent_coef", low=0.0)
        if not isinstance(self.net_arch, tuple) or not self.net_arch:
            raise ValueError(f"net_arch must be a non-empty tuple of widths; got {self.net_arch!r}")
        for width in self.net_arch:
            check_int(width, "net_arch width", low=1)

    def batch(self, n_slots: int) -> int:
        """The minibatch size for ``n_slots`` slots.

        Raises
        ------
        ValueError
            If ``batch_size`` exceeds a rollout.
        """
        rollout = self.n_steps * n_slots
        if self.batch_size is None:
            return rollout // 4 if rollout % 4 == 0 else rollout
        if self.batch_size > rollout:
            raise ValueError(
                f"--batch-size {self.batch_size} exceeds a rollout of --n-steps x --n-agents "
                f"x --n-envs = {rollout} agent-steps"
            )
        return self.batch_size

    def policy(self, observation_space: Any) -> tuple[Any, dict[str, Any]]:
        """The policy (class or SB3's name) and its own ``policy_kwargs`` for the observations."""
        if not self.residual:
            return "MlpPolicy", {}
        from agents.residual_policy import ResidualActorCriticPolicy

        # forest_residual_v1's last two columns are the paper's command (PaperCommandObservation)
        index = int(observation_space.shape[0]) - 2
        return ResidualActorCriticPolicy, {
            "command_index": index,
            "max_correction": self.max_correction,
        }

    def kwargs(self, n_slots: int) -> dict[str, Any]:
        """Keyword arguments of ``stable_baselines3.PPO`` (the policy's own: :meth:`policy`)."""
        arch = list(self.net_arch)
        return {
            "n_steps": self.n_steps,
            "batch_size": self.batch(n_slots),
            "n_epochs": self.n_epochs,
            "learning_rate": self.learning_rate,
            "gamma": self.gamma,
            "gae_lambda": self.gae_lambda,
            "ent_coef": self.ent_coef,
            "policy_kwargs": {"net_arch": {"pi": arch, "vf": list(arch)}},
        }


def settings_from(cls: type, options: dict[str, Any]) -> Any:
    """``cls`` (:class:`EnvSettings` or :class:`PPOSettings`) from the options that are its fields.

    A command's other options are left out; ``net_arch`` (a list from JSON or argparse)
    becomes the tuple :class:`PPOSettings` takes.
    """
    fields = {f.name for f in dataclasses.fields(cls)}
    chosen = {k: v for k, v in options.items() if k in fields}
    if "net_arch" in chosen:
        chosen["net_arch"] = tuple(chosen["net_arch"])
    return cls(**chosen)
