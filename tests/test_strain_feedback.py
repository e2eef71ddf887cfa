"""Joint PD + strain-rate feedback, "pd-strain" (flexarm.control.strain_feedback): the designed first-mode damping
in the design loop, in the independently linearised sampled loop and in the nonlinear simulation's decay; the
first-order modal theory; compiled against the reference loop; CLI, sweep spec and bad input."""

import json
import math
import subprocess
import sys
from math import pi

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

import flexarm
from flexarm.analysis.linearization import linearize_sampled
from flexarm.control.strain_feedback import (DEFAULT_DESIGN_PERIOD, StrainRateFeedback, design_strain_rate_feedback,
                                             modal_rate_direction)


@pytest.fixture(scope="module")
def arm():
    return flexarm.cases.geared_two_link()


@pytest.fixture(scope="module")
def ctrl(arm):
    return flexarm.controllers.build("pd-strain", arm)


def _nearest(lam, target):
    return lam[np.argmin(np.abs(lam - target))]


@pytest.mark.parametrize("zeta, mode", [(0.15, 1), (0.3, 1), (0.6, 1), (0.2, 2)])
def test_the_design_loop_has_the_stated_damping(arm, zeta, mode):
    c = flexarm.controllers.build("pd-strain", arm, zeta=zeta, strain_mode=mode)
    d = c.design
    assert d.zeta == pytest.approx(zeta, abs=1e-10) and d.mode == mode
    lam = np.linalg.eigvals(d.A0 + d.scale * d.A1)
    l = _nearest(lam, d.eigenvalue)
    assert -l.real / abs(l) == pytest.approx(zeta, abs=1e-10)
    # the targeted mode is the free-joint mode of that number (its frequency moves by a few per cent)
    w = arm.natural_frequencies(d.theta, "free")[mode - 1]
    assert abs(abs(l) / w - 1) < 0.05
    np.testing.assert_allclose(c.fast_law.gains, d.scale * d.direction)
    assert np.max(lam.real) < 0


def test_modal_rate_feedback_acts_on_the_targeted_mode_only(arm):
    # Delta(2 zeta omega) = g |b|^2 to first order on the target mode; the next modes keep their damping
    theta = np.zeros(2)
    pd = flexarm.controllers.from_paper("pd", arm)
    b, c, w = modal_rate_direction(arm, theta, 1)
    small = design_strain_rate_feedback(arm, pd.torque_kp, pd.torque_kd, theta, zeta=0.11)
    assert small.scale * (b @ b) / (2 * w) == pytest.approx(0.11 - small.zeta_open, rel=0.05)
    big = design_strain_rate_feedback(arm, pd.torque_kp, pd.torque_kd, theta, zeta=0.5)
    open_lam = np.linalg.eigvals(big.A0)
    closed = big.eigenvalues
    for m in (2, 3, 4):
        wm = arm.natural_frequencies(theta, "free")[m - 1]
        lo = _nearest(open_lam, 1j * wm)
        lc = _nearest(closed, lo)
        assert -lc.real / abs(lc) > 0.9 * (-lo.real / abs(lo)), m
    # the gain points where the mode is: c^T psi_j = 0 for the other free modes (S-orthogonality)
    M = arm.mass_matrix(arm.configuration(theta))
    S = M[2:, 2:] - M[:2, 2:].T @ np.linalg.solve(M[:2, :2], M[:2, 2:])
    _, psi = scipy.linalg.eigh(arm.arrays.stiff[2:, 2:], S)  # psi^T S psi = I
    assert abs(c @ psi[:, 0]) == pytest.approx(1.0, rel=1e-10) and np.all(np.abs(c @ psi[:, 1:]) < 1e-9)


