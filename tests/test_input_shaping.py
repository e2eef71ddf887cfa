"""Input shaping (flexarm.control.input_shaping): the ZV / ZVD / EI impulses against their closed forms, the
shaped step on a lightly damped second-order mode against Singer & Seering's residual vibration and the
insensitivity curves, the first mode of the default arm's linearised loop, the part compiled and in Python,
the "SHAPER+NAME" registry, chained prefilters, the CLI and sweep specs."""

import json
import math
import subprocess
import sys
from math import pi

import numpy as np
import pytest
import scipy.optimize
import scipy.signal

import flexarm
from flexarm.control.contract import Controller, NoPrefilter, RunContext
from flexarm.control.input_shaping import (InputShaper, Shaper, design_shaper, ei_shaper, flexible_mode, zv_shaper,
                                           zvd_shaper, input_shaper_step_k)
from flexarm.simulation._reference import new_bus

T = 1.0e-3  # control period of the single-mode tests (s)


@pytest.fixture(scope="module")
def arm():
    return flexarm.cases.geared_two_link()


def _K(zeta):
    return math.exp(-zeta * pi / math.sqrt(1 - zeta**2))


# --------------------------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("omega, zeta", [(10.0, 0.0), (10.0, 0.05), (91.7, 0.0107), (3.0, 0.3)])
def test_zv_and_zvd_impulses_are_singer_and_seerings_closed_forms(omega, zeta):
    K = _K(zeta)
    Td = 2 * pi / (omega * math.sqrt(1 - zeta**2))
    zv, zvd = zv_shaper(omega, zeta), zvd_shaper(omega, zeta)
    np.testing.assert_allclose(zv.amplitudes, [1 / (1 + K), K / (1 + K)], rtol=1e-14)
    np.testing.assert_allclose(zv.times, [0, Td / 2], rtol=1e-14)
    np.testing.assert_allclose(zvd.amplitudes, [1 / (1 + K) ** 2, 2 * K / (1 + K) ** 2, K**2 / (1 + K) ** 2], rtol=1e-14)
    np.testing.assert_allclose(zvd.times, [0, Td / 2, Td], rtol=1e-14)
    # ZVD is ZV convolved with itself
    both = zv.convolve(zv)
    np.testing.assert_allclose([both.amplitudes[0], both.amplitudes[1] + both.amplitudes[2], both.amplitudes[3]],
                               zvd.amplitudes, rtol=1e-13)
    # zero residual vibration at the design mode; near it ZV's grows linearly with the frequency error, ZVD's
    # (zero derivative too) quadratically
    assert zv.residual(omega, zeta) < 1e-14 and zvd.residual(omega, zeta) < 1e-14
    h = 1e-3 * omega
    assert zv.residual(omega + h, zeta) / zv.residual(omega + h / 2, zeta) == pytest.approx(2.0, rel=2e-3)
    assert zvd.residual(omega + h, zeta) / zvd.residual(omega + h / 2, zeta) == pytest.approx(4.0, rel=2e-3)


@pytest.mark.parametrize("V", [0.01, 0.05, 0.1])
def test_undamped_ei_is_the_closed_form_and_meets_its_conditions(V):
    omega = 5.0
    ei = ei_shaper(omega, 0.0, V)
    np.testing.assert_allclose(ei.amplitudes, [(1 + V) / 4, (1 - V) / 2, (1 + V) / 4], rtol=1e-14)
    np.testing.assert_allclose(ei.times, [0, pi / omega, 2 * pi / omega], rtol=1e-14)
    # V at the modelling frequency, a hump there, zero vibration at the two roots of cos(pi r) = -(1 - V)/(1 + V)
    assert ei.residual(omega) == pytest.approx(V, rel=1e-12)
    r = math.acos(-(1 - V) / (1 + V)) / pi
    assert ei.residual(r * omega) < 1e-12 and ei.residual((2 - r) * omega) < 1e-12


@pytest.mark.parametrize("zeta, V", [(0.01, 0.05), (0.05, 0.05), (0.1, 0.02), (0.2, 0.1), (0.3, 0.05)])
def test_damped_ei_meets_its_defining_conditions(zeta, V):
    omega = 2.0
    ei = ei_shaper(omega, zeta, V)
    Td = 2 * pi / (omega * math.sqrt(1 - zeta**2))
    assert np.all(ei.amplitudes > 0) and ei.amplitudes.sum() == pytest.approx(1.0, abs=1e-14)
    assert ei.times[2] == pytest.approx(Td, rel=1e-14)
    assert ei.residual(omega, zeta) == pytest.approx(V, rel=1e-10)
    zeros = []
    for lo, hi in ((0.5, 1.0), (1.0, 1.6)):  # one zero below and one above the modelling frequency
        best = scipy.optimize.minimize_scalar(lambda r: ei.residual(r * omega, zeta), bounds=(lo, hi), method="bounded",
                                              options={"xatol": 1e-11})
        assert best.fun < 1e-6
        zeros.append(best.x)
    # between the zeros the vibration stays below about V (the hump sits near the modelling frequency)
    r = np.linspace(*zeros, 401)
    assert ei.residual(r * omega, zeta).max() < 1.02 * V
    # continuous in zeta: nearly undamped -> the closed form
    np.testing.assert_allclose(ei_shaper(omega, 1e-7, V).amplitudes, ei_shaper(omega, 0.0, V).amplitudes, atol=1e-6)


