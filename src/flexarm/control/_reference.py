"""[control] Plain Python / NumPy reference implementations of the ADRC kernels.

Every function here re-implements the mathematics of the corresponding
numba kernel in :mod:`flexarm.control._kernels`, written as directly from the
paper (Liu, Liu & Meng 2018, section 3.1) as possible and without sharing
code with the kernels.  They are slow and are used only by the test-suite
(kernel vs. reference to 1e-12).  Unlike the kernels, the step functions
return new values instead of updating arrays in place.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "fhan_ref",
    "fal_ref",
    "td_step_ref",
    "td_run_ref",
    "chain_matrices_ref",
    "zoh_matrices_ref",
    "current_observer_gain_ref",
    "eso_step_zoh_ref",
    "eso_step_euler_ref",
    "eso_run_ref",
    "virtual_control_ref",
    "charpoly_ref",
]


def _sgn(x: float) -> float:
    if x > 0:
        return 1.0
    if x < 0:
        return -1.0
    return 0.0


def fhan_ref(x1_minus_u: float, x2: float, r: float, h0: float) -> float:
    """The printed ``f_fh`` (section 3.1), scalar, plain Python."""
    d = r * h0
    d0 = h0 * d
    y = x1_minus_u + h0 * x2
    a0 = math.sqrt(d**2 + 8 * r * abs(y))
    a = x2 + 0.5 * (a0 - d) * _sgn(y) if abs(y) > d0 else x2 + y / h0
    return -(r * _sgn(a) if abs(a) > d else r * a / d)


def fal_ref(x: float, alpha: float, delta: float) -> float:
    """The printed ``f_fal`` (section 3.1), scalar, plain Python."""
    if abs(x) > delta:
        return abs(x) ** alpha * _sgn(x)
    return x / delta ** (1 - alpha)


def td_step_ref(x1: float, x2: float, u: float, r: float, h0: float,
                h: float) -> tuple[float, float]:
    """One discrete TD step; returns ``(x1(k+1), x2(k+1))``."""
    return x1 + h * x2, x2 + h * fhan_ref(x1 - u, x2, r, h0)


def td_run_ref(signal, x1: float, x2: float, r: float, h0: float, h: float):
    """TD over a record; element k is the state after processing input k."""
    y1, y2 = [], []
    for u in signal:
        x1, x2 = td_step_ref(x1, x2, float(u), r, h0, h)
        y1.append(x1)
        y2.append(x2)
    return np.array(y1), np.array(y2)


def chain_matrices_ref(n: int, b0: float):
    """``A`` (integrator chain), ``B = b0 e_2``, ``C = e_1`` of the extended
    plant (section 3.1)."""
    A = np.diag(np.ones(n - 1), 1)
    B = np.zeros(n)
    B[1] = b0
    C = np.zeros(n)
    C[0] = 1.0
    return A, B, C


def zoh_matrices_ref(n: int, b0: float, dt: float):
    """Closed-form ZOH of the chain: ``Phi_ij = dt^(j-i)/(j-i)!`` (j >= i),
    ``Gamma_i = b0 dt^(2-i)/(2-i)!`` for 0-based ``i <= 1``."""
    Phi = np.zeros((n, n))
    for i in range(n):
        for j in range(i, n):
            Phi[i, j] = dt ** (j - i) / math.factorial(j - i)
    Gamma = np.zeros(n)
    Gamma[0] = b0 * dt**2 / 2.0
    Gamma[1] = b0 * dt
    return Phi, Gamma


def charpoly_ref(M) -> np.ndarray:
    """Characteristic polynomial coefficients of ``M`` (highest power first)
    by the Faddeev-LeVerrier recursion (no eigenvalues involved)."""
    M = np.asarray(M, dtype=float)
    n = M.shape[0]
    coeffs = [1.0]
    Mk = np.zeros_like(M)
    c = 1.0
    for k in range(1, n + 1):
        Mk = M @ Mk + c * np.eye(n)
        c = -np.trace(M @ Mk) / k
        coeffs.append(c)
    return np.array(coeffs)


def current_observer_gain_ref(Phi, omega0: float, dt: float) -> np.ndarray:
    """Current-observer gain by matching characteristic polynomials.

    Eigenvalues of ``Phi - Lc C Phi`` are placed at ``z0 = exp(-omega0 dt)``.
    Posed in delta form, ``Phi - Lc C Phi = I + dt (Ad - K C Phi)`` with
    ``Ad = (Phi - I)/dt`` and ``K = Lc/dt``, and in coordinates normalised by
    ``nu = min(omega0, 1/dt)`` (``xt_j = x_j / nu^j``), where the target
    root is ``mu = (z0 - 1)/(nu dt)``.  The characteristic-polynomial
    coefficients of ``An - Kn cn`` are affine in ``Kn`` (rank-one update),
    so ``Kn`` solves a linear system (Faddeev-LeVerrier, no eigenvalues).
    """
    n = Phi.shape[0]
    nu = min(omega0, 1.0 / dt)
    tinv = nu ** np.arange(n, dtype=float)
    T, Tinv = np.diag(1.0 / tinv), np.diag(tinv)
    An = T @ ((np.asarray(Phi) - np.eye(n)) / dt) @ Tinv / nu
    cn = np.asarray(Phi)[0, :] @ Tinv

    def coeffs(Kn):
        return charpoly_ref(An - np.outer(Kn, cn))[1:]

    c0 = coeffs(np.zeros(n))
    J = np.column_stack([coeffs(np.eye(n)[j]) - c0 for j in range(n)])
    mu = math.expm1(-omega0 * dt) / (nu * dt)
    target = np.array([math.comb(n, k) * (-mu) ** k for k in range(1, n + 1)])
    Kn = np.linalg.solve(J, target - c0)
    return dt * nu * (Tinv @ Kn)


def eso_step_zoh_ref(xhat, y: float, u_prev: float, Phi, Gamma, Lc):
    """Current observer: ``xbar = Phi xhat + Gamma u_prev``;
    ``xhat+ = xbar + Lc (y - C xbar)``."""
    xbar = np.asarray(Phi) @ np.asarray(xhat) + np.asarray(Gamma) * u_prev
    return xbar + np.asarray(Lc) * (y - xbar[0])


def eso_step_euler_ref(xhat, y_prev: float, u_prev: float, beta, b0: float,
                       h: float):
    """Forward Euler of ``xhat' = A xhat + B u + L (y - C xhat)``."""
    xhat = np.asarray(xhat, dtype=float)
    A, B, C = chain_matrices_ref(xhat.size, b0)
    return xhat + h * (A @ xhat + B * u_prev
                       + np.asarray(beta) * (y_prev - C @ xhat))


def eso_run_ref(scheme: str, y, u, x0, *params):
    """Record-level ESO with the same index convention as the kernels:
    row 0 is ``x0``; row k uses ``y[k]`` (zoh) or ``y[k-1]`` (euler) and
    ``u[k-1]``."""
    rows = [np.array(x0, dtype=float)]
    for k in range(1, len(y)):
        if scheme == "zoh":
            rows.append(eso_step_zoh_ref(rows[-1], y[k], u[k - 1], *params))
        else:
            rows.append(eso_step_euler_ref(rows[-1], y[k - 1], u[k - 1],
                                           *params))
    return np.array(rows)


def virtual_control_ref(kind: int, th_d, dth_d, ddth_d, x1, x2, x3, kp, kd,
                        alpha_p=1.0, delta_p=1.0, alpha_d=1.0, delta_d=1.0):
    """Eq. (12)+(13) (kind 0) or the NPD law (kind 1)."""
    ep = th_d - x1
    ed = dth_d - x2
    if kind == 0:
        return (ddth_d - x3) + kd * ed + kp * ep
    return (ddth_d - x3) + kp * fal_ref(ep, alpha_p, delta_p) \
        + kd * fal_ref(ed, alpha_d, delta_d)
