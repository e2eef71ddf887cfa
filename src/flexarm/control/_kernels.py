"""[control] Compiled (numba) kernels for the slow-subsystem ADRC blocks.

These are the per-sample building blocks that the compiled closed-loop
simulator calls at every control sample, plus thin array loops used by the
public Python classes.  Conventions:

* every kernel is ``@numba.njit(cache=True)``;
* arguments are scalars or float64 NumPy arrays; state arrays are updated
  **in place** and scratch space is passed in (``work``), so the per-step
  kernels perform no heap allocation;
* no validation is done here -- the public wrappers validate their inputs.

Equation numbers refer to Liu, Liu & Meng, "Active Disturbance Rejection
Control for a Multiple-Flexible-Link Manipulator", J. Harbin Inst. Technol.
25(1):18-28, 2018, section 3.1.

The plain Python/NumPy versions of exactly the same maths live in
:mod:`flexarm.control._reference` and are used by the test-suite.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..model._kernels import cholesky_solve_k, quasi_static_deflection_k

__all__ = [
    "sign_k",
    "fhan_k",
    "fal_k",
    "td_step_k",
    "eso_step_zoh_k",
    "eso_step_euler_k",
    "virtual_control_k",
    "fhan_array_k",
    "fal_array_k",
    "td_run_k",
    "eso_run_zoh_k",
    "eso_run_euler_k",
    # controller parts (flexarm.control.contract): step(k, t, bus, *arrays) -> bool
    "copy_reference_step_k",
    "pass_through_step_k",
    "noop_inverse_k",
    "zero_fast_step_k",
    "td_prefilter_step_k",
    "eso_estimator_step_k",
    "deflection_rate_td_step_k",
    "adrc_feedback_step_k",
    "joint_pd_step_k",
    "mass_decoupling_step_k",
    "mass_decoupling_inverse_k",
    "lqr_fast_step_k",
]


@numba.njit(cache=True)
def sign_k(x):
    """Signum with ``sign(0) == 0`` (same convention as :func:`numpy.sign`)."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@numba.njit(cache=True)
def fhan_k(x1_minus_u, x2, r, h0):
    """Scalar ``f_fh(x1 - u, x2, r, h0)`` of the discrete TD (section 3.1).

    ``d = r h0``, ``d0 = h0 d``, ``y = (x1 - u) + h0 x2``,
    ``a0 = sqrt(d^2 + 8 r |y|)``;
    ``a = x2 + 0.5 (a0 - d) sign(y)`` if ``|y| > d0`` else ``x2 + y / h0``;
    ``f_fh = -r sign(a)`` if ``|a| > d`` else ``-r a / d``.
    """
    d = r * h0
    d0 = h0 * d
    y = x1_minus_u + h0 * x2
    a0 = math.sqrt(d * d + 8.0 * r * abs(y))
    if abs(y) > d0:
        a = x2 + 0.5 * (a0 - d) * sign_k(y)
    else:
        a = x2 + y / h0
    if abs(a) > d:
        return -r * sign_k(a)
    return -r * a / d


@numba.njit(cache=True)
def fal_k(x, alpha, delta):
    """Scalar ``f_fal(x, alpha, delta)`` (section 3.1, NPD feedback).

    ``|x|^alpha sign(x)`` for ``|x| > delta``, ``x / delta^(1 - alpha)``
    otherwise.
    """
    if abs(x) > delta:
        return abs(x) ** alpha * sign_k(x)
    return x / delta ** (1.0 - alpha)


@numba.njit(cache=True)
def td_step_k(state, u, r, h0, h):
    """One step of the paper's discrete TD, in place on ``state`` (length 2).

    ``x1(k+1) = x1(k) + h x2(k)``;
    ``x2(k+1) = x2(k) + h f_fh(x1(k) - u(k), x2(k), r, h0)``
    -- both updates use the old state.
    """
    x1 = state[0]
    x2 = state[1]
    state[0] = x1 + h * x2
    state[1] = x2 + h * fhan_k(x1 - u, x2, r, h0)


@numba.njit(cache=True)
def eso_step_zoh_k(xhat, y, u_prev, Phi, Gamma, Lc, work):
    """One step of the ZOH "current" linear ESO, in place on ``xhat``.

    Predict ``xbar = Phi xhat_{k-1} + Gamma u_{k-1}``, then correct with the
    measurement taken at the *current* sample,
    ``xhat_k = xbar + Lc (y_k - xbar_1)``.  ``work`` is (n,) scratch.
    """
    n = xhat.shape[0]
    for i in range(n):
        acc = Gamma[i] * u_prev
        for j in range(n):
            acc += Phi[i, j] * xhat[j]
        work[i] = acc
    innov = y - work[0]
    for i in range(n):
        xhat[i] = work[i] + Lc[i] * innov


