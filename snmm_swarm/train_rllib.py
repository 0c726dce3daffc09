"""Train one shared PPO policy for every agent of forest_v1 with RLlib on Ray.

``snmm-swarm train --engine rllib`` (:func:`command`, reached through
:func:`snmm_swarm.train.command`) takes the env and PPO options of the stable-baselines3
path and adds ``--num-env-runners N`` and ``--address``:

- Ray: ``--address`` (or the ``RAY_ADDRESS`` variable, which Ray reads itself) joins a
  running cluster (``ray start --head`` on one machine, ``ray start --address HEAD:6379`` on
  the others); without either a local Ray is started for the run and stopped after it.
- Sampling: ``N`` env runners (Ray actors of one CPU each, anywhere in the cluster) each
  step ``--n-envs`` copies of ``--n-agents`` agents; ``N = 0`` samples in this process.
  Env copy j of runner w first resets with seed ``--seed + w * n_envs + j``
  (:mod:`swarm_env.rllib_env`), so every copy's stream of start positions and random
  training layouts (``--forest random``: training layout seeds only) differs.
- Learning: RLlib's new API stack PPO (RLModule, Learner) in this process, one module
  (:data:`agents.rllib_policy.MODULE_ID`) that every agent maps to, trained on every
  agent's steps. One iteration samples at least ``--n-steps x --n-agents x --n-envs x
  max(N, 1)`` agent-steps (RLlib's ``count_steps_by="agent_steps"``), then makes
  ``--n-epochs`` passes in minibatches of ``--batch-size`` (default a quarter of it).
  The other settings follow stable-baselines3's PPO defaults where RLlib's differ: clip 0.2,
  no KL term, value loss weight 0.5, gradient norm clipped at 0.5, separate policy and value
  networks with tanh layers of ``--net-arch`` widths and a state-independent log std.
  A time limit arrives as a truncation, which RLlib bootstraps.

What a run writes, every path checked before Ray starts:

- ``--out`` (default ``results/ppo_forest_rllib``): an RLlib Algorithm checkpoint, a
  directory, plus :data:`agents.rllib_policy.MARKER` (module id, algorithm, settings,
  agent-steps). It is saved every ``--checkpoint-every`` iterations and at the end into a
  new directory beside the target, then swapped in
  (:func:`snmm_swarm.rllib_checkpoints.replace_directory`), so a kill never leaves half a
  checkpoint. ``agents.load_policy(out, env)`` loads it, and so does
  ``snmm-swarm benchmark --policy`` (``evaluate --policy`` too, for a forest_v0 policy).
- ``--log`` (default ``NAME.log.jsonl``): one JSON line per iteration, the fields of
  :mod:`snmm_swarm.training_monitor` (``rollout`` counts iterations).
- ``NAME.curve.json`` with every checkpoint, and ``--figure`` / ``--curve-json`` at the end.

Ctrl-C stops after the current iteration, saves a final checkpoint and exits with status
130. Unless ``--quiet``, a tqdm bar on stderr counts agent-steps. Not with this engine:
``--normalize``, ``--tensorboard``, ``--resume`` (refused when the arguments are checked).
Runs with env runners are not bit-identical across reruns (RLlib collects their samples as
they arrive). Needs the ``distributed`` extra (``pip install 'snmm-swarm[distributed]'``).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

from planners.validation import check_int
from snmm_swarm.train_settings import (
    DEFAULT_FIGURE,
    DEFAULT_OUT,
    DEFAULT_RLLIB_OUT,
    EnvSettings,
    PPOSettings,
    env_kwargs,
    require_distributed_extra,
    settings_from,
)
from snmm_swarm.training_curve import curve_path, fit_and_report, log_path, write_curve

__all__ = [
    "build_config",
    "command",
    "env_config",
    "train_rllib",
]


def _callbacks() -> type:
    """An RLlib callback logging each episode's return and whether the swarm succeeded."""
    from ray.rllib.callbacks.callbacks import RLlibCallback

    class EpisodeOutcomes(RLlibCallback):
        """Per iteration: episodes, the sum of their returns (all agents), successes."""

        def on_episode_end(
            self,
            *,
            episode: Any,
            prev_episode_chunks: Any = None,
            metrics_logger: Any = None,
            **_: Any,
        ) -> None:
            if metrics_logger is None:
                return
            chunks = [*(prev_episode_chunks or ()), episode]  # sampled across iterations
            total = float(sum(chunk.get_return() for chunk in chunks))
            metrics_logger.log_value(("snmm", "episodes"), 1.0, reduce="sum")
            metrics_logger.log_value(("snmm", "return"), total, reduce="sum")
            success = float(bool(episode.is_terminated))  # terminated = the swarm's success
            metrics_logger.log_value(("snmm", "successes"), success, reduce="sum")

    return EpisodeOutcomes


