"""Foreshortening and geometric stiffening (``geometric_nonlinearity=True``, docs/model.md "Foreshortening").

Kernels (generated and generic code) against the NumPy reference (point
kinematics by quadrature, its own rule for G(s)); H against the Christoffel
symbols of M; energy conservation; the rotating cantilever against its published
frequencies (Southwell stiffening); the tip's inward motion against closed forms;
the option-off path against a regression pin of the kernels before the option;
the slow (design) quantities unchanged; the compiled closed loop against the
plain-Python loop on a foreshortened plant; inputs and TOML.
"""

from math import pi

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.linalg import eigh

import flexarm
from flexarm.model import _kernels as k
from flexarm.model import _reference as ref
from conftest import random_state, slow_mass_bias, three_link_arm

ROTORS = dict(rotor_inertia=[2e-5, 1e-5, 5e-6], gear_ratio=[50.0, -30.0, 20.0])
ARMS = {
    # (2, 2): generated code
    "liu2018_gravity_damped": lambda: flexarm.cases.liu2018(damping_ratio=0.02).replace(
        gravity=[0.5, -9.81], hub_inertia=[0.2, 0.1]),
    "geared_two_link": lambda: flexarm.cases.geared_two_link(),
    # (3, 3): generated code
    "deluca_3_geared": lambda: flexarm.cases.deluca_siciliano1991(modes=3).replace(
        rotor_inertia=[1e-5, 2e-6], gear_ratio=[50.0, 80.0], gravity=[0.0, -9.81]),
    # generic loops
    "three_link_gravity_rotors": lambda: three_link_arm(gravity=[0.3, -9.81], damping_ratio=0.02).replace(**ROTORS),
    "three_link_carried": lambda: three_link_arm(boundary="carried").replace(**ROTORS),
    "three_link_servo": lambda: three_link_arm(boundary="servo", damping_ratio=0.02),
    "geared_two_link_servo_4": lambda: flexarm.cases.geared_two_link(modes=4, mode_boundary="servo"),
}


def _on(name):
    return ARMS[name]().replace(geometric_nonlinearity=True)


@pytest.mark.parametrize("name", list(ARMS))
def test_kernels_match_the_numpy_reference(name):
    """M, H, accelerations (generated and generic code), tip positions and energy agree to 1e-12.

    ``arm.accelerations`` runs the generated code for the (2, 2) and (3, 3) arms and the generic assembly for the
    others (the generic assembly with foreshortening is compared with the reference here on the other shapes and in
    tests/test_dynamics_kernels.py on the three-link and one-link ``*_fore`` arms)."""
    arm = _on(name)
    assert arm.arrays.fore2.shape[0] == arm.n_joints
    rng = np.random.default_rng(11)
    for _ in range(3):
        x, xd = random_state(arm, rng, qscale=0.02)
        M, H = arm.mass_matrix(x), arm.bias_forces(x, xd)
        Mr, Hr = ref.mass_bias(arm, x, xd)
        assert np.abs(M - Mr).max() <= 1e-12 * np.abs(M).max()
        assert np.abs(H - Hr).max() <= 1e-12 * np.abs(H).max()
        tau = rng.normal(size=arm.n_joints)
        a = arm.accelerations(x, xd, tau)
        ar = ref.accelerations(arm, x, xd, tau)
        assert np.abs(a - ar).max() <= 1e-12 * np.linalg.cond(M) * np.abs(ar).max()
        np.testing.assert_allclose(arm.tip_positions(x), ref.tip_positions(arm, x), rtol=0, atol=1e-12)
        assert abs(arm.energy(x, xd) - ref.energy(arm, x, xd)) <= 1e-12 * abs(ref.energy(arm, x, xd))
        # and the option changes the model at this state
        plain = arm.replace(geometric_nonlinearity=False)
        assert np.abs(plain.bias_forces(x, xd) - H).max() > 1e-6 * np.abs(H).max()


