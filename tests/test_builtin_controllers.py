"""The built-in controllers beyond the paper: ct-lqr (computed torque + fast LQR), adrc-bw (bandwidth ADRC),
lqr-full (LQR on the full linearised model) -- their theory, their parts (compiled = reference), the registry,
the CLI and sweep specs."""

import json
from math import pi

import numpy as np
import pytest
import scipy.optimize

import flexarm
from flexarm.analysis.linearization import linearize_sampled, plant_linearization, sampled_loop_numerically
from flexarm.control.bandwidth_adrc import ScaledMassDecoupling
from flexarm.control.composite import (ADRCFeedback, DeflectionRateTD, ExtendedStateObserver, LQRFastLaw,
                                       MassDecoupling, NoDecoupling, NoFastLaw, NoPrefilter, TDPrefilter, build,
                                       from_paper)
from flexarm.control.computed_torque import ComputedTorquePD, InverseDynamicsDecoupling
from flexarm.control.full_lqr import FullStateLQR, linear_model
from flexarm.simulation._reference import new_bus, simulate_reference
from flexarm.simulation.loop import _build_result, prepare, run_compiled

NEW = ("ct-lqr", "adrc-bw", "lqr-full")
SLOW = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))
FAST = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(50.0, 50.0))


@pytest.fixture(scope="module")
def arm():
    return flexarm.cases.geared_two_link()


@pytest.fixture(scope="module")
def built(arm):
    return {name: build(name, arm) for name in NEW}


def _stiff_rigid_like_arm(scale):
    """conftest's stiff test arm with EI times ``scale`` and 5 % modal damping (the rigid limit as scale grows)."""
    L = flexarm.Link
    return flexarm.FlexibleArm(links=[L(length=1.0, density=2.0, rigidity=2e4 * scale, tip_mass=1.0),
                                      L(length=0.8, density=1.5, rigidity=1e4 * scale, tip_mass=0.5)],
                               modes=1, hub_inertia=[1.0, 0.5], damping_ratio=0.05)


def _compare(setup, tol=1e-9):
    """Compiled loop against the plain-Python loop of the same setup (every saved signal)."""
    status, _, _, _ = run_compiled(setup)
    assert status == 0
    comp = _build_result(setup, setup.n_saved)
    ref = simulate_reference(setup)
    for name, c, r in (("x", np.hstack([comp.theta, comp.q]), ref["x"]),
                       ("xd", np.hstack([comp.dtheta, comp.dq]), ref["xd"]),
                       ("tau_s", comp.tau_s, ref["tau_s"]), ("tau_f", comp.tau_f, ref["tau_f"]),
                       ("tau", comp.tau_applied, ref["tau"])):
        err = np.abs(c - r).max() / max(1.0, np.abs(r).max())
        assert err < tol, (name, err)
    return comp, ref


# --------------------------------------------------------------------------------------------- registry
def test_the_three_are_built_in_compiled_compositions_of_parts(built):
    names = flexarm.controllers.CONTROLLER_NAMES
    assert names[:3] == ("pd", "adrc-pd", "adrc-npd") and set(NEW) <= set(names)
    roles = {name: [(role, type(p)) for role, p in c.parts] for name, c in built.items()}
    assert roles["ct-lqr"] == [("prefilter", TDPrefilter), ("estimator", DeflectionRateTD),
                               ("slow_law", ComputedTorquePD), ("decoupling", InverseDynamicsDecoupling),
                               ("fast_law", LQRFastLaw)]
    assert roles["adrc-bw"] == [("prefilter", TDPrefilter), ("estimator", ExtendedStateObserver),
                                ("estimator", DeflectionRateTD), ("slow_law", ADRCFeedback),
                                ("decoupling", ScaledMassDecoupling), ("fast_law", LQRFastLaw)]
    assert roles["lqr-full"] == [("prefilter", TDPrefilter), ("estimator", DeflectionRateTD),
                                 ("slow_law", FullStateLQR), ("decoupling", NoDecoupling), ("fast_law", NoFastLaw)]
    for name, c in built.items():
        assert c.name == name and c.compiled
        json.dumps(c.describe())  # plain data
        assert flexarm.controllers.controller_parameters(name) >= {"prefilter", "td_r1", "eso_input"}


