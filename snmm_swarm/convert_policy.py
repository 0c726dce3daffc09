"""``snmm-swarm convert-policy --trust-pickle IN OUT``: a stable-baselines3 zip to a policy file.

Usage::

    snmm-swarm convert-policy --trust-pickle IN.zip OUT.zip [--env forest_v1]

A stable-baselines3 zip (``model.save``) keeps its settings and spaces as pickles, and
unpickling runs any code its maker hid there; this command reads it once, with the user's
consent (``--trust-pickle``; without it, a one-line refusal and nothing read), and writes
the package's policy file (:mod:`agents.policy_file`: weights in safetensors and a JSON
manifest), which loads anywhere with no unpickling at all. A ``IN.vecnormalize.pkl`` beside
the zip (``VecNormalize`` statistics, a pickle too) goes into the manifest as numbers. PPO and
A2C MlpPolicies (Box spaces, tanh/ReLU/ELU/LeakyReLU) convert; other algorithms (SAC, TD3,
DQN: other policy classes) and RLlib checkpoints (RLlib's own modules) do not, and say so.
``--env ID`` records the env it was trained on (a foreign zip names none), so that loading it
elsewhere is refused in one line; without it only the observation length is checked. The
output is written atomically (:func:`snmm_swarm.output.write_atomic`).
"""

from __future__ import annotations

import argparse
import os
import pickle
from pathlib import Path
from typing import Any

from agents.reasons import exception_reason
from snmm_swarm.arguments import output_file
from snmm_swarm.arguments import path as input_path
from snmm_swarm.options import add_trust_pickle

__all__ = ["add_arguments", "command", "convert_policy", "run"]


def _normalizer(path: Path) -> Any:
    """The trusted ``VecNormalize`` pickle beside ``path``, or None; damaged: one line."""
    from stable_baselines3.common.vec_env import VecNormalize

    from snmm_swarm.checkpoints import normalization_path

    stats = normalization_path(path)
    if not stats.is_file():
        return None
    what = f"normalisation file {str(stats)!r}"
    try:
        with stats.open("rb") as f:
            normalizer = pickle.load(f)  # the user passed --trust-pickle
    except Exception as exc:  # a pickle fails in many ways: EOFError, UnpicklingError, ...
        reason = exception_reason(exc, empty="empty or truncated")
        raise ValueError(f"{what} cannot be read ({type(exc).__name__}: {reason})") from None
    if not isinstance(normalizer, VecNormalize):
        raise ValueError(f"{what} holds a {type(normalizer).__name__}, not VecNormalize")
    return normalizer


def convert_policy(
    source: str | os.PathLike,
    out: str | os.PathLike,
    *,
    trust_pickle: bool = False,
    env_id: str | None = None,
    env_config: dict[str, Any] | None = None,
    command: list[str] | None = None,
) -> Path:
    """Convert a stable-baselines3 PPO/A2C zip (and its statistics) into a policy file.

    Parameters
    ----------
    source : str or PathLike
        The zip (``model.save``); ``SOURCE.vecnormalize.pkl`` beside it is read too.
    out : str or PathLike
        The policy file to write.
    trust_pickle : bool
        Required: reading ``source`` unpickles it.
    env_id : str, optional
        The registered env it was trained on (``swarm_env.registered_envs()``).
    env_config, command : optional
        Recorded in the manifest (the env's keyword arguments; the training argv).

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    ValueError
        In one line: no ``trust_pickle``, ``source`` missing or not a PPO/A2C zip, already a
        policy file, an RLlib checkpoint, an unknown ``env_id``, a damaged statistics file.
    """
    from agents.loading import sb3_kind
    from agents.policy_file import is_policy_file, policy_file_bytes
    from agents.policy_model import manifest_from_model, model_tensors
    from agents.rllib_policy import is_rllib_checkpoint
    from snmm_swarm.output import check_output_file, write_atomic

    source, out = Path(source), Path(out)
    if str(source) in ("", "."):
        raise ValueError(f"convert-policy: {str(source)!r} is not a file name")
    check_output_file(out)
    if is_rllib_checkpoint(source):
        raise ValueError(
            f"{str(source)!r} is an RLlib checkpoint: its network is RLlib's module, which a "
            "policy file does not hold; load it with --trust-pickle instead"
        )
    if source.is_dir():
        raise ValueError(f"{str(source)!r} is a directory, not a stable-baselines3 zip")
    if not source.is_file():
        raise ValueError(f"{str(source)!r} does not exist")
    if is_policy_file(source):
        raise ValueError(f"{str(source)!r} is already a policy file: nothing to convert")
    if env_id is not None:
        from swarm_env import registered_envs

        if env_id not in registered_envs():
            raise ValueError(f"unknown env {env_id!r}: use one of {list(registered_envs())}")
    if not trust_pickle:
        raise ValueError(
            f"converting {str(source)!r} unpickles it, which runs any code its maker hid in "
            "it: pass --trust-pickle (trust_pickle=True) if you trust who made it"
        )
    kind = sb3_kind(source, trust_pickle=True)
    if kind not in ("ppo", "a2c"):
        raise ValueError(
            f"{str(source)!r} holds a stable-baselines3 {kind.upper()} model; a policy file "
            "holds PPO and A2C policies only"
        )
    import stable_baselines3

    try:
        model = getattr(stable_baselines3, kind.upper()).load(source, device="cpu")
    except Exception as exc:  # SB3 raises many kinds on a foreign or damaged file
        reason = exception_reason(exc)
        raise ValueError(f"{str(source)!r} could not be loaded: {reason}") from None
    manifest = manifest_from_model(
        model, _normalizer(source), env_id=env_id, env_config=env_config, command=command
    )
    data = policy_file_bytes(manifest, model_tensors(model))
    return write_atomic(out, lambda tmp: tmp.write_bytes(data))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``snmm-swarm convert-policy``."""
    parser.add_argument(
        "source", metavar="IN", type=input_path, help="a stable-baselines3 PPO/A2C zip"
    )
    parser.add_argument(
        "out", metavar="OUT", type=output_file, help="the policy file to write (checked first)"
    )
    add_trust_pickle(parser)  # required: reading IN unpickles it
    parser.add_argument(
        "--env", dest="env_id", metavar="ID", help="the env id it was trained on (recorded)"
    )


def command(
    *,
    source: str,
    out: str,
    trust_pickle: bool = False,
    env_id: str | None = None,
) -> Path:
    """``snmm-swarm convert-policy``: convert, then print where the policy file went."""
    path = convert_policy(source, out, trust_pickle=trust_pickle, env_id=env_id)
    print(f"wrote {path} (a policy file: safe to share, loads with no unpickling)")
    return path


def run(args: argparse.Namespace) -> Path:
    """Run the command from parsed arguments (:func:`add_arguments`)."""
    return command(
        source=args.source, out=args.out, trust_pickle=args.trust_pickle, env_id=args.env_id
    )