@numba.njit(cache=True)
def eso_step_euler_k(xhat, y_prev, u_prev, beta, b0, h, work):
    """One forward-Euler step of the continuous linear ESO, in place.

    ``xhat_k = xhat_{k-1} + h (A xhat_{k-1} + B u_{k-1}
    + beta (y_{k-1} - xhat_{1,k-1}))`` with ``A`` the integrator chain and
    ``B = b0 e_2``.  ``work`` is (n,) scratch.
    """
    n = xhat.shape[0]
    e = y_prev - xhat[0]
    for i in range(n - 1):
        work[i] = xhat[i + 1] + beta[i] * e
    work[n - 1] = beta[n - 1] * e
    work[1] += b0 * u_prev
    for i in range(n):
        xhat[i] = xhat[i] + h * work[i]


@numba.njit(cache=True)
def virtual_control_k(kind, th_d, dth_d, ddth_d, x1, x2, x3, kp, kd,
                      alpha_p, delta_p, alpha_d, delta_d):
    """Virtual control ``u_i`` of one joint (Eqs. 12-13 and the NPD law).

    ``kind == 0`` (PD): ``(ddth_d - x3) + kd (dth_d - x2) + kp (th_d - x1)``.
    ``kind == 1`` (NPD): ``ddth_d - x3 + kp fal(e_p, alpha_p, delta_p)
    + kd fal(e_d, alpha_d, delta_d)``.  The ``alpha``/``delta`` arguments are
    ignored for ``kind == 0``.
    """
    ep = th_d - x1
    ed = dth_d - x2
    if kind == 0:
        return (ddth_d - x3) + kd * ed + kp * ep
    if kind == 1:
        return (ddth_d - x3) + kp * fal_k(ep, alpha_p, delta_p) + kd * fal_k(
            ed, alpha_d, delta_d)
    raise ValueError("virtual_control_k: kind must be 0 (PD) or 1 (NPD)")


# --------------------------------------------------------------------------
# array loops used by the public wrappers (not needed by the simulator)
# --------------------------------------------------------------------------


@numba.njit(cache=True)
def fhan_array_k(x1_minus_u, x2, r, h0, out):
    """Element-wise :func:`fhan_k` over 1-D float64 arrays into ``out``."""
    for i in range(out.shape[0]):
        out[i] = fhan_k(x1_minus_u[i], x2[i], r, h0)


@numba.njit(cache=True)
def fal_array_k(x, alpha, delta, out):
    """Element-wise :func:`fal_k` over a 1-D float64 array into ``out``."""
    for i in range(out.shape[0]):
        out[i] = fal_k(x[i], alpha, delta)


@numba.njit(cache=True)
def td_run_k(signal, state, r, h0, h, out1, out2):
    """Run the TD over ``signal``; ``out*[k]`` is the state after input k.

    ``state`` (length 2) holds the initial state on entry and the final state
    on exit.
    """
    for k in range(signal.shape[0]):
        td_step_k(state, signal[k], r, h0, h)
        out1[k] = state[0]
        out2[k] = state[1]


@numba.njit(cache=True)
def eso_run_zoh_k(y, u, xhat, Phi, Gamma, Lc, work, out):
    """ZOH ESO over a record: ``out[0] = xhat`` (initial), then
    ``out[k] = step(out[k-1], y[k], u[k-1])`` for ``k >= 1``."""
    n = xhat.shape[0]
    for i in range(n):
        out[0, i] = xhat[i]
    for k in range(1, y.shape[0]):
        eso_step_zoh_k(xhat, y[k], u[k - 1], Phi, Gamma, Lc, work)
        for i in range(n):
            out[k, i] = xhat[i]


@numba.njit(cache=True)
def eso_run_euler_k(y, u, xhat, beta, b0, h, work, out):
    """Euler ESO over a record: ``out[0] = xhat`` (initial), then
    ``out[k] = step(out[k-1], y[k-1], u[k-1])`` for ``k >= 1``."""
    n = xhat.shape[0]
    for i in range(n):
        out[0, i] = xhat[i]
    for k in range(1, y.shape[0]):
        eso_step_euler_k(xhat, y[k - 1], u[k - 1], beta, b0, h, work)
        for i in range(n):
            out[k, i] = xhat[i]


