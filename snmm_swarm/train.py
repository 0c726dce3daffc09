"""Train one shared PPO policy for every agent of forest_v1 (or v0) with stable-baselines3.

Usage::

    snmm-swarm train [--env forest_v1] [--forest random] [--reference snmm-di]
        [--n-agents 20] [--n-envs 1] [--max-steps 400] [--timesteps 4096] [--seed 0]
        [--n-steps 128] [--batch-size N] [--n-epochs 4] [--learning-rate 3e-4]
        [--gamma 0.99] [--gae-lambda 0.95] [--ent-coef 0.0] [--net-arch 64,64]
        [--normalize] [--tree-contact-penalty 0.5] [--agent-contact-penalty 0.1]
        [--clearance-penalty 0.0] [--clearance-margin 0.1]
        [--out results/ppo_forest.zip] [--log PATH] [--figure PATH]
        [--curve-json PATH] [--tensorboard DIR] [--checkpoint-every 10]
        [--resume CHECKPOINT] [--quiet]
        [--engine sb3|rllib] [--num-env-runners 0] [--address HOST:PORT]

``--engine rllib`` trains the same policy with RLlib on Ray instead, locally or on a
cluster (:mod:`snmm_swarm.train_rllib`, which says what differs); the rest of this
docstring is the stable-baselines3 engine's, the default.

The env copies (``--n-envs`` of ``--n-agents`` agents each) are stacked by
:class:`swarm_env.vec_env.SwarmVecEnv` into one stable-baselines3 ``VecEnv`` with one slot
per agent, so one network acts for every agent; a time limit reaches PPO as a truncation
(it bootstraps there). Copy j is seeded ``--seed + j``. With ``--forest random`` (forest_v1
only) every reset of every copy draws a new training layout from the env's generator.

What a run writes, every path checked before training starts:

- ``--out``: the checkpoint, a policy file (:mod:`agents.policy_file`: a JSON manifest and
  safetensors weights, no pickles) that ``snmm-swarm evaluate --policy PATH`` loads.
  It is saved every ``--checkpoint-every`` rollouts (after PPO's update on them) and at
  the end, each time into a temporary file in the same directory that is then renamed over
  the previous one, so a kill never leaves half a zip (a killed write's temporary file is
  removed when the next run starts). With ``--normalize`` (a ``VecNormalize`` of
  observations and rewards) its statistics are in the manifest, as numbers.
- ``--log`` (default ``NAME.log.jsonl`` beside ``--out``): one JSON line per rollout,
  flushed at once, so ``tail -f`` shows the run (fields: :mod:`snmm_swarm.training_monitor`).
- ``NAME.curve.json`` beside ``--out`` with every checkpoint, and at the end ``--figure``
  and ``--curve-json`` if given: the mean agent-episode return per rollout,
  ``[{"timesteps", "mean_return", "seconds"}, ...]``.
- ``--tensorboard DIR``: stable-baselines3's TensorBoard log (needs ``tensorboard``).

``--resume CHECKPOINT`` continues a run: the model, its optimiser and ``num_timesteps``
(and the normalisation statistics with ``--normalize``) come from the checkpoint, PPO's
settings too (the command line's are ignored; a stable-baselines3 zip from elsewhere only
with ``trust_pickle``: :func:`snmm_swarm.checkpoints.load_checkpoint`), the log is appended
to and the curve continues. ``--timesteps`` is the run's total, so a resumed run trains what
is left. The env restarts from fresh resets (seeded from ``--seed`` and the step count), so a
resumed run is not bit-identical to an uninterrupted one.

Ctrl-C (SIGINT) stops after the current step, saves a final checkpoint (and the curve and
figure) and exits with status 130; a second Ctrl-C quits at once, leaving the last
checkpoint. Unless ``--quiet``, a tqdm bar on stderr counts agent-steps.

The reward is the env's own (``help(swarm_env.ForestEnv)``). Needs the ``learn`` extra
(``pip install 'snmm-swarm[learn]'``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import import_module
from pathlib import Path
from typing import Any

from planners.validation import check_bool, check_choice, check_float, check_int
from snmm_swarm.training_curve import (
    curve_path,
    fit_and_report,
    log_path,
    read_curve,
    write_curve,
)

__all__ = [
    "DEFAULT_FIGURE",
    "DEFAULT_OUT",
    "DEFAULT_RLLIB_OUT",
    "ENGINES",
    "ENVS",
    "RANDOM_FOREST",
    "EnvSettings",
    "PPOSettings",
    "command",
    "env_kwargs",
    "make_vec_env",
    "require_learning_extra",
    "train",
]

DEFAULT_OUT = Path("results") / "ppo_forest.zip"
#: The default checkpoint directory of ``--engine rllib`` (:mod:`snmm_swarm.train_rllib`).
DEFAULT_RLLIB_OUT = Path("results") / "ppo_forest_rllib"
#: Training engines: stable-baselines3 in this process, or RLlib on Ray.
ENGINES = ("sb3", "rllib")
DEFAULT_FIGURE = Path("results") / "train_ppo.png"
#: The envs ``snmm-swarm train`` can train on.
ENVS = ("forest_v1", "forest_v0")
#: ``--forest`` value for a new training layout at every reset (forest_v1 only).
RANDOM_FOREST = "random"


def require_learning_extra() -> None:
    """A ValueError naming the missing package unless stable-baselines3 and torch import."""
    for module in ("stable_baselines3", "torch"):
        try:
            __import__(module)
        except ImportError as exc:
            raise ValueError(
                f"training needs {module} ({exc}); install the learn extra: "
                "pip install 'snmm-swarm[learn]'"
            ) from None


@dataclass(frozen=True)
class EnvSettings:
    """What the policy trains on; validated on construction.

    ``env`` is a name in :data:`ENVS`; ``forest`` :data:`RANDOM_FOREST` (forest_v1 only) or
    a name ``swarm_env.make_forest`` reads; ``reference`` a planner name or ``"none"``;
    ``n_envs`` copies of ``n_agents`` agents, episodes of at most ``max_steps`` control
    periods; ``normalize`` wraps the VecEnv in ``VecNormalize`` (observations and rewards).
    """

    env: str = "forest_v1"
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

    def __post_init__(self) -> None:
        from agents.evaluation import REFERENCES
        from swarm_env.forests import parse_forest_name

        check_choice(self.env, "env", ENVS)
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
        self.reward_weights()  # checks the penalties

    def reward_weights(self) -> Any:
        """The env's :class:`swarm_env.RewardWeights`: these penalties, v0's success bonus."""
        from swarm_env import RewardWeights

        return RewardWeights(
            tree_contact=self.tree_contact_penalty,
            agent_contact=self.agent_contact_penalty,
            clearance=self.clearance_penalty,
            clearance_margin=self.clearance_margin,
        )

    @property
    def n_slots(self) -> int:
        """Agents over all copies: the VecEnv's ``num_envs``."""
        return self.n_agents * self.n_envs


