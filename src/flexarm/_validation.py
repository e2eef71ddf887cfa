"""[shared by every stage] Input checks shared by the configuration objects.

Every check raises :class:`ValueError` naming the field, the offending value and
the allowed range, before any computation starts.  The checks are strict:

* a number is an ``int``, ``float`` or NumPy integer/floating scalar (or a 0-d
  array of one); ``bool``, strings (also numeric ones such as ``"5"``), ``None``
  and complex numbers are refused;
* NaN and infinities are refused wherever a finite value is meant;
* a boolean is ``True``/``False`` (or a NumPy bool), never a string or a number;
* physical quantities with a physical range are checked against it
  (:func:`physical`); the ranges of the model's fields are in :data:`RANGES`,
  chosen from physics (stated in the message and in ``docs/model.md``).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence

import numpy as np

__all__ = [
    "real", "positive", "nonnegative", "finite_nonzero", "in_interval", "integer_at_least", "integer_in", "choice", "per_joint",
    "boolean", "physical", "is_number", "real_array", "describe", "finite_vector", "RANGES", "ranged", "per_entry",
    "angles", "instance", "path_like", "time_step", "optional_integer",
]

#: Physical ranges ``(low, high, unit, what)`` of the model's fields (SI units).
#: Wide enough for any real arm -- from a millimetre MEMS cantilever to a 1 km space
#: tether -- and narrow enough that every derived quantity (modal integrals
#: ``rho l^3``, frequencies ``sqrt(EI / (rho l^4))``) stays far inside float64.
RANGES = {
    "length": (1e-3, 1e3, "m", "a link length from 1 mm to 1 km"),
    "density": (1e-6, 1e5, "kg/m", "a linear density from a thin fibre to a massive beam"),
    "rigidity": (1e-6, 1e12, "N m^2", "a bending rigidity EI from a 0.1 mm wire to a bridge girder"),
    "tip_mass": (0.0, 1e6, "kg", "a lumped mass of at most 1000 t"),
    "tip_inertia": (0.0, 1e6, "kg m^2", "a rotary inertia of at most 1e6 kg m^2"),
    "hub_inertia": (0.0, 1e6, "kg m^2", "a rotary inertia of at most 1e6 kg m^2"),
    "rotor_inertia": (0.0, 1e3, "kg m^2", "a motor rotor inertia of at most 1e3 kg m^2"),
    "gear_ratio": (1e-3, 1e5, "", "a gear ratio magnitude from 1/1000 to 100000 (negative: reversing)"),
    "gravity": (-1e3, 1e3, "m/s^2", "at most 100 g per component"),
    "payload_increase": (0.0, 1e6, "kg", "a payload of at most 1000 t"),
    "angle_noise": (0.0, math.pi, "rad", "a noise standard deviation of at most half a revolution"),
    "deflection_noise": (0.0, 10.0, "m", "a noise standard deviation of at most 10 m"),
    "torque_limit": (1e-6, 1e9, "N m", "from a micro-motor to beyond the largest joint drives"),
    "torque_rate_limit": (1e-6, 1e12, "N m/s", "from a micro-motor to beyond the fastest drives"),
    # --- controllers (flexarm.controllers: from_paper, the built-in parts); wide enough for any arm in the
    # model's ranges, narrow enough that no gain, power or product in the laws overflows float64
    "bandwidth": (1e-6, 1e6, "rad/s", "a pole or observer bandwidth from 1e-6 rad/s to 1e6 rad/s, beyond any "
                                      "sampled mechanical loop"),
    "virtual_kp": (1e-12, 1e12, "1/s^2", "the square of a slow pole of 1e-6 .. 1e6 rad/s"),
    "virtual_kd": (1e-9, 1e7, "1/s", "a damping gain 2 zeta omega for poles up to 1e6 rad/s"),
    "torque_kp": (1e-12, 1e20, "N m/rad", "a joint stiffness gain from a micro-drive to a 1 km, 1000 t arm"),
    "torque_kd": (1e-12, 1e20, "N m s/rad", "a joint damping gain from a micro-drive to a 1 km, 1000 t arm"),
    "fal_alpha": (0.0, 1.0, "", "the exponent of fal: 1 is the linear PD, smaller is more nonlinear"),
    "fal_delta": (1e-6, 1e3, "rad (rad/s for the rate)", "the width of fal's linear zone"),
    "td_speed": (1e-6, 1e12, "units/s^2", "the acceleration bound r of Han's tracking differentiator"),
    "td_filter": (1e-9, 1e3, "s", "the filter factor h0 of Han's tracking differentiator"),
    "eso_b0": (1e-12, 1e12, "", "the magnitude of the ESO's input gain b0 (its sign may be negative)"),
    "perturbation": (1e-8, 1e4, "s", "the perturbation parameter mu, the inverse of a flexible frequency of "
                                     "1e-4 .. 1e8 rad/s"),
    "lqr_Q": (0.0, 1e12, "", "a diagonal LQR state weight"),
    "lqr_R": (1e-12, 1e12, "", "a diagonal LQR input weight"),
    "angle": (-1e3, 1e3, "rad", "a joint angle within simulate's divergence bound of 1000 rad"),
    "divergence_limit": (0.0, 1e6, "rad or m", "a bound on every coordinate of at most 1e6"),
    "dt": (1e-9, 1e-2, "s", "an RK4 step from 1 ns to 10 ms, as the arm's modes need"),
    "control_period": (1e-9, 1.0, "s", "a control period dt * control_every of at most 1 s"),
    "difference_step": (1e-12, 1e-2, "", "a relative central-difference step"),
    "speed": (1e-6, 1e4, "rad/s", "a maneuver speed (flexarm.trajectories.Maneuver)"),
    "joint_speed": (1e-6, 1e6, "rad/s", "a joint drive's speed limit"),
    "run_duration": (0.0, 1e6, "s", "a simulated time of at most 1e6 s (11.6 days)"),
    "deflection_multiple": (0.0, 100.0, "link lengths", "a tip deflection of at most 100 link lengths"),
    "scale_factor": (0.0, 1e3, "", "a factor on a physical parameter of at most 1000"),
}


def describe(value) -> str:
    """A short, one-line ``repr`` of an offending value for error messages."""
    text = " ".join(repr(value).split())
    return text if len(text) <= 80 else text[:77] + "..."


def is_number(value) -> bool:
    """True for a real number: ``int``, ``float``, NumPy integer/floating scalar, 0-d numeric array; not ``bool``."""
    if isinstance(value, (bool, np.bool_)):
        return False
    if isinstance(value, np.ndarray):
        return value.ndim == 0 and value.dtype.kind in "iuf"
    return isinstance(value, numbers.Real) and not isinstance(value, (str, bytes))


def _as_float(name: str, value) -> float:
    if not is_number(value):
        kind = type(value).__name__
        hint = " (a string is not a number)" if isinstance(value, str) else ""
        raise ValueError(f"{name} must be a real number, got {describe(value)} of type {kind}{hint}")
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name} must be a real number representable as a float, got {describe(value)}") from None


def real(name: str, value) -> float:
    """``value`` as float; must be a finite real number."""
    v = _as_float(name, value)
    if not math.isfinite(v):
        raise ValueError(f"{name} = {describe(value)} is out of range: must be finite")
    return v


def positive(name: str, value) -> float:
    """``value`` as float; must be finite and > 0."""
    v = _as_float(name, value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} = {describe(value)} is out of range: must be finite and > 0")
    return v


def nonnegative(name: str, value) -> float:
    """``value`` as float; must be finite and >= 0."""
    v = _as_float(name, value)
    if not (math.isfinite(v) and v >= 0.0):
        raise ValueError(f"{name} = {describe(value)} is out of range: must be finite and >= 0")
    return v


def finite_nonzero(name: str, value) -> float:
    """``value`` as float; must be finite and != 0."""
    v = _as_float(name, value)
    if not (math.isfinite(v) and v != 0.0):
        raise ValueError(f"{name} = {describe(value)} is out of range: must be finite and nonzero")
    return v


def in_interval(name: str, value, low: float, high: float, *, closed_high: bool = False) -> float:
    """``value`` as float in ``[low, high)`` (or ``[low, high]``)."""
    v = _as_float(name, value)
    ok = math.isfinite(v) and low <= v and (v <= high if closed_high else v < high)
    if not ok:
        bracket = "]" if closed_high else ")"
        raise ValueError(f"{name} = {describe(value)} is out of range: must be in [{low}, {high}{bracket}")
    return v


def physical(name: str, value, field: str | None = None, *, low_open: bool = False) -> float:
    """``value`` as float within the physical range ``RANGES[field]`` (``field`` defaults to ``name``).

    The range is closed (``[low, high]``; its lower end is > 0, or 0 for a quantity that
    may vanish); ``low_open=True`` excludes the lower end.  The message states the range,
    the unit and what it stands for.
    """
    low, high, unit, what = RANGES[field or name]
    v = _as_float(name, value)
    ok = math.isfinite(v) and (v > low if low_open else v >= low) and v <= high
    if not ok:
        lb = "(" if low_open else "["
        unit = f" {unit}" if unit else ""
        raise ValueError(f"{name} = {describe(value)} is out of range: must be in {lb}{low:g}, {high:g}]{unit} "
                         f"({what})")
    return v


def _as_int(name: str, value, allowed: str) -> int:
    if isinstance(value, (bool, np.bool_)) or isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be {allowed}, got {describe(value)} of type {type(value).__name__}")
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)) and math.isfinite(value) and float(value).is_integer():
        return int(value)
    raise ValueError(f"{name} must be {allowed}, got {describe(value)}")


def integer_at_least(name: str, value, minimum: int) -> int:
    """``value`` as int; must be an integer >= ``minimum`` (an integral float such as ``3.0`` is accepted)."""
    v = _as_int(name, value, f"an integer >= {minimum}")
    if v < minimum:
        raise ValueError(f"{name} = {describe(value)} is out of range: must be an integer >= {minimum}")
    return v


def integer_in(name: str, value, minimum: int, maximum: int, why: str = "") -> int:
    """``value`` as int in ``[minimum, maximum]``; ``why`` explains the upper end in the message."""
    v = _as_int(name, value, f"an integer in [{minimum}, {maximum}]")
    if not minimum <= v <= maximum:
        reason = f" ({why})" if why else ""
        raise ValueError(f"{name} = {describe(value)} is out of range: must be an integer in "
                         f"[{minimum}, {maximum}]{reason}")
    return v


def _non_numbers(value, depth=0):
    """Yield the items of a nested list/tuple that are not real numbers (``bool`` and strings included)."""
    if isinstance(value, (list, tuple)) and depth < 8:
        for v in value:
            yield from _non_numbers(v, depth + 1)
    elif isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            yield value
    elif not is_number(value):
        yield value


def real_array(name: str, value) -> np.ndarray:
    """``value`` as a float array of real numbers; refuses strings, booleans (also inside lists), ``None``, objects.

    Finiteness and shape are the caller's to check.
    """
    if isinstance(value, np.ndarray) and value.dtype.kind in "iuf":  # the fast path (no copy of a float array)
        return np.asarray(value, dtype=float)
    if isinstance(value, (list, tuple)):
        bad = next(_non_numbers(value), None)
        if bad is not None:
            raise ValueError(f"{name} must be an array of real numbers, got {describe(value)} "
                             f"(the item {describe(bad)} is not a number)")
    elif not (isinstance(value, np.ndarray) or is_number(value)):
        raise ValueError(f"{name} must be an array of real numbers, got {describe(value)} of type "
                         f"{type(value).__name__}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):  # ragged nesting
        raise ValueError(f"{name} must be a rectangular array of real numbers, got {describe(value)}") from None
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be an array of real numbers, got {describe(value)} (dtype {arr.dtype})")
    return np.array(arr, dtype=float)


def choice(name: str, value, allowed: Sequence[str]) -> str:
    """``value`` must be one of ``allowed`` (strings)."""
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} = {describe(value)} is not allowed: must be one of {', '.join(map(repr, allowed))}")
    return value


def per_joint(name: str, value, n: int, check) -> tuple:
    """Broadcast a scalar or validate a length-``n`` sequence, applying ``check`` to each item.

    A scalar is a number (also a 0-d array) or a string (so that ``check`` names it);
    a sequence is a list, tuple or 1-D array.  Anything else (``None``, a dict, a set,
    a nested list) is refused with a message naming ``name``.
    """
    if isinstance(value, (str, bytes)) or is_number(value) or isinstance(value, (bool, np.bool_)):
        return tuple(check(name, value) for _ in range(n))
    if isinstance(value, np.ndarray):
        if value.ndim != 1:
            raise ValueError(f"{name} must be a number or a sequence of {n} numbers (one per joint), "
                             f"got an array of shape {value.shape}")
        items = list(value)
    elif isinstance(value, (list, tuple)):
        items = list(value)
    elif value is None or isinstance(value, (Mapping, set, frozenset)) or not isinstance(value, Sequence):
        raise ValueError(f"{name} must be a number or a sequence of {n} numbers (one per joint), "
                         f"got {describe(value)} of type {type(value).__name__}")
    else:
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
    raise TypeError(f"{name} must be True or False, got {describe(value)} of type {type(value).__name__}")


def finite_vector(name: str, value, n: int) -> tuple[float, ...]:
    """``n`` finite real numbers (a sequence; strings and booleans refused), as a tuple of floats."""
    if isinstance(value, (str, bytes)) or np.isscalar(value):
        raise ValueError(f"{name} must be a sequence of {n} finite real numbers, got {describe(value)}")
    items = list(np.asarray(value, dtype=object).ravel()) if not isinstance(value, Sequence) else list(value)
    if len(items) != n:
        raise ValueError(f"{name} must have {n} entries (one per joint), got {len(items)}")
    out = []
    for i, v in enumerate(items):
        f = _as_float(f"{name}[{i}]", v)
        if not math.isfinite(f):
            raise ValueError(f"{name}[{i}] = {describe(v)} is out of range: must be a finite real number")
        out.append(f)
    return tuple(out)


def ranged(field: str, *, low_open: bool = False):
    """A check ``check(name, value)`` of the physical range ``RANGES[field]`` (for :func:`per_joint`)."""

    def check(name, value):
        return physical(name, value, field, low_open=low_open)

    return check


def _items(name: str, value, what: str) -> list:
    """The items of a list, tuple or 1-D array; anything else is refused naming ``name``."""
    if isinstance(value, np.ndarray):
        if value.ndim != 1:
            raise ValueError(f"{name} must be {what}, got an array of shape {value.shape}")
        return list(value)
    if isinstance(value, (list, tuple)):
        return list(value)
    raise ValueError(f"{name} must be {what}, got {describe(value)} of type {type(value).__name__}")


def per_entry(name: str, value, check, n: int | None = None, *, scalar: bool = True, what: str = "entries") -> tuple:
    """A scalar (``scalar=True``: one entry) or a non-empty sequence, each entry checked by ``check``.

    ``n``: the required number of entries (``None``: any number >= 1, the caller
    broadcasts or checks it against the design arm); ``what`` names them in the message.  A scalar here is a number or a
    string (so that ``check`` names it); ``None``, dicts, sets, nested lists and arrays of
    more than one dimension are refused with a message naming ``name``.
    """
    if scalar and (isinstance(value, (str, bytes, bool, np.bool_)) or is_number(value)):
        items = [value]
        out = (check(name, value),)
    else:
        kind = f"a sequence of {n} {what}" if n is not None else "a number or a non-empty sequence of numbers"
        items = _items(name, value, kind)
        if not items:
            raise ValueError(f"{name} must be {kind}, got an empty sequence")
        if n is not None and len(items) != n:
            raise ValueError(f"{name} must have {n} {what}, got {len(items)}")
        out = tuple(check(f"{name}[{i}]", v) for i, v in enumerate(items))
    if n is not None and len(items) != n:
        raise ValueError(f"{name} must have {n} {what}, got {len(items)}")
    return out


def angles(name: str, value, n: int) -> tuple[float, ...]:
    """``n`` joint angles (a sequence of real numbers, rad) within ``RANGES["angle"]``, as a tuple of floats."""
    items = _items(name, value, f"a sequence of {n} joint angles (rad)")
    if len(items) != n:
        raise ValueError(f"{name} must have {n} entries (one angle per joint), got {len(items)}")
    return tuple(physical(f"{name}[{i}]", v, "angle") for i, v in enumerate(items))


def instance(name: str, value, cls, what: str):
    """``value`` itself if it is an instance of ``cls``; else ``TypeError`` naming ``name`` and ``what`` it must be."""
    if not isinstance(value, cls):
        raise TypeError(f"{name} must be {what}, got {describe(value)} of type {type(value).__name__}")
    return value


def path_like(name: str, value) -> str:
    """A file-system path (``str`` or ``os.PathLike``, not empty, no NUL byte) as ``str``."""
    import os

    if not isinstance(value, (str, os.PathLike)) or isinstance(value, bytes):
        raise TypeError(f"{name} must be a path (str or os.PathLike), got {describe(value)} of type "
                        f"{type(value).__name__}")
    text = os.fspath(value)
    if not isinstance(text, str) or not text or "\x00" in text:
        raise ValueError(f"{name} = {describe(value)} is not a usable path")
    return text


def time_step(name: str, value, control_every=None) -> float:
    """An integration step within ``RANGES["dt"]``; with ``control_every``, the control period must lie in
    ``RANGES["control_period"]`` too."""
    dt = physical(name, value, "dt")
    if control_every is not None:
        low, high, unit, what = RANGES["control_period"]
        if not low <= dt * control_every <= high:
            raise ValueError(f"control_every = {control_every} with {name} = {dt!r} s gives a control period of "
                             f"{dt * control_every:.6g} s: must be in [{low:g}, {high:g}] {unit} ({what})")
    return dt


def optional_integer(name: str, value, minimum: int, maximum: int, why: str = ""):
    """``None`` or an integer in ``[minimum, maximum]``."""
    return None if value is None else integer_in(name, value, minimum, maximum, why)
