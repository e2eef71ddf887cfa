"""Two-time-scale analysis (section 2.2): mu, slow subsystem and manifold, fast subsystem."""

import numpy as np
import pytest

import flexarm
from flexarm.model.timescale import (
    boundary_layer_correction, fast_subsystem, inverse_mass_blocks, perturbation_parameter,
    quasi_static_deflection, slow_manifold, slow_subsystem,
)
from conftest import three_link_arm


def test_liu2018_design_quantities():
    pp = flexarm.perturbation_parameter(flexarm.cases.liu2018())
    assert round(pp.mu, 4) == 0.0167
    assert round(pp.omega_min, 2) == 59.81
    assert pp.omega_min <= pp.grid_omega.min() + 1e-12
    # mu is 1 / the smallest free frequency at the reported configuration
    arm = flexarm.cases.liu2018()
    np.testing.assert_allclose(arm.natural_frequencies(pp.theta)[0], 1.0 / pp.mu, rtol=1e-10)
    # ... which the independent finite-element model (tests/fe_reference.py) confirms: at the reported configuration
    # its lowest free-joint frequency lies just below (the 2 assumed modes are a Ritz basis: 59.812 vs 59.795 rad/s),
    # and no configuration of a theta_2 grid has a lower one (the minimum is where mu says)
    from fe_reference import arm_fe_frequencies

    w_fe = arm_fe_frequencies(arm, pp.theta, "free", n_modes=1)[0]
    assert w_fe <= 1.0 / pp.mu <= (1 + 1e-3) * w_fe
    grid = [arm_fe_frequencies(arm, (0.0, t2), "free", n_modes=1)[0] for t2 in np.linspace(0.0, 2 * np.pi, 13)]
    assert min(grid) >= w_fe * (1 - 1e-9)


def test_perturbation_parameter_depends_on_range_and_is_a_minimum():
    arm = flexarm.cases.liu2018()
    full = perturbation_parameter(arm, resolution=37)
    narrow = perturbation_parameter(arm, ranges=[(0, 0), (0.0, 0.3)], resolution=7)
    assert narrow.omega_min >= full.omega_min
    assert narrow.mu <= full.mu
    with pytest.raises(ValueError, match="ranges"):
        perturbation_parameter(arm, ranges=[(0, 1)])
    with pytest.raises(ValueError, match="resolution"):
        perturbation_parameter(arm, resolution=1)


def test_inverse_mass_identity(arm3):
    b = inverse_mass_blocks(arm3, [0.2, 0.9, -0.4])
    lhs = np.linalg.inv(b.M_tt)
    rhs = b.N_tt - b.N_tq @ np.linalg.solve(b.N_qq, b.N_tq.T)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-10, atol=1e-12 * np.abs(lhs).max())


def test_free_frequencies_are_eigenvalues_of_Nqq_K(arm3):
    theta = [0.0, 0.5, 1.0]
    b = inverse_mass_blocks(arm3, theta)
    n = arm3.n_joints
    K = arm3.stiffness_matrix()[n:, n:]
    lam = np.sort(np.linalg.eigvals(b.N_qq @ K).real)
    np.testing.assert_allclose(arm3.natural_frequencies(theta, "free"), np.sqrt(lam), rtol=1e-9)
    lam_l = np.sort(np.linalg.eigvals(np.linalg.solve(b.M_qq, K)).real)
    np.testing.assert_allclose(arm3.natural_frequencies(theta, "locked"), np.sqrt(lam_l), rtol=1e-9)
    # freeing the joints can only raise the flexible frequencies (interlacing)
    assert np.all(arm3.natural_frequencies(theta, "free") >= arm3.natural_frequencies(theta, "locked"))


def test_slow_subsystem_is_rigid_arm_and_matches_full_model_at_q0():
    arm = three_link_arm(gravity=[0.0, -9.81])
    theta, dtheta, tau = np.array([0.3, -0.6, 0.9]), np.array([0.5, -1.0, 0.7]), np.array([2.0, -1.0, 0.4])
    slow = slow_subsystem(arm, theta, dtheta)
    x, xd = arm.configuration(theta), arm.configuration(dtheta)
    np.testing.assert_allclose(slow.M_tt, arm.mass_matrix(x)[:3, :3])
    np.testing.assert_allclose(slow.H_theta, arm.bias_forces(x, xd)[:3])
    # Eq. (8): theta_s'' = M_tt^-1 (tau - H_theta)
    np.testing.assert_allclose(slow.accelerations(tau), np.linalg.solve(slow.M_tt, tau - slow.H_theta))
    np.testing.assert_allclose(slow.total_disturbance(), slow.accelerations(np.zeros(3)), rtol=1e-12)
    assert np.abs(slow.total_disturbance()).max() > 1.0  # gravity and Coriolis are felt