@pytest.mark.parametrize("zeta, V", [(0.01, 0.05), (0.05, 0.1), (0.1, 0.05), (0.2, 0.05), (0.2, 0.1)])
def test_damped_ei_agrees_with_the_published_curve_fits(zeta, V):
    # Singhose, Seering & Singer (1994) fit the damped EI's amplitudes and second impulse time by polynomials
    # in zeta and V (t3 = T_d); an independent check of the equations solved here, to the fits' accuracy
    A1 = 0.24968 + 0.24961 * V + 0.80008 * zeta + 1.23328 * V * zeta + 0.49599 * zeta**2 + 3.17316 * V * zeta**2
    A3 = 0.25149 + 0.21474 * V - 0.83249 * zeta + 1.41498 * V * zeta + 0.85181 * zeta**2 - 4.90094 * V * zeta**2
    t2 = (0.49990 + 0.46159 * V * zeta + 4.26169 * V * zeta**2 + 1.75601 * V * zeta**3 + 8.57843 * V**2 * zeta
          - 108.644 * V**2 * zeta**2 + 336.989 * V**2 * zeta**3)
    omega = 3.0
    Td = 2 * pi / (omega * math.sqrt(1 - zeta**2))
    ei = ei_shaper(omega, zeta, V)
    np.testing.assert_allclose(ei.amplitudes, [A1, 1 - A1 - A3, A3], atol=2.5e-3)
    assert ei.times[1] / Td == pytest.approx(t2, abs=2.5e-3)


def test_shaper_design_refuses_bad_input():
    with pytest.raises(ValueError, match="omega"):
        zv_shaper(-1.0)
    with pytest.raises(ValueError, match="zeta"):
        zvd_shaper(1.0, 1.0)
    with pytest.raises(ValueError, match="tolerance"):
        ei_shaper(1.0, 0.0, 0.5)
    with pytest.raises(ValueError, match="kind"):
        design_shaper("zvdd", 1.0)
    with pytest.raises(ValueError, match="sum to 1"):
        Shaper([0.5, 0.4], [0.0, 1.0])
    with pytest.raises(ValueError, match="modes"):
        InputShaper(kind="zv", modes=(1, 1))
    with pytest.raises(ValueError, match="configuration"):
        InputShaper(kind="zv", configuration="middle")
    with pytest.raises(ValueError, match="damping"):
        InputShaper(kind="zv", damping=1.5)
    with pytest.raises(ValueError, match="frequency cannot be given"):
        InputShaper(kind="zv", configuration="scheduled", frequency=50.0)


# --------------------------------------------------------------------------------------------- one mode
def _run_part(part, ref, period=T, arm=None, compiled=False):
    """Drive an InputShaper's step over the sampled reference ``ref`` (K, n, 3); returns r (K, n, 3)."""
    K, n, _ = ref.shape
    ctx = RunContext(design_arm=arm, control_period=period, dt=period, n_joints=n, n_modes=1 if arm is None else
                     arm.n_modes, theta0=ref[0, :, 0].copy(), q0=np.zeros(1), reference0=ref[0].copy(), reference=ref)
    arrays = part.arrays(ctx)
    bus = new_bus(n, 1 if arm is None else arm.n_modes)
    step = input_shaper_step_k if compiled else part.python_step
    out = np.empty_like(ref)
    args = tuple(arrays.values())
    for k in range(K):
        bus.ref[:] = ref[k]
        assert step(k, k * period, bus, *args)
        out[k] = bus.r
    return out


def _oscillator_residual(u, omega, zeta, period=T):
    """Amplitude of the free vibration of x'' + 2 zeta omega x' + omega^2 x = omega^2 u (ZOH) at the last sample."""
    A = np.array([[0.0, 1.0], [-omega**2, -2 * zeta * omega]])
    B = np.array([[0.0], [omega**2]])
    Ad, Bd, *_ = scipy.signal.cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), period, "zoh")
    x = np.zeros(2)
    for uk in u:
        x = Ad @ x + Bd[:, 0] * uk
    e1, e2 = x[0] - u[-1], x[1]
    wd = omega * math.sqrt(1 - zeta**2)
    return math.hypot(e1, (e2 + zeta * omega * e1) / wd)


