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
