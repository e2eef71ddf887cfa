"""Validation of flexarm's assumed-modes model against an independent FE model.

Part 1 validates the FE reference model (tests/fe_reference.py) itself against
closed-form Euler-Bernoulli results; part 2 compares flexarm with it.
See docs/validation_fe.md.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.optimize

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fe_reference import (  # noqa: E402
    ARM3,
    ARMS,
    CONFIGS,
    LIU2018,
    flexarm_arm,
    elastic_frequencies,
    fe_eigenvalues,
    fe_frequencies,
    fe_frequencies_with_error,
)


def _omega(beta_l, l, rho, EI):
    return np.asarray(beta_l) ** 2 * np.sqrt(EI / (rho * l**4))


# --------------------------------------------------------------------------- #
# exact single-beam frequencies (independent of the FE model)
# --------------------------------------------------------------------------- #
def _exact_single_beam(root, mu=0.0, j=0.0, jh=0.0, count=3, x_max=14.0):
    """Roots x = beta*l of the exact Euler-Bernoulli frequency determinant.

    Non-dimensional beam (l = rho = EI = 1, omega = x^2), root "clamped" or
    "hinge" (with hub inertia jh = Jh/(rho l^3)), tip mass mu = m/(rho l) and
    tip rotary inertia j = J/(rho l^3).  w = A cos + B sin + C cosh + D sinh.
    """

    def det(x):
        c, s, ch, sh = np.cos(x), np.sin(x), 1.0, np.tanh(x)  # C, D columns / cosh(x)
        e = 1.0 / np.cosh(x)  # root-row entries of C, D columns after scaling
        rows = [[1.0, 0.0, e, 0.0]]  # w(0) = 0
        if root == "clamped":
            rows.append([0.0, 1.0, 0.0, e])  # w'(0) = 0
        else:  # -EI w''(0) - w^2 Jh w'(0) = 0
            rows.append([1.0, -jh * x**3, -e, -jh * x**3 * e])
        # EI w''(l) - w^2 J w'(l) = 0
        rows.append([-c + j * x**3 * s, -s - j * x**3 * c, ch - j * x**3 * sh, sh - j * x**3 * ch])
        # -EI w'''(l) - w^2 m w(l) = 0
        rows.append([-s - mu * x * c, c - mu * x * s, -sh - mu * x * ch, -ch - mu * x * sh])
        return np.linalg.det(np.array(rows))

    xs = np.linspace(0.05, x_max, 3000)
    d = np.array([det(x) for x in xs])
    roots = [
        scipy.optimize.brentq(det, xs[k], xs[k + 1], xtol=1e-14)
        for k in range(xs.size - 1)
        if d[k] * d[k + 1] < 0
    ]
    return np.array(roots[:count])


def test_exact_solver_reproduces_textbook_values():
    assert np.allclose(_exact_single_beam("clamped"), [1.875104, 4.694091, 7.854757], atol=1e-6)
    assert np.allclose(_exact_single_beam("clamped", mu=1.0, count=2), [1.24792, 4.03114], atol=1e-5)
    assert np.allclose(_exact_single_beam("hinge", count=2), [3.926602, 7.068583], atol=1e-6)


# --------------------------------------------------------------------------- #
# (a)-(c): FE model vs closed-form single-link results
# --------------------------------------------------------------------------- #
L1, RHO1, EI1 = 1.3, 2.5, 40.0  # deliberately non-unit, link rotated by theta
NE1 = 100  # mode-3 discretisation error ~3e-8 (see the convergence test)


@pytest.mark.parametrize("theta", [0.0, 0.7])
def test_fe_cantilever_locked(theta):
    w = fe_frequencies([L1], [RHO1], [EI1], theta=[theta], joints="locked", n_modes=3, elements_per_link=NE1)
    ref = _omega([1.87510, 4.69409, 7.85476], L1, RHO1, EI1)
    assert np.allclose(w, ref, rtol=1.5e-5)  # rounding of the 6-digit beta*l
    exact = _omega(_exact_single_beam("clamped"), L1, RHO1, EI1)
    assert np.allclose(w, exact, rtol=1e-7)


def test_fe_cantilever_tip_mass_ratio_one():
    w = fe_frequencies([L1], [RHO1], [EI1], tip_masses=[RHO1 * L1], theta=[0.4], joints="locked", n_modes=2,
                       elements_per_link=NE1)
    assert np.allclose(w, _omega([1.24792, 4.03114], L1, RHO1, EI1), rtol=1.5e-5)
    exact = _omega(_exact_single_beam("clamped", mu=1.0, count=2), L1, RHO1, EI1)
    assert np.allclose(w, exact, rtol=1e-7)


def test_fe_pinned_free():
    lam = fe_eigenvalues([L1], [RHO1], [EI1], theta=[-1.1], joints="free", count=2)
    assert abs(lam[0]) < 1e-8 * lam[1]  # the single rigid-body mode
    w = fe_frequencies([L1], [RHO1], [EI1], theta=[-1.1], joints="free", n_modes=2, elements_per_link=NE1)
    assert np.isclose(w[0], _omega(3.9266, L1, RHO1, EI1), rtol=2e-5)
    exact = _omega(_exact_single_beam("hinge", count=2), L1, RHO1, EI1)
    assert np.allclose(w, exact, rtol=1e-7)


@pytest.mark.parametrize("joints", ["free", "locked"])
def test_fe_single_link_with_tip_and_hub_inertia(joints):
    """Tip mass + tip rotary inertia + hub inertia vs the exact determinant."""
    m, J, Jh = 0.7 * RHO1 * L1, 0.05 * RHO1 * L1**3, 0.2 * RHO1 * L1**3
    w = fe_frequencies([L1], [RHO1], [EI1], [m], [J], [Jh], theta=[2.0], joints=joints, n_modes=3,
                       elements_per_link=NE1)
    root = "clamped" if joints == "locked" else "hinge"
    x = _exact_single_beam(root, mu=0.7, j=0.05, jh=0.2, count=3)
    assert np.allclose(w, _omega(x, L1, RHO1, EI1), rtol=1e-7)


# --------------------------------------------------------------------------- #
# (d) convergence in the number of elements
# --------------------------------------------------------------------------- #
def test_fe_convergence_order_is_four():
    """Cubic Hermite + consistent mass: frequency error ~ C h^4, from above."""
    exact = _omega(_exact_single_beam("clamped"), 1.0, 1.0, 1.0)
    nes = [2, 4, 8, 16, 32]
    err = np.array(
        [fe_frequencies([1.0], [1.0], [1.0], joints="locked", elements_per_link=ne, n_modes=3) - exact for ne in nes]
    )
    assert np.all(err > 0)  # Rayleigh-Ritz: converges from above
    order = np.log2(err[:-1] / err[1:])
    # observed: [[3.89 2.86 4.82] [3.97 3.87 3.67] [3.99 3.97 3.94] [4.00 3.99 3.98]]
    assert np.all(np.abs(order[-2:] - 4.0) < 0.07), order
    assert np.all(np.abs(order[1:, :2] - 4.0) < 0.15), order


def test_fe_monotone_in_mesh_for_two_link_arm():
    """Nested meshes -> FE frequencies decrease monotonically (here liu2018, theta2=1.2)."""
    args = ((2.0, 1.6), (10.0, 8.0), (5184.0, 3110.0), (10.0, 5.0))
    ws = np.array([fe_frequencies(*args, theta=(0.0, 1.2), joints="free", elements_per_link=ne, n_modes=6)
                   for ne in (5, 10, 20, 40)])
    assert np.all(np.diff(ws, axis=0) <= 1e-7 * ws[0])
    d = np.abs(np.diff(ws, axis=0))
    assert np.all(np.log2(d[0, :4] / d[1, :4]) > 3.5)


# --------------------------------------------------------------------------- #
# other FE sanity checks
# --------------------------------------------------------------------------- #
def test_fe_axial_penalty_converges_to_inextensible_limit():
    """Large-EA penalty (EA = F EI/l^2) -> exact inextensible limit, error ~ 1/F."""
    args = ((2.0, 1.6), (10.0, 8.0), (5184.0, 3110.0), (10.0, 5.0))
    kw = dict(theta=(0.0, 1.2), joints="free", n_modes=4, elements_per_link=20)
    w_inf = fe_frequencies(*args, **kw)
    Fs = (1e5, 1e6, 1e7, 1e8)
    rel = {F: np.max(np.abs(fe_frequencies(*args, axial_factor=F, **kw) / w_inf - 1)) for F in Fs}
    assert rel[1e7] < 1e-5  # the brief's EA = 1e7 EI/l^2: ~5e-6 on the 4th, ~1e-7 on the 1st
    for a, b in zip(Fs[:-1], Fs[1:]):
        assert 9.0 < rel[a] / rel[b] < 11.0, rel  # ~ 1/F, no round-off floor up to F = 1e8
    assert np.all(np.diff(fe_frequencies(*args, axial_factor=1e5, **kw) - w_inf) < 0)  # stiffer -> higher


@pytest.mark.parametrize("joints", ["free", "locked"])
def test_fe_rigid_modes_and_invariance(joints):
    n = 3
    th = np.array([0.3, 1.2, -0.8])
    kw = dict(joints=joints, elements_per_link=16)  # exact invariances: a coarse mesh will do
    lam = fe_eigenvalues(**ARM3, theta=th, count=n + 1, **kw)
    n_rigid = n if joints == "free" else 0
    assert np.all(np.abs(lam[:n_rigid]) < 1e-12 * lam[n_rigid])
    assert lam[n_rigid] > 1.0
    w = fe_frequencies(**ARM3, theta=th, n_modes=8, **kw)
    # rigid rotation of the whole arm about joint 1 changes nothing
    w_rot = fe_frequencies(**ARM3, theta=th + [1.9, 0.0, 0.0], n_modes=8, **kw)
    assert np.allclose(w, w_rot, rtol=1e-12)
    # mirror image (all angles negated) has the same spectrum
    w_mir = fe_frequencies(**ARM3, theta=-th, n_modes=8, **kw)
    assert np.allclose(w, w_mir, rtol=1e-12)
    # and the configuration matters for free joints (coupling through the hinges)
    w0 = fe_frequencies(**ARM3, theta=np.zeros(3), n_modes=8, **kw)
    assert np.max(np.abs(w0 / w - 1)) > 1e-3


def test_fe_welded_straight_chain_is_one_beam():
    w2 = fe_frequencies((0.5, 0.5), (1.0, 1.0), (1.0, 1.0), theta=(0.2, 0.0), joints="locked",
                        elements_per_link=20, n_modes=3)
    w1 = fe_frequencies((1.0,), (1.0,), (1.0,), theta=(0.2,), joints="locked", elements_per_link=40, n_modes=3)
    assert np.allclose(w2, w1, rtol=1e-9)
    # tip inertia of link 1 and hub inertia of link 2 sit on the same welded DOF
    a = fe_frequencies((0.5, 0.5), (1, 1), (1, 1), (0.1, 0.0), (0.01, 0.0), (0.0, 0.02), theta=(0, 0.5),
                       joints="locked", n_modes=4)
    b = fe_frequencies((0.5, 0.5), (1, 1), (1, 1), (0.1, 0.0), (0.03, 0.0), (0.0, 0.0), theta=(0, 0.5),
                       joints="locked", n_modes=4)
    assert np.allclose(a, b, rtol=1e-10)


# --------------------------------------------------------------------------- #
# Part 2: flexarm (assumed modes, Rayleigh-Ritz) vs the FE reference
# --------------------------------------------------------------------------- #
MAX_MODES = 5
FE_ELEMENTS = 40

# Measured relative error of the first two frequencies at m = 5 (max over both
# configurations), see docs/validation_fe.md, and the asserted tolerance:
#   free,   payload: liu2018 5.0e-06, arm3 2.9e-06  -> 2e-5
#   free,   carried: liu2018 1.8e-05, arm3 2.2e-06  -> 5e-5
#   locked, carried: liu2018 2.7e-06, arm3 3.9e-07  -> 1e-5
#   locked, payload: arm3 5.3e-05                   -> 1e-4
#   locked, payload: liu2018 4.0e-03 (w1), 3.0e-02 (w2): slow ~1/m convergence,
#     because with J_1 = 0 every "payload" mode of link 1 has w_1''(l_1) = 0
#     while the welded link 2 loads link 1's tip with a bending moment (a
#     natural boundary condition the Ritz basis gets wrong for every m).  With
#     J_1 > 0 (arm3) the modes' tip moments differ from mode to mode and the
#     convergence is fast again.
TOL_M5 = {
    ("free", "payload"): (2e-5, 2e-5),
    ("free", "carried"): (5e-5, 5e-5),
    ("locked", "carried"): (1e-5, 1e-5),
    ("locked", "payload"): (1e-4, 1e-4),
}
TOL_M5_LIU_LOCKED_PAYLOAD = (5e-3, 3.5e-2)


@functools.lru_cache(maxsize=None)
def _fe(name, theta, joints):
    n_modes = len(theta) * MAX_MODES
    return fe_frequencies_with_error(**ARMS[name], theta=theta, joints=joints, elements_per_link=FE_ELEMENTS,
                                     n_modes=n_modes)


@functools.lru_cache(maxsize=None)
def _am(name, theta, joints, boundary):
    """flexarm's elastic frequencies for m = 1..MAX_MODES."""
    return [elastic_frequencies(flexarm_arm(name, m, boundary), theta, joints) for m in range(1, MAX_MODES + 1)]


