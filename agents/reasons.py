"""One-line reasons from other libraries' exceptions, for the package's one-line errors.

A foreign loader's exception (stable-baselines3, torch, RLlib, pickle) is quoted in the
package's own ``ValueError`` as its reason. Its text may span lines, and may print whole
spaces or arrays (stable-baselines3's "Observation spaces do not match: Box([-1. -1. ...
-1.], [1. 1. ... 1.], (29,), float32) != Box(...)"), which would make a one-line error a
screenful. :func:`exception_reason` folds the whitespace, writes a gymnasium ``Box`` as its
shape and dtype (``Box(29,) float32``), a long run of numbers in brackets as ``[...]``, and
cuts what is left to a limit.
"""

from __future__ import annotations

import re

__all__ = ["REASON_LIMIT", "exception_reason"]

#: The most characters a quoted reason keeps.
REASON_LIMIT = 200
# Box(LOW, HIGH, SHAPE, DTYPE): LOW and HIGH a number or a bracketed array, SHAPE a tuple.
_BOX = re.compile(r"Box\((?:[^()]*?), \((?P<shape>[0-9, ]*)\), (?P<dtype>\w+)\)")
# A bracketed run of numbers (an array's repr) longer than a few entries.
_ARRAY = re.compile(r"\[[-+0-9.eE \n,\[\]infa]{24,}\]")


def exception_reason(
    exc: BaseException, limit: int = REASON_LIMIT, empty: str | None = None
) -> str:
    """``exc``'s message on one line, spaces and arrays shortened, at most ``limit`` characters.

    Parameters
    ----------
    exc : BaseException
    limit : int
        The most characters returned (an ellipsis marks a cut).
    empty : str, optional
        What to say when the message is empty (default: the exception's type name).

    Returns
    -------
    str
        The message, or ``empty`` when it has none.
    """
    text = str(exc)
    text = _BOX.sub(lambda m: f"Box({m['shape']}) {m['dtype']}", text)
    text = _ARRAY.sub("[...]", text)
    text = " ".join(text.split()) or (type(exc).__name__ if empty is None else empty)
    return text if len(text) <= limit else text[: limit - 3] + "..."
