"""Linearised composite closed loop vs the nonlinear sampled-data simulation."""

import dataclasses

import numpy as np
import pytest

import flexarm
from flexarm.control.composite import from_paper
from flexarm.analysis.linearization import linearize_closed_loop, plant_linearization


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


def test_plant_linearization_keeps_the_modal_damping():
    # one damped link on a hub ~860,000 times its own inertia (1e6 kg m^2, the top of the model's range): the joint
    # is practically locked, and each flexible eigenvalue of the linearised plant is the clamped-mass mode with the
    # requested damping ratio
    zeta = 0.02
    link = flexarm.Link(length=1.0, density=2.0, rigidity=50.0, tip_mass=0.5)
    heavy = flexarm.FlexibleArm([link], modes=2, damping_ratio=zeta, hub_inertia=[1e6])
    A, _, _ = plant_linearization(heavy, [0.0])
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 1e-6]
    lam = lam[np.argsort(np.abs(lam))]  # by frequency (np.sort_complex orders by the real part, -zeta w)
    np.testing.assert_allclose(np.abs(lam), heavy.mode_frequencies()[0], rtol=1e-5)
    np.testing.assert_allclose(-lam.real / np.abs(lam), zeta, rtol=1e-4)


def test_sampled_linearization_predicts_the_simulated_growth_rate(arm):
    # ADRC-PD with the paper's settings on the substitute arm: the linearisation predicts a
    # growing oscillation; a tiny perturbation in the nonlinear simulation grows at that rate.  The scheme as it
    # is, the deflection-rate TD included (in its linear zone: the perturbation is 1e-7), so the loop is the one
    # the session compiles (measured 4.81 1/s and 83.03 rad/s, predicted 4.89 1/s and 82.99 rad/s)
    ctrl = from_paper("adrc-pd", arm, mu_resolution=19)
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
    # a fixed TD time constant on the deflections (its default is the control period, which would change
    # the continuous filter with dt too)
    ctrl = from_paper("adrc-npd", arm, mu_resolution=19, rate_td_h0=1e-2)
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


# ---------------------------------------------------------------------------------------------
# Loop-at-a-time stability margins
# ---------------------------------------------------------------------------------------------

import control  # noqa: E402

from flexarm.analysis.linearization import JointLoopMargins, broken_loop, joint_loop_margins, loop_margins  # noqa: E402

THETA = [0.0, np.pi / 2]


@pytest.fixture(scope="module")
def stiff_arm():
    # stiff links with hub inertia: the ADRC loops are linearly stable here (unlike liu2018)
    return flexarm.FlexibleArm(links=[flexarm.Link(length=1.0, density=2.0, rigidity=2e4, tip_mass=1.0),
                                      flexarm.Link(length=0.8, density=1.5, rigidity=1e4, tip_mass=0.5)],
                               modes=1, hub_inertia=[1.0, 0.5])


def _pd_double_integrator_crossover(kp, kd, J):
    # |(kp + kd j w) / (J (j w)^2)| = 1  <=>  J^2 w^4 - kd^2 w^2 - kp^2 = 0; pm = atan(kd w / kp)
    wc = np.sqrt((kd**2 + np.sqrt(kd**4 + 4.0 * J**2 * kp**2)) / (2.0 * J**2))
    return wc, np.degrees(np.arctan(kd * wc / kp))


def test_broken_loop_of_pd_on_a_double_integrator_has_the_closed_form_margins():
    J, kp, kd = 2.0, 3.0, 1.5
    A_cl = [[0.0, 1.0], [-kp / J, -kd / J]]  # J theta'' = tau, tau = -kp theta - kd theta'
    L = broken_loop(A_cl, [[0.0], [1.0 / J]], [[-kp, -kd]], 0)
    assert isinstance(L, control.StateSpace) and L.isctime()
    w = np.array([0.3, 2.0, 40.0])
    np.testing.assert_allclose(L(1j * w), (kp + kd * 1j * w) / (J * (1j * w) ** 2), rtol=1e-12)
    m = loop_margins(L, w_min=1e-3, w_max=1e3)
    wc, pm = _pd_double_integrator_crossover(kp, kd, J)
    assert m["wgc"] == pytest.approx(wc, rel=1e-10)
    assert m["pm"] == pytest.approx(pm, rel=1e-10)
    assert m["gm"] == np.inf and np.isnan(m["wpc"])  # the phase tends to -180 deg at DC but never crosses
    ww = np.geomspace(1e-2, 1e2, 400001)
    assert m["sm"] == pytest.approx(np.abs(1.0 + (kp + kd * 1j * ww) / (J * (1j * ww) ** 2)).min(), rel=1e-8)


