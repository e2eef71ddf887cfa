"""Caches of the per-call set-up of ``flexarm.simulate`` (issue 14): same values as computed, bounded, independent copies.

The caches change no result: every cached value is compared bit for bit with the
computation it replaces, and a changed input must miss the cache.  No timing here
(speed is measured by ``benchmarks/bench_closed_loop.py``).
"""

from math import pi

import numpy as np
import pytest

import flexarm
from flexarm.control import eso as eso_mod
from flexarm.model import modes as modes_mod
from flexarm.simulation import loop


@pytest.fixture(autouse=True)
def _empty_caches():
    loop.clear_setup_caches()
    yield
    loop.clear_setup_caches()


def test_measurement_matrix_cached_equals_computed_and_is_a_fresh_copy():
    design = flexarm.cases.geared_two_link()
    plant = design.replace(modes=[3, 3])  # more plant modes: a genuine projection
    direct = loop._measurement_matrix(design, plant)
    first = loop.measurement_matrix(design, plant)
    second = loop.measurement_matrix(design, plant)
    assert np.array_equal(first, direct) and np.array_equal(second, direct)
    assert len(loop._CQ_CACHE) == 1
    # a caller may scribble on its copy: the next call is unaffected
    first[:] = 7.0
    assert np.array_equal(loop.measurement_matrix(design, plant), direct)
    assert first.flags.writeable and not np.shares_memory(first, second)


def test_measurement_matrix_key_tells_plants_apart():
    design = flexarm.cases.geared_two_link()
    same = flexarm.cases.geared_two_link()  # another object with the same values: a hit
    loop.measurement_matrix(design, design)
    loop.measurement_matrix(design, same)
    assert len(loop._CQ_CACHE) == 1
    # physics: the plant is the design model, so the least-squares fit is the identity
    assert np.allclose(loop.measurement_matrix(design, same), np.eye(design.n_modes), atol=1e-12)
    longer = flexarm.FlexibleArm([flexarm.Link(length=l.length * 1.1, density=l.density, rigidity=l.rigidity,
                                                tip_mass=l.tip_mass) for l in design.links], modes=design.modes)
    got = loop.measurement_matrix(design, longer)
    assert len(loop._CQ_CACHE) == 2
    assert np.array_equal(got, loop._measurement_matrix(design, longer))
    assert not np.allclose(got, np.eye(design.n_modes))


def test_measurement_matrix_cache_is_bounded():
    design = flexarm.FlexibleArm([flexarm.Link(length=1.0, density=2.0, rigidity=50.0)], modes=1)
    for i in range(loop._CQ_CACHE_SIZE + 5):
        plant = flexarm.FlexibleArm([flexarm.Link(length=1.0, density=2.0, rigidity=50.0 + i)], modes=2)
        loop.measurement_matrix(design, plant)
    assert len(loop._CQ_CACHE) == loop._CQ_CACHE_SIZE


def test_value_key_is_exact():
    assert loop._value_key(0.0) != loop._value_key(-0.0)
    assert loop._value_key(np.array([1.0, 2.0])) != loop._value_key(np.array([1.0, np.nextafter(2.0, 3.0)]))
    assert loop._value_key(np.array([1.0])) != loop._value_key(np.array([[1.0]]))
    with pytest.raises(loop._Unkeyable):
        loop._value_key(object())


@pytest.mark.parametrize("params", [dict(omega0=20.0, dt=5e-4), dict(omega0=55.0, dt=1e-3, extended_states=2, b0=0.4)])
def test_eso_discrete_cached_equals_computed(params):
    obs = eso_mod.LinearESO(**params)
    direct = obs._zoh_uncached()
    got = obs.discrete()
    again = eso_mod.LinearESO(**params).discrete()  # an equal observer: served from the cache
    for a, b, c in zip(direct, got, again):
        assert np.array_equal(a, b) and np.array_equal(a, c)
    assert eso_mod._zoh_matrices.cache_info().hits >= 1
    got.Phi[:] = 0.0  # a copy: the cache is untouched
    assert np.array_equal(obs.discrete().Phi, direct[0])
    # physics: Phi = exp(A dt) of the integrator chain is upper triangular with dt^k / k! on the k-th diagonal
    n, dt = obs.n_states, obs.dt
    for k in range(n):
        assert np.allclose(np.diagonal(direct[0], k), dt**k / np.prod(np.arange(1, k + 1)), rtol=1e-12)