def test_the_sampled_loop_linearised_independently_has_the_design_damping(arm):
    # flexarm.analysis.linearization.sampled_loop_numerically: ZOH at 0.5 ms, the TD's difference equation, from
    # the parts' Python steps -- not the design's continuous model; sampling costs 1-3 % of the damping
    for zeta in (0.2, 0.3, 0.5):
        c = flexarm.controllers.build("pd-strain", arm, zeta=zeta)
        lin = linearize_sampled(c, c.design.theta)
        assert lin.is_stable
        l = _nearest(lin.eigenvalues, c.design.eigenvalue)
        assert -l.real / abs(l) == pytest.approx(zeta, rel=0.02)
        assert abs(l) == pytest.approx(abs(c.design.eigenvalue), rel=0.025)
    # true rates, no TD: the design uses the rates themselves
    c = flexarm.controllers.build("pd-strain", arm, rate_source="true")
    assert c.design.h0 is None and c.estimator == ()
    l = _nearest(linearize_sampled(c, c.design.theta).eigenvalues, c.design.eigenvalue)
    assert -l.real / abs(l) == pytest.approx(0.3, rel=0.02)


def _first_mode_decay(arm, ctrl, amplitude=1e-3, duration=0.4):
    """Damping ratio and frequency of the first mode in the nonlinear simulation, started on its shape.

    The first free-joint mode's coordinate eta = c^T q (S-orthogonal to the others) is fitted with
    a exp(-s t) cos(w t + p) + c0 + c1 t (the slow joint loop adds the drift) after 10 ms.
    """
    b, c, _ = modal_rate_direction(arm, np.zeros(2), 1)
    M = arm.mass_matrix(arm.configuration(np.zeros(2)))
    S = M[2:, 2:] - M[:2, 2:].T @ np.linalg.solve(M[:2, :2], M[:2, 2:])
    psi = np.linalg.solve(S, c)
    x0 = arm.configuration(np.zeros(2))
    x0[2:] = amplitude * psi / np.abs(psi).max()
    res = flexarm.simulate(arm, ctrl, flexarm.trajectories.Step(final=(0.0, 0.0)), duration=duration, x0=x0)
    eta = res.q @ c
    m = res.t > 0.01

    def f(t, a, s, w, ph, c0, c1):
        return a * np.exp(-s * t) * np.cos(w * t + ph) + c0 + c1 * t

    p, _ = scipy.optimize.curve_fit(f, res.t[m], eta[m], p0=[eta[0], 20.0, 90.0, 0.0, 0.0, 0.0])
    fit_error = np.abs(eta[m] - f(res.t[m], *p)).max() / abs(p[0])
    return p[1] / math.hypot(p[1], p[2]), math.hypot(p[1], p[2]), fit_error


def test_the_nonlinear_simulation_decays_at_the_designed_rate(arm, ctrl):
    zeta, w, fit_error = _first_mode_decay(arm, ctrl)
    assert fit_error < 0.01  # one damped mode describes the response
    lin = linearize_sampled(ctrl, ctrl.design.theta)
    l = _nearest(lin.eigenvalues, ctrl.design.eigenvalue)
    assert zeta == pytest.approx(-l.real / abs(l), rel=0.01)  # the sampled linearisation's prediction
    assert zeta == pytest.approx(0.3, rel=0.02)  # the design value
    assert w == pytest.approx(abs(l), rel=0.01)
    # the PD alone (no strain feedback): the same measurement gives its own, three times lighter damping.  The
    # paper's PD without its fast loop, written as this composition with zero strain gains (tau_f = 0 exactly; the
    # rate TD runs but drives nothing), so that it runs on the loop compiled above
    pd = flexarm.controllers.from_paper("pd", arm, fast=False)
    alone = flexarm.controllers.Controller(name="pd-alone", design_arm=arm, prefilter=pd.prefilter,
                                           estimator=ctrl.estimator, slow_law=pd.slow_law,
                                           fast_law=StrainRateFeedback(gains=np.zeros_like(ctrl.fast_law.gains)))
    zeta_pd, _, _ = _first_mode_decay(arm, alone)
    assert zeta_pd == pytest.approx(ctrl.design.zeta_open, rel=0.02) and zeta_pd < 0.35 * zeta


