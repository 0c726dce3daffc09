"""A native stable-baselines3 ``VecEnv`` over swarm envs: one slot per agent, arrays end to end.

``SwarmVecEnv(envs)`` stacks one or more env copies (``ForestEnv`` or a subclass, e.g.
forest_v1; anything with ``n_agents``, ``possible_agents``, ``observation_space(agent)``,
``action_space(agent)``, ``reset_arrays`` and ``step_arrays``) into ``num_envs = Σ n_agents``
slots: copy j's agents occupy the slots ``offsets[j] .. offsets[j+1]-1`` in agent order, and
one shared network acts for all of them. Observations, actions, rewards and dones stay numpy
arrays; no per-agent dict is built on an ordinary step (each slot's info is an empty dict;
the step's info arrays are :attr:`SwarmVecEnv.step_info`).

When a copy's episode ends (success or the time limit; all its agents end together), the
step returns for every slot of that copy:

- ``done = True`` and the first observation of the copy's next episode (automatic reset,
  as stable-baselines3's ``DummyVecEnv`` does);
- ``infos[i]["terminal_observation"]``: the slot's last observation of the episode;
- ``infos[i]["TimeLimit.truncated"] = truncated and not terminated``, so stable-baselines3
  bootstraps the value of a time limit (``OnPolicyAlgorithm.collect_rollouts``);
- the episode's own info, not the reset's: ``tree_contacts``, ``agent_contacts``,
  ``path_length``, ``in_goal`` at the end of the episode, and ``is_success`` (the swarm
  terminated by success);
- ``infos[i]["episode"] = {"r", "l", "t"}``: the agent's return, the episode's length and
  the wall time since this VecEnv was built, rounded as stable-baselines3's ``Monitor``
  does, so ``model.ep_info_buffer`` works without ``VecMonitor`` (do not add one: it would
  count each agent-episode again).

Seeding follows stable-baselines3 2.x: ``seed(s)`` (which ``PPO(seed=s)`` calls) stores the
seeds for the next :meth:`~SwarmVecEnv.reset`, where copy j resets with ``s + j``; later
automatic resets pass no seed and continue each copy's ``np_random`` stream, so the same
seed gives the same rollout bit for bit. ``set_options`` likewise reaches the next reset.

:func:`make_vec_env` builds the copies of a registered env by id (``swarm_env.make``) and
stacks them: ``make_vec_env("forest_v1", n_envs=4, n_agents=20)``.

Importing this module needs stable-baselines3 (the ``learn`` extra); ``import swarm_env``
does not import it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import gymnasium
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from planners.validation import check_int

__all__ = ["SwarmVecEnv", "make_vec_env"]


class SwarmVecEnv(VecEnv):
    """stable-baselines3 ``VecEnv`` with one slot per agent over swarm env copies.

    Parameters
    ----------
    envs : sequence of env or of zero-argument callables returning one
        The copies, in slot order (a callable is called once, so each copy is its own
        object). All must share the observation and action spaces and the render mode.
    workers : int, default 0
        0 steps the copies here; ``W >= 1`` builds and steps them in ``W`` worker processes
        (:mod:`swarm_env.vec_workers`), for which ``envs`` must be picklable zero-argument
        callables. The rollout is the same bit for bit.

    Attributes
    ----------
    envs : list or None
        The copies (unwrapped); None when they live in workers.
    n_copies : int
        The env copies.
    offsets : ndarray, shape (n_copies + 1,), int
        Copy j holds the slots ``offsets[j]:offsets[j + 1]``.
    step_info : dict of str to ndarray, each shape (num_envs,)
        The last step's (or reset's) ``tree_contacts``, ``agent_contacts``,
        ``path_length``, ``in_goal`` per slot; for a copy that ended on that step, the
        episode's final values (its reset's are in ``reset_infos``).

    Raises
    ------
    ValueError
        On no copies, the same object given twice, or copies whose spaces or render modes
        differ.
    """

    def __init__(self, envs: Sequence[Any | Callable[[], Any]], *, workers: int = 0) -> None:
        from swarm_env.vec_workers import LocalCopies, WorkerCopies

        workers = check_int(workers, "workers", low=0)
        if not envs:
            raise ValueError("envs must hold at least one env copy; got none")
        if workers:
            if not all(callable(env) and not hasattr(env, "step_arrays") for env in envs):
                raise ValueError("workers > 0 needs envs as zero-argument callables (factories)")
            self._copies_backend: Any = WorkerCopies(envs, workers)
            self.envs = None
        else:
            made = [
                env() if callable(env) and not hasattr(env, "step_arrays") else env for env in envs
            ]
            made = [getattr(env, "unwrapped", env) for env in made]
            if len({id(env) for env in made}) != len(made):
                raise ValueError("envs must be distinct objects; the same env was given twice")
            for j, env in enumerate(made):
                if not hasattr(env, "step_arrays") or not hasattr(env, "reset_arrays"):
                    raise ValueError(
                        f"envs[{j}] ({type(env).__name__}) has no step_arrays/reset_arrays"
                    )
            self._copies_backend = LocalCopies(made)
            self.envs = made
        self.workers = workers
        described = self._copies_backend.describe()
        observation_space = described[0]["observation_space"]
        action_space = described[0]["action_space"]
        for j, d in enumerate(described[1:], start=1):
            if d["observation_space"] != observation_space:
                self._copies_backend.close()
                raise ValueError(
                    f"envs[{j}]'s observation space {d['observation_space']} differs "
                    f"from envs[0]'s {observation_space}"
                )
            if d["action_space"] != action_space:
                self._copies_backend.close()
                raise ValueError(
                    f"envs[{j}]'s action space {d['action_space']} differs from "
                    f"envs[0]'s {action_space}"
                )
        sizes = [d["n_agents"] for d in described]
        self.n_copies = len(described)
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self._copy_of_slot = np.repeat(np.arange(self.n_copies), sizes)
        n = int(self.offsets[-1])
        if len({d["render_mode"] for d in described}) > 1:
            self._copies_backend.close()
            raise ValueError("envs must share one render_mode")
        super().__init__(n, observation_space, action_space)
        self._obs = np.zeros((n, *observation_space.shape), dtype=observation_space.dtype)
        self._returns = np.zeros(n)
        self._lengths = np.zeros(self.n_copies, dtype=np.int64)
        self._actions: np.ndarray | None = None
        self._t_start = time.time()
        self.step_info: dict[str, np.ndarray] = {}

    # -- the VecEnv interface -----------------------------------------------------------

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Store seeds for the next :meth:`reset`: copy j resets with ``seed + j``.

        Returns the seed of each slot (its copy's). Without a seed one is drawn from fresh
        entropy (stable-baselines3 draws it from numpy's global generator).
        """
        if seed is None:
            seed = int(np.random.default_rng().integers(np.iinfo(np.uint32).max))
        self._seeds = [int(seed) + int(j) for j in self._copy_of_slot]
        return self._seeds

    def reset(self) -> VecEnvObs:
        """Reset every copy with the stored seeds and options (used once).

        Returns
        -------
        ndarray, shape (num_envs, obs_dim), float32
        """
        firsts = [int(self.offsets[j]) for j in range(self.n_copies)]
        results = self._copies_backend.reset(
            [self._seeds[f] for f in firsts], [self._options[f] or None for f in firsts]
        )
        infos = []
        for j, (obs, info) in enumerate(results):
            self._obs[self._slots(j)] = obs
            infos.append(info)
        self._returns[:] = 0.0
        self._lengths[:] = 0
        self.step_info = _concat(infos)
        self.reset_infos = _slot_dicts(self.step_info)
        self._reset_seeds()
        self._reset_options()
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions, shape (num_envs, 2), for :meth:`step_wait`."""
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step every copy; observations, rewards (float32), dones and infos per slot.

        Raises
        ------
        ValueError
            On a wrong number of rows or non-finite actions, before any copy steps.
        """
        actions = np.asarray(self._actions)
        if actions.shape[0] != self.num_envs:
            raise ValueError(
                f"actions must have one row per slot ({self.num_envs}); got shape {actions.shape}"
            )
        if actions.dtype.kind not in "iuf" or not np.isfinite(actions).all():
            # Checked here too so that no copy steps when another copy's actions are bad.
            raise ValueError("actions must be finite real numbers; got NaN, inf or non-numbers")
        n = self.num_envs
        rewards = np.empty(n, dtype=np.float32)
        dones = np.zeros(n, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(n)]
        step_infos = []
        results = self._copies_backend.step([actions[self._slots(j)] for j in range(self.n_copies)])
        for j, (obs, rew, terminated, truncated, info, reset) in enumerate(results):
            slots = self._slots(j)
            rewards[slots] = rew
            self._returns[slots] += rew
            self._lengths[j] += 1
            step_infos.append(info)
            if reset is not None:
                dones[slots] = True
                self._finish(j, obs, info, terminated, truncated, infos)
                obs, reset_info = reset
                self._store_reset_infos(j, reset_info)
            self._obs[slots] = obs
        self.step_info = _concat(step_infos)
        return self._obs.copy(), rewards, dones, infos

    def _finish(
        self,
        j: int,
        obs: np.ndarray,
        info: dict[str, np.ndarray],
        terminated: bool,
        truncated: bool,
        infos: list[dict[str, Any]],
    ) -> None:
        """Fill the done step's infos of copy j's slots with its episode's end."""
        first = int(self.offsets[j])
        length = int(self._lengths[j])
        elapsed = round(time.time() - self._t_start, 6)
        time_limit = bool(truncated and not terminated)
        columns = {key: value.tolist() for key, value in info.items()}
        returns = self._returns[self._slots(j)].tolist()
        for k in range(obs.shape[0]):
            slot_info = infos[first + k]
            slot_info["terminal_observation"] = obs[k]
            slot_info["TimeLimit.truncated"] = time_limit
            slot_info["is_success"] = bool(terminated)
            slot_info["episode"] = {"r": round(returns[k], 6), "l": length, "t": elapsed}
            for key, values in columns.items():
                slot_info[key] = values[k]
        self._returns[self._slots(j)] = 0.0
        self._lengths[j] = 0

    def _store_reset_infos(self, j: int, info: dict[str, np.ndarray]) -> None:
        first = int(self.offsets[j])
        for k, slot_info in enumerate(_slot_dicts(info)):
            self.reset_infos[first + k] = slot_info

    def close(self) -> None:
        """Close every copy (and stop the workers)."""
        self._copies_backend.close()

    # -- attributes and methods: slots map to their copies --------------------------------

    def _slots(self, j: int) -> slice:
        return slice(int(self.offsets[j]), int(self.offsets[j + 1]))

    def _copies(self, indices: VecEnvIndices) -> list[int]:
        """The copies of the slots, one per slot, in slot order."""
        return [int(self._copy_of_slot[i]) for i in self._get_indices(indices)]

    def _distinct_copies(self, indices: VecEnvIndices) -> list[int]:
        return list(dict.fromkeys(self._copies(indices)))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of each slot's copy, one entry per slot."""
        values = {
            j: self._copies_backend.call(j, "get", attr_name, (), {})
            for j in self._distinct_copies(indices)
        }
        return [values[j] for j in self._copies(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set the attribute once on each copy that holds one of the slots."""
        for j in self._distinct_copies(indices):
            self._copies_backend.call(j, "set", attr_name, (value,), {})

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        """Call the method once per copy holding one of the slots; its result for each slot."""
        results = {
            j: self._copies_backend.call(j, "method", method_name, method_args, method_kwargs)
            for j in self._distinct_copies(indices)
        }
        return [results[j] for j in self._copies(indices)]

    def env_is_wrapped(
        self, wrapper_class: type[gymnasium.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """False for every slot: the copies are PettingZoo envs, never gymnasium wrappers."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One frame per copy (not per slot: a copy's slots share its picture)."""
        if self.render_mode != "rgb_array":
            return [None for _ in range(self.n_copies)]
        return [
            self._copies_backend.call(j, "method", "render", (), {}) for j in range(self.n_copies)
        ]


def make_vec_env(env_id: str, n_envs: int = 1, *, workers: int = 0, **config: Any) -> SwarmVecEnv:
    """``n_envs`` copies of ``swarm_env.make(env_id, **config)`` as one :class:`SwarmVecEnv`.

    Not yet seeded: ``vec.seed(s)`` (as ``PPO(seed=s)`` calls it) makes copy j reset with
    ``s + j``. For SB3: ``PPO("MlpPolicy", make_vec_env("forest_v0", 2, n_agents=20))``.

    ``workers=W`` (>= 1) steps the copies in ``W`` worker processes
    (:mod:`swarm_env.vec_workers`; the same rollout bit for bit); 0, the default, steps them
    in this process. The arguments are checked here, by building the first copy, before any
    worker starts.

    Raises
    ------
    ValueError
        For an unknown env id (naming the registered ones), ``n_envs < 1``, ``workers < 0``,
        or an argument the env refuses.
    """
    from functools import partial

    from swarm_env.registry import env_spec

    check_int(n_envs, "n_envs", low=1)
    check_int(workers, "workers", low=0)
    spec = env_spec(env_id)
    if not workers:
        return SwarmVecEnv([spec.make(**config) for _ in range(n_envs)])
    spec.make(**config).close()  # refused arguments are refused here, in one line
    return SwarmVecEnv([partial(spec.make, **config) for _ in range(n_envs)], workers=workers)


def _concat(infos: Iterable[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    infos = list(infos)
    return {key: np.concatenate([info[key] for info in infos]) for key in infos[0]}


def _slot_dicts(info: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    columns = {key: value.tolist() for key, value in info.items()}
    n = len(next(iter(columns.values()))) if columns else 0
    return [{key: values[k] for key, values in columns.items()} for k in range(n)]