def test_ct_lqr_is_adrc_pd_with_the_eso_replaced_by_the_model(arm, built):
    ct, paper = built["ct-lqr"], from_paper("adrc-pd", arm)
    assert ct.prefilter == paper.prefilter                       # the same TDs
    assert ct.estimator == paper.estimator[1:]                   # the same deflection-rate TD, no ESO
    assert ct.slow_law.kp == paper.kp == (6.25, 6.25) and ct.slow_law.kd == paper.kd == (5.0, 5.0)
    np.testing.assert_array_equal(ct.fast_law.gains, paper.fast_law.gains)   # the same fast LQR and mu
    assert ct.fast_law.mu == paper.mu and ct.fast_law.boundary_layer_correction
    # poles / kp, kd, the joint-rate observer, and the fast-loop overrides reach the parts
    c = build("ct-lqr", arm, poles=(3.0, 4.0), joint_rates="observer", observer_omega=30.0, lqr_Q_scale=4.0,
              rate_source="true", prefilter="none")
    assert c.slow_law.kp == (9.0, 16.0) and c.slow_law.kd == (6.0, 8.0)
    assert isinstance(c.prefilter, NoPrefilter)
    assert len(c.estimator) == 1 and c.estimator[0].omega0 == (30.0,)
    Q4 = tuple(4.0 * v for v in paper.lqr_Q)
    np.testing.assert_allclose(c.fast_law.K_f, from_paper("adrc-pd", arm, lqr_Q=Q4).K_f, rtol=1e-12)
    assert not np.allclose(c.fast_law.K_f, paper.K_f, rtol=0.01)
    assert build("ct-lqr", arm, kp=2.0, kd=3.0).slow_law.kp == (2.0, 2.0)
    assert isinstance(build("ct-lqr", arm, fast=False).fast_law, NoFastLaw)


@pytest.mark.parametrize("name, params, match", [
    ("ct-lqr", {"poles": -1.0}, "poles"),
    ("ct-lqr", {"joint_rates": "tacho"}, "joint_rates"),
    ("ct-lqr", {"prefilter": "none", "td_r1": 100.0}, "td_r1"),
    ("ct-lqr", {"lqr_R_scale": 0.0}, "lqr_R_scale"),
    ("ct-lqr", {"omega_c": 3.0}, "unknown parameter"),
    ("adrc-bw", {"omega_o": 30.0, "observer_ratio": 4.0}, "omega_o or observer_ratio"),
    ("adrc-bw", {"b0_scale": "big"}, "b0_scale"),
    ("adrc-bw", {"extended_states": 0}, "extended_states"),
    ("adrc-bw", {"feedback": "pid"}, "feedback"),
    ("adrc-bw", {"alpha_p": 1.5}, "alpha_p"),
    ("adrc-bw", {"omega_c": [2.0, 3.0, 4.0]}, "omega_c"),
    ("lqr-full", {"max_deflection": 0.0}, "max_deflection"),
    ("lqr-full", {"integral": "yes"}, "integral"),
    ("lqr-full", {"feedforward": "exact"}, "feedforward"),
    ("lqr-full", {"max_torque": [1.0]}, "max_torque"),
    ("lqr-full", {"lqr_theta": (0.0, np.nan)}, "lqr_theta"),
])
def test_bad_parameters_are_refused_naming_the_field(arm, name, params, match):
    with pytest.raises((ValueError, TypeError), match=match):
        build(name, arm, **params)


def test_lqr_full_refuses_a_design_arm_with_gravity(arm):
    with pytest.raises(ValueError, match="gravity"):
        build("lqr-full", arm.replace(gravity=(0.0, -9.81)), lqr_theta=(0.0, 0.5))


