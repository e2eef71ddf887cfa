"""Closed-loop simulator: compiled loop vs the plain-Python loop, RK4 accuracy, divergence, inputs."""

from math import pi

import numpy as np
import pytest

import flexarm
from flexarm.simulation._reference import simulate_reference
from flexarm.control.composite import from_paper
from flexarm.simulation.loop import _build_result, measurement_matrix, prepare, run_compiled


@pytest.fixture(scope="module")
def arm():
    return flexarm.cases.liu2018()


@pytest.fixture(scope="module")
def controllers(arm):
    return {name: from_paper(name, arm, mu_resolution=19) for name in flexarm.controllers.PAPER_CONTROLLER_NAMES}


def _run_both(setup, **ref_kwargs):
    status, step, _, _ = run_compiled(setup)
    assert status == 0
    comp = _build_result(setup, setup.n_saved)
    ref = simulate_reference(setup, **ref_kwargs)
    return comp, ref


def _compare(comp, ref, tol=1e-9):
    n = comp.n_joints
    scale = lambda a: max(1.0, np.abs(a).max())  # noqa: E731
    np.testing.assert_allclose(comp.t, ref["t"], rtol=0, atol=1e-15)
    for name, c, r in [
        ("theta", comp.theta, ref["x"][:, :n]), ("q", comp.q, ref["x"][:, n:]), ("dtheta", comp.dtheta, ref["xd"][:, :n]),
        ("dq", comp.dq, ref["xd"][:, n:]), ("tau_s", comp.tau_s, ref["tau_s"]), ("tau_f", comp.tau_f, ref["tau_f"]),
    ]:
        err = np.abs(c - r).max() / scale(r)
        assert err < tol, (name, err)


@pytest.mark.parametrize("name", ["pd", "adrc-pd", "adrc-npd"])
def test_compiled_loop_equals_python_loop(arm, controllers, name):
    # PD diverges quickly on the substitute arm at 0.5 ms (see docs/control.md); use a short window
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(50.0, 50.0))
    setup = prepare(arm, controllers[name], traj, duration=0.002 if name == "pd" else 0.1, dt=5e-4)
    comp, ref = _run_both(setup)
    _compare(comp, ref)
    if name != "pd":
        np.testing.assert_allclose(comp.eso, ref["eso"], rtol=1e-9, atol=1e-9 * np.abs(ref["eso"]).max())
        np.testing.assert_allclose(comp.ddtheta_d_hat, ref["td"][:, :, 2], rtol=1e-9, atol=1e-12)


def test_compiled_loop_equals_python_loop_with_numpy_plant_and_options(arm):
    # Euler ESO, control every 2 steps, a plant with 3 modes per link and extra payload, on the paper's ADRC loop
    # (compiled by the session's precompile; the true-deflection-rate option, a loop without the rate TD, is compared
    # with the Python loop in tests/test_contract.py, on a composition compiled there anyway)
    ctrl = from_paper("adrc-npd", arm, eso_discretization="euler", mu_resolution=19)
    plant = flexarm.cases.liu2018(payload_increase=5.0, modes=3)
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(10.0, 10.0))
    setup = prepare(arm, ctrl, traj, duration=0.01, dt=5e-4, plant=plant, control_every=2, save_every=2)
    comp, ref = _run_both(setup, dynamics="numpy")
    _compare(comp, ref)
    assert comp.q.shape[1] == 6 and comp.t.size == 11


