"""[model] Compiled (numba) kernels of the assumed-modes dynamics, Eq. (1).

Private module: the kernels take only arrays and scalars and write into
preallocated outputs; :class:`flexarm.FlexibleArm` is the thin wrapper.  A plain
NumPy implementation of the same equations, assembled differently (by
quadrature over the links instead of condensed modal integrals), lives in
:mod:`flexarm.model._reference`; the tests compare the two.

Model data ("arm arrays"), ``n`` links, ``m_i`` modes on link ``i`` (padded to
``mmax``), ``N = n + sum m_i`` generalised coordinates
``x = [theta_1..theta_n, q_11..q_1m1, q_21..]``:

``nmodes`` (n,) int, ``off`` (n,) int  -- index of ``q_i1`` in ``x``
``length`` (n,)                        -- ``l_i``
``c0, c1, c2`` (n,)                    -- ∫dm, ∫s dm, ∫s^2 dm over link i incl. its tip mass
``jtip, jhub`` (n,)                    -- tip rotary inertia, hub inertia at joint i
``jrot, gear`` (n,)                    -- rotor inertia J_m and gear ratio N of joint i's drive
``v, sv`` (n, mmax)                    -- ∫phi dm, ∫ s phi dm
``w`` (n, mmax, mmax)                  -- ∫phi phi^T dm (incl. tip mass)
``tip, slope`` (n, mmax)               -- phi(l), phi'(l)
``gravity`` (2,)                       -- gravity vector in the base frame (m/s^2)
``damping`` (N,)                       -- viscous damping coefficients (zero on theta)
``fore2`` (n, 3, mmax, mmax)           -- foreshortening: G(l), ∫G dm, ∫ s G dm (incl. the tip mass)
``fore3`` (n, mmax, mmax, mmax)        -- [k, j, l] = ∫ phi_k G_jl dm
``fore4`` (n, mmax, mmax, mmax, mmax)  -- [j, k, l, p] = ∫ G_jk G_lp dm
                                          (the three fore arrays have first dimension 0 when the
                                          arm has no foreshortening: ``geometric_nonlinearity=False``)
``stiff`` (N, N)                       -- K, zero theta rows and columns

Derivation (all per link ``i``, body frame rotated by ``alpha_i = a_i . x``;
``alpha_i`` is linear in ``x`` so ``a_i`` is constant): a point at ``s`` sits at
``p = o_i + R_i (s, w)`` and moves with ``v = J(s) xd``.  The generalised inertia
forces are ``∫ J^T (J xdd + Jdot xd) dm`` (Kane / d'Alembert), so
``M = ∫ J^T J dm`` (+ rotary terms) and ``H = ∫ J^T (Jdot xd) dm + D qd``.  The
rotation angles are linear in ``x``, so rotary inertias add to ``M`` only.
Gravity enters as a fictitious upward base acceleration ``-g``.

Geared drives: the rotor of joint ``i`` sits on the carrier (link ``i-1``'s tip
cross-section, whose angle is ``alpha_i - theta_i``; the ground for ``i = 1``) and
turns by ``N_i`` times the joint angle relative to it, so its angle is ``r_i . x``
with the constant row ``r_i = a_i + (N_i - 1) e_i`` (``e_i`` the unit row of
``theta_i``) and it adds ``J_m,i r_i r_i^T`` to ``M`` and nothing to ``H``:

    J_m a_i a_i^T  +  J_m (N_i - 1) (e_i a_i^T + a_i e_i^T)  +  J_m (N_i - 1)^2 e_i e_i^T,

i.e. ``J_m`` joins the hub inertia in the ``a a^T`` term, row/column ``theta_i``
gets ``J_m (N_i - 1) a_i`` (``a_i`` has a 1 at ``theta_i``), and the diagonal
entry a further ``J_m (N_i - 1) N_i``; in total ``J_m N_i^2`` on the diagonal.

Foreshortening (``geometric_nonlinearity=True``)
------------------------------------------------
A point of link ``i`` at arc length ``s`` sits at ``(s - u(s), w(s))`` in the link
frame, ``u(s) = 1/2 ∫_0^s (w')^2 = 1/2 q^T G(s) q`` with ``G(s) = ∫_0^s phi' phi'^T``;
the tip (its mass, and the next link's origin) at ``(l - u(l), w(l))``.  The
frame angles are unchanged (the tip slope stays ``w'(l)``, correct to second
order), so only the point Jacobian and bias acceleration change:
``Jx += -(G(s) q)^T`` on ``q_i``, ``Jy``'s ``s a`` becomes ``(s - u) a``; the bias
gains ``+dal^2 u - qd^T G qd`` (axial) and ``-2 dal du/dt`` (transverse).  The same
``∫ J^T J dm`` and ``∫ J^T (Jdot xd) dm`` then give, with ``g0 = G0 q``,
``G0 = ∫G dm``, ``G1 = ∫ s G dm``, ``L = ∫ (Gq)(Gq)^T dm`` (all incl. the tip mass):

    c1 -> c1 - q^T G0 q / 2,   c2 -> c2 - q^T G1 q + q^T L q / 4,   l -> l - u(l)
    P x Q:  + (e_j a - g0_j px),   e_j = ∫ w (Gq)_j dm - ∫ u phi_j dm
    Q x Q:  + L
    H_q:    + (-gx g0 + dal^2 (G1 q - L q / 2) + 2 dal (∫(Gq) dw/dt dm - ∫ phi du/dt dm) + ∫(Gq) qd^T G qd dm)
    bx, by, ba:  - qd^T G0 qd;  - 2 dal g0 . qd;  + ∫ w qd^T G qd dm - 2 dal (q^T G1 qd - q^T L qd / 2)
    next origin: X on q_i = -(G(l) q)^T;  bias x - qd^T G(l) qd, y - 2 dal du(l)/dt

Every term of the exact equations of that kinematics is kept (they are polynomials
in q of degree <= 4, through ``fore3`` and ``fore4``): with ``M`` and ``H`` exact for
one kinematics, energy is conserved and ``H`` is the Christoffel form of ``M``.
The centrifugal stiffening ``dal^2 G1 q`` and the stiffening by the axial loads of
the tip mass and of everything outboard (through the origin Jacobians) and of
gravity (``-gx g0``) follow from it; the elastic energy stays ``q^T K q / 2``
(its next term, of the fourth order, is not kept).

Implementation
--------------
Internally the coordinates are interleaved by link, ``[theta_1, q_1.., theta_2,
q_2.., ...]``: link ``i``'s block starts at ``T_i = sum_{k<i} (1 + m_k)``, and the
coordinates that can enter link ``i``'s Jacobian are the prefix ``[0, T_i + m_i]``.
It splits into ``P_i = [0, T_i]`` (up to ``theta_i``), where the body-frame origin
Jacobian ``(px, py)`` and the angle row ``a`` live, and ``Q_i`` (``q_i``), where
only the deflection acts.  In link ``i``'s frame the point Jacobian is
``Jx(s) = px - w(s) a``, ``Jy(s) = py + s a + E_i^T phi(s)``, and link ``i`` adds

    P x P:  px fx^T + py fy^T + a fa^T  (symmetric), with  fx = c0 px - (v.q) a,
            fy = c0 py + c1 a,  fa = c1 py - (v.q) px + (q^T W q + c2 + jhub + jrot + jtip) a
    row theta_i of P x P (the rotor):  + g a^T,  g = jrot (gear - 1),  and  + g gear  on the diagonal
    P x Q:  py v^T + a (sv + jtip slope)^T
    Q x Q:  W + jtip slope slope^T  (constant)

to ``M``.  Everything is expressed in link frames, rotated from link to link by
the relative angle ``beta_i = theta_i + w_{i-1}'(l_{i-1})``; without gravity link 1
needs no sine or cosine.  Only the lower triangle of ``M`` is assembled, and each
row is first written (not accumulated) by the first link whose prefix holds it,
so nothing needs clearing.

The accelerations (:func:`_accelerations_body`) solve with a square-root-free Cholesky
(``L D L^T``) merged with the forward substitution, in the internal order, and scatter
``xdd`` back to the public order.  For the mode counts in
:data:`SPECIALISED_MODES` they are straight-line code generated at import
(sizes as constants, every intermediate a scalar, structural zeros and ones
folded); other arms take the generic loops.  Their one compiled copy is the plant
step :data:`advance_k` (classical RK4, the statements pasted into its stages);
:func:`accelerations_k` evaluates them through it with a step of zero length, and
:func:`_accelerations_kernel` compiles them as a kernel of their own (the tests' and
benchmarks' kernels for other shapes).  The
foreshortening terms are in both: in :func:`_assemble` under ``if fs:``, in the
generated code of the shapes of :data:`FORESHORTENING_MODES` as blocks under ``if fsh:``
after the unchanged expressions of the model without them (the other generated shapes
take the generic loops when the option is on), their sums computed by :func:`_foreshortening_all` (loops, in
rows 8.. of ``work``) rather than unrolled, which kept the compile time of the
generated function within ~30 % of what it was.  With the option off both compute
bit for bit what they computed before it existed (tested against a stored pin).
:func:`mass_bias_k` permutes its outputs to the public order.

numba increments and decrements the reference count of every array argument
unless its ``refprune`` pass can pair them up, which it fails to do across
complex control flow; with ~25 array arguments those atomic operations cost
more than the arithmetic.  The public kernels therefore rebind their array
arguments to borrowed views (:func:`_borrow`) on entry, and the helpers are
inlined at numba-IR level (``inline="always"``); the tests check that a compiled
accelerations kernel and :func:`mass_bias_k` hold no reference counting.
"""