def test_liu2018_case_parameters():
    """flexarm.cases.liu2018 is the arm the FE model is built for."""
    arm = flexarm_arm("liu2018", 2, "payload")
    got = dict(
        lengths=tuple(k.length for k in arm.links),
        densities=tuple(k.density for k in arm.links),
        rigidities=tuple(k.rigidity for k in arm.links),
        tip_masses=tuple(k.tip_mass for k in arm.links),
        tip_inertias=tuple(k.tip_inertia for k in arm.links),
        hub_inertias=tuple(arm.hub_inertia),
    )
    assert got == {k: tuple(float(x) for x in v) for k, v in LIU2018.items()}


CASES = [
    (name, theta, joints, boundary)
    for name in ARMS
    for theta in CONFIGS[name]
    for joints in ("free", "locked")
    for boundary in ("payload", "carried")
]


@pytest.mark.parametrize("name,theta,joints,boundary", CASES)
def test_assumed_modes_vs_fe(name, theta, joints, boundary):
    n = len(theta)
    w_fe, fe_err = _fe(name, theta, joints)
    am = _am(name, theta, joints, boundary)
    for m, w in enumerate(am, start=1):
        assert w.size == n * m  # sum(m_i) flexible frequencies
        # (3) Rayleigh-Ritz upper bound, every frequency, every m
        assert np.all(w >= w_fe[: w.size] - fe_err[: w.size]), (m, w - w_fe[: w.size])
    # (2) nested Ritz spaces (modes 1..m are a subset of modes 1..m+1): every
    # frequency, in particular the first one's error, is non-increasing in m
    for w_lo, w_hi in zip(am[:-1], am[1:]):
        k = w_lo.size
        assert np.all(w_hi[:k] <= w_lo[:k] * (1 + 1e-10)), (w_lo, w_hi[:k])
    err1 = [w[0] - w_fe[0] for w in am]
    assert all(b <= a + 1e-10 * w_fe[0] for a, b in zip(err1[:-1], err1[1:])), err1
    # (1) m = 5 agreement of the first two frequencies
    rel = (am[-1][:2] - w_fe[:2]) / w_fe[:2]
    if (name, joints, boundary) == ("liu2018", "locked", "payload"):
        tol = TOL_M5_LIU_LOCKED_PAYLOAD
    else:
        tol = TOL_M5[(joints, boundary)]
    assert np.all(rel <= tol), rel
    # convergence: the m = 5 error is much smaller than the m = 1 error
    assert rel[0] < 0.2 * (am[0][0] - w_fe[0]) / w_fe[0]