# --------------------------------------------------------------------------------------------- compiled = reference
# ct-lqr as built by default (measured joint rates): the composition of the tests below and of the reproduction,
# compiled once for all of them.  With joint_rates="observer" the estimator slot holds the paper's ESO, a part
# compiled and compared in every ADRC loop (tests/test_simulation.py) and in adrc-bw's (below); the option's
# parts are checked where they are built (test_ct_lqr_is_adrc_pd_with_the_eso_replaced_by_the_model)
@pytest.mark.parametrize("name, params", [
    ("ct-lqr", {}),
    ("adrc-bw", {"b0_scale": 1.4, "extended_states": 2, "omega_c": 3.0, "observer_ratio": 6.0, "feedback": "npd"}),
    ("lqr-full", {"integral": True}),
])
def test_new_parts_compiled_equal_their_python_steps(name, params):
    from conftest import stiff_geared_arm

    arm = stiff_geared_arm()
    ctrl = build(name, arm, mu_resolution=19, **params)
    # torque limits make the limit-aware path (the decouplings' inverses) active
    setup = prepare(arm, ctrl, FAST, duration=0.25, actuators=flexarm.Actuators(torque_limit=(40.0, 15.0)))
    comp, _ = _compare(setup)
    assert np.abs(comp.tau_applied).max(axis=0) == pytest.approx((40.0, 15.0))


def test_decoupling_parts_against_their_definitions(arm):
    rng = np.random.default_rng(3)
    n, nq = arm.n_joints, arm.n_modes
    bus = new_bus(n, nq)
    x = arm.configuration((0.4, 1.1))
    xd = arm.configuration((0.7, -0.3))
    bus.M[:] = arm.mass_matrix(x)
    bus.H[:] = arm.bias_forces(x, xd)
    bus.v[:] = rng.normal(size=n)
    Mtt = bus.M[:n, :n]
    from flexarm.control import bandwidth_adrc as bw
    from flexarm.control import computed_torque as ct

    for step in (ct.inverse_dynamics_step_k, ct._inverse_dynamics_py):
        bus.tau_s[:] = 0
        assert step(0, 0.0, bus, np.zeros((n, n)))
        np.testing.assert_allclose(bus.tau_s, Mtt @ bus.v + bus.H[:n], rtol=1e-13)
    scale = np.array([1.7, 1 / 1.7])
    for step, inverse in ((bw.scaled_mass_decoupling_step_k, bw.scaled_mass_decoupling_inverse_k),
                          (bw._scaled_mass_decoupling_py, bw._scaled_mass_decoupling_inverse_py)):
        assert step(0, 0.0, bus, np.zeros((n, n)), scale)
        np.testing.assert_allclose(bus.tau_s, Mtt @ bus.v / 1.7, rtol=1e-13)   # b0^-1 v, b0 = 1.7 M^-1
        back = bus.tau_s.copy()
        assert inverse(0, 0.0, bus, back, np.zeros((n, n)), scale)
        np.testing.assert_allclose(back, bus.v, rtol=1e-12)                     # the inverse undoes it


# --------------------------------------------------------------------------------------------- ct-lqr theory
def test_computed_torque_on_the_rigid_limit_gives_the_designed_error_dynamics():
    # Siciliano & Book: on the rigid model, computed torque makes e = r - theta obey e'' + kd e' + kp e = 0 exactly.
    # The plant is the design model (very stiff links, so the flexible deflection is ~6 um), with exact
    # measurements, no prefilter (r = the analytic maneuver) and no fast loop; it starts off the reference by e0
    # at rest.  Closed form of the double pole at -p: e(t) = (e0 + p e0 t) exp(-p t).  What is left is the
    # zero-order hold of the sampled law, O(T): halving the control period halves the difference.
    arm = _stiff_rigid_like_arm(100.0)
    p = 3.0
    ctrl = build("ct-lqr", arm, poles=p, fast=False, prefilter="none", mu_resolution=19)
    e0 = np.array([0.05, -0.04])
    dev = {}
    for dt in (2.5e-4, 1.25e-4):
        res = flexarm.simulate(arm, ctrl, SLOW, duration=3.0, dt=dt, x0=arm.configuration(-e0))
        e = res.theta_d - res.theta
        closed = (e0 + p * e0 * res.t[:, None]) * np.exp(-p * res.t)[:, None]
        dev[dt] = np.abs(e - closed).max(axis=0) / np.abs(e0)
        assert np.abs(res.q).max() < 1e-5
    assert np.all(dev[2.5e-4] < 1.5e-3)
    ratio = dev[2.5e-4] / dev[1.25e-4]
    assert np.all((ratio > 1.7) & (ratio < 2.3)), ratio