from __future__ import annotations

import functools
import hashlib
import re

import numpy as np
from numba import njit, types
from numba.extending import intrinsic
from numba.np.arrayobj import populate_array

WORK_ROWS = 24  # rows 8.. are the generated code's foreshortening scratch (rows 0-7: the generic assembly)

# Shapes (modes per link) that get generated straight-line code in the accelerations (the plant step).
# Each adds a few seconds to the (cached) first compilation.
SPECIALISED_MODES = ((2, 2), (3, 3))
# The shapes among them whose generated code also holds the foreshortening terms (``geometric_nonlinearity``); with
# the option on, the others take the generic loops.  (3, 3) is not among them: its terms took ~4.5 s of the plant
# step's first compilation (17.5-19 instead of 22-23 s, in every user's first run), and the generic loops cost a
# foreshortened 2 x 3 arm 24 % per closed-loop step (adrc-npd: 5.75 against 4.64 us; docs/performance.md).
FORESHORTENING_MODES = ((2, 2),)

# Floating-point contraction/reassociation are allowed (FMA, vectorisation); NaN and
# infinity semantics are kept so divergence checks downstream stay valid.
# No fastmath: contraction into FMA and reassociation depend on how LLVM inlines a kernel into
# its caller, which made results differ in the last bits between processes that compiled the
# loop differently (cold vs warm cache) -- visible in chaotic (diverging) runs.  Bitwise
# reproducible results across workers and engines are worth more than the few percent.  No C-callable wrapper
# (``no_cfunc_wrapper``): it serves numba's first-class function values, which flexarm does not use, and costs compile
# time for kernels with tens of array arguments.
_OPTS = dict(cache=True, error_model="numpy", no_cfunc_wrapper=True)

# work rows of the generic assembly (internal order, length N)
_A, _PX, _PY, _FX, _FY, _FA, _X, _Y = range(8)


@intrinsic
def _borrow(typingctx, arr):
    """``arr`` without its reference: same data, shape and strides, NULL meminfo.

    numba emits no reference counting for such a view.  The kernels rebind their
    array arguments to borrowed views first thing, so the arguments' own
    references die in the entry block (where numba's refprune pass always pairs
    them) whatever control flow follows.  Only valid while the caller holds
    ``arr``, i.e. within the call.
    """
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, sig, args):
        src = context.make_array(arr)(context, builder, args[0])
        dst = context.make_array(arr)(context, builder)
        populate_array(dst, data=src.data, shape=src.shape, strides=src.strides, itemsize=src.itemsize, meminfo=None)
        return dst._getvalue()

    return arr(arr), codegen


@intrinsic
def borrow_all(typingctx, tup):
    """A tuple of arrays as borrowed views (same data, shapes and strides, NULL meminfo); any length, any types.

    Only valid while the caller holds the tuple (see :func:`_borrow`).
    """
    if not isinstance(tup, types.BaseTuple) or not all(isinstance(t, types.Array) for t in tup):
        return None

    def codegen(context, builder, sig, args):
        vals = []
        for i, ty in enumerate(sig.args[0]):
            src = context.make_array(ty)(context, builder, builder.extract_value(args[0], i))
            dst = context.make_array(ty)(context, builder)
            populate_array(dst, data=src.data, shape=src.shape, strides=src.strides, itemsize=src.itemsize,
                           meminfo=None)
            vals.append(dst._getvalue())
        return context.make_tuple(builder, sig.return_type, vals)

    return tup(tup), codegen


@njit(inline="always", **_OPTS)
def _assemble(x, xd, nmodes, off, length, c0, c1, c2, jtip, jhub, jrot, gear, v, sv, w, tip, slope, gravity, damping,
              fore2, fore3, fore4, M, H, work):
    """Lower triangle of ``M`` and ``H`` in the internal (interleaved) order.

    With foreshortening (``fore2.shape[0] > 0``) the ``if fs`` blocks add its terms
    (module docstring, "Foreshortening"); without it the arithmetic is exactly that of
    the model without the option.
    """
    n = nmodes.shape[0]
    fs = fore2.shape[0] > 0
    # origin of link 1: fixed; its Jacobian (in the frame of the previous link) is zero
    work[_A, 0] = 1.0
    work[_X, 0] = 0.0
    work[_Y, 0] = 0.0
    # bias acceleration of link i's origin (gravity as an upward base acceleration),
    # expressed in the frame of link i-1 (the base frame for i = 0)
    gx = -gravity[0]
    gy = -gravity[1]
    nograv = gx == 0.0 and gy == 0.0
    beta = 0.0  # rotation of link i's frame relative to link i-1's
    dal = 0.0  # angular velocity of link i's frame
    T = 0  # internal index of theta_i
    for i in range(n):
        mi = nmodes[i]
        o = off[i]
        beta += x[i]
        dal += xd[i]
        if i == 0 and nograv:
            # link 1 has neither an origin Jacobian nor a bias: its rotation does not
            # matter (0 * theta_1 still carries a NaN/inf angle into M)
            cb = 1.0 + 0.0 * beta
            sb = 0.0 * beta
        else:
            cb = np.cos(beta)
            sb = np.sin(beta)
        gxi = cb * gx + sb * gy
        gyi = cb * gy - sb * gx
        c0i = c0[i]
        c1i = c1[i]
        jt = jtip[i]
        li = length[i]
        dal2 = dal * dal
        p = T + 1
        # modal scalars; H on q_i (first touch)
        vq = 0.0
        vdq = 0.0
        d = 0.0
        dd = 0.0
        sq = 0.0
        sqd = 0.0
        qwq = 0.0
        qwdq = 0.0
        for j in range(mi):
            qj = x[o + j]
            qdj = xd[o + j]
            vj = v[i, j]
            vq += vj * qj
            vdq += vj * qdj
            d += tip[i, j] * qj
            dd += tip[i, j] * qdj
            sq += slope[i, j] * qj
            sqd += slope[i, j] * qdj
            wq = 0.0
            for k in range(mi):
                wq += w[i, j, k] * x[o + k]
            qwq += wq * qj
            qwdq += wq * qdj
            H[p + j] = gyi * vj - dal2 * wq + damping[o + j] * qdj
        c1e = c1i  # ∫(s - u) dm
        c2e = c2[i]  # ∫(s - u)^2 dm
        le = li  # l - u(l)
        if fs:
            # foreshortening u(s) = q^T G(s) q / 2: scalars of this link, H on q_i
            ul = 0.0  # u(l)
            uld = 0.0  # du(l)/dt
            ull = 0.0  # qd^T G(l) qd
            u0 = 0.0  # ∫u dm
            u0d = 0.0  # ∫du/dt dm
            u0dd = 0.0  # qd^T (∫G dm) qd
            us = 0.0  # q^T (∫s G dm) q
            usd = 0.0  # q^T (∫s G dm) qd
            uu = 0.0  # q^T L q, L = ∫(Gq)(Gq)^T dm
            uud = 0.0  # q^T L qd
            wgd = 0.0  # ∫ w qd^T G qd dm
            for j in range(mi):
                qj = x[o + j]
                qdj = xd[o + j]
                glj = 0.0
                gldj = 0.0
                g0j = 0.0
                g0dj = 0.0
                g1j = 0.0
                lqj = 0.0  # (L q)_j
                haj = 0.0  # sum G3_jkl q_k qd_l  (∫phi_j du/dt dm)
                hbj = 0.0  # sum G3_kjl qd_k q_l  (∫(Gq)_j dw/dt dm)
                hdj = 0.0  # sum G3_jkl qd_k qd_l
                hgj = 0.0  # sum G4_jklp q_k qd_l qd_p  (∫(Gq)_j qd^T G qd dm)
                for k in range(mi):
                    qk = x[o + k]
                    qdk = xd[o + k]
                    glj += fore2[i, 0, j, k] * qk
                    gldj += fore2[i, 0, j, k] * qdk
                    g0j += fore2[i, 1, j, k] * qk
                    g0dj += fore2[i, 1, j, k] * qdk
                    g1j += fore2[i, 2, j, k] * qk
                    for l in range(mi):
                        ql = x[o + l]
                        qdl = xd[o + l]
                        haj += fore3[i, j, k, l] * qk * qdl
                        hbj += fore3[i, k, j, l] * qdk * ql
                        hdj += fore3[i, j, k, l] * qdk * qdl
                        for r in range(mi):
                            lqj += fore4[i, j, k, l, r] * qk * ql * x[o + r]
                            hgj += fore4[i, j, k, l, r] * qk * qdl * xd[o + r]
                ul += 0.5 * qj * glj
                uld += glj * qdj
                ull += gldj * qdj
                u0 += 0.5 * qj * g0j
                u0d += g0j * qdj
                u0dd += g0dj * qdj
                us += qj * g1j
                usd += g1j * qdj
                uu += qj * lqj
                uud += qdj * lqj
                wgd += qj * hdj
                H[p + j] += -gxi * g0j + dal2 * (g1j - 0.5 * lqj) + 2.0 * dal * (hbj - haj) + hgj
            c1e = c1i - u0
            c2e = c2[i] - us + 0.25 * uu
            le = li - ul
        caa = qwq + c2e + jhub[i] + jrot[i] + jt
        grot = jrot[i] * (gear[i] - 1.0)  # rotor's extra coupling of theta_i (see module docstring)
        # generalised forces of the bias acceleration on the P rows
        bx = c0i * gxi - dal2 * c1e - 2.0 * dal * vdq
        by = c0i * gyi - dal2 * vq
        ba = c1e * gyi - vq * gxi + 2.0 * dal * qwdq
        if fs:
            bx -= u0dd
            by -= 2.0 * dal * u0d
            ba += wgd - 2.0 * dal * (usd - 0.5 * uud)
        # origin Jacobian in this frame, the f vectors, and the next origin's Jacobian
        for r in range(p):
            X = work[_X, r]
            Y = work[_Y, r]
            ar = work[_A, r]
            pxr = cb * X + sb * Y
            pyr = cb * Y - sb * X
            work[_PX, r] = pxr
            work[_PY, r] = pyr
            work[_FX, r] = c0i * pxr - vq * ar
            work[_FY, r] = c0i * pyr + c1e * ar
            work[_FA, r] = c1e * pyr - vq * pxr + caa * ar
            work[_X, r] = pxr - d * ar
            work[_Y, r] = pyr + le * ar
        # P x P, rows before theta_i: accumulate
        for c in range(T):
            fxc = work[_FX, c]
            fyc = work[_FY, c]
            fac = work[_FA, c]
            for r in range(c + 1):
                M[c, r] += fxc * work[_PX, r] + fyc * work[_PY, r] + fac * work[_A, r]
            H[c] += work[_PX, c] * bx + work[_PY, c] * by + work[_A, c] * ba
        # row theta_i: first touch
        fxc = work[_FX, T]
        fyc = work[_FY, T]
        fac = work[_FA, T] + grot
        for r in range(p):
            M[T, r] = fxc * work[_PX, r] + fyc * work[_PY, r] + fac * work[_A, r]
        M[T, T] += grot * gear[i]
        H[T] = work[_PX, T] * bx + work[_PY, T] * by + work[_A, T] * ba + damping[i] * xd[i]
        # rows q_i: first touch
        for j in range(mi):
            c = p + j
            vj = v[i, j]
            jts = jt * slope[i, j]
            sj = sv[i, j] + jts
            for r in range(p):
                M[c, r] = vj * work[_PY, r] + sj * work[_A, r]
            for k in range(j + 1):
                M[c, p + k] = w[i, j, k] + jts * slope[i, k]
            # next link: angle row and origin Jacobian on q_i (not read above: r < p)
            work[_A, c] = slope[i, j]
            work[_X, c] = 0.0
            work[_Y, c] = tip[i, j]
            if fs:
                g0j = 0.0
                glj = 0.0
                ej = 0.0  # ∫ w (Gq)_j dm - ∫ u phi_j dm
                for k in range(mi):
                    qk = x[o + k]
                    g0j += fore2[i, 1, j, k] * qk
                    glj += fore2[i, 0, j, k] * qk
                    for l in range(mi):
                        ej += (fore3[i, k, j, l] - 0.5 * fore3[i, j, k, l]) * qk * x[o + l]
                for r in range(p):
                    M[c, r] += ej * work[_A, r] - g0j * work[_PX, r]
                for k in range(j + 1):
                    lam = 0.0  # L_jk = sum G4_jakb q_a q_b
                    for a in range(mi):
                        for b in range(mi):
                            lam += fore4[i, j, a, k, b] * x[o + a] * x[o + b]
                    M[c, p + k] += lam
                work[_X, c] = -glj
        T = p + mi
        if T < work.shape[1]:
            work[_A, T] = 1.0
            work[_X, T] = 0.0
            work[_Y, T] = 0.0
        # bias acceleration of the next origin in this frame; next relative angle and rate
        gx = gxi - dal2 * le - 2.0 * dal * dd
        gy = gyi - dal2 * d
        if fs:
            gx -= ull
            gy -= 2.0 * dal * uld
        beta = sq
        dal += sqd


