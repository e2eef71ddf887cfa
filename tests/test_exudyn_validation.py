"""flexarm against EXUDYN's ANCF cable model of the same arms (docs/validation_exudyn.md).

The EXUDYN model (``tests/exudyn_reference.py``) is built from the arms'
physical parameters only.  These tests use coarse EXUDYN meshes and steps (the
converged tables come from ``scripts/validation_exudyn.py``); every tolerance
below is the measured difference plus EXUDYN's own discretisation error at that
resolution, both given in the docstrings.  EXUDYN is the optional extra
``flexarm[validation]``: without it the tests skip, except under CI, where they fail.
"""

import os
from math import pi

import numpy as np
import pytest

import flexarm
import exudyn_reference as er

pytestmark = pytest.mark.exudyn


@pytest.fixture(autouse=True)
def _need_exudyn():
    if not er.available():
        msg = "EXUDYN is missing: pip install 'flexarm[validation]' (.ci/run installs it)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)


def _spec(arm, **changes):
    spec = er.ArmSpec.from_flexarm(arm)
    return er.ArmSpec(**{**spec.__dict__, **changes})


def _one_link(mass_ratio=0.0, hub=0.0):
    return er.ArmSpec(length=(1.5,), density=(4.0,), rigidity=(200.0,), tip_mass=(6.0 * mass_ratio,),
                      tip_inertia=(0.0,), hub_inertia=(hub,))


def _omega(beta_l, spec):
    return beta_l**2 * np.sqrt(spec.rigidity[0] / (spec.density[0] * spec.length[0] ** 4))


# ------------------------------------------------------------------ the EXUDYN model itself
def test_ancf_model_reproduces_single_beam_closed_forms():
    """Cantilever with tip mass ratio 1 (beta l = 1.24792, 4.03114) and pinned-free beam (3.92660)."""
    spec = _one_link(mass_ratio=1.0)
    w = er.ExudynArm(spec, (0.3,), elements=16, joints="locked").frequencies(2)
    np.testing.assert_allclose(w, _omega(np.array([1.24792, 4.03114]), spec), rtol=2e-5)
    spec = _one_link()
    w = er.ExudynArm(spec, (0.0,), elements=16, joints="free").frequencies(1)
    np.testing.assert_allclose(w, _omega(3.92660231, spec), rtol=1e-5)  # measured 2.5e-6 (16 elements)


def test_cable_interpolation_and_outputs_match_exudyn():
    """Material points from the nodal coordinates = EXUDYN's own body output; theta and tip deflection by geometry."""
    import exudyn as exu

    arm = flexarm.cases.liu2018()
    model = er.ExudynArm(er.ArmSpec.from_flexarm(arm), (0.3, 1.2), elements=8, dtheta=(0.5, -1.0))
    model.simulate(0.02, 1e-4, torque=er.torque_pulse([300.0, 100.0], 0.1))
    q, v = model.state()
    o, alpha = model.link_frame(0, q)
    c, s_ = np.cos(alpha), np.sin(alpha)
    R = np.array([[c, -s_], [s_, c]])
    s = np.linspace(0.0, 2.0, 7)
    local, _ = model.link_points(0, q, v, s)
    h = 2.0 / 8
    for sj, p in zip(s, local):
        e = min(int(sj / h), 7)
        out = model.mbs.GetObjectOutputBody(model.cables[0][e], exu.OutputVariableType.Position,
                                            localPosition=[sj - e * h, 0.0, 0.0])
        np.testing.assert_allclose(R @ p + o, out[:2], atol=1e-12)
    theta, dtheta = model.joint_angles(q, v)
    tips = model.tip_positions(q)
    # theta_2 = root tangent of link 2 - tip tangent of link 1 (from the cable's end slopes)
    i0 = model.mbs.GetNodeODE2Index(model.cable_nodes[0][-1])
    i1 = model.mbs.GetNodeODE2Index(model.cable_nodes[1][0])
    a1 = np.arctan2(q[i0 + 3], q[i0 + 2])
    a2 = np.arctan2(q[i1 + 3], q[i1 + 2])
    assert abs(theta[1] - (a2 - a1)) < 1e-9
    d = model.tip_deflections(q)
    assert abs(d[0] - (-s_ * (tips[0, 0] - o[0]) + c * (tips[0, 1] - o[1]))) < 1e-14
    assert abs(d[0]) > 1e-4  # the run deflected the link