# --------------------------------------------------------------------------------------------- adrc-bw theory
def test_adrc_bw_defaults_are_the_paper_s_adrc_pd_bit_for_bit(arm, built):
    bw = built["adrc-bw"]
    s = bw.settings
    assert s["kp"] == (6.25, 6.25) and s["kd"] == (5.0, 5.0) and s["omega_o"] == (20.0, 20.0)
    assert s["b0_scale"] == 1.0 and s["extended_states"] == 1
    for feedback, scheme in (("pd", "adrc-pd"), ("npd", "adrc-npd")):
        ctrl = bw if feedback == "pd" else build("adrc-bw", arm, feedback="npd")
        paper = from_paper(scheme, arm)
        assert ctrl.prefilter == paper.prefilter and ctrl.estimator == paper.estimator
        assert ctrl.slow_law == paper.slow_law
        r1 = flexarm.simulate(arm, ctrl, SLOW, duration=1.0)
        r2 = flexarm.simulate(arm, paper, SLOW, duration=1.0)
        for a, b in ((r1.theta, r2.theta), (r1.q, r2.q), (r1.tau_applied, r2.tau_applied), (r1.eso, r2.eso)):
            np.testing.assert_array_equal(a, b)
    # observer_ratio k: omega_o = k omega_c
    assert build("adrc-bw", arm, omega_c=4.0, observer_ratio=5.0).estimator[0].omega0 == (20.0, 20.0)


@pytest.mark.parametrize("discretization", ["zoh", "euler"])
@pytest.mark.parametrize("m, omega_o", [(1, 20.0), (2, 35.0), (3, 12.0)])
def test_adrc_bw_observer_poles_sit_at_minus_omega_o(arm, discretization, m, omega_o):
    # the estimation error of the ESO the loop runs evolves as e_k = A_e e_{k-1}: for the ZOH current
    # observer A_e = (I - L_c C) Phi, whose 2 + m eigenvalues must all be exp(-omega_o T); for forward Euler
    # A_e = I + T (A - L C) with the continuous poles at -omega_o: all eigenvalues 1 - omega_o T.  A multiple
    # eigenvalue is ill-conditioned, so the characteristic polynomials are compared.
    ctrl = build("adrc-bw", arm, omega_o=omega_o, extended_states=m, eso_discretization=discretization)
    T = 1e-3
    setup = prepare(arm, ctrl, SLOW, duration=0.01, dt=5e-4, control_every=2)
    eso = dict(setup.part_arrays[1])
    ne = 2 + m
    C = np.zeros(ne)
    C[0] = 1.0
    for i in range(arm.n_joints):
        if discretization == "zoh":
            Phi, Lc = eso["Phi"][i], eso["gain"][i]
            A_e = Phi - np.outer(Lc, C @ Phi)
            z0 = np.exp(-omega_o * T)
        else:
            beta = eso["gain"][i]
            A = np.diag(np.ones(ne - 1), 1)
            A_e = np.eye(ne) + T * (A - np.outer(beta, C))
            z0 = 1.0 - omega_o * T
        np.testing.assert_allclose(np.poly(A_e), np.poly(np.full(ne, z0)), rtol=0, atol=1e-10)