@njit(inline="always", **_OPTS)
def _ldl_solve(A, b, L):
    """Solve ``A y = b`` in place in ``b`` by ``A = L D L^T``, reading the lower triangle of ``A``.

    Row by row: ``U = L D`` overwrites the strict lower triangle of ``A``, the unit
    ``L`` goes to the strict lower triangle of ``L`` and ``1/D`` to its diagonal;
    the forward substitution is merged in.  Returns False if a pivot is not > 0
    (or NaN); the loops run regardless.
    """
    N = A.shape[0]
    ok = True
    for i in range(N):
        di = A[i, i]
        y = b[i]
        for j in range(i):
            u = A[i, j]
            for k in range(j):
                u -= L[i, k] * A[j, k]
            A[i, j] = u
            lij = u * L[j, j]
            L[i, j] = lij
            di -= lij * u
            y -= u * b[j]
        ok = ok & (di > 0.0)
        inv = 1.0 / di
        L[i, i] = inv
        b[i] = y * inv
    for i in range(N - 1, -1, -1):
        yi = b[i]
        for k in range(i):
            b[k] -= L[i, k] * yi
    return ok


@njit(inline="always", **_OPTS)
def _accelerations_generic(
    x, xd, tau, nmodes, off, length, c0, c1, c2, jtip, jhub, jrot, gear, v, sv, w, tip, slope, gravity, damping,
    fore2, fore3, fore4, stiff, M, H, rhs, L, work, xdd
):
    """The accelerations (:func:`accelerations_k`) for any mode counts (loops)."""
    _assemble(x, xd, nmodes, off, length, c0, c1, c2, jtip, jhub, jrot, gear, v, sv, w, tip, slope, gravity, damping,
              fore2, fore3, fore4, M, H, work)
    n = nmodes.shape[0]
    N = x.shape[0]
    # right-hand side in the internal order (K has zero theta rows and columns)
    T = 0
    for i in range(n):
        rhs[T] = tau[i] - H[T]
        o = off[i]
        for j in range(nmodes[i]):
            s = H[T + 1 + j]
            for c in range(n, N):
                s += stiff[o + j, c] * x[c]
            rhs[T + 1 + j] = -s
        T += 1 + nmodes[i]
    ok = _ldl_solve(M, rhs, L)
    T = 0
    for i in range(n):
        xdd[i] = rhs[T]
        o = off[i]
        for j in range(nmodes[i]):
            xdd[o + j] = rhs[T + 1 + j]
        T += 1 + nmodes[i]
    return ok


@njit(**_OPTS)
def mass_bias_k(x, xd, nmodes, off, length, c0, c1, c2, jtip, jhub, jrot, gear, v, sv, w, tip, slope, gravity, damping,
                fore2, fore3, fore4, M, H, work):
    """Mass matrix ``M(theta, q)`` and bias forces ``H(theta, dtheta, q, dq)`` of Eq. (1).

    Writes ``M`` (N, N) and ``H`` (N,); ``work`` is (WORK_ROWS, N) scratch.
    ``H`` holds Coriolis, centrifugal, gravity and viscous modal damping forces:
    everything in Eq. (1) except ``K q`` and ``tau``.
    """
    x, xd, nmodes, off, length = _borrow(x), _borrow(xd), _borrow(nmodes), _borrow(off), _borrow(length)
    c0, c1, c2, jtip, jhub = _borrow(c0), _borrow(c1), _borrow(c2), _borrow(jtip), _borrow(jhub)
    jrot, gear = _borrow(jrot), _borrow(gear)
    v, sv, w, tip, slope = _borrow(v), _borrow(sv), _borrow(w), _borrow(tip), _borrow(slope)
    gravity, damping, M, H, work = _borrow(gravity), _borrow(damping), _borrow(M), _borrow(H), _borrow(work)
    fore2, fore3, fore4 = _borrow(fore2), _borrow(fore3), _borrow(fore4)
    _assemble(x, xd, nmodes, off, length, c0, c1, c2, jtip, jhub, jrot, gear, v, sv, w, tip, slope, gravity, damping,
              fore2, fore3, fore4, M, H, work)
    n = nmodes.shape[0]
    N = x.shape[0]
    # public index of every internal index (as float), work row 0
    T = 0
    for i in range(n):
        work[0, T] = i
        for j in range(nmodes[i]):
            work[0, T + 1 + j] = off[i] + j
        T += 1 + nmodes[i]
    # symmetrise (internal order); row 3 marks rows already moved
    for c in range(N):
        for r in range(c):
            M[r, c] = M[c, r]
        work[3, c] = 0.0
    # move row t to row pub(t) along the cycles of the permutation (rows 1, 2: buffers)
    for s in range(N):
        if work[3, s] == 0.0:
            for k in range(N):
                work[1, k] = M[s, k]
            work[2, 0] = H[s]
            t = s
            while True:
                work[3, t] = 1.0
                dst = int(work[0, t])
                if dst == s:
                    break
                for k in range(N):
                    tmp = M[dst, k]
                    M[dst, k] = work[1, k]
                    work[1, k] = tmp
                tmp = H[dst]
                H[dst] = work[2, 0]
                work[2, 0] = tmp
                t = dst
            for k in range(N):
                M[s, k] = work[1, k]
            H[s] = work[2, 0]
    # then the columns
    for r in range(N):
        for k in range(N):
            work[1, k] = M[r, k]
        for k in range(N):
            M[r, int(work[0, k])] = work[1, k]