@pytest.mark.parametrize("name", ["pd", "adrc-pd", "adrc-npd"])
def test_compiled_loop_equals_python_loop_with_sensors_actuators_and_schedule(name):
    # every realism option at once, a gain schedule, and a plant with more modes and a payload
    from conftest import stiff_geared_arm

    from flexarm.simulation.actuation import Actuators
    from flexarm.simulation.sensing import Sensors

    arm = stiff_geared_arm()
    ctrl = from_paper(name, arm, lqr_schedule=12, mu_resolution=19)
    plant = stiff_geared_arm(modes=2).with_payload_increase(0.5)
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(50.0, 50.0))
    sens = Sensors(encoder_counts=2048, angle_noise=1e-4, deflection_noise=1e-5, delay=1, seed=5)
    act = Actuators(torque_limit=(40.0, 15.0), torque_rate_limit=5e3)
    setup = prepare(arm, ctrl, traj, duration=0.3, dt=5e-4, plant=plant, control_every=2, sensors=sens, actuators=act)
    comp, ref = _run_both(setup)
    _compare(comp, ref)
    for key, c in (("tau", comp.tau_applied), ("theta_m", comp.theta_measured), ("q_m", comp.q_measured)):
        np.testing.assert_allclose(c, ref[key], rtol=1e-9, atol=1e-9 * max(1.0, np.abs(ref[key]).max()))
    # the options were active: saturation reached, the rate limit reached (5 N m per 1 ms control period), and
    # theta_2 moved across several schedule cells
    assert np.isclose(np.abs(comp.tau_applied).max(axis=0), [40.0, 15.0]).any()
    steps = np.abs(np.diff(comp.tau_applied[::2], axis=0))
    assert steps.max() <= 5e3 * setup.control_period * (1 + 1e-9)
    assert np.isclose(steps, 5e3 * setup.control_period, rtol=1e-9).sum() >= 5
    cells = np.unique(np.floor((comp.theta_measured[:, 1] % (2 * pi)) / (2 * pi / 12)))
    assert cells.size >= 2


def test_rk4_fourth_order_on_the_same_sampled_data_loop(arm):
    # fixed control period 1 ms; RK4 step dt = Tc / k; reference: DOP853 (rtol 1e-11) between samples.  The paper's
    # ADRC-PD as it is (the deflection-rate TD included: it, like every part, runs on the samples only, the same
    # discrete-time system for every k), so the loop is the one the session compiled
    ctrl = from_paper("adrc-pd", arm, mu_resolution=19)
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(50.0, 50.0))
    Tc, T = 1e-3, 0.04
    ref_setup = prepare(arm, ctrl, traj, duration=T, dt=Tc, control_every=1)
    ref = simulate_reference(ref_setup, integrator="dop853")
    errors = []
    for k in (1, 2, 4):
        setup = prepare(arm, ctrl, traj, duration=T, dt=Tc / k, control_every=k, save_every=k)
        status, _, _, _ = run_compiled(setup)
        assert status == 0
        res = _build_result(setup, setup.n_saved)
        errors.append(np.abs(res.q - ref["x"][:, 2:]).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 3.5), (errors, orders)


def test_divergence_is_reported_with_time_and_state(arm, controllers):
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))
    with pytest.raises(flexarm.SimulationDiverged) as err:
        flexarm.simulate(arm, controllers["pd"], traj, duration=1.0)
    e = err.value
    assert "t = " in str(e) and "diverged" in str(e)
    assert 0 < e.time < 1.0
    assert set(e.state) == set(arm.coordinate_labels())
    assert e.partial.t[-1] <= e.time and np.all(np.isfinite(e.partial.theta))


def test_measurement_matrix(arm):
    np.testing.assert_allclose(measurement_matrix(arm, arm), np.eye(4), atol=1e-12)
    plant = flexarm.cases.liu2018(modes=4)
    C = measurement_matrix(arm, plant)
    assert C.shape == (4, 8)
    # the plant's first modes ARE the design modes (same boundary problem): C = [I 0] per link
    np.testing.assert_allclose(C[:2, :2], np.eye(2), atol=1e-10)
    np.testing.assert_allclose(C[:2, 4:], 0, atol=1e-12)
    # the reconstruction is the L2 fit: its residual is orthogonal to the design shapes on link 1
    q_p = np.array([0.01, 0.002, -0.001, 0.0003, 0.004, -0.001, 0.0005, 0.0001])
    qd = C @ q_p
    md, mp = arm.mode_shapes[0], plant.mode_shapes[0]
    s, w = md.quadrature()
    resid = q_p[:4] @ mp.shape(s) - qd[:2] @ md.shape(s)
    assert np.abs((md.shape(s) * w) @ resid).max() < 1e-12
    assert np.sqrt(w @ resid**2) > 1e-4  # ...and it is not trivially zero (modes 3, 4 are not representable)


