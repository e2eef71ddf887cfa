"""flexarm.experiments.memo: the worker memo and the payload plant."""

import numpy as np

import flexarm
from flexarm.experiments.memo import LRUCache, payload_plant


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