@njit(inline="always", **_OPTS)
def _cholesky_solve(A, b, L, out):
    """:func:`cholesky_solve_k`: row-wise factorisation merged with the forward substitution."""
    N = A.shape[0]
    ok = True
    for i in range(N):
        di = A[i, i]
        y = b[i]
        for j in range(i):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            t *= L[j, j]
            L[i, j] = t
            di -= t * t
            y -= t * out[j]
        ok = ok & (di > 0.0)
        inv = 1.0 / np.sqrt(di)
        L[i, i] = inv
        out[i] = y * inv
    for i in range(N - 1, -1, -1):
        yi = out[i] * L[i, i]
        out[i] = yi
        for k in range(i):
            out[k] -= L[i, k] * yi
    return ok


@njit(**_OPTS)
def cholesky_solve_k(A, b, L, out):
    """Solve ``A out = b`` for symmetric positive-definite ``A`` (Cholesky, ``L`` scratch).

    Only the lower triangle of ``A`` is read.  The strict lower triangle of ``L``
    receives the factor and its diagonal the reciprocals of the factor's diagonal.
    Returns False (``out`` undefined) if ``A`` is not positive definite (or holds
    NaN).  ``out`` may be ``b``.
    """
    return _cholesky_solve(_borrow(A), _borrow(b), _borrow(L), _borrow(out))


# --------------------------------------------------------------------------- generated code
_ARGS = (
    "x, xd, tau, nmodes, off, length, c0, c1, c2, jtip, jhub, jrot, gear, v, sv, w, tip, slope, gravity, damping, "
    "fore2, fore3, fore4, stiff, M, H, rhs, L, work, xdd"
)

_ACCELERATIONS_DOC = '''"""Generalised accelerations from Eq. (1): ``M xdd = [tau; 0] - H - K x``.

    ``tau`` (n,) joint torques; writes ``xdd`` (N,).  Returns False if ``M`` is
    not positive definite (a diverged state, also any non-finite ``x``).
    ``M``, ``H``, ``rhs``, ``L`` and ``work`` are scratch, distinct from ``xdd``;
    their contents on return are unspecified (the generic loops leave them in the
    internal order, the generated code writes only the foreshortening scratch, rows
    8.. of ``work``, when the arm has foreshortening).
    """'''


def _mul(a, b):
    """Product of two symbolic values (None = 0, "1.0" = 1)."""
    if a is None or b is None:
        return None
    if a == "1.0":
        return b
    if b == "1.0":
        return a
    return f"{a} * {b}"


def _sum(*terms):
    """Sum of symbolic terms (products or names); ("-", t) subtracts; None terms are 0."""
    out = None
    for t in terms:
        neg = isinstance(t, tuple)
        e = t[1] if neg else t
        if e is None:
            continue
        if out is None:
            out = f"-{e}" if neg else e
        else:
            out += f" - {e}" if neg else f" + {e}"
    return out


# layout of the scratch vector written by _foreshortening_link for one link with m modes
_FS_SCALARS = ("ul", "uld", "ull", "u0", "u0d", "u0dd", "us", "usd", "uu", "uud", "wgd")
_FS_VECTORS = ("gl", "g0", "g1l", "hab", "hg", "e")


def _fs_size(m):
    """Length of :func:`_foreshortening_link`'s output for a link with ``m`` modes."""
    return len(_FS_SCALARS) + len(_FS_VECTORS) * m + m * m


@njit(inline="always", **_OPTS)
def _foreshortening_all(fore2, fore3, fore4, nmodes, off, x, xd, out):
    """:func:`_foreshortening_link` of every link, link ``i``'s block at ``sum_{k<i} _fs_size(m_k)`` of ``out``."""
    base = 0
    for i in range(nmodes.shape[0]):
        m = nmodes[i]
        _foreshortening_link(fore2, fore3, fore4, i, x, xd, off[i], m, out[base:base + 11 + 6 * m + m * m])
        base += 11 + 6 * m + m * m


@njit(inline="always", **_OPTS)
def _foreshortening_link(fore2, fore3, fore4, i, x, xd, o, m, out):
    """Foreshortening terms of link ``i`` (modal coordinates ``x[o:o + m]``) into ``out``, for the generated code.

    The quantities of the ``if fs`` blocks of :func:`_assemble`, by the same sums:
    ``out[0:11]`` the scalars ``u(l), du(l)/dt, qd^T G(l) qd, ∫u dm, ∫du/dt dm,
    qd^T G0 qd, q^T G1 q, q^T G1 qd, q^T L q, q^T L qd, ∫ w qd^T G qd dm``; then
    the vectors (m each) ``G(l) q``, ``G0 q``, ``G1 q - L q / 2``, ``hb - ha``,
    ``hg`` (the H terms on q_j) and ``e`` (the P x Q mass terms); then ``L`` (m x m,
    row-major).  ``G0 = ∫G dm``, ``G1 = ∫ s G dm``, ``L = ∫(Gq)(Gq)^T dm``.
    """
    for t in range(11):
        out[t] = 0.0
    for j in range(m):
        qj = x[o + j]
        qdj = xd[o + j]
        glj = 0.0
        gldj = 0.0
        g0j = 0.0
        g0dj = 0.0
        g1j = 0.0
        lqj = 0.0
        haj = 0.0
        hbj = 0.0
        hdj = 0.0
        hgj = 0.0
        ej = 0.0
        for k in range(m):
            qk = x[o + k]
            qdk = xd[o + k]
            glj += fore2[i, 0, j, k] * qk
            gldj += fore2[i, 0, j, k] * qdk
            g0j += fore2[i, 1, j, k] * qk
            g0dj += fore2[i, 1, j, k] * qdk
            g1j += fore2[i, 2, j, k] * qk
            lam = 0.0
            for l in range(m):
                ql = x[o + l]
                qdl = xd[o + l]
                haj += fore3[i, j, k, l] * qk * qdl
                hbj += fore3[i, k, j, l] * qdk * ql
                hdj += fore3[i, j, k, l] * qdk * qdl
                ej += (fore3[i, k, j, l] - 0.5 * fore3[i, j, k, l]) * qk * ql
                for r in range(m):
                    lqj += fore4[i, j, k, l, r] * qk * ql * x[o + r]
                    hgj += fore4[i, j, k, l, r] * qk * qdl * xd[o + r]
                    lam += fore4[i, j, l, k, r] * ql * x[o + r]
            out[11 + 6 * m + j * m + k] = lam
        out[0] += 0.5 * qj * glj
        out[1] += glj * qdj
        out[2] += gldj * qdj
        out[3] += 0.5 * qj * g0j
        out[4] += g0j * qdj
        out[5] += g0dj * qdj
        out[6] += qj * g1j
        out[7] += g1j * qdj
        out[8] += qj * lqj
        out[9] += qdj * lqj
        out[10] += qj * hdj
        out[11 + j] = glj
        out[11 + m + j] = g0j
        out[11 + 2 * m + j] = g1j - 0.5 * lqj
        out[11 + 3 * m + j] = hbj - haj
        out[11 + 4 * m + j] = hgj
        out[11 + 5 * m + j] = ej


def _foreshortening_lines(i, m, start, let):
    """Generated reads of link ``i``'s foreshortening terms (block at ``start`` of the scratch ``fw``,
    filled by :func:`_foreshortening_all`) into locals; returns their names.

    The terms are summed by the helper's loops (trip counts read at run time), not unrolled:
    unrolled, the m^4 sums made the generated function several times slower to compile.
    """
    f = {name: let(f"{name}{i}", f"fw[{start + t}]") for t, name in enumerate(_FS_SCALARS)}
    base = start + len(_FS_SCALARS)
    for v, name in enumerate(_FS_VECTORS):
        f[name] = [let(f"{name}{i}_{j}", f"fw[{base + v * m + j}]") for j in range(m)]
    base += len(_FS_VECTORS) * m
    f["lam"] = {(j, k): let(f"lam{i}_{j}_{k}", f"fw[{base + j * m + k}]") for j in range(m) for k in range(j + 1)}
    return f