def _discrete_attenuation(part, omega, zeta, period=T):
    """|sum_i A_i [(1 - f_i) z^-m_i + f_i z^-(m_i + 1)]|, z = exp(s T): the interpolated delay line, exactly."""
    arrays = part.arrays(RunContext(design_arm=None, control_period=period, dt=period, n_joints=1, n_modes=1,
                                    theta0=np.zeros(1), q0=np.zeros(1), reference0=np.zeros((1, 3)),
                                    reference=np.zeros((2, 1, 3))))
    s = complex(-zeta * omega, omega * math.sqrt(1 - zeta**2))
    z = np.exp(s * period)
    d = arrays["delay"][0]
    m = np.floor(d)
    f = d - m
    return abs(np.sum(arrays["amp"][0] * ((1 - f) * z ** (-m) + f * z ** (-m - 1))))


@pytest.mark.parametrize("kind", ["zv", "zvd", "ei"])
@pytest.mark.parametrize("zeta", [0.0, 0.02])
def test_a_shaped_step_leaves_the_predicted_residual_on_a_lightly_damped_mode(kind, zeta):
    # a unit step shaped by the part (python and compiled steps), ZOH into x'' + 2 zeta w x' + w^2 x = w^2 u
    omega = 2 * pi  # 1 Hz; omega T = 6.3e-3
    K = 3000
    ref = np.zeros((K, 1, 3))
    ref[1:, 0, 0] = 1.0  # step after the first instant
    part = InputShaper(kind=kind, frequency=omega, damping=zeta, tolerance=0.05)
    r = _run_part(part, ref)
    np.testing.assert_array_equal(_run_part(part, ref, compiled=True), r)
    assert r[-1, 0, 0] == pytest.approx(1.0, abs=1e-14)  # unit static gain
    bare = _oscillator_residual(ref[:, 0, 0], omega, zeta)
    shaped = _oscillator_residual(r[:, 0, 0], omega, zeta)
    ratio = shaped / bare
    # exactly the interpolated delay line's attenuation (a linear, time-invariant identity)
    assert ratio == pytest.approx(_discrete_attenuation(part, omega, zeta), rel=1e-8, abs=1e-12)
    # and Singer & Seering's continuous prediction up to the interpolation error (omega T)^2 / 8 per impulse
    sh = design_shaper(kind, omega, zeta, 0.05)
    theory = math.exp(zeta * omega * sh.duration) * sh.residual(omega, zeta)  # same-time ratio
    bound = (omega * T) ** 2 / 8 * math.exp(zeta * omega * sh.duration)
    assert abs(ratio - theory) <= bound
    if kind in ("zv", "zvd"):
        assert ratio < bound  # residual vibration zero at the design frequency
    else:
        assert ratio * math.exp(-zeta * omega * sh.duration) <= 0.05 * (1 + 1e-3) and theory > 0.04  # V, not zero


def test_insensitivity_curves_match_the_closed_forms():
    # design at omega0, plant at r omega0, undamped: ZV |cos(pi r/2)|, ZVD cos^2(pi r/2),
    # EI |(1 - V)/2 + (1 + V)/2 cos(pi r)| (Singer & Seering 1990; Singhose et al. 1994)
    w0, V = 2 * pi, 0.05
    K = 3000
    ref = np.zeros((K, 1, 3))
    ref[1:, 0, 0] = 1.0
    curves = {"zv": lambda r: abs(math.cos(pi * r / 2)), "zvd": lambda r: math.cos(pi * r / 2) ** 2,
              "ei": lambda r: abs((1 - V) / 2 + (1 + V) / 2 * math.cos(pi * r))}
    ratios = np.linspace(0.6, 1.4, 17)
    measured = {}
    for kind, curve in curves.items():
        u = _run_part(InputShaper(kind=kind, frequency=w0, damping=0.0, tolerance=V), ref)[:, 0, 0]
        got = np.array([_oscillator_residual(u, r * w0, 0.0) / _oscillator_residual(ref[:, 0, 0], r * w0, 0.0)
                        for r in ratios])
        want = np.array([curve(r) for r in ratios])
        np.testing.assert_allclose(got, want, atol=(1.4 * w0 * T) ** 2 / 8 + 1e-12)
        measured[kind] = got
    # the 5 % insensitivity band: ZV +-3 %, ZVD +-14 %, EI +-20 % (closed forms: 0.968..1.032, 0.856..1.144, 0.8..1.2)
    fine = np.linspace(0.6, 1.4, 8001)
    for kind, (lo, hi) in {"zv": (0.968, 1.032), "zvd": (0.856, 1.144), "ei": (0.800, 1.200)}.items():
        ok = fine[np.array([curves[kind](r) for r in fine]) <= V]
        assert ok.min() == pytest.approx(lo, abs=1e-3) and ok.max() == pytest.approx(hi, abs=1e-3)
    # EI is flatter than ZVD away from the design frequency, ZVD than ZV
    off = np.abs(ratios - 1) >= 0.15
    assert np.all(measured["ei"][off & (np.abs(ratios - 1) <= 0.2)] < measured["zvd"][off & (np.abs(ratios - 1) <= 0.2)])
    assert np.all(measured["zvd"][np.abs(ratios - 1) > 0] < measured["zv"][np.abs(ratios - 1) > 0])


