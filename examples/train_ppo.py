"""Train one shared PPO policy for every agent of forest_v0 with stable-baselines3.

Usage::

    python examples/train_ppo.py [--forest forest-i] [--reference none] [--n-agents 20]
        [--max-steps 300] [--timesteps 4096] [--n-steps 128] [--batch-size N]
        [--n-epochs 4] [--learning-rate 3e-4] [--gamma 0.99]
        [--seed 0] [--out results/ppo_forest.zip] [--figure results/train_ppo.png]
        [--curve-json PATH] [--checkpoint-every K] [--quiet]

SuperSuit's ``pettingzoo_env_to_vec_env_v1`` turns the ParallelEnv into a vector env with
one slot per agent (all agents share the observation and action spaces, so one network
acts for all of them), ``concat_vec_envs_v1`` makes it a stable-baselines3 ``VecEnv``, and
``VecMonitor`` records episode returns. The default budget is a smoke-sized 4096
agent-steps: enough to show the pipeline works, not to learn to cross a forest. The saved
zip is what ``python examples/evaluate.py --policy PATH`` loads (same ``forest_v0``
observation settings required). The figure shows the mean episode return per rollout;
``--curve-json`` also writes it as ``[{"timesteps", "mean_return", "seconds"}, ...]``. Unless
``--quiet``, one line per rollout reports agent-steps so far, the mean episode return over
the last 100 agent-episodes, and the wall time.

The reward is the env's own: progress toward the moving planned region, contact penalties,
the success bonus (see ``help(swarm_env.ForestEnv)``). The run behind the README's
PPO-against-baseline comparison (Forest-I, SNMM-DI; 14 minutes on this 2-core machine
while others used it, under 2 minutes when it was idle)::

    python examples/train_ppo.py --reference snmm-di --n-agents 100 --max-steps 400 \
        --n-steps 200 --batch-size 2000 --timesteps 6000000 --checkpoint-every 10 \
        --out results/ppo_forest_i.zip
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from evaluate import resolve_forest, resolve_reference  # noqa: E402


def make_vec_env(
    forest: str,
    reference: str,
    n_agents: int,
    max_steps: int,
    seed: int,
) -> Any:
    """The forest_v0 ParallelEnv as a monitored stable-baselines3 VecEnv of n_agents slots."""
    import supersuit as ss
    from stable_baselines3.common.vec_env import VecMonitor

    from swarm_env import forest_v0

    env = forest_v0.parallel_env(
        n_agents=n_agents,
        forest=resolve_forest(forest),
        reference=resolve_reference(reference),
        max_steps=max_steps,
    )
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, 1, num_cpus=0, base_class="stable_baselines3")
    # Seed the env's own generator once (SuperSuit copies the env, so through the wrapper);
    # the resets stable-baselines3 makes later, without a seed, continue that stream.
    vec.venv.reset(seed=seed)
    return VecMonitor(vec)


def train(
    forest: str = "forest-i",
    reference: str = "none",
    n_agents: int = 20,
    max_steps: int = 300,
    timesteps: int = 4096,
    seed: int = 0,
    n_steps: int = 128,
    verbose: bool = True,
    *,
    batch_size: int | None = None,
    n_epochs: int = 4,
    learning_rate: float = 3e-4,
    gamma: float = 0.99,
    checkpoint: Path | None = None,
    checkpoint_every: int = 10,
) -> tuple[Any, list[tuple[int, float, float]]]:
    """Train PPO; return the model and (timesteps, mean episode return, seconds) per rollout.

    ``n_steps`` is PPO's rollout length per slot: one rollout holds ``n_steps * n_agents``
    agent-steps, split into minibatches of ``batch_size`` (default ``n_steps``) for
    ``n_epochs`` passes. The mean episode return is over the last 100 agent-episodes
    (stable-baselines3's ``ep_info_buffer``); seconds is wall time since training began.
    With ``checkpoint`` set,
    the model is saved there every ``checkpoint_every`` rollouts
    (and its curve beside it as JSON), so a long run can be stopped early and still used.
    """
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.utils import set_random_seed

    vec = make_vec_env(forest, reference, n_agents, max_steps, seed)
    # PPO(seed=...) would call vec.seed(), which SuperSuit's vector env lacks.
    set_random_seed(seed)
    model = PPO(
        "MlpPolicy",
        vec,
        n_steps=n_steps,
        batch_size=n_steps if batch_size is None else batch_size,
        n_epochs=n_epochs,
        learning_rate=learning_rate,
        gamma=gamma,
        device="cpu",
        verbose=0,
    )
    curve: list[tuple[int, float, float]] = []
    t0 = time.perf_counter()

    class Curve(BaseCallback):
        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            buffer = self.model.ep_info_buffer
            if buffer:
                mean = sum(e["r"] for e in buffer) / len(buffer)
                seconds = time.perf_counter() - t0
                curve.append((int(self.model.num_timesteps), float(mean), seconds))
                if verbose:
                    print(
                        f"{self.model.num_timesteps} agent-steps  mean return {mean:.2f}  "
                        f"{seconds:.0f} s",
                        flush=True,
                    )
            self.rollouts = getattr(self, "rollouts", 0) + 1
            if checkpoint is not None and self.rollouts % checkpoint_every == 0:
                checkpoint.parent.mkdir(parents=True, exist_ok=True)
                self.model.save(checkpoint)
                write_curve(curve, checkpoint.with_suffix(".curve.json"))

    model.learn(total_timesteps=timesteps, callback=Curve(), progress_bar=False)
    vec.close()
    if verbose:
        print(f"trained {model.num_timesteps} agent-steps")
    return model, curve


def write_curve(curve: list[tuple[int, float, float]], path: Path) -> None:
    """The learning curve as JSON: ``[{"timesteps", "mean_return", "seconds"}, ...]``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = [{"timesteps": t, "mean_return": r, "seconds": s} for t, r, s in curve]
    path.write_text(json.dumps(rows, indent=1))


def write_figure(curve: list[tuple[int, float, float]], path: Path) -> None:
    """Mean episode return per rollout against agent-steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    if curve:
        x, y = [c[0] for c in curve], [c[1] for c in curve]
        ax.plot(x, y, marker="o")
    else:
        ax.text(0.5, 0.5, "no episode finished yet", ha="center", transform=ax.transAxes)
    ax.set_xlabel("agent-steps")
    ax.set_ylabel("mean episode return")
    ax.set_title("PPO, shared policy on forest_v0")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--forest", default="forest-i")
    parser.add_argument("--reference", default="none")
    parser.add_argument("--n-agents", type=int, default=20)
    parser.add_argument("--max-steps", type=int, default=300)
    parser.add_argument("--timesteps", type=int, default=4096)
    parser.add_argument("--n-steps", type=int, default=128, help="PPO rollout length per agent")
    parser.add_argument(
        "--batch-size", type=int, default=None, help="PPO minibatch (default: --n-steps)"
    )
    parser.add_argument("--n-epochs", type=int, default=4)
    parser.add_argument("--learning-rate", type=float, default=3e-4)
    parser.add_argument("--gamma", type=float, default=0.99)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/ppo_forest.zip"))
    parser.add_argument("--figure", type=Path, default=Path("results/train_ppo.png"))
    parser.add_argument("--curve-json", type=Path, default=None)
    parser.add_argument(
        "--checkpoint-every",
        type=int,
        default=0,
        help="save the model to --out every this many rollouts (0: only at the end)",
    )
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    if args.batch_size is None:
        args.batch_size = args.n_steps
    if args.checkpoint_every < 0:
        print("error: --checkpoint-every must be >= 0", file=sys.stderr)
        return 2
    for name in ("n_agents", "max_steps", "timesteps", "n_steps", "batch_size", "n_epochs"):
        if getattr(args, name) < 1:
            print(f"error: --{name.replace('_', '-')} must be >= 1", file=sys.stderr)
            return 2
    if args.batch_size > args.n_steps * args.n_agents:
        print(
            f"error: --batch-size {args.batch_size} exceeds a rollout of --n-steps x "
            f"--n-agents = {args.n_steps * args.n_agents} agent-steps",
            file=sys.stderr,
        )
        return 2
    if not (math.isfinite(args.learning_rate) and args.learning_rate > 0):
        print(f"error: --learning-rate must be > 0; got {args.learning_rate}", file=sys.stderr)
        return 2
    if not (0 < args.gamma <= 1):
        print(f"error: --gamma must be in (0, 1]; got {args.gamma}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        model, curve = train(
            args.forest,
            args.reference,
            args.n_agents,
            args.max_steps,
            args.timesteps,
            args.seed,
            args.n_steps,
            verbose=not args.quiet,
            batch_size=args.batch_size,
            n_epochs=args.n_epochs,
            learning_rate=args.learning_rate,
            gamma=args.gamma,
            checkpoint=args.out if args.checkpoint_every > 0 else None,
            checkpoint_every=max(args.checkpoint_every, 1),
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    model.save(args.out)
    write_figure(curve, args.figure)
    if args.curve_json is not None:
        write_curve(curve, args.curve_json)
    if not args.quiet:
        print(f"saved {args.out} and {args.figure} in {time.perf_counter() - t0:.1f} s")
        print(
            f"evaluate it: python examples/evaluate.py --forest {args.forest} "
            f"--reference {args.reference} --policy {args.out}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