def _specialised_lines(modes, rigid=False, fore=False):
    """Straight-line body of the accelerations for these mode counts (the algorithm of
    :func:`_assemble`, the right-hand side and :func:`_ldl_solve`, unrolled).

    Every intermediate is a local scalar; values known to be 0 or 1 (the origin
    Jacobian of link 1, the angle row, ...) are folded away.  Sets ``ok`` and
    writes ``xdd``.  ``fore=True``: the foreshortening terms are added in blocks
    under ``if fsh:`` (``fsh = fore2.shape[0] > 0``, evaluated at run time), after the
    expressions of the model without them, which are left as they are: with the
    option off the code computes exactly what ``fore=False`` code computes.

    ``rigid=True``: the body of :func:`slow_mass_bias_k` instead, ``M(theta, 0)`` and
    ``H(theta, dtheta, 0, 0)`` (undeformed links, the slow quantities of Eqs. 5-8)
    with every modal coordinate and rate folded to zero, written in the public order.
    """
    n = len(modes)
    off = [n + sum(modes[:i]) for i in range(n)]
    N = n + sum(modes)
    out = []
    fore = fore and not rigid
    if fore:
        if sum(_fs_size(m) for m in modes) > (WORK_ROWS - 8) * N:
            raise ValueError(f"modes {modes}: the foreshortening scratch does not fit in work (WORK_ROWS x N)")
        out.append("fsh = fore2.shape[0] > 0  # foreshortening (geometric_nonlinearity)")
        out.append("fw = work.reshape(work.size)  # scratch: rows 8.. of work")
        out.append("if fsh:")
        out.append(f"    _foreshortening_all(fore2, fore3, fore4, nmodes, off, x, xd, fw[{8 * N}:])")
    fs_start = [8 * N + sum(_fs_size(m) for m in modes[:i]) for i in range(n)]
    sink = [out]  # where let/add write: out, or the body of an "if fsh:" block

    def let(name, expr):
        if expr is None or expr.isidentifier():
            return expr  # zero, or an alias of another local
        sink[-1].append(f"{name} = {expr}")
        return name

    class _Guard:
        """``with guard():`` collects lines into an ``if fsh:`` block."""

        def __enter__(self):
            sink.append([])

        def __exit__(self, *exc):
            body = sink.pop()
            if body:
                sink[-1].append("if fsh:")
                sink[-1].extend("    " + line for line in body)

    guard = _Guard

    def emit(line):
        sink[-1].append(line)

    pub = []  # internal index -> public index
    for i in range(n):
        pub.append(i)
        pub.extend(off[i] + j for j in range(modes[i]))
    Mv = {}  # (c, r), c >= r, internal order -> local name
    Hv = {}
    qname = {}  # public index of a q -> local name

    def add(table, key, name, expr):
        if expr is None:
            return
        if key in table:
            sink[-1].append(f"{name} += {expr}")
        else:
            sink[-1].append(f"{name} = {expr}")
            table[key] = name

    a = {0: "1.0"}  # angle row
    X = {0: None}  # origin Jacobian of the current link, previous link's frame
    Y = {0: None}
    out.append("gx = -gravity[0]")
    out.append("gy = -gravity[1]")
    T = 0
    sq_prev = sqd_prev = None
    gnext = None  # (x, y) of the next link's origin bias acceleration, set at the end of each link
    Xf = {}  # foreshortening: the origin Jacobian's x entries on the previous link's modal columns
    for i in range(n):
        m = modes[i]
        o = off[i]
        p = T + 1
        out.append(f"# link {i + 1}")
        be = let(f"be{i}", _sum(f"x[{i}]", sq_prev))
        dal = let(f"dal{i}", _sum(f"dal{i - 1}" if i else None, f"xd[{i}]", sqd_prev))
        cb, sb = f"cb{i}", f"sb{i}"
        if i == 0:
            out.append("if gx == 0.0 and gy == 0.0:")
            out.append(f"    {cb} = 1.0 + 0.0 * {be}")
            out.append(f"    {sb} = 0.0 * {be}")
            out.append("else:")
            out.append(f"    {cb} = np.cos({be})")
            out.append(f"    {sb} = np.sin({be})")
            gxp, gyp = "gx", "gy"
        else:
            let(cb, f"np.cos({be})")
            let(sb, f"np.sin({be})")
            gxp, gyp = gnext
        gxi = let(f"g{i}x", f"{cb} * {gxp} + {sb} * {gyp}")
        gyi = let(f"g{i}y", f"{cb} * {gyp} - {sb} * {gxp}")
        dal2 = let(f"dal2_{i}", f"{dal} * {dal}")
        c0i = let(f"c0_{i}", f"c0[{i}]")
        c1i = let(f"c1_{i}", f"c1[{i}]")
        jt = let(f"jt{i}", f"jtip[{i}]")
        li = let(f"l{i}", f"length[{i}]")
        q = [None if rigid else let(f"q{i}_{j}", f"x[{o + j}]") for j in range(m)]
        qd = [None if rigid else let(f"qd{i}_{j}", f"xd[{o + j}]") for j in range(m)]
        for j in range(m):
            qname[o + j] = q[j]
        vv = [let(f"v{i}_{j}", f"v[{i}, {j}]") for j in range(m)]
        sl = [let(f"sl{i}_{j}", f"slope[{i}, {j}]") for j in range(m)]
        tp = [let(f"tp{i}_{j}", f"tip[{i}, {j}]") for j in range(m)]
        vq = let(f"vq{i}", _sum(*[_mul(vv[j], q[j]) for j in range(m)]))
        vdq = let(f"vdq{i}", _sum(*[_mul(vv[j], qd[j]) for j in range(m)]))
        d = let(f"d{i}", _sum(*[_mul(tp[j], q[j]) for j in range(m)]))
        dd = let(f"dd{i}", _sum(*[_mul(tp[j], qd[j]) for j in range(m)]))
        sq = let(f"sq{i}", _sum(*[_mul(sl[j], q[j]) for j in range(m)]))
        sqd = let(f"sqd{i}", _sum(*[_mul(sl[j], qd[j]) for j in range(m)]))
        wq = [let(f"wq{i}_{j}", _sum(*[_mul(f"w[{i}, {j}, {k}]", q[k]) for k in range(m)])) for j in range(m)]
        qwq = let(f"qwq{i}", _sum(*[_mul(wq[j], q[j]) for j in range(m)]))
        qwdq = let(f"qwdq{i}", _sum(*[_mul(wq[j], qd[j]) for j in range(m)]))
        fs = _foreshortening_lines(i, m, fs_start[i], let) if fore else None  # garbage when off: read, unused
        for j in range(m):
            add(Hv, p + j, f"h{p + j}", _sum(_mul(gyi, vv[j]), ("-", _mul(dal2, wq[j])), _mul(f"damping[{o + j}]", qd[j])))
        if fs:
            with guard():
                for j in range(m):
                    add(Hv, p + j, f"h{p + j}", _sum(("-", _mul(gxi, fs["g0"][j])), _mul(dal2, fs["g1l"][j]),
                                                     _mul("2.0", _mul(dal, fs["hab"][j])), fs["hg"][j]))
        c1e, c2e, le = c1i, f"c2[{i}]", li
        if fs:  # the model's c1, c2, l when off; their foreshortened values when on
            c1e, c2e, le = f"c1e{i}", f"c2e{i}", f"le{i}"
            emit(f"{c1e} = {c1i}")
            emit(f"{c2e} = c2[{i}]")
            emit(f"{le} = {li}")
            with guard():
                emit(f"{c1e} = {c1i} - {fs['u0']}")
                emit(f"{c2e} = c2[{i}] - {fs['us']} + 0.25 * {fs['uu']}")
                emit(f"{le} = {li} - {fs['ul']}")
        caa = let(f"caa{i}", _sum(qwq, c2e, f"jhub[{i}]", f"jrot[{i}]", jt))
        grot = let(f"grot{i}", f"jrot[{i}] * (gear[{i}] - 1.0)")
        bx = let(f"bx{i}", _sum(_mul(c0i, gxi), ("-", _mul(dal2, c1e)), ("-", _mul("2.0", _mul(dal, vdq)))))
        by = let(f"by{i}", _sum(_mul(c0i, gyi), ("-", _mul(dal2, vq))))
        ba = let(f"ba{i}", _sum(_mul(c1e, gyi), ("-", _mul(vq, gxi)), _mul("2.0", _mul(dal, qwdq))))
        if fs:
            assert (bx, by, ba) == (f"bx{i}", f"by{i}", f"ba{i}")  # locals, not aliases
            with guard():
                uuh = let(f"uuh{i}", f"{fs['usd']} - 0.5 * {fs['uud']}")
                emit(f"{bx} = {bx} - {fs['u0dd']}")
                emit(f"{by} = {by} - {_mul('2.0', _mul(dal, fs['u0d']))}")
                emit(f"{ba} = {ba} + {fs['wgd']} - {_mul('2.0', _mul(dal, uuh))}")
        px, py, fx, fy, fa = {}, {}, {}, {}, {}
        Xn, Yn = {}, {}
        for r in range(p):
            px[r] = let(f"px{i}_{r}", _sum(_mul(cb, X[r]), _mul(sb, Y[r])))
            py[r] = let(f"py{i}_{r}", _sum(_mul(cb, Y[r]), ("-", _mul(sb, X[r]))))
        if Xf:
            with guard():  # the previous link's modal columns: the axial Jacobian -(G(l) q) of its tip
                for r, xq in Xf.items():
                    assert (px[r], py[r]) == (f"px{i}_{r}", f"py{i}_{r}") and X[r] is None
                    emit(f"{px[r]} = {px[r]} - {cb} * {xq}")
                    emit(f"{py[r]} = {py[r]} + {sb} * {xq}")
        for r in range(p):
            fx[r] = let(f"fx{i}_{r}", _sum(_mul(c0i, px[r]), ("-", _mul(vq, a[r]))))
            fy[r] = let(f"fy{i}_{r}", _sum(_mul(c0i, py[r]), _mul(c1e, a[r])))
            fa[r] = let(f"fa{i}_{r}", _sum(_mul(c1e, py[r]), ("-", _mul(vq, px[r])), _mul(caa, a[r])))
            Xn[r] = let(f"X{i}_{r}", _sum(px[r], ("-", _mul(d, a[r]))))
            Yn[r] = let(f"Y{i}_{r}", _sum(py[r], _mul(le, a[r])))
        faT = let(f"faT{i}", _sum(fa[T], grot))
        for c in range(p):
            fac = faT if c == T else fa[c]
            for r in range(c + 1):
                add(Mv, (c, r), f"m{c}_{r}", _sum(_mul(fx[c], px[r]), _mul(fy[c], py[r]), _mul(fac, a[r])))
            damp = f"damping[{i}] * xd[{i}]" if c == T else None
            add(Hv, c, f"h{c}", _sum(_mul(px[c], bx), _mul(py[c], by), _mul(a[c], ba), damp))
        add(Mv, (T, T), f"m{T}_{T}", _mul(grot, f"gear[{i}]"))
        for j in range(m):
            c = p + j
            s = let(f"s{i}_{j}", f"sv[{i}, {j}] + {jt} * {sl[j]}")
            for r in range(p):
                add(Mv, (c, r), f"m{c}_{r}", _sum(_mul(vv[j], py[r]), _mul(s, a[r])))
            for k in range(j + 1):
                add(Mv, (c, p + k), f"m{c}_{p + k}", f"w[{i}, {j}, {k}] + {jt} * {sl[j]} * {sl[k]}")
        if fs:
            with guard():
                for j in range(m):
                    c = p + j
                    for r in range(p):
                        add(Mv, (c, r), f"m{c}_{r}", _sum(_mul(fs["e"][j], a[r]), ("-", _mul(fs["g0"][j], px[r]))))
                    for k in range(j + 1):
                        add(Mv, (c, p + k), f"m{c}_{p + k}", fs["lam"][(j, k)])
        for r in range(p):
            X[r] = Xn[r]
            Y[r] = Yn[r]
        Xf = {}
        for j in range(m):
            a[p + j] = sl[j]
            X[p + j] = None
            Y[p + j] = tp[j]
            if fs:
                Xf[p + j] = fs["gl"][j]  # enters as -(G(l) q)_j
        T = p + m
        a[T] = "1.0"
        X[T] = None
        Y[T] = None
        gnext = (let(f"gn{i}x", _sum(gxi, ("-", _mul(dal2, le)), ("-", _mul("2.0", _mul(dal, dd))))),
                 let(f"gn{i}y", _sum(gyi, ("-", _mul(dal2, d)))))
        if fs:
            with guard():
                emit(f"{gnext[0]} = {gnext[0]} - {fs['ull']}")
                emit(f"{gnext[1]} = {gnext[1]} - {_mul('2.0', _mul(dal, fs['uld']))}")
        sq_prev, sqd_prev = sq, sqd
    if rigid:
        out.append("# M(theta, 0) and H(theta, dtheta, 0, 0) in the public order")
        for c in range(N):
            for r in range(c + 1):
                e = Mv.get((c, r)) or "0.0"
                out.append(f"M[{pub[c]}, {pub[r]}] = {e}")
                if r != c:
                    out.append(f"M[{pub[r]}, {pub[c]}] = {e}")
            out.append(f"H[{pub[c]}] = {Hv.get(c) or '0.0'}")
        return out
    out.append("# right-hand side tau - H - K x, internal order")
    rhs = {}
    for t in range(N):
        P = pub[t]
        if P < n:
            rhs[t] = let(f"b{t}", _sum(f"tau[{P}]", ("-", Hv.get(t))))
        else:
            kx = _sum(*[f"stiff[{P}, {c}] * {qname[c]}" for c in range(n, N)])
            rhs[t] = let(f"b{t}", f"-({_sum(Hv.get(t), kx)})")
    out.append("# L D L^T with the forward substitution: u = L D (lower), di = 1/D, z = D^-1 L^-1 b")
    Lv, Uv, z = {}, {}, {}
    oks = ["(cb0 == cb0)"]  # a NaN/inf theta_1 must fail even where it cannot reach M (no gravity)
    for i in range(N):
        for j in range(i):
            u = let(f"u{i}_{j}", _sum(Mv.get((i, j)), *[("-", _mul(Lv.get((i, k)), Uv.get((j, k)))) for k in range(j)]))
            Uv[(i, j)] = u
            Lv[(i, j)] = let(f"l{i}_{j}", _mul(u, f"di{j}"))
        dg = let(f"dg{i}", _sum(Mv.get((i, i)), *[("-", _mul(Lv.get((i, j)), Uv.get((i, j)))) for j in range(i)]))
        oks.append(f"({dg} > 0.0)")
        let(f"di{i}", f"1.0 / {dg}")
        y = let(f"y{i}", _sum(rhs[i], *[("-", _mul(Uv.get((i, j)), z[j])) for j in range(i)]))
        z[i] = let(f"z{i}", f"{y} * di{i}")
    out.append("# back substitution L^T s = z, scattered to the public order")
    xs = {}
    for i in range(N - 1, -1, -1):
        xs[i] = let(f"s{i}", _sum(z[i], *[("-", _mul(Lv.get((k, i)), xs[k])) for k in range(i + 1, N)]))
    for t in range(N):
        out.append(f"xdd[{pub[t]}] = {xs[t]}")
    out.append("ok = " + " & ".join(oks))
    return out