def test_the_reference_before_t0_is_rest_and_every_column_is_shaped_alike():
    # a ramp in angle with its rate and acceleration columns: r equals the shaper applied to each column,
    # with the history before t = 0 at rest at the initial angle (zero rate and acceleration)
    K = 600
    t = np.arange(K) * T
    ref = np.zeros((K, 2, 3))
    ref[:, 0, 0] = 0.3 + 0.5 * t**2
    ref[:, 0, 1] = t
    ref[:, 0, 2] = 1.0
    ref[:, 1, 0] = -0.2
    part = InputShaper(kind="zvd", frequency=40.0, damping=0.05)
    r = _run_part(part, ref)
    sh = zvd_shaper(40.0, 0.05)

    def delayed(col, tau):
        tt = t - tau
        pos = np.where(tt < 0, 0.3, 0.3 + 0.5 * tt**2) if col == 0 else np.where(tt < 0, 0.0, tt if col == 1 else 1.0)
        return pos

    for col in range(3):
        want = sum(a * delayed(col, tau) for a, tau in zip(sh.amplitudes, sh.times))
        # linear interpolation between samples: exact for the piecewise-linear columns, O(T^2) for the parabola
        np.testing.assert_allclose(r[:, 0, col], want, atol=T**2 + 1e-12 if col == 0 else 1.0 + 1e-12)
        if col == 1:
            assert np.max(np.abs(r[:, 0, 1] - want)) < 1e-12 + T  # the kink at the start, within one sample
    np.testing.assert_allclose(r[:, 1], np.tile([-0.2, 0.0, 0.0], (K, 1)), atol=1e-15)


# --------------------------------------------------------------------------------------------- the default arm
def test_the_closed_loops_vibrate_at_the_free_joint_not_the_locked_joint_frequency(arm):
    # why the shapers are designed on the free-joint mode by default: the first flexible mode of the
    # paper's three loops (sampled, linearised at rest) lies within 3 % of the first free-joint frequency
    from flexarm.analysis.linearization import linearize_closed_loop

    for theta in ([0.0, 0.0], [pi / 3, pi / 4]):
        w_free, _ = flexible_mode(arm, theta, 1, "free")
        w_locked, _ = flexible_mode(arm, theta, 1, "locked")
        assert w_free / w_locked > 1.8
        for name in ("pd", "adrc-pd", "adrc-npd"):
            lam = linearize_closed_loop(flexarm.controllers.from_paper(name, arm), theta, sampled=True).eigenvalues
            osc = lam[(lam.imag > 0) & (np.abs(lam) > 0.5 * w_locked)]
            first = osc[np.argmin(np.abs(osc))]
            assert abs(abs(first) / w_free - 1) < 0.03, (name, theta, abs(first), w_free)


def test_flexible_mode_is_the_damped_eigenproblem_of_the_free_and_locked_arm(arm):
    theta = [0.0, pi / 4]
    for joints in ("free", "locked"):
        undamped = arm.natural_frequencies(theta, joints)
        damped = [flexible_mode(arm, theta, m, joints) for m in range(1, arm.n_modes + 1)]
        # light damping: the frequencies stay within zeta^2 of the undamped ones, the ratios near 1 %
        np.testing.assert_allclose([w for w, _ in damped], undamped, rtol=2e-4)
        assert all(0.002 < z < 0.03 for _, z in damped)
    # undamped arm: zero damping, the undamped frequencies exactly
    still = arm.replace(damping_ratio=0.0)
    w, z = flexible_mode(still, theta, 2, "free")
    assert z == pytest.approx(0.0, abs=1e-12) and w == pytest.approx(still.natural_frequencies(theta)[1], rel=1e-10)


def _linear_pd_loop(ctrl, theta, dt=5e-4):
    """The sampled loop of a PD-type controller and its input matrix for the reference (angle, rate columns).

    The torque depends on the reference only through the joint PD errors (r - theta_m, dr - dtheta_m) and, with
    the BLC, through tau_s; at rest the other paths through theta_m vanish (H, tau_s are zero there), so
    d tau / d r = -d tau / d theta_m and d tau / d dr = -d tau / d dtheta_m.
    """
    from flexarm.analysis.linearization import sampled_loop_numerically

    parts = sampled_loop_numerically(ctrl, theta, dt=dt)
    n, Np = ctrl.n_joints, ctrl.design_arm.n_coordinates
    Gr = -np.hstack([parts.G_tau[:, :n], parts.G_tau[:, Np:Np + n]])
    return parts.matrix, parts.B_tau @ Gr, parts.period