# --------------------------------------------------------------------------
# controller parts: the compiled steps of flexarm.control.parts
# (signature step(k, t, bus, *arrays) -> bool, see flexarm.control.contract)
# --------------------------------------------------------------------------


@numba.njit(cache=True)
def copy_reference_step_k(k, t, bus):
    """No prefilter: ``r = ref``."""
    ref = bus.ref
    r = bus.r
    for i in range(ref.shape[0]):
        r[i, 0] = ref[i, 0]
        r[i, 1] = ref[i, 1]
        r[i, 2] = ref[i, 2]
    return True


@numba.njit(cache=True)
def pass_through_step_k(k, t, bus):
    """No decoupling: ``tau_s = v``."""
    v = bus.v
    tau_s = bus.tau_s
    for i in range(v.shape[0]):
        tau_s[i] = v[i]
    return True


@numba.njit(cache=True)
def noop_inverse_k(k, t, bus, dtau):
    """Identity inverse (no decoupling): ``dtau`` unchanged."""
    return True


@numba.njit(cache=True)
def zero_fast_step_k(k, t, bus):
    """No fast law: ``tau_f = 0``."""
    tau_f = bus.tau_f
    for i in range(tau_f.shape[0]):
        tau_f[i] = 0.0
    return True


@numba.njit(cache=True)
def td_prefilter_step_k(k, t, bus, par, h, state):
    """Two TDs in series per joint on the reference (section 3.1).

    ``par`` (n, 4) = ``r1, h10, r2, h20``; ``h`` (1,) the step (control period);
    ``state`` (n, 4) = stage 1 ``(x1, x2)``, stage 2 ``(x1, x2)``.  Stage 1 tracks
    ``theta_d``, stage 2 tracks stage 1's rate; writes
    ``r = [x1_stage1, x2_stage1, x2_stage2]``.
    """
    ref = bus.ref
    r = bus.r
    hh = h[0]
    for i in range(ref.shape[0]):
        td_step_k(state[i, 0:2], ref[i, 0], par[i, 0], par[i, 1], hh)
        td_step_k(state[i, 2:4], state[i, 1], par[i, 2], par[i, 3], hh)
        r[i, 0] = state[i, 0]
        r[i, 1] = state[i, 1]
        r[i, 2] = state[i, 3]
    return True


@numba.njit(cache=True)
def eso_estimator_step_k(k, t, bus, Phi, Gamma, gain, b0, kind, h, state, y_prev, work):
    """Linear ESO per joint fed ``theta_m`` and ``u_prev``; writes ``xhat = state[:, 0:3]``.

    ``kind[0]`` 0: ZOH current observer (``Phi`` (n, ne, ne), ``Gamma``, ``gain`` (n, ne));
    1: forward Euler on the previous measurement ``y_prev`` (``gain`` = beta, ``b0`` (n,),
    ``h`` (1,) the step).  ``state`` (n, ne), ``work`` (ne,) scratch.
    """
    theta_m = bus.theta_m
    u_prev = bus.u_prev
    xhat = bus.xhat
    euler = kind[0] == 1
    hh = h[0]
    for i in range(theta_m.shape[0]):
        if euler:
            eso_step_euler_k(state[i], y_prev[i], u_prev[i], gain[i], b0[i], hh, work)
        else:
            eso_step_zoh_k(state[i], theta_m[i], u_prev[i], Phi[i], Gamma[i], gain[i], work)
        y_prev[i] = theta_m[i]
        xhat[i, 0] = state[i, 0]
        xhat[i, 1] = state[i, 1]
        xhat[i, 2] = state[i, 2]
    return True


@numba.njit(cache=True)
def deflection_rate_td_step_k(k, t, bus, par, state):
    """TD on each measured modal coordinate; writes ``dq_hat = x2``.

    ``par`` (3,) = ``r, h0, h``; ``state`` (nq, 2).
    """
    q_m = bus.q_m
    dq_hat = bus.dq_hat
    for j in range(q_m.shape[0]):
        td_step_k(state[j], q_m[j], par[0], par[1], par[2])
        dq_hat[j] = state[j, 1]
    return True


