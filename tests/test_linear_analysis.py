"""Linearised composite closed loop vs the nonlinear sampled-data simulation."""

import numpy as np
import pytest

import flexarm
from flexarm.controllers import from_paper
from flexarm.linear_analysis import linearize_closed_loop, plant_linearization


@pytest.fixture(scope="module")
def arm():
    return flexarm.cases.liu2018()


def test_plant_linearization_matches_finite_differences(arm):
    theta0 = np.array([0.2, 0.9])
    A, B, _ = plant_linearization(arm, theta0)
    N = arm.n_coordinates
    x0 = arm.configuration(theta0)
    h = 1e-6
    for j in range(N):
        e = np.zeros(N)
        e[j] = h
        col = (arm.accelerations(x0 + e, np.zeros(N), np.zeros(2)) - arm.accelerations(x0 - e, np.zeros(N), np.zeros(2))) / (2 * h)
        np.testing.assert_allclose(A[N:, j], col, rtol=1e-5, atol=1e-6 * np.abs(A[N:]).max())
    tau = np.array([1.0, 0.0])
    np.testing.assert_allclose(B[N:, 0], arm.accelerations(x0, np.zeros(N), tau), rtol=1e-10)


def test_sampled_linearization_predicts_the_simulated_growth_rate(arm):
    # ADRC-PD with the paper's settings on the substitute arm: the linearisation predicts a
    # growing oscillation; a tiny perturbation in the nonlinear simulation grows at that rate
    ctrl = from_paper("adrc-pd", arm, rate_source="true", mu_resolution=19)
    lin = linearize_closed_loop(ctrl, [0.0, 0.0], sampled=True)
    lead = lin.table()[0]
    assert lead["real"] > 0
    x0 = arm.configuration([0.0, 0.0])
    x0[2] = 1e-7
    res = flexarm.simulate(arm, ctrl, flexarm.trajectories.Step(final=(0.0, 0.0)), duration=3.0, x0=x0)
    q = np.abs(res.q[:, 0])
    env = np.array([q[i * 1000:(i + 1) * 1000].max() for i in range(6)])  # 0.5 s windows
    measured = np.log(env[5] / env[3]) / 1.0
    assert abs(measured - lead["real"]) < 0.1 * lead["real"], (measured, lead)
    # and the oscillation frequency of the growing mode
    tail = res.q[-2000:, 0]
    spec = np.abs(np.fft.rfft(tail * np.hanning(tail.size), n=1 << 16))
    f = np.fft.rfftfreq(1 << 16, 5e-4) * 2 * np.pi
    assert abs(f[spec.argmax()] - abs(lead["imag"])) < 0.05 * abs(lead["imag"])


def test_sampled_tends_to_continuous_as_the_period_shrinks(arm):
    ctrl = from_paper("adrc-npd", arm, mu_resolution=19)
    cont = linearize_closed_loop(ctrl, [0.0, 1.2]).spectral_abscissa
    gaps = [abs(linearize_closed_loop(ctrl, [0.0, 1.2], sampled=True, dt=dt).spectral_abscissa - cont)
            for dt in (1e-3, 5e-4, 2.5e-4, 1.25e-4)]
    ratios = np.array(gaps[:-1]) / np.array(gaps[1:])
    assert np.all((ratios > 1.7) & (ratios < 2.3)), ratios  # first order in the sample period (ZOH)


def test_pd_baseline_is_stable_in_continuous_time_but_not_sampled_at_half_a_millisecond(arm):
    ctrl = from_paper("pd", arm, mu_resolution=19)
    assert linearize_closed_loop(ctrl, [0.0, 0.0]).is_stable
    sampled = linearize_closed_loop(ctrl, [0.0, 0.0], sampled=True, dt=5e-4)
    assert not sampled.is_stable
    # the unstable sampled pole sits at the Nyquist frequency: the joint-rate gain against the tiny
    # high-frequency joint inertia (1/N_thetatheta), a sampled-derivative instability
    assert abs(abs(sampled.table()[0]["imag"]) - np.pi / 5e-4) < 1e-6 * np.pi / 5e-4
    assert linearize_closed_loop(ctrl, [0.0, 0.0], sampled=True, dt=2e-5).is_stable


def test_gravity_rejected():
    arm = flexarm.cases.liu2018().replace(gravity=[0.0, -9.81])
    with pytest.raises(ValueError, match="gravity"):
        plant_linearization(arm, [0.0, 0.0])
