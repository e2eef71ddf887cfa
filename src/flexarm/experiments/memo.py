"""[experiments] What a worker process keeps between its tasks: a bounded memo, and the plants of payload increases.

* :class:`LRUCache` -- at most ``size`` values by key, thread-safe: the designed arms, controllers and plants
  a sweep worker rebuilds from the same parameters (:mod:`flexarm.experiments.sweep.worker`);
* :func:`payload_plant` -- ``arm.with_payload_increase(dM)`` through such a memo, keyed on the arm's
  description (the reproduction's runs and the tuner's trials ship the arm anew with every task).

Memory stays bounded whatever the number of tasks; a cached value depends only on its key, so results never
depend on what a worker ran before.
"""

from __future__ import annotations

import json
import threading
from collections import OrderedDict

from ..model.arm import FlexibleArm

__all__ = ["LRUCache", "payload_plant"]

_LOCK = threading.Lock()


class LRUCache:
    """At most ``size`` values by key, the least recently used dropped first; thread-safe.

    ``get(key, make)`` returns the value of ``key``, calling ``make()`` (outside the lock) when it is absent.
    A worker process keeps what its tasks rebuild from the same inputs (the cases of a sweep, the runs of a
    reproduction): memory stays bounded whatever the number of tasks.
    """

    def __init__(self, size: int):
        self.size = size
        self.data = OrderedDict()

    def get(self, key, make):
        with _LOCK:
            if key in self.data:
                self.data.move_to_end(key)
                return self.data[key]
        value = make()
        with _LOCK:
            self.data[key] = value
            while len(self.data) > self.size:
                self.data.popitem(last=False)
        return value


_PAYLOAD_PLANTS = LRUCache(64)


def payload_plant(arm: FlexibleArm, payload: float) -> FlexibleArm:
    """``arm.with_payload_increase(payload)`` (``arm`` itself for 0), memoised on the arm's description.

    The plant's clamped-mass modes are found again (root finding) for every new tip mass; the runs of a
    reproduction ship the arm to the worker with each task (a new object each time), so the memo is keyed
    on :meth:`FlexibleArm.to_dict` and the payload, not on the object.
    """
    if not payload:
        return arm
    key = json.dumps([arm.to_dict(), float(payload)], sort_keys=True)
    return _PAYLOAD_PLANTS.get(key, lambda: arm.with_payload_increase(payload))
