"""Train one shared PPO policy for every agent of forest_v0 with stable-baselines3.

Usage::

    python examples/train_ppo.py [--forest forest-i] [--reference none] [--n-agents 20]
        [--max-steps 300] [--timesteps 4096] [--seed 0] [--out results/ppo_forest.zip]
        [--figure results/train_ppo.png] [--quiet]

SuperSuit's ``pettingzoo_env_to_vec_env_v1`` turns the ParallelEnv into a vector env with
one slot per agent (all agents share the observation and action spaces, so one network
acts for all of them), ``concat_vec_envs_v1`` makes it a stable-baselines3 ``VecEnv``, and
``VecMonitor`` records episode returns. The default budget is a smoke-sized 4096
agent-steps: enough to show the pipeline works, not to learn to cross a forest. The saved
zip is what ``python examples/evaluate.py --policy PATH`` loads (same ``forest_v0``
observation settings required). The figure shows the mean episode return per rollout.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from evaluate import resolve_forest, resolve_reference  # noqa: E402


def make_vec_env(forest: str, reference: str, n_agents: int, max_steps: int, seed: int) -> Any:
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
) -> tuple[Any, list[tuple[int, float]]]:
    """Train PPO; return the model and (timesteps, mean episode return) after each rollout.

    ``n_steps`` is PPO's rollout length per slot: one rollout holds ``n_steps * n_agents``
    agent-steps.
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
        batch_size=n_steps,  # divides the rollout of n_steps * n_agents
        n_epochs=4,
        device="cpu",
        verbose=0,
    )
    curve: list[tuple[int, float]] = []

    class Curve(BaseCallback):
        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            buffer = self.model.ep_info_buffer
            if buffer:
                mean = sum(e["r"] for e in buffer) / len(buffer)
                curve.append((int(self.model.num_timesteps), float(mean)))

    model.learn(total_timesteps=timesteps, callback=Curve(), progress_bar=False)
    vec.close()
    if verbose:
        print(f"trained {model.num_timesteps} agent-steps")
    return model, curve


def write_figure(curve: list[tuple[int, float]], path: Path) -> None:
    """Mean episode return per rollout against agent-steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    if curve:
        x, y = zip(*curve, strict=True)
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
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/ppo_forest.zip"))
    parser.add_argument("--figure", type=Path, default=Path("results/train_ppo.png"))
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    for name in ("n_agents", "max_steps", "timesteps", "n_steps"):
        if getattr(args, name) < 1:
            print(f"error: --{name.replace('_', '-')} must be >= 1", file=sys.stderr)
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
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    model.save(args.out)
    write_figure(curve, args.figure)
    if not args.quiet:
        print(f"saved {args.out} and {args.figure} in {time.perf_counter() - t0:.1f} s")
        print(
            f"evaluate it: python examples/evaluate.py --forest {args.forest} "
            f"--reference {args.reference} --policy {args.out}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