@numba.njit(cache=True)
def adrc_feedback_step_k(k, t, bus, gains, kind):
    """Eq. (12) with Eq. (13) (``kind[0] = 0``) or the NPD law (``kind[0] = 1``) on ``r`` and ``xhat``.

    ``gains`` (n, 6) = ``kp, kd, alpha_p, delta_p, alpha_d, delta_d``; writes ``v``.
    """
    r = bus.r
    xhat = bus.xhat
    v = bus.v
    kd_ = kind[0]
    for i in range(v.shape[0]):
        v[i] = virtual_control_k(kd_, r[i, 0], r[i, 1], r[i, 2], xhat[i, 0], xhat[i, 1], xhat[i, 2],
                                 gains[i, 0], gains[i, 1], gains[i, 2], gains[i, 3], gains[i, 4], gains[i, 5])
    return True


@numba.njit(cache=True)
def joint_pd_step_k(k, t, bus, gains):
    """Independent joint PD torque ``v_i = K_P,i (r_i0 - xhat_i0) + K_D,i (r_i1 - xhat_i1)``; ``gains`` (n, 2)."""
    r = bus.r
    xhat = bus.xhat
    v = bus.v
    for i in range(v.shape[0]):
        v[i] = gains[i, 0] * (r[i, 0] - xhat[i, 0]) + gains[i, 1] * (r[i, 1] - xhat[i, 1])
    return True


@numba.njit(cache=True)
def mass_decoupling_step_k(k, t, bus, L):
    """Decoupling law ``tau_s = M_thetatheta,s v`` (section 3.1) on the design model; ``L`` (n, n) scratch."""
    M = bus.M
    v = bus.v
    tau_s = bus.tau_s
    n = v.shape[0]
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += M[i, j] * v[j]
        tau_s[i] = s
    return True


@numba.njit(cache=True)
def mass_decoupling_inverse_k(k, t, bus, dtau, L):
    """``dtau <- M_thetatheta,s^-1 dtau`` (Cholesky); False if the design mass matrix is not positive definite."""
    n = dtau.shape[0]
    return cholesky_solve_k(bus.M[:n, :n], dtau, L, dtau)


@numba.njit(cache=True)
def lqr_fast_step_k(k, t, bus, K_table, K_work, par, flags, K_inv, L, acc, rhs_q, qs):
    """Fast LQR with the boundary-layer correction, Eq. (15), read as ``tau_f = -K_f [(q - q_s)/mu^2; dq/mu]``.

    ``K_table`` (G, n, 2 nq): one gain (``G = 1``) or a schedule over ``theta_2`` in
    ``[0, 2 pi)`` interpolated linearly and periodically at ``theta_m[1]`` into
    ``K_work``; ``par`` (1,) = ``mu``; ``flags`` (1,) = BLC on/off; ``K_inv`` (nq, nq)
    the inverse design stiffness.  ``q_s`` (Eq. 7 times mu^2) by
    :func:`flexarm.model._kernels.quasi_static_deflection_k`, the code of
    :func:`flexarm.model.timescale.quasi_static_deflection`.  ``L`` (n, n), ``acc`` (n,),
    ``rhs_q``, ``qs`` (nq,) scratch.  False if the design mass matrix is not positive definite.
    """
    theta_m = bus.theta_m
    q_m = bus.q_m
    dq = bus.dq_hat
    tau_f = bus.tau_f
    n = tau_f.shape[0]
    nqd = q_m.shape[0]
    mu = par[0]
    G = K_table.shape[0]
    if G == 1:
        Kf = K_table[0]
    else:
        Kf = K_work
        two_pi = 2.0 * np.pi
        pos = (theta_m[1] % two_pi) / two_pi * G
        fl = np.floor(pos)
        wgt = pos - fl
        g0 = int(fl) % G
        g1 = (g0 + 1) % G
        for i in range(n):
            for c in range(2 * nqd):
                Kf[i, c] = (1.0 - wgt) * K_table[g0, i, c] + wgt * K_table[g1, i, c]
    for j in range(nqd):
        qs[j] = 0.0
    if flags[0] == 1:
        if not quasi_static_deflection_k(bus.M, bus.H, bus.tau_s, K_inv, L, acc, rhs_q, qs):
            return False
    inv_mu2 = 1.0 / (mu * mu)
    inv_mu = 1.0 / mu
    for i in range(n):
        s = 0.0
        for j in range(nqd):
            s += Kf[i, j] * (q_m[j] - qs[j]) * inv_mu2 + Kf[i, nqd + j] * dq[j] * inv_mu
        tau_f[i] = -s
    return True
