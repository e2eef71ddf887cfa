"""Controller construction (flexarm.controllers): LQR gain schedule over the configuration, options."""

from math import pi

import numpy as np
import pytest
from conftest import stiff_geared_arm

import flexarm
from flexarm.control.composite import from_paper, lqr_gain, scheduled_gain
from flexarm.model.timescale import fast_subsystem


def _designed_at(arm, ctrl, theta):
    fs = fast_subsystem(arm, theta, ctrl.mu)
    return fs, lqr_gain(fs.A, fs.B, np.diag(ctrl.lqr_Q), np.diag(ctrl.lqr_R))


@pytest.fixture(scope="module")
def arm():
    return stiff_geared_arm()


def test_schedule_equals_the_lqr_at_its_grid_points(arm):
    ctrl = from_paper("adrc-pd", arm, lqr_schedule=8, mu_resolution=19)
    assert ctrl.K_f_schedule.shape == (8, 2, 2 * arm.n_modes)
    for g in range(8):
        theta = np.array([1.234, 2 * pi * g / 8])  # theta_1 must not matter
        _, K = _designed_at(arm, ctrl, theta)
        np.testing.assert_allclose(scheduled_gain(ctrl, theta), K, rtol=1e-10, atol=1e-12)
        # periodic in theta_2
        np.testing.assert_allclose(scheduled_gain(ctrl, theta + [0, 2 * pi]), K, rtol=1e-10, atol=1e-12)


def test_schedule_interpolation_converges_at_second_order(arm):
    errs = []
    for G in (12, 36):
        ctrl = from_paper("adrc-pd", arm, lqr_schedule=G, mu_resolution=19)
        theta = np.array([0.0, 1.0 + pi / G])  # off the grid
        _, K = _designed_at(arm, ctrl, theta)
        errs.append(np.linalg.norm(scheduled_gain(ctrl, theta) - K) / np.linalg.norm(K))
    assert errs[0] < 0.02
    assert errs[0] / errs[1] > 0.8 * 9  # grid 3x finer -> error ~9x smaller (linear interpolation)


def test_scheduled_gain_is_closer_to_the_local_design_than_the_fixed_gain():
    for arm in (stiff_geared_arm(), flexarm.cases.liu2018()):
        ctrl = from_paper("adrc-npd", arm, lqr_schedule=36, mu_resolution=19)
        theta = np.array([0.0, 2.6])
        fs, K = _designed_at(arm, ctrl, theta)
        e_sched = np.linalg.norm(scheduled_gain(ctrl, theta) - K)
        e_fixed = np.linalg.norm(ctrl.K_f - K)
        assert e_sched < 0.1 * e_fixed
        # the scheduled fast loop is stable there
        assert np.linalg.eigvals(fs.A - fs.B @ scheduled_gain(ctrl, theta)).real.max() < 0


def test_no_schedule_is_the_fixed_gain(arm):
    ctrl = from_paper("adrc-pd", arm, mu_resolution=19)
    assert ctrl.lqr_schedule is None
    np.testing.assert_array_equal(scheduled_gain(ctrl, [0.0, 2.0]), ctrl.K_f)


@pytest.mark.parametrize("value", [1, 0, 2.5, "many"])
def test_bad_schedule_names_the_field(arm, value):
    with pytest.raises(ValueError, match="lqr_schedule"):
        from_paper("adrc-pd", arm, lqr_schedule=value, mu_resolution=19)


def test_schedule_needs_a_two_link_arm(arm3):
    with pytest.raises(ValueError, match="lqr_schedule.*two-link"):
        from_paper("adrc-pd", arm3, lqr_schedule=12, mu_resolution=7)


@pytest.mark.parametrize("hub", [0.3, 4.0])
def test_pd_baseline_on_a_rigid_link_has_the_error_dynamics_s2_plus_kd_s_plus_kp(hub):
    # the PD baseline's torque gains are kp, kd times the joint inertia at the initial configuration, so on a
    # (practically) rigid single link, J theta'' = K_P e + K_D e', the joint loop's characteristic polynomial is
    # s^2 + kd s + kp whatever J is: J = hub + rod + tip, computed here from the link's data.  The slow loop
    # alone (fast=False); its two slowest poles give the polynomial (a double root itself is ill-conditioned)
    from flexarm.analysis.linearization import linearize_closed_loop

    link = flexarm.Link(length=1.0, density=2.0, rigidity=1e6, tip_mass=0.5)
    rigid = flexarm.FlexibleArm([link], modes=1, hub_inertia=[hub])
    J = hub + link.density * link.length**3 / 3.0 + link.tip_mass * link.length**2
    ctrl = from_paper("pd", rigid, mu_resolution=5, fast=False)
    assert ctrl.torque_kp[0] == pytest.approx(ctrl.kp[0] * J, rel=1e-6)
    assert ctrl.torque_kd[0] == pytest.approx(ctrl.kd[0] * J, rel=1e-6)
    lam = np.array([r["real"] + 1j * r["imag"] for r in linearize_closed_loop(ctrl, [0.0]).table()])
    slow = lam[np.argsort(np.abs(lam))[:2]]
    coeffs = np.real(np.poly(slow))
    np.testing.assert_allclose(coeffs, [1.0, ctrl.kd[0], ctrl.kp[0]], rtol=1e-3)
