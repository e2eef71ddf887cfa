"""Compiled kernels vs. the plain Python/NumPy references (to 1e-12)."""

import numpy as np
import pytest

from flexarm.control import (CascadedTD, LinearESO, TrackingDifferentiator,
                             fal, fhan)
from flexarm.control import _kernels as K
from flexarm.control import _reference as R

TOL = 1e-12


def _close(a, b, tol=TOL):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return np.all(np.abs(a - b) <= tol * np.maximum(1.0, np.abs(b)))


def _fhan_branch(e, v, r, h0):
    d = r * h0
    y = e + h0 * v
    if abs(y) > h0 * d:
        a = v + 0.5 * (np.sqrt(d * d + 8 * r * abs(y)) - d) * np.sign(y)
        outer = True
    else:
        a = v + y / h0
        outer = False
    return outer, abs(a) > d


@pytest.mark.parametrize("r, h0", [(1.0, 1.0), (3000.0, 0.04), (1500.0, 0.03),
                                   (40.0, 0.001)])
def test_fhan_kernel_equals_reference_all_branches(r, h0):
    rng = np.random.default_rng(10)
    d0 = r * h0 * h0
    e = rng.normal(scale=2 * d0, size=2000)
    v = rng.normal(scale=r * h0, size=2000)
    branches = set()
    for a, b in zip(e, v):
        assert _close(K.fhan_k(a, b, r, h0), R.fhan_ref(a, b, r, h0))
        branches.add(_fhan_branch(a, b, r, h0))
    assert len(branches) == 4                 # every branch was exercised
    assert _close(fhan(e, v, r, h0), [R.fhan_ref(a, b, r, h0)
                                      for a, b in zip(e, v)])
    for a in (0.0, d0, -d0):                  # exact boundaries and zero
        assert _close(K.fhan_k(a, 0.0, r, h0), R.fhan_ref(a, 0.0, r, h0))


@pytest.mark.parametrize("alpha, delta", [(0.3, 0.2), (0.5, 0.7), (1.0, 0.5),
                                          (0.0, 0.1)])
def test_fal_kernel_equals_reference(alpha, delta):
    x = np.r_[np.linspace(-3, 3, 1001), delta, -delta, 0.0]
    ref = [R.fal_ref(v, alpha, delta) for v in x]
    assert _close([K.fal_k(v, alpha, delta) for v in x], ref)
    assert _close(fal(x, alpha, delta), ref)


def test_td_step_kernel_equals_reference():
    rng = np.random.default_rng(11)
    state = np.array([0.3, -1.0])
    x1, x2 = state
    for _ in range(500):
        u = rng.normal()
        K.td_step_k(state, u, 300.0, 0.02, 1e-3)
        x1, x2 = R.td_step_ref(x1, x2, u, 300.0, 0.02, 1e-3)
        assert _close(state, [x1, x2])


def test_td_run_equals_reference():
    rng = np.random.default_rng(12)
    sig = np.cumsum(rng.normal(scale=0.05, size=3000))
    y1, y2 = TrackingDifferentiator(r=3000.0, h0=0.04, dt=5e-4).run(
        sig, x0=[0.1, 0.2])
    r1, r2 = R.td_run_ref(sig, 0.1, 0.2, 3000.0, 0.04, 5e-4)
    assert _close(y1, r1) and _close(y2, r2)
    c = CascadedTD(r1=3000.0, h10=0.04, r2=1500.0, h20=0.03, dt=5e-4)
    a, b, acc = c.run(sig)
    s1, s2 = R.td_run_ref(sig, sig[0], 0.0, 3000.0, 0.04, 5e-4)
    _, s3 = R.td_run_ref(s2, s2[0], 0.0, 1500.0, 0.03, 5e-4)
    assert _close(a, s1) and _close(b, s2) and _close(acc, s3)


@pytest.mark.parametrize("m", [1, 2, 3])
def test_zoh_gain_equals_reference_pole_matching(m):
    """Ackermann (python-control, scaled dual) vs. an independent linear
    solve for the characteristic-polynomial coefficients."""
    for dt in (1e-4, 5e-4, 1e-2):
        eso = LinearESO(omega0=20.0, dt=dt, extended_states=m)
        Phi, _, Lc = eso.discrete()
        ref = R.current_observer_gain_ref(Phi, 20.0, dt)
        assert np.allclose(Lc, ref, rtol=1e-9, atol=0)


