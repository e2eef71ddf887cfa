"""fal, PD gain design (Eq. 14), PD / NPD virtual control (Eqs. 12-13) and a
closed-loop disturbance-rejection check built from the kernels.

Paper: Liu, Liu & Meng (2018), section 3.1 and 4.1.
"""

import numpy as np
import pytest

from flexarm.control import (PAPER_NPD_PARAMETERS, LinearESO, fal,
                             pd_gains_from_poles, virtual_control_npd,
                             virtual_control_pd)
from flexarm.control import _kernels as K

# --------------------------------------------------------------------------
# fal
# --------------------------------------------------------------------------


@pytest.mark.parametrize("alpha, delta", [(0.3, 0.2), (0.5, 0.7), (0.2, 0.9),
                                          (0.0, 0.1), (0.9, 2.0)])
def test_fal_continuous_at_delta_both_sides(alpha, delta):
    lim = delta**alpha
    for s in (1.0, -1.0):
        at = fal(s * delta, alpha, delta)
        assert at == pytest.approx(s * lim, rel=1e-14)
        for eps in (1e-6, 1e-10):
            inside = fal(s * delta * (1 - eps), alpha, delta)
            outside = fal(s * delta * (1 + eps), alpha, delta)
            assert abs(inside - s * lim) < 10 * eps * lim
            assert abs(outside - s * lim) < 10 * eps * lim


def test_fal_branches_and_oddness():
    x = np.linspace(-3, 3, 601)
    alpha, delta = 0.3, 0.2
    f = fal(x, alpha, delta)
    assert np.allclose(fal(-x, alpha, delta), -f, rtol=0, atol=1e-15)
    outer = np.abs(x) > delta
    assert np.allclose(f[outer], np.abs(x[outer]) ** alpha * np.sign(x[outer]),
                       rtol=1e-15)
    assert np.allclose(f[~outer], x[~outer] / delta ** (1 - alpha), rtol=1e-15)
    # high gain near the origin (Remark 3.2): slope delta^(alpha-1) > 1
    assert fal(0.01, alpha, delta) / 0.01 == pytest.approx(delta ** (alpha - 1))
    assert delta ** (alpha - 1) > 1
    # monotone increasing
    assert np.all(np.diff(f) > 0)
    assert fal(0.0, alpha, delta) == 0.0


def test_fal_alpha_one_is_identity():
    x = np.array([-5.0, -0.3, -1e-9, 0.0, 0.05, 0.7, 12.0])
    for delta in (0.1, 1.0, 3.0):
        assert np.array_equal(fal(x, 1.0, delta), x)
        assert fal(0.7, 1, delta) == 0.7


def test_fal_shapes():
    assert isinstance(fal(0.5, 0.5, 0.2), float)
    x = np.ones((2, 3, 4))
    assert fal(x, 0.5, 0.2).shape == (2, 3, 4)
    assert fal([0.1, 2.0], 0.5, 0.2).shape == (2,)


# --------------------------------------------------------------------------
# PD gains and virtual control
# --------------------------------------------------------------------------


def test_pd_gains_from_poles_paper_values():
    kp, kd = pd_gains_from_poles(2.5)
    assert (kp, kd) == (6.25, 5.0)


@pytest.mark.parametrize("p1, p2", [(1.0, 4.0), (2.5, 2.5), (0.3, 11.0)])
def test_pd_gains_place_error_dynamics_poles(p1, p2):
    kp, kd = pd_gains_from_poles(p1, p2)
    # e'' + kd e' + kp e = 0  (Eq. 14) has roots -p1, -p2
    roots = np.sort(np.roots([1.0, kd, kp]).real)
    assert np.allclose(roots, np.sort([-p1, -p2]), rtol=1e-7)


def test_virtual_control_pd_formula():
    xhat = np.array([0.4, -0.2, 1.5])
    u = virtual_control_pd(1.0, 0.5, 2.0, xhat, kp=6.25, kd=5.0)
    # (2 - 1.5) + 5 (0.5 + 0.2) + 6.25 (1 - 0.4) = 0.5 + 3.5 + 3.75
    assert u == pytest.approx(7.75, rel=1e-15)
    # extra extended states are ignored
    u4 = virtual_control_pd(1.0, 0.5, 2.0, np.r_[xhat, 9.0], 6.25, 5.0)
    assert u4 == u


def test_virtual_control_pd_vectorised():
    rng = np.random.default_rng(1)
    th, dth, ddth = rng.normal(size=(3, 50))
    xhat = rng.normal(size=(50, 3))
    u = virtual_control_pd(th, dth, ddth, xhat, 6.25, 5.0)
    want = (ddth - xhat[:, 2]) + 5.0 * (dth - xhat[:, 1]) \
        + 6.25 * (th - xhat[:, 0])
    assert u.shape == (50,)
    assert np.allclose(u, want, rtol=1e-14)