def env_config(env: EnvSettings) -> dict[str, Any]:
    """The ``env_config`` of :func:`swarm_env.rllib_env.make_env`: the SB3 engine's env copy."""
    from swarm_env.rllib_env import COPIES_KEY, ENV_KEY

    return {ENV_KEY: env.env, COPIES_KEY: env.n_envs, **env_kwargs(env)}


def build_config(env: EnvSettings, ppo: PPOSettings, *, seed: int, num_env_runners: int) -> Any:
    """The RLlib ``PPOConfig`` of a run (see the module docstring for the mapping)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    from agents.rllib_policy import MODULE_ID
    from swarm_env.rllib_env import register_env

    name = register_env()
    samplers = max(num_env_runners, 1)
    rollout = ppo.n_steps * env.n_slots * samplers
    minibatch = ppo.batch(env.n_slots * samplers)
    arch = list(ppo.net_arch)
    return (
        PPOConfig()
        .environment(
            name,
            env_config=env_config(env),
            normalize_actions=True,
            clip_actions=False,
            disable_env_checking=True,
        )
        .multi_agent(
            policies={MODULE_ID},
            policy_mapping_fn=_shared,
            count_steps_by="agent_steps",
        )
        .env_runners(
            num_env_runners=num_env_runners,
            num_envs_per_env_runner=env.n_envs,
            rollout_fragment_length="auto",
            num_cpus_per_env_runner=1,
        )
        .training(
            train_batch_size_per_learner=rollout,
            minibatch_size=minibatch,
            num_epochs=ppo.n_epochs,
            lr=ppo.learning_rate,
            gamma=ppo.gamma,
            lambda_=ppo.gae_lambda,
            entropy_coeff=ppo.ent_coef,
            clip_param=0.2,
            use_kl_loss=False,
            vf_loss_coeff=0.5,
            grad_clip=0.5,
            grad_clip_by="global_norm",
        )
        .rl_module(
            model_config=DefaultModelConfig(
                fcnet_hiddens=arch,
                fcnet_activation="tanh",
                vf_share_layers=False,
                free_log_std=True,
            )
        )
        .callbacks(_callbacks())
        .debugging(seed=seed)
    )


def _shared(agent_id: Any, episode: Any = None, **kwargs: Any) -> str:
    """RLlib's policy mapping: every agent acts with the one shared module."""
    from agents.rllib_policy import MODULE_ID

    return MODULE_ID


def _check_cpus(num_env_runners: int) -> None:
    from agents.ray_session import cluster_cpus

    cpus = cluster_cpus()
    if num_env_runners > cpus:
        raise ValueError(
            f"argument --num-env-runners: {num_env_runners} env runners need as many CPUs; "
            f"the Ray cluster has {cpus:g}"
        )


def _agent_steps(result: dict[str, Any]) -> int:
    runners = result.get("env_runners", {})
    steps = runners.get("num_agent_steps_sampled_lifetime", 0)
    return int(sum(steps.values()) if isinstance(steps, dict) else steps)


