"""Tests for flexarm.simulation.metrics on synthetic signals with known answers."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from flexarm.simulation import metrics as M


def second_order_step(t, zeta, wn):
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), 0 < zeta < 1."""
    wd = wn * math.sqrt(1.0 - zeta**2)
    phi = math.acos(zeta)
    return 1.0 - np.exp(-zeta * wn * t) / math.sqrt(1.0 - zeta**2) * np.sin(wd * t + phi)


def exact_settling_time(zeta, wn, band):
    """Last crossing of |y - 1| = band, located by brute force + root finding."""
    t = np.linspace(0.0, 40.0 / (zeta * wn), 400_001)
    e = np.abs(second_order_step(t, zeta, wn) - 1.0) - band
    k = np.flatnonzero(e > 0)[-1]
    return brentq(
        lambda s: abs(second_order_step(np.array(s), zeta, wn) - 1.0) - band, t[k], t[k + 1],
        xtol=1e-13,
    )


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_overshoot_of_damped_second_order(zeta):
    wn = 3.0
    t = np.linspace(0.0, 10.0, 20_001)
    y = second_order_step(t, zeta, wn)
    initial, final = 0.3, 1.3  # shifted copy: theta = 0.3 + y
    os_ = M.overshoot(t, 0.3 + y, initial, final)
    expected = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))
    assert isinstance(os_, float)
    assert os_ == pytest.approx(expected, rel=1e-5)


def test_overshoot_direction_of_motion_and_vector_output():
    t = np.linspace(0.0, 10.0, 20_001)
    y = second_order_step(t, 0.4, 2.0)
    amp1, amp2 = 2.0, -0.5  # joint 2 moves downwards
    theta = np.column_stack([amp1 * y, 1.0 + amp2 * y])
    os_ = M.overshoot(t, theta, initial=(0.0, 1.0), final=(amp1, 1.0 + amp2))
    expected = 100.0 * math.exp(-0.4 * math.pi / math.sqrt(1.0 - 0.4**2))
    assert os_.shape == (2,)
    np.testing.assert_allclose(os_, [expected, expected], rtol=1e-5)


@pytest.mark.parametrize("zeta", [0.3, 0.6])
def test_overshoot_of_a_downward_step_from_the_closed_form(zeta):
    # a step from 0.8 down to -0.4: the response passes the target *below* it by the closed-form
    # fraction exp(-zeta pi / sqrt(1 - zeta^2)) of the 1.2 rad amplitude; excursions above the target
    # (there are none after the start) must not count, and the mirrored upward step gives the same value
    wn = 2.5
    t = np.linspace(0.0, 12.0, 24_001)
    y = second_order_step(t, zeta, wn)
    theta = 0.8 - 1.2 * y
    expected = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))
    assert M.overshoot(t, theta, 0.8, -0.4) == pytest.approx(expected, rel=1e-5)
    assert M.overshoot(t, -theta, -0.8, 0.4) == pytest.approx(expected, rel=1e-5)
    # a downward move that approaches monotonically from above has no overshoot, however far it started
    assert M.overshoot(t, -0.4 + 1.2 * np.exp(-t), 0.8, -0.4) == 0.0


def test_joint_metrics_of_a_return_move():
    # joint_metrics on a move back towards zero (negative amplitude): the same overshoot as the step up
    t = np.linspace(0.0, 20.0, 8001)
    y = second_order_step(t, 0.5, 2.0)
    initial = np.array([math.pi / 3, 0.2])
    final = np.array([0.0, -0.3])
    theta = initial[None, :] + y[:, None] * (final - initial)[None, :]
    w = np.zeros((t.size, 2))
    tau = np.ones((t.size, 2))
    rows = M.joint_metrics(t, theta, np.tile(final, (t.size, 1)), initial, final, (1.0, 1.0), w, tau)
    expected_os = 100.0 * math.exp(-0.5 * math.pi / math.sqrt(0.75))
    for r in rows:
        assert r["overshoot"] == pytest.approx(expected_os, rel=1e-4)
        assert r["settling_time"] == pytest.approx(exact_settling_time(0.5, 2.0, 0.02), abs=1e-3)