# ------------------------------------------------------------------ frequencies
def test_natural_frequencies_against_exudyn_liu2018():
    """Free joints: payload shapes agree; locked: payload shapes converge slowly, "servo" shapes fast.

    EXUDYN 16 elements/link (its mesh error on these frequencies <= 3e-6, see the
    doc), theta = (0, 1.2).  Measured (w_flexarm / w_EXUDYN - 1), first two: free
    payload m=4 <= 1.2e-5, m=2 <= 8.5e-4; locked servo m=4 <= 1.1e-5; locked payload
    m=4 4.7e-3 and 3.9e-2.
    """
    make = flexarm.cases.liu2018
    spec = er.ArmSpec.from_flexarm(make())
    theta = (0.0, 1.2)
    ref = {j: er.ExudynArm(spec, theta, elements=16, joints=j).frequencies(2) for j in ("free", "locked")}

    def rel(m, boundary, joints):
        return make(modes=m, mode_boundary=boundary).natural_frequencies(theta, joints)[:2] / ref[joints] - 1

    assert np.all(np.abs(rel(4, "payload", "free")) < 5e-5)
    assert np.all(np.abs(rel(2, "payload", "free")) < 2e-3)
    assert np.all(np.abs(rel(4, "servo", "locked")) < 5e-5)
    assert np.all(np.abs(rel(4, "servo", "free")) < 2e-4)
    # Ritz: an assumed-modes model is stiffer than the continuum (EXUDYN's own error 3e-6 allowed)
    for boundary in ("payload", "servo"):
        for joints in ("free", "locked"):
            assert np.all(rel(2, boundary, joints) > -1e-5)
    slow = rel(4, "payload", "locked")
    assert np.all(slow > 3e-3) and np.all(slow > 100 * np.abs(rel(4, "servo", "locked")))


def test_geared_elbow_rotor_loads_link1_tip_even_with_free_joints():
    """geared_two_link: the elbow rotor sits on link 1's tip, so payload shapes converge slowly for *free* joints too.

    The rotor turns at omega_carrier + N dtheta_2: with joint 2 free, a rotation of
    link 1's tip cross-section spins it (J_m (N - 1)^2 ~ the reflected 25.6 kg m^2)
    unless link 2 follows, so the rotor loads link 1's tip with a bending moment,
    which payload shapes (phi''(l) = 0, J_1 = 0) cannot carry.  EXUDYN 16
    elements (mesh error 3.3e-6), theta = (0, 1.2); measured, first four free
    frequencies: payload m = 2/4/6 2.7e-2 / 1.1e-2 / 6.9e-3 (like the locked ones),
    servo m = 4 2.6e-5, m = 6 9.5e-7; the same arm without the elbow rotor:
    payload m = 4 5.6e-6 on the first two.  Agreement of the servo shapes also
    validates flexarm's rotor model against EXUDYN's (a geared rotor body and a
    coordinate constraint, built independently).
    """
    theta = (0.0, 1.2)

    def errors(arm_changes, m, boundary, joints="free"):
        make = lambda mm, b: flexarm.cases.geared_two_link(modes=mm, mode_boundary=b).replace(**arm_changes)  # noqa: E731
        ref = er.ExudynArm(er.ArmSpec.from_flexarm(make(2, "payload")), theta, elements=16,
                           joints=joints).frequencies(4)
        return make(m, boundary).natural_frequencies(theta, joints)[:4] / ref - 1

    payload = [np.abs(errors({}, m, "payload")) for m in (2, 4, 6)]
    assert np.all(payload[1] > 3e-3) and np.all(payload[2] > 3e-3)  # slow, like 1/m
    assert np.all(payload[0] > payload[1]) and np.all(payload[1] > payload[2])
    assert np.all(np.abs(errors({}, 4, "servo")) < 1e-4)
    assert np.all(np.abs(errors({}, 6, "servo")) < 1e-5)
    assert np.all(np.abs(errors({}, 4, "servo", "locked")) < 1e-4)
    # the cause: without the elbow rotor the payload shapes converge fast again (free joints)
    no_elbow_rotor = {"rotor_inertia": (2e-3, 0.0)}
    assert np.all(np.abs(errors(no_elbow_rotor, 4, "payload")[:2]) < 5e-5)