def _log_row(result: dict[str, Any], n_agents: int, last: tuple[float, int], wall: float) -> dict:
    outcome = result.get("env_runners", {}).get("snmm", {})
    n = round(float(outcome.get("episodes", 0.0)))
    steps, now = _agent_steps(result), time.perf_counter()
    return {
        "rollout": int(result["training_iteration"]),
        "agent_steps": steps,
        "episodes": n * n_agents,
        "mean_return": float(outcome["return"]) / (n * n_agents) if n else None,
        "success_rate": float(outcome["successes"]) / n if n else None,
        "fps": round((steps - last[1]) / max(now - last[0], 1e-9), 1),
        "wall_time": round(wall, 3),
    }


def _iterate(
    algo: Any,
    *,
    timesteps: int,
    n_agents: int,
    log: Any,
    curve: list[tuple[int, float, float]],
    checkpoint: Any,
    checkpoint_every: int,
    stop: Any,
    progress: bool,
) -> tuple[int, bool]:
    """``algo.train()`` until ``timesteps`` agent-steps or a stop; (agent-steps, stopped)."""
    from tqdm import tqdm

    t0, steps, iterations = time.perf_counter(), 0, 0
    last = (t0, 0)
    bar = tqdm(total=timesteps, unit="agent-step", unit_scale=True, disable=not progress)
    try:
        while steps < timesteps and not stop.requested:
            result = algo.train()
            iterations += 1
            wall = time.perf_counter() - t0
            row = _log_row(result, n_agents, last, wall)
            last = (time.perf_counter(), row["agent_steps"])
            bar.update(row["agent_steps"] - steps)
            steps = row["agent_steps"]
            log.write(json.dumps(row) + "\n")
            log.flush()
            if row["mean_return"] is not None:
                curve.append((steps, row["mean_return"], wall))
                bar.set_postfix(ret=f"{row['mean_return']:.2f}")
            if stop.requested:
                return steps, True
            if checkpoint_every > 0 and iterations % checkpoint_every == 0:
                checkpoint(steps)
    finally:
        bar.close()
    return steps, bool(stop.requested)


def train_rllib(
    env: EnvSettings,
    ppo: PPOSettings,
    *,
    timesteps: int,
    seed: int = 0,
    out: Path = DEFAULT_RLLIB_OUT,
    log: Path | None = None,
    checkpoint_every: int = 10,
    num_env_runners: int = 0,
    address: str | None = None,
    progress: bool = True,
    announce: bool = True,
) -> tuple[int, list[tuple[int, float, float]], bool]:
    """Train PPO with RLlib, checkpointing to ``out``; see the module docstring.

    Returns
    -------
    agent_steps : int
        Agent-steps sampled when the final checkpoint was written.
    curve : list of (int, float, float)
        ``(agent_steps, mean_return, wall_time)`` per iteration in which episodes ended.
    interrupted : bool
        Whether a SIGINT stopped training early.

    Raises
    ------
    ValueError
        If there are fewer CPUs in the cluster than env runners.
    """
    from agents.ray_session import ray_session
    from agents.rllib_policy import MARKER_FORMAT, MODULE_ID
    from snmm_swarm.rllib_checkpoints import save_rllib_checkpoint
    from snmm_swarm.training_monitor import stop_on_sigint

    check_int(timesteps, "timesteps", low=1)
    check_int(num_env_runners, "num_env_runners", low=0)
    out = Path(out)
    log = log_path(out) if log is None else Path(log)
    marker = {
        "format": MARKER_FORMAT,
        "algorithm": "ppo",
        "module_id": MODULE_ID,
        "normalize_actions": True,
        "clip_actions": False,
        "env_settings": dataclasses.asdict(env),
        "ppo_settings": dataclasses.asdict(ppo),
        "seed": seed,
        "num_env_runners": num_env_runners,
    }
    curve: list[tuple[int, float, float]] = []
    # SIGINT is caught from before the build on: a Ctrl-C then stops after the iteration.
    with ray_session(address, quiet=not announce), stop_on_sigint(announce) as stop:
        _check_cpus(num_env_runners)
        algo = build_config(env, ppo, seed=seed, num_env_runners=num_env_runners).build_algo()

        def checkpoint(steps: int) -> None:
            save_rllib_checkpoint(algo, out, {**marker, "agent_steps": steps})
            write_curve(curve, curve_path(out))

        try:
            log.parent.mkdir(parents=True, exist_ok=True)
            with log.open("w") as log_file:
                steps, interrupted = _iterate(
                    algo,
                    timesteps=timesteps,
                    n_agents=env.n_agents,
                    log=log_file,
                    curve=curve,
                    checkpoint=checkpoint,
                    checkpoint_every=checkpoint_every,
                    stop=stop,
                    progress=progress,
                )
            checkpoint(steps)
        finally:
            algo.stop()
    return steps, curve, interrupted