def test_assumed_modes_per_link_mode_counts_bounded_by_fe():
    """Unequal mode counts per link are Ritz approximations too."""
    import flexarm

    theta = (0.3, 1.2, -0.8)
    w_fe, fe_err = _fe("arm3", theta, "free")
    arm = flexarm_arm("arm3", 5, "payload").replace(modes=(4, 2, 3))
    assert isinstance(arm, flexarm.FlexibleArm)
    w = elastic_frequencies(arm, theta, "free")
    assert w.size == 9
    assert np.all(w >= w_fe[:9] - fe_err[:9])
    w5 = _am("arm3", theta, "free", "payload")[-1]
    w2 = _am("arm3", theta, "free", "payload")[1]
    assert np.all(w[: w2.size] <= w2 * (1 + 1e-10))  # (2,2,2) subset of (4,2,3)
    assert np.all(w5[:9] <= w * (1 + 1e-10))  # (4,2,3) subset of (5,5,5)


def test_liu2018_locked_payload_slow_convergence_explained():
    """liu2018 locked/"payload": error ~ c/m because J_1 = 0 forces w_1''(l_1) = 0.

    Giving link 1 a tip rotary inertia removes that constraint from the basis
    and the convergence becomes fast (see docs/validation_fe.md).
    """
    import flexarm

    theta = (0.0, 0.0)
    w_fe, _ = _fe("liu2018", theta, "locked")
    am = _am("liu2018", theta, "locked", "payload")
    m_err = [m * (w[0] / w_fe[0] - 1) for m, w in enumerate(am, start=1)]
    assert np.ptp(m_err[2:]) < 0.1 * np.mean(m_err[2:]), m_err  # m * err ~ const for m = 3..5

    p = dict(LIU2018, tip_inertias=(0.1, 0.0))
    w_fe_j = fe_frequencies(**p, theta=theta, joints="locked", n_modes=1)
    links = [flexarm.Link(length=2.0, density=10.0, rigidity=5184.0, tip_mass=10.0, tip_inertia=0.1),
             flexarm.Link(length=1.6, density=8.0, rigidity=3110.0, tip_mass=5.0)]
    arm = flexarm.FlexibleArm(links=links, modes=5, mode_boundary="payload")
    rel = elastic_frequencies(arm, theta, "locked")[0] / w_fe_j[0] - 1
    assert 0.0 <= rel < 5e-4


