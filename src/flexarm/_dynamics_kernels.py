"""Compiled (numba) kernels of the assumed-modes dynamics, Eq. (1).

Private module: the kernels take only arrays and scalars and write into
preallocated outputs; :class:`flexarm.FlexibleArm` is the thin wrapper.  A plain
NumPy implementation of the same equations, assembled differently (by
quadrature over the links instead of condensed modal integrals), lives in
:mod:`flexarm._dynamics_reference`; the tests compare the two.

Model data ("arm arrays"), ``n`` links, ``m_i`` modes on link ``i`` (padded to
``mmax``), ``N = n + sum m_i`` generalised coordinates
``x = [theta_1..theta_n, q_11..q_1m1, q_21..]``:

``nmodes`` (n,) int, ``off`` (n,) int  -- index of ``q_i1`` in ``x``
``length`` (n,)                        -- ``l_i``
``c0, c1, c2`` (n,)                    -- ∫dm, ∫s dm, ∫s^2 dm over link i incl. its tip mass
``jtip, jhub`` (n,)                    -- tip rotary inertia, hub inertia at joint i
``v, sv`` (n, mmax)                    -- ∫phi dm, ∫ s phi dm
``w`` (n, mmax, mmax)                  -- ∫phi phi^T dm (incl. tip mass)
``tip, slope`` (n, mmax)               -- phi(l), phi'(l)
``gravity`` (2,)                       -- gravity vector in the base frame (m/s^2)
``damping`` (N,)                       -- viscous damping coefficients (zero on theta)
``stiff`` (N, N)                       -- K, zero theta rows and columns

Derivation (all per link ``i``, body frame rotated by ``alpha_i = a_i . x``;
``alpha_i`` is linear in ``x`` so ``a_i`` is constant): a point at ``s`` sits at
``p = o_i + R_i (s, w)`` and moves with ``v = J(s) xd``.  The generalised inertia
forces are ``∫ J^T (J xdd + Jdot xd) dm`` (Kane / d'Alembert), so
``M = ∫ J^T J dm`` (+ rotary terms) and ``H = ∫ J^T (Jdot xd) dm + D qd``.  The
rotation angles are linear in ``x``, so rotary inertias add to ``M`` only.
Gravity enters as a fictitious upward base acceleration ``-g``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

WORK_ROWS = 8

# Floating-point contraction/reassociation are allowed (FMA, vectorisation); NaN and
# infinity semantics are kept so divergence checks downstream stay valid.
_FAST = {"nsz", "arcp", "contract", "reassoc"}


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def mass_bias_k(x, xd, nmodes, off, length, c0, c1, c2, jtip, jhub, v, sv, w, tip, slope, gravity, damping, M, H, work):
    """Mass matrix ``M(theta, q)`` and bias forces ``H(theta, dtheta, q, dq)`` of Eq. (1).

    Writes ``M`` (N, N) and ``H`` (N,); ``work`` is (WORK_ROWS, N) scratch.
    ``H`` holds Coriolis, centrifugal, gravity and viscous modal damping forces:
    everything in Eq. (1) except ``K q`` and ``tau``.
    """
    n = nmodes.shape[0]
    N = x.shape[0]
    a = work[0]
    jx = work[1]
    jy = work[2]
    px = work[3]
    py = work[4]
    bx = work[5]
    by = work[6]
    bt = work[7]
    for r in range(N):
        a[r] = 0.0
        jx[r] = 0.0
        jy[r] = 0.0
        H[r] = 0.0
        for c in range(N):
            M[r, c] = 0.0
    # bias acceleration of the current link's origin, world frame
    acx = -gravity[0]
    acy = -gravity[1]
    for i in range(n):
        a[i] += 1.0
        alpha = 0.0
        dal = 0.0
        for t in range(i + 1 + off[i] - n):  # a_i is nonzero on theta_1..i and q_1..q_(i-1)
            r = t if t <= i else n + t - i - 1
            alpha += a[r] * x[r]
            dal += a[r] * xd[r]
        ca = np.cos(alpha)
        sa = np.sin(alpha)
        o = off[i]
        mi = nmodes[i]
        vq = 0.0
        vdq = 0.0
        d = 0.0
        dd = 0.0
        qwq = 0.0
        qwdq = 0.0
        for j in range(mi):
            vq += v[i, j] * x[o + j]
            vdq += v[i, j] * xd[o + j]
            d += tip[i, j] * x[o + j]
            dd += tip[i, j] * xd[o + j]
            wq = 0.0
            for k in range(mi):
                wq += w[i, j, k] * x[o + k]
            qwq += wq * x[o + j]
            qwdq += wq * xd[o + j]
        # Only theta_1..theta_i and q_1..q_i can enter link i's Jacobian: loop over
        # that active set (index t -> coordinate r = t, or n + t - i - 1 past theta_i).
        na = i + 1 + (o + mi - n)
        # body-frame origin Jacobian and local Jacobian moments
        for t in range(na):
            r = t if t <= i else n + t - i - 1
            px[r] = ca * jx[r] + sa * jy[r]
            py[r] = -sa * jx[r] + ca * jy[r]
            bx[r] = -vq * a[r]
            by[r] = c1[i] * a[r]
            bt[r] = a[r]
        for j in range(mi):
            by[o + j] += v[i, j]
            bt[o + j] += slope[i, j]
        caa = qwq + c2[i] + jhub[i]
        c0i = c0[i]
        jt = jtip[i]
        # upper triangle of M
        for tr in range(na):
            r = tr if tr <= i else n + tr - i - 1
            pxr = px[r]
            pyr = py[r]
            bxr = bx[r]
            byr = by[r]
            ar = a[r]
            btr = bt[r]
            for tc in range(tr, na):
                c = tc if tc <= i else n + tc - i - 1
                M[r, c] += (
                    c0i * (pxr * px[c] + pyr * py[c])
                    + pxr * bx[c] + bxr * px[c]
                    + pyr * by[c] + byr * py[c]
                    + caa * ar * a[c]
                    + jt * btr * bt[c]
                )
        for j in range(mi):
            rj = o + j
            # a sE^T + sE a^T with sE = E_i^T sv_i (nonzero on q_i only)
            for t in range(na):
                r = t if t <= i else n + t - i - 1
                if r <= rj:
                    M[r, rj] += a[r] * sv[i, j]
                else:
                    M[rj, r] += a[r] * sv[i, j]
            M[rj, rj] += a[rj] * sv[i, j]
            for k in range(j, mi):
                M[rj, o + k] += w[i, j, k]
        # bias forces
        gx = ca * acx + sa * acy
        gy = -sa * acx + ca * acy
        fx = c0i * gx - dal * dal * c1[i] - 2.0 * dal * vdq
        fy = c0i * gy - dal * dal * vq
        fa = c1[i] * gy - vq * gx + 2.0 * dal * qwdq
        for t in range(na):
            r = t if t <= i else n + t - i - 1
            H[r] += px[r] * fx + py[r] * fy + a[r] * fa
        for j in range(mi):
            wq = 0.0
            for k in range(mi):
                wq += w[i, j, k] * x[o + k]
            H[o + j] += gy * v[i, j] - dal * dal * wq
        # propagate to the next link: origin Jacobian, bias acceleration, angle row
        li = length[i]
        for t in range(na):
            r = t if t <= i else n + t - i - 1
            ux = -d * a[r]
            uy = li * a[r]
            if r >= o and r < o + mi:
                uy += tip[i, r - o]
            jx[r] += ca * ux - sa * uy
            jy[r] += sa * ux + ca * uy
        ubx = -dal * dal * li - 2.0 * dal * dd
        uby = -dal * dal * d
        acx += ca * ubx - sa * uby
        acy += sa * ubx + ca * uby
        for j in range(mi):
            a[o + j] += slope[i, j]
    for r in range(N):
        H[r] += damping[r] * xd[r]
        for c in range(r + 1, N):
            M[c, r] = M[r, c]


@njit(cache=True, error_model="numpy")
def cholesky_solve_k(A, b, L, out):
    """Solve ``A out = b`` for symmetric positive-definite ``A`` (Cholesky, ``L`` scratch).

    The strict lower triangle of ``L`` receives the factor and its diagonal the
    reciprocals of the factor's diagonal.  Returns False (``out`` undefined) if
    ``A`` is not positive definite (or holds NaN).
    """
    N = A.shape[0]
    for j in range(N):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        inv = 1.0 / np.sqrt(s)
        L[j, j] = inv
        for i in range(j + 1, N):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t * inv
    for i in range(N):
        t = b[i]
        for k in range(i):
            t -= L[i, k] * out[k]
        out[i] = t * L[i, i]
    for i in range(N - 1, -1, -1):
        t = out[i]
        for k in range(i + 1, N):
            t -= L[k, i] * out[k]
        out[i] = t * L[i, i]
    return True


@njit(cache=True)
def accelerations_k(
    x, xd, tau, nmodes, off, length, c0, c1, c2, jtip, jhub, v, sv, w, tip, slope, gravity, damping, stiff, M, H, rhs, L, work, xdd
):
    """Generalised accelerations from Eq. (1): ``M xdd = [tau; 0] - H - K x``.

    ``tau`` (n,) joint torques; writes ``xdd`` (N,).  Returns False if ``M`` is
    not positive definite (a diverged state).
    """
    n = nmodes.shape[0]
    N = x.shape[0]
    mass_bias_k(x, xd, nmodes, off, length, c0, c1, c2, jtip, jhub, v, sv, w, tip, slope, gravity, damping, M, H, work)
    for r in range(N):
        s = -H[r]
        for c in range(n, N):
            s -= stiff[r, c] * x[c]
        if r < n:
            s += tau[r]
        rhs[r] = s
    return cholesky_solve_k(M, rhs, L, xdd)


@njit(cache=True)
def tip_positions_k(x, nmodes, off, length, tip, slope, out):
    """World positions of the tip of every link (n, 2) at configuration ``x``.

    ``o_{i+1} = o_i + R(alpha_i) [l_i, w_i(l_i)]`` with ``alpha_i`` the link-frame angle.
    """
    n = nmodes.shape[0]
    ox = 0.0
    oy = 0.0
    alpha = 0.0
    for i in range(n):
        alpha += x[i]
        d = 0.0
        ds = 0.0
        for j in range(nmodes[i]):
            d += tip[i, j] * x[off[i] + j]
            ds += slope[i, j] * x[off[i] + j]
        ca = np.cos(alpha)
        sa = np.sin(alpha)
        ox += ca * length[i] - sa * d
        oy += sa * length[i] + ca * d
        out[i, 0] = ox
        out[i, 1] = oy
        alpha += ds


@njit(cache=True)
def potential_gravity_k(x, nmodes, off, length, c0, c1, v, tip, slope, gravity):
    """Gravitational potential energy ``-g . sum_i ∫ p dm`` of the whole arm."""
    n = nmodes.shape[0]
    ox = 0.0
    oy = 0.0
    alpha = 0.0
    vg = 0.0
    for i in range(n):
        alpha += x[i]
        d = 0.0
        ds = 0.0
        vq = 0.0
        for j in range(nmodes[i]):
            qj = x[off[i] + j]
            d += tip[i, j] * qj
            ds += slope[i, j] * qj
            vq += v[i, j] * qj
        ca = np.cos(alpha)
        sa = np.sin(alpha)
        cmx = c0[i] * ox + ca * c1[i] - sa * vq
        cmy = c0[i] * oy + sa * c1[i] + ca * vq
        vg -= gravity[0] * cmx + gravity[1] * cmy
        ox += ca * length[i] - sa * d
        oy += sa * length[i] + ca * d
        alpha += ds
    return vg
