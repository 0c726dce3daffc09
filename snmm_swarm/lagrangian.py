"""Constrained training: PPO with a Lagrange multiplier on the env's cost signal (PPO-Lagrangian).

The env reports a cost per agent and control period, ``info["cost"]`` (this step's contacts,
Safety-Gymnasium's convention). The constrained problem is

    max_π  J_r(π)   subject to   J_c(π) <= d,

with J_c the expected episode cost of one agent and d the cost limit (``--cost-limit``). Its
Lagrangian relaxation ``min_{λ>=0} max_π J_r(π) - λ (J_c(π) - d)`` is solved by alternating:

- the policy step: PPO on the shaped reward ``r' = (r - λ c) / (1 + λ)`` (dividing by
  ``1 + λ`` keeps the reward's scale, as the combined advantage ``(A_r - λ A_c) / (1 + λ)``
  of Ray, Achiam and Amodei's PPO-Lagrangian does; with one critic on ``r'`` the advantage
  is that combination's);
- the multiplier step after every rollout: gradient ascent on λ with the mean episode cost
  of the episodes that ended in it, ``λ <- max(0, λ + lr (J_c - d))`` (OmniSafe's
  ``Lagrange`` with its loss ``-λ (J_c - d)`` and plain SGD), held at ``upper`` at most.

stable-baselines3 has no cost critic, and no well-kept safe-RL library drives a 300-agent
shared-policy PettingZoo env as it is (OmniSafe and Safety-Gymnasium's agents expect one
Gymnasium env of one agent), so this is written here, on SB3's PPO: a ``VecEnvWrapper`` that
shapes the reward and keeps each slot's episode cost, and a callback that steps λ.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper

from planners.validation import check_float

__all__ = ["LagrangeCallback", "LagrangeMultiplier", "LagrangianReward"]


@dataclass
class LagrangeMultiplier:
    """λ >= 0 and its update from the measured episode cost.

    Parameters
    ----------
    cost_limit : float, >= 0
        d: the expected episode cost of one agent the policy may spend.
    lr : float, > 0
        The multiplier's step size (per unit of cost above the limit).
    value : float, >= 0
        λ now (its initial value).
    upper : float, > 0
        λ is held at this value at most (a cost far above the limit cannot make the reward
        vanish).
    """

    cost_limit: float
    lr: float = 0.05
    value: float = 0.0
    upper: float = 100.0

    def __post_init__(self) -> None:
        self.cost_limit = check_float(self.cost_limit, "cost_limit", low=0.0)
        self.lr = check_float(self.lr, "lr", low=0.0, low_open=True)
        self.value = check_float(self.value, "value", low=0.0)
        self.upper = check_float(self.upper, "upper", low=0.0, low_open=True)

    def update(self, episode_cost: float) -> float:
        """One ascent step with the mean episode cost J_c; returns the new λ.

        ``λ <- min(upper, max(0, λ + lr (J_c - d)))``.
        """
        cost = check_float(episode_cost, "episode_cost", low=0.0)
        self.value = min(self.upper, max(0.0, self.value + self.lr * (cost - self.cost_limit)))
        return self.value


class LagrangianReward(VecEnvWrapper):
    """A VecEnv whose rewards are ``(r - λ c) / (1 + λ)``, with each slot's episode cost kept.

    Parameters
    ----------
    venv : VecEnv
        Each step's cost per slot is read from ``infos[i]["cost"]`` where the infos carry it,
        else from ``venv.step_info["cost"]`` (:class:`swarm_env.vec_env.SwarmVecEnv`).
    multiplier : LagrangeMultiplier

    Attributes
    ----------
    finished_costs : list of float
        Episode costs of the slots whose episodes ended since :meth:`take_finished`.
    """

    def __init__(self, venv: Any, multiplier: LagrangeMultiplier) -> None:
        super().__init__(venv)
        if not isinstance(multiplier, LagrangeMultiplier):
            raise ValueError(f"multiplier must be a LagrangeMultiplier; got {multiplier!r:.200}")
        self.multiplier = multiplier
        self._episode_cost = np.zeros(self.num_envs)
        self.finished_costs: list[float] = []

    def reset(self) -> Any:
        """Reset the wrapped VecEnv; every slot's running episode cost starts at 0."""
        self._episode_cost[:] = 0.0
        return self.venv.reset()

    def _costs(self, infos: list[dict[str, Any]]) -> np.ndarray:
        if infos and all("cost" in info for info in infos):
            cost = np.array([info["cost"] for info in infos], dtype=np.float64)
        else:
            step_info = getattr(self.venv, "step_info", None) or {}
            if "cost" not in step_info:
                raise ValueError(
                    "the env reports no cost: info['cost'] is missing (a forest env reports "
                    "this step's contacts there)"
                )
            cost = np.asarray(step_info["cost"], dtype=np.float64)
        if cost.shape != (self.num_envs,) or not np.isfinite(cost).all():
            raise ValueError(f"cost must be finite with one value per slot; got {cost!r:.200}")
        return cost

    def step_wait(self) -> Any:
        """The wrapped step with shaped rewards; ended episodes' costs are collected."""
        obs, rewards, dones, infos = self.venv.step_wait()
        cost = self._costs(infos)
        self._episode_cost += cost
        lam = self.multiplier.value
        shaped = ((np.asarray(rewards, dtype=np.float64) - lam * cost) / (1.0 + lam)).astype(
            np.float32
        )
        for i in np.flatnonzero(dones):
            infos[i]["episode_cost"] = float(self._episode_cost[i])
            self.finished_costs.append(float(self._episode_cost[i]))
            self._episode_cost[i] = 0.0
        return obs, shaped, dones, infos

    def take_finished(self) -> list[float]:
        """The episode costs collected since the last call (and forget them)."""
        finished, self.finished_costs = self.finished_costs, []
        return finished


class LagrangeCallback(BaseCallback):
    """Steps λ after every rollout from the episodes that ended in it; logs λ and J_c.

    Parameters
    ----------
    wrapper : LagrangianReward
        The VecEnv the model trains on (or one it wraps).
    """

    def __init__(self, wrapper: LagrangianReward, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.wrapper = wrapper
        self.history: list[tuple[int, float, float]] = []  # (num_timesteps, J_c, λ)

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        costs = self.wrapper.take_finished()
        if not costs:  # no episode ended in this rollout: λ waits for a measurement
            return
        mean_cost = float(np.mean(costs))
        lam = self.wrapper.multiplier.update(mean_cost)
        self.history.append((int(self.num_timesteps), mean_cost, lam))
        self.logger.record("lagrangian/episode_cost", mean_cost)
        self.logger.record("lagrangian/lambda", lam)
