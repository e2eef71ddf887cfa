"""The payload-aware ADRC (flexarm.control.payload, "adrc-payload"): regressor, reference step, convergence, reduction.

Physics checks: the regressor and the inertia increment equal the arm model's own mass matrix and bias forces
differentiated with respect to the payload (an independent derivation: the model's kernels against the
point-mass kinematics of the module); the estimate converges to the true payload; with the estimate frozen at 0
the scheme is the paper's ADRC bit for bit.
"""

import dataclasses
import warnings
from math import pi

import math

import numpy as np
import pytest

import flexarm
from flexarm.control.payload import PayloadAdaptiveDecoupling, payload_mass_increment, payload_regressor
from flexarm.analysis.linearization import linearize_sampled

ARM = flexarm.cases.geared_two_link()
PAYLOAD = 24.75


def _run(ctrl, speed=2.0, payload=PAYLOAD, duration=6.0, sensors=None):
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(speed, speed))
    plant = ARM.with_payload_increase(payload) if payload else ARM
    return flexarm.simulate(ARM, ctrl, traj, duration=duration, plant=plant, sensors=sensors)


def _estimate(res):
    return np.asarray(res.signals["payload_estimate"])[:, 0]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_regressor_and_inertia_increment_are_the_models_payload_derivative(seed):
    """(M ddtheta + H)(dm) - (M ddtheta + H)(0) = dm varphi and M(dm) - M(0) = dm Delta M at q = 0 (exact: affine)."""
    rng = np.random.default_rng(seed)
    th, dth, ddth = rng.uniform(-pi, pi, 2), rng.normal(0, 2, 2), rng.normal(0, 5, 2)
    dm = 7.3
    heavy = ARM.with_payload_increase(dm)
    lengths = [k.length for k in ARM.links]
    # the joint rows at zero deflection; the modes of the heavier arm differ, the joint block does not depend on them
    x = ARM.configuration(th)
    xd = np.zeros(ARM.n_coordinates)
    xd[:2] = dth
    M0, Mh = ARM.mass_matrix(x)[:2, :2], heavy.mass_matrix(heavy.configuration(th))[:2, :2]
    H0 = ARM.bias_forces(x, xd)[:2]
    xdh = np.zeros(heavy.n_coordinates)
    xdh[:2] = dth
    Hh = heavy.bias_forces(heavy.configuration(th), xdh)[:2]
    np.testing.assert_allclose((Mh - M0) / dm, payload_mass_increment(lengths, [1, 1], th), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(((Mh @ ddth + Hh) - (M0 @ ddth + H0)) / dm,
                               payload_regressor(lengths, [1, 1], th, dth, ddth), rtol=1e-9, atol=1e-9)
    # end-effector payload only: the last tip; the tip weight is linear
    tip_only = ARM.replace(links=[ARM.links[0], dataclasses.replace(ARM.links[1], tip_mass=ARM.links[1].tip_mass + dm)])
    Mt = tip_only.mass_matrix(tip_only.configuration(th))[:2, :2]
    np.testing.assert_allclose((Mt - M0) / dm, payload_mass_increment(lengths, [0, 1], th), rtol=1e-10, atol=1e-10)


def test_compiled_step_equals_the_python_step():
    """The compiled loop and the plain-Python reference loop (the part's python_step) agree on a payload run."""
    @dataclasses.dataclass(frozen=True, kw_only=True)
    class PythonOnly(PayloadAdaptiveDecoupling):
        compiled_step = None

    fast = flexarm.controllers.build("adrc-payload", ARM)
    slow = dataclasses.replace(fast, decoupling=PythonOnly(**{f.name: getattr(fast.decoupling, f.name)
                                                              for f in dataclasses.fields(fast.decoupling)}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", flexarm.controllers.SlowPathWarning)
        rs = _run(slow, duration=0.3)
    rc = _run(fast, duration=0.3)
    assert np.ptp(_estimate(rc)) > 1.0  # the estimate moves over the run (a real comparison)
    np.testing.assert_allclose(_estimate(rs), _estimate(rc), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(rs.theta, rc.theta, rtol=0, atol=1e-10)
    np.testing.assert_allclose(rs.tau_s, rc.tau_s, rtol=1e-9, atol=1e-7)


def test_frozen_estimate_is_the_papers_scheme_bit_for_bit():
    paper = flexarm.controllers.from_paper("adrc-npd", ARM)
    frozen = flexarm.controllers.build("adrc-payload", ARM, adapt=False)
    a, b = _run(paper, duration=2.0), _run(frozen, duration=2.0)
    assert np.array_equal(a.theta, b.theta) and np.array_equal(a.tau_s, b.tau_s) and np.array_equal(a.q, b.q)
    assert np.all(_estimate(b) == 0.0)


def test_nominal_plant_estimate_stays_near_zero_and_response_is_the_papers():
    paper = flexarm.controllers.from_paper("adrc-npd", ARM)
    pay = flexarm.controllers.build("adrc-payload", ARM)
    a, b = _run(paper, payload=0.0), _run(pay, payload=0.0)
    est = _estimate(b)
    assert est.min() >= 0.0 and est.max() < 0.5  # 2 % of the payload step of section 4.2
    for ma, mb in zip(a.metrics(), b.metrics()):
        assert mb["settling_time"] == pytest.approx(ma["settling_time"], rel=0.02)
        assert mb["overshoot"] == pytest.approx(ma["overshoot"], rel=0.05, abs=0.05)


@pytest.mark.parametrize("payload", [12.0, PAYLOAD])
def test_estimate_converges_noiseless(payload):
    """omega = 2 rad/s: within 6 % of the true payload from t = 2 s on (the rigid-body regression neglects the
    flexible coupling M_thetaq ddq: least squares on the true accelerations of the same run is 3.5 % off)."""
    res = _run(flexarm.controllers.build("adrc-payload", ARM), payload=payload)
    est = _estimate(res)
    late = res.t >= 2.0
    assert np.all(np.abs(est[late] - payload) <= 0.06 * payload)
    assert abs(est[res.t <= 0.1].max()) < 0.5 * payload  # it starts from 0 and is not there at once


def test_estimate_with_sensor_noise_stays_within_bounds():
    sensors = flexarm.Sensors(angle_noise=1e-3, deflection_noise=1e-5, seed=3)
    res = _run(flexarm.controllers.build("adrc-payload", ARM), sensors=sensors)
    est = _estimate(res)
    late = res.t >= 2.0
    assert np.all(np.abs(est[late] - PAYLOAD) <= 0.10 * PAYLOAD)


def test_payload_aware_scheme_settles_where_the_papers_does_not():
    """+24.75 kg at omega = 2: the paper's ADRC-NPD does not settle joint 2 within 6 s; the payload-aware one does."""
    a = _run(flexarm.controllers.from_paper("adrc-npd", ARM)).metrics()
    b = _run(flexarm.controllers.build("adrc-payload", ARM)).metrics()
    assert not np.isfinite(a[1]["settling_time"]) or a[1]["settling_time"] > 4.0
    assert max(m["settling_time"] for m in b) < 2.5
    assert max(m["overshoot"] for m in b) < max(m["overshoot"] for m in a)


def test_linearisation_at_rest_is_the_papers_loop():
    """The estimate is a parameter of the linearised loop: at 0 the spectrum is the paper's ADRC-NPD's."""
    theta0 = (0.0, pi / 2)
    paper = linearize_sampled(flexarm.controllers.from_paper("adrc-npd", ARM), theta0)
    pay = linearize_sampled(flexarm.controllers.build("adrc-payload", ARM), theta0)
    key = lambda z: (round(z.real, 6), round(z.imag, 6))  # noqa: E731
    np.testing.assert_allclose(sorted(paper.eigenvalues, key=key), sorted(pay.eigenvalues, key=key), atol=1e-6)
    # converged estimate on the payload plant: stable too
    conv = linearize_sampled(flexarm.controllers.build("adrc-payload", ARM, initial_payload=PAYLOAD), theta0,
                             plant=ARM.with_payload_increase(PAYLOAD))
    assert conv.is_stable


@pytest.mark.parametrize("kw, field", [
    ({"payload_bounds": (10.0, 5.0)}, "payload_bounds"), ({"initial_payload": 80.0}, "initial_payload"),
    ({"prior_std": 0.0}, "prior_std"), ({"filter_bandwidth": -1.0}, "filter_bandwidth"),
    ({"forgetting_time": 0.0}, "forgetting_time"), ({"tip_weights": (1.0, 2.0, 3.0)}, "tip_weights"),
    ({"feedback": "pid"}, "feedback"), ({"adapt": "yes"}, "adapt")])
def test_bad_parameters_name_the_field(kw, field):
    with pytest.raises((ValueError, TypeError), match=field):
        flexarm.controllers.build("adrc-payload", ARM, **kw)


@pytest.mark.parametrize("kw, field", [
    ({"forgetting_time": math.nan}, "forgetting_time"), ({"forgetting_time": -math.inf}, "forgetting_time"),
    ({"forgetting_time": "1"}, "forgetting_time"), ({"forgetting_time": 1e-9}, "forgetting_time"),
    ({"prior_std": 1e60}, "prior_std"), ({"payload_bounds": (0.0, 1e60)}, r"payload_bounds\[1\]"),
    ({"torque_scale": object()}, "torque_scale"), ({"filter_bandwidth": 1e7}, "filter_bandwidth"),
    ({"tip_weights": [1.0, 1e7]}, r"tip_weights\[1\]"), ({"feedback": 1j}, "feedback")])
def test_the_payload_parameters_are_checked_before_the_papers_design(kw, field):
    from unittest import mock

    with mock.patch("flexarm.control.composite.from_paper", side_effect=AssertionError("design reached")):
        with pytest.raises((ValueError, TypeError), match=field):
            flexarm.controllers.build("adrc-payload", ARM, **kw)


def test_forgetting_time_inf_is_no_forgetting():
    # inf is the documented "no forgetting": the RLS factor lambda = exp(-T / forgetting_time) is exactly 1
    from flexarm.control.contract import RunContext

    c = flexarm.controllers.build("adrc-payload", ARM, forgetting_time=math.inf)
    assert c.decoupling.forgetting_time == math.inf
    finite = flexarm.controllers.build("adrc-payload", ARM, forgetting_time=0.5)
    T = 5e-4
    lam = {}
    for ctrl in (c, finite):
        ctx = RunContext(design_arm=ARM, control_period=T, dt=T, n_joints=ARM.n_joints, n_modes=ARM.n_modes,
                         theta0=np.zeros(ARM.n_joints), q0=np.zeros(ARM.n_modes), reference0=np.zeros((ARM.n_joints, 3)))
        lam[ctrl.decoupling.forgetting_time] = ctrl.decoupling.arrays(ctx)["par"][2]
    assert lam[math.inf] == 1.0 and lam[0.5] == pytest.approx(math.exp(-T / 0.5), rel=1e-15)


def test_converged_estimate_destabilises_the_stretched_arm_as_the_linearisation_predicts():
    """With the payload estimate converged (+24.75 kg in the decoupling law) and the paper's ESO bandwidth the
    linearised loop is unstable at theta_2 = 0 (the heavier arm's flexible mode, ~86 rad/s); a tiny perturbation
    of the nonlinear loop (estimate frozen there) grows at the predicted rate and frequency.  A lower observer
    bandwidth is stable (the tuned payload-aware design of docs/tuning.md is checked this way by the tuner)."""
    plant = ARM.with_payload_increase(PAYLOAD)
    ctrl = flexarm.controllers.build("adrc-payload", ARM, initial_payload=PAYLOAD, adapt=False)
    lin = linearize_sampled(ctrl, (0.0, 0.0), plant=plant)
    lead = lin.eigenvalues[np.argmax(lin.eigenvalues.real)]
    assert lead.real > 0.5 and 60 < abs(lead.imag) < 120
    assert linearize_sampled(flexarm.controllers.from_paper("adrc-npd", ARM), (0.0, 0.0), plant=plant).is_stable
    assert linearize_sampled(flexarm.controllers.build("adrc-payload", ARM, initial_payload=PAYLOAD, eso_omega0=10.0),
                             (0.0, 0.0), plant=plant).is_stable
    x0 = plant.configuration([0.0, 0.0])
    x0[2] = 1e-7
    res = flexarm.simulate(ARM, ctrl, flexarm.trajectories.Step(final=(0.0, 0.0)), duration=4.0, plant=plant, x0=x0)
    q = np.abs(res.q[:, 0])
    env = np.array([q[i * 1000:(i + 1) * 1000].max() for i in range(8)])  # 0.5 s windows
    measured = np.log(env[7] / env[4]) / 1.5
    assert abs(measured - lead.real) < 0.1 * lead.real, (measured, lead)
    tail = res.q[-2000:, 0]
    spec = np.abs(np.fft.rfft(tail * np.hanning(tail.size), n=1 << 16))
    f = np.fft.rfftfreq(1 << 16, 5e-4) * 2 * np.pi
    assert abs(f[spec.argmax()] - abs(lead.imag)) < 0.05 * abs(lead.imag)
