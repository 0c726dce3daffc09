"""A policy trained with RLlib, loaded from its checkpoint directory, acting for every agent.

``snmm-swarm train --engine rllib`` writes an RLlib ``Algorithm`` checkpoint (a directory:
``rllib_checkpoint.json``, ``learner_group/learner/rl_module/<module id>/``, ...) with
:data:`MARKER` beside RLlib's files: the module id of the shared policy, the algorithm and
how actions were post-processed. :func:`load_rllib_policy` rebuilds only the RLModule
(``RLModule.from_checkpoint``: no Ray cluster, no env runners) and wraps it in
:class:`RLlibPolicy`, which has the batched interface of :class:`agents.SB3Policy`: the live
agents' observations stacked into one (n_agents, obs_dim) batch, one ``forward_inference``,
one action of shape (2,) per agent.

The action is what RLlib's own evaluation (``explore=False``) sends to the env: the
deterministic action of the module's inference distribution (a diagonal Gaussian's mean),
then RLlib's ``unsquash_action`` (from [-1, 1] to the action box, clipped) when the run
normalised actions (RLlib's default), or its ``clip_action`` when it clipped them.

A checkpoint without :data:`MARKER` (written by another RLlib script) loads too when it
holds exactly one module, with RLlib's default action post-processing. Needs the
``distributed`` extra (``pip install 'snmm-swarm[distributed]'``).

RLlib's checkpoint is pickles (``class_and_ctor_args.pkl`` and the module state): loading one
runs any code hidden in it, so :func:`load_rllib_policy` refuses it, before reading anything
but the JSON files, unless the caller passes ``trust_pickle=True`` (``--trust-pickle``). The
directory is resolved to an absolute path first: RLlib reads it through pyarrow's file
system, which takes a relative path for a URI without a scheme (``ArrowInvalid``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from agents._observations import live_agents
from agents.policy_file import check_spaces, untrusted
from agents.reasons import exception_reason

__all__ = [
    "MARKER",
    "MARKER_FORMAT",
    "MODULE_ID",
    "RLlibPolicy",
    "is_rllib_checkpoint",
    "load_rllib_policy",
    "module_path",
    "read_marker",
]

#: The file ``snmm-swarm train --engine rllib`` writes into each checkpoint directory.
MARKER = "snmm_swarm.json"
#: Its ``format`` field.
MARKER_FORMAT = "snmm-swarm-rllib-checkpoint"
#: The id of the one policy every agent maps to.
MODULE_ID = "shared"
_RLLIB_FILE = "rllib_checkpoint.json"


def is_rllib_checkpoint(path: str | Path) -> bool:
    """Whether ``path`` is a directory RLlib wrote a checkpoint into."""
    return Path(path).is_dir() and (Path(path) / _RLLIB_FILE).is_file()


def read_marker(path: str | Path) -> dict[str, Any]:
    """The :data:`MARKER` document of a checkpoint directory ({} if there is none).

    Raises
    ------
    ValueError
        If the marker exists but is not this package's JSON object.
    """
    file = Path(path) / MARKER
    if not file.is_file():
        return {}
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(f"RLlib checkpoint {str(path)!r}: unreadable {MARKER} ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != MARKER_FORMAT:
        raise ValueError(f"RLlib checkpoint {str(path)!r}: {MARKER} is not {MARKER_FORMAT!r}")
    return data


def module_path(path: str | Path, module_id: str | None = None) -> Path:
    """The directory of the shared policy's RLModule inside an Algorithm checkpoint.

    ``learner_group/learner/rl_module/<module_id>`` (RLlib's component names); with
    ``module_id`` None, the only module there.

    Raises
    ------
    ValueError
        If there is no such module, or several and none named.
    """
    from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_LEARNER_GROUP, COMPONENT_RL_MODULE

    modules = Path(path) / COMPONENT_LEARNER_GROUP / COMPONENT_LEARNER / COMPONENT_RL_MODULE
    found = sorted(p.name for p in modules.iterdir() if p.is_dir()) if modules.is_dir() else []
    if module_id is None:
        if len(found) != 1:
            raise ValueError(
                f"RLlib checkpoint {str(path)!r} holds {len(found)} policy modules {found}; "
                "a shared policy is one module"
            )
        module_id = found[0]
    if module_id not in found:
        raise ValueError(
            f"RLlib checkpoint {str(path)!r} has no policy module {module_id!r} (found {found})"
        )
    return modules / module_id


class RLlibPolicy:
    """An RLlib RLModule acting for every agent with one batched ``forward_inference``.

    Parameters
    ----------
    module : ray.rllib.core.rl_module.RLModule
        A torch RLModule whose spaces fit the env's per-agent spaces.
    action_space : gymnasium.spaces.Box
        The env's per-agent action space (the bounds actions are mapped to).
    normalize_actions, clip_actions : bool
        RLlib's settings of the run (see the module docstring); normalising wins.
    """

    def __init__(
        self,
        module: Any,
        action_space: Any,
        *,
        normalize_actions: bool = True,
        clip_actions: bool = False,
    ) -> None:
        self.module = module
        self.action_space = action_space
        self.normalize_actions = bool(normalize_actions)
        self.clip_actions = bool(clip_actions)
        self._dist = module.get_inference_action_dist_cls()

    def __call__(self, observations: dict[str, Any]) -> dict[str, np.ndarray]:
        """One action of shape (2,) float32 per agent in ``observations``."""
        import torch
        from ray.rllib.core.columns import Columns
        from ray.rllib.utils.spaces.space_utils import clip_action, unsquash_action

        agents = live_agents(observations)
        if not agents:
            return {}
        batch = np.stack([np.asarray(observations[a], dtype=np.float32) for a in agents])
        with torch.no_grad():
            out = self.module.forward_inference({Columns.OBS: torch.from_numpy(batch)})
            dist = self._dist.from_logits(out[Columns.ACTION_DIST_INPUTS])
            actions = dist.to_deterministic().sample().numpy()
        if self.normalize_actions:
            actions = unsquash_action(actions, self.action_space)
        elif self.clip_actions:
            actions = clip_action(actions, self.action_space)
        actions = np.asarray(actions, dtype=np.float32).reshape(len(agents), -1)
        return dict(zip(agents, actions, strict=True))


def load_rllib_policy(
    path: str | Path, env: Any, algorithm: str | None = None, *, trust_pickle: bool = False
) -> RLlibPolicy:
    """Load the shared policy of an RLlib checkpoint directory for ``env``.

    Parameters
    ----------
    path : str or Path
        A directory written by ``snmm-swarm train --engine rllib`` (or any RLlib Algorithm
        checkpoint with one module).
    env : ParallelEnv
        The environment it will act in; its per-agent spaces must match the module's.
    algorithm : str, optional
        The algorithm the checkpoint must hold (its marker's, ``ppo``); None: any.
    trust_pickle : bool, default False
        The user trusts the checkpoint's maker (RLlib unpickles it); without it, a refusal.

    Returns
    -------
    RLlibPolicy

    Raises
    ------
    ValueError
        If ``path`` is no RLlib checkpoint, ``trust_pickle`` is not given, Ray is not
        installed, the module cannot be rebuilt, it is of another algorithm, or its spaces do
        not fit the env's.
    """
    path = Path(path)
    where = f"RLlib checkpoint {str(path)!r}"
    if not is_rllib_checkpoint(path):
        raise ValueError(
            f"policy {str(path)!r} is a directory but not an RLlib checkpoint (no {_RLLIB_FILE})"
        )
    if not trust_pickle:
        raise untrusted(path, "an RLlib checkpoint")
    try:
        from ray.rllib.core.rl_module.rl_module import RLModule
    except ImportError as exc:
        raise ValueError(
            f"loading {where} needs ray[rllib] ({exc}): pip install 'snmm-swarm[distributed]'"
        ) from None
    marker = read_marker(path)
    kind = str(marker.get("algorithm", "ppo"))
    if algorithm is not None and kind != algorithm:
        raise ValueError(f"{where} holds an RLlib {kind.upper()} policy, not {algorithm.upper()}")
    trained_on = (marker.get("env_settings") or {}).get("env")
    acting_in = env.metadata.get("name")
    if isinstance(trained_on, str) and trained_on != acting_in:
        raise ValueError(f"{where} was trained on {trained_on} and cannot act in {acting_in}")
    directory = module_path(path.resolve(), marker.get("module_id"))  # absolute: see above
    try:
        module = RLModule.from_checkpoint(directory)
    except Exception as exc:  # RLlib raises many kinds on a damaged or foreign checkpoint
        reason = exception_reason(exc)
        raise ValueError(f"{where} could not be loaded: {type(exc).__name__}: {reason}") from None
    module.eval()
    check_spaces(module.observation_space, module.action_space, env, where)
    return RLlibPolicy(
        module,
        env.action_space(env.possible_agents[0]),
        normalize_actions=bool(marker.get("normalize_actions", True)),
        clip_actions=bool(marker.get("clip_actions", False)),
    )