@pytest.mark.parametrize("kind, overrides", [("zv", {}), ("zvd", {}), ("zv", "matched"), ("ei", "matched")])
def test_shaping_cuts_the_first_mode_of_the_linearised_arm_by_the_predicted_factor(arm, kind, overrides):
    # the default arm under the paper's PD, linearised (sampled, 0.5 ms) at the final configuration; the fast
    # maneuver (omega = 50) and its shaped version drive it; the residual of the first flexible closed-loop
    # mode (projected with its left eigenvector) after both commands end falls by |sum A_i exp(-s t_i)|
    theta_f = np.array([pi / 3, pi / 4])
    pd = flexarm.controllers.from_paper("pd", arm)
    A, Br, Tc = _linear_pd_loop(pd, theta_f)
    z, W = np.linalg.eig(A.T)  # left eigenvectors
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(z.astype(complex)) / Tc
    w_free = flexible_mode(arm, theta_f, 1, "free")[0]
    cand = np.nonzero((s.imag > 0) & (np.abs(np.abs(s) - w_free) < 0.05 * w_free))[0]
    j = cand[np.argmin(np.abs(np.abs(s[cand]) - w_free))]
    s1, w1 = s[j], W[:, j]
    matched = overrides == "matched"
    if matched:  # designed on the closed-loop mode itself
        overrides = {"shaper_frequency": float(abs(s1)), "shaper_damping": float(-s1.real / abs(s1))}
    ctrl = flexarm.controllers.build(f"{kind}+pd", arm, **overrides)
    shaper = ctrl.prefilters[0]
    traj = flexarm.trajectories.Maneuver(final=theta_f, speed=(50.0, 50.0))
    Kn = 1400  # 0.7 s
    ref = np.stack(traj.evaluate(np.arange(Kn) * Tc), axis=-1)
    shaped = _run_part(shaper, ref, period=Tc, arm=arm)
    theta0 = ref[0, :, 0]
    # deviations from rest at the final configuration (the loop is linearised there; a linear system's
    # response to the shaped command is the same combination of the response to the bare one)
    def modal_amplitude(r):
        u = np.hstack([r[:, :, 0] - theta_f, r[:, :, 1]])
        x = np.zeros(A.shape[0])
        x[:2] = theta0 - theta_f
        for k in range(Kn):
            x = A @ x + Br @ u[k]
        eta = w1 @ x
        eta_ss = (w1 @ Br @ u[-1]) / (1 - z[j])
        return abs(eta - eta_ss)

    ratio = modal_amplitude(shaped) / modal_amplitude(ref)
    arrays = shaper.arrays(RunContext(design_arm=arm, control_period=Tc, dt=Tc, n_joints=2, n_modes=arm.n_modes,
                                      theta0=theta0, q0=np.zeros(arm.n_modes), reference0=ref[0], reference=ref))
    d = arrays["delay"][0]
    m, f = np.floor(d), d - np.floor(d)
    exact = abs(np.sum(arrays["amp"][0] * ((1 - f) * z[j] ** (-m) + f * z[j] ** (-m - 1))))
    assert ratio == pytest.approx(exact, rel=1e-6)
    sh = Shaper(arrays["amp"][0], arrays["delay"][0] * Tc)
    predicted = float(sh.attenuation(s1))
    assert abs(ratio - predicted) < abs(s1 * Tc) ** 2 / 8 * np.exp(-s1.real * sh.duration) + 1e-9
    if matched:
        if kind == "zv":
            assert ratio < 1e-3  # on the mode itself: zero
        else:  # EI: Singer & Seering's V (relative to one impulse at t_m) is the tolerance, 5 %
            assert ratio * np.exp(s1.real * sh.duration) == pytest.approx(0.05, rel=1e-3)
    else:
        # designed on the free-joint mode (1 % damping) while the PD loop damps it to 12.7 %: the damping
        # mismatch leaves 23 % (ZV), 5 % (ZVD, robust to it)
        assert 0.02 < ratio < 0.25


# --------------------------------------------------------------------------------------------- the part
def test_scheduled_impulses_follow_the_configuration(arm):
    # theta_2 held at a grid point: the scheduled shaper equals the fixed shaper designed there
    g = 2 * pi * 9 / 72
    K = 800
    ref = np.zeros((K, 2, 3))
    ref[:, 0, 0] = np.where(np.arange(K) > 0, 0.5, 0.0)
    ref[:, 1, 0] = g
    sched = _run_part(InputShaper(kind="zvd", configuration="scheduled"), ref, period=5e-4, arm=arm)
    fixed = _run_part(InputShaper(kind="zvd", configuration="initial"), ref, period=5e-4, arm=arm)
    np.testing.assert_allclose(sched, fixed, atol=1e-12)
    # between grid points the impulses are interpolated: at theta_2 midway, the delays lie between the two
    part = InputShaper(kind="zv", configuration="scheduled")
    ctx = RunContext(design_arm=arm, control_period=5e-4, dt=5e-4, n_joints=2, n_modes=arm.n_modes,
                     theta0=np.zeros(2), q0=np.zeros(arm.n_modes), reference0=np.zeros((2, 3)), reference=ref)
    table = part.arrays(ctx)["delay"]
    w = [flexible_mode(arm, [0, 2 * pi * i / 72], 1)[0] for i in (9, 10)]
    np.testing.assert_allclose(table[9:11, 1] * 5e-4, [pi / (x * math.sqrt(1 - flexible_mode(arm, [0, 2 * pi * i / 72], 1)[1] ** 2))
                                                       for x, i in zip(w, (9, 10))], rtol=1e-12)
    with pytest.raises(ValueError, match="two joints"):
        InputShaper(kind="zv", configuration="scheduled").check(flexarm.FlexibleArm(
            links=[flexarm.Link(length=1.0, density=1.0, rigidity=100.0)] * 3, modes=1))