# --------------------------------------------------------------------------- #
# geared joint drives (rotor_inertia, gear_ratio)
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("rotor, gear", [(0.0, 1.0), (1e-3, 10.0), (1e-3, 30.0), (1e-3, 100.0)])
def test_single_link_with_rotor_is_a_hinged_beam_with_hub_inertia(rotor, gear):
    """One link, rotor on the ground: the hinge carries J_m N^2 (exact determinant); J_m = 0 is pinned."""
    import flexarm

    m, J = 0.7 * RHO1 * L1, 0.05 * RHO1 * L1**3
    arm = flexarm.FlexibleArm([flexarm.Link(length=L1, density=RHO1, rigidity=EI1, tip_mass=m, tip_inertia=J)],
                              modes=8, rotor_inertia=[rotor], gear_ratio=[gear])
    jh = rotor * gear**2 / (RHO1 * L1**3)
    exact = _omega(_exact_single_beam("hinge", mu=0.7, j=0.05, jh=jh, count=3), L1, RHO1, EI1)
    rel = arm.natural_frequencies([0.3], "free")[:3] / exact - 1
    # Ritz: from above; measured 1e-5 (pinned, 3rd frequency) down to 1e-10 (J_m N^2 = 10)
    assert np.all(rel > -1e-12) and np.all(rel < 2e-5), rel
    # joints locked: the clamped-mass modes are exact
    clamped = _omega(_exact_single_beam("clamped", mu=0.7, j=0.05, count=3), L1, RHO1, EI1)
    np.testing.assert_allclose(arm.natural_frequencies([0.3], "locked")[:3], clamped, rtol=1e-11)


