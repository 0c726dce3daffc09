"""What a user watches while PPO trains: a progress bar, a JSON-lines log, checkpoints.

:class:`TrainingMonitor` is the stable-baselines3 callback of ``snmm-swarm train``. Per
agent-step it advances a tqdm bar (stderr) and counts finished agent-episodes; at the end of
every rollout it appends one JSON line to the training log and flushes it; every
``checkpoint_every`` rollouts, once PPO has updated on them, it saves a checkpoint
atomically (:func:`snmm_swarm.checkpoints.save_checkpoint`). :func:`stop_on_sigint` turns
the first Ctrl-C into a request the callback answers by stopping training after the current
step.

One log line (one rollout)::

    {"rollout": 3, "agent_steps": 7680, "episodes": 40, "mean_return": 1.93,
     "success_rate": 0.25, "fps": 5120.4, "wall_time": 1.5}

``agent_steps`` is stable-baselines3's ``num_timesteps`` (agent-steps since the run began,
resumes included); ``episodes`` the agent-episodes that ended in this rollout;
``mean_return`` their mean return and ``success_rate`` the fraction of them that ended by
the swarm reaching the goal rather than by the time limit (both null when none ended);
``fps`` agent-steps per second since the previous line (updates included); ``wall_time``
seconds since the run began, resumes included.
"""

from __future__ import annotations

import contextlib
import json
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from stable_baselines3.common.callbacks import BaseCallback

from snmm_swarm.checkpoints import save_checkpoint

__all__ = ["TrainingMonitor", "stop_on_sigint"]


class _Stop:
    """A flag the SIGINT handler sets and the callback reads."""

    requested = False


@contextlib.contextmanager
def stop_on_sigint(announce: bool = True) -> Iterator[type[_Stop]]:
    """Within the block, the first SIGINT sets ``flag.requested``; a second one interrupts.

    Yields the flag class. The previous handler is restored on exit.
    """
    _Stop.requested = False

    def handler(signum: int, frame: Any) -> None:
        if _Stop.requested:
            raise KeyboardInterrupt
        _Stop.requested = True
        if announce:
            print(
                "\ninterrupted: saving a final checkpoint (Ctrl-C again to quit without it)",
                flush=True,
            )

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield _Stop
    finally:
        signal.signal(signal.SIGINT, previous)


class TrainingMonitor(BaseCallback):
    """Progress bar, training log, learning curve and periodic checkpoints.

    Parameters
    ----------
    total_timesteps : int
        The run's total agent-steps (the bar's end).
    log : IO[str]
        The open training log; one JSON line per rollout is written and flushed.
    curve : list of (int, float, float)
        ``(agent_steps, mean_return, wall_time)`` per rollout in which an episode ended;
        appended to in place (a resumed run passes the curve so far).
    checkpoint : Path, optional
        Saved every ``checkpoint_every`` rollouts (after PPO's update on them).
    checkpoint_every : int
        Rollouts between checkpoints (0: none from here).
    normalizer : VecNormalize, optional
        Saved with each checkpoint.
    progress : bool
        Whether to draw the tqdm bar.
    wall_offset : float
        Wall time of the run before this process (a resume), seconds.
    stop : object with a ``requested`` bool, optional
        When set, training stops after the current step.
    on_checkpoint : callable, optional
        Called with the path after every checkpoint (the curve beside it).
    first_rollout : int
        Rollouts logged before this process (a resume): the log's numbering continues.
    manifest : dict, optional
        The run's env id, env settings and command, recorded in every checkpoint
        (:func:`snmm_swarm.checkpoints.training_manifest`).
    """

    def __init__(
        self,
        *,
        total_timesteps: int,
        log: IO[str],
        curve: list[tuple[int, float, float]],
        checkpoint: Path | None = None,
        checkpoint_every: int = 0,
        normalizer: Any = None,
        progress: bool = True,
        wall_offset: float = 0.0,
        stop: Any = None,
        on_checkpoint: Any = None,
        first_rollout: int = 0,
        manifest: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(verbose=0)
        self.total_timesteps = total_timesteps
        self.log = log
        self.curve = curve
        self.checkpoint = checkpoint
        self.checkpoint_every = checkpoint_every
        self.normalizer = normalizer
        self.progress = progress
        self.wall_offset = wall_offset
        self.stop = stop
        self.on_checkpoint = on_checkpoint
        self.rollouts = 0
        self.first_rollout = first_rollout
        self.manifest = manifest
        self.interrupted = False
        self._bar: Any = None
        self._returns: list[float] = []
        self._successes = 0

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        self._t0 = time.perf_counter()
        self._last = (self._t0, int(self.num_timesteps))
        self._bar = tqdm(
            total=self.total_timesteps,
            initial=int(self.num_timesteps),
            unit="agent-step",
            unit_scale=True,
            disable=not self.progress,
            dynamic_ncols=True,
        )

    def wall_time(self) -> float:
        """Seconds since the run began (resumes included)."""
        return self.wall_offset + time.perf_counter() - self._t0

    def _on_rollout_start(self) -> None:
        # Called before each rollout: after the first, PPO has just updated on the previous
        # one, so a checkpoint here holds every agent-step num_timesteps counts.
        if (
            self.rollouts > 0
            and self.checkpoint is not None
            and self.checkpoint_every > 0
            and self.rollouts % self.checkpoint_every == 0
        ):
            self.save()

    def save(self) -> None:
        """Write the checkpoint (and the statistics, and the curve through the hook) now."""
        if self.checkpoint is None:
            return
        save_checkpoint(self.model, self.checkpoint, self.normalizer, manifest=self.manifest)
        if self.on_checkpoint is not None:
            self.on_checkpoint(self.checkpoint)

    def _on_step(self) -> bool:
        dones = self.locals["dones"]
        if dones.any():
            for info, done in zip(self.locals["infos"], dones, strict=True):
                if done and "episode" in info:
                    self._returns.append(float(info["episode"]["r"]))
                    self._successes += not info.get("TimeLimit.truncated", False)
        self._bar.update(self.training_env.num_envs)
        if self.stop is not None and self.stop.requested:
            self.interrupted = True
            return False
        return True

    def _on_rollout_end(self) -> None:
        self.rollouts += 1
        now, steps = time.perf_counter(), int(self.num_timesteps)
        wall = self.wall_time()
        n = len(self._returns)
        mean = sum(self._returns) / n if n else None
        row = {
            "rollout": self.first_rollout + self.rollouts,
            "agent_steps": steps,
            "episodes": n,
            "mean_return": mean,
            "success_rate": self._successes / n if n else None,
            "fps": round((steps - self._last[1]) / max(now - self._last[0], 1e-9), 1),
            "wall_time": round(wall, 3),
        }
        self._last = (now, steps)
        self.log.write(json.dumps(row) + "\n")
        self.log.flush()
        if mean is not None:
            self.curve.append((steps, mean, wall))
            self.logger.record("rollout/agent_episode_return", mean)
            self.logger.record("rollout/success_rate", row["success_rate"])
            if self._bar is not None:
                self._bar.set_postfix(ret=f"{mean:.2f}", success=f"{row['success_rate']:.2f}")
        self._returns, self._successes = [], 0

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()
