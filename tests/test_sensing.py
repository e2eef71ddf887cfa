"""Sensor models (flexarm.simulation.sensing): quantisation, noise statistics, exact delay, reproducibility, inputs."""

import dataclasses
from math import pi

import numpy as np
import pytest
from conftest import stiff_geared_arm

import flexarm
from flexarm.control.composite import from_paper
from flexarm.control.contract import Controller
from flexarm.simulation.sensing import Sensors
from flexarm.control.trajectories import Maneuver


@pytest.fixture(scope="module")
def arm():
    return stiff_geared_arm()


@pytest.fixture(scope="module")
def ctrl(arm):
    return from_paper("adrc-npd", arm, mu_resolution=19)


TRAJ = Maneuver(final=(pi / 3, pi / 4), speed=(5.0, 5.0))


def test_encoder_quantisation_levels_visible(arm, ctrl):
    counts = 1024
    res = flexarm.simulate(arm, ctrl, TRAJ, duration=1.0, sensors=Sensors(encoder_counts=counts))
    quantum = 2 * pi / counts
    levels = res.theta_measured / quantum
    # every measured angle is a whole number of counts, within half a count of the true angle
    assert np.abs(levels - np.round(levels)).max() < 1e-9
    assert np.abs(res.theta_measured - res.theta).max() <= 0.5 * quantum * (1 + 1e-9)
    # and the signal really is a staircase: as many distinct levels as counts travelled (+1)
    travelled = np.round(np.abs(res.theta_measured[-1] - res.theta_measured[0]) / quantum)
    distinct = [np.unique(np.round(levels[:, i])).size for i in range(2)]
    assert all(d >= t for d, t in zip(distinct, travelled))
    assert all(d < res.n_samples / 5 for d in distinct)  # far fewer levels than samples


def test_ideal_sensors_measure_the_true_state(arm, ctrl):
    res = flexarm.simulate(arm, ctrl, TRAJ, duration=0.3)
    np.testing.assert_array_equal(res.theta_measured, res.theta)
    np.testing.assert_allclose(res.q_measured, res.q, rtol=0, atol=1e-15)


def test_noise_statistics_as_requested(arm, ctrl):
    s_theta, s_q = 2e-4, 5e-5
    res = flexarm.simulate(arm, ctrl, TRAJ, duration=2.0, sensors=Sensors(angle_noise=s_theta, deflection_noise=s_q, seed=7))
    for err, sigma in ((res.theta_measured - res.theta, s_theta), (res.q_measured - res.q, s_q)):
        N = err.shape[0]
        std = err.std(axis=0)
        # sample std of N Gaussian samples: relative standard error 1/sqrt(2N) ~ 0.5 %
        np.testing.assert_allclose(std, sigma, rtol=5 / np.sqrt(2 * N))
        assert np.all(np.abs(err.mean(axis=0)) < 5 * sigma / np.sqrt(N))
        # white: lag-1 autocorrelation ~ N(0, 1/N)
        for c in range(err.shape[1]):
            e = err[:, c] - err[:, c].mean()
            assert abs(np.dot(e[1:], e[:-1]) / np.dot(e, e)) < 5 / np.sqrt(N)
        # independent channels
        cc = np.corrcoef(err.T)
        assert np.abs(cc - np.eye(cc.shape[0])).max() < 5 / np.sqrt(N)


def test_noise_is_seeded_and_reproducible(arm, ctrl):
    run = lambda seed: flexarm.simulate(arm, ctrl, TRAJ, duration=0.3,  # noqa: E731
                                        sensors=Sensors(angle_noise=1e-4, deflection_noise=1e-5, seed=seed))
    a, b, c = run(3), run(3), run(4)
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(a.theta_measured, b.theta_measured)
    assert np.abs(a.theta_measured - c.theta_measured).max() > 1e-5


@pytest.mark.parametrize("delay", [1, 3])
def test_delay_is_exact_in_samples(arm, delay):
    # the fast LQR of this arm tolerates only ~1 ms of delay (docs/robustness.md); test the measurement path
    # with the slow loop alone so that the runs stay bounded: the paper's ADRC-NPD with zero fast-loop gains
    # (tau_f = 0 exactly), which runs on the paper's compiled loop
    paper = from_paper("adrc-npd", arm, mu_resolution=19)
    ctrl = Controller(name="adrc-npd-slow-only", design_arm=arm, prefilter=paper.prefilter, estimator=paper.estimator,
                      slow_law=paper.slow_law, decoupling=paper.decoupling,
                      fast_law=dataclasses.replace(paper.fast_law, gains=np.zeros_like(paper.fast_law.gains)))
    res = flexarm.simulate(arm, ctrl, TRAJ, duration=0.5, sensors=Sensors(delay=delay))
    # the controller at sample k received the state of sample k - delay (the first one before that)
    np.testing.assert_array_equal(res.theta_measured[delay:], res.theta[:-delay])
    np.testing.assert_array_equal(res.theta_measured[:delay], np.repeat(res.theta[:1], delay, axis=0))
    np.testing.assert_array_equal(res.q_measured[delay:], res.q[:-delay])
    np.testing.assert_array_equal(res.tau_f, 0.0)
    # a delay with control every 2 steps counts control samples, not integration steps
    res2 = flexarm.simulate(arm, ctrl, TRAJ, duration=0.5, control_every=2, sensors=Sensors(delay=delay))
    k = 2 * delay
    held = res2.theta_measured[k::2]
    np.testing.assert_array_equal(held, res2.theta[: res2.n_samples - k : 2][: held.shape[0]])


def test_delay_changes_the_closed_loop(arm, ctrl):
    a = flexarm.simulate(arm, ctrl, TRAJ, duration=1.0)
    b = flexarm.simulate(arm, ctrl, TRAJ, duration=1.0, sensors=Sensors(delay=1))
    assert np.abs(a.theta - b.theta).max() > 1e-5
    # and enough delay destabilises the fast loop (phase lag at the ~280 rad/s vibration modes)
    with pytest.raises(flexarm.SimulationDiverged):
        flexarm.simulate(arm, ctrl, TRAJ, duration=1.0, sensors=Sensors(delay=4))


@pytest.mark.parametrize("kwargs, field", [
    ({"encoder_counts": 2}, "encoder_counts"), ({"encoder_counts": 10.5}, "encoder_counts"),
    ({"angle_noise": -1e-3}, "angle_noise"), ({"deflection_noise": float("nan")}, "deflection_noise"),
    ({"delay": -1}, "delay"), ({"delay": 1.5}, "delay"), ({"seed": -2}, "seed"),
])
def test_bad_sensor_settings_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Sensors(**kwargs)


def test_sensors_are_keyword_only_and_frozen():
    with pytest.raises(TypeError):
        Sensors(4096)  # noqa
    s = Sensors(encoder_counts=4096)
    with pytest.raises(AttributeError):
        s.delay = 2


def test_simulate_rejects_a_wrong_sensors_object(arm, ctrl):
    with pytest.raises(ValueError, match="sensors"):
        flexarm.simulate(arm, ctrl, TRAJ, duration=0.1, sensors={"delay": 1})
