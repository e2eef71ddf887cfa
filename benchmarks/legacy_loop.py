"""[benchmarks] The closed loop as it was before the controller contract (commit cda1edd), kept verbatim but for the two rotor arrays (jrot, gear) added to the arm arrays since.

Its dynamics kernel is built here by the kernel factory (``accelerations_k`` below).

Used only by ``benchmarks/bench_simulation.py`` (old and new loop side by side in one process) and
``benchmarks/compare_legacy_loop.py`` (states and torques of the paper's schemes to 1e-12).

Original docstring: compiled closed loop: plant (Eq. 1), RK4, TD, ESO, PD/NPD, decoupling law, LQR + BLC.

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

from flexarm.model._kernels import WORK_ROWS, _accelerations_kernel, _borrow, cholesky_solve_k, slow_mass_bias_k
from flexarm.control._kernels import eso_step_euler_k, eso_step_zoh_k, td_step_k, virtual_control_k

# the dynamics as the kernel of their own that this loop called (flexarm's accelerations_k is now the plant step with
# a zero step; the factory builds the separately compiled kernel of the same statements)
accelerations_k = _accelerations_kernel()

STATUS_MESSAGES = {
    1: "the state became non-finite",
    2: "the state exceeded its divergence limit",
    3: "the plant mass matrix lost positive definiteness",
    4: "the design-model mass matrix lost positive definiteness",
}


@njit(inline="always")
def _borrow_arm(a):
    """The 20 arm arrays of ``ArmArrays.dynamics_args()`` (incl. the rotor arrays) as borrowed views (no reference counting)."""
    return (_borrow(a[0]), _borrow(a[1]), _borrow(a[2]), _borrow(a[3]), _borrow(a[4]), _borrow(a[5]), _borrow(a[6]),
            _borrow(a[7]), _borrow(a[8]), _borrow(a[9]), _borrow(a[10]), _borrow(a[11]), _borrow(a[12]),
            _borrow(a[13]), _borrow(a[14]), _borrow(a[15]), _borrow(a[16]), _borrow(a[17]),
            _borrow(a[18]), _borrow(a[19]))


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


# ----------------------------------------------------------------------------- legacy prepare (loop.py at cda1edd)
import numpy as np  # noqa: E402
from dataclasses import dataclass  # noqa: E402

from flexarm._validation import integer_at_least, positive  # noqa: E402
from flexarm.control import LinearESO  # noqa: E402
from flexarm.control.trajectories import Trajectory  # noqa: E402
from flexarm.simulation.actuation import Actuators  # noqa: E402
from flexarm.simulation.sensing import Sensors  # noqa: E402


def measurement_matrix(design, plant) -> np.ndarray:
    """Map the plant's modal coordinates to the design model's: ``q_d = C_q q_p``.

    The strain-gauge reconstruction is modelled as the least-squares fit of the
    design model's mode shapes to the plant's deflection along each link,
    ``C_q = (∫ Phi_d Phi_d^T ds)^-1 ∫ Phi_d Phi_p^T ds``; identity when the
    plant is the design model (same shapes), a projection when the plant has
    more modes or other parameters.
    """
    if design.n_joints != plant.n_joints:
        raise ValueError(f"plant must have the design model's {design.n_joints} joints, got {plant.n_joints}")
    C = np.zeros((design.n_modes, plant.n_modes))
    ad, ap = design.arrays, plant.arrays
    n = design.n_joints
    for i in range(n):
        md, mp = design.mode_shapes[i], plant.mode_shapes[i]
        # fit on the design link's span; a plant link of another length is compared at the same s / l
        s, w = md.quadrature()
        phd = md.shape(s)
        php = mp.shape(s * mp.length / md.length)
        G = (phd * w) @ phd.T
        B = (phd * w) @ php.T
        od, op = ad.off[i] - n, ap.off[i] - n
        C[od:od + md.count, op:op + mp.count] = np.linalg.solve(G, B)
    return C


#: Names of the arguments of the compiled loop :func:`flexarm.simulation._kernels.closed_loop_k`, in order.
LOOP_ARGUMENTS = (
    "plant", "p_stiff", "design", "d_stiff_inv", "Cq", "ipar", "fpar", "kp", "kd", "tkp", "tkd", "ap", "dp", "ad", "dd",
    "td_par", "eso_Phi", "eso_Gamma", "eso_gain", "eso_b0", "eso_x0", "Kf_table", "ref_pos", "ref_vel", "ref_acc", "x",
    "xd", "dt", "n_steps", "control_every", "save_every", "limits", "rate_limit", "noise_theta", "noise_q", "tau_max",
    "tau_rate", "out_t", "out_x", "out_xd", "out_td", "out_eso", "out_taus", "out_tauf", "out_tau", "out_thm", "out_qm",
)


@dataclass(frozen=True)
class LoopSetup:
    """Everything the compiled loop needs, in arrays (built by :func:`prepare`).

    ``args`` is the argument tuple of the compiled loop, in the order of
    :data:`LOOP_ARGUMENTS`; :meth:`arg` fetches one by name.
    """

    args: tuple
    n_steps: int
    n_saved: int
    control_period: float
    plant: object
    controller: object
    trajectory: object
    dt: float
    control_every: int
    save_every: int
    sensors: Sensors = Sensors()
    actuators: Actuators = Actuators()

    def arg(self, name: str):
        """The loop argument called ``name`` (see :data:`LOOP_ARGUMENTS`)."""
        return self.args[LOOP_ARGUMENTS.index(name)]


def _design_tuple(arm):
    return tuple(arm.arrays.dynamics_args())


def prepare(arm, controller, trajectory, duration, dt=5e-4, plant=None, control_every=1, save_every=1, x0=None, xd0=None,
            divergence_limit=None, sensors=None, actuators=None) -> LoopSetup:
    """Validate inputs and build the arrays of a closed-loop run (no simulation)."""
    from flexarm.control.composite import CompositeController

    sensors = Sensors() if sensors is None else sensors
    actuators = Actuators() if actuators is None else actuators
    if not isinstance(sensors, Sensors):
        raise ValueError(f"sensors must be a flexarm.simulation.sensing.Sensors, got {type(sensors).__name__}")
    if not isinstance(actuators, Actuators):
        raise ValueError(f"actuators must be a flexarm.simulation.actuation.Actuators, got {type(actuators).__name__}")
    if not isinstance(trajectory, Trajectory):
        raise ValueError(f"trajectory must be a flexarm.trajectories.Trajectory, got {type(trajectory).__name__}")
    plant = arm if plant is None else plant
    design = controller.design_arm
    n = design.n_joints
    if arm.n_joints != n or plant.n_joints != n:
        raise ValueError(f"arm/plant must have the controller's {n} joints, got {arm.n_joints}/{plant.n_joints}")
    if trajectory.n_joints != n:
        raise ValueError(f"trajectory must have {n} joints, got {trajectory.n_joints}")
    duration = positive("duration", duration)
    dt = positive("dt", dt)
    if dt > 0.01:
        raise ValueError(f"dt = {dt!r} is out of range: must be in (0, 0.01] s for RK4 on a flexible arm")
    control_every = integer_at_least("control_every", control_every, 1)
    save_every = integer_at_least("save_every", save_every, 1)
    n_steps = int(round(duration / dt))
    if n_steps < 1 or abs(n_steps * dt - duration) > 1e-9 * max(duration, 1.0):
        raise ValueError(f"duration = {duration!r} must be a positive whole number of steps dt = {dt!r}")
    Tc = control_every * dt
    Np = plant.n_coordinates
    if x0 is None:
        x = plant.configuration(trajectory.initial)
    else:
        x = np.array(x0, dtype=float)
        if x.shape != (Np,):
            raise ValueError(f"x0 must have shape ({Np},), got {x.shape}")
    xd = np.zeros(Np) if xd0 is None else np.array(xd0, dtype=float)
    if xd.shape != (Np,):
        raise ValueError(f"xd0 must have shape ({Np},), got {xd.shape}")
    # reference at the control instants
    n_ctrl = n_steps // control_every + 1
    ref_pos, ref_vel, ref_acc = (np.ascontiguousarray(a) for a in trajectory.evaluate(np.arange(n_ctrl) * Tc))
    # ESO matrices per joint
    ne = 2 + controller.eso_extended_states
    eso_Phi = np.zeros((n, ne, ne))
    eso_Gamma = np.zeros((n, ne))
    eso_gain = np.zeros((n, ne))
    eso_b0 = np.ones(n)
    for i in range(n):
        obs = LinearESO(omega0=controller.eso_omega0[i], dt=Tc, extended_states=controller.eso_extended_states,
                        discretization=controller.eso_discretization)
        disc = obs.discrete()
        if controller.eso_discretization == "zoh":
            eso_Phi[i], eso_Gamma[i], eso_gain[i] = disc
        else:
            eso_gain[i], eso_b0[i] = disc[0], disc[1]
    eso_x0 = np.zeros((n, ne))
    eso_x0[:, 0] = x[:n]
    td_par = np.array([controller.td_r1, controller.td_h10, controller.td_r2, controller.td_h20]).T.copy()
    ipar = np.array([
        0 if controller.slow_kind == "adrc" else 1,  # (field renamed from slow_law)
        0 if controller.feedback == "pd" else 1,
        0 if controller.eso_discretization == "zoh" else 1,
        int(controller.fast), int(controller.boundary_layer_correction),
        0 if controller.rate_source == "td" else 1,
        0 if controller.eso_input == "applied" else 1,
        0 if actuators.ideal else 1,
        sensors.delay,
    ], dtype=np.int64)
    h0 = controller.rate_td_h0 if controller.rate_td_h0 is not None else Tc
    fpar = np.array([Tc, controller.mu, controller.rate_td_r, h0, sensors.angle_quantum])
    noise_theta, noise_q = sensors.noise(n_ctrl, n, design.n_modes)
    tau_max, tau_rate = actuators.arrays(n)
    K_table = controller.K_f_schedule if controller.K_f_schedule is not None else controller.K_f[None]
    nd = design.n_joints
    Kd = design.arrays.stiff[nd:, nd:]
    d_stiff_inv = np.linalg.inv(Kd)
    Cq = measurement_matrix(design, plant)
    if divergence_limit is None:
        lengths = np.array([link.length for link in plant.links])
        limits = np.concatenate([np.full(n, 1.0e3), np.repeat(lengths, plant.modes)])
        rate_limit = 1.0e7
    else:
        limits = np.full(Np, positive("divergence_limit", divergence_limit))
        rate_limit = 1.0e7
    n_saved = n_steps // save_every + 1
    T = lambda *shape: np.zeros(shape)  # noqa: E731
    nqd = design.n_modes
    outs = (T(n_saved), T(n_saved, Np), T(n_saved, Np), T(n_saved, n, 3), T(n_saved, n, ne), T(n_saved, n), T(n_saved, n),
            T(n_saved, n), T(n_saved, n), T(n_saved, nqd))
    f = lambda v: np.asarray(v, dtype=float)  # noqa: E731
    args = (
        _design_tuple(plant), plant.arrays.stiff, _design_tuple(design), d_stiff_inv, Cq, ipar, fpar,
        f(controller.kp), f(controller.kd), f(controller.torque_kp), f(controller.torque_kd), f(controller.alpha_p),
        f(controller.delta_p), f(controller.alpha_d), f(controller.delta_d), td_par, eso_Phi, eso_Gamma, eso_gain,
        eso_b0, eso_x0, np.ascontiguousarray(K_table), ref_pos, ref_vel, ref_acc, x, xd, dt, n_steps,
        control_every, save_every, limits, rate_limit, noise_theta, noise_q, tau_max, tau_rate, *outs,
    )
    return LoopSetup(args=args, n_steps=n_steps, n_saved=n_saved, control_period=Tc, plant=plant, controller=controller,
                     trajectory=trajectory, dt=dt, control_every=control_every, save_every=save_every,
                     sensors=sensors, actuators=actuators)




def run_legacy(setup):
    """Run the legacy loop; returns ``(status, step, outputs)`` with the output arrays by name."""
    args = list(setup.args)
    ix, ixd = LOOP_ARGUMENTS.index("x"), LOOP_ARGUMENTS.index("xd")
    args[ix], args[ixd] = args[ix].copy(), args[ixd].copy()
    status, step = closed_loop_k(*args)
    outs = {name: args[LOOP_ARGUMENTS.index(name)] for name in LOOP_ARGUMENTS if name.startswith("out_")}
    return int(status), int(step), outs