_ASSIGNED = re.compile(r"^\s*([A-Za-z_]\w*)\s*(?:=|\+=|-=)[^=]")
_IDENT = re.compile(r"(?<![\w.])[A-Za-z_]\w*")


def _shape_tag(modes) -> str:
    """``"2x3x1"`` for modes (2, 3, 1): names the generated code of a shape."""
    return "x".join(map(str, modes))


def _shape_test(modes) -> list:
    """The run-time test that selects the generated branch of the shape ``modes`` (conditions, to be joined by
    ``and``): the number of links, each link's mode count, the offsets and the state size."""
    n = len(modes)
    return ([f"n == {n}"] + [f"nmodes[{i}] == {m}" for i, m in enumerate(modes)]
            + [f"off[{i}] == {n + sum(modes[:i])}" for i in range(n)] + [f"x.shape[0] == {n + sum(modes)}"])


def _branch_locals(lines, modes, args):
    """``lines`` (the branch of the shape ``modes``) with every local they assign (but ``ok`` and the kernel's
    ``args``) renamed ``s{shape tag}_{name}`` (``s2x2_m0_0``).

    numba's SSA reconstruction visits the whole function once for every variable assigned more
    than once; the shapes' branches of one kernel assign the same names (``m0_0``, ``di1``, ...),
    which made them all such variables.  Names private to each branch leave only the accumulations
    (``+=``) and ``ok`` (the branches' result); the arithmetic is unchanged, token for token.
    """
    names = {m.group(1) for m in map(_ASSIGNED.match, lines) if m} - {"ok", *args}

    tag = "s" + _shape_tag(modes)

    def sub(m):
        return f"{tag}_{m.group(0)}" if m.group(0) in names else m.group(0)

    return [line if line.lstrip().startswith("#") else _IDENT.sub(sub, line) for line in lines]


def _fore_shapes(shapes, fore_shapes=None) -> tuple:
    """The shapes of ``shapes`` whose generated code holds the foreshortening terms: ``fore_shapes`` if given, else
    those in :data:`FORESHORTENING_MODES` and those that production does not specialise (a test's extra shapes)."""
    if fore_shapes is not None:
        return tuple(tuple(int(m) for m in modes) for modes in fore_shapes)
    shapes = tuple(tuple(int(m) for m in modes) for modes in shapes)
    return tuple(m for m in shapes if m in FORESHORTENING_MODES or m not in SPECIALISED_MODES)


@functools.lru_cache(maxsize=16)
def _accelerations_body(shapes=SPECIALISED_MODES, fore_shapes=None, generic=True) -> tuple:
    """The statements of the accelerations after their arguments are borrowed, at the indentation of a
    function body (four spaces): the shape test, a branch of generated code per shape in ``shapes`` (tuples of
    mode counts), the generic loops otherwise (the foreshortening terms in the branches of ``fore_shapes``: see
    :func:`_fore_shapes`).  They read the arguments by the names of ``_ARGS``, write
    ``xdd`` and set ``ok``; the plant step :data:`advance_k` pastes them into its RK4 stages.
    ``generic=False``: no generic loops, ``ok = False`` for any other arm (a kernel that serves its shapes only;
    the tests compile one for shapes that the production kernel does not specialise)."""
    if not generic and not shapes:
        raise ValueError("generic=False needs at least one shape")
    fore_shapes = _fore_shapes(shapes, fore_shapes)
    names = _ARGS.split(", ")
    src = ["    n = nmodes.shape[0]"]
    kw = "if"
    for modes in shapes:
        n = len(modes)
        fore = tuple(modes) in fore_shapes and sum(_fs_size(m) for m in modes) <= (WORK_ROWS - 8) * (n + sum(modes))
        cond = [] if fore else ["fore2.shape[0] == 0"]  # without foreshortening code: the generic loops for it
        src.append(f"    {kw} " + " and ".join(cond + _shape_test(modes)) + ":")
        lines = _branch_locals(_specialised_lines(tuple(modes), fore=fore), modes, names)
        src += ["        " + line for line in lines]
        kw = "elif"
    call = f"_accelerations_generic({_ARGS})" if generic else "False"
    src += ["    else:", f"        ok = {call}"] if shapes else [f"    ok = {call}"]
    return tuple(src)  # memoised (the plant step pastes the same statements): immutable


