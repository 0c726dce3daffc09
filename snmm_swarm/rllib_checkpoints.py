"""RLlib checkpoints: directories written atomically, and the path checked before a run.

An RLlib ``Algorithm`` checkpoint is a directory (``algo.save_to_path``). A run saves each
checkpoint into a new directory beside the target and then swaps it in
(:func:`replace_directory`), so a kill leaves either the previous checkpoint or the new one
under the target's name. :func:`check_checkpoint_target` refuses, before any work, a target
that is a file or a directory holding something other than an RLlib checkpoint (it would be
replaced). The directory also gets :data:`agents.rllib_policy.MARKER`, which
``agents.load_policy`` reads.
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import tempfile
import uuid
from pathlib import Path
from typing import Any

__all__ = ["check_checkpoint_target", "replace_directory", "save_rllib_checkpoint"]

_RENAME_EXCHANGE = 2  # renameat2 flag: swap two paths atomically (Linux >= 3.15)
_AT_FDCWD = -100


def check_checkpoint_target(path: str | os.PathLike) -> Path:
    """A path a checkpoint directory can be written to (and replaced at), checked up front.

    It must not exist, or be a directory RLlib wrote a checkpoint into (it is replaced), or
    an empty directory; its parent must be a writable directory or creatable.

    Raises
    ------
    ValueError
        Naming the path and what is wrong with it.
    """
    from agents.rllib_policy import is_rllib_checkpoint
    from snmm_swarm.output import check_output_dir

    path = Path(path)
    if str(path) in ("", "."):
        raise ValueError(f"{str(path)!r} is not a checkpoint directory name")
    if path.exists():
        if not path.is_dir():
            raise ValueError(f"{str(path)!r} is a file, not an RLlib checkpoint directory")
        if any(path.iterdir()) and not is_rllib_checkpoint(path):
            raise ValueError(
                f"{str(path)!r} is a directory that holds no RLlib checkpoint; it would be "
                "replaced: choose a new path"
            )
    check_output_dir(path.parent)
    return path


def _fsync_tree(directory: Path, files: bool = True) -> None:
    """Flush the files and directories under ``directory`` to disk (only itself: ``files=False``).

    The directories too, so the names of new files and renames reach the disk.
    """
    walk = os.walk(directory) if files else [(str(directory), [], [])]
    for root, _, names in walk:
        for name in [*names, ""]:
            fd = os.open(os.path.join(root, name) if name else root, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux's ``renameat2(RENAME_EXCHANGE)``); False if unsupported."""
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p]
    renameat2.restype = ctypes.c_int
    return renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0


def replace_directory(path: str | os.PathLike, fill: Any, *, exchange: bool = True) -> Path:
    """Write a directory atomically: ``fill(tmp)`` fills a new directory that replaces ``path``.

    The new directory lies beside ``path`` (same file system), is fsynced, then takes its
    place: where the kernel and file system allow it by one atomic swap
    (``renameat2(RENAME_EXCHANGE)``), else by two renames (``path`` aside, the new one in)
    between which a kill leaves the previous checkpoint as ``.NAME.old-*`` beside. The old
    directory is removed afterwards. If ``fill`` fails, ``path`` is untouched.

    Parameters
    ----------
    path : str or PathLike
        The target directory (it may not exist yet).
    fill : callable
        Called with the new directory's path; writes everything there.
    exchange : bool
        Try the atomic swap first (False: the two renames; for tests).

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".new"))
    try:
        fill(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp made it 0o700
        _fsync_tree(tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if not path.exists():
        os.rename(tmp, path)
    elif exchange and _exchange(tmp, path):
        shutil.rmtree(tmp, ignore_errors=True)  # tmp now holds the previous checkpoint
    else:
        old = path.parent / f".{path.name}.old-{uuid.uuid4().hex[:8]}"
        os.rename(path, old)
        os.rename(tmp, path)
        shutil.rmtree(old, ignore_errors=True)
    _fsync_tree(path.parent, files=False)  # the renames themselves
    return path


def save_rllib_checkpoint(algo: Any, path: str | os.PathLike, marker: dict[str, Any]) -> Path:
    """``algo.save_to_path`` and the marker into ``path`` atomically (:func:`replace_directory`)."""
    from agents.rllib_policy import MARKER

    def fill(tmp: Path) -> None:
        algo.save_to_path(str(tmp.resolve()))
        (tmp / MARKER).write_text(json.dumps(marker, indent=1) + "\n", encoding="utf-8")

    return replace_directory(path, fill)