def test_overshoot_zero_without_passing_target_and_nan_for_zero_amplitude():
    t = np.linspace(0.0, 5.0, 501)
    theta = 1.0 - np.exp(-t)  # monotone approach, undershoots a lot at start
    assert M.overshoot(t, theta, 0.0, 1.0) == 0.0
    # going backwards first (wrong direction) is not an overshoot
    theta2 = np.concatenate([-0.3 * np.ones(100), 1.0 - np.exp(-t[100:])])
    assert M.overshoot(t, theta2, 0.0, 1.0) == 0.0
    assert math.isnan(M.overshoot(t, theta, 1.0, 1.0))


@pytest.mark.parametrize("zeta, band", [(0.3, 0.02), (0.6, 0.02), (0.5, 0.05)])
def test_settling_time_of_damped_second_order(zeta, band):
    wn = 2.0
    t = np.linspace(0.0, 30.0, 6001)  # coarse grid (dt = 5 ms)
    y = second_order_step(t, zeta, wn)
    ts = M.settling_time(t, y, 0.0, 1.0, band=band)
    exact = exact_settling_time(zeta, wn, band)
    # linear interpolation of the crossing: error << dt
    assert ts == pytest.approx(exact, abs=1e-4)
    ts_grid = M.settling_time(t, y, 0.0, 1.0, band=band, interpolate=False)
    assert exact <= ts_grid <= exact + 0.005 + 1e-12
    # classical envelope estimate 4/(zeta wn) is in the right ball-park
    if band == 0.02:
        assert 0.5 < ts / (4.0 / (zeta * wn)) < 1.5


def test_settling_time_scales_with_amplitude_and_direction():
    t = np.linspace(0.0, 30.0, 6001)
    y = second_order_step(t, 0.3, 2.0)
    ref = M.settling_time(t, y, 0.0, 1.0)
    ts = M.settling_time(t, np.column_stack([2.0 - 3.0 * y, 5 * y]), (2.0, 0.0), (-1.0, 5.0))
    np.testing.assert_allclose(ts, [ref, ref], rtol=1e-12)


def test_settling_time_never_settles_and_settled_from_start():
    t = np.linspace(0.0, 10.0, 1001)
    persistent = 1.0 + 0.1 * np.sin(5.0 * t)  # 10 % oscillation forever
    assert math.isnan(M.settling_time(t, persistent, 0.0, 1.0))
    drifting = np.linspace(0.0, 0.5, t.size)  # never reaches the target
    assert math.isnan(M.settling_time(t, drifting, 0.0, 1.0))
    inside = 1.0 + 0.001 * np.sin(t)
    assert M.settling_time(t + 2.0, inside, 0.0, 1.0) == pytest.approx(2.0)
    # a single excursion at the very end -> NaN
    late = np.ones_like(t)
    late[-1] = 1.5
    assert math.isnan(M.settling_time(t, late, 0.0, 1.0))


def test_settling_time_simple_interpolation_case():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    theta = np.array([0.0, 0.5, 0.99, 1.0])  # enters the 2 % band (>= 0.98) between 1 and 2
    ts = M.settling_time(t, theta, 0.0, 1.0)
    assert ts == pytest.approx(1.0 + (0.98 - 0.5) / (0.99 - 0.5))


def test_settling_time_band_validation():
    t = np.linspace(0.0, 1.0, 11)
    with pytest.raises(ValueError, match="band"):
        M.settling_time(t, t, 0.0, 1.0, band=0.0)
    with pytest.raises(ValueError, match="band"):
        M.settling_time(t, t, 0.0, 1.0, band=math.nan)


def test_rms_error_known_values():
    t = np.linspace(0.0, 2.0 * math.pi, 10_000, endpoint=False)
    theta_d = np.column_stack([np.sin(t), np.zeros_like(t)])
    theta = np.column_stack([np.zeros_like(t), np.full_like(t, 0.25)])
    rms = M.rms_error(theta_d, theta)
    np.testing.assert_allclose(rms, [1.0 / math.sqrt(2.0), 0.25], rtol=1e-10)
    assert M.rms_error(np.array([3.0, -3.0]), np.zeros(2)) == pytest.approx(3.0)
    # integral form agrees for a dense uniform grid
    tt = np.linspace(0.0, 1.0, 2001)
    val = M.rms_error(tt, np.zeros_like(tt), t=tt)
    assert val == pytest.approx(1.0 / math.sqrt(3.0), rel=1e-6)
    with pytest.raises(ValueError, match="theta"):
        M.rms_error(np.zeros((5, 2)), np.zeros((5, 3)))