def _accelerations_source(shapes=SPECIALISED_MODES, name="accelerations_k", fore_shapes=None, generic=True) -> str:
    """Source of :func:`accelerations_k` (as function ``name``): a branch of generated
    code per shape in ``shapes`` (tuples of mode counts), the generic loops otherwise (none with
    ``generic=False``: see :func:`_accelerations_body`).  The branches of the shapes in ``fore_shapes``
    (default: :func:`_fore_shapes`) also hold the foreshortening terms, under a run-time test; the others serve
    arms without it only (the generic loops the others)."""
    src = ["@njit(**_OPTS)", f"def {name}({_ARGS}):", "    " + _ACCELERATIONS_DOC]
    src += [f"    {name} = _borrow({name})" for name in _ARGS.split(", ")]
    src += _accelerations_body(shapes, fore_shapes, generic)
    src += ["    return ok", ""]
    return "\n".join(src)


def _accelerations_kernel(shapes=SPECIALISED_MODES, cache=True, fore_shapes=None, generic=True):
    """A compiled kernel of the accelerations alone, specialised for ``shapes`` (see :func:`_accelerations_source`;
    ``generic=False``: without the generic loops, ``False`` for the arms of other shapes), with the arguments of
    :func:`accelerations_k`, callable from compiled code.  flexarm itself compiles these statements only inside the
    plant step (:data:`advance_k`); the tests build kernels for other shapes, the benchmarks the readable
    four-calls RK4.

    The generated code is attributed to this file, past its last line, so that
    numba's on-disk cache (keyed on the source file's stamp and on the bytecode)
    works; ``cache=False`` gives an uncached dispatcher whose compiled code can be
    inspected.  Only the production configuration's kernel is named ``accelerations_k``: numba's
    symbol names derive from the qualified name and a per-process counter, so two
    cached kernels of one name could collide when loaded into one process.
    """
    shapes = tuple(tuple(int(m) for m in modes) for modes in shapes)
    default_fore = _fore_shapes(shapes)
    fore_shapes = default_fore if fore_shapes is None else _fore_shapes(shapes, fore_shapes)
    if cache and shapes == SPECIALISED_MODES and fore_shapes == default_fore and generic:
        name = "accelerations_k"
    else:
        tag = "_".join(map(_shape_tag, shapes)) or "generic"
        if fore_shapes != default_fore:
            tag += "_fore_" + ("_".join(map(_shape_tag, fore_shapes)) or "generic")
        name = f"_accelerations_k_{tag}" + ("" if generic else "_only") + ("" if cache else "_uncached")
    ns = dict(globals(), _OPTS=dict(_OPTS, cache=cache))
    exec(compile("\n" * 100_000 + _accelerations_source(shapes, name, fore_shapes, generic), __file__, "exec"), ns)
    return ns[name]


def _advance_source(name: str) -> str:
    """Source of :func:`advance_k`: classical RK4 with the statements of the accelerations
    (:func:`_accelerations_body`: generated code per shape of :data:`SPECIALISED_MODES`, the generic loops
    otherwise) pasted into one loop over the four stages.

    A call of a separately compiled accelerations kernel passes ~30 arrays (each a struct of 7-9 words): the four
    calls' argument copies took about a third of the plant step's time (a profile of the compiled loop).
    numba's own inlining (``inline="always"``) deep-copies the IR of the generated dynamics for
    each inlining and took ~30 s per compilation.
    Pasted as text the dynamics are compiled once, inside this function, with the model's
    error model (``error_model="numpy"``).  The arithmetic of every stage is the same, operation for
    operation, as RK4 around four evaluations of the accelerations (stage 1 reads a copy of the state):
    the results are bitwise equal (``tests/test_simulation_kernels.py``, whose reference is that RK4
    written in NumPy around :func:`accelerations_k`).  With ``dt = 0`` every stage state is the state, each stage
    writes the accelerations at the state (``stage[2]`` the first) and the update adds zeros: :func:`accelerations_k`.
    """
    names = _ARGS.split(", ")
    arm = names[3:names.index("stiff")]
    body = ["    " + line for line in _accelerations_body()]  # body lines are indented 4: 8 in the loop
    src = [
        f"def {name}(x_state, xd_state, tau, dt, plant, stiff, bufs, stage, limits, rate_limit):",
        '    """One RK4 step of ``M xdd + H + K x = [tau; 0]`` with the torque held, then the divergence checks.',
        "",
        "    ``plant`` the tuple of arm arrays (``ArmArrays.dynamics_args()``), ``bufs`` (M, H, rhs, L, work),",
        "    ``stage`` a (6, N) scratch array; returns a status code (0: fine, 1-3: see flexarm.simulation._kernels).",
        '    """',
        f"    {', '.join(arm)} = borrow_all(plant)",
        "    M, H, rhs, L, work = borrow_all(bufs)",
        "    x_state, xd_state, tau, stiff, limits = _borrow(x_state), _borrow(xd_state), _borrow(tau), "
        "_borrow(stiff), _borrow(limits)",
        "    N = x_state.shape[0]",
        "    xs = _borrow(stage[0])",
        "    vs = _borrow(stage[1])",
        "    a1 = _borrow(stage[2])",
        "    a2 = _borrow(stage[3])",
        "    a3 = _borrow(stage[4])",
        "    a4 = _borrow(stage[5])",
        "    h2 = 0.5 * dt",
        "    ok_all = True",
        "    for rk_stage in range(4):",
        "        # velocities at stages: k1 = xd, k2 = xd + h/2 a1, k3 = xd + h/2 a2, k4 = xd + h a3",
        "        if rk_stage == 0:",
        "            for r in range(N):",
        "                xs[r] = x_state[r]",
        "                vs[r] = xd_state[r]",
        "        elif rk_stage == 1:",
        "            for r in range(N):",
        "                xs[r] = x_state[r] + h2 * xd_state[r]",
        "                vs[r] = xd_state[r] + h2 * a1[r]",
        "        elif rk_stage == 2:",
        "            for r in range(N):",
        "                xs[r] = x_state[r] + h2 * (xd_state[r] + h2 * a1[r])",
        "                vs[r] = xd_state[r] + h2 * a2[r]",
        "        else:",
        "            for r in range(N):",
        "                xs[r] = x_state[r] + dt * (xd_state[r] + h2 * a2[r])",
        "                vs[r] = xd_state[r] + dt * a3[r]",
        "        x = xs",
        "        xd = vs",
        "        xdd = _borrow(stage[2 + rk_stage])",
        "        # ---- the accelerations at (x, xd): the statements of _accelerations_body",
        *body,
        "        ok_all &= ok",
        "    h6 = dt / 6.0",
        "    for r in range(N):",
        "        v1 = xd_state[r]",
        "        v2 = xd_state[r] + h2 * a1[r]",
        "        v3 = xd_state[r] + h2 * a2[r]",
        "        v4 = xd_state[r] + dt * a3[r]",
        "        x_state[r] += h6 * (v1 + 2.0 * v2 + 2.0 * v3 + v4)",
        "        xd_state[r] += h6 * (a1[r] + 2.0 * a2[r] + 2.0 * a3[r] + a4[r])",
        "    if not ok_all:",
        "        return 3",
        "    for r in range(N):",
        "        if not (np.isfinite(x_state[r]) and np.isfinite(xd_state[r])):",
        "            return 1",
        "        if abs(x_state[r]) > limits[r] or abs(xd_state[r]) > rate_limit:",
        "            return 2",
        "    return 0",
        "",
    ]
    return "\n".join(src)


@functools.cache
def _own_text() -> bytes:
    """The bytes of this file (read once: the generated kernels' names hash it)."""
    with open(__file__, "rb") as f:
        return f.read()


def _generated_kernel(prefix: str, source, first_line: int, filename: str = __file__):
    """The dispatcher of ``source(name)`` (a generator of source text over this module's names), named ``prefix``
    plus a hash of that source and of this file: numba's on-disk cache checks only the stamp of the file a function
    is attributed to (``filename``, from ``first_line`` on, past its end), so an edit of the dynamics here gives a
    new name, hence no stale cached kernel, also for a kernel attributed to another module's file
    (:func:`flexarm.simulation._kernels.design_model_k`).  The dynamics kernels' options."""
    src = source(prefix)
    name = f"{prefix}_{hashlib.sha1(src.encode() + _own_text()).hexdigest()[:12]}"
    src = src.replace(f"def {prefix}(", f"def {name}(", 1)
    ns = dict(globals())
    exec(compile("\n" * first_line + src, filename, "exec"), ns)
    return njit(**_OPTS)(ns[name])