def test_single_link_with_rotor_tends_to_the_clamped_hub_as_the_ratio_grows():
    import flexarm

    m = 0.7 * RHO1 * L1
    clamped = _omega(_exact_single_beam("clamped", mu=0.7, count=2), L1, RHO1, EI1)
    pinned = _omega(_exact_single_beam("hinge", mu=0.7, count=2), L1, RHO1, EI1)
    rel = []
    for gear in (1e3, 1e4, 1e5):
        arm = flexarm.FlexibleArm([flexarm.Link(length=L1, density=RHO1, rigidity=EI1, tip_mass=m)], modes=5,
                                  rotor_inertia=[1e-3], gear_ratio=[gear])
        w = arm.natural_frequencies([0.0], "free")[:2]
        assert np.all(w > clamped * (1 - 1e-12)) and np.all(w < pinned)  # hub inertia lowers the hinged beam to clamped
        rel.append(w / clamped - 1)
    rel = np.array(rel)
    # the hub's share of the kinetic energy falls like 1/(J_m N^2): 100-fold per decade of N
    np.testing.assert_allclose(rel[0] / rel[1], 100.0, rtol=5e-3)
    np.testing.assert_allclose(rel[1] / rel[2], 100.0, rtol=5e-4)
    assert rel[2].max() < 1e-6


