"""Train one shared PPO policy for every agent of forest_v1 (or v0) with stable-baselines3.

Usage::

    snmm-swarm train [--env forest_v1] [--forest random] [--reference snmm-di]
        [--n-agents 20] [--n-envs 1] [--max-steps 400] [--timesteps 4096] [--seed 0]
        [--n-steps 128] [--batch-size N] [--n-epochs 4] [--learning-rate 3e-4]
        [--gamma 0.99] [--gae-lambda 0.95] [--ent-coef 0.0] [--net-arch 64,64]
        [--normalize] [--tree-contact-penalty 0.5] [--agent-contact-penalty 0.1]
        [--clearance-penalty 0.0] [--clearance-margin 0.1]
        [--progress-sigmas S] [--progress-lead L]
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

import argparse
import json
from pathlib import Path
from typing import Any

from planners.validation import check_choice, check_int
from snmm_swarm.train_arguments import add_arguments, check_arguments
from snmm_swarm.train_settings import (
    DEFAULT_ENV,
    DEFAULT_FIGURE,
    DEFAULT_OUT,
    ENGINES,
    RANDOM_FOREST,
    RESIDUAL_ENV,
    EnvSettings,
    PPOSettings,
    env_kwargs,
    require_learning_extra,
    settings_from,
)
from snmm_swarm.training_curve import (
    curve_path,
    fit_and_report,
    log_path,
    read_curve,
    write_curve,
)

__all__ = ["add_arguments", "command", "make_vec_env", "run", "train"]


def env_worker_count(requested: int | None, n_envs: int) -> int:
    """The processes that step the env copies (``train --env-workers``): ``requested``, else 0.

    None (the default) steps the copies in this process: on the 2-core machine of
    BENCHMARKS.md ("Training throughput before and after") two workers sped the env alone up
    1.2-1.5x but training end to end only 1.03x with torch on one thread, and slowed it to
    0.79x with torch on two (its thread pool and the workers contend for the cores). At most
    ``n_envs`` are used.
    """
    if requested is None:
        return 0
    return min(check_int(requested, "env_workers", low=0), n_envs)


def make_vec_env(settings: EnvSettings, workers: int = 0) -> Any:
    """The env copies as one :class:`swarm_env.vec_env.SwarmVecEnv` (not yet seeded).

    Seeding is the VecEnv's (``vec.seed(s)``, as ``PPO(seed=s)`` calls it): copy j resets
    with ``s + j``. With ``normalize``, the caller wraps it in ``VecNormalize``. ``workers``
    >= 1 steps the copies in that many processes (:mod:`swarm_env.vec_workers`).
    """
    from swarm_env.vec_env import make_vec_env as stack

    return stack(settings.env, settings.n_envs, workers=workers, **env_kwargs(settings))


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
    torch_threads: int | None = None,
    env_workers: int | None = None,
) -> tuple[Any, list[tuple[int, float, float]], bool]:
    """Train (or continue) PPO with checkpoints to ``out``; see the module docstring.

    ``trust_pickle`` lets ``resume`` be a foreign stable-baselines3 zip (or its
    ``.vecnormalize.pkl``), which unpickles: only for files you trust. torch's threads are
    set by :func:`agents.set_torch_threads` (``torch_threads``, else the rule for one process:
    every core, since rollouts and updates alternate in it). The env copies step in
    ``env_workers`` processes (:func:`env_worker_count`: none by default, at most
    ``env.n_envs``; the same rollout bit for bit). With ``ppo.cost_limit`` the
    rewards are shaped by a Lagrange multiplier stepped after every rollout
    (:mod:`snmm_swarm.lagrangian`); a resumed run starts its multiplier at 0 again.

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

    from agents.torch_threads import set_torch_threads
    from snmm_swarm.checkpoints import load_checkpoint, save_checkpoint, training_manifest
    from snmm_swarm.lagrangian import LagrangeCallback, LagrangeMultiplier, LagrangianReward
    from snmm_swarm.output import remove_stale_temporaries
    from snmm_swarm.training_monitor import TrainingMonitor, stop_on_sigint

    check_int(timesteps, "timesteps", low=1)
    set_torch_threads(torch_threads, workers=1)
    log = log_path(out) if log is None else Path(log)
    tb = None if tensorboard is None else str(tensorboard)
    remove_stale_temporaries(out)  # a killed run's half-written checkpoint
    vec = make_vec_env(env, env_worker_count(env_workers, env.n_envs))
    shaped = None
    if ppo.cost_limit is not None:  # before VecNormalize: it normalises the shaped reward
        shaped = LagrangianReward(vec, LagrangeMultiplier(ppo.cost_limit))
    inner = vec if shaped is None else shaped
    manifest = training_manifest(env, ppo, timesteps=timesteps, seed=seed)
    try:
        if resume is not None:
            model, venv = load_checkpoint(
                resume,
                inner,
                normalize=env.normalize,
                tensorboard_log=tb,
                trust_pickle=trust_pickle,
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
            venv = VecNormalize(inner) if env.normalize else inner
            policy, own = ppo.policy(vec.observation_space)
            kwargs = ppo.kwargs(env.n_slots)
            kwargs["policy_kwargs"] = {**kwargs["policy_kwargs"], **own}
            model = PPO(
                policy, venv, seed=seed, device="cpu", verbose=0, tensorboard_log=tb, **kwargs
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
            callbacks = [monitor] if shaped is None else [monitor, LagrangeCallback(shaped)]
            model.learn(
                total_timesteps=timesteps - done,
                callback=callbacks,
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
    env: str = DEFAULT_ENV,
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
    progress_sigmas: float | None = None,
    progress_lead: int = 0,
    shield: bool = False,
    layout_reuse: int = 1,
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
    residual: bool = False,
    max_correction: float = 0.5,
    cost_limit: float | None = None,
    torch_threads: int | None = None,
    env_workers: int | None = None,
) -> Any:
    """``snmm-swarm train``: train, checkpoint, then write the curve figure and its JSON.

    ``residual`` trains :class:`agents.ResidualActorCriticPolicy` on
    :data:`~snmm_swarm.train_settings.RESIDUAL_ENV` (the default env becomes that one; any
    other is refused); ``cost_limit`` trains PPO-Lagrangian. Both are stable-baselines3 only.

    Returns the trained model. After Ctrl-C the final checkpoint, curve and figure are
    written and ``SystemExit(130)`` is raised. ``engine="rllib"`` hands every option to
    :func:`snmm_swarm.train_rllib.command` and returns the agent-steps trained.

    Raises
    ------
    ValueError
        If the learn extra is missing, a setting is refused, or ``resume`` is unusable.
    """
    options = dict(locals())  # the parameters
    check_choice(engine, "engine", ENGINES)
    if engine == "rllib":
        from snmm_swarm.train_rllib import command as rllib_command

        for name in ("residual", "cost_limit"):
            if options.pop(name) not in (False, None):
                raise ValueError(f"{name} is an option of the stable-baselines3 engine, not rllib")
        for name in ("engine", "max_correction", "torch_threads", "env_workers"):
            options.pop(name)
        return rllib_command(**options)
    if residual:
        if env == DEFAULT_ENV:
            env = options["env"] = RESIDUAL_ENV
        if env != RESIDUAL_ENV:
            raise ValueError(
                f"--residual observes the paper's command in {RESIDUAL_ENV}; got --env {env}"
            )
    require_learning_extra()
    env_settings = settings_from(EnvSettings, options)
    ppo = settings_from(PPOSettings, options)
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
            torch_threads=torch_threads,
            env_workers=env_workers,
        ),
        steps=lambda model: model.num_timesteps,
        out=out,
        figure=figure,
        curve_json=curve_json,
        title=f"PPO on {env}, forest {forest}, {n_agents} agents x {n_envs}",
        quiet=quiet,
        hint=f"evaluate it: snmm-swarm evaluate --reference {reference} --policy {out}",
    )


def run(args: argparse.Namespace) -> Any:
    """``snmm-swarm train`` from its parsed arguments (:func:`add_arguments`)."""
    check_arguments(args)
    return command(**{k: v for k, v in vars(args).items() if k != "command"})