@dataclass(frozen=True)
class PPOSettings:
    """PPO's settings; validated on construction.

    ``n_steps`` is the rollout length per slot (a rollout holds ``n_steps * n_slots``
    agent-steps), split into minibatches of ``batch_size`` (None: a quarter of the rollout
    when it divides by 4, else all of it) for ``n_epochs`` passes. ``net_arch`` are the
    hidden layer widths of both the policy and the value network.
    """

    n_steps: int = 128
    batch_size: int | None = None
    n_epochs: int = 4
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    ent_coef: float = 0.0
    net_arch: tuple[int, ...] = (64, 64)

    def __post_init__(self) -> None:
        check_int(self.n_steps, "n_steps", low=1)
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

    def kwargs(self, n_slots: int) -> dict[str, Any]:
        """Keyword arguments of ``stable_baselines3.PPO``."""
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


def make_vec_env(settings: EnvSettings) -> Any:
    """The env copies as one :class:`swarm_env.vec_env.SwarmVecEnv` (not yet seeded).

    Seeding is the VecEnv's (``vec.seed(s)``, as ``PPO(seed=s)`` calls it): copy j resets
    with ``s + j``. With ``normalize``, the caller wraps it in ``VecNormalize``.
    """
    from swarm_env.vec_env import SwarmVecEnv

    module = import_module(f"swarm_env.{settings.env}")
    kwargs = env_kwargs(settings)
    return SwarmVecEnv([module.parallel_env(**kwargs) for _ in range(settings.n_envs)])