def test_configuration_initial_final_mean_design_at_those_configurations(arm):
    theta_i, theta_f = np.zeros(2), np.array([pi / 3, pi / 4])
    ref = np.zeros((10, 2, 3))
    ref[:, :, 0] = theta_f
    ref[0, :, 0] = theta_i
    ctx = RunContext(design_arm=arm, control_period=5e-4, dt=5e-4, n_joints=2, n_modes=arm.n_modes, theta0=theta_i,
                     q0=np.zeros(arm.n_modes), reference0=ref[0], reference=ref)
    half = {}
    for conf in ("initial", "final", "mean"):
        half[conf] = InputShaper(kind="zv", configuration=conf).arrays(ctx)["delay"][0, 1] * 5e-4
    wi, zi = flexible_mode(arm, theta_i, 1)
    wf, zf = flexible_mode(arm, theta_f, 1)
    assert half["initial"] == pytest.approx(pi / (wi * math.sqrt(1 - zi**2)), rel=1e-12)
    assert half["final"] == pytest.approx(pi / (wf * math.sqrt(1 - zf**2)), rel=1e-12)
    wm, zm = (wi + wf) / 2, (zi + zf) / 2
    assert half["mean"] == pytest.approx(pi / (wm * math.sqrt(1 - zm**2)), rel=1e-12)
    # locked joints: the locked mode, 2.2 times slower here
    locked = InputShaper(kind="zv", joints="locked").arrays(ctx)["delay"][0, 1] * 5e-4
    wl, zl = flexible_mode(arm, theta_f, 1, "locked")
    assert locked == pytest.approx(pi / (wl * math.sqrt(1 - zl**2)), rel=1e-12)
    # two modes: the shapers convolved (3 x 3 impulses for ZVD)
    two = InputShaper(kind="zvd", modes=(1, 2)).arrays(ctx)
    assert two["amp"].shape == (1, 9) and two["amp"].sum() == pytest.approx(1.0, abs=1e-14)
    # a mode too fast for the control rate is refused
    with pytest.raises(ValueError, match="control periods"):
        InputShaper(kind="zv", frequency=5000.0).arrays(ctx)


def test_two_prefilters_in_series_shape_the_shaped_reference(arm):
    # the contract's prefilter tuple: the loop copies r into ref between stages, so two ZV shapers in
    # series equal the one convolved shaper (delays of whole periods: no interpolation, exact).  Run on the
    # reference loop (the contract's semantics): the compiled loop's copy between stages is checked against it by
    # test_shaped_controllers_compiled_equal_the_reference_loop ("zvd+adrc-pd", "zv+adrc-npd": a shaper, then the
    # TD, which tracks the shaped reference only through that copy), so a third shaper loop is not compiled here
    Tc = 5e-4
    wa, wb = pi / (40 * Tc), pi / (64 * Tc)  # half periods 40 and 64 control periods
    a = InputShaper(kind="zv", frequency=wa, damping=0.0)
    b = InputShaper(kind="zv", frequency=wb, damping=0.0)
    pd = flexarm.controllers.from_paper("pd", arm)
    rest = dict(estimator=pd.estimator, slow_law=pd.slow_law, fast_law=pd.fast_law)  # the paper's PD behind them
    chained = Controller(name="zv-zv-pd", design_arm=arm, prefilter=(a, b), **rest)
    one = InputShaper(kind="zv", modes=(1, 2), frequency=(wa, wb), damping=0.0)
    single = Controller(name="zv2-pd", design_arm=arm, prefilter=one, **rest)  # the composition of "ei+pd" below
    assert chained.prefilters == (a, b) and single.prefilter is one
    assert [r for r, _ in chained.parts][:2] == ["prefilter", "prefilter"]
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(50.0, 50.0))
    from flexarm.simulation._reference import simulate_reference
    from flexarm.simulation.loop import prepare

    setups = [prepare(arm, c, traj, duration=0.2) for c in (chained, single)]
    r1, r2 = (simulate_reference(s) for s in setups)
    np.testing.assert_allclose(r1["td"], r2["td"], atol=1e-14)
    np.testing.assert_allclose(r1["x"], r2["x"], atol=1e-12)
    # and the shaping happened: the shaped reference lags the raw one
    raw = setups[0].arg("ref")[: r1["td"].shape[0], :, 0]
    assert np.all(np.abs(r1["td"][:, :, 0] - raw).max(axis=0) > 0.05)
    # the recorded signals: the first stage's output is its own shaped reference
    assert "shaped_reference" in r2["signals"]
    with pytest.raises(TypeError, match=r"prefilter\[1\]"):
        Controller(name="bad", design_arm=arm, prefilter=(a, "td"), slow_law=pd.slow_law)
    assert isinstance(Controller(name="none", design_arm=arm, prefilter=(), slow_law=pd.slow_law).prefilter,
                      NoPrefilter)