def test_pd_strain_is_the_paper_pd_with_strain_rate_feedback(arm, ctrl):
    pd = flexarm.controllers.from_paper("pd", arm)
    assert ctrl.slow_law == pd.slow_law  # the paper's PD baseline gains
    assert isinstance(ctrl.fast_law, StrainRateFeedback) and ctrl.fast_law.gains.shape == (2, arm.n_modes)
    assert type(ctrl.estimator[0]).__name__ == "DeflectionRateTD" and ctrl.compiled
    assert ctrl.design.h0 == DEFAULT_DESIGN_PERIOD
    # a given strain_gain is used as it is and reports its damping
    g = flexarm.controllers.build("pd-strain", arm, strain_gain=ctrl.design.scale)
    assert g.design.zeta == pytest.approx(0.3, abs=1e-8)
    d = ctrl.describe()["design"]
    assert d["zeta"] == pytest.approx(0.3) and d["mode"] == 1


def test_pd_strain_compiled_equals_the_reference_loop(arm, ctrl):
    from flexarm.simulation._reference import simulate_reference
    from flexarm.simulation.loop import _build_result, prepare, run_compiled

    # pd-strain's loop, which the decay test and the command line run too.  (An input shaper in front, "zv+pd-strain",
    # is the registry's shaper-plus-name composition, compiled and compared on other schemes in
    # tests/test_input_shaping.py; the strain-rate part is this loop's.)
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(50.0, 50.0))
    setup = prepare(arm, ctrl, traj, duration=0.15, plant=arm.with_payload_increase(10.0),
                    sensors=flexarm.Sensors(deflection_noise=1e-5, seed=3))
    status, _, _, _ = run_compiled(setup)
    assert status == 0
    comp = _build_result(setup, setup.n_saved)
    ref = simulate_reference(setup)
    for name, a, r in (("x", np.hstack([comp.theta, comp.q]), ref["x"]), ("tau_f", comp.tau_f, ref["tau_f"]),
                       ("tau", comp.tau_applied, ref["tau"])):
        assert np.abs(a - r).max() / max(1.0, np.abs(r).max()) < 1e-9, name
    # the strain-rate torque was active
    assert np.abs(comp.tau_f).max() > 10.0
    # the shaped variant is this composition behind a shaper, every part compiled
    shaped = flexarm.controllers.build("zv+pd-strain", arm)
    assert [role for role, _ in shaped.parts] == ["prefilter"] + [role for role, _ in ctrl.parts][1:]
    assert type(shaped.prefilter).__name__ == "InputShaper" and shaped.compiled
    assert type(shaped.fast_law) is StrainRateFeedback and np.array_equal(shaped.fast_law.gains, ctrl.fast_law.gains)


def test_pd_strain_refuses_bad_input(arm):
    with pytest.raises(ValueError, match="already damps"):
        flexarm.controllers.build("pd-strain", arm, zeta=0.05)
    with pytest.raises(ValueError, match="zeta"):
        flexarm.controllers.build("pd-strain", arm, zeta=1.5)
    with pytest.raises(ValueError, match="strain_mode"):
        flexarm.controllers.build("pd-strain", arm, strain_mode=9)
    with pytest.raises(ValueError, match="unknown parameter"):
        flexarm.controllers.build("pd-strain", arm, eso_omega0=20.0)
    with pytest.raises(ValueError, match="strain_gain"):
        flexarm.controllers.build("pd-strain", arm, strain_gain=-1.0)
    with pytest.raises(ValueError, match="gains"):
        StrainRateFeedback(gains=np.ones(3))
    with pytest.raises(ValueError, match="gravity"):
        flexarm.controllers.build("pd-strain", arm.replace(gravity=(0.0, -9.81)))


def test_pd_strain_runs_from_the_cli_and_a_sweep_spec(tmp_path):
    out = subprocess.run([sys.executable, "-m", "flexarm.cli", "simulate", "--case", "geared_two_link", "--controller",
                          "pd-strain", "--set", "zeta=0.4", "--speed", "50", "--duration", "0.3", "--json"],
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["status"] == "ok"
    from flexarm.experiments.sweep import load_results, load_spec, run_sweep

    spec = tmp_path / "strain.toml"
    spec.write_text("""
[arm]
case = "geared_two_link"
[simulation]
duration = 0.2
[grid]
controller = ["pd", "pd-strain"]
[controller.pd-strain]
zeta = 0.25
""")
    summary = run_sweep(load_spec(spec), tmp_path / "store", workers=1, progress=False)
    assert (summary.total, summary.failed) == (2, 0)
    df = load_results(tmp_path / "store")
    arm = flexarm.cases.geared_two_link()
    res = flexarm.simulate(arm, flexarm.controllers.build("pd-strain", arm, zeta=0.25),
                           flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0)), duration=0.2)
    row = df[df.controller == "pd-strain"].iloc[0]
    assert row["peak_torque_2"] == pytest.approx(res.metrics()[1]["peak_torque"], rel=1e-12)