GEARED = dict(LIU2018, rotor_inertias=(1e-3, 2e-3), gear_ratios=(60.0, -40.0))


@pytest.mark.parametrize("theta", [(0.0, 0.0), (0.0, 1.2)])
@pytest.mark.parametrize("joints", ["free", "locked"])
def test_assumed_modes_with_rotors_vs_fe(theta, joints):
    """Two links, rotor of joint 2 on link 1's tip: the FE model carries the rotor in its own (absolute nodal
    rotation) coordinates.  Measured at m = 5, "carried": <= 7e-5 relative on the first four frequencies; the
    rotors move them by up to a factor 2 (free joints)."""
    import flexarm

    w_fe, err = fe_frequencies_with_error(**GEARED, theta=theta, joints=joints, elements_per_link=FE_ELEMENTS,
                                          n_modes=10)
    w_bare = fe_frequencies(**LIU2018, theta=theta, joints=joints, elements_per_link=FE_ELEMENTS, n_modes=4)
    for boundary in ("payload", "carried"):
        for m in (2, 5):
            arm = flexarm.cases.liu2018(modes=m, mode_boundary=boundary).replace(
                rotor_inertia=GEARED["rotor_inertias"], gear_ratio=GEARED["gear_ratios"])
            w = elastic_frequencies(arm, theta, joints)
            assert np.all(w >= w_fe[: w.size] - err[: w.size])  # Rayleigh-Ritz upper bound
    rel = w[:4] / w_fe[:4] - 1  # carried, m = 5
    assert np.all(rel < 2e-4), rel
    if joints == "free":
        assert np.max(np.abs(w_bare / w_fe[:4] - 1)) > 0.4
@pytest.mark.parametrize("name,theta", [(name, theta) for name in ARMS for theta in CONFIGS[name]])
def test_servo_basis_converges_for_free_and_locked_joints(name, theta):
    """mode_boundary="servo" (payload shapes + tip-moment shape): Ritz bound, nested, fast for both joint states.

    The payload shapes of liu2018 converge like 1/m with locked joints (test above);
    the tip-moment shape lets the basis carry the moment a welded joint puts on
    the link's tip, so at m = 5 both joint states agree with FE within 2e-5 on the
    first two frequencies (measured <= 1.1e-5; payload locked: 4e-3 / 2.5e-2).
    """
    for joints in ("free", "locked"):
        w_fe, fe_err = _fe(name, theta, joints)
        am = [elastic_frequencies(flexarm_arm(name, m, "servo"), theta, joints) for m in range(2, MAX_MODES + 1)]
        for w in am:
            assert np.all(w >= w_fe[: w.size] - fe_err[: w.size])  # Ritz upper bound
        for w_lo, w_hi in zip(am[:-1], am[1:]):  # payload 1..m-1 + tip shape is inside payload 1..m + tip shape
            assert np.all(w_hi[: w_lo.size] <= w_lo * (1 + 1e-10))
        rel = (am[-1][:2] - w_fe[:2]) / w_fe[:2]
        assert np.all(rel <= 2e-5), (joints, rel)
    if name == "liu2018":
        payload = _am(name, theta, "locked", "payload")[-1]
        w_fe, _ = _fe(name, theta, "locked")
        assert payload[0] / w_fe[0] - 1 > 100 * (am[-1][0] / w_fe[0] - 1)