def test_bias_forces_are_the_christoffel_form_of_the_mass_matrix():
    """H = C(x, xd) xd with C from finite differences of M (no gravity, no damping): M and H from one kinematics."""
    for arm in (three_link_arm().replace(geometric_nonlinearity=True, **ROTORS),
                flexarm.cases.liu2018().replace(geometric_nonlinearity=True)):
        rng = np.random.default_rng(4)
        x, xd = random_state(arm, rng, qscale=0.05)
        N, h = arm.n_coordinates, 1e-6
        dM = np.empty((N, N, N))
        for i in range(N):
            e = np.zeros(N)
            e[i] = h
            dM[i] = (arm.mass_matrix(x + e) - arm.mass_matrix(x - e)) / (2 * h)
        C = 0.5 * (np.einsum("ikj,i->kj", dM, xd) + np.einsum("jki,i->kj", dM, xd) - np.einsum("kij,i->kj", dM, xd))
        H = arm.bias_forces(x, xd)
        np.testing.assert_allclose(C @ xd, H, atol=1e-7 * np.abs(H).max())  # measured 1e-9
        # M depends on q through the foreshortening (it does not without it, apart from the angle rows)
        plain = arm.replace(geometric_nonlinearity=False)
        assert np.abs(arm.mass_matrix(x) - plain.mass_matrix(x)).max() > 1e-6 * np.abs(plain.mass_matrix(x)).max()


@pytest.mark.parametrize("name", ["liu2018_gravity_damped", "three_link_gravity_rotors", "deluca_3_geared"])
def test_energy_conservation(name):
    """Undamped, torque-free motion conserves T + V (V with the foreshortened gravity potential) to < 1e-8."""
    arm = _on(name).replace(damping_ratio=0.0)
    N, n = arm.n_coordinates, arm.n_joints
    x0 = arm.configuration(np.full(n, 0.3))
    x0[n:] = 0.01
    xd0 = arm.configuration(np.full(n, 2.0))
    tau = np.zeros(n)

    def f(t, y):
        return np.concatenate([y[N:], arm.accelerations(y[:N], y[N:], tau)])

    sol = solve_ivp(f, (0.0, 2.0), np.concatenate([x0, xd0]), method="DOP853", rtol=1e-12, atol=1e-12,
                    t_eval=np.linspace(0, 2, 101))
    energy = np.array([arm.energy(y[:N], y[N:]) for y in sol.y.T])
    assert np.abs(energy - energy[0]).max() / abs(energy[0]) < 1e-8  # measured ~3e-12
    assert np.ptp(sol.y[n:N], axis=1).max() > 1e-3
    # the model without the option conserves its own energy, not this one: the motions differ
    plain = arm.replace(geometric_nonlinearity=False)
    a0 = arm.accelerations(sol.y[:N, -1], sol.y[N:, -1], tau)
    assert np.abs(plain.accelerations(sol.y[:N, -1], sol.y[N:, -1], tau) - a0).max() > 1e-6 * np.abs(a0).max()


# Hodges & Rutkowski, "Free-vibration analysis of rotating beams by a variable-order finite-element method",
# AIAA J. 19(11):1459-1466, 1981, Table 1 (also Wright, Smith, Thresher & Wang, J. Appl. Mech. 49:197-202,
# 1982): first two flapwise frequencies of a uniform cantilever without hub radius, omega sqrt(rho l^4 / EI),
# at the speed parameter lambda = Omega sqrt(rho l^4 / EI).
ROTATING_CANTILEVER_FLAP = {0.0: (3.5160, 22.0345), 3.0: (4.7973, 23.3203), 6.0: (7.3604, 26.8091),
                            12.0: (13.1702, 37.6031)}


