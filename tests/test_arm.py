"""Assumed-modes dynamics (Eq. 1): compiled kernels vs the NumPy reference, and physics checks."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import flexarm
from flexarm.model import _reference as ref
from conftest import random_state, three_link_arm

ARMS = {
    "liu2018": lambda: flexarm.cases.liu2018(),
    "deluca": lambda: flexarm.cases.deluca_siciliano1991(modes=3),
    "three_link_gravity_damped": lambda: three_link_arm(gravity=[0.0, -9.81], damping_ratio=0.02),
    "three_link_carried": lambda: three_link_arm(boundary="carried"),
    "three_link_rotors": lambda: three_link_arm(gravity=[0.0, -9.81], damping_ratio=0.02).replace(
        rotor_inertia=[2e-5, 1e-5, 5e-6], gear_ratio=[50.0, -30.0, 20.0]),
    "three_link_rotors_carried": lambda: three_link_arm(boundary="carried").replace(
        rotor_inertia=[2e-5, 1e-5, 5e-6], gear_ratio=[50.0, -30.0, 20.0]),
    "three_link_servo": lambda: three_link_arm(boundary="servo", damping_ratio=0.02),
}


@pytest.mark.parametrize("name", list(ARMS))
def test_kernel_matches_numpy_reference(name):
    arm = ARMS[name]()
    rng = np.random.default_rng(1)
    for _ in range(3):
        x, xd = random_state(arm, rng)
        M, H = arm.mass_matrix(x), arm.bias_forces(x, xd)
        Mr, Hr = ref.mass_bias(arm, x, xd)
        assert np.abs(M - Mr).max() <= 1e-12 * np.abs(M).max()
        assert np.abs(H - Hr).max() <= 1e-12 * np.abs(H).max()
        tau = rng.normal(size=arm.n_joints)
        a, ar = arm.accelerations(x, xd, tau), ref.accelerations(arm, x, xd, tau)
        # the solve amplifies rounding by cond(M); compare against it
        assert np.abs(a - ar).max() <= 1e-12 * np.linalg.cond(M) * np.abs(ar).max()
        np.testing.assert_allclose(arm.tip_positions(x), ref.tip_positions(arm, x), atol=1e-12)
        assert abs(arm.energy(x, xd) - ref.energy(arm, x, xd)) <= 1e-12 * abs(ref.energy(arm, x, xd))


def test_equation_of_motion_residual():
    arm = ARMS["three_link_gravity_damped"]()
    rng = np.random.default_rng(2)
    x, xd = random_state(arm, rng)
    tau = rng.normal(size=arm.n_joints)
    xdd = arm.accelerations(x, xd, tau)
    M = arm.mass_matrix(x)
    lhs = M @ xdd + arm.bias_forces(x, xd) + arm.stiffness_matrix() @ x
    rhs = np.concatenate([tau, np.zeros(arm.n_modes)])
    # residual relative to the size of the terms that cancel (the inertial forces)
    scale = np.abs(M).max() * np.abs(xdd).max()
    np.testing.assert_allclose(lhs, rhs, atol=1e-12 * scale)


def test_rigid_limit_two_link_formula():
    # M_thetatheta(theta, q=0) of a flexible arm is the rigid two-link mass matrix of
    # uniform rods with point masses and rotary inertias
    L = flexarm.Link
    l1, l2, r1, r2, m1, m2, J1, J2, h1, h2 = 0.9, 0.6, 3.0, 2.0, 1.5, 0.7, 0.02, 0.01, 0.3, 0.05
    arm = flexarm.FlexibleArm(
        [L(length=l1, density=r1, rigidity=50, tip_mass=m1, tip_inertia=J1),
         L(length=l2, density=r2, rigidity=20, tip_mass=m2, tip_inertia=J2)],
        modes=3, hub_inertia=[h1, h2])
    for t2 in (0.0, 0.7, 2.5, -1.9):
        c2 = np.cos(t2)
        M11 = r1 * l1**3 / 3 + m1 * l1**2 + r2 * (l1**2 * l2 + l2**3 / 3 + l1 * l2**2 * c2) \
            + m2 * (l1**2 + l2**2 + 2 * l1 * l2 * c2) + J1 + J2 + h1 + h2
        M12 = r2 * (l2**3 / 3 + l1 * l2**2 * c2 / 2) + m2 * (l2**2 + l1 * l2 * c2) + J2 + h2
        M22 = r2 * l2**3 / 3 + m2 * l2**2 + J2 + h2
        M = arm.mass_matrix(arm.configuration([0.4, t2]))
        np.testing.assert_allclose(M[:2, :2], [[M11, M12], [M12, M22]], rtol=1e-13)


@pytest.mark.parametrize("name", ["liu2018", "three_link_gravity_damped", "three_link_rotors"])
def test_mass_matrix_symmetric_positive_definite(name):
    arm = ARMS[name]()
    rng = np.random.default_rng(3)
    for _ in range(5):
        x, _ = random_state(arm, rng)
        M = arm.mass_matrix(x)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0


def _dM(arm, x, h=1e-6):
    N = arm.n_coordinates
    out = np.empty((N, N, N))
    for i in range(N):
        e = np.zeros(N)
        e[i] = h
        out[i] = (arm.mass_matrix(x + e) - arm.mass_matrix(x - e)) / (2 * h)
    return out


def test_coriolis_from_christoffel_symbols_and_skew_symmetry():
    arm = three_link_arm()  # no gravity, no damping: H = C(x, xd) xd
    rng = np.random.default_rng(4)
    x, xd = random_state(arm, rng, qscale=0.1)
    dM = _dM(arm, x)  # dM[i] = dM/dx_i
    # C_kj = sum_i 1/2 (dM_kj/dx_i + dM_ki/dx_j - dM_ij/dx_k) xd_i
    C = 0.5 * (np.einsum("ikj,i->kj", dM, xd) + np.einsum("jki,i->kj", dM, xd) - np.einsum("kij,i->kj", dM, xd))
    H = arm.bias_forces(x, xd)
    np.testing.assert_allclose(C @ xd, H, atol=1e-7 * np.abs(H).max())
    Mdot = np.einsum("ikj,i->kj", dM, xd)
    S = Mdot - 2 * C
    assert np.abs(S + S.T).max() < 1e-7 * np.abs(Mdot).max()
    # and the model's own H is consistent with the skew property: xd^T (Mdot/2 xd - H) = 0
    assert abs(xd @ (0.5 * Mdot @ xd - H)) < 1e-7 * np.abs(Mdot).max() * (xd @ xd)


@pytest.mark.parametrize("name", ["liu2018", "three_link_gravity_damped", "three_link_rotors"])
def test_energy_conservation(name):
    arm = ARMS[name]().replace(damping_ratio=0.0)
    N, n = arm.n_coordinates, arm.n_joints
    x0 = arm.configuration(np.full(n, 0.3))
    x0[n:] = 0.01
    xd0 = arm.configuration(np.full(n, 2.0))
    tau = np.zeros(n)

    def f(t, y):
        return np.concatenate([y[N:], arm.accelerations(y[:N], y[N:], tau)])

    sol = solve_ivp(f, (0.0, 2.0), np.concatenate([x0, xd0]), method="DOP853", rtol=1e-12, atol=1e-12,
                    t_eval=np.linspace(0, 2, 201))
    energy = np.array([arm.energy(y[:N], y[N:]) for y in sol.y.T])
    assert np.abs(energy - energy[0]).max() / abs(energy[0]) < 1e-8
    # the motion is non-trivial: deflection energy is exchanged
    assert np.ptp(sol.y[n:N], axis=1).max() > 1e-3


def test_damping_dissipates_at_modal_rate():
    arm = ARMS["three_link_gravity_damped"]().replace(gravity=None)
    N, n = arm.n_coordinates, arm.n_joints
    rng = np.random.default_rng(5)
    x, xd = random_state(arm, rng)
    # dE/dt = -xd^T D xd with zero torque
    M = arm.mass_matrix(x)
    xdd = arm.accelerations(x, xd, np.zeros(n))
    dM = _dM(arm, x)
    Mdot = np.einsum("ikj,i->kj", dM, xd)
    dE = xd @ M @ xdd + 0.5 * xd @ Mdot @ xd + x @ arm.stiffness_matrix() @ xd
    np.testing.assert_allclose(dE, -xd @ arm.damping_matrix() @ xd, rtol=1e-6)
    modes = arm.mode_shapes[0]
    np.testing.assert_allclose(arm.damping_matrix()[n, n], 2 * 0.02 * modes.frequencies[0] * modes.modal_masses()[0])


def test_modal_damping_gives_each_mode_the_requested_damping_ratio():
    # joint locked (theta rows dropped): M_qq xdd + D xd + K x = 0 on the payload modes, which are orthogonal in
    # M_qq and K, so each mode is an independent damped oscillator: eigenvalues -zeta w +- i w sqrt(1 - zeta^2)
    # with w the clamped-mass frequency
    zeta = 0.03
    arm = flexarm.FlexibleArm([flexarm.Link(length=1.2, density=2.0, rigidity=40.0, tip_mass=0.4, tip_inertia=0.01)],
                              modes=3, damping_ratio=zeta)
    M = arm.mass_matrix(np.zeros(4))[1:, 1:]
    K, D = arm.stiffness_matrix()[1:, 1:], arm.damping_matrix()[1:, 1:]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-Minv @ K, -Minv @ D]])
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    lam = lam[np.argsort(np.abs(lam))]  # by frequency (np.sort_complex orders by the real part, -zeta w)
    np.testing.assert_allclose(np.abs(lam), arm.mode_frequencies()[0], rtol=1e-10)
    np.testing.assert_allclose(-lam.real / np.abs(lam), zeta, rtol=1e-9)


def test_kinematics_tip_deflection_and_end_effector():
    arm = flexarm.cases.liu2018()
    x = arm.configuration([np.pi / 2, 0.0])
    np.testing.assert_allclose(arm.end_effector(x), [0.0, 3.6], atol=1e-14)
    x[2:] = [0.01, 0.002, -0.003, 0.0005]
    np.testing.assert_allclose(arm.tip_deflections(x), [0.012, -0.0025])
    # link 2 frame turned by theta1 + theta2 + w1'(l1)
    slope1 = arm.mode_shapes[0].shape(np.array([2.0]), 1)[:, 0] @ x[2:4]
    a2 = np.pi / 2 + slope1
    expect = np.array([-0.012, 2.0]) + np.array([np.cos(a2) * 1.6 + np.sin(a2) * 0.0025, np.sin(a2) * 1.6 - np.cos(a2) * 0.0025])
    np.testing.assert_allclose(arm.end_effector(x), expect, atol=1e-14)
    np.testing.assert_allclose(arm.deflection(1, x, [1.6]), [-0.0025])


def test_stiffness_matrix_layout(liu):
    K = liu.stiffness_matrix()
    assert np.all(K[:2] == 0) and np.all(K[:, :2] == 0)
    freqs = np.concatenate(liu.mode_frequencies())
    masses = np.concatenate([m.modal_masses() for m in liu.mode_shapes])
    np.testing.assert_allclose(np.diag(K)[2:], freqs**2 * masses, rtol=1e-12)


def test_deluca_siciliano_published_mode_frequencies():
    # De Luca & Siciliano (1991), "carried" convention: 0.48, 1.80 Hz (link 1) and 2.18, 15.91 Hz (link 2).
    # flexarm's frequencies rounded to the published digits are the published numbers (0.4797, 1.7966, 2.1783,
    # 15.9145 Hz): dropping the outboard rod's inertia from link 1's load gives 0.49, 1.82 Hz
    arm = flexarm.cases.deluca_siciliano1991()
    hz = [f / (2 * np.pi) for f in arm.mode_frequencies()]
    assert [round(float(f), 2) for f in hz[0]] == [0.48, 1.80]
    assert [round(float(f), 2) for f in hz[1]] == [2.18, 15.91]


def _tip_loads_from_the_mass_matrix(arm):
    """Each link's "carried" tip load, (mass, rotary inertia about the tip), from the rigid-body mass matrix.

    Independent of :meth:`FlexibleArm.boundary_conditions`: with the gear ratios set to 1 (a locked joint's rotor
    turns with its carrier) and the arm straight at rest, ``e_(i+1)^T M e_(i+1)`` is the inertia about joint i+1
    of everything outboard of link i turning rigidly with it; with ``u = e_i - e_(i+1)`` link i turns about joint i
    while the outboard arm translates, so ``u^T M u = I_i + m_out l_i^2`` with ``I_i`` the inertia of link i alone
    (a one-link arm of link i).  Plus the link's own tip mass and inertia.
    """
    unit = arm.replace(gear_ratio=None)
    n, N = arm.n_joints, arm.n_coordinates
    M = unit.mass_matrix(np.zeros(N))
    loads = []
    for i, link in enumerate(arm.links):
        mass, inertia = link.tip_mass, link.tip_inertia
        if i < n - 1:
            inertia += M[i + 1, i + 1]
            u = np.zeros(N)
            u[i], u[i + 1] = 1.0, -1.0
            alone = flexarm.FlexibleArm([link], modes=1, hub_inertia=[arm.hub_inertia[i]],
                                        rotor_inertia=[arm.rotor_inertia[i]])
            mass += (u @ M @ u - alone.mass_matrix(np.zeros(2))[0, 0]) / link.length**2
        loads.append((mass, inertia))
    return loads


BASES = {
    "payload_three_link": lambda: three_link_arm(),
    "carried_three_link": lambda: three_link_arm(boundary="carried"),
    "carried_three_link_geared": lambda: three_link_arm(boundary="carried").replace(
        rotor_inertia=[2e-3, 1e-3, 5e-4], gear_ratio=[50.0, -30.0, 20.0]),
    "carried_deluca": lambda: flexarm.cases.deluca_siciliano1991(modes=3),
    "payload_geared_two_link": lambda: flexarm.cases.geared_two_link(modes=3),
    "servo_three_link": lambda: three_link_arm(boundary="servo").replace(modes=[3, 4, 2]),
}


@pytest.mark.parametrize("name", list(BASES))
def test_each_basis_satisfies_the_boundary_conditions_of_its_tip_load(name):
    # clamped at the root; at the tip EI phi''(l) = omega^2 J phi'(l) (the moment of the rotary inertia) and
    # EI phi'''(l) = -omega^2 M phi(l) (the shear of the tip mass), with (M, J) derived here from the physics of
    # the convention: the link's own tip mass and inertia ("payload"; "servo", whose first m - 1 shapes are the
    # payload eigenfunctions), everything outboard rigid and locked ("carried", from the mass matrix above)
    arm = BASES[name]()
    kind = arm.mode_boundary
    loads = (_tip_loads_from_the_mass_matrix(arm) if kind == "carried"
             else [(k.tip_mass, k.tip_inertia) for k in arm.links])
    for i, (modes, link, (mass, inertia)) in enumerate(zip(arm.mode_shapes, arm.links, loads)):
        m = modes.count - 1 if kind == "servo" and i < arm.n_joints - 1 else modes.count
        root, tip = np.array([0.0]), np.array([link.length])
        d = [modes.shape(tip, k)[:m, 0] for k in range(4)]
        w2 = modes.frequencies[:m] ** 2
        EI = link.rigidity
        moment_scale = EI * np.abs(modes.shape(root, 2)[:m, 0])  # the root moment and shear of each shape
        shear_scale = EI * np.abs(modes.shape(root, 3)[:m, 0])
        tol = 1e-10 if kind != "servo" else 1e-7  # servo: Ritz vectors of the payload problem (eigh)
        assert np.all(np.abs(modes.shape(root)[:m, 0]) < 1e-12)
        assert np.all(np.abs(modes.shape(root, 1)[:m, 0]) < 1e-10 / link.length)
        assert np.all(np.abs(EI * d[2] - w2 * inertia * d[1]) < tol * moment_scale), (name, i)
        assert np.all(np.abs(EI * d[3] + w2 * mass * d[0]) < tol * shear_scale), (name, i)
        np.testing.assert_allclose(d[0], 1.0, rtol=1e-12)  # normalised to unit tip deflection
    if kind == "carried":  # the load is not the link's own: the check above saw the outboard arm
        assert loads[0][1] > 10 * arm.links[0].tip_inertia + 1e-3


def test_payload_boundary_is_default_and_differs_from_carried():
    a = flexarm.cases.deluca_siciliano1991(mode_boundary="payload")
    # the carried boundary loads link 1 with link 2 and the payload: much lower frequencies
    assert a.mode_frequencies()[0][0] > 1.5 * flexarm.cases.deluca_siciliano1991().mode_frequencies()[0][0]
    assert a.mode_frequencies()[0][1] > 10 * flexarm.cases.deluca_siciliano1991().mode_frequencies()[0][1]
    np.testing.assert_allclose(a.mode_frequencies()[1], flexarm.cases.deluca_siciliano1991().mode_frequencies()[1])


def test_servo_boundary_shapes_per_link():
    """"servo": payload shapes plus a tip-moment shape on every link but the last; the same payload loads."""
    from flexarm.model.modes import ClampedMassModes, RitzModes

    arm = three_link_arm(boundary="servo")
    payload = three_link_arm(boundary="payload")
    assert arm.boundary_conditions() == payload.boundary_conditions()
    kinds = [type(m) for m in arm.mode_shapes]
    assert kinds == [RitzModes, RitzModes, ClampedMassModes]  # modes (2, 3, 1); the last link has nothing outboard
    for mine, theirs, m in zip(arm.mode_shapes, payload.mode_shapes, arm.modes):
        np.testing.assert_allclose(mine.frequencies[: m - 1], theirs.frequencies[: m - 1], rtol=1e-9)
    K = arm.stiffness_matrix()
    np.testing.assert_allclose(K - np.diag(np.diag(K)), 0.0, atol=1e-10 * K.max())
    back = flexarm.FlexibleArm(**{k: v for k, v in arm.to_dict()["arm"].items()},
                               links=[flexarm.Link(**d) for d in arm.to_dict()["link"]])
    assert back.mode_boundary == "servo"


def test_payload_increase():
    arm = flexarm.cases.liu2018(payload_increase=24.75)
    assert [k.tip_mass for k in arm.links] == [34.75, 29.75]
    assert arm.mode_frequencies()[1][0] < flexarm.cases.liu2018().mode_frequencies()[1][0]


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(length=0.0, density=1, rigidity=1), "length"),
        (dict(length=-1.0, density=1, rigidity=1), "length"),
        (dict(length=np.inf, density=1, rigidity=1), "length"),
        (dict(length=1, density=0.0, rigidity=1), "density"),
        (dict(length=1, density=np.nan, rigidity=1), "density"),
        (dict(length=1, density=1, rigidity=-2.0), "rigidity"),
        (dict(length=1, density=1, rigidity=1, tip_mass=-0.1), "tip_mass"),
        (dict(length=1, density=1, rigidity=1, tip_inertia=-1e-3), "tip_inertia"),
        (dict(length="a", density=1, rigidity=1), "length"),
    ],
)
def test_invalid_link(kwargs, field):
    with pytest.raises(ValueError, match=field) as err:
        flexarm.Link(**kwargs)
    assert "must be" in str(err.value)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(modes=0), "modes"),
        (dict(modes=[2]), "modes"),
        (dict(modes=[2, 0]), r"modes\[1\]"),
        (dict(modes=1.5), "modes"),
        (dict(damping_ratio=1.0), "damping_ratio"),
        (dict(damping_ratio=-0.1), "damping_ratio"),
        (dict(mode_boundary="free"), "mode_boundary"),
        (dict(hub_inertia=[0.1]), "hub_inertia"),
        (dict(hub_inertia=[0.1, -1.0]), r"hub_inertia\[1\]"),
        (dict(rotor_inertia=[0.1]), "rotor_inertia"),
        (dict(rotor_inertia=[1e-3, -1e-3]), r"rotor_inertia\[1\]"),
        (dict(rotor_inertia=np.nan), "rotor_inertia.*out of range"),
        (dict(gear_ratio=[100.0, 0.0]), r"gear_ratio\[1\].*nonzero"),
        (dict(gear_ratio=[np.inf, 1.0]), r"gear_ratio\[0\].*finite"),
        (dict(gear_ratio=[1.0, 2.0, 3.0]), "gear_ratio"),
        (dict(gear_ratio="a"), "gear_ratio"),
        (dict(gravity=[0.0]), "gravity"),
        (dict(gravity=[0.0, np.inf]), r"gravity\[1\]"),
    ],
)
def test_invalid_arm(kwargs, field):
    L = flexarm.Link(length=1, density=1, rigidity=1)
    with pytest.raises(ValueError, match=field):
        flexarm.FlexibleArm([L, L], **kwargs)


def test_invalid_arm_links_and_states(liu):
    with pytest.raises(ValueError, match="links"):
        flexarm.FlexibleArm([])
    with pytest.raises(ValueError, match=r"links\[0\]"):
        flexarm.FlexibleArm([1.0])
    with pytest.raises(ValueError, match="x must have shape"):
        liu.mass_matrix(np.zeros(5))
    with pytest.raises(ValueError, match="tau must have shape"):
        liu.accelerations(np.zeros(6), np.zeros(6), np.zeros(3))
    with pytest.raises(ValueError, match="joints"):
        liu.natural_frequencies([0, 0], joints="clamped")


# ---------------------------------------------------------------- geared joint drives (rotor_inertia, gear_ratio)
def _random_geared_arm(rng, boundary="payload"):
    n = int(rng.integers(1, 4))
    links = [flexarm.Link(length=rng.uniform(0.5, 1.5), density=rng.uniform(1.0, 3.0), rigidity=rng.uniform(10, 60),
                          tip_mass=rng.uniform(0.1, 1.0), tip_inertia=rng.uniform(0.0, 0.02)) for _ in range(n)]
    return flexarm.FlexibleArm(links, modes=list(rng.integers(1, 4, size=n)), hub_inertia=rng.uniform(0, 0.05, n),
                               rotor_inertia=rng.uniform(1e-5, 1e-4, n), gear_ratio=rng.uniform(-80, 80, n),
                               mode_boundary=boundary)


def _link_angles(arm, x):
    """alpha_i (base-frame angle of every link) from the geometry alone: the chord from link i's origin to
    its tip is turned by atan2(w_i(l_i), l_i) from the link frame (tip_positions and tip_deflections only)."""
    tips = arm.tip_positions(x)
    origins = np.vstack([np.zeros(2), tips[:-1]])
    chord = tips - origins
    lengths = np.array([k.length for k in arm.links])
    return np.arctan2(chord[:, 1], chord[:, 0]) - np.arctan2(arm.tip_deflections(x), lengths)


def test_rotor_mass_matrix_against_kinetic_energy_of_the_rotor_angle():
    # independent derivation: the rotor of joint i turns with its carrier (alpha_i - theta_i, alpha_i from the
    # geometry) plus N_i theta_i; T_rotor = 1/2 J_m psi'^2 with psi linear in x, so M holds J_m grad psi grad psi^T.
    # Compared with the same arm at N = 1 (a hub turning with alpha_i, J_m grad alpha grad alpha^T; the next
    # test checks that against hub_inertia), which has the same mode shapes under either boundary convention
    rng = np.random.default_rng(21)
    for trial in range(6):
        arm = _random_geared_arm(rng, boundary=("payload", "carried")[trial % 2])
        unit = arm.replace(gear_ratio=None)
        n, N = arm.n_joints, arm.n_coordinates
        x, _ = random_state(arm, rng, qscale=0.02)
        h = 1e-6
        d_alpha = np.array([(_link_angles(arm, x + h * e) - _link_angles(arm, x - h * e)) / (2 * h) for e in np.eye(N)]).T
        d_psi = d_alpha + (np.array(arm.gear_ratio) - 1.0)[:, None] * np.eye(N)[:n]
        expect = unit.mass_matrix(x) + sum(j * (np.outer(g, g) - np.outer(a, a))
                                           for j, g, a in zip(arm.rotor_inertia, d_psi, d_alpha))
        M = arm.mass_matrix(x)
        np.testing.assert_allclose(M, expect, rtol=0, atol=1e-8 * np.abs(M).max())
        assert np.abs(M - unit.mass_matrix(x)).max() > 1e-3 * np.abs(M).max()  # the gearing does matter
        # and nothing in the bias forces: the rotor angles are linear in x
        xd = rng.normal(size=N)
        bare = arm.replace(rotor_inertia=None, gear_ratio=None, mode_boundary="payload")
        np.testing.assert_allclose(arm.replace(mode_boundary="payload").bias_forces(x, xd), bare.bias_forces(x, xd),
                                   rtol=0, atol=1e-12 * np.abs(bare.bias_forces(x, xd)).max())


@pytest.mark.parametrize("boundary", ["payload", "carried"])
def test_rotor_with_unit_ratio_is_a_hub_clamped_to_the_link_root(boundary):
    rng = np.random.default_rng(22)
    base = three_link_arm(gravity=[0.0, -9.81], damping_ratio=0.02, boundary=boundary)
    jm = np.array([0.3, 0.2, 0.1])
    rotor = base.replace(rotor_inertia=jm, gear_ratio=[1.0, 1.0, 1.0])
    hub = base.replace(hub_inertia=np.add(base.hub_inertia, jm))
    assert rotor.boundary_conditions() == pytest.approx(hub.boundary_conditions(), rel=1e-15)
    for _ in range(3):
        x, xd = random_state(base, rng)
        np.testing.assert_allclose(rotor.mass_matrix(x), hub.mass_matrix(x), rtol=0, atol=1e-14 * np.abs(hub.mass_matrix(x)).max())
        np.testing.assert_allclose(rotor.bias_forces(x, xd), hub.bias_forces(x, xd), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(rotor.natural_frequencies([0.2, 0.5, -0.4]), hub.natural_frequencies([0.2, 0.5, -0.4]),
                               rtol=1e-12)


def test_rotor_high_gear_ratio_limit():
    # J_m N^2 = G held fixed: M changes by G in the joint's own diagonal entry; the rest is the gyroscopic
    # coupling with the carrier, J_m N (e_i c_i^T + c_i e_i^T) = G/N (...), and J_m c_i c_i^T = G/N^2 (...),
    # so the change tends to G e_i e_i^T like 1/N, N x remainder -> max_i G_i max|c_i| (c_i: carrier row)
    base = three_link_arm()
    G = np.array([0.4, 0.2, 0.1])
    n = base.n_joints
    x, _ = random_state(base, np.random.default_rng(23), qscale=0.02)
    M0 = base.mass_matrix(x)
    slope = np.abs(base.arrays.slope)
    carrier_max = [0.0] + [max(1.0, slope[:i].max()) for i in range(1, n)]  # joint 1's carrier is the ground
    limit = max(g * c for g, c in zip(G, carrier_max))
    for N in (100.0, 1000.0, 10000.0):
        arm = base.replace(rotor_inertia=G / N**2, gear_ratio=[N, -N, N])
        dM = arm.mass_matrix(x) - M0
        # theta_i's entry: its own rotor's J_m N^2, plus J_m of every outboard rotor (whose carrier turns with theta_i)
        outboard = np.array([np.sum(G[i + 1:]) / N**2 for i in range(n)])
        np.testing.assert_allclose(np.diag(dM)[:n], G + outboard, rtol=1e-11)
        rest = dM.copy()
        rest[np.arange(n), np.arange(n)] -= G
        assert np.abs(rest).max() * N == pytest.approx(limit, rel=20.0 / N)


def test_carried_boundary_counts_outboard_rotors_with_their_own_inertia():
    # "carried": link i's modes see the outboard arm with its joints locked, so a rotor turns with its carrier
    base = three_link_arm(boundary="carried")
    jm = [1e-3, 2e-3, 3e-3]
    geared = base.replace(rotor_inertia=jm, gear_ratio=[100.0, 50.0, -20.0])
    hubbed = base.replace(hub_inertia=np.add(base.hub_inertia, jm))
    assert geared.boundary_conditions() == pytest.approx(hubbed.boundary_conditions(), rel=1e-15)
    bc, bc0 = geared.boundary_conditions(), base.boundary_conditions()
    assert bc[0][1] - bc0[0][1] == pytest.approx(jm[1] + jm[2], rel=1e-9)  # joint 1's rotor is not carried
    assert bc[2] == bc0[2]
    # "payload" ignores everything outboard
    assert base.replace(mode_boundary="payload", rotor_inertia=jm).boundary_conditions() == \
        base.replace(mode_boundary="payload").boundary_conditions()


def test_reflected_inertia_and_round_trip_of_the_drive_fields():
    arm = flexarm.cases.liu2018().replace(rotor_inertia=[1e-3, 2e-4], gear_ratio=[100.0, -160.0])
    assert arm.reflected_inertia() == pytest.approx((10.0, 5.12))
    d = arm.to_dict()["arm"]
    assert d["rotor_inertia"] == [1e-3, 2e-4] and d["gear_ratio"] == [100.0, -160.0]
    assert "gear_ratio=[100.0, -160.0]" in repr(arm)
    assert flexarm.cases.liu2018().gear_ratio == (1.0, 1.0) and flexarm.cases.liu2018().rotor_inertia == (0.0, 0.0)
    # arms without drives keep their former description (sweep stores are keyed on it)
    assert "gear_ratio" not in flexarm.cases.liu2018().to_dict()["arm"]
    assert "rotor_inertia" in flexarm.cases.liu2018().replace(gear_ratio=[1.0, 2.0]).to_dict()["arm"]
