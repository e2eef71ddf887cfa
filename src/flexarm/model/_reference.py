"""[model] Plain NumPy reference of the assumed-modes dynamics, Eq. (1).

The same equations as :mod:`flexarm.model._kernels`, assembled another way:
instead of condensed modal integrals, every link is sampled at Gauss points
and the mass matrix and bias forces are integrated from the point Jacobians,

    M = sum_i [ ∫ rho_i J_i(s)^T J_i(s) ds + m_i J_i(l_i)^T J_i(l_i)
                + J_i b_i b_i^T + Jh_i a_i a_i^T + Jm_i r_i r_i^T ],
    H = sum_i [ ∫ rho_i J_i(s)^T a_i^b(s) ds + m_i J_i(l_i)^T a_i^b(l_i) ] + D qd,

with ``a^b = Jdot xd`` the acceleration of the point when ``xdd = 0`` and
``a_i``, ``b_i`` the rows with ``alpha_i = a_i . x`` (base frame of link i) and
``alpha_i + w_i'(l_i) = b_i . x`` (tip cross-section).  The rotor of joint
``i`` (inertia ``Jm_i``, gear ratio ``N_i``) turns with its carrier, the tip
cross-section of link ``i-1`` (row ``b_{i-1}``, zero for the ground), plus
``N_i`` times the joint angle: ``r_i = b_{i-1} + N_i e_i`` with ``e_i`` the unit
row of ``theta_i``.

Foreshortening (``arm.geometric_nonlinearity``): a point at arc length ``s``
sits at ``(s - u(s), w(s))`` in its link frame, ``u(s) = q^T G(s) q / 2`` with
``G(s) = ∫_0^s phi' phi'^T``, computed here at every point by its own
64-point Gauss-Legendre rule on ``[0, s]``; the point's Jacobian gains
``-(G(s) q)^T`` on the link's modal columns (axial row) and its bias acceleration
``dal^2 u`` and ``-qd^T G qd`` (axial), ``-2 dal du/dt`` (transverse).  The next
link's origin is the foreshortened tip.  Used by the tests and as readable
documentation of the model; not for speed.
"""

from __future__ import annotations

import numpy as np

__all__ = ["mass_bias", "accelerations", "energy", "tip_positions"]


def _rot(alpha: float) -> np.ndarray:
    c, s = np.cos(alpha), np.sin(alpha)
    return np.array([[c, -s], [s, c]])


_S = np.array([[0.0, -1.0], [1.0, 0.0]])  # rotation by +90 degrees
_GAUSS = np.polynomial.legendre.leggauss(64)


def _slope_products(modes, s):
    """``G(s) = ∫_0^s phi' phi'^T dt`` at points ``s``, (len(s), m, m), by a 64-point Gauss rule on each [0, s]."""
    xg, wg = _GAUSS
    s = np.atleast_1d(np.asarray(s, dtype=float))
    t = 0.5 * s[:, None] * (xg[None, :] + 1.0)
    d1 = modes.shape(t.ravel(), 1).reshape(modes.count, s.size, xg.size)
    return np.einsum("jkr,lkr,r,k->kjl", d1, d1, wg, 0.5 * s)


def _walk(arm, x, xd):
    """Yield per link: rows a, E, origin position/Jacobian/bias acceleration, rotation, shapes."""
    n = arm.n_joints
    N = arm.n_coordinates
    arr = arm.arrays
    a = np.zeros(N)
    origin = np.zeros(2)
    jo = np.zeros((2, N))
    acc_o = -np.asarray(arm.gravity, dtype=float)
    for i in range(n):
        a = a.copy()
        a[i] += 1.0
        o, m = arr.off[i], arr.nmodes[i]
        E = np.zeros((m, N))
        E[np.arange(m), o + np.arange(m)] = 1.0
        alpha, dal = a @ x, a @ xd
        R = _rot(alpha)
        modes = arm.mode_shapes[i]
        yield i, a, E, origin, jo, acc_o, R, dal, modes
        link = arm.links[i]
        sl = np.array([link.length])
        phi_l = modes.shape(sl)[:, 0]
        slope_l = modes.shape(sl, 1)[:, 0]
        q, dq = E @ x, E @ xd
        J, bias, r = _point_terms(R, jo, acc_o, a, E, dal, modes.shape(sl), sl, q, dq, _fore(arm, modes, sl))
        jtip, acc_o = J[0], bias[0]
        origin = origin + R @ r[0]
        jo = jtip
        a = a + slope_l @ E


def _fore(arm, modes, s):
    """``G(s)`` at the points ``s`` if the arm has foreshortening, else None."""
    return _slope_products(modes, s) if arm.geometric_nonlinearity else None


def _point_terms(R, jo, acc_o, a, E, dal, phi, s, q, dq, G=None):
    """Jacobians (k, 2, N), bias accelerations (k, 2) and link-frame positions (k, 2) of points at ``s``.

    ``G`` (k, m, m): ``G(s)`` at the points for a foreshortened link (None: none).
    """
    w = phi.T @ q
    dw = phi.T @ dq
    if G is None:
        u = du = qgq = np.zeros_like(s)
        gq = np.zeros((s.size, q.size))
    else:
        gq = G @ q  # (k, m): du/dq
        u = 0.5 * gq @ q
        du = gq @ dq
        qgq = np.einsum("j,kjl,l->k", dq, G, dq)
    r = np.stack([s - u, w], axis=1)
    dr = np.stack([-du, dw], axis=1)
    Sr = r @ _S.T
    local = (Sr[:, :, None] * a[None, None, :] + np.array([0.0, 1.0])[None, :, None] * (phi.T @ E)[:, None, :]
             - np.array([1.0, 0.0])[None, :, None] * (gq @ E)[:, None, :])
    J = jo[None] + np.einsum("ab,kbn->kan", R, local)
    acc = -dal**2 * r + 2.0 * dal * (dr @ _S.T) - qgq[:, None] * np.array([1.0, 0.0])[None, :]
    bias = acc_o[None] + acc @ R.T
    return J, bias, r