def _spinning_frequencies(arm, Omega, h=1e-6):
    """Bending frequencies of a one-link arm whose joint turns at the constant rate Omega (theta prescribed).

    Linearisation of the modal rows about q = 0: ``M_qq ddq + (dH_q/dq) q + (dH_q/ddq) dq + K q = 0``
    (the joint torque keeps theta'' = 0), by central differences of the bias forces.
    """
    n, N = arm.n_joints, arm.n_coordinates
    x = arm.configuration([0.3])
    xd = np.zeros(N)
    xd[0] = Omega
    Kc, Gy = np.empty((N - n, N - n)), np.empty((N - n, N - n))
    for j in range(N - n):
        e = np.zeros(N)
        e[n + j] = h
        Kc[:, j] = (arm.bias_forces(x + e, xd) - arm.bias_forces(x - e, xd))[n:] / (2 * h)
        Gy[:, j] = (arm.bias_forces(x, xd + e) - arm.bias_forces(x, xd - e))[n:] / (2 * h)
    assert np.abs(Gy).max() < 1e-9  # in the plane of rotation the bending has no linear gyroscopic coupling
    lam = eigh(arm.stiffness_matrix()[n:, n:] + Kc, arm.mass_matrix(x)[n:, n:], eigvals_only=True)
    return np.sqrt(lam.astype(complex))


def test_rotating_cantilever_centrifugal_stiffening():
    """In-plane bending of a spinning uniform cantilever: omega^2 = omega_flap(Omega)^2 - Omega^2.

    In the plane of rotation the centrifugal load stiffens the beam as in flapwise
    bending (Southwell: omega_flap^2 ~ omega_0^2 + K Omega^2, K = 1.1933 for the
    first mode) and softens its transverse motion by Omega^2 (the -Omega^2 W q
    term the model always had).  With one clamped-free mode the Rayleigh-Ritz
    model gives exactly omega^2 = omega_0^2 + (K - 1) Omega^2 with K the
    Rayleigh quotient of the first mode; with 8 modes the frequencies converge
    to the published ones (measured: 7e-6 at lambda = 6, 3.3e-4 at lambda = 12).
    Without the option the frequency falls as sqrt(omega_0^2 - Omega^2), the
    spurious softening of linear models of spinning beams (Kane, Ryan & Banerjee,
    J. Guidance 10(2):139-151, 1987), and the beam "buckles" at Omega = omega_0.
    """
    make = lambda m, fs: flexarm.FlexibleArm([flexarm.Link(length=1.0, density=1.0, rigidity=1.0)], modes=m,  # noqa: E731
                                             geometric_nonlinearity=fs)
    for lam, flap in ROTATING_CANTILEVER_FLAP.items():
        exact = np.sqrt(np.array(flap) ** 2 - lam**2)
        w = _spinning_frequencies(make(8, True), lam).real[:2]
        np.testing.assert_allclose(w, exact, rtol=1e-5 if lam <= 6 else 1e-3)
    one = make(1, True)
    w0 = one.mode_frequencies()[0][0]
    slopes = [(_spinning_frequencies(one, lam).real[0] ** 2 - w0**2) / lam**2 for lam in (1.0, 3.0, 12.0)]
    np.testing.assert_allclose(slopes, 1.1933 - 1.0, atol=1e-4)  # K - 1, constant in Omega for one mode
    np.testing.assert_allclose(slopes, slopes[0], rtol=1e-9)
    # without the option: omega^2 = omega_0^2 - Omega^2 (no stiffening), unstable beyond omega_0
    w_off = _spinning_frequencies(make(1, False), 3.0)[0]
    np.testing.assert_allclose(w_off.real, np.sqrt(w0**2 - 9.0), rtol=1e-7)
    assert abs(_spinning_frequencies(make(1, False), 4.0)[0].imag) > 0