def test_the_default_zeta_is_a_property_of_the_geared_arm_not_reachable_on_liu2018():
    # Why zeta = 0.3 is refused on liu2018 (issue 13): its joints have no hub or rotor inertia, so the paper's
    # joint PD (kd M_ii) holds them nearly locked at the flexible frequencies; the lightly damped mode of the
    # PD loop is then near a locked-joint frequency, not the free-joint one the design's direction is built on.
    from unittest import mock

    for name, near in (("liu2018", "locked"), ("geared_two_link", "free")):
        a = getattr(flexarm.cases, name)()
        n = a.n_joints
        M = a.mass_matrix(a.configuration(np.zeros(n)))
        K = a.arrays.stiff[n:, n:]
        locked = np.sqrt(scipy.linalg.eigh(K, M[n:, n:], eigvals_only=True))
        free = np.sqrt(scipy.linalg.eigh(K, M[n:, n:] - M[n:, :n] @ np.linalg.solve(M[:n, :n], M[:n, n:]),
                                         eigvals_only=True))
        d = flexarm.controllers.build("pd-strain", a, strain_gain=1e-6).design  # the open loop (g ~ 0)
        w = abs(d.eigenvalue)  # the PD loop's mode the design follows for mode 1
        rel = lambda ref: np.min(np.abs(ref - w)) / w  # noqa: E731
        assert rel(locked if near == "locked" else free) < 0.01, (name, w, locked, free)
        assert rel(free if near == "locked" else locked) > 0.05, (name, w, locked, free)
    arm2 = flexarm.cases.liu2018()
    d = flexarm.controllers.build("pd-strain", arm2, strain_gain=1e-6).design
    b, c, omega = modal_rate_direction(arm2, np.zeros(2), 1)
    g_ref = 2.0 * omega / float(b @ b)
    # along mode 1's direction the damping of that mode only falls (so no zeta above the PD's is reachable) ...
    for g in (0.01 * g_ref, 0.1 * g_ref):
        lam = d.mode_eigenvalue(g)
        assert -lam.real / abs(lam) < d.zeta_open
    with pytest.raises(ValueError, match=r"zeta = 0\.3 is out of range: .*88\.\d+ rad/s.*strain_mode.*strain_gain"):
        flexarm.controllers.build("pd-strain", arm2)
    # ... while mode 2's direction adds damping to it: the fuzz baseline on liu2018 (tests/test_fuzz_control.py)
    c2 = flexarm.controllers.build("pd-strain", arm2, strain_mode=2, zeta=0.04)
    ev = np.linalg.eigvals(c2.design.A0 + c2.design.scale * c2.design.A1)
    lam = _nearest(ev, c2.design.eigenvalue)
    assert -lam.real / abs(lam) == pytest.approx(0.04, abs=1e-9) and abs(lam) == pytest.approx(abs(d.eigenvalue), rel=0.01)
    assert ev.real.max() < 0.0
    # every parameter is checked before the design starts
    with mock.patch("flexarm.control.strain_feedback.design_strain_rate_feedback",
                    side_effect=AssertionError("design reached")):
        for kw, field in [({"eso_input": "Applied"}, "eso_input"), ({"strain_gain": math.inf}, "strain_gain"),
                          ({"strain_mode": 5}, "strain_mode"), ({"zeta": math.nan}, "zeta"),
                          ({"rate_td_h0": 1e9}, "rate_td_h0"), ({"poles": 1e7}, "poles"),
                          ({"initial_theta": [2e3, 0.0]}, "initial_theta"), ({"torque_kd": [1.0, 1e30]}, "torque_kd")]:
            with pytest.raises(ValueError, match=field):
                flexarm.controllers.build("pd-strain", arm2, **kw)
