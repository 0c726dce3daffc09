"""Result files: output paths checked before any work, and written atomically.

Every command checks its output paths when it parses its arguments
(:func:`check_output_file`, :func:`check_output_dir`), so that a path that cannot be
written is refused before a long run starts rather than after it ends. Every result file is
then written atomically (:func:`write_atomic`): into a temporary file in the same directory,
then moved over the target with ``os.replace``, so an interrupted write never leaves half a
file where a previous result was. A process killed mid-write leaves its temporary file
(``.NAME.XXXXXXXX.SUFFIX`` beside the target); :func:`remove_stale_temporaries` removes
those of a target, and :func:`write_atomic` calls it before every write (``snmm-swarm train``
also when it starts), so the debris of a killed run goes with the next one.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = [
    "check_output_dir",
    "check_output_file",
    "remove_stale_temporaries",
    "save_figure",
    "write_atomic",
    "write_json",
]


def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists (the current directory at worst)."""
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    return probe


def _directory_problem(directory: Path) -> str | None:
    """Why files cannot be written into ``directory`` (None if they can).

    It must exist as a writable directory, or its nearest existing ancestor must be one
    (then it can be created). ``os.access`` is not enough (root passes it on ``/proc`` and
    similar file systems), so a temporary file is created there and removed at once.
    """
    base = _nearest_existing(directory)
    if not base.is_dir():
        return f"{str(base)!r} is not a directory"
    if not os.access(base, os.W_OK | os.X_OK):
        return f"{str(base)!r} is not writable"
    try:
        with tempfile.TemporaryFile(dir=base):
            pass
    except OSError as exc:
        return f"{str(base)!r} is not writable ({exc.strerror})"
    return None


def check_output_file(path: str | os.PathLike) -> Path:
    """A path a result file can be written to, checked before any work.

    The path must not be empty or an existing directory, an existing file there must be
    writable, and its directory must exist as a writable directory or be creatable (its nearest
    existing ancestor is a writable directory). Nothing is left behind.

    Raises
    ------
    ValueError
        Naming the path and what is wrong with it.
    """
    if str(path) == "":  # Path("") would be the current directory
        raise ValueError("empty path")
    path = Path(path)
    if str(path) == ".":
        raise ValueError(f"{str(path)!r} is not a file name")
    if path.is_dir():
        raise ValueError(f"{str(path)!r} is a directory, not a file")
    if path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"{str(path)!r} is not writable")
    problem = _directory_problem(path.parent)
    if problem is not None:
        raise ValueError(f"cannot write {str(path)!r}: {problem}")
    return path


def check_output_dir(path: str | os.PathLike) -> Path:
    """A directory result files can be written into, checked before any work.

    It must exist as a writable directory or be creatable. Nothing is left behind. An empty
    path is refused (``Path("")`` would be the current directory).

    Raises
    ------
    ValueError
        Naming the path and what is wrong with it.
    """
    if str(path) == "":
        raise ValueError("empty path")
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{str(path)!r} is not a directory")
    problem = _directory_problem(path)
    if problem is not None:
        verb = "write into" if path.exists() else "create"
        raise ValueError(f"cannot {verb} {str(path)!r}: {problem}")
    return path


def _temporary_prefix(path: Path) -> str:
    return f".{path.stem}."


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Remove the temporary files a killed :func:`write_atomic` of ``path`` left behind.

    They are the regular files beside ``path`` named ``.STEM.XXXXXXXX.SUFFIX`` (``STEM`` and
    ``SUFFIX`` the target's, ``XXXXXXXX`` the 8 characters ``tempfile.mkstemp`` draws); no
    other file is touched. A file that vanishes meanwhile is skipped.

    Returns
    -------
    list of Path
        The files removed.
    """
    path = Path(path)
    pattern = re.compile(
        re.escape(_temporary_prefix(path)) + r"[a-z0-9_]{8}" + re.escape(path.suffix) + r"\Z"
    )
    removed = []
    try:
        candidates = list(path.parent.iterdir())
    except OSError:  # no directory yet, or not readable: nothing of ours there
        return removed
    for candidate in candidates:
        if pattern.match(candidate.name) and candidate.is_file() and not candidate.is_symlink():
            try:
                candidate.unlink()
            except FileNotFoundError:
                continue
            removed.append(candidate)
    return removed


def write_atomic(path: str | os.PathLike, write: Callable[[Path], Any]) -> Path:
    """Write a file atomically: ``write(tmp)`` fills a temporary file, which replaces ``path``.

    The temporary file lies in the target's directory (created if missing) and keeps its
    suffix, so writers that read the format from the name (matplotlib, Pillow) work. It is
    removed if ``write`` fails; the target is untouched until ``write`` has returned. Stale
    temporaries of the same target (a killed earlier write) are removed first
    (:func:`remove_stale_temporaries`). The
    file gets the permissions of a newly created file (``0o666`` minus the umask). An
    ``OSError`` (a full disk, a read-only file system, a quota) is raised again as one line
    naming ``path``, its errno kept.

    Parameters
    ----------
    path : str or PathLike
        The target file.
    write : callable
        Called with the temporary file's path; must write the whole file there.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    directory = path.parent
    try:
        directory.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(path)
        fd, name = tempfile.mkstemp(
            dir=directory, prefix=_temporary_prefix(path), suffix=path.suffix
        )
    except OSError as exc:
        raise _naming(exc, path) from None
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise _naming(exc, path) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _naming(exc: OSError, path: Path) -> OSError:
    """``exc`` as one line naming the target file (a full disk's error names none).

    The errno is kept (``ENOSPC``, ``EDQUOT``, ``EROFS``, ...), so callers can still tell
    them apart; the message says the file is unchanged, since the target is replaced only
    once the whole temporary file is written.
    """
    reason = exc.strerror or " ".join(str(exc).split()) or type(exc).__name__
    message = f"cannot write {str(path)!r}: {reason} (the file is unchanged)"
    return OSError(exc.errno, message) if exc.errno is not None else OSError(message)


def write_json(
    path: str | os.PathLike, data: Any, *, indent: int = 1, default: Callable | None = None
) -> Path:
    """``json.dumps(data, indent=indent, default=default)`` plus a newline, atomically."""
    text = json.dumps(data, indent=indent, default=default) + "\n"
    return write_atomic(path, lambda tmp: tmp.write_text(text))


def save_figure(fig: Any, path: str | os.PathLike, **savefig_kwargs: Any) -> Path:
    """``fig.savefig`` atomically, in the format named by the path's suffix (PNG without one)."""
    path = Path(path)
    fmt = path.suffix.removeprefix(".") or "png"
    return write_atomic(path, lambda tmp: fig.savefig(tmp, format=fmt, **savefig_kwargs))