def mass_bias(arm, x, xd):
    """``(M, H)`` of Eq. (1) by quadrature of point Jacobians (see module docstring)."""
    x = np.asarray(x, dtype=float)
    xd = np.asarray(xd, dtype=float)
    N = arm.n_coordinates
    M = np.zeros((N, N))
    H = np.zeros(N)
    carrier = np.zeros(N)  # angle row of joint i's carrier: b_{i-1}, the ground for joint 1
    for i, a, E, origin, jo, acc_o, R, dal, modes in _walk(arm, x, xd):
        link = arm.links[i]
        q, dq = E @ x, E @ xd
        s, wq = modes.quadrature()
        J, bias, _ = _point_terms(R, jo, acc_o, a, E, dal, modes.shape(s), s, q, dq, _fore(arm, modes, s))
        M += link.density * np.einsum("k,kan,kam->nm", wq, J, J)
        H += link.density * np.einsum("k,kan,ka->n", wq, J, bias)
        sl = np.array([link.length])
        Jt, bt, _ = _point_terms(R, jo, acc_o, a, E, dal, modes.shape(sl), sl, q, dq, _fore(arm, modes, sl))
        M += link.tip_mass * Jt[0].T @ Jt[0]
        H += link.tip_mass * Jt[0].T @ bt[0]
        b = a + modes.shape(sl, 1)[:, 0] @ E
        M += link.tip_inertia * np.outer(b, b) + arm.hub_inertia[i] * np.outer(a, a)
        rotor = carrier.copy()
        rotor[i] += arm.gear_ratio[i]
        M += arm.rotor_inertia[i] * np.outer(rotor, rotor)
        carrier = b
    H += arm.damping_matrix() @ xd
    return M, H


def accelerations(arm, x, xd, tau):
    """``xdd`` solving ``M xdd = [tau; 0] - H - K x`` with :func:`numpy.linalg.solve`."""
    M, H = mass_bias(arm, x, xd)
    rhs = -H - arm.stiffness_matrix() @ np.asarray(x, dtype=float)
    rhs[: arm.n_joints] += np.asarray(tau, dtype=float)
    return np.linalg.solve(M, rhs)


def tip_positions(arm, x):
    """Tip position of every link, (n, 2)."""
    x = np.asarray(x, dtype=float)
    out = []
    zero = np.zeros_like(x)
    for i, a, E, origin, jo, acc_o, R, dal, modes in _walk(arm, x, zero):
        sl = np.array([arm.links[i].length])
        _, _, r = _point_terms(R, jo, acc_o, a, E, dal, modes.shape(sl), sl, E @ x, E @ zero, _fore(arm, modes, sl))
        out.append(origin + R @ r[0])
    return np.array(out)


def energy(arm, x, xd):
    """``T + V``: kinetic, elastic and gravitational energy by quadrature."""
    x = np.asarray(x, dtype=float)
    xd = np.asarray(xd, dtype=float)
    M, _ = mass_bias(arm, x, np.zeros_like(xd))
    g = np.asarray(arm.gravity, dtype=float)
    vg = 0.0
    for i, a, E, origin, jo, acc_o, R, dal, modes in _walk(arm, x, xd):
        link = arm.links[i]
        q, dq = E @ x, E @ xd
        s, wq = modes.quadrature()
        sl = np.array([link.length])
        _, _, r = _point_terms(R, jo, acc_o, a, E, dal, modes.shape(s), s, q, dq, _fore(arm, modes, s))
        _, _, rt = _point_terms(R, jo, acc_o, a, E, dal, modes.shape(sl), sl, q, dq, _fore(arm, modes, sl))
        pts = origin[None] + r @ R.T
        tip = origin + R @ rt[0]
        vg -= link.density * (wq @ pts) @ g + link.tip_mass * tip @ g
    return 0.5 * xd @ M @ xd + 0.5 * x @ arm.stiffness_matrix() @ x + vg


def quasi_static_deflection_blocks(M, H, tau_s, K_inv, n):
    """Slow-manifold deflection ``q_s = mu^2 z_s`` of Eq. (7) in the paper's form, from ``N = M^-1``.

    ``q_s = K^-1 [N_qq^-1 N_thetaq^T (tau_s - H_theta) - H_q]`` with ``M``, ``H`` the slow
    (",s", q = 0) quantities; the NumPy reference of
    :func:`flexarm.model._kernels.quasi_static_deflection_k` (which uses the equivalent
    ``M``-block form).  Raises ``numpy.linalg.LinAlgError`` if ``M`` is singular.
    """
    M = np.asarray(M, float)
    H = np.asarray(H, float)
    N = np.linalg.inv(M)
    N_tq, N_qq = N[:n, n:], N[n:, n:]
    rhs = np.linalg.solve(N_qq, N_tq.T @ (np.asarray(tau_s, float) - H[:n])) - H[n:]
    return np.asarray(K_inv, float) @ rhs