@pytest.mark.parametrize("m", [1, 2])
def test_eso_step_kernels_equal_reference(m):
    rng = np.random.default_rng(13)
    n = 2 + m
    work = np.empty(n)
    z = LinearESO(omega0=20.0, dt=1e-3, extended_states=m, b0=1.3)
    Phi, Gamma, Lc = z.discrete()
    beta, b0, h = LinearESO(omega0=20.0, dt=1e-3, extended_states=m, b0=1.3,
                            discretization="euler").discrete()
    xz = rng.normal(size=n)
    xe = xz.copy()
    rz, re = xz.copy(), xz.copy()
    for _ in range(300):
        y, u = rng.normal(size=2)
        K.eso_step_zoh_k(xz, y, u, Phi, Gamma, Lc, work)
        rz = R.eso_step_zoh_ref(rz, y, u, Phi, Gamma, Lc)
        K.eso_step_euler_k(xe, y, u, beta, b0, h, work)
        re = R.eso_step_euler_ref(re, y, u, beta, b0, h)
        assert _close(xz, rz) and _close(xe, re)


@pytest.mark.parametrize("scheme", ["zoh", "euler"])
def test_eso_run_equals_reference(scheme):
    rng = np.random.default_rng(14)
    y = np.cumsum(rng.normal(scale=1e-3, size=800))
    u = rng.normal(size=800)
    eso = LinearESO(omega0=20.0, dt=5e-4, b0=2.0, discretization=scheme)
    x0 = np.array([0.0, 0.1, -0.2])
    got = eso.run(y, u, x0=x0)
    want = R.eso_run_ref(scheme, y, u, x0, *eso.discrete())
    assert got.shape == (800, 3)
    assert _close(got, want)
    # the step_kernel property is the kernel used by run()
    xhat = x0.copy()
    work = np.empty(3)
    params = eso.discrete()
    for k in range(1, 800):
        yk = y[k] if scheme == "zoh" else y[k - 1]
        eso.step_kernel(xhat, yk, u[k - 1], *params, work)
    assert _close(xhat, got[-1])


def test_virtual_control_kernel_equals_reference():
    rng = np.random.default_rng(15)
    for _ in range(500):
        th, dth, ddth, x1, x2, x3 = rng.normal(scale=0.5, size=6)
        kp, kd = rng.uniform(0.5, 10, size=2)
        ap, ad = rng.uniform(0.1, 1.0, size=2)
        dp, dd = rng.uniform(0.05, 1.0, size=2)
        for kind in (0, 1):
            got = K.virtual_control_k(kind, th, dth, ddth, x1, x2, x3, kp, kd,
                                      ap, dp, ad, dd)
            want = R.virtual_control_ref(kind, th, dth, ddth, x1, x2, x3, kp,
                                         kd, ap, dp, ad, dd)
            assert _close(got, want)


def test_step_kernels_do_not_allocate_or_rebind():
    """In-place contract: the same arrays are updated, nothing returned."""
    state = np.array([0.0, 0.0])
    addr = state.ctypes.data
    assert K.td_step_k(state, 1.0, 3000.0, 0.04, 5e-4) is None
    assert state.ctypes.data == addr and state[1] != 0.0
    eso = LinearESO(omega0=20.0, dt=5e-4)
    xhat = np.zeros(3)
    work = np.empty(3)
    assert K.eso_step_zoh_k(xhat, 1.0, 0.0, *eso.discrete(), work) is None
    assert xhat[0] != 0.0


def test_mass_decoupling_kernels_equal_their_definition():
    # the paper's decoupling tau_s = M_thetatheta,s v (section 3.1) and its inverse, compiled and plain Python,
    # on the full rigid-joint block of a real arm's mass matrix (off-diagonal coupling included)
    import flexarm
    from flexarm.control import parts
    from flexarm.simulation._reference import new_bus

    arm = flexarm.cases.liu2018()
    n = arm.n_joints
    bus = new_bus(n, arm.n_modes)
    rng = np.random.default_rng(21)
    for _ in range(5):
        bus.M[:] = arm.mass_matrix(arm.configuration(rng.uniform(-3, 3, size=n)))
        bus.v[:] = rng.normal(size=n)
        Mtt = bus.M[:n, :n]
        assert abs(Mtt[0, 1]) > 1e-3 * Mtt[0, 0]  # a coupled configuration
        for step, inverse in ((K.mass_decoupling_step_k, K.mass_decoupling_inverse_k),
                              (parts._mass_decoupling_py, parts._mass_decoupling_inverse_py)):
            bus.tau_s[:] = np.nan
            assert step(0, 0.0, bus, np.zeros((n, n)))
            np.testing.assert_allclose(bus.tau_s, Mtt @ bus.v, rtol=1e-13, atol=1e-13 * np.abs(Mtt).max())
            back = bus.tau_s.copy()
            assert inverse(0, 0.0, bus, back, np.zeros((n, n)))
            np.testing.assert_allclose(back, bus.v, rtol=1e-10, atol=1e-12)