def test_eso_cache_misses_on_new_bandwidth():
    a = eso_mod.LinearESO(omega0=20.0, dt=5e-4).discrete()
    b = eso_mod.LinearESO(omega0=20.5, dt=5e-4).discrete()
    assert eso_mod._zoh_matrices.cache_info().currsize == 2
    assert not np.array_equal(a.Lc, b.Lc)


def test_gauss_legendre_once_and_read_only():
    xg, wg = modes_mod._gauss_legendre(modes_mod._QUAD_POINTS)
    ref_x, ref_w = np.polynomial.legendre.leggauss(modes_mod._QUAD_POINTS)
    assert np.array_equal(xg, ref_x) and np.array_equal(wg, ref_w)
    assert not xg.flags.writeable
    assert np.isclose(wg.sum(), 2.0, rtol=1e-14)  # integrates 1 exactly on [-1, 1]


@pytest.mark.parametrize("save_every,control_every", [(1, 1), (2, 1), (1, 2)])
def test_saved_reference_is_the_trajectory_at_the_saved_times(save_every, control_every):
    arm = flexarm.cases.geared_two_link()
    ctrl = flexarm.controllers.from_paper("pd", arm)
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(50.0, 50.0))
    res = flexarm.simulate(arm, ctrl, traj, duration=0.02, save_every=save_every, control_every=control_every)
    assert np.array_equal(res.theta_d, traj.evaluate(res.t)[0])
    assert res.theta_d.flags.c_contiguous


def test_simulate_unchanged_by_warm_caches():
    """A run with the caches warm (a sweep's second case) is bit for bit the run with them cold."""
    arm = flexarm.cases.geared_two_link()
    plant = arm.with_payload_increase(0.5)  # the design model's controller on a heavier plant
    ctrl = flexarm.controllers.from_paper("adrc-npd", arm)
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(50.0, 50.0))
    cold = flexarm.simulate(arm, ctrl, traj, duration=0.05, plant=plant)
    assert len(loop._CQ_CACHE) == 1 and eso_mod._zoh_matrices.cache_info().currsize >= 1
    warm = flexarm.simulate(arm, ctrl, traj, duration=0.05, plant=plant)
    for name in ("theta", "q", "tau_applied", "eso", "theta_d"):
        assert np.array_equal(getattr(cold, name), getattr(warm, name)), name


def test_loop_plan_memo_is_the_computed_plan():
    from flexarm.simulation import _loopgen

    arm = flexarm.cases.geared_two_link()
    ctrl = flexarm.controllers.from_paper("adrc-pd", arm)
    setup = loop.prepare(arm, ctrl, flexarm.trajectories.Step(final=[0.0, 0.0]), duration=0.01)
    names = [tuple(a) for a in setup.part_arrays]
    memo = _loopgen.loop_plan(ctrl, names)
    assert _loopgen.loop_plan(ctrl, names) is memo  # served from the memo
    assert memo == _loopgen._loop_plan(ctrl, names)
    # another composition (different fast law) must not get this plan
    other = flexarm.controllers.from_paper("pd", arm)
    setup2 = loop.prepare(arm, other, flexarm.trajectories.Step(final=[0.0, 0.0]), duration=0.01)
    plan2 = _loopgen.loop_plan(other, [tuple(a) for a in setup2.part_arrays])
    assert plan2.key != memo.key