# --------------------------------------------------------------------------------------------- lqr-full theory
def test_lqr_full_linear_model_is_the_plant_linearisation(arm):
    th = (0.2, 1.3)
    A, B, _ = linear_model(arm, th)
    A2, B2, _ = plant_linearization(arm, th)
    np.testing.assert_allclose(A, A2, rtol=1e-13, atol=0)
    np.testing.assert_allclose(B, B2, rtol=1e-13, atol=0)


@pytest.mark.parametrize("integral", [False, True])
def test_lqr_full_loop_is_the_designed_lqr(arm, integral):
    # the controller linearised from its own steps (about rest at the design configuration, true deflection
    # rates) is tau = -K x, so the continuous closed loop A - B K has the LQR's poles; and K is optimal: the
    # Riccati residual vanishes and P > 0
    ctrl = build("lqr-full", arm, integral=integral, rate_source="true", prefilter="none")
    d = ctrl.design["lqr"]
    N = arm.n_coordinates
    n = arm.n_joints
    parts = sampled_loop_numerically(ctrl, d.theta, dt=5e-4)
    G = parts.G_tau
    np.testing.assert_allclose(G[:, :2 * N], -d.state_gain, rtol=1e-6, atol=1e-6 * np.abs(d.K).max())
    if integral:
        # the integral state z = int (r - theta): its column of the torque map is -K_z
        iz = [i for i, s in enumerate(parts.states) if ".integ[" in s]
        np.testing.assert_allclose(G[:, iz], -d.integral_gain, rtol=1e-6)
    G_state = np.hstack([G[:, :2 * N], G[:, iz]]) if integral else G[:, :2 * N]
    Acl = d.A + d.B @ G_state
    lam = np.linalg.eigvals(Acl)
    for p in d.poles:
        assert np.min(np.abs(lam - p)) < 1e-5 * abs(p)
    P = scipy.linalg.solve_continuous_are(d.A, d.B, d.Q, d.R)
    np.testing.assert_allclose(d.K, np.linalg.solve(d.R, d.B.T @ P), rtol=1e-6, atol=1e-9 * np.abs(d.K).max())
    assert np.all(d.poles.real < 0) and np.all(np.linalg.eigvalsh(0.5 * (P + P.T)) > 0)
    # Bryson's rule: Q_ii = 1 / x_max^2
    assert d.Q[0, 0] == pytest.approx(1 / 0.01**2) and d.Q[n, n] == pytest.approx(1 / 1e-3**2)


@pytest.mark.parametrize("integral", [False, True])
def test_lqr_full_sampled_data_design_is_the_sampled_loop_exactly(arm, integral):
    # design_period = T: the LQR of the zero-order-hold model (control.dlqr); the loop the simulator runs,
    # linearised from the parts' steps (true deflection rates, no prefilter), has exactly the design's poles z
    T = 5e-4
    ctrl = build("lqr-full", arm, integral=integral, design_period=T, rate_source="true", prefilter="none")
    d = ctrl.design["lqr"]
    assert d.period == T and d.z_poles.size == 2 * arm.n_coordinates + (arm.n_joints if integral else 0)
    z = np.linalg.eigvals(sampled_loop_numerically(ctrl, d.theta, dt=T).matrix)
    z = z[np.abs(z) > 1e-9]  # u_prev: overwritten at every instant (zero eigenvalues)
    assert z.size == d.z_poles.size
    for p in d.z_poles:
        assert np.min(np.abs(z - p)) < 1e-8
    np.testing.assert_allclose(np.log(d.z_poles.astype(complex)) / T, d.poles)
    # the gains are for that period: a run at another one is refused before any work
    with pytest.raises(ValueError, match="design_period"):
        prepare(arm, ctrl, SLOW, duration=0.1, dt=T, control_every=2)