def test_deflection_metrics():
    t = np.linspace(0.0, 4.0, 4001)
    w = np.column_stack([
        np.where(t <= 1.0, 0.05 * np.sin(2 * np.pi * t), 0.01 * np.sin(2 * np.pi * 5 * t)),
        -0.2 * np.ones_like(t),
    ])
    np.testing.assert_allclose(M.peak_deflection(w), [0.05, 0.2], rtol=1e-6)
    rms = M.rms_deflection(w)
    assert rms[1] == pytest.approx(0.2)
    res_rms, res_pk = M.residual_vibration(t, w, after=1.0)
    np.testing.assert_allclose(res_rms, [0.01 / math.sqrt(2.0), 0.2], rtol=1e-3)
    np.testing.assert_allclose(res_pk, [0.01, 0.2], rtol=1e-6)
    r, p = M.residual_vibration(t, w, after=10.0)
    assert np.all(np.isnan(r)) and np.all(np.isnan(p))


def test_torque_metrics():
    t = np.linspace(0.0, 2.0, 2001)
    tau = np.column_stack([3.0 * np.ones_like(t), -4.0 * t])
    np.testing.assert_allclose(M.peak_torque(tau), [3.0, 8.0])
    eff = M.control_effort(t, tau)
    # int 9 dt = 18 ; int 16 t^2 dt = 16 * 8 / 3
    np.testing.assert_allclose(eff, [18.0, 16.0 * 8.0 / 3.0], rtol=1e-6)
    with pytest.raises(ValueError, match="tau"):
        M.control_effort(t, tau[:-1])


def test_joint_metrics_keys_and_values():
    t = np.linspace(0.0, 20.0, 8001)
    y = second_order_step(t, 0.5, 2.0)
    final = np.array([math.pi / 3, math.pi / 4])
    theta = y[:, None] * final[None, :]
    theta_d = np.tile(final, (t.size, 1))
    w = np.column_stack([0.01 * np.exp(-t), 0.02 * np.exp(-t)])
    tau = np.column_stack([np.ones_like(t), 2.0 * np.ones_like(t)])
    rows = M.joint_metrics(t, theta, theta_d, (0.0, 0.0), final, (1.0, 2.0), w, tau)
    assert [r["joint"] for r in rows] == [1, 2]
    assert set(rows[0]) == {
        "joint", "overshoot", "settling_time", "rms_error", "peak_deflection",
        "rms_deflection", "residual_vibration", "residual_peak", "peak_torque",
        "control_effort",
    }
    assert set(rows[0]) == set(M.METRIC_UNITS)
    expected_os = 100.0 * math.exp(-0.5 * math.pi / math.sqrt(0.75))
    for r, f in zip(rows, final):
        assert r["overshoot"] == pytest.approx(expected_os, rel=1e-4)
        assert r["settling_time"] == pytest.approx(exact_settling_time(0.5, 2.0, 0.02), abs=1e-3)
        assert r["rms_error"] == pytest.approx(f * math.sqrt(np.mean((1 - y) ** 2)))
        assert all(isinstance(v, float) for k, v in r.items() if k != "joint")
    # residual window starts at max(end_time) = 2 s for both links
    assert rows[0]["residual_peak"] == pytest.approx(0.01 * math.exp(-2.0), rel=1e-2)
    assert rows[1]["residual_peak"] == pytest.approx(0.02 * math.exp(-2.0), rel=1e-2)
    assert rows[1]["peak_deflection"] == pytest.approx(0.02)
    assert rows[1]["peak_torque"] == pytest.approx(2.0)
    assert rows[1]["control_effort"] == pytest.approx(4.0 * 20.0)
    with pytest.raises(ValueError, match="tip_deflection"):
        M.joint_metrics(t, theta, theta_d, 0.0, final, 1.0, w[:, :1], tau)
    with pytest.raises(ValueError, match="end_time"):
        M.joint_metrics(t, theta, theta_d, 0.0, final, (1.0, 2.0, 3.0), w, tau)


def test_nan_signals_propagate():
    t = np.linspace(0.0, 1.0, 11)
    theta = np.linspace(0.0, 1.0, 11)
    theta[-1] = np.nan
    assert math.isnan(M.overshoot(t, theta, 0.0, 1.0))
    assert math.isnan(M.settling_time(t, theta, 0.0, 1.0))
