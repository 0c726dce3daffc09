"""The ``snmm-swarm train`` options: parsed by type, then checked together before any work.

:func:`add_arguments` fills the subcommand's parser (``snmm_swarm.train.add_arguments``);
:func:`check_arguments` checks what spans options (the paths derived from ``--out``, that
``--resume`` exists, the learn extra, TensorBoard) so that every problem is one line with
exit status 2 before an env is built. The options themselves: :mod:`snmm_swarm.train`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from snmm_swarm.options import add_env, add_trust_pickle, checked_path
from snmm_swarm.output import check_output_file
from snmm_swarm.train_settings import (
    DEFAULT_ENV,
    DEFAULT_FIGURE,
    DEFAULT_OUT,
    DEFAULT_RLLIB_OUT,
    ENGINES,
    RANDOM_FOREST,
    require_distributed_extra,
    require_learning_extra,
)
from snmm_swarm.training_curve import curve_path, log_path
from swarm_env.layouts import TRAINING_SEEDS

__all__ = ["add_arguments", "check_arguments"]


def _net_arch(text: str) -> tuple[int, ...]:
    from snmm_swarm.arguments import int_at_least
    from snmm_swarm.limits import check_net_arch

    parts = [p for p in text.replace(" ", "").split(",") if p]
    if not parts:
        raise argparse.ArgumentTypeError(f"must be widths like 64,64; got {text!r}")
    widths = tuple(int_at_least(1)(p) for p in parts)
    try:
        check_net_arch(widths, argument=None)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return widths


def _train_forest(text: str) -> str:
    if text == RANDOM_FOREST:
        return text
    from snmm_swarm.arguments import forest_name

    return forest_name(text)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``snmm-swarm train`` options (see the module docstring)."""
    from agents.evaluation import REFERENCES
    from snmm_swarm import arguments as types

    add_env(p, DEFAULT_ENV)
    p.add_argument(
        "--forest",
        type=_train_forest,
        default=RANDOM_FOREST,
        help="random (a new layout every reset; forest_v1), forest-i, forest-ii, random-SEED, "
        "or a forest .json",
    )
    p.add_argument("--reference", choices=REFERENCES, default="snmm-di")
    p.add_argument("--n-agents", type=types.agent_count(1), default=20, help="per env copy")
    p.add_argument("--n-envs", type=types.int_at_least(1), default=1, help="env copies")
    p.add_argument("--max-steps", type=types.int_at_least(1), default=400)
    p.add_argument(
        "--timesteps", type=types.int_at_least(1), default=4096, help="the run's agent-steps"
    )
    p.add_argument("--seed", type=types.seed, default=0)
    p.add_argument(
        "--n-steps", type=types.int_at_least(1), default=128, help="PPO rollout length per agent"
    )
    p.add_argument(
        "--batch-size",
        type=types.int_at_least(1),
        default=None,
        help="PPO minibatch (default: a quarter of a rollout)",
    )
    p.add_argument("--n-epochs", type=types.int_at_least(1), default=4)
    p.add_argument("--learning-rate", type=types.float_in(0.0, low_open=True), default=3e-4)
    p.add_argument(
        "--gamma", type=types.float_in(0.0, 1.0, low_open=True), default=0.99, help="in (0, 1]"
    )
    p.add_argument("--gae-lambda", type=types.float_in(0.0, 1.0), default=0.95)
    p.add_argument("--ent-coef", type=types.float_in(0.0), default=0.0)
    p.add_argument("--net-arch", type=_net_arch, default=(64, 64), help="hidden widths, e.g. 64,64")
    p.add_argument("--normalize", action="store_true", help="VecNormalize observations and rewards")
    p.add_argument(
        "--tree-contact-penalty",
        type=types.float_in(0.0),
        default=0.5,
        help="reward lost per control period touching a tree (forest_v0's: 0.5)",
    )
    p.add_argument(
        "--agent-contact-penalty",
        type=types.float_in(0.0),
        default=0.1,
        help="reward lost per control period touching an agent (forest_v0's: 0.1)",
    )
    p.add_argument(
        "--clearance-penalty",
        type=types.float_in(0.0),
        default=0.0,
        help="reward lost per period per unit of closeness to the nearest tree and agent",
    )
    p.add_argument(
        "--clearance-margin",
        type=types.float_in(0.0, low_open=True),
        default=0.1,
        help="metres of free distance below which the closeness grows from 0 to 1",
    )
    p.add_argument(
        "--progress-sigmas",
        type=types.float_in(0.0, low_open=True),
        default=None,
        help="the progress reward's region in Mahalanobis units of the target's components "
        "(default: the goal region's 3, where success is counted)",
    )
    p.add_argument(
        "--progress-lead",
        type=types.int_at_least(0),
        default=0,
        help="the progress reward's target this many plan steps ahead of the plan's time",
    )
    p.add_argument(
        "--shield",
        action="store_true",
        help="train with the safety shield in the env (swarm_env.shield), so the policy learns "
        "with it",
    )
    p.add_argument(
        "--residual",
        action="store_true",
        help="a residual policy: the paper's command (observed in forest_residual_v1) plus a "
        "learned correction, zero at the start",
    )
    p.add_argument(
        "--max-correction",
        type=types.float_in(0.0, low_open=True),
        default=0.5,
        help="--residual: the largest change to each component of the command (action units)",
    )
    p.add_argument(
        "--cost-limit",
        type=types.float_in(0.0),
        default=None,
        help="PPO-Lagrangian: keep an agent's expected episode cost (its contact steps) under this",
    )
    p.add_argument(
        "--torch-threads",
        type=types.int_at_least(1),
        default=None,
        help="torch's threads (default: agents.set_torch_threads' rule, every core here)",
    )
    p.add_argument(
        "--layout-reuse",
        type=types.int_at_least(1),
        default=1,
        help="--forest random: episodes on each drawn layout (and its plan) before a new one",
    )
    p.add_argument(
        "--env-workers",
        type=types.int_at_least(0),
        default=None,
        help="processes stepping the env copies, the same rollout bit for bit (default 0: in "
        "this process; at most --n-envs)",
    )
    p.add_argument(
        "--out",
        type=types.path,
        default=None,
        help=f"the checkpoint: a zip (default {DEFAULT_OUT}), with --engine rllib a directory "
        f"(default {DEFAULT_RLLIB_OUT})",
    )
    p.add_argument(
        "--log", type=types.output_file, default=None, help="JSON lines (default NAME.log.jsonl)"
    )
    p.add_argument("--figure", type=types.figure_file, default=str(DEFAULT_FIGURE))
    p.add_argument("--curve-json", type=types.output_file, default=None)
    p.add_argument(
        "--tensorboard", metavar="DIR", type=types.output_dir, default=None, help="log dir"
    )
    p.add_argument(
        "--checkpoint-every",
        type=types.int_at_least(0),
        default=10,
        help="save --out every this many rollouts (0: only at the end)",
    )
    p.add_argument(
        "--resume", metavar="CHECKPOINT", type=types.input_file, default=None, help="continue a run"
    )
    add_trust_pickle(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar or lines")
    p.add_argument(
        "--engine",
        choices=ENGINES,
        default="sb3",
        help="stable-baselines3 in this process, or RLlib on Ray (the distributed extra)",
    )
    p.add_argument(
        "--num-env-runners",
        type=types.int_at_least(0),
        default=0,
        help="--engine rllib: Ray actors sampling the env (0: sample in this process)",
    )
    p.add_argument(
        "--address",
        type=types.ray_address,
        default=None,
        help="--engine rllib: the Ray cluster to join (default: RAY_ADDRESS, else a local Ray)",
    )


def _check_rllib(args: argparse.Namespace) -> None:
    """The stable-baselines3 options --engine rllib does not take."""
    for option, value in (
        ("--normalize", args.normalize),
        ("--tensorboard", args.tensorboard is not None),
        ("--resume", args.resume is not None),
        ("--trust-pickle", args.trust_pickle),
        ("--residual", args.residual),
        ("--cost-limit", args.cost_limit is not None),
        ("--env-workers", args.env_workers is not None),
    ):
        if value:
            raise ValueError(f"argument {option}: only with --engine sb3 (not rllib)")


def _check_memory(args: argparse.Namespace) -> None:
    """The env copies, the network and the rollout against the memory available.

    Every sampler (this process, or each RLlib env runner) steps ``--n-envs`` copies of
    ``--n-agents`` agents; PPO's rollout holds ``--n-steps`` rows of every agent; the
    minibatch is ``--batch-size`` (default a quarter of the rollout).
    """
    from snmm_swarm.limits import (
        agents_demand,
        check_memory,
        minibatch_demand,
        network_demand,
        rollout_demand,
    )

    samplers = max(args.num_env_runners, 1) if args.engine == "rllib" else 1
    slots = args.n_agents * args.n_envs * samplers
    rollout = args.n_steps * slots
    batch = min(args.batch_size or max(1, rollout // 4), rollout)
    check_memory(
        agents_demand(
            args.n_agents,
            copies=args.n_envs,
            copies_option="--n-envs",
            processes=samplers,
            processes_option="--num-env-runners",
        ),
        network_demand(args.net_arch),
        minibatch_demand(batch, args.net_arch, default=args.batch_size is None),
        rollout_demand(args.n_steps, slots),
    )


def check_arguments(args: argparse.Namespace) -> None:
    """Checks across options, before any work: derived paths, memory, the extra, TensorBoard.

    Raises
    ------
    ValueError
        One line naming the argument.
    """
    if args.engine == "rllib":
        _check_rllib(args)
    elif args.num_env_runners or args.address is not None:
        option = "--address" if args.address is not None else "--num-env-runners"
        raise ValueError(f"argument {option}: only with --engine rllib")
    if args.out is None:
        args.out = DEFAULT_OUT
        if args.engine == "rllib":
            args.out = DEFAULT_RLLIB_OUT
    out = Path(args.out)
    if args.engine == "sb3":
        checked_path(check_output_file, out, "--out")
    else:
        from snmm_swarm.rllib_checkpoints import check_checkpoint_target

        checked_path(check_checkpoint_target, out, "--out")
    checked_path(check_output_file, curve_path(out), "--out")
    if args.log is None:
        args.log = checked_path(check_output_file, log_path(out), "--out")
    if args.resume is not None and not Path(args.resume).is_file():
        raise ValueError(f"argument --resume: checkpoint {str(args.resume)!r} does not exist")
    copies = args.n_envs  # env copy j resets with seed + j
    if args.engine == "rllib":  # copy j of env runner w resets with seed + w * n_envs + j
        copies *= args.num_env_runners + 1
    last_seed = args.seed + copies - 1
    if last_seed not in TRAINING_SEEDS:
        raise ValueError(
            f"argument --seed: {args.seed} + {copies} env copies reaches seed {last_seed}, "
            f"outside the training seeds {TRAINING_SEEDS} (the held-out suite's seeds lie above)"
        )
    _check_memory(args)
    if args.engine == "rllib":
        require_distributed_extra()
    else:
        require_learning_extra()
    if args.tensorboard is not None:
        try:
            import tensorboard  # noqa: F401
        except ImportError:
            raise ValueError(
                "argument --tensorboard: needs the tensorboard package (pip install tensorboard)"
            ) from None
    if args.forest == RANDOM_FOREST and args.env == "forest_v0":
        raise ValueError("argument --forest: random (a layout per reset) needs --env forest_v1")
