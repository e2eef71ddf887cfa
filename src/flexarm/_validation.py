"""[shared by every stage] Input checks shared by the configuration objects.

Every check raises :class:`ValueError` naming the field, the offending value and
the allowed range, before any computation starts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["positive", "nonnegative", "in_interval", "integer_at_least", "choice", "per_joint", "boolean", "finite_vector"]


def _as_float(name: str, value) -> float:
    # booleans and strings (even numeric ones, "1.5") are refused: a number is expected
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None


def positive(name: str, value) -> float:
    """``value`` as float; must be finite and > 0."""
    v = _as_float(name, value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} = {value!r} is out of range: must be finite and > 0")
    return v


def nonnegative(name: str, value) -> float:
    """``value`` as float; must be finite and >= 0."""
    v = _as_float(name, value)
    if not (math.isfinite(v) and v >= 0.0):
        raise ValueError(f"{name} = {value!r} is out of range: must be finite and >= 0")
    return v


def in_interval(name: str, value, low: float, high: float, *, closed_high: bool = False) -> float:
    """``value`` as float in ``[low, high)`` (or ``[low, high]``)."""
    v = _as_float(name, value)
    ok = math.isfinite(v) and low <= v and (v <= high if closed_high else v < high)
    if not ok:
        bracket = "]" if closed_high else ")"
        raise ValueError(f"{name} = {value!r} is out of range: must be in [{low}, {high}{bracket}")
    return v


def integer_at_least(name: str, value, minimum: int) -> int:
    """``value`` as int; must be an integer >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if not (isinstance(value, float) and value.is_integer()):
            raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    v = int(value)
    if v < minimum:
        raise ValueError(f"{name} = {value!r} is out of range: must be an integer >= {minimum}")
    return v


def choice(name: str, value, allowed: Sequence[str]) -> str:
    """``value`` must be one of ``allowed``."""
    if value not in allowed:
        raise ValueError(f"{name} = {value!r} is not allowed: must be one of {', '.join(map(repr, allowed))}")
    return value


def per_joint(name: str, value, n: int, check) -> tuple[float, ...]:
    """Broadcast a scalar or validate a length-``n`` sequence, applying ``check`` to each item."""
    if np.isscalar(value):
        return tuple(check(name, value) for _ in range(n))
    items = list(value)
    if len(items) != n:
        raise ValueError(f"{name} must have {n} entries (one per joint), got {len(items)}")
    return tuple(check(f"{name}[{i}]", v) for i, v in enumerate(items))


def boolean(name: str, value) -> bool:
    """``value`` must be a real boolean (``True``/``False`` or ``numpy.bool_``): no strings, no numbers.

    ``bool("no")`` is ``True``; a setting written ``fast = "no"`` must be refused, not read as on.
    """
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise TypeError(f"{name} must be True or False, got {value!r} ({type(value).__name__})")


def finite_vector(name: str, value, n: int) -> tuple[float, ...]:
    """``n`` finite real numbers (a sequence; strings and booleans refused), as a tuple of floats."""
    if isinstance(value, (str, bytes)) or np.isscalar(value):
        raise ValueError(f"{name} must be a sequence of {n} finite real numbers, got {value!r}")
    items = list(np.asarray(value, dtype=object).ravel()) if not isinstance(value, Sequence) else list(value)
    if len(items) != n:
        raise ValueError(f"{name} must have {n} entries (one per joint), got {len(items)}")
    out = []
    for i, v in enumerate(items):
        f = _as_float(f"{name}[{i}]", v)
        if not math.isfinite(f):
            raise ValueError(f"{name}[{i}] = {v!r} is out of range: must be a finite real number")
        out.append(f)
    return tuple(out)