def env_kwargs(settings: EnvSettings) -> dict[str, Any]:
    """The ``parallel_env`` keyword arguments of one env copy (both engines build from these)."""
    from agents.evaluation import resolve_forest, resolve_reference

    forest = (
        settings.forest if settings.forest == RANDOM_FOREST else resolve_forest(settings.forest)
    )
    return {
        "n_agents": settings.n_agents,
        "forest": forest,
        "reference": resolve_reference(settings.reference),
        "max_steps": settings.max_steps,
        "reward_weights": settings.reward_weights(),
    }


def _last_log_line(path: Path) -> dict[str, Any]:
    """The last JSON line of a training log ({} if there is none or it is unreadable)."""
    if not path.is_file():
        return {}
    lines = path.read_text().splitlines()
    for line in reversed(lines):
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut by a kill
        if isinstance(row, dict):
            return row
    return {}


def _resume_seed(seed: int, num_timesteps: int) -> int:
    """The seed a resumed run's envs start from: a deterministic mix of both."""
    import numpy as np

    return int(np.random.SeedSequence([seed, num_timesteps]).generate_state(1)[0])


def train(
    env: EnvSettings,
    ppo: PPOSettings,
    *,
    timesteps: int,
    seed: int = 0,
    out: Path = DEFAULT_OUT,
    log: Path | None = None,
    checkpoint_every: int = 10,
    tensorboard: Path | None = None,
    resume: Path | None = None,
    progress: bool = True,
    announce: bool = True,
    trust_pickle: bool = False,
) -> tuple[Any, list[tuple[int, float, float]], bool]:
    """Train (or continue) PPO with checkpoints to ``out``; see the module docstring.

    Returns
    -------
    model : stable_baselines3.PPO
        After its final checkpoint (written to ``out``).
    curve : list of (int, float, float)
        ``(agent_steps, mean_return, wall_time)`` per rollout in which episodes ended,
        the resumed run's included.
    interrupted : bool
        Whether a SIGINT stopped training early.

    Raises
    ------
    ValueError
        For an unusable ``resume`` (one line), or when the run is already complete.
    """
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from snmm_swarm.checkpoints import load_checkpoint, save_checkpoint, training_manifest
    from snmm_swarm.output import remove_stale_temporaries
    from snmm_swarm.training_monitor import TrainingMonitor, stop_on_sigint

    check_int(timesteps, "timesteps", low=1)
    log = log_path(out) if log is None else Path(log)
    tb = None if tensorboard is None else str(tensorboard)
    remove_stale_temporaries(out)  # a killed run's half-written checkpoint
    vec = make_vec_env(env)
    manifest = training_manifest(env, ppo, timesteps=timesteps, seed=seed)
    try:
        if resume is not None:
            model, venv = load_checkpoint(
                resume, vec, normalize=env.normalize, tensorboard_log=tb, trust_pickle=trust_pickle
            )
            done = int(model.num_timesteps)
            if done >= timesteps:
                raise ValueError(
                    f"--resume {str(resume)!r} is at {done} agent-steps, already --timesteps "
                    f"{timesteps}: raise --timesteps to train more"
                )
            model.set_random_seed(_resume_seed(seed, done))
            curve = read_curve(curve_path(Path(resume)))
        else:
            venv = VecNormalize(vec) if env.normalize else vec
            model = PPO(
                "MlpPolicy",
                venv,
                seed=seed,
                device="cpu",
                verbose=0,
                tensorboard_log=tb,
                **ppo.kwargs(env.n_slots),
            )
            done, curve = 0, []
        normalizer = venv if isinstance(venv, VecNormalize) else None

        def on_checkpoint(path: Path) -> None:
            write_curve(curve, curve_path(path))

        last = _last_log_line(log) if resume is not None else {}
        mode = "a" if resume is not None else "w"
        log.parent.mkdir(parents=True, exist_ok=True)
        with log.open(mode) as log_file, stop_on_sigint(announce) as stop:
            monitor = TrainingMonitor(
                total_timesteps=timesteps,
                log=log_file,
                curve=curve,
                checkpoint=Path(out),
                checkpoint_every=checkpoint_every,
                normalizer=normalizer,
                progress=progress,
                wall_offset=float(last.get("wall_time", curve[-1][2] if curve else 0.0)),
                first_rollout=int(last.get("rollout", 0)),
                stop=stop,
                on_checkpoint=on_checkpoint,
                manifest=manifest,
            )
            model.learn(
                total_timesteps=timesteps - done,
                callback=monitor,
                reset_num_timesteps=resume is None,
                tb_log_name="ppo",
            )
            save_checkpoint(model, Path(out), normalizer, manifest=manifest)
            on_checkpoint(Path(out))
    finally:
        vec.close()
    return model, curve, monitor.interrupted


