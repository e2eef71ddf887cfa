"""[experiments] Sweep specs, the axes: grid value lists (``start:stop:count`` ranges, lists) and Monte Carlo draws.

:func:`parse_values` reads one grid axis (a list, a scalar, ``"start:stop:count"`` = ``numpy.linspace`` with both
ends, or ``"a,b,c"``); an axis of more than :data:`MATERIALIZE_LIMIT` values stays a lazy :class:`LinearRange` with
the same values bit for bit.  :class:`Distribution` is one Monte Carlo distribution (uniform, normal, lognormal) and
:func:`draw_values` draws the values of draw ``k`` from ``numpy.random.default_rng(SeedSequence(seed,
spawn_key=(k,)))``, so a draw depends neither on the grid nor on the number of draws.  :func:`_product` is
``itertools.product`` over the axes without materialising them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .parameters import _err, _finite, _unknown

__all__ = ["LinearRange", "MATERIALIZE_LIMIT", "parse_values", "Distribution", "draw_values"]

_DISTRIBUTIONS = {"uniform": ("low", "high"), "normal": ("mean", "std"), "lognormal": ("median", "sigma")}


# ---------------------------------------------------------------------------
# value lists: "start:stop:count", "a,b,c", lists
# ---------------------------------------------------------------------------
_RANGE = re.compile(r"^\s*([^:,]+):([^:,]+):([^:,]+)\s*$")
#: A ``start:stop:count`` axis longer than this stays lazy (:class:`LinearRange`): never built in memory.
MATERIALIZE_LIMIT = 100_000


class LinearRange(Sequence):
    """The values of ``numpy.linspace(start, stop, count)``, computed on demand (a lazy grid axis).

    Element ``i`` is ``i * step + start`` with ``step = (stop - start) / (count - 1)`` and the
    last element ``stop`` -- the same float operations as ``numpy.linspace``, so the values
    (and the case ids made of them) equal those of a materialised axis bit for bit.
    """

    def __init__(self, start: float, stop: float, count: int):
        self.start, self.stop, self.count = float(start), float(stop), int(count)
        self.step = (self.stop - self.start) / (self.count - 1) if self.count > 1 else 0.0

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(self.count))]
        if i < 0:
            i += self.count
        if not 0 <= i < self.count:
            raise IndexError(i)
        if i == self.count - 1 and self.count > 1:
            return self.stop
        return float(i * self.step + self.start)

    def __iter__(self):
        for i in range(self.count):
            yield self[i]

    def __repr__(self) -> str:
        return f"LinearRange({self.start!r}, {self.stop!r}, {self.count})"

    def to_spec(self) -> str:
        """``"start:stop:count"``, which :func:`parse_values` reads back to the same values."""
        return f"{self.start!r}:{self.stop!r}:{self.count}"


def _number(text: str):
    text = text.strip()
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        pass
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    return text


def parse_values(label: str, value) -> list:
    """Values of a grid axis: a list, a scalar, ``"start:stop:count"`` or ``"a,b,c"``.

    ``"1:50:50"`` is ``numpy.linspace(1, 50, 50)`` (both ends included); numbers
    in strings are parsed, anything else is kept as a string (controller names).
    A range of more than :data:`MATERIALIZE_LIMIT` values is returned as a lazy
    :class:`LinearRange` (same values), so counting the cases of a huge grid
    (``--dry-run``) never builds it.
    """
    if isinstance(value, str):
        m = _RANGE.match(value)
        if m:
            allowed = "'start:stop:count' with numbers start, stop and an integer count >= 1 (e.g. '1:50:50')"
            start, stop, count = (_number(g) for g in m.groups())
            if (isinstance(start, (str, bool)) or isinstance(stop, (str, bool)) or not isinstance(count, int)
                    or count < 1 or not (math.isfinite(start) and math.isfinite(stop))):
                raise _err(label, value, allowed)
            if count > 1 and start == stop:
                raise _err(label, value, allowed + " and start != stop when count > 1")
            if count > MATERIALIZE_LIMIT:
                axis = LinearRange(start, stop, count)
                if abs(axis.step) < 4 * math.ulp(max(abs(axis.start), abs(axis.stop))):
                    raise _err(label, value, allowed + f" whose {count} points are distinct floating-point numbers")
                return axis
            return [float(v) for v in np.linspace(float(start), float(stop), count)]
        if ":" in value:
            raise _err(label, value, "'start:stop:count' with numbers start, stop and an integer count >= 1 "
                                     "(e.g. '1:50:50'), or a comma-separated list")
        items = [s for s in value.split(",")]
        if any(not s.strip() for s in items):
            raise _err(label, value, "a comma-separated list of values without empty entries, or 'start:stop:count'")
        return [_number(s) for s in items]
    if isinstance(value, (list, tuple)):
        if not value:
            raise _err(label, value, "a non-empty list of values, or 'start:stop:count'")
        out = []
        for v in value:
            if isinstance(v, (list, tuple, dict)):
                raise _err(label, value, "a list of single values (numbers, strings or booleans)")
            out.append(v)
        return out
    if isinstance(value, dict):
        raise _err(label, value, "a list of values or 'start:stop:count' (distributions belong in [montecarlo])")
    return [value]


# ---------------------------------------------------------------------------
# Monte Carlo
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Distribution:
    """A Monte Carlo distribution: ``uniform(low, high)``, ``normal(mean, std)``, ``lognormal(median, sigma)``.

    ``lognormal`` draws ``median * exp(sigma * N(0, 1))`` (``sigma`` is the
    standard deviation of the logarithm).
    """

    dist: str
    a: float
    b: float

    @classmethod
    def from_dict(cls, label: str, table) -> "Distribution":
        if not isinstance(table, Mapping):
            raise _err(label, table, "a table such as { dist = \"normal\", mean = 1.0, std = 0.1 } "
                                     "(dist: uniform(low, high), normal(mean, std), lognormal(median, sigma))")
        dist = table.get("dist")
        if dist not in _DISTRIBUTIONS:
            raise _err(f"{label}.dist", dist, "one of " + ", ".join(repr(d) for d in _DISTRIBUTIONS))
        keys = _DISTRIBUTIONS[dist]
        for k in table:
            if k != "dist" and k not in keys:
                raise _unknown(f"{label}.", k, table[k], ("dist",) + keys)
        for k in keys:
            if k not in table:
                raise ValueError(f"{label}: missing key {k!r} of the {dist} distribution (needs {', '.join(keys)})")
        a = _finite(f"{label}.{keys[0]}", table[keys[0]])
        b = _finite(f"{label}.{keys[1]}", table[keys[1]])
        if dist == "uniform" and not b > a:
            raise _err(f"{label}.high", table["high"], f"> low = {a!r}")
        if dist == "normal" and b < 0:
            raise _err(f"{label}.std", table["std"], "a number >= 0")
        if dist == "lognormal":
            if a <= 0:
                raise _err(f"{label}.median", table["median"], "a number > 0")
            if b < 0:
                raise _err(f"{label}.sigma", table["sigma"], "a number >= 0")
        return cls(dist, a, b)

    @property
    def nominal(self) -> float:
        """Centre of the distribution: midpoint, mean or median."""
        return 0.5 * (self.a + self.b) if self.dist == "uniform" else self.a

    def to_dict(self) -> dict:
        k = _DISTRIBUTIONS[self.dist]
        return {"dist": self.dist, k[0]: self.a, k[1]: self.b}

    def draw(self, rng: np.random.Generator) -> float:
        if self.dist == "uniform":
            return float(rng.uniform(self.a, self.b))
        if self.dist == "normal":
            return float(self.a + self.b * rng.standard_normal())
        return float(self.a * math.exp(self.b * rng.standard_normal()))


def draw_values(seed: int, draw: int, distributions: Mapping[str, Distribution]) -> dict[str, float]:
    """The Monte Carlo values of draw ``draw`` (names drawn in sorted order)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(draw,)))
    return {name: distributions[name].draw(rng) for name in sorted(distributions)}



def _product(axes):
    """``itertools.product(*axes)`` without materialising the axes (lazy :class:`LinearRange` axes stay lazy)."""
    if not axes:
        yield ()
        return
    if len(axes) == 1:
        for v in axes[0]:
            yield (v,)
        return
    for head in axes[0]:
        for rest in _product(axes[1:]):
            yield (head, *rest)