# ------------------------------------------------------------------ rotors
def test_geared_rotor_kinematics_and_equivalent_inertias():
    """A rotor on the carrier turning at omega_carrier + N dtheta.

    On joint 1 (carrier = ground) it is a hub inertia J_m N^2; on a locked joint 2
    it turns with the weld, i.e. adds J_m; a free geared elbow is not a hub of
    J_m N^2; and in motion its rotation relative to the carrier is N theta.
    """
    arm = flexarm.cases.geared_two_link()
    Jm, N = 1.0e-3, 100.0
    theta = (0.0, 1.2)
    none = dict(rotor_inertia=(0.0, 0.0), gear_ratio=(1.0, 1.0))
    rotor1 = _spec(arm, hub_inertia=(0.0, 25.6), rotor_inertia=(Jm, 0.0), gear_ratio=(N, 1.0))
    np.testing.assert_allclose(er.ExudynArm(rotor1, theta, elements=4).frequencies(4),
                               er.ExudynArm(_spec(arm, hub_inertia=(Jm * N**2, 25.6), **none), theta,
                                            elements=4).frequencies(4),
                               rtol=1e-6)  # round-off of the constraint projection: 3e-8
    rotor2 = _spec(arm, hub_inertia=(10.0, 25.6), rotor_inertia=(0.0, 0.2), gear_ratio=(1.0, 160.0))
    np.testing.assert_allclose(er.ExudynArm(rotor2, theta, elements=4, joints="locked").frequencies(4),
                               er.ExudynArm(_spec(arm, hub_inertia=(10.0, 25.8), **none), theta, elements=4,
                                            joints="locked").frequencies(4), rtol=1e-6)
    # a free geared elbow differs from a hub of J_m N^2 (the rotor also turns with the carrier)
    rotor2f = er.ExudynArm(_spec(arm, hub_inertia=(10.0, 0.0), rotor_inertia=(0.0, 1e-3), gear_ratio=(1.0, 160.0)),
                           theta, elements=4).frequencies(2)
    hub2f = er.ExudynArm(_spec(arm, hub_inertia=(10.0, 25.6), **none), theta, elements=4).frequencies(2)
    assert np.all(np.abs(rotor2f / hub2f - 1) > 1e-4)
    # kinematics in motion, the default arm's own drives (J_m = 2e-3, 1e-3 kg m^2, N = 160)
    model = er.ExudynArm(er.ArmSpec.from_flexarm(arm), theta, elements=4)
    model.simulate(0.1, 5e-4, torque=er.torque_pulse([2000.0, 500.0], 0.1))
    q, v = model.state()
    th, dth = model.joint_angles(q, v)
    assert np.all(np.abs(dth) > 0.1)
    for i in range(2):
        r = model.mbs.GetNodeODE2Index(model.rotor_nodes[i]) + 2
        c = model.carrier_nodes[i]
        qc, vc = (0.0, 0.0) if c is None else (q[model.mbs.GetNodeODE2Index(c) + 2], v[model.mbs.GetNodeODE2Index(c) + 2])
        assert abs((q[r] - qc) - 160.0 * (th[i] - theta[i])) < 1e-8 * 160.0
        assert abs((v[r] - vc) - 160.0 * dth[i]) < 1e-6 * 160.0 * abs(dth[i])


# ------------------------------------------------------------------ open loop
def _rel(a, ref):
    th = np.abs(a["theta"] - ref["theta"]).max(axis=0) / np.abs(ref["theta"] - ref["theta"][0]).max(axis=0)
    d = np.abs(a["tip_deflection"] - ref["tip_deflection"]).max(axis=0) / np.abs(ref["tip_deflection"]).max(axis=0)
    return th, d