def test_pd_on_a_stiff_single_link_has_the_rigid_double_integrator_phase_margin():
    # K_P = kp M, K_D = kd M on an almost rigid joint of inertia M: L -> (kp + kd s) / s^2
    arm = flexarm.FlexibleArm(links=[flexarm.Link(length=1.0, density=2.0, rigidity=1e6, tip_mass=1.0)],
                              modes=1, hub_inertia=[1.0])
    ctrl = from_paper("pd", arm, fast=False)
    m = joint_loop_margins(ctrl, [0.0])
    assert isinstance(m, JointLoopMargins) and m.closed_loop_stable
    wc, pm = _pd_double_integrator_crossover(6.25, 5.0, 1.0)  # poles at -2.5
    assert m.wgc[0] == pytest.approx(wc, rel=1e-4)
    assert m.pm[0] == pytest.approx(pm, abs=2e-3)
    assert m.gm[0] == np.inf
    assert m.open_loop_integrators == (2,) and m.open_loop_unstable_poles == (0,)


def test_margins_agree_with_the_polynomial_method_where_it_is_well_conditioned(stiff_arm):
    # continuous-time loops: python-control's default (transfer-function) method is accurate there
    # (true deflection rates: without the TD filter's fast pole the polynomials stay well conditioned)
    ctrl = from_paper("adrc-npd", stiff_arm, rate_source="true")
    m = joint_loop_margins(ctrl, THETA)
    for i, L in enumerate(m.loops):
        gm, pm, sm, wpc, wgc, wms = control.stability_margins(L)
        np.testing.assert_allclose([m.gm[i], m.pm[i], m.wpc[i], m.wgc[i]], [gm, pm, wpc, wgc], rtol=1e-6)
        # the vector margin is a minimum: check it against a brute-force sweep of the exact response
        # (the polynomial method misses the high-frequency minimum of joint 2: 1.55 instead of 1.005)
        w = np.geomspace(1e-2, 1e5, 20001)
        brute = np.abs(1.0 + L(1j * w)).min()
        if np.isfinite(m.wms[i]):
            assert abs(1.0 + L(1j * m.wms[i])) == pytest.approx(m.sm[i], rel=1e-12)
        else:  # strictly proper: |1 + L| -> 1 at infinite frequency
            assert m.sm[i] == 1.0
        assert m.sm[i] <= min(brute, sm) * (1 + 1e-12)  # no lower value anywhere on the sweep
    # joint 1's closest approach to -1 lies between the slow-loop (6.2 rad/s) and ESO (20 rad/s) bandwidths
    assert 6.2 < m.wms[0] < 20.0 and m.wms[1] == np.inf


