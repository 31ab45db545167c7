"""Checks at the library boundary. Each failure is one InputError naming the argument, the value
received and what is allowed; the CLI turns it into a message and exit code 2."""

import math

import numpy as np


class InputError(ValueError):
    """A user-supplied value is outside what insbench accepts."""


def require_positive(name, value):
    """Return value as float if it is a finite number > 0."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} = {value!r}: must be a number > 0") from None
    if not (math.isfinite(x) and x > 0.0):
        raise InputError(f"{name} = {value!r}: must be a finite number > 0")
    return x


def require_range(name, value, lo, hi, *, closed=True):
    """Return value as float if lo <= value <= hi (strict inequalities when not closed)."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} = {value!r}: must be a number") from None
    inside = lo <= x <= hi if closed else lo < x < hi
    if not (math.isfinite(x) and inside):
        bounds = f"[{lo}, {hi}]" if closed else f"({lo}, {hi})"
        raise InputError(f"{name} = {value!r}: must lie in {bounds}")
    return x


def require_choice(name, value, allowed):
    """Return value if it is one of allowed."""
    if value not in allowed:
        raise InputError(f"{name} = {value!r}: allowed values are {', '.join(map(repr, allowed))}")
    return value


def require_array(name, value, shape):
    """Return value as a float64 array of the given shape (None = any length), all finite."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != len(shape) or any(
        s is not None and a != s for a, s in zip(arr.shape, shape, strict=True)
    ):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"{name}: shape {arr.shape} given, {want} required")
    bad = ~np.isfinite(arr)
    if bad.any():
        where = np.argwhere(bad)[0]
        raise InputError(
            f"{name}: value {float(arr[tuple(where)])!r} at index {tuple(int(i) for i in where)}; "
            "all values must be finite (no NaN or inf)"
        )
    return arr


def read_only(arr):
    """A read-only view of arr: data handed to methods cannot be changed under the next one."""
    view = np.asarray(arr).view()
    view.flags.writeable = False
    return view


def require_count(name, value, minimum=1, reason=None):
    """Return value as int if it is a whole number >= minimum; otherwise an InputError naming
    the minimum and, if given, the reason for it."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        why = f" ({reason})" if reason else ""
        raise InputError(f"{name} = {value!r}: must be a whole number >= {minimum}{why}")
    return int(value)