def test_result_content(arm, controllers):
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(50.0, 50.0))
    res = flexarm.simulate(arm, controllers["adrc-npd"], traj, duration=0.05, save_every=10)
    assert res.t.shape == (11,) and res.theta.shape == (11, 2) and res.theta_d.shape == (11, 2)
    np.testing.assert_allclose(res.theta_d, traj.evaluate(res.t)[0])
    np.testing.assert_allclose(res.tip_deflection, res.q[:, :2].sum(1)[:, None] * [1, 0] + res.q[:, 2:].sum(1)[:, None] * [0, 1])
    np.testing.assert_allclose(res.end_effector[0], [3.6, 0.0], atol=1e-12)
    assert res.eso.shape == (11, 2, 3)
    m = res.metrics()
    assert len(m) == 2 and {"overshoot", "settling_time", "rms_error"} <= set(m[0])


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(duration=-1.0), "duration"),
        (dict(duration=1.0, dt=0.0), "dt"),
        (dict(duration=1.0, dt=0.1), "dt"),
        (dict(duration=1.0001, dt=5e-4), "duration"),
        (dict(duration=1.0, control_every=0), "control_every"),
        (dict(duration=1.0, save_every=1.5), "save_every"),
        (dict(duration=1.0, x0=np.zeros(3)), "x0"),
    ],
)
def test_invalid_inputs(arm, controllers, kwargs, field):
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))
    with pytest.raises(ValueError, match=field):
        flexarm.simulate(arm, controllers["adrc-pd"], traj, **kwargs)


def test_invalid_controller_and_trajectory(arm, controllers):
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))
    with pytest.raises(ValueError, match="controller"):
        flexarm.simulate(arm, "adrc-pd", traj, duration=1.0)
    with pytest.raises(ValueError, match="trajectory"):
        flexarm.simulate(arm, controllers["pd"], flexarm.trajectories.Maneuver(final=(1.0,), speed=(1.0,)), duration=1.0)
    with pytest.raises(ValueError, match="name"):
        from_paper("lqr", arm)
    with pytest.raises(ValueError, match="unknown controller parameter"):
        from_paper("pd", arm, gain=3)
    with pytest.raises(ValueError, match="eso_omega0"):
        from_paper("adrc-pd", arm, eso_omega0=-1.0)
    with pytest.raises(ValueError, match="lqr_Q"):
        from_paper("adrc-pd", arm, lqr_Q=(1.0, 2.0))


def test_plant_with_more_modes_shows_spillover():
    # design model: 2 modes per link; plant: 4 (modes 3, 4 unmodelled).  dt = 0.1 ms because the plant's
    # highest mode (~5400 rad/s) is at the edge of RK4's stability at 0.5 ms; control period kept at 0.5 ms
    arm = flexarm.cases.geared_two_link()
    plant = flexarm.cases.geared_two_link(modes=4)
    ctrl = from_paper("adrc-npd", arm, mu_resolution=19)
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(10.0, 10.0))
    res = flexarm.simulate(arm, ctrl, traj, duration=1.0, dt=1e-4, control_every=5, plant=plant)
    q = res.q
    extra = [2, 3, 6, 7]  # q13, q14, q23, q24
    assert [res.mode_labels[c] for c in extra] == ["q13", "q14", "q23", "q24"]
    # the unmodelled modes are excited, well above round-off, but stay small next to the modelled ones
    assert np.abs(q[:, extra]).max(axis=0).min() > 1e-7
    assert np.abs(q[:, 2]).max() < 0.01 * np.abs(q[:, 0]).max()
    # observation spillover: the controller's deflection measurement is the plant's first two modes plus
    # the fit of modes 3, 4 onto the design shapes (measurement_matrix), nothing else
    C = measurement_matrix(arm, plant)
    at_samples = slice(0, None, 5)  # measurements are taken at the control instants and held
    np.testing.assert_allclose(res.q_measured[at_samples], q[at_samples] @ C.T, rtol=0, atol=1e-12)
    assert np.abs(res.q_measured - q[:, [0, 1, 4, 5]]).max() > 1e-5
    # after the maneuver (t > pi / 10 s) q13 rings at a natural frequency that only the plant has
    theta_f = np.array([pi / 3, pi / 4])
    w_design = arm.natural_frequencies(theta_f, "free").max()
    w_plant = plant.natural_frequencies(theta_f, "free")
    late = res.t >= 0.5
    sig = q[late, 2] - q[late, 2].mean()
    spec = np.abs(np.fft.rfft(sig * np.hanning(sig.size)))
    w = 2 * pi * np.fft.rfftfreq(sig.size, res.t[1] - res.t[0])
    band = w > 1.2 * w_design
    w_peak = w[band][np.argmax(spec[band])]
    nearest = w_plant[np.argmin(np.abs(w_plant - w_peak))]
    assert nearest > 1.2 * w_design and abs(w_peak - nearest) < 0.02 * nearest