def test_exact_response_is_python_control_s_evaluation_batched():
    # _response (batched LU solves, in chunks) equals L(s) of python-control on random loops, continuous and
    # sampled, across a chunk boundary; exactly at a pole both give inf (which loop_margins drops)
    import warnings

    from flexarm.analysis import linearization as la

    rng = np.random.default_rng(5)
    for ns, dt in ((1, 0), (7, 0), (12, 5e-4)):
        L = control.ss(rng.normal(size=(ns, ns)), rng.normal(size=(ns, 1)), rng.normal(size=(1, ns)),
                       rng.normal(size=(1, 1)), dt)
        w = np.geomspace(1e-2, 0.99 * np.pi / dt if dt else 1e4, la._RESPONSE_BATCH + 37)
        s = np.exp(1j * w * dt) if dt else 1j * w
        expect = np.ravel(L(s))
        assert np.abs(la._response(L, w) - expect).max() <= 1e-12 * np.abs(expect).max()
    pole = control.ss([[0.0, 1.0], [-4.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.5]])  # poles at +-2j
    got = la._response(pole, np.array([1.0, 2.0, 3.0]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        np.testing.assert_allclose(got[[0, 2]], np.ravel(pole(1j * np.array([1.0, 3.0]))), rtol=1e-14)
    assert np.isinf(got[1])


@pytest.mark.parametrize("name", ["adrc-pd", "pd"])
def test_sampled_margins_are_python_control_s_frd_method_solved_on_the_exact_response(stiff_arm, name):
    # loop_margins takes python-control's rules for an interpolating FRD (sign changes of arg(-L) where Re L <= 0
    # and of |L| - 1, local minima of |1 + L|) but applies them to the exact response: the crossovers it picks are
    # among those stability_margins finds on the spline of the same grid, with the same margins to the spline's
    # accuracy; its vector margin (an exact minimum) is never above the spline's
    from flexarm.analysis.linearization import _frequency_grid, _response, joint_loop_margins, loop_margins

    m = joint_loop_margins(from_paper(name, stiff_arm), THETA, sampled=True)
    for L in m.loops:
        w_min, points = 1e-2, 2000
        out = loop_margins(L, w_min, None, points)
        grid = _frequency_grid(L, w_min, np.pi / L.dt * (1 - 1e-9), points)
        resp = _response(L, grid)
        gms, pms, sms, wpcs, wgcs, wmss = control.stability_margins(control.frd(resp, grid, smooth=True),
                                                                    returnall=True)
        assert np.isfinite(out["wgc"]) and np.min(np.abs(np.asarray(wgcs) - out["wgc"])) <= 1e-6 * out["wgc"]
        assert out["pm"] == pytest.approx(pms[np.argmin(np.abs(np.asarray(wgcs) - out["wgc"]))], abs=1e-4)
        if np.isfinite(out["wpc"]) and out["wpc"] < np.pi / L.dt:
            k = np.argmin(np.abs(np.asarray(wpcs) - out["wpc"]))
            assert abs(wpcs[k] - out["wpc"]) <= 1e-6 * out["wpc"] and out["gm"] == pytest.approx(gms[k], rel=1e-5)
        assert out["sm"] <= np.min(sms) * (1 + 1e-9) and out["sm"] == pytest.approx(np.min(sms), rel=1e-6)


def _closed_with_gain(L, k):
    # negative feedback v = -k y around L: characteristic polynomial det(sI - A) (1 + k L)
    return np.linalg.eigvals(L.A - k * L.B @ L.C)


def _loop_with_actuator_gain(monkeypatch, ctrl, joint, k, sampled):
    # independent of the loop cutting: the full linearisation with column `joint` of the plant's
    # input matrix scaled by k (the actuator's gain)
    import flexarm.analysis.linearization as la

    original = la.plant_linearization

    def scaled(arm, theta0):
        A, B, M = original(arm, theta0)
        B = B.copy()
        B[:, joint] *= k
        return A, B, M

    with monkeypatch.context() as mp:
        mp.setattr(la, "plant_linearization", scaled)
        return la.linearize_closed_loop(ctrl, THETA, sampled=sampled)


@pytest.mark.parametrize("sampled", [False, True])
@pytest.mark.parametrize("name", ["pd", "adrc-npd"])
def test_scaling_a_joint_by_its_margin_puts_a_closed_loop_pole_on_the_stability_boundary(stiff_arm, name, sampled,
                                                                                         monkeypatch):
    ctrl = from_paper(name, stiff_arm)
    assert linearize_closed_loop(ctrl, THETA, sampled=sampled).is_stable
    m = joint_loop_margins(ctrl, THETA, sampled=sampled)
    assert m.closed_loop_stable and m.sampled == sampled
    T = m.period

    def distance(lam, w):  # of the (equivalent continuous) eigenvalues from j w, relative
        return np.min(np.abs(lam - 1j * w)) / w

    checked_gain = 0
    for i, L in enumerate(m.loops):
        assert L.isdtime(strict=True) == sampled and (not sampled or L.dt == T)
        if np.isfinite(m.gm[i]):
            z = np.exp(1j * m.wpc[i] * T) if sampled else 1j * m.wpc[i]
            assert abs(1.0 + m.gm[i] * L(z)) < 1e-9
            at = _loop_with_actuator_gain(monkeypatch, ctrl, i, m.gm[i], sampled)
            assert distance(at.eigenvalues, m.wpc[i]) < 1e-7, (i, at.table()[:2])
            # just inside the margin the loop is stable, just outside unstable
            assert _loop_with_actuator_gain(monkeypatch, ctrl, i, m.gm[i] ** 0.98, sampled).is_stable
            assert not _loop_with_actuator_gain(monkeypatch, ctrl, i, m.gm[i] ** 1.02, sampled).is_stable
            checked_gain += 1
        # the actuator-gain interval between the nearest crossovers: stable inside, marginal at its ends
        lo, hi = m.gm_lower[i], m.gm_upper[i]
        assert lo < 1.0 <= hi and m.gm[i] in (lo, hi) + ((np.inf,) if lo == 0.0 else ())
        for k in (lo, hi):
            if 0.0 < k < np.inf:
                assert abs(_loop_with_actuator_gain(monkeypatch, ctrl, i, k, sampled).spectral_abscissa) < 1e-6
        # a phase lag pm at actuator i (complex gain exp(-j pm)) puts a pole at j w_gc
        lam = _closed_with_gain(L, np.exp(-1j * np.radians(m.pm[i])))
        if sampled:
            lam = np.log(lam.astype(complex)) / T
        assert distance(lam, m.wgc[i]) < 1e-7
    # every finite gain margin was checked, and there is at least one (the continuous PD loop has one
    # through the phase lag of the TD on the deflections in the fast loop)
    assert checked_gain == int(np.sum(np.isfinite(m.gm))) >= 1


def test_sampled_margins_converge_to_the_continuous_ones(stiff_arm):
    # a fixed time constant for the TD on the deflections (by default it is the control period)
    ctrl = from_paper("adrc-npd", stiff_arm, rate_td_h0=5e-4)
    cont = joint_loop_margins(ctrl, THETA)
    coarse, fine = (joint_loop_margins(ctrl, THETA, sampled=True, dt=dt) for dt in (1e-4, 1e-5))
    for key in ("gm", "wpc", "pm", "wgc", "sm"):
        c = np.array(getattr(cont, key))
        e_coarse = np.abs(np.array(getattr(coarse, key)) - c) / np.abs(c)
        e_fine = np.abs(np.array(getattr(fine, key)) - c) / np.abs(c)
        assert np.all(e_fine < 2e-2), (key, e_fine)
        # first order in the control period (ZOH); the vector margin of joint 2 sits near the
        # Nyquist frequency and converges more slowly
        assert np.all(e_fine < (0.3 if key == "sm" else 0.15) * e_coarse), (key, e_coarse, e_fine)


def test_unstable_closed_loop_margins_are_flagged(arm):
    from flexarm.analysis.summary import analyze_controller, format_controller_analysis

    ctrl = from_paper("adrc-npd", arm, mu_resolution=19)
    m = joint_loop_margins(ctrl, THETA)
    assert not m.closed_loop_stable and m.spectral_abscissa > 0
    assert all(np.isfinite(m.pm)) and len(m.table()) == 2
    rep = analyze_controller(ctrl)
    e = rep["linear"][0]["continuous"]
    assert e["margins_meaningful"] is False and len(e["joint_margins"]) == 2
    text = format_controller_analysis(rep)
    assert "joint loop margins" in text and "not meaningful" in text


def test_stable_report_and_cli_json(tmp_path, stiff_arm, capsys):
    from flexarm.cli import main
    from flexarm.model.io import save_arm
    import json

    path = tmp_path / "stiff.toml"
    save_arm(stiff_arm, path)
    assert main(["analyze", str(path), "--controller", "adrc-pd", "--resolution", "19", "--json"]) == 0
    out = capsys.readouterr().out
    assert "NaN" not in out and "Infinity" not in out
    rep = json.loads(out)["controller"]
    for key in ("continuous", "sampled"):
        e = rep["linear"][0][key]
        assert e["stable"] and e["margins_meaningful"]
        for row in e["joint_margins"]:
            assert row["phase_margin_deg"] > 0 and 0 < row["vector_margin"]
    assert main(["analyze", str(path), "--controller", "adrc-pd", "--resolution", "19"]) == 0
    text = capsys.readouterr().out
    assert "joint loop margins" in text and "not meaningful" not in text


def test_margin_inputs_are_validated(stiff_arm):
    ctrl = from_paper("pd", stiff_arm)
    with pytest.raises(ValueError, match="dt"):
        joint_loop_margins(ctrl, THETA, sampled=True, dt=0.0)
    with pytest.raises(ValueError, match="control_every"):
        joint_loop_margins(ctrl, THETA, sampled=True, control_every=0)
    with pytest.raises(ValueError, match="theta0"):
        joint_loop_margins(ctrl, [0.0])
    with pytest.raises(ValueError, match="joint"):
        broken_loop(np.eye(2), np.ones((2, 1)), np.ones((1, 2)), 1)
    L = broken_loop(-np.eye(2), np.ones((2, 1)), np.ones((1, 2)), 0)
    with pytest.raises(ValueError, match="w_max"):
        loop_margins(L, w_min=1.0)
    with pytest.raises(ValueError, match="w_min"):
        loop_margins(L, w_min=0.0, w_max=10.0)
    Ld = broken_loop(0.5 * np.eye(2), np.ones((2, 1)), np.ones((1, 2)), 0, period=1e-3)
    with pytest.raises(ValueError, match="w_max"):
        loop_margins(Ld, w_min=1.0, w_max=2 * np.pi / 1e-3)


@pytest.mark.parametrize("rate_source", ["true", "td"])
def test_spillover_instability_predicted_with_and_without_the_deflection_td(rate_source):
    # an arm with large hubs clamped to the link roots (flexarm's earlier geared_two_link, whose drives were
    # modelled as hubs), designed with 2 modes per link, plant with 4: fed the true deflection rate the ADRC loop
    # destabilises an unmodelled mode near 2600 rad/s; the default TD on the measured deflections filters it.
    # The sampled linearisation (TD in its linear zone) must predict both, and the growth rate.  (The present
    # geared_two_link, drives modelled as rotors, is stable with either rate source: docs/case_studies.md.)
    def hub_arm(modes):
        L = flexarm.Link
        return flexarm.FlexibleArm([L(length=2.0, density=10.0, rigidity=4.22e5, tip_mass=10.0),
                                    L(length=1.6, density=8.0, rigidity=6.35e4, tip_mass=5.0)],
                                   modes=modes, damping_ratio=0.01, hub_inertia=[10.0, 25.6])

    arm = hub_arm(2)
    plant = hub_arm(4)
    ctrl = from_paper("adrc-npd", arm, rate_source=rate_source, mu_resolution=19)
    theta0 = np.array([0.0, np.pi / 4])
    lin = linearize_closed_loop(ctrl, theta0, plant=plant, sampled=True, dt=5e-4)
    worst = lin.eigenvalues[np.argmax(lin.eigenvalues.real)]
    x0 = plant.configuration(theta0)
    x0[plant.coordinate_labels().index("q13")] = 1e-7
    hold = flexarm.trajectories.Step(final=theta0, initial=theta0)
    run = dict(duration=1.0, dt=1e-4, control_every=5, plant=plant, x0=x0)
    if rate_source == "td":
        res = flexarm.simulate(arm, ctrl, hold, **run)
        t, q = res.t, np.abs(res.q[:, 2])
    else:
        # the plain-Python loop of the same sampled-data maths (tests/test_simulation.py compares the two to
        # 1e-9; here they gave the same growth rate to 1e-12): no other test compiles this composition (the
        # paper's ADRC without its deflection-rate TD), ~10 s of CPU, against 2-4 s for this run in Python
        from flexarm.simulation._reference import simulate_reference
        from flexarm.simulation.loop import prepare

        ref = simulate_reference(prepare(arm, ctrl, hold, **run))
        t, q = ref["t"], np.abs(ref["x"][:, plant.n_joints + 2])
    early, late = q[(t > 0.1) & (t < 0.3)].max(), q[t > 0.8].max()
    growth = np.log(late / early) / 0.7  # envelope growth rate (1/s), window maxima 0.7 s apart
    if rate_source == "true":
        assert worst.real > 5 and 2000 < abs(worst.imag) < 3200
        assert growth == pytest.approx(worst.real, rel=0.25)
    else:
        assert lin.is_stable
        assert growth < 0


def test_npd_slow_poles_in_the_rigid_limit_are_the_closed_form_of_fal_near_zero(stiff_arm):
    # near zero error fal(e, alpha, delta) = e delta^(alpha - 1) (its linear zone, Han 2009), so with stiff links and
    # a fast observer the slow poles of ADRC-NPD tend to the roots of s^2 + kd delta_d^(alpha_d - 1) s
    # + kp delta_p^(alpha_p - 1) of each joint: a closed form independent of the linearisation's code
    rigid = stiff_arm.replace(links=[dataclasses.replace(link, rigidity=link.rigidity * 1e3)
                                     for link in stiff_arm.links])
    ctrl = from_paper("adrc-npd", rigid, rate_source="true", mu_resolution=19, eso_omega0=200.0)
    lam = np.array([r["real"] + 1j * r["imag"] for r in linearize_closed_loop(ctrl, THETA).table()])
    for j in range(2):
        kp = ctrl.kp[j] * ctrl.delta_p[j] ** (ctrl.alpha_p[j] - 1.0)
        kd = ctrl.kd[j] * ctrl.delta_d[j] ** (ctrl.alpha_d[j] - 1.0)
        for root in np.roots([1.0, kd, kp]):
            assert np.abs(lam - root).min() < 1e-3 * abs(root), (j, root, lam[:6])
    # and they are the slowest poles of the loop (the flexible and observer poles are far faster)
    slow = np.sort(np.abs(lam))[:4]
    assert slow.max() < 0.5 * np.sort(np.abs(lam))[4]
