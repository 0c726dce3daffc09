"""One home for input validation: every constructor and loader in the project calls these.

After scikit-learn's ``sklearn.utils.validation`` (``check_scalar``, ``check_array``), with
one rule everywhere: **a bool is not a number**, and neither is a string. ``True`` passed
as a radius, ``"1"`` as a bound or ``1 + 0j`` as a coordinate is a ``ValueError`` that
names the field and the value received, never a silent coercion.

Every function returns the validated value converted to a plain Python or numpy type and
raises ``ValueError`` (only ``ValueError``) on bad input.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from typing import Any

import numpy as np

__all__ = [
    "check_array",
    "check_bool",
    "check_choice",
    "check_float",
    "check_int",
    "check_points",
    "check_seed",
    "is_number",
]


def is_number(value: Any) -> bool:
    """Whether ``value`` is a real number: an int or float (numpy's too), not a bool or str."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def _digits(value: Any) -> int:
    """The number of decimal digits of an integer, without converting it to a string."""
    v = abs(int(value))
    return max(1, math.floor(v.bit_length() * math.log10(2)) + 1)


def _brief(value: Any, limit: int = 100) -> str:
    """``repr(value)`` on one line, at most ``limit`` characters; arrays by dtype and shape."""
    if isinstance(value, np.ndarray) and value.size > 4:
        return f"an array of dtype {value.dtype} and shape {value.shape}"
    if isinstance(value, np.generic) and value.dtype.kind in "biuf":
        value = value.item()
    if isinstance(value, int) and not isinstance(value, bool) and _digits(value) > 30:
        return f"an integer of {_digits(value)} digits"
    try:
        text = " ".join(repr(value).split())
    except (RecursionError, ValueError):  # repr of very deep nesting; huge int reprs
        text = f"a {type(value).__name__}"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _bounds_text(low: float | None, high: float | None, low_open: bool, high_open: bool) -> str:
    parts = []
    if low is not None:
        parts.append(f"{'>' if low_open else '>='} {low:g}")
    if high is not None:
        parts.append(f"{'<' if high_open else '<='} {high:g}")
    return " and ".join(parts)


def check_float(
    value: Any,
    name: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    allow_inf: bool = False,
) -> float:
    """A real number within bounds, as a Python float.

    Parameters
    ----------
    value : Any
        An int or float (numpy scalars too). Bools, strings, complex numbers, None and NaN
        are refused; infinities unless ``allow_inf``.
    name : str
        The field's name, used in the error message.
    low, high : float, optional
        Bounds; ``low_open`` / ``high_open`` make them strict.
    allow_inf : bool
        Whether ±inf is acceptable (bounds still apply).

    Raises
    ------
    ValueError
        Naming the field, the accepted range and the value received.
    """
    bounds = _bounds_text(low, high, low_open, high_open)
    what = "a finite number" if not allow_inf else "a number"
    if bounds:
        what += f" {bounds}"
    if not is_number(value):
        raise ValueError(f"{name} must be {what}; got {_brief(value)}")
    try:
        v = float(value)
    except OverflowError:  # an int beyond the float range, e.g. 10**400
        got = f"an integer of {_digits(value)} digits"
        raise ValueError(f"{name} must be {what}; got {got}") from None
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ValueError(f"{name} must be {what}; got {_brief(value)}")
    if low is not None and (v < low or (low_open and v == low)):
        raise ValueError(f"{name} must be {what}; got {_brief(value)}")
    if high is not None and (v > high or (high_open and v == high)):
        raise ValueError(f"{name} must be {what}; got {_brief(value)}")
    return v


def check_int(value: Any, name: str, *, low: int | None = None, high: int | None = None) -> int:
    """An integer within ``[low, high]``, as a Python int.

    Floats are refused even when integral (``2.0``), as are bools and strings.

    Raises
    ------
    ValueError
        Naming the field, the accepted range and the value received.
    """
    bounds = _bounds_text(low, high, False, False)
    what = "an integer" + (f" {bounds}" if bounds else "")
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be {what}; got {_brief(value)}")
    v = int(value)
    if (low is not None and v < low) or (high is not None and v > high):
        raise ValueError(f"{name} must be {what}; got {_brief(value)}")
    return v


def check_bool(value: Any, name: str) -> bool:
    """A bool (Python's or numpy's); ``0``, ``1``, ``"false"`` and None are refused."""
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be True or False; got {_brief(value)}")
    return bool(value)


def check_choice(value: Any, name: str, choices: Iterable[Any]) -> Any:
    """One of ``choices`` (compared by equality after a hashability check)."""
    options = list(choices)
    try:
        hash(value)
    except TypeError:
        raise ValueError(f"{name} must be one of {options}; got {_brief(value)}") from None
    if isinstance(value, bool | np.bool_) or value not in options:
        raise ValueError(f"{name} must be one of {options}; got {_brief(value)}")
    return value


def check_seed(value: Any, name: str = "seed", *, allow_none: bool = True) -> int | None:
    """A seed for ``numpy.random.default_rng``: an integer >= 0, or None when allowed."""
    if value is None and allow_none:
        return None
    return check_int(value, name, low=0)


def check_array(
    value: Any,
    name: str,
    *,
    shape: tuple[int | None, ...] | None = None,
    finite: bool = True,
    min_rows: int = 0,
    max_abs: float | None = None,
) -> np.ndarray:
    """A real float64 array of the given shape.

    Parameters
    ----------
    value : array-like
        Nested sequences or an array of real numbers. Bools, strings, complex numbers,
        datetimes, None and other objects are refused, element by element.
    name : str
        The field's name, used in the error message.
    shape : tuple of int or None, optional
        The expected shape; None in a position accepts any size there.
    finite : bool
        Whether NaN and infinities are refused (the default).
    min_rows : int
        The least size of the first axis.
    max_abs : float, optional
        The largest magnitude an entry may have (for coordinates: a documented range far
        below the float limits, so that squares and products of them cannot overflow).

    Returns
    -------
    ndarray of float64, a new array

    Raises
    ------
    ValueError
        Naming the field and what was wrong (the kind of element, the shape, the first
        non-finite entry).
    """
    if isinstance(value, np.ndarray):
        arr = value
    else:
        # As objects first, so that a bool or a string among numbers is seen, not coerced.
        try:
            arr = np.asarray(value, dtype=object)
        except (TypeError, ValueError, OverflowError, RecursionError) as exc:
            raise ValueError(
                f"{name} must be an array of real numbers; got {_brief(value)}"
            ) from exc
    kind = arr.dtype.kind
    if kind == "O":
        flat = arr.reshape(-1)
        for i, item in enumerate(flat):
            if not is_number(item):
                raise ValueError(
                    f"{name} must hold real numbers; element {i} is a "
                    f"{type(item).__name__}: {_brief(item)}"
                )
        try:
            arr = arr.astype(np.float64)
        except (TypeError, ValueError, OverflowError) as exc:
            raise ValueError(f"{name} must hold real numbers: {exc}") from exc
    elif kind not in "iuf":
        what = {
            "b": "booleans",
            "c": "complex numbers",
            "U": "strings",
            "S": "bytes",
            "M": "datetimes",
            "m": "timedeltas",
            "V": "records",
        }.get(kind, arr.dtype.name)
        raise ValueError(f"{name} must hold real numbers; got {what}: {_brief(value)}")
    out = np.array(arr, dtype=np.float64)
    if shape is not None:
        ok = out.ndim == len(shape) and all(
            s is None or s == d for s, d in zip(shape, out.shape, strict=False)
        )
        if not ok:
            want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
            raise ValueError(f"{name} must have shape {want}; got shape {out.shape}")
    if out.ndim and out.shape[0] < min_rows:
        raise ValueError(f"{name} must have at least {min_rows} rows; got {out.shape[0]}")
    if finite and not np.isfinite(out).all():
        bad = np.argwhere(~np.isfinite(out))[0]
        where = tuple(int(i) for i in bad)
        raise ValueError(f"{name} holds a non-finite value at index {where}: {out[where]}")
    if max_abs is not None and out.size:
        with np.errstate(invalid="ignore"):
            worst = np.nanmax(np.abs(out)) if not np.isnan(out).all() else 0.0
        if worst > max_abs:
            raise ValueError(f"{name} must have entries within ±{max_abs:g}; got {worst:g}")
    return out


def check_points(value: Any, name: str = "X") -> np.ndarray:
    """Finite 2-D points, shape (n, 2); a single point of shape (2,) becomes (1, 2).

    Raises
    ------
    ValueError
        If the points are not real numbers, not of shape (n, 2), or not finite; the
        message counts the non-finite rows and names the first.
    """
    arr = check_array(value, name, finite=False)
    if arr.ndim == 1 and arr.shape[0] == 2:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2); got shape {arr.shape}")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        rows = np.flatnonzero(bad)
        raise ValueError(
            f"{name} holds {rows.size} non-finite row(s) (NaN or inf), first at row(s) "
            f"{rows[:5].tolist()}: {arr[rows[0]].tolist()}"
        )
    return arr