def test_virtual_control_npd_formula():
    p = PAPER_NPD_PARAMETERS[1]
    xhat = np.array([0.4, -0.2, 1.5])
    ep, ed = 1.0 - 0.4, 0.5 + 0.2          # ep = 0.6 > 0.2: outer branch
    want = 2.0 - 1.5 + 6.25 * ep**0.3 + 5.0 * ed / 0.7 ** (1 - 0.5)
    u = virtual_control_npd(1.0, 0.5, 2.0, xhat, 6.25, 5.0, **p)
    assert u == pytest.approx(want, rel=1e-14)
    assert dict(p) == dict(alpha_p=0.3, delta_p=0.2, alpha_d=0.5,
                           delta_d=0.7)
    assert dict(PAPER_NPD_PARAMETERS[2]) == dict(alpha_p=0.2, delta_p=0.2,
                                                 alpha_d=0.4, delta_d=0.9)


def test_npd_with_alpha_one_equals_pd():
    rng = np.random.default_rng(2)
    th, dth, ddth = rng.normal(size=(3, 20))
    xhat = rng.normal(size=(20, 4))
    u_pd = virtual_control_pd(th, dth, ddth, xhat, 3.0, 4.0)
    u_npd = virtual_control_npd(th, dth, ddth, xhat, 3.0, 4.0, 1.0, 0.3,
                                1.0, 0.8)
    assert np.allclose(u_npd, u_pd, rtol=1e-14, atol=1e-14)


def _closed_loop(kind, compensate, T=4.0, dt=5e-4):
    """Plant x'' = f + u with an unknown constant f = -3, set-point 1 rad,
    paper TD (joint 1), ZOH ESO (omega0 = 20) and PD/NPD with poles -2.5,
    all through the compiled kernels (as the simulator uses them)."""
    f = -3.0
    kp, kd = pd_gains_from_poles(2.5)
    p = PAPER_NPD_PARAMETERS[1]
    eso = LinearESO(omega0=20.0, dt=dt)
    Phi, Gamma, Lc = eso.discrete()
    xhat = np.zeros(3)
    work = np.empty(3)
    td1 = np.zeros(2)
    td2 = np.zeros(2)
    x = np.zeros(2)
    u_prev = 0.0
    for _ in range(int(round(T / dt))):
        K.td_step_k(td1, 1.0, 3000.0, 0.04, dt)
        K.td_step_k(td2, td1[1], 1500.0, 0.03, dt)
        K.eso_step_zoh_k(xhat, x[0], u_prev, Phi, Gamma, Lc, work)
        x3 = xhat[2] if compensate else 0.0
        u = K.virtual_control_k(kind, td1[0], td1[1], td2[1], xhat[0],
                                xhat[1], x3, kp, kd, p["alpha_p"],
                                p["delta_p"], p["alpha_d"], p["delta_d"])
        acc = f + u                          # exact ZOH plant step
        x[0] += dt * x[1] + 0.5 * dt * dt * acc
        x[1] += dt * acc
        u_prev = u
    return x, xhat


@pytest.mark.parametrize("kind", [0, 1])
def test_adrc_rejects_constant_disturbance(kind):
    x, xhat = _closed_loop(kind, compensate=True)
    assert abs(x[0] - 1.0) < 1e-3
    assert abs(xhat[2] - (-3.0)) < 1e-3
    # without the ESO compensation the PD loop has offset f / kp = 0.48
    if kind == 0:
        x_pd, _ = _closed_loop(0, compensate=False)
        assert abs(x_pd[0] - 1.0) == pytest.approx(3.0 / 6.25, rel=1e-2)


# --------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------


@pytest.mark.parametrize("field, args", [
    ("alpha", (0.5, -0.1, 0.2)), ("alpha", (0.5, 1.5, 0.2)),
    ("alpha", (0.5, np.nan, 0.2)), ("delta", (0.5, 0.5, 0.0)),
    ("delta", (0.5, 0.5, -1.0)), ("delta", (0.5, 0.5, np.inf)),
    ("x", (np.nan, 0.5, 0.2)), ("x", ("abc", 0.5, 0.2)),
])
def test_fal_invalid(field, args):
    with pytest.raises(ValueError, match=field):
        fal(*args)


@pytest.mark.parametrize("field, args", [
    ("p1", (0.0,)), ("p1", (-2.5,)), ("p1", (np.nan,)), ("p2", (2.5, -1.0)),
])
def test_pd_gains_invalid(field, args):
    with pytest.raises(ValueError, match=field):
        pd_gains_from_poles(*args)


def test_virtual_control_invalid():
    xhat = np.zeros(3)
    with pytest.raises(ValueError, match="kp"):
        virtual_control_pd(0, 0, 0, xhat, 0.0, 1.0)
    with pytest.raises(ValueError, match="kd"):
        virtual_control_pd(0, 0, 0, xhat, 1.0, np.nan)
    with pytest.raises(ValueError, match="xhat"):
        virtual_control_pd(0, 0, 0, np.zeros(2), 1.0, 1.0)
    with pytest.raises(ValueError, match="theta_d"):
        virtual_control_pd(np.nan, 0, 0, xhat, 1.0, 1.0)
    for field in ("alpha_p", "delta_p", "alpha_d", "delta_d"):
        kw = dict(alpha_p=0.3, delta_p=0.2, alpha_d=0.5, delta_d=0.7)
        kw[field] = -1.0
        with pytest.raises(ValueError, match=field):
            virtual_control_npd(0, 0, 0, xhat, 1.0, 1.0, **kw)
    with pytest.raises(ValueError, match="kind"):
        K.virtual_control_k(2, 0., 0., 0., 0., 0., 0., 1., 1., .5, .2, .5, .2)