def test_lqr_full_sampled_design_survives_sampling_where_the_continuous_one_does_not(liu):
    # liu2018 has no hub inertia: the joints' high-frequency inertia is 0.05-0.17 kg m^2, so the continuous
    # design's rate gains act like the paper's PD at 0.5 ms -- unstable at the Nyquist frequency (pi/T) --
    # while the sampled-data design is stable (true deflection rates; the deflection TD's lag is not in the design)
    th = (0.0, pi / 2)
    cont = linearize_sampled(build("lqr-full", liu, rate_source="true"), th)
    assert not cont.is_stable
    top = cont.table()[0]
    assert top["imag"] == pytest.approx(pi / 5e-4, rel=1e-6)
    for th2 in (0.0, pi / 2, 3.0):
        assert linearize_sampled(build("lqr-full", liu, rate_source="true", design_period=5e-4), (0.0, th2)).is_stable


def test_lqr_full_integral_action_removes_the_steady_error_of_a_constant_disturbance(arm):
    # designed on the horizontal arm, run in a vertical plane: gravity is a disturbance torque the controller
    # does not model (833 and 125 N m at the held configuration).  Without integral action the arm settles
    # where the LQR's stiffness balances gravity: tau = -K_theta (theta - r) - K_q q = G_theta(theta, q),
    # K q + G_q(theta, q) = 0 (solved here with scipy.optimize.fsolve); with it the joint error goes to zero.
    g = arm.replace(gravity=(0.0, -9.81))
    hold = np.array([0.3, 0.5])
    step = flexarm.trajectories.Step(final=hold, initial=hold)
    n, N = arm.n_joints, arm.n_coordinates
    results = {}
    for integral in (False, True):
        ctrl = build("lqr-full", arm, integral=integral)
        res = flexarm.simulate(arm, ctrl, step, duration=12.0, plant=g)
        results[integral] = (ctrl, res)
    ctrl, res = results[False]
    K = ctrl.design["lqr"].state_gain
    Kq = arm.stiffness_matrix()[n:, n:]

    def residual(y):
        x = y
        grav = g.bias_forces(x, np.zeros(N))
        tau = -K[:, :n] @ (x[:n] - hold) - K[:, n:N] @ x[n:]
        return np.concatenate([tau - grav[:n], Kq @ x[n:] + grav[n:]])

    x_star = scipy.optimize.fsolve(residual, g.configuration(hold), xtol=1e-13)
    assert np.abs(residual(x_star)).max() < 1e-6
    offset = x_star[:n] - hold
    assert np.all(np.abs(offset) > 1e-3)                       # a visible steady error (rad)
    np.testing.assert_allclose(res.theta[-1], x_star[:n], rtol=0, atol=1e-3 * np.abs(offset).max())
    np.testing.assert_allclose(res.q[-1], x_star[n:], rtol=1e-3, atol=1e-9)
    _, res_i = results[True]
    late = res_i.t > 11.0
    assert np.abs(res_i.theta[late] - hold).max() < 2e-3 * np.abs(offset).max()
    # and the integral state holds what the LQR's stiffness gave up: tau = gravity at the held configuration
    grav_i = g.bias_forces(np.concatenate([res_i.theta[-1], res_i.q[-1]]), np.zeros(N))
    np.testing.assert_allclose(res_i.tau_applied[-1], grav_i[:n], rtol=2e-3)


# --------------------------------------------------------------------------------------------- all three: stable, track
@pytest.mark.parametrize("name", NEW)
def test_stable_sampled_loop_on_the_default_arm_at_several_theta2(arm, built, name):
    heavy = arm.with_payload_increase(24.75)
    for th2 in (0.0, pi / 2, 3.0):
        for plant in (arm, heavy):
            lin = linearize_sampled(built[name], (0.0, th2), plant=plant)
            assert lin.is_stable, (name, th2, lin.spectral_abscissa)