def test_slow_manifold_is_the_quasi_static_deflection():
    # on the slow manifold (q = q_s, dq = 0) the full model's modal accelerations vanish
    # to first order: they are much smaller than at q = 0, and shrink quadratically with tau
    arm = flexarm.cases.liu2018()
    theta, dtheta = np.array([0.2, 0.8]), np.array([0.3, -0.2])
    ratios = []
    for scale in (1.0, 0.1):
        tau = scale * np.array([40.0, 15.0])
        qs = quasi_static_deflection(arm, theta, dtheta * np.sqrt(scale), tau)
        x = arm.configuration(theta)
        xd = arm.configuration(dtheta * np.sqrt(scale))
        acc0 = arm.accelerations(x, xd, tau)[2:]
        x[2:] = qs
        acc_s = arm.accelerations(x, xd, tau)[2:]
        ratios.append(np.abs(acc_s).max() / np.abs(acc0).max())
    assert ratios[0] < 0.05 and ratios[1] < ratios[0] / 5
    mu = 0.0167
    np.testing.assert_allclose(slow_manifold(arm, theta, dtheta, tau, mu) * mu**2, quasi_static_deflection(arm, theta, dtheta, tau))
    # Eq. (6) residual is zero
    b = inverse_mass_blocks(arm, theta)
    slow = slow_subsystem(arm, theta, dtheta)
    zs = slow_manifold(arm, theta, dtheta, tau, mu)
    K = mu**2 * arm.stiffness_matrix()[2:, 2:]
    res = b.N_tq.T @ (tau - slow.H_theta) - b.N_qq @ (K @ zs + slow.H_q)
    assert np.abs(res).max() < 1e-9 * np.abs(b.N_tq.T @ tau).max()


def test_fast_subsystem_structure_and_frequencies(liu):
    pp = perturbation_parameter(liu, resolution=19)
    fs = fast_subsystem(liu, [0.0, 1.1], pp.mu)
    assert fs.A.shape == (8, 8) and fs.B.shape == (8, 2)
    np.testing.assert_allclose(fs.natural_frequencies(), pp.mu * liu.natural_frequencies([0.0, 1.1]), rtol=1e-9)
    assert fs.is_controllable()
    sys = fs.state_space()
    np.testing.assert_allclose(sys.A, fs.A)
    np.testing.assert_allclose(sys.B, fs.B)
    assert np.linalg.matrix_rank(fs.controllability_matrix()) == 8


def test_fast_subsystem_uncontrollable_when_a_link_is_decoupled():
    # a single-link arm whose mode has zero coupling is not controllable: emulate by zeroing B
    arm = flexarm.cases.liu2018()
    fs = fast_subsystem(arm, [0.0, 0.3], 0.0167)
    from dataclasses import replace
    bad = replace(fs, B=np.zeros_like(fs.B))
    assert not bad.is_controllable()


def test_quasi_static_deflection_is_the_simulators_kernel_and_equals_the_paper_form():
    # timescale.quasi_static_deflection runs the kernel the simulator's fast law runs (M-block form); the
    # NumPy reference evaluates the paper's Eq. (7) with N = M^-1 blocks: the two agree
    from flexarm.model import _reference as mref

    rng = np.random.default_rng(4)
    for arm in (flexarm.cases.liu2018(), three_link_arm(gravity=(0.0, -9.81))):
        n = arm.n_joints
        for _ in range(3):
            theta, dtheta, tau = rng.normal(size=n), rng.normal(size=n), 50 * rng.normal(size=n)
            qs = quasi_static_deflection(arm, theta, dtheta, tau)
            x, xd = arm.configuration(theta), arm.configuration(dtheta)
            K_inv = np.linalg.inv(arm.stiffness_matrix()[n:, n:])
            ref = mref.quasi_static_deflection_blocks(arm.mass_matrix(x), arm.bias_forces(x, xd), tau, K_inv, n)
            np.testing.assert_allclose(qs, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())


def _held_link():
    """One flexible link in a vertical plane (gravity -y), horizontal at theta = 0."""
    L = flexarm.Link
    return flexarm.FlexibleArm([L(length=1.0, density=2.0, rigidity=2e3, tip_mass=0.5)], modes=2, hub_inertia=[0.2],
                               gravity=(0.0, -9.81))