#: One RK4 step of Eq. 1 with the torque held, then the divergence checks: the plant step of every generated closed
#: loop (:mod:`flexarm.simulation._kernels` re-exports it) and, with ``dt = 0``, the accelerations of
#: :func:`accelerations_k` -- one compiled copy of the generated dynamics for both.  ``__name__`` carries a hash.
advance_k = _generated_kernel("advance_k", _advance_source, 300_000)


def accelerations_k(x, xd, tau, *args):
    """``xdd`` from ``M xdd + H + K x = [tau; 0]`` (Eq. 1) at the state ``(x, xd)``, written into the last argument;
    returns False if the mass matrix is not positive definite there (or the result is not finite).

    Arguments as the accelerations statements read them (:data:`_ARGS`): ``x, xd, tau``, the arm arrays
    (``ArmArrays.dynamics_args()``), ``stiff``, the scratch ``M, H, rhs, L, work`` and the output ``xdd`` (N,).
    Evaluated by the compiled plant step :data:`advance_k` with a step of zero length on copies of the state: its
    first stage computes exactly these statements at ``(x, xd)`` into ``stage[2]``, and the three others the same
    values again (every stage state is the state; the plant step has no branch for this case, so the closed loops'
    machine code is the same as without this use).  So
    :class:`flexarm.FlexibleArm` and the simulator share one compiled copy of the generated dynamics (their numbers
    bit for bit), and a process that has simulated compiles nothing more for this (a separate kernel of the same
    statements took ~19 CPU-s to compile).
    """
    *arm, stiff, M, H, rhs, L, work, xdd = args
    as_float = functools.partial(np.ascontiguousarray, dtype=np.float64)
    return accelerations_through_step(as_float(x), as_float(xd), as_float(tau), tuple(arm), stiff,
                                      (M, H, rhs, L, work), xdd)


def accelerations_through_step(x, xd, tau, plant, stiff, bufs, xdd) -> bool:
    """:func:`accelerations_k` with the arm arrays as the tuple ``plant`` (``ArmArrays.dynamics_args()``) and the
    scratch as ``bufs = (M, H, rhs, L, work)``: the plant step's own arguments.  ``x``, ``xd``, ``tau`` float64 and
    contiguous (the types the loops pass, so the call hits the plant step's compiled code); not changed (the step
    runs on copies: its update adds zeros, which would turn a -0.0 into 0.0)."""
    N = xdd.shape[0]
    stage = np.empty((6, N))
    status = advance_k(x.copy(), xd.copy(), tau, 0.0, plant, stiff, bufs, stage, np.full(N, np.inf), np.inf)
    xdd[:] = stage[2]
    return status == 0

_SLOW_ARGS = ("x, xd, nmodes, off, length, c0, c1, c2, jtip, jhub, jrot, gear, v, sv, w, tip, slope, gravity, damping, "
              "fore2, fore3, fore4, M, H, work")


@functools.lru_cache(maxsize=16)
def _slow_mass_bias_body(shapes=SPECIALISED_MODES) -> tuple:
    """The statements of :func:`slow_mass_bias_k` after its arguments are borrowed (function-body indentation):
    generated code per shape, :func:`mass_bias_k` otherwise.  They read the arguments by the names of
    ``_SLOW_ARGS`` and write ``M`` and ``H``; :func:`flexarm.simulation._kernels.design_model_k` pastes them."""
    src = ["    n = nmodes.shape[0]"]
    kw = "if"
    for modes in shapes:
        src.append(f"    {kw} " + " and ".join(_shape_test(modes)) + ":")
        lines = _branch_locals(_specialised_lines(tuple(modes), rigid=True), modes, _SLOW_ARGS.split(", "))
        src += ["        " + line for line in lines]
        kw = "elif"
    src += ["    else:", f"        mass_bias_k({_SLOW_ARGS})"]
    return tuple(src)


def _slow_mass_bias_source(shapes=SPECIALISED_MODES) -> str:
    """Source of :func:`slow_mass_bias_k`: generated code per shape, :func:`mass_bias_k` otherwise."""
    src = ["@njit(**_OPTS)", f"def slow_mass_bias_k({_SLOW_ARGS}):",
           '    """``M(theta, 0)`` and ``H(theta, dtheta, 0, 0)``: the undeformed arm (slow quantities, Eqs. 5-8).',
           "",
           "    ``x``, ``xd`` (N,) must hold the angles and joint rates with zero modal",
           "    coordinates and rates (only their first n entries are read by the generated",
           "    code); writes ``M`` (N, N) and ``H`` (N,) in the public order, as",
           "    :func:`mass_bias_k` does at that state.  The controller evaluates this on its",
           "    design model every control period (decoupling law, slow manifold).",
           '    """']
    src += [f"    {name} = _borrow({name})" for name in _SLOW_ARGS.split(", ")]
    src += _slow_mass_bias_body(shapes)
    src.append("")
    return "\n".join(src)


def _slow_mass_bias_kernel():
    ns = dict(globals())
    # attributed past the end of this file (after the accelerations kernels' lines) for numba's on-disk cache
    exec(compile("\n" * 200_000 + _slow_mass_bias_source(), __file__, "exec"), ns)
    return ns["slow_mass_bias_k"]


slow_mass_bias_k = _slow_mass_bias_kernel()


@njit(inline="always", **_OPTS)
def _foreshortening(fore, i, t, x, o, m):
    """``q^T fore[i, t] q / 2`` with ``q = x[o:o + m]`` (``t = 0``: the tip's u(l); ``t = 1``: ∫u dm)."""
    u = 0.0
    for j in range(m):
        g = 0.0
        for k in range(m):
            g += fore[i, t, j, k] * x[o + k]
        u += 0.5 * x[o + j] * g
    return u


@njit(cache=True)
def tip_positions_k(x, nmodes, off, length, tip, slope, fore2, out):
    """World positions of the tip of every link (n, 2) at configuration ``x``.

    ``o_{i+1} = o_i + R(alpha_i) [l_i - u_i(l_i), w_i(l_i)]`` with ``alpha_i`` the
    link-frame angle and the foreshortening ``u_i`` (zero unless ``fore2`` is non-empty).
    """
    n = nmodes.shape[0]
    fs = fore2.shape[0] > 0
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
        le = length[i]
        if fs:
            le = le - _foreshortening(fore2, i, 0, x, off[i], nmodes[i])
        ox += ca * le - sa * d
        oy += sa * le + ca * d
        out[i, 0] = ox
        out[i, 1] = oy
        alpha += ds


@njit(cache=True)
def potential_gravity_k(x, nmodes, off, length, c0, c1, v, tip, slope, gravity, fore2):
    """Gravitational potential energy ``-g . sum_i ∫ p dm`` of the whole arm (foreshortened if ``fore2`` is non-empty)."""
    n = nmodes.shape[0]
    fs = fore2.shape[0] > 0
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
        c1e = c1[i]
        le = length[i]
        if fs:
            c1e = c1e - _foreshortening(fore2, i, 1, x, off[i], nmodes[i])
            le = le - _foreshortening(fore2, i, 0, x, off[i], nmodes[i])
        cmx = c0[i] * ox + ca * c1e - sa * vq
        cmy = c0[i] * oy + sa * c1e + ca * vq
        vg -= gravity[0] * cmx + gravity[1] * cmy
        ox += ca * le - sa * d
        oy += sa * le + ca * d
        alpha += ds
    return vg


@njit(**_OPTS)
def quasi_static_deflection_k(M, H, tau_s, K_inv, L, acc, rhs_q, qs):
    """Deflection on the slow manifold, Eq. (7) times ``mu^2``, from the slow quantities of the design model.

    ``q_s = -K^-1 [M_qtheta M_thetatheta^-1 (tau_s - H_theta) + H_q]`` with ``M`` (N, N) and
    ``H`` (N,) at ``(theta, dtheta, q = 0, dq = 0)`` (the ",s" quantities), ``K_inv`` (nq, nq)
    the inverse of the modal stiffness; the block-inverse identity
    ``N_qq^-1 N_thetaq^T = -M_qtheta M_thetatheta^-1`` turns Eq. (7) into this form.  This is
    the code of :func:`flexarm.model.timescale.quasi_static_deflection` and of the fast law's
    boundary-layer correction in the simulator.  ``L`` (n, n), ``acc`` (n,), ``rhs_q`` (nq,)
    scratch; writes ``qs`` (nq,).  Returns False if ``M_thetatheta`` is not positive definite.
    """
    M, H, tau_s, K_inv = _borrow(M), _borrow(H), _borrow(tau_s), _borrow(K_inv)
    L, acc, rhs_q, qs = _borrow(L), _borrow(acc), _borrow(rhs_q), _borrow(qs)
    n = tau_s.shape[0]
    nq = qs.shape[0]
    for i in range(n):
        acc[i] = tau_s[i] - H[i]
    # slow joint acceleration M_tt^-1 (tau_s - H_theta), then M_qtheta times it plus H_q
    ok = _cholesky_solve(M[:n, :n], acc, L, acc)
    for j in range(nq):
        s = H[n + j]
        for i in range(n):
            s += M[n + j, i] * acc[i]
        rhs_q[j] = s
    for j in range(nq):
        s = 0.0
        for m in range(nq):
            s -= K_inv[j, m] * rhs_q[m]
        qs[j] = s
    return ok
