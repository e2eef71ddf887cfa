"""[experiments] Sweep specs, the identity of a case: canonical JSON, case-id hashes and measurement-noise seeds.

A case id is a 64-bit BLAKE2 hash (16 hex digits) of the spec's fixed settings and the case's parameters, both as
canonical JSON (:func:`_canonical`: sorted keys, no spaces, infinities as ``"inf"``): the same case has the same id
in every run, which is how an interrupted sweep resumes.  :func:`noise_seed` is the measurement-noise seed of a case
(the same for every controller compared at one grid point or Monte Carlo draw).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping

__all__ = ["noise_seed"]


def _jsonable(obj):
    """``obj`` with infinite floats as the strings ``"inf"`` / ``"-inf"`` (JSON has no infinity)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else ("inf" if obj > 0 else ("-inf" if obj < 0 else obj))
    if isinstance(obj, Mapping):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


def _canonical(obj) -> str:
    # finite data (every spec without torque limits of inf) serialises exactly as it always has
    return json.dumps(_jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)


def _hash(text: str, size: int = 8) -> str:
    return hashlib.blake2b(text.encode(), digest_size=size).hexdigest()



def noise_seed(params: Mapping, sensors: Mapping | None = None) -> int:
    """The measurement-noise seed of a case with parameters ``params``.

    ``params["noise_seed"]`` (a grid axis) or ``sensors["noise_seed"]`` (``[sensors] seed``)
    when given; otherwise the first 63 bits of a BLAKE2 hash of the case's parameters
    except the controller settings (the controller axis and controller overrides), the
    Monte Carlo ``seed`` and ``draw`` included.  So the seed differs between grid points
    and Monte Carlo draws, is the same in every run and for any number of workers, and
    the controllers compared at one grid point / draw face the same noise sequence.
    """
    if "noise_seed" in params:
        return int(params["noise_seed"])
    if sensors and "noise_seed" in sensors:
        return int(sensors["noise_seed"])
    from ...control.composite import _OVERRIDABLE

    point = {k: v for k, v in params.items() if k != "controller" and k not in _OVERRIDABLE}
    digest = hashlib.blake2b(("flexarm.sweep noise " + _canonical(point)).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big") >> 1