def test_compile_simulator_inputs_and_warm_cache():
    from flexarm.simulation.compilation import compile_simulator, notice, simulator_cache_is_warm

    with pytest.raises(ValueError, match="workers"):
        compile_simulator(workers=0)
    assert simulator_cache_is_warm()  # the session compiled it (conftest)
    assert compile_simulator(workers=1, progress=False) == {"cold": False, "wall_s": 0.0, "parts": {}}
    assert notice(2).startswith("compiling the simulator, first run only, about ") and "2 processes" in notice(2)
    assert "processes" not in notice(1)


def test_compile_simulator_compiles_each_composition_once(tmp_path):
    """adrc-pd and adrc-npd share one compiled loop (a law flag), pd has its own: two loops for the three."""
    from flexarm.simulation import compilation as fc

    arm, ctrls = fc._default_controllers()
    todo = fc._compositions(arm, ctrls)
    assert len(ctrls) == 3 and len(todo) == 2
    assert {c.name for c in todo} in ({"pd", "adrc-pd"}, {"pd", "adrc-npd"})


@pytest.mark.parametrize("name", ["pd", "adrc-npd"])
def test_the_loop_writes_every_column_of_every_saved_row(name):
    # prepare(..., zero_outputs=False) leaves the outputs uninitialised (the batched sweep worker): safe only if
    # the loop writes every column of every row it saves.  Outputs and recorded signals filled with NaN must come
    # out equal, bit for bit, to a zero-initialised run (sensors, actuators, control and save periods > 1)
    from conftest import stiff_geared_arm

    arm = stiff_geared_arm()
    ctrl = flexarm.controllers.build(name, arm)
    traj = flexarm.trajectories.Maneuver(final=[0.4, -0.3], speed=[5.0, 4.0])
    kw = dict(control_every=2, save_every=3, sensors=flexarm.Sensors(encoder_counts=4096, angle_noise=1e-4, delay=1,
                                                                    seed=2),
              actuators=flexarm.Actuators(torque_limit=40.0))
    zero = prepare(arm, ctrl, traj, 0.3, **kw)
    blank = prepare(arm, ctrl, traj, 0.3, zero_outputs=False, **kw)
    outs, sigs = blank.arg("outs"), blank.arg("sig_out")
    assert sigs or name == "pd"  # adrc-npd records its ESO states: the signals are checked too
    for a in outs + sigs:
        a.fill(np.nan)
    assert run_compiled(zero)[0] == 0 and run_compiled(blank)[0] == 0
    for a, b in zip(zero.arg("outs") + zero.arg("sig_out"), outs + sigs):
        assert not np.isnan(b).any()
        assert a.tobytes() == b.tobytes()


def test_the_design_process_waits_for_the_plant_step_only_while_it_is_compiled(tmp_path, monkeypatch):
    # compile_simulator's second process waits for the first one's plant step: until numba has cached it, or until
    # the first process says it is done (a marker file: the step could not be cached, or its compilation failed),
    # and never longer than the timeout
    import time

    from flexarm.simulation import compilation as fc

    monkeypatch.setattr(fc, "simulator_cache_is_warm", lambda *a, **k: False)
    marker = tmp_path / "plant-step-done"
    t0 = time.monotonic()
    assert not fc._wait_for_plant_step(marker, 0.3) and time.monotonic() - t0 >= 0.3
    marker.touch()
    assert fc._wait_for_plant_step(marker, 600.0)  # at once: without the marker this would return False
    monkeypatch.setattr(fc, "simulator_cache_is_warm", lambda *a, **k: True)
    assert fc._wait_for_plant_step(None, 60.0)
