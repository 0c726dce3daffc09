"""Train one shared PPO policy for every agent of forest_v0 with stable-baselines3.

Usage::

    snmm-swarm train [--forest forest-i] [--reference none] [--n-agents 20]
        [--max-steps 300] [--timesteps 4096] [--n-steps 128] [--batch-size N]
        [--n-epochs 4] [--learning-rate 3e-4] [--gamma 0.99]
        [--seed 0] [--out results/ppo_forest.zip] [--figure results/train_ppo.png]
        [--curve-json PATH] [--checkpoint-every K] [--quiet]

SuperSuit's ``pettingzoo_env_to_vec_env_v1`` turns the ParallelEnv into a vector env with
one slot per agent (all agents share the observation and action spaces, so one network
acts for all of them), ``concat_vec_envs_v1`` makes it a stable-baselines3 ``VecEnv``, and
``VecMonitor`` records episode returns. The default budget is a smoke-sized 4096
agent-steps: enough to show the pipeline works, not to learn to cross a forest. The saved
zip is what ``snmm-swarm evaluate --policy PATH`` loads (same ``forest_v0`` observation
settings required). The figure shows the mean episode return per rollout;
``--curve-json`` also writes it as ``[{"timesteps", "mean_return", "seconds"}, ...]``. Unless
``--quiet``, one line per rollout reports agent-steps so far, the mean episode return over
the last 100 agent-episodes, and the wall time.

The reward is the env's own: progress toward the moving planned region, contact penalties,
the success bonus (see ``help(swarm_env.ForestEnv)``). The README gives the run behind its
PPO-against-baseline comparison. The stable-baselines3 route needs the ``learn`` extra
(``pip install 'snmm-swarm[learn]'``).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from agents.evaluation import resolve_forest, resolve_reference
from snmm_swarm.output import save_figure, write_atomic, write_json

__all__ = [
    "DEFAULT_FIGURE",
    "DEFAULT_OUT",
    "command",
    "curve_path",
    "make_vec_env",
    "require_learning_extra",
    "save_model",
    "train",
    "write_curve",
    "write_figure",
]

DEFAULT_OUT = Path("results") / "ppo_forest.zip"
DEFAULT_FIGURE = Path("results") / "train_ppo.png"


def require_learning_extra() -> None:
    """A ValueError naming the missing package unless stable-baselines3 and SuperSuit import.

    Called before any work, so that a missing extra is one line, not a traceback.
    """
    for module in ("stable_baselines3", "supersuit"):
        try:
            __import__(module)
        except ImportError as exc:
            raise ValueError(
                f"training needs {module} ({exc}); install the learn extra: "
                "pip install 'snmm-swarm[learn]'"
            ) from None


def curve_path(checkpoint: Path) -> Path:
    """The learning-curve JSON written beside a checkpoint."""
    return checkpoint.with_suffix(".curve.json")


def save_model(model: Any, path: Path) -> Path:
    """``model.save`` into exactly ``path`` (no ``.zip`` appended), atomically."""

    def write(tmp: Path) -> None:
        with tmp.open("wb") as f:
            model.save(f)

    return write_atomic(path, write)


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
                save_model(self.model, checkpoint)
                write_curve(curve, curve_path(checkpoint))

    model.learn(total_timesteps=timesteps, callback=Curve(), progress_bar=False)
    vec.close()
    if verbose:
        print(f"trained {model.num_timesteps} agent-steps")
    return model, curve


def write_curve(curve: list[tuple[int, float, float]], path: Path) -> None:
    """The learning curve as JSON: ``[{"timesteps", "mean_return", "seconds"}, ...]``."""
    rows = [{"timesteps": t, "mean_return": r, "seconds": s} for t, r, s in curve]
    write_json(path, rows, indent=1)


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
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def command(
    *,
    forest: str = "forest-i",
    reference: str = "none",
    n_agents: int = 20,
    max_steps: int = 300,
    timesteps: int = 4096,
    n_steps: int = 128,
    batch_size: int | None = None,
    n_epochs: int = 4,
    learning_rate: float = 3e-4,
    gamma: float = 0.99,
    seed: int = 0,
    out: Path = DEFAULT_OUT,
    figure: Path = DEFAULT_FIGURE,
    curve_json: Path | None = None,
    checkpoint_every: int = 0,
    quiet: bool = False,
) -> Any:
    """``snmm-swarm train``: train, then write the model, the curve figure and its JSON.

    With ``checkpoint_every`` > 0 the model is also saved to ``out`` every that many
    rollouts. Returns the trained model.

    Raises
    ------
    ValueError
        If the learn extra is missing, a minibatch exceeds a rollout, or the env refuses a
        setting.
    """
    require_learning_extra()
    batch = n_steps if batch_size is None else batch_size
    if batch > n_steps * n_agents:
        raise ValueError(
            f"--batch-size {batch} exceeds a rollout of --n-steps x --n-agents = "
            f"{n_steps * n_agents} agent-steps"
        )
    t0 = time.perf_counter()
    model, curve = train(
        forest,
        reference,
        n_agents,
        max_steps,
        timesteps,
        seed,
        n_steps,
        verbose=not quiet,
        batch_size=batch,
        n_epochs=n_epochs,
        learning_rate=learning_rate,
        gamma=gamma,
        checkpoint=out if checkpoint_every > 0 else None,
        checkpoint_every=max(checkpoint_every, 1),
    )
    save_model(model, out)
    write_figure(curve, figure)
    if curve_json is not None:
        write_curve(curve, curve_json)
    if not quiet:
        print(f"saved {out} and {figure} in {time.perf_counter() - t0:.1f} s")
        print(
            f"evaluate it: snmm-swarm evaluate --forest {forest} "
            f"--reference {reference} --policy {out}"
        )
    return model