def test_tip_moves_inward_by_half_the_integral_of_the_squared_slope():
    """Tip position: (l - u(l), w(l)) in the link frame, u(l) = 1/2 ∫ (w')^2 ds; closed form for w = c (s/l)^2."""
    arm = flexarm.cases.geared_two_link(modes=3, mode_boundary="servo").replace(geometric_nonlinearity=True)
    plain = arm.replace(geometric_nonlinearity=False)
    rng = np.random.default_rng(3)
    x = arm.configuration([0.4, -0.9])
    x[2:] = 0.03 * rng.normal(size=arm.n_modes)
    shapes = arm.mode_shapes[0]
    q1 = x[2:5]
    u_quad = 0.5 * quad(lambda s: float(q1 @ shapes.shape(np.array([s]), 1)[:, 0]) ** 2, 0.0, 2.0, epsabs=1e-15)[0]
    t, tp = arm.tip_positions(x), plain.tip_positions(x)
    a1 = 0.4  # link 1's frame angle: theta_1 (its root is clamped)
    np.testing.assert_allclose(tp[0] - t[0], u_quad * np.array([np.cos(a1), np.sin(a1)]), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(arm.tip_deflections(x), plain.tip_deflections(x), rtol=0, atol=0)  # transverse
    # the tip-moment shape of the servo basis: w = c (s/l)^2 has u(l) = 2 c^2 / (3 l)
    s, wq = shapes.quadrature()
    psi = (s / 2.0) ** 2
    phi = shapes.shape(s)
    qpsi = np.linalg.solve((phi * wq) @ phi.T, (phi * wq) @ psi)  # exact: psi is in the span
    assert np.abs(qpsi @ phi - psi).max() < 1e-12
    x = arm.configuration([0.0, 0.0])
    c = 0.05
    x[2:5] = c * qpsi
    np.testing.assert_allclose(plain.tip_positions(x)[0, 0] - arm.tip_positions(x)[0, 0], 2 * c**2 / (3 * 2.0),
                               rtol=1e-12)


# ------------------------------------------------------------------ the option off, and the design model
PIN_ARMS = {
    "liu2018": lambda: flexarm.cases.liu2018(damping_ratio=0.02).replace(gravity=[0.5, -9.81], hub_inertia=[0.2, 0.1]),
    "geared_two_link": lambda: flexarm.cases.geared_two_link(),
    "deluca_3": lambda: flexarm.cases.deluca_siciliano1991(modes=3).replace(rotor_inertia=[1e-5, 2e-6],
                                                                          gear_ratio=[50.0, 80.0]),
    "three_link": lambda: three_link_arm(gravity=[0.3, -9.81], damping_ratio=0.02).replace(**ROTORS),
    "three_link_servo": lambda: three_link_arm(boundary="servo", damping_ratio=0.02),
}


def test_option_off_is_bit_identical_to_the_kernels_before_the_option():
    """Regression pin: ``tests/data/kernels_pin_b4bd33a.npz`` holds M, H, accelerations, slow M and H, tip
    positions and potential energy computed by the kernels of commit b4bd33a (before this option) at the
    states stored with them; with the option off (the default) every value is reproduced bit for bit
    (generated code for (2, 2) and (3, 3) modes, generic loops for the others).
    """
    from pathlib import Path

    pin = np.load(Path(__file__).parent / "data" / "kernels_pin_b4bd33a.npz")
    checked = 0
    for name, make in PIN_ARMS.items():
        arm = make()
        assert not arm.geometric_nonlinearity and arm.arrays.fore2.shape[0] == 0
        N, n = arm.n_coordinates, arm.n_joints
        for r in range(2):
            key = f"{name}/{r}"
            x, xd, tau = pin[f"{key}/x"], pin[f"{key}/xd"], pin[f"{key}/tau"]
            Ms, Hs = slow_mass_bias(arm, x, xd)  # the undeformed arm's, from the design model's kernel
            for field, value in (("M", arm.mass_matrix(x)), ("H", arm.bias_forces(x, xd)),
                                 ("xdd", arm.accelerations(x, xd, tau)), ("Ms", Ms), ("Hs", Hs),
                                 ("tips", arm.tip_positions(x)), ("V", np.array(arm.potential_energy(x)))):
                np.testing.assert_array_equal(value, pin[f"{key}/{field}"], err_msg=f"{key}/{field}")
                checked += 1
    assert checked == 70


@pytest.mark.parametrize("name", ["liu2018_gravity_damped", "deluca_3_geared", "three_link_gravity_rotors"])
def test_slow_quantities_and_linearisation_unchanged(name):
    """At q = 0 (the slow quantities of Eqs. 5-8) the foreshortening and its rates vanish: same M, H, frequencies."""
    plain = ARMS[name]()
    arm = plain.replace(geometric_nonlinearity=True)
    N, n = arm.n_coordinates, arm.n_joints
    rng = np.random.default_rng(8)
    for _ in range(3):
        xs, vs = np.zeros(N), np.zeros(N)
        xs[:n], vs[:n] = rng.normal(size=n), rng.normal(size=n)
        out = []
        for a in (arm, plain):
            out.append(slow_mass_bias(a, xs, vs))  # the design model's kernel (slow_mass_bias_k's statements)
        np.testing.assert_array_equal(out[0][0], out[1][0])
        np.testing.assert_allclose(out[0][1], out[1][1], rtol=0, atol=1e-15 * np.abs(out[1][1]).max())
        np.testing.assert_allclose(arm.mass_matrix(xs), plain.mass_matrix(xs), rtol=0,
                                   atol=1e-15 * np.abs(plain.mass_matrix(xs)).max())
    theta = rng.normal(size=n)
    np.testing.assert_allclose(arm.natural_frequencies(theta), plain.natural_frequencies(theta), rtol=1e-14)


def test_controller_designed_on_a_foreshortened_model_is_the_same():
    """The paper's controllers use only slow quantities and the linearisation at q = 0: identical gains."""
    plain = flexarm.cases.geared_two_link()
    arm = plain.replace(geometric_nonlinearity=True)
    for name in ("adrc-npd", "pd"):
        a, b = flexarm.controllers.from_paper(name, arm), flexarm.controllers.from_paper(name, plain)
        np.testing.assert_allclose(a.K_f, b.K_f, rtol=1e-12, atol=0)
        assert a.mu == b.mu


def test_compiled_loop_on_a_foreshortened_plant_equals_the_python_loop():
    """The compiled closed loop passes the foreshortening arrays to the plant: same run as the plain-Python loop
    with the NumPy reference plant; and the run differs from one on the plant without the option."""
    from flexarm.simulation._reference import simulate_reference
    from flexarm.simulation.loop import _build_result, prepare, run_compiled

    design = flexarm.cases.geared_two_link()
    plant = flexarm.cases.geared_two_link(modes=3).replace(geometric_nonlinearity=True)
    ctrl = flexarm.controllers.from_paper("adrc-npd", design)
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(20.0, 20.0))
    setup = prepare(design, ctrl, traj, duration=0.01, dt=5e-4, plant=plant)
    status, _, _, _ = run_compiled(setup)
    assert status == 0
    comp = _build_result(setup, setup.n_saved)
    r = simulate_reference(setup, dynamics="numpy")
    n = comp.n_joints
    for c, v in ((comp.theta, r["x"][:, :n]), (comp.q, r["x"][:, n:]), (comp.dq, r["xd"][:, n:])):
        assert np.abs(c - v).max() < 1e-9 * max(1.0, np.abs(v).max())
    np.testing.assert_allclose(np.asarray(comp.end_effector)[-1], plant.end_effector(r["x"][-1]), atol=1e-9)
    other = flexarm.simulate(design, ctrl, traj, duration=0.01, dt=5e-4, plant=plant.replace(geometric_nonlinearity=False))
    assert np.abs(np.asarray(other.q) - comp.q).max() > 0


# ------------------------------------------------------------------ inputs
def test_option_input_and_round_trip(tmp_path):
    with pytest.raises(TypeError, match="geometric_nonlinearity"):
        flexarm.cases.liu2018().replace(geometric_nonlinearity="yes")
    with pytest.raises(TypeError, match="geometric_nonlinearity"):
        flexarm.cases.liu2018().replace(geometric_nonlinearity=1)
    plain = flexarm.cases.geared_two_link()
    assert "geometric_nonlinearity" not in plain.to_dict()["arm"]  # descriptions (and store ids) unchanged
    arm = plain.replace(geometric_nonlinearity=True)
    assert arm.to_dict()["arm"]["geometric_nonlinearity"] is True
    assert "geometric_nonlinearity=True" in repr(arm)
    path = tmp_path / "arm.toml"
    flexarm.save_arm(arm, path)
    back = flexarm.load_arm(path)
    assert back.geometric_nonlinearity and back.to_dict() == arm.to_dict()
    flexarm.save_arm(plain, tmp_path / "plain.toml")
    assert not flexarm.load_arm(tmp_path / "plain.toml").geometric_nonlinearity