def _compare_loops(arm, ctrl, traj, duration, plant=None, tol=1e-9):
    from flexarm.simulation._reference import simulate_reference
    from flexarm.simulation.loop import _build_result, prepare, run_compiled

    setup = prepare(arm, ctrl, traj, duration=duration, plant=plant)
    status, _, _, _ = run_compiled(setup)
    assert status == 0
    comp = _build_result(setup, setup.n_saved)
    ref = simulate_reference(setup)
    for name, c, r in (("x", np.hstack([comp.theta, comp.q]), ref["x"]), ("tau", comp.tau_applied, ref["tau"]),
                       ("tau_f", comp.tau_f, ref["tau_f"]),
                       ("r", np.stack([comp.theta_d_hat, comp.dtheta_d_hat, comp.ddtheta_d_hat], -1), ref["td"])):
        err = np.abs(c - r).max() / max(1.0, np.abs(r).max())
        assert err < tol, (name, err)
    np.testing.assert_allclose(comp.signals["shaped_reference"], ref["signals"]["shaped_reference"].reshape(
        comp.signals["shaped_reference"].shape), atol=1e-12)
    return comp


@pytest.mark.parametrize("name, params", [("zvd+adrc-pd", {"shaper_configuration": "scheduled"}),
                                          ("ei+pd", {"shaper_tolerance": 0.1}), ("zv+adrc-npd", {})])
def test_shaped_controllers_compiled_equal_the_reference_loop(arm, name, params):
    ctrl = flexarm.controllers.build(name, arm, **params)
    assert ctrl.compiled
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(50.0, 50.0))
    comp = _compare_loops(arm, ctrl, traj, 0.15, plant=arm.with_payload_increase(5.0))
    # the shaped reference lags the raw one and reaches it after the last impulse
    sr = comp.signals["shaped_reference"]
    assert np.all(np.abs(sr[:, :, 0] - comp.theta_d).max(axis=0) > 0.05)


# --------------------------------------------------------------------------------------------- registry
def test_the_registry_understands_shaper_plus_name(arm):
    names = flexarm.controllers.controller_names()
    for kind in ("zv", "zvd", "ei"):
        for base in ("pd", "adrc-pd", "adrc-npd", "pd-strain"):
            assert f"{kind}+{base}" in names
    c = flexarm.controllers.build("zvd+adrc-pd", arm, eso_omega0=25.0, shaper_damping=0.02, shaper_mode=1)
    paper = flexarm.controllers.from_paper("adrc-pd", arm, eso_omega0=25.0)
    assert c.name == "zvd+adrc-pd"
    assert isinstance(c.prefilters[0], InputShaper) and c.prefilters[1] == paper.prefilter  # the TD sees the shaped ref
    assert c.prefilters[0].kind == "zvd" and c.prefilters[0].damping == (0.02,)
    assert c.estimator == paper.estimator and c.slow_law == paper.slow_law
    np.testing.assert_array_equal(c.fast_law.gains, paper.fast_law.gains)
    # pd has no prefilter of its own: the shaper alone
    assert isinstance(flexarm.controllers.build("zv+pd", arm).prefilter, InputShaper)
    params = flexarm.controllers.controller_parameters("ei+pd")
    assert {"shaper_tolerance", "shaper_frequency", "eso_omega0"} <= params
    with pytest.raises(ValueError, match="shaper_tol"):
        flexarm.controllers.build("ei+pd", arm, shaper_tol=0.1)
    with pytest.raises(ValueError, match="controller"):
        flexarm.controllers.build("zz+pd", arm)
    # a controller registered later gets its shaped forms too
    flexarm.controllers.register("pd-test-late", lambda a, **p: flexarm.controllers.from_paper("pd", a, **p),
                                 parameters=flexarm.controllers.controller_parameters("pd"))
    try:
        assert "ei+pd-test-late" in flexarm.controllers.controller_names()
        assert isinstance(flexarm.controllers.build("ei+pd-test-late", arm).prefilter, InputShaper)
    finally:
        from flexarm.control.composite import _REGISTRY

        _REGISTRY.pop("pd-test-late")


