"""Actuator limits (flexarm.simulation.actuation): saturation and rate limits respected, ESO fed the applied torque."""

from math import pi

import numpy as np
import pytest
from conftest import stiff_geared_arm

import flexarm
from flexarm.simulation.actuation import Actuators
from flexarm.control.composite import from_paper
from flexarm.control.trajectories import Maneuver


@pytest.fixture(scope="module")
def arm():
    return stiff_geared_arm()


FAST = Maneuver(final=(pi / 3, pi / 4), speed=(50.0, 50.0))


@pytest.mark.parametrize("name", ["pd", "adrc-pd", "adrc-npd"])
def test_saturation_and_rate_limit_respected(arm, name):
    ctrl = from_paper(name, arm, mu_resolution=19)
    limit, rate = (12.0, 6.0), 400.0
    res = flexarm.simulate(arm, ctrl, FAST, duration=2.0, control_every=2, actuators=Actuators(torque_limit=limit,
                                                                                                torque_rate_limit=rate))
    tau = res.tau_applied
    assert np.all(np.abs(tau) <= np.array(limit) * (1 + 1e-12))
    Tc = res.control_period
    assert np.abs(np.diff(tau, axis=0)).max() <= rate * Tc * (1 + 1e-9)
    assert np.abs(tau[0]).max() <= rate * Tc * (1 + 1e-9)  # from rest (zero torque before the start)
    # the limits are active (the unlimited loop asks for much more), and the held torque is piecewise constant
    free = flexarm.simulate(arm, ctrl, FAST, duration=2.0, control_every=2)
    assert np.abs(free.tau_applied).max() > 3 * max(limit)
    np.testing.assert_array_equal(tau[1::2], tau[0:-1:2])
    # metrics report the applied torque
    assert max(m["peak_torque"] for m in res.metrics()) <= max(limit) * (1 + 1e-12)


def test_eso_fed_applied_torque_does_not_wind_up(arm):
    # torque limit of 10 N m, far below the ~900 N m the fast maneuver asks for
    act = Actuators(torque_limit=10.0)
    out = {}
    for eso_input in ("applied", "commanded"):
        ctrl = from_paper("adrc-pd", arm, eso_input=eso_input, mu_resolution=19)
        res = flexarm.simulate(arm, ctrl, FAST, duration=6.0, actuators=act)
        out[eso_input] = res.metrics()
    applied, commanded = out["applied"], out["commanded"]
    # fed the applied torque, the loop recovers: both joints settle within 2 % before the end
    assert all(np.isfinite(m["settling_time"]) for m in applied)
    # fed the commanded torque, the observer winds up: overshoots of hundreds of % and no settling
    assert all(not np.isfinite(m["settling_time"]) for m in commanded)
    for a, c in zip(applied, commanded):
        assert a["overshoot"] < 0.5 * c["overshoot"]


def test_limits_off_reproduce_the_unlimited_loop(arm):
    ctrl = from_paper("adrc-npd", arm, mu_resolution=19)
    a = flexarm.simulate(arm, ctrl, FAST, duration=0.5)
    b = flexarm.simulate(arm, ctrl, FAST, duration=0.5, actuators=Actuators(torque_limit=1e9, torque_rate_limit=1e12))
    np.testing.assert_allclose(b.theta, a.theta, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(a.tau_applied, a.tau_s + a.tau_f)


@pytest.mark.parametrize("kwargs, field", [
    ({"torque_limit": 0.0}, "torque_limit"), ({"torque_limit": -5.0}, "torque_limit"),
    ({"torque_rate_limit": float("inf")}, "torque_rate_limit"), ({"torque_limit": (1.0, -1.0)}, r"torque_limit\[1\]"),
])
def test_bad_actuator_settings_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Actuators(**kwargs)


def test_per_joint_limits_need_one_entry_per_joint(arm):
    ctrl = from_paper("pd", arm, mu_resolution=19)
    with pytest.raises(ValueError, match="torque_limit must have 2 entries"):
        flexarm.simulate(arm, ctrl, FAST, duration=0.1, actuators=Actuators(torque_limit=(1.0, 2.0, 3.0)))


def test_eso_input_is_validated(arm):
    with pytest.raises(ValueError, match="eso_input"):
        from_paper("adrc-pd", arm, eso_input="estimated", mu_resolution=19)


def test_actuator_kernels_against_the_definition_of_the_limits():
    # the compiled actuator (rate limit from the previous applied torque, then saturation) and the limit-aware
    # shortfall it adds for the observer, against the definitions written out here, on random commands that
    # cover every branch: within reach, rising and falling faster than the rate limit, beyond saturation
    from flexarm.simulation import _kernels as sk

    rng = np.random.default_rng(8)
    Tc, n = 1e-3, 4
    seen = set()
    for _ in range(400):
        prev = rng.uniform(-10, 10, size=n)
        tau_max = rng.uniform(2, 12, size=n)
        rate = rng.uniform(1e3, 2e4, size=n)
        tau_s, tau_f = rng.uniform(-20, 20, size=n), rng.uniform(-5, 5, size=n)
        cmd = tau_s + tau_f
        step = rate * Tc
        want = np.clip(np.clip(cmd, prev - step, prev + step), -tau_max, tau_max)
        seen |= {("rise" if c - p > s else "fall" if c - p < -s else "in") + ("-sat" if abs(w) == m else "")
                 for c, p, s, w, m in zip(cmd, prev, step, want, tau_max)}
        for aware in (False, True):
            tau, dtau0 = prev.copy(), rng.normal(size=n)
            dtau = dtau0.copy()
            sk.actuate_k(True, aware, tau_s, tau_f, tau, tau_max, rate, Tc, dtau)
            np.testing.assert_array_equal(tau, want)
            # the observer is told what was applied: the shortfall applied - command is added, never subtracted
            np.testing.assert_allclose(dtau, dtau0 + (want - cmd) if aware else dtau0, rtol=0, atol=1e-12)
        # the controller's slow torque brought within reach first (limit-aware controllers)
        ts, dtau = tau_s.copy(), np.zeros(n)
        sk.limit_slow_k(ts, prev, tau_max, rate, Tc, dtau)
        lim = np.clip(np.clip(tau_s, prev - step, prev + step), -tau_max, tau_max)
        np.testing.assert_array_equal(ts, lim)
        np.testing.assert_allclose(dtau, lim - tau_s, rtol=0, atol=1e-12)
    assert {"in", "rise", "fall", "rise-sat", "fall-sat"} <= seen
