"""[simulation] Compiled closed loop: plant (Eq. 1), RK4, TD, ESO, PD/NPD, decoupling law, LQR + BLC.

Private module; :func:`flexarm.simulate` is the wrapper and
:mod:`flexarm.simulation._reference` the plain-Python loop of the same maths.
Everything here takes arrays and writes into preallocated outputs.

Sampled-data loop, at step ``k`` (``t_k = k dt``):

1. if ``k`` is a control instant (every ``control_every`` steps): measure
   ``theta(t_k)`` and the design model's modal coordinates ``q_d = C_q q``,
   update the controller and hold ``tau = tau_s + tau_f`` for one control period;
2. if ``k`` is a save instant: store the state and the held controller signals;
3. advance the plant one RK4 step with ``tau`` held; check for divergence.

Status codes: 0 finished, 1 state not finite, 2 state beyond its limit,
3 plant mass matrix not positive definite, 4 design-model mass matrix not
positive definite.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..model._kernels import WORK_ROWS, _borrow, accelerations_k, cholesky_solve_k, slow_mass_bias_k
from ..control._kernels import eso_step_euler_k, eso_step_zoh_k, td_step_k, virtual_control_k

STATUS_MESSAGES = {
    1: "the state became non-finite",
    2: "the state exceeded its divergence limit",
    3: "the plant mass matrix lost positive definiteness",
    4: "the design-model mass matrix lost positive definiteness",
}


@njit(inline="always")
def _borrow_arm(a):
    """The 20 arm arrays of ``ArmArrays.dynamics_args()`` as borrowed views (no reference counting)."""
    return (_borrow(a[0]), _borrow(a[1]), _borrow(a[2]), _borrow(a[3]), _borrow(a[4]), _borrow(a[5]), _borrow(a[6]),
            _borrow(a[7]), _borrow(a[8]), _borrow(a[9]), _borrow(a[10]), _borrow(a[11]), _borrow(a[12]),
            _borrow(a[13]), _borrow(a[14]), _borrow(a[15]), _borrow(a[16]), _borrow(a[17]), _borrow(a[18]),
            _borrow(a[19]))


@njit(inline="always")
def _borrow_bufs(b):
    """The solver buffers (M, H, rhs, L, work) as borrowed views."""
    return (_borrow(b[0]), _borrow(b[1]), _borrow(b[2]), _borrow(b[3]), _borrow(b[4]))


@njit(cache=True)
def rk4_step_k(x, xd, tau, dt, plant, stiff, bufs, stage):
    """One classical RK4 step of ``M xdd + H + K x = [tau; 0]`` in place on ``x, xd``.

    ``plant`` is the tuple of arm arrays, ``bufs`` the tuple (M, H, rhs, L, work),
    ``stage`` a (10, N) scratch array.  Returns False if the mass matrix is not
    positive definite at a stage.
    """
    # borrowed views (no reference counting) of everything passed on 4 times per step
    (nm, off, ln, c0, c1, c2, jt, jh, jr, gr, v, sv, w, tip, sl, g, damp, f2, f3, f4) = _borrow_arm(plant)
    M, H, rhs, L, work = _borrow_bufs(bufs)
    x, xd, tau, stiff = _borrow(x), _borrow(xd), _borrow(tau), _borrow(stiff)
    N = x.shape[0]
    xs = _borrow(stage[0])
    vs = _borrow(stage[1])
    a1 = _borrow(stage[2])
    a2 = _borrow(stage[3])
    a3 = _borrow(stage[4])
    a4 = _borrow(stage[5])
    ok = accelerations_k(x, xd, tau, nm, off, ln, c0, c1, c2, jt, jh, jr, gr, v, sv, w, tip, sl, g, damp, f2, f3, f4, stiff, M, H, rhs, L, work, a1)
    h2 = 0.5 * dt
    for r in range(N):
        xs[r] = x[r] + h2 * xd[r]
        vs[r] = xd[r] + h2 * a1[r]
    ok &= accelerations_k(xs, vs, tau, nm, off, ln, c0, c1, c2, jt, jh, jr, gr, v, sv, w, tip, sl, g, damp, f2, f3, f4, stiff, M, H, rhs, L, work, a2)
    # velocities at stages: k1 = xd, k2 = xd + h/2 a1, k3 = xd + h/2 a2, k4 = xd + h a3
    for r in range(N):
        xs[r] = x[r] + h2 * (xd[r] + h2 * a1[r])
        vs[r] = xd[r] + h2 * a2[r]
    ok &= accelerations_k(xs, vs, tau, nm, off, ln, c0, c1, c2, jt, jh, jr, gr, v, sv, w, tip, sl, g, damp, f2, f3, f4, stiff, M, H, rhs, L, work, a3)
    for r in range(N):
        xs[r] = x[r] + dt * (xd[r] + h2 * a2[r])
        vs[r] = xd[r] + dt * a3[r]
    ok &= accelerations_k(xs, vs, tau, nm, off, ln, c0, c1, c2, jt, jh, jr, gr, v, sv, w, tip, sl, g, damp, f2, f3, f4, stiff, M, H, rhs, L, work, a4)
    h6 = dt / 6.0
    for r in range(N):
        v1 = xd[r]
        v2 = xd[r] + h2 * a1[r]
        v3 = xd[r] + h2 * a2[r]
        v4 = xd[r] + dt * a3[r]
        x[r] += h6 * (v1 + 2.0 * v2 + 2.0 * v3 + v4)
        xd[r] += h6 * (a1[r] + 2.0 * a2[r] + 2.0 * a3[r] + a4[r])
    return ok


@njit(cache=True)
def controller_step_k(
    k_ctrl, theta_m, dtheta_m, qd_m, dqd_true, ref_pos, ref_vel, ref_acc,
    design, d_stiff_inv, ipar, fpar, kp, kd, tkp, tkd, ap, dp, ad, dd, td_par,
    eso_Phi, eso_Gamma, eso_gain, eso_b0, Kf_table, Kf_work, td_state, eso_state, u_prev, y_prev, qtd_state,
    dbufs, cwork, tau_s, tau_f, td_out, tau_max, tau_rate, tau_app, dtau,
):
    """Controller update at one control instant; writes ``tau_s``, ``tau_f``, ``td_out`` (n, 3).

    ``Kf_table`` is ``(G, n, 2 nq)``: one fast gain (``G = 1``) or a schedule over
    ``theta_2 in [0, 2 pi)`` interpolated linearly and periodically into ``Kf_work``.

    Actuator limits (``ipar[7] = 1``, :mod:`flexarm.simulation.actuation`): ``tau_app`` holds
    the torque applied in the previous period on entry and the new applied torque
    on return.  With ``eso_input = "applied"`` (``ipar[6] = 0``) the controller is
    limit-aware: the slow torque is limited before the boundary-layer correction
    uses it, and the ESO's next input is the virtual control actually applied,
    ``M_tt^-1 (tau_a - tau_f)``.  Without limits ``tau_app = tau_s + tau_f``.

    ``ipar`` = [slow_kind (0 ADRC, 1 PD), feedback (0 PD, 1 NPD), eso_kind (0 ZOH, 1 Euler),
    use_fast, use_blc, rate_kind (0 TD, 1 true)]; ``fpar`` = [Tc, mu, rate_td_r, rate_td_h0].
    Returns False if the design model's mass matrix is not positive definite.
    """
    (nm, off, ln, c0, c1, c2, jt, jh, jr, gr, v, sv, w, tip, sl, g, damp, f2, f3, f4) = _borrow_arm(design)
    M, H, rhs, L, work = _borrow_bufs(dbufs)
    theta_m, dtheta_m, qd_m, dqd_true = _borrow(theta_m), _borrow(dtheta_m), _borrow(qd_m), _borrow(dqd_true)
    ref_pos, ref_vel, ref_acc, d_stiff_inv = _borrow(ref_pos), _borrow(ref_vel), _borrow(ref_acc), _borrow(d_stiff_inv)
    ipar, fpar, kp, kd, tkp, tkd = _borrow(ipar), _borrow(fpar), _borrow(kp), _borrow(kd), _borrow(tkp), _borrow(tkd)
    ap, dp, ad, dd, td_par = _borrow(ap), _borrow(dp), _borrow(ad), _borrow(dd), _borrow(td_par)
    eso_Phi, eso_Gamma, eso_gain, eso_b0 = _borrow(eso_Phi), _borrow(eso_Gamma), _borrow(eso_gain), _borrow(eso_b0)
    td_state, eso_state, u_prev, y_prev = _borrow(td_state), _borrow(eso_state), _borrow(u_prev), _borrow(y_prev)
    qtd_state, cwork, tau_s, tau_f, td_out = _borrow(qtd_state), _borrow(cwork), _borrow(tau_s), _borrow(tau_f), _borrow(td_out)
    tau_max, tau_rate, tau_app, dtau = _borrow(tau_max), _borrow(tau_rate), _borrow(tau_app), _borrow(dtau)
    n = theta_m.shape[0]
    nqd = qd_m.shape[0]
    Nd = n + nqd
    slow_kind = ipar[0]
    fb_kind = ipar[1]
    eso_kind = ipar[2]
    use_fast = ipar[3]
    use_blc = ipar[4]
    rate_kind = ipar[5]
    Tc = fpar[0]
    mu = fpar[1]
    xs = _borrow(cwork[0])
    vs = _borrow(cwork[1])
    u = _borrow(cwork[2])
    rate_est = _borrow(cwork[3])
    esow = _borrow(cwork[4])
    qs = _borrow(cwork[5])
    acc = _borrow(cwork[6])
    # design model at the measured angles, q = 0 (slow quantities), with the rate estimate
    if slow_kind == 0:
        for i in range(n):
            # TD cascade on the desired trajectory (section 3.1)
            td_step_k(_borrow(td_state[i, 0:2]), ref_pos[k_ctrl, i], td_par[i, 0], td_par[i, 1], Tc)
            td_step_k(_borrow(td_state[i, 2:4]), td_state[i, 1], td_par[i, 2], td_par[i, 3], Tc)
            td_out[i, 0] = td_state[i, 0]
            td_out[i, 1] = td_state[i, 1]
            td_out[i, 2] = td_state[i, 3]
            # ESO fed the measured angle and the virtual control actually applied
            if eso_kind == 0:
                eso_step_zoh_k(_borrow(eso_state[i]), theta_m[i], u_prev[i], _borrow(eso_Phi[i]), _borrow(eso_Gamma[i]),
                               _borrow(eso_gain[i]), esow)
            else:
                eso_step_euler_k(_borrow(eso_state[i]), y_prev[i], u_prev[i], _borrow(eso_gain[i]), eso_b0[i], Tc, esow)
            y_prev[i] = theta_m[i]
            rate_est[i] = eso_state[i, 1]
    else:
        for i in range(n):
            td_out[i, 0] = ref_pos[k_ctrl, i]
            td_out[i, 1] = ref_vel[k_ctrl, i]
            td_out[i, 2] = ref_acc[k_ctrl, i]
            rate_est[i] = dtheta_m[i]
    for r in range(Nd):
        xs[r] = 0.0
        vs[r] = 0.0
    for i in range(n):
        xs[i] = theta_m[i]
        vs[i] = rate_est[i]
    slow_mass_bias_k(xs, vs, nm, off, ln, c0, c1, c2, jt, jh, jr, gr, v, sv, w, tip, sl, g, damp, f2, f3, f4, M, H, work)
    if slow_kind == 0:
        for i in range(n):
            x3 = eso_state[i, 2]
            u[i] = virtual_control_k(fb_kind, td_out[i, 0], td_out[i, 1], td_out[i, 2], eso_state[i, 0], eso_state[i, 1],
                                     x3, kp[i], kd[i], ap[i], dp[i], ad[i], dd[i])
        # decoupling law tau_s = M_thetatheta,s u (section 3.1)
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += M[i, j] * u[j]
            tau_s[i] = s
            u_prev[i] = u[i]
    else:
        for i in range(n):
            tau_s[i] = tkp[i] * (ref_pos[k_ctrl, i] - theta_m[i]) + tkd[i] * (ref_vel[k_ctrl, i] - dtheta_m[i])
    act_on = ipar[7] == 1
    aware = act_on and ipar[6] == 0
    if aware:
        # limit-aware: the slow torque within the actuator's reach before the BLC uses it
        for i in range(n):
            lim = _limit_torque(tau_s[i], tau_app[i], tau_max[i], tau_rate[i] * Tc)
            dtau[i] = lim - tau_s[i]
            tau_s[i] = lim
    for i in range(n):
        tau_f[i] = 0.0
    if use_fast == 1:
        G = Kf_table.shape[0]
        if G == 1:
            Kf = _borrow(Kf_table[0])
        else:
            # gain schedule over theta_2 (controllers.scheduled_gain)
            Kf = _borrow(Kf_work)
            two_pi = 2.0 * np.pi
            pos = (theta_m[1] % two_pi) / two_pi * G
            fl = np.floor(pos)
            wgt = pos - fl
            g0 = int(fl) % G
            g1 = (g0 + 1) % G
            for i in range(n):
                for c in range(2 * nqd):
                    Kf[i, c] = (1.0 - wgt) * Kf_table[g0, i, c] + wgt * Kf_table[g1, i, c]
        # rate of the measured deflections
        for j in range(nqd):
            if rate_kind == 0:
                td_step_k(_borrow(qtd_state[j]), qd_m[j], fpar[2], fpar[3], Tc)
                rate_est[n + j] = qtd_state[j, 1]
            else:
                rate_est[n + j] = dqd_true[j]
        # slow manifold q_s = -K^-1 [M_qtheta M_tt^-1 (tau_s - H_theta) + H_q]   (Eq. 7, see controllers.py)
        for j in range(nqd):
            qs[j] = 0.0
        if use_blc == 1:
            for i in range(n):
                rhs[i] = tau_s[i] - H[i]
            ok = cholesky_solve_k(_borrow(M[:n, :n]), _borrow(rhs[:n]), _borrow(L[:n, :n]), _borrow(acc[:n]))
            if not ok:
                return False
            for j in range(nqd):
                s = H[n + j]
                for i in range(n):
                    s += M[n + j, i] * acc[i]
                rhs[n + j] = s
            for j in range(nqd):
                s = 0.0
                for l in range(nqd):
                    s -= d_stiff_inv[j, l] * rhs[n + l]
                qs[j] = s
        inv_mu2 = 1.0 / (mu * mu)
        inv_mu = 1.0 / mu
        for i in range(n):
            s = 0.0
            for j in range(nqd):
                s += Kf[i, j] * (qd_m[j] - qs[j]) * inv_mu2 + Kf[i, nqd + j] * rate_est[n + j] * inv_mu
            tau_f[i] = -s
    if act_on:
        for i in range(n):
            cmd = tau_s[i] + tau_f[i]
            a = _limit_torque(cmd, tau_app[i], tau_max[i], tau_rate[i] * Tc)
            tau_app[i] = a
            if aware:
                dtau[i] += a - cmd
        if aware and slow_kind == 0:
            # the ESO's next input: the virtual control actually applied, u + M_tt^-1 (tau_a - tau_f - M_tt u)
            ok = cholesky_solve_k(_borrow(M[:n, :n]), dtau, _borrow(L[:n, :n]), dtau)
            if not ok:
                return False
            for i in range(n):
                u_prev[i] += dtau[i]
    else:
        for i in range(n):
            tau_app[i] = tau_s[i] + tau_f[i]
    return True


@njit(inline="always")
def _limit_torque(cmd, prev, tau_max, step_max):
    """Rate limit (``|tau - prev| <= step_max``) then saturation (``|tau| <= tau_max``); NaN passes as NaN."""
    a = cmd
    if a - prev > step_max:
        a = prev + step_max
    elif a - prev < -step_max:
        a = prev - step_max
    if a > tau_max:
        a = tau_max
    elif a < -tau_max:
        a = -tau_max
    return a


@njit(cache=True, nogil=True)
def closed_loop_k(
    plant, p_stiff, design, d_stiff_inv, Cq, ipar, fpar, kp, kd, tkp, tkd, ap, dp, ad, dd, td_par,
    eso_Phi, eso_Gamma, eso_gain, eso_b0, eso_x0, Kf_table, ref_pos, ref_vel, ref_acc, x, xd, dt, n_steps, control_every,
    save_every, limits, rate_limit, noise_theta, noise_q, tau_max, tau_rate,
    out_t, out_x, out_xd, out_td, out_eso, out_taus, out_tauf, out_tau, out_thm, out_qm,
):
    """Run the sampled-data closed loop for ``n_steps`` RK4 steps.

    ``ipar`` = [slow_kind, feedback, eso_kind, use_fast, use_blc, rate_kind,
    eso_input (0 applied, 1 commanded), actuator limits on, delay (samples)];
    ``fpar`` = [Tc, mu, rate_td_r, rate_td_h0, encoder quantum (0 = off)].
    ``noise_theta`` ``(K or 0, n)`` and ``noise_q`` ``(K or 0, nq)`` are the
    sensor noise samples of the ``K`` control instants (:mod:`flexarm.simulation.sensing`);
    ``tau_max``, ``tau_rate`` the actuator limits (:mod:`flexarm.simulation.actuation`).

    Returns ``(status, step)``: ``status`` 0 on success, else a code of
    :data:`STATUS_MESSAGES` and the step at which the run stopped; saved rows up
    to that step are valid.
    """
    n = tkp.shape[0]
    Np = x.shape[0]
    nqd = Cq.shape[0]
    nqp = Np - n
    Nd = n + nqd
    ne = eso_Phi.shape[1]
    delay = ipar[8]
    quantum = fpar[4]
    # plant buffers
    pb = (np.empty((Np, Np)), np.empty(Np), np.empty(Np), np.empty((Np, Np)), np.empty((WORK_ROWS, Np)))
    stage = np.empty((10, Np))
    db = (np.empty((Nd, Nd)), np.empty(Nd), np.empty(Nd), np.empty((Nd, Nd)), np.empty((WORK_ROWS, Nd)))
    cwork = np.zeros((7, max(Nd, ne)))
    td_state = np.zeros((n, 4))
    eso_state = np.zeros((n, ne))
    u_prev = np.zeros(n)
    y_prev = np.zeros(n)
    qtd_state = np.zeros((nqd, 2))
    theta_m = np.empty(n)
    dtheta_m = np.empty(n)
    qd_m = np.empty(nqd)
    dqd_m = np.empty(nqd)
    # measurement ring buffer for the delay: rows theta, dtheta, q, dq of the last delay + 1 instants
    ring = np.zeros((delay + 1, 2 * Nd))
    tau = np.zeros(n)
    tau_s = np.zeros(n)
    tau_f = np.zeros(n)
    dtau = np.zeros(n)
    Kf_work = np.zeros((n, 2 * nqd))
    td_out = np.zeros((n, 3))
    for i in range(n):
        td_state[i, 0] = ref_pos[0, i]
        for j in range(ne):
            eso_state[i, j] = eso_x0[i, j]
        y_prev[i] = x[i]
    for j in range(nqd):
        s = 0.0
        for l in range(nqp):
            s += Cq[j, l] * x[n + l]
        qtd_state[j, 0] = s
    # borrowed views (no reference counting in the hot loop); the owners live until return
    plant_b, design_b = _borrow_arm(plant), _borrow_arm(design)
    pb_b, db_b = _borrow_bufs(pb), _borrow_bufs(db)
    stage_b, cwork_b, td_state_b, eso_state_b = _borrow(stage), _borrow(cwork), _borrow(td_state), _borrow(eso_state)
    u_prev_b, y_prev_b, qtd_state_b = _borrow(u_prev), _borrow(y_prev), _borrow(qtd_state)
    theta_b, dtheta_b, qd_b, dqd_b = _borrow(theta_m), _borrow(dtheta_m), _borrow(qd_m), _borrow(dqd_m)
    tau_b, tau_s_b, tau_f_b, td_out_b = _borrow(tau), _borrow(tau_s), _borrow(tau_f), _borrow(td_out)
    x_b, xd_b, p_stiff_b, kfw_b, dtau_b = _borrow(x), _borrow(xd), _borrow(p_stiff), _borrow(Kf_work), _borrow(dtau)
    # the loop's own array arguments too: passed on to controller_step_k every sample, they would
    # otherwise be reference-counted (atomic increments/decrements) at each call
    ref_pos, ref_vel, ref_acc, d_stiff_inv = _borrow(ref_pos), _borrow(ref_vel), _borrow(ref_acc), _borrow(d_stiff_inv)
    ipar, fpar, kp, kd, tkp, tkd = _borrow(ipar), _borrow(fpar), _borrow(kp), _borrow(kd), _borrow(tkp), _borrow(tkd)
    ap, dp, ad, dd, td_par = _borrow(ap), _borrow(dp), _borrow(ad), _borrow(dd), _borrow(td_par)
    eso_Phi, eso_Gamma, eso_gain, eso_b0 = _borrow(eso_Phi), _borrow(eso_Gamma), _borrow(eso_gain), _borrow(eso_b0)
    Kf_table, tau_max, tau_rate, Cq = _borrow(Kf_table), _borrow(tau_max), _borrow(tau_rate), _borrow(Cq)
    noise_theta, noise_q, limits = _borrow(noise_theta), _borrow(noise_q), _borrow(limits)
    n_nt = noise_theta.shape[0]
    n_nq = noise_q.shape[0]
    k_ctrl = 0
    row = 0
    for k in range(n_steps + 1):
        if k % control_every == 0:
            # sensors (flexarm.simulation.sensing): quantise, add noise, then delay
            for i in range(n):
                th = x[i]
                if quantum > 0.0:
                    th = quantum * np.floor(th / quantum + 0.5)
                if n_nt > 0:
                    th += noise_theta[k_ctrl, i]
                theta_m[i] = th
                dtheta_m[i] = xd[i]
            for j in range(nqd):
                s = 0.0
                sd = 0.0
                for l in range(nqp):
                    s += Cq[j, l] * x[n + l]
                    sd += Cq[j, l] * xd[n + l]
                if n_nq > 0:
                    s += noise_q[k_ctrl, j]
                qd_m[j] = s
                dqd_m[j] = sd
            if delay > 0:
                slot = k_ctrl % (delay + 1)
                for i in range(n):
                    ring[slot, i] = theta_m[i]
                    ring[slot, Nd + i] = dtheta_m[i]
                for j in range(nqd):
                    ring[slot, n + j] = qd_m[j]
                    ring[slot, Nd + n + j] = dqd_m[j]
                src = (k_ctrl - delay) % (delay + 1) if k_ctrl >= delay else 0
                for i in range(n):
                    theta_m[i] = ring[src, i]
                    dtheta_m[i] = ring[src, Nd + i]
                for j in range(nqd):
                    qd_m[j] = ring[src, n + j]
                    dqd_m[j] = ring[src, Nd + n + j]
            ok = controller_step_k(
                k_ctrl, theta_b, dtheta_b, qd_b, dqd_b, ref_pos, ref_vel, ref_acc, design_b, d_stiff_inv, ipar, fpar,
                kp, kd, tkp, tkd, ap, dp, ad, dd, td_par, eso_Phi, eso_Gamma, eso_gain, eso_b0, Kf_table, kfw_b,
                td_state_b, eso_state_b, u_prev_b, y_prev_b, qtd_state_b, db_b, cwork_b, tau_s_b, tau_f_b, td_out_b,
                tau_max, tau_rate, tau_b, dtau_b,
            )
            if not ok:
                return 4, k
            k_ctrl += 1
        if k % save_every == 0:
            out_t[row] = k * dt
            for r in range(Np):
                out_x[row, r] = x[r]
                out_xd[row, r] = xd[r]
            for i in range(n):
                out_taus[row, i] = tau_s[i]
                out_tauf[row, i] = tau_f[i]
                out_tau[row, i] = tau[i]
                out_thm[row, i] = theta_m[i]
                for j in range(3):
                    out_td[row, i, j] = td_out[i, j]
                for j in range(ne):
                    out_eso[row, i, j] = eso_state[i, j]
            for j in range(nqd):
                out_qm[row, j] = qd_m[j]
            row += 1
        if k == n_steps:
            break
        ok = rk4_step_k(x_b, xd_b, tau_b, dt, plant_b, p_stiff_b, pb_b, stage_b)
        if not ok:
            return 3, k + 1
        for r in range(Np):
            if not (np.isfinite(x[r]) and np.isfinite(xd[r])):
                return 1, k + 1
            if abs(x[r]) > limits[r] or abs(xd[r]) > rate_limit:
                return 2, k + 1
    return 0, n_steps