def _cli(*args, timeout=900):
    return subprocess.run([sys.executable, "-m", "flexarm.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_cli_runs_a_shaped_scheme_with_shaper_parameters():
    out = _cli("simulate", "--case", "geared_two_link", "--controller", "zvd+adrc-pd", "--speed", "50",
               "--duration", "0.3", "--set", "shaper_damping=0.02", "--set", 'shaper_configuration="initial"', "--json")
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert got["controller"] == "zvd+adrc-pd" and got["status"] == "ok" and len(got["metrics"]) == 2
    bad = _cli("simulate", "--case", "geared_two_link", "--controller", "zvd+adrc-pd", "--duration", "0.1",
               "--set", "shaper_damping=2")
    assert bad.returncode == 2 and "damping" in bad.stderr and "Traceback" not in bad.stderr


def test_a_sweep_spec_runs_shaped_schemes(tmp_path):
    from flexarm.experiments.sweep import load_results, load_spec, run_sweep

    spec = tmp_path / "shaped.toml"
    spec.write_text("""
[arm]
case = "geared_two_link"
[controller]
name = ["zv+pd", "ei+pd"]
shaper_tolerance = 0.1
[simulation]
duration = 0.2
[grid]
shaper_damping = [0.01, 0.13]
""")
    s = load_spec(spec)
    summary = run_sweep(s, tmp_path / "store", workers=1, progress=False)
    assert (summary.total, summary.done, summary.failed) == (4, 4, 0)
    df = load_results(tmp_path / "store")
    assert sorted(df.controller) == ["ei+pd", "ei+pd", "zv+pd", "zv+pd"]
    # the same numbers as the API with the same parameters
    row = df[(df.controller == "ei+pd") & (df.shaper_damping == 0.13)].iloc[0]
    arm = flexarm.cases.geared_two_link()
    res = flexarm.simulate(arm, flexarm.controllers.build("ei+pd", arm, shaper_tolerance=0.1, shaper_damping=0.13),
                           flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0)), duration=0.2)
    assert row["rms_error_1"] == pytest.approx(res.metrics()[0]["rms_error"], rel=1e-12)


@pytest.mark.parametrize("param, bad, pattern", [
    ("shaper_damping", float("nan"), r"shaper_damping = nan is out of range: must be in \[0.0, 1.0\)"),
    ("shaper_frequency", object(), r"shaper_frequency must be a number or a sequence of 1 numbers"),
    ("shaper_frequency", 1e7, r"shaper_frequency = 10000000.0 is out of range: must be in \[1e-06, 1e\+06\] rad/s"),
    ("shaper_mode", {"a": 1}, r"shaper_mode must be a mode number"),
    ("shaper_mode", [1, 1], r"shaper_mode = \[1, 1\] is not allowed"),
    ("shaper_mode", 2.5, r"shaper_mode must be an integer >= 1"),
    ("shaper_configuration", 1j, r"shaper_configuration = 1j is not allowed"),
    ("shaper_joints", "clamped", r"shaper_joints = 'clamped' is not allowed"),
    ("shaper_tolerance", 0.0, r"shaper_tolerance = 0 is out of range"),
    ("shaper_schedule_points", 10**30, r"shaper_schedule_points = 1000000000000000000000000000000 is out of range"),
])
def test_the_shaper_parameters_are_named_as_given_and_checked_before_the_inner_design(param, bad, pattern):
    from unittest import mock

    arm = flexarm.cases.liu2018()
    with mock.patch("flexarm.control.composite.perturbation_parameter", side_effect=AssertionError("design reached")):
        with pytest.raises(ValueError, match=pattern):
            flexarm.controllers.build("zvd+adrc-pd", arm, **{param: bad})
    # the part itself names its own fields
    field = {"shaper_mode": "modes"}.get(param, param.removeprefix("shaper_"))
    with pytest.raises(ValueError, match=field):
        InputShaper(kind="zvd", **{field: bad})


def test_a_shaper_longer_than_the_delay_line_allows_is_refused_naming_the_frequency():
    from flexarm.control.contract import RunContext
    from flexarm.control.input_shaping import MAX_DELAY_PERIODS

    arm = flexarm.cases.liu2018()
    T = 5e-4
    ctx = RunContext(design_arm=arm, control_period=T, dt=T, n_joints=2, n_modes=arm.n_modes, theta0=np.zeros(2),
                     q0=np.zeros(arm.n_modes), reference0=np.zeros((2, 3)), reference=np.zeros((3, 2, 3)))
    # ZVD at 1e-3 rad/s lasts two half periods, 6283 s = 1.26e7 control periods of 0.5 ms (a 600 MB delay line)
    assert 2 * np.pi / 1e-3 / T > MAX_DELAY_PERIODS
    with pytest.raises(ValueError, match=r"shaper_frequency\) is too low for the control rate"):
        InputShaper(kind="zvd", frequency=1e-3, damping=0.0).arrays(ctx)