@pytest.mark.parametrize("name", NEW)
def test_tracks_and_settles_on_the_default_arm_at_omega_2(arm, built, name):
    res = flexarm.simulate(arm, built[name], SLOW, duration=4.0)
    m = res.metrics()
    final = np.array([pi / 3, pi / 4])
    # settled within 2 % of the amplitude well before the end; at rest at the target at the end
    assert all(j["settling_time"] < 2.5 for j in m)
    assert np.abs(res.theta[-1] - final).max() < 2e-3 * final.min()
    assert np.abs(res.dtheta[-1]).max() < 5e-3 * np.abs(res.dtheta).max()
    assert all(j["overshoot"] < 5.0 for j in m)


# --------------------------------------------------------------------------------------------- CLI, sweeps
@pytest.mark.parametrize("name, setting", [("ct-lqr", "poles=3.0"), ("adrc-bw", "omega_c=3.0"),
                                           ("lqr-full", "integral=true")])
def test_cli_simulates_each(name, setting, capsys):
    from flexarm.cli import main

    assert main(["simulate", "--case", "geared_two_link", "--controller", name, "--duration", "0.3", "--set", setting,
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["controller"] == name and out["status"] == "ok"
    assert main(["simulate", "--controller", name, "--duration", "0.3", "--set", "no_such_key=1"]) == 2


def test_sweep_specs_take_them_and_their_parameters_as_grid_axes():
    from flexarm.experiments.sweep import worker
    from flexarm.experiments.sweep.spec import build_spec

    # fixed [controller] parameters go to the controllers that accept them
    spec = build_spec({"controller": {"integral": True, "b0_scale": 1.5}}, case="geared_two_link",
                      controller=["lqr-full", "adrc-bw", "ct-lqr"], speed=[2.0], duration=0.5)
    for case in spec.iter_cases():
        _, ctrl, *_ = worker.build_case_inputs(spec.core(), case.params)
        assert ctrl.name == case.params["controller"]
        assert ctrl.settings.get("integral", True) is True and ctrl.settings.get("b0_scale", 1.5) == 1.5
    # their parameters are typed grid axes
    spec = build_spec(case="geared_two_link", controller=["adrc-bw"], speed=[2.0], duration=0.5,
                      grid={"omega_c": [2.0, 3.0], "feedback": ["pd", "npd"]})
    cases = [c.params for c in spec.iter_cases()]
    assert len(cases) == 4
    for params in cases:
        _, ctrl, *_ = worker.build_case_inputs(spec.core(), params)
        assert ctrl.slow_law.kp == (params["omega_c"] ** 2,) * 2 and ctrl.slow_law.law == params["feedback"]
    assert spec.column_types()["omega_c"] == "float64"
    with pytest.raises(ValueError, match="b0_scale"):
        build_spec(case="geared_two_link", controller=["adrc-bw"], grid={"b0_scale": [0.0]})


def test_reproduction_runs_them_next_to_the_paper_s(tmp_path):
    from flexarm.experiments.reproduce import default_settings
    from flexarm.report.reproduction import run_reproduction

    s = default_settings(True).replace(speed_grid=(2.0,), payload_levels=(0.0,), payload_speed_grid=(2.0,),
                                       duration=1.0)
    summary = run_reproduction(tmp_path / "rep", settings=s, workers=1, progress=False, case="geared_two_link",
                               controllers=("adrc-npd",) + NEW)
    assert summary["settings"]["controllers"] == ["adrc-npd", *NEW]
    assert set(summary["counts"]["runs_by_controller"]) == {"adrc-npd", *NEW}
    lin = {r["controller"] for r in summary["design"]["linear_stability"]["rows"]}
    assert set(NEW) <= lin
    assert (tmp_path / "rep" / "report.html").is_file()
    # the figures with four controllers: every one drawn, no legend over data, nothing clipped (the layout check
    # each figure records in its PNG; tests/test_reproduce.py reads it for the paper's three)
    from PIL import Image

    from flexarm.report.reproduction.figures import LAYOUT_KEY

    for fig, entry in summary["figures"].items():
        with Image.open(tmp_path / "rep" / entry["file"]) as im:
            assert im.text.get(LAYOUT_KEY) == "ok", (fig, im.text.get(LAYOUT_KEY))