def test_small_amplitude_open_loop_agrees_on_the_geared_arm():
    """Linear regime (d / l ~ 3e-6): joint angles to 3e-4, tip deflections to 2e-3, relative.

    EXUDYN 8 elements, step 1e-4 s; against EXUDYN 16 elements / 5e-5 s the same
    run changes by <= 5e-5 (theta) and 3e-4 (d); flexarm servo m=4 then differs by
    4e-6 / 5e-5 (theta) and 1.6e-4 / 6e-5 (d) (docs/validation_exudyn.md).
    """
    mk = lambda m: flexarm.cases.geared_two_link(modes=m, damping_ratio=0.0, mode_boundary="servo")  # noqa: E731
    tau = er.torque_pulse([2.0, 0.5], 0.5)
    ref = er.ExudynArm(er.ArmSpec.from_flexarm(mk(2)), (0.0, 1.2), elements=8).simulate(0.6, 1e-4, torque=tau,
                                                                                      record_every=10)
    th, d = _rel(er.flexarm_open_loop(mk(4), tau, 0.6, 5e-5, record_every=20, theta0=(0.0, 1.2)), ref)
    assert np.all(th < 3e-4), th
    assert np.all(d < 2e-3), d


def test_joint_torque_loads_the_inner_link_tip_with_a_moment():
    """liu2018 (no joint-2 inertia): the elbow torque bends link 1 by a tip moment the payload shapes cannot carry.

    In the linear regime theta_2 differs from EXUDYN (32 elements, 2.5e-5 s) by
    3.6e-2 with 4 payload shapes and 9.3e-3 with 4 servo shapes (2.2e-2 and 2.1e-3
    with 6); EXUDYN's own changes there are 6e-4 (mesh) and 4e-4 (step), and
    about 2e-3 at the 8 elements / 1e-4 s used here.
    """
    mk = lambda m, b: flexarm.cases.liu2018(modes=m, mode_boundary=b)  # noqa: E731
    tau = er.torque_pulse([0.2, 0.05], 0.5)
    ref = er.ExudynArm(er.ArmSpec.from_flexarm(mk(2, "payload")), (0.0, 1.2), elements=8).simulate(
        0.6, 1e-4, torque=tau, record_every=10)
    th_p, _ = _rel(er.flexarm_open_loop(mk(4, "payload"), tau, 0.6, 5e-5, record_every=20, theta0=(0.0, 1.2)), ref)
    th_s, _ = _rel(er.flexarm_open_loop(mk(4, "servo"), tau, 0.6, 5e-5, record_every=20, theta0=(0.0, 1.2)), ref)
    assert th_p[1] > 2e-2 and th_s[1] < 0.5 * th_p[1], (th_p, th_s)


def test_large_amplitude_residual_falls_with_foreshortening():
    """Large motion (theta ~ 1.6-2 rad, d / l ~ 1 %): foreshortening cuts the residual by more than 10.

    Without ``geometric_nonlinearity`` the chord of a bent link keeps its length, as
    it does not in EXUDYN's geometrically exact cable, and a residual appears that
    more modes do not cure; with it the residual falls to the level of the small
    amplitudes.  Before / after, servo shapes, m = 3 (EXUDYN 8 elements, 1e-4 s;
    measured, theta_1, theta_2, d_1, d_2): 6.1e-5, 6.0e-5, 7.4e-3, 1.6e-2 ->
    1.9e-6, 2.2e-6, 2.4e-4, 4.6e-4 (m = 4 the same to two digits; against EXUDYN
    with 16 elements, 5e-5 s: 7.5e-3, 1.6e-2 -> 2.4e-4, 4.7e-4 in d, its own mesh
    and step changes <= 5e-4, docs/validation_exudyn.md).
    """
    mk = lambda fs: flexarm.cases.geared_two_link(modes=3, damping_ratio=0.0, mode_boundary="servo").replace(  # noqa: E731
        geometric_nonlinearity=fs)
    tau = er.torque_pulse([6000.0, 1500.0], 0.5)
    ref = er.ExudynArm(er.ArmSpec.from_flexarm(mk(False)), (0.0, 1.2), elements=8).simulate(1.0, 1e-4, torque=tau,
                                                                                           record_every=10)
    assert np.abs(ref["theta"] - ref["theta"][0]).max() > 1.5
    before, after = (np.concatenate(_rel(er.flexarm_open_loop(mk(fs), tau, 1.0, 1e-4, record_every=10,
                                                              theta0=(0.0, 1.2)), ref)) for fs in (False, True))
    assert np.all(before[2:] > 5e-3) and np.all(before[:2] > 3e-5), before
    assert np.all(after < 0.1 * before), (before, after)
    assert np.all(after[2:] < 1e-3) and np.all(after[:2] < 1e-5), after