def command(
    *,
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
    out: Path = DEFAULT_RLLIB_OUT,
    log: Path | None = None,
    figure: Path = DEFAULT_FIGURE,
    curve_json: Path | None = None,
    checkpoint_every: int = 10,
    num_env_runners: int = 0,
    address: str | None = None,
    quiet: bool = False,
    tensorboard: Path | None = None,
    resume: Path | None = None,
    trust_pickle: bool = False,
    **env_options: Any,
) -> int:
    """``snmm-swarm train --engine rllib``: train, checkpoint, write the curve and figure.

    Returns the agent-steps trained. After Ctrl-C the final checkpoint, curve and figure
    are written and ``SystemExit(130)`` is raised.

    ``env_options`` are the fields of :class:`snmm_swarm.train.EnvSettings` (``env``,
    ``forest``, ``n_agents``, the reward weights, ...), as the stable-baselines3 engine takes
    them; ``normalize``, ``tensorboard``, ``resume`` and ``trust_pickle`` (that engine's)
    must keep their defaults.

    Raises
    ------
    ValueError
        If the distributed extra is missing or a setting is refused.
    """
    sb3_only = {
        "normalize": env_options.get("normalize", False),
        "tensorboard": tensorboard,
        "resume": resume,
        "trust_pickle": trust_pickle,
    }
    for name, value in sb3_only.items():
        if value not in (False, None):
            raise ValueError(f"{name} is an option of the stable-baselines3 engine, not rllib")
    fields = {f.name for f in dataclasses.fields(EnvSettings)}
    unknown = sorted(set(env_options) - fields)
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for --engine rllib")
    require_distributed_extra()
    if Path(out) == DEFAULT_OUT:  # train.command's default, a zip name: use the directory's
        out = DEFAULT_RLLIB_OUT
    env_settings = EnvSettings(**env_options)
    ppo = settings_from(PPOSettings, locals())  # from the parameters n_steps .. net_arch
    ppo.batch(env_settings.n_slots * max(num_env_runners, 1))  # a --batch-size too large
    e = env_settings
    return fit_and_report(
        lambda: train_rllib(
            env_settings,
            ppo,
            timesteps=timesteps,
            seed=seed,
            out=Path(out),
            log=None if log is None else Path(log),
            checkpoint_every=checkpoint_every,
            num_env_runners=num_env_runners,
            address=address,
            progress=not quiet,
            announce=not quiet,
        ),
        steps=lambda steps: steps,
        out=out,
        figure=figure,
        curve_json=curve_json,
        title=f"RLlib PPO on {e.env}, forest {e.forest}, {e.n_agents} agents x {e.n_envs}",
        quiet=quiet,
        detail=f" with {num_env_runners} env runner(s)",
        hint=f"benchmark it: snmm-swarm benchmark --policy {out}",
    )