def _held_run(arm, blc):
    """The paper's fast LQR (true deflection rates) with a joint PD whose reference makes its torque the gravity
    moment at theta = 0: a constant slow torque while the arm rests there; start at rest on the slow manifold."""
    from flexarm.control.composite import from_paper

    N = arm.n_coordinates
    G = arm.bias_forces(np.zeros(N), np.zeros(N))[0]  # gravity moment at theta = 0 (at rest H is gravity only)
    c = from_paper("pd", arm, rate_source="true", lqr_theta=(0.0,), boundary_layer_correction=blc,
                   torque_kp=300.0, torque_kd=60.0)
    theta_d = G / c.torque_kp[0]  # tau_s = K_P (theta_d - 0) = G
    qs = quasi_static_deflection(arm, [0.0], [0.0], [G])
    res = flexarm.simulate(arm, c, flexarm.trajectories.Step(final=[theta_d], initial=[theta_d]), duration=8.0,
                           x0=np.concatenate([[0.0], qs]))
    return res, c, G, qs, theta_d


def test_boundary_layer_correction_holds_the_deflection_on_the_slow_manifold_at_rest():
    # at rest under a constant slow torque tau_s = G (the gravity moment), Eq. (7) gives
    # q_s = -K^-1 [M_qt M_tt^-1 (tau_s - H_theta,s) + H_q,s] = -K^-1 H_q: the static sag under gravity.
    # With the correction the fast law's target is q_s, so tau_f = 0 and the state is an exact equilibrium
    # of the full model (for a single link H_q does not depend on q, and at theta = 0 neither does the
    # gravity moment): the simulator must hold it to round-off.
    arm = _held_link()
    res, c, G, qs, _ = _held_run(arm, blc=True)
    N = arm.n_coordinates
    sag = -np.linalg.solve(arm.stiffness_matrix()[1:, 1:], arm.bias_forces(np.zeros(N), np.zeros(N))[1:])
    np.testing.assert_allclose(qs, sag, rtol=1e-12)
    assert np.abs(qs).max() > 1e-3  # a visible sag (2 mm)
    assert np.abs(res.theta).max() < 1e-12
    assert np.abs(res.q - qs).max() < 1e-12 * np.abs(qs).max()
    assert np.abs(res.tau_f).max() < 1e-9 * G
    # and the boundary-layer correction of Eq. (15) is the term the fast law adds: K_f [z_s; 0]
    np.testing.assert_allclose(boundary_layer_correction(c.K_f, qs / c.mu**2), c.K_f[:, :2] @ qs / c.mu**2)


def test_without_the_correction_the_steady_deflection_differs_by_the_predicted_amount():
    # without it the fast law drives q to 0: its torque -K_z q / mu^2 pushes the joint away until the PD and
    # gravity balance it.  The closed loop settles at the static equilibrium (theta*, q*) with
    #   K q* + H_q(theta*) = 0   and   K_P (theta_d - theta*) - K_z q* / mu^2 = H_theta(theta*, q*),
    # solved here independently of the simulator (scipy brentq on the model's forces)
    import scipy.optimize

    arm = _held_link()
    on, _, _, qs, _ = _held_run(arm, blc=True)
    off, c, G, _, theta_d = _held_run(arm, blc=False)
    N = arm.n_coordinates
    K = arm.stiffness_matrix()[1:, 1:]
    Kz = c.K_f[0, :2] / c.mu**2

    def sag(th):
        return -np.linalg.solve(K, arm.bias_forces(np.array([th, 0.0, 0.0]), np.zeros(N))[1:])

    def balance(th):
        q = sag(th)
        return c.torque_kp[0] * (theta_d - th) - Kz @ q - arm.bias_forces(np.concatenate([[th], q]), np.zeros(N))[0]

    th_star = scipy.optimize.brentq(balance, -1.5, 1.5, xtol=1e-15)
    assert abs(th_star) > 0.1  # the uncorrected fast loop moves the arm by a tenth of a radian
    np.testing.assert_allclose(off.theta[-1, 0], th_star, rtol=1e-9)
    np.testing.assert_allclose(off.q[-1], sag(th_star), rtol=1e-9)
    predicted = sag(th_star) - qs
    np.testing.assert_allclose(off.q[-1] - on.q[-1], predicted, rtol=1e-8)
    assert np.abs(predicted).max() > 1e-5