# ------------------------------------------------------------------ closed loop
@pytest.mark.parametrize("name", ["pd", "adrc-pd", "adrc-npd"])
def test_closed_loop_on_the_default_arm(name):
    """The same sampled-data controller on flexarm's default arm and on EXUDYN's agrees to ~3e-5 rad.

    geared_two_link as shipped (2 modes, 1 % modal damping) in flexarm; in EXUDYN
    the cable's stiffness-proportional damping matched on each link's first mode
    (:func:`exudyn_reference.matched_bending_damping`).  Paper's settings, 0.5 ms,
    0.6 s of the maneuver; EXUDYN 8 elements, step 0.25 ms.  Measured max |dtheta|
    (rad): 3.9e-5 (pd), 3.1e-5, 3.3e-5 against this EXUDYN run, 2.9e-5 against
    EXUDYN with 32 elements and 62.5 us, whose difference to this run is itself
    up to 4.1e-5; tip deflections 5.4e-3 relative (EXUDYN's own change 7.7e-4).
    """
    design = flexarm.cases.geared_two_link()
    ctrl = flexarm.controllers.from_paper(name, design)
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))
    spec = er.ArmSpec.from_flexarm(design, bending_damping=er.matched_bending_damping(design))
    ex = er.closed_loop(design, ctrl, traj, 0.6, spec, elements=8, substeps=2)
    fa = flexarm.simulate(design, ctrl, traj, duration=0.6, dt=5e-4, plant=design)
    th = np.asarray(fa.theta)
    assert np.abs(th - th[0]).max(axis=0).min() > 0.04  # both joints moved (pd lags: 0.2, 0.045 rad)
    assert np.abs(ex["theta"] - th).max() < 1e-4
    d = np.asarray(fa.tip_deflection)
    assert np.all(np.abs(ex["tip_deflection"] - d).max(axis=0) < 1.5e-2 * np.abs(d).max(axis=0))


def test_pd_with_joint_rate_feedback_on_the_geared_arm():
    """With geared drives the elbow's high-frequency inertia is the rotor's J_m N^2, not the link's continuum.

    On the hub-less liu2018-like arm 1/N_theta2theta2 fell with the mode count
    towards 0 (1.6, 0.19, 0.056 kg m^2 for m = 2, 4, 6 on the former arm) and the
    sampled PD diverged on EXUDYN.  With the elbow rotor it stays at the reflected
    25.6 kg m^2 to 2 % for m <= 6 (K_D T / J = 0.005 per 0.5 ms sample); it
    still falls in the limit (the carrier's tip rotation can let theta_2 move
    while the rotor stands still; 19.4 kg m^2 at m = 16), but through modes far
    above the sampling rate.  The sampled PD loop on the default (1 %-damped)
    plant is linearly stable for every mode count; EXUDYN's undamped cable at
    62.5 us runs it without diverging (it diverged within 0.02-0.16 s before).
    """
    from flexarm.analysis.linearization import linearize_closed_loop

    design = flexarm.cases.geared_two_link()
    reflected = design.reflected_inertia()[1]
    inertia = {}
    for m in (2, 4, 6, 16):
        arm = flexarm.cases.geared_two_link(modes=m)
        inertia[m] = 1.0 / np.linalg.inv(arm.mass_matrix(arm.configuration([0.0, 0.0])))[1, 1]
    assert all(abs(inertia[m] / reflected - 1) < 0.02 for m in (2, 4, 6))
    assert inertia[16] < 0.8 * reflected
    ctrl = flexarm.controllers.from_paper("pd", design)
    for m in (2, 6, 16):
        lin = linearize_closed_loop(ctrl, (0.0, 0.0), plant=flexarm.cases.geared_two_link(modes=m), sampled=True)
        assert lin.is_stable, (m, lin.spectral_abscissa)
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))
    ex = er.closed_loop(design, ctrl, traj, 0.3, er.ArmSpec.from_flexarm(design), elements=8, substeps=8)
    assert np.all(np.isfinite(ex["theta"])) and np.abs(ex["tip_deflection"]).max() < 0.01