def command(
    *,
    env: str = "forest_v1",
    forest: str = RANDOM_FOREST,
    reference: str = "snmm-di",
    n_agents: int = 20,
    n_envs: int = 1,
    max_steps: int = 400,
    timesteps: int = 4096,
    seed: int = 0,
    n_steps: int = 128,
    batch_size: int | None = None,
    n_epochs: int = 4,
    learning_rate: float = 3e-4,
    gamma: float = 0.99,
    gae_lambda: float = 0.95,
    ent_coef: float = 0.0,
    net_arch: tuple[int, ...] = (64, 64),
    normalize: bool = False,
    tree_contact_penalty: float = 0.5,
    agent_contact_penalty: float = 0.1,
    clearance_penalty: float = 0.0,
    clearance_margin: float = 0.1,
    out: Path = DEFAULT_OUT,
    log: Path | None = None,
    figure: Path = DEFAULT_FIGURE,
    curve_json: Path | None = None,
    tensorboard: Path | None = None,
    checkpoint_every: int = 10,
    resume: Path | None = None,
    quiet: bool = False,
    engine: str = "sb3",
    num_env_runners: int = 0,
    address: str | None = None,
    trust_pickle: bool = False,
) -> Any:
    """``snmm-swarm train``: train, checkpoint, then write the curve figure and its JSON.

    Returns the trained model. After Ctrl-C the final checkpoint, curve and figure are
    written and ``SystemExit(130)`` is raised. ``engine="rllib"`` hands every option to
    :func:`snmm_swarm.train_rllib.command` and returns the agent-steps trained.

    Raises
    ------
    ValueError
        If the learn extra is missing, a setting is refused, or ``resume`` is unusable.
    """
    check_choice(engine, "engine", ENGINES)
    if engine == "rllib":
        drop = ("engine", "trust_pickle")  # RLlib resumes nothing: no file to trust
        options = {k: v for k, v in locals().items() if k not in drop}  # the parameters
        from snmm_swarm.train_rllib import command as rllib_command

        return rllib_command(**options)
    require_learning_extra()
    env_settings = EnvSettings(
        env=env,
        forest=forest,
        reference=reference,
        n_agents=n_agents,
        max_steps=max_steps,
        n_envs=n_envs,
        normalize=normalize,
        tree_contact_penalty=tree_contact_penalty,
        agent_contact_penalty=agent_contact_penalty,
        clearance_penalty=clearance_penalty,
        clearance_margin=clearance_margin,
    )
    ppo = PPOSettings(
        n_steps=n_steps,
        batch_size=batch_size,
        n_epochs=n_epochs,
        learning_rate=learning_rate,
        gamma=gamma,
        gae_lambda=gae_lambda,
        ent_coef=ent_coef,
        net_arch=tuple(net_arch),
    )
    ppo.batch(env_settings.n_slots)
    return fit_and_report(
        lambda: train(
            env_settings,
            ppo,
            timesteps=timesteps,
            seed=seed,
            out=Path(out),
            log=None if log is None else Path(log),
            checkpoint_every=checkpoint_every,
            tensorboard=tensorboard,
            resume=resume,
            progress=not quiet,
            announce=not quiet,
            trust_pickle=trust_pickle,
        ),
        steps=lambda model: model.num_timesteps,
        out=out,
        figure=figure,
        curve_json=curve_json,
        title=f"PPO on {env}, forest {forest}, {n_agents} agents x {n_envs}",
        quiet=quiet,
        hint=f"evaluate it: snmm-swarm evaluate --reference {reference} --policy {out}",
    )
