"""flexarm.experiments.common: the parallel map's ``meanwhile`` hook, the worker memo and the payload plant."""

import os
import time

import numpy as np
import pytest

import flexarm
from flexarm.experiments.common import LRUCache, parallel_map, payload_plant


def _wait_for(paths, timeout=30.0):
    deadline = time.monotonic() + timeout
    while not all(os.path.exists(p) for p in paths) and time.monotonic() < deadline:
        time.sleep(0.01)
    return all(os.path.exists(p) for p in paths)


def _mark(path, wait=False):
    """A task: write ``path``; with ``wait``, then wait for meanwhile's marker ``path + '.meanwhile'``.
    Returns whether that marker existed, and this process's id."""
    with open(path, "w") as f:
        f.write(str(os.getpid()))
    return (_wait_for([path + ".meanwhile"]) if wait else os.path.exists(path + ".meanwhile")), os.getpid()


def test_meanwhile_runs_here_while_the_workers_run_the_tasks(tmp_path):
    # a handshake, no timing: meanwhile waits for the tasks to start (they were handed to the workers before
    # it was called), the tasks wait for meanwhile's markers (it ran before their results were collected)
    paths = [str(tmp_path / f"task{i}") for i in range(2)]
    seen = {}

    def meanwhile():
        seen["tasks_started"] = _wait_for(paths)
        for p in paths:
            open(p + ".meanwhile", "w").close()
        seen["pid"] = os.getpid()

    out = parallel_map([(f"t{i}", _mark, (p, True)) for i, p in enumerate(paths)], 2, False, "test",
                       meanwhile=meanwhile)
    assert sorted(tag for tag, _ in out) == ["t0", "t1"]
    assert seen == {"tasks_started": True, "pid": os.getpid()}
    assert all(saw and pid != os.getpid() for _, (saw, pid) in out)


def test_meanwhile_runs_first_with_one_worker(tmp_path):
    paths = [str(tmp_path / f"task{i}") for i in range(2)]

    def meanwhile():
        for p in paths:
            open(p + ".meanwhile", "w").close()

    out = parallel_map([(f"t{i}", _mark, (p,)) for i, p in enumerate(paths)], 1, False, "test", meanwhile=meanwhile)
    assert [tag for tag, _ in out] == ["t0", "t1"]
    assert all(before and pid == os.getpid() for _, (before, pid) in out)


def test_lru_cache_keeps_the_most_recent_and_calls_make_once_per_key():
    calls = []
    cache = LRUCache(2)

    def make(k):
        return lambda: calls.append(k) or k * 10

    assert cache.get(1, make(1)) == 10 and cache.get(2, make(2)) == 20
    assert cache.get(1, make(1)) == 10  # hit; 1 is now the most recent
    assert cache.get(3, make(3)) == 30  # drops 2, the least recently used
    assert cache.get(1, make(1)) == 10 and cache.get(2, make(2)) == 20
    assert calls == [1, 2, 3, 2]
    assert len(cache.data) == 2


def test_payload_plant_equals_the_arm_with_the_payload_and_is_shared_by_equal_arms():
    arm = flexarm.cases.get_case(flexarm.cases.DEFAULT_CASE)
    assert payload_plant(arm, 0.0) is arm
    plant = payload_plant(arm, 6.5)
    direct = arm.with_payload_increase(6.5)
    assert plant.to_dict() == direct.to_dict()
    np.testing.assert_array_equal(plant.arrays.c0, direct.arrays.c0)
    np.testing.assert_array_equal(plant.arrays.stiff, direct.arrays.stiff)
    # an equal arm (a worker's unpickled copy) gets the same plant; another payload or arm another one
    twin = flexarm.cases.get_case(flexarm.cases.DEFAULT_CASE)
    assert twin is not arm and payload_plant(twin, 6.5) is plant
    assert payload_plant(arm, 6.25) is not plant
    assert payload_plant(flexarm.cases.liu2018(), 6.5).to_dict() == flexarm.cases.liu2018().with_payload_increase(
        6.5).to_dict()
