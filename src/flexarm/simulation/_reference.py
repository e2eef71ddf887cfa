"""[simulation] Plain NumPy/Python closed loop: the same maths as :mod:`flexarm.simulation._kernels`.

Written independently of the compiled loop (plain loops over samples, NumPy
linear algebra, the control blocks of :mod:`flexarm.control._reference`), for
the tests: the two must agree to 1e-9.  It can also integrate the plant between
control instants with a tight-tolerance variable-step solver (DOP853), which
gives the reference solution of the *same* sampled-data loop used to measure
the RK4 error.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from ..model import _reference as _dynamics_reference
from ..control import _reference as cref

__all__ = ["simulate_reference"]


def _td_step(state, u, r, h0, h):
    return np.array(cref.td_step_ref(float(state[0]), float(state[1]), float(u), r, h0, h))


def _limit(cmd, prev, tau_max, step_max):
    """Rate limit around the previous applied torque, then saturation."""
    return np.clip(np.clip(cmd, prev - step_max, prev + step_max), -tau_max, tau_max)


def _rk4(f, x, xd, dt):
    a1 = f(x, xd)
    a2 = f(x + 0.5 * dt * xd, xd + 0.5 * dt * a1)
    a3 = f(x + 0.5 * dt * (xd + 0.5 * dt * a1), xd + 0.5 * dt * a2)
    a4 = f(x + dt * (xd + 0.5 * dt * a2), xd + dt * a3)
    v1, v2, v3, v4 = xd, xd + 0.5 * dt * a1, xd + 0.5 * dt * a2, xd + dt * a3
    return x + dt / 6 * (v1 + 2 * v2 + 2 * v3 + v4), xd + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)


def simulate_reference(setup, dynamics="compiled", integrator="rk4", rtol=1e-11, atol=1e-12):
    """Run the loop described by a :class:`flexarm.simulation.LoopSetup` in plain Python.

    Parameters
    ----------
    setup : LoopSetup
        From :func:`flexarm.simulation.prepare` (the same arrays the compiled loop gets).
    dynamics : {"compiled", "numpy"}
        Plant accelerations from ``FlexibleArm.accelerations`` or from the NumPy
        reference :func:`flexarm.model._reference.accelerations`.
    integrator : {"rk4", "dop853"}
        Fixed-step RK4 (as the compiled loop) or DOP853 between control instants.

    Returns
    -------
    dict of arrays: ``t, x, xd, td, eso, tau_s, tau_f, tau`` (applied), ``theta_m, q_m`` (measured) at the
    saved instants.
    """
    a = setup.arg
    d_stiff_inv, Cq, ipar, fpar = a("d_stiff_inv"), a("Cq"), a("ipar"), a("fpar")
    kp, kd, tkp, tkd, ap, dp, ad, dd, td_par = (a(k) for k in ("kp", "kd", "tkp", "tkd", "ap", "dp", "ad", "dd", "td_par"))
    eso_Phi, eso_Gamma, eso_gain, eso_b0, eso_x0 = (a(k) for k in ("eso_Phi", "eso_Gamma", "eso_gain", "eso_b0", "eso_x0"))
    Kf_table, ref_pos, ref_vel, ref_acc = a("Kf_table"), a("ref_pos"), a("ref_vel"), a("ref_acc")
    x0, xd0, dt, n_steps, control_every, save_every = (a(k) for k in ("x", "xd", "dt", "n_steps", "control_every",
                                                                      "save_every"))
    noise_theta, noise_q, tau_max, tau_rate = a("noise_theta"), a("noise_q"), a("tau_max"), a("tau_rate")
    plant = setup.plant
    design = setup.controller.design_arm
    n = plant.n_joints
    nqd = design.n_modes
    slow_kind, fb_kind, eso_kind, use_fast, use_blc, rate_kind, eso_input, act_on, delay = (int(v) for v in ipar)
    Tc, mu, rtd_r, rtd_h0, quantum = fpar
    history = []  # measurements of past control instants (for the delay)
    if dynamics == "compiled":
        def acc(x, xd, tau):
            return plant.accelerations(x, xd, tau)
    elif dynamics == "numpy":
        def acc(x, xd, tau):
            return _dynamics_reference.accelerations(plant, x, xd, tau)
    else:
        raise ValueError(f"dynamics = {dynamics!r} must be 'compiled' or 'numpy'")
    x = np.array(x0, dtype=float)
    xd = np.array(xd0, dtype=float)
    td1 = np.array([[ref_pos[0, i], 0.0] for i in range(n)])
    td2 = np.zeros((n, 2))
    eso = np.array(eso_x0, dtype=float)
    u_prev = np.zeros(n)
    y_prev = x[:n].copy()
    qtd = np.zeros((nqd, 2))
    qtd[:, 0] = Cq @ x[n:]
    tau = np.zeros(n)
    tau_s = np.zeros(n)
    tau_f = np.zeros(n)
    td_out = np.zeros((n, 3))
    rows = {k: [] for k in ("t", "x", "xd", "td", "eso", "tau_s", "tau_f", "tau", "theta_m", "q_m")}
    k_ctrl = 0
    theta = x[:n].copy()
    q_meas = Cq @ x[n:]
    for k in range(n_steps + 1):
        if k % control_every == 0:
            # sensors: quantise, add noise, delay (flexarm.simulation.sensing)
            theta = x[:n].copy()
            if quantum > 0:
                theta = quantum * np.floor(theta / quantum + 0.5)
            if noise_theta.shape[0]:
                theta = theta + noise_theta[k_ctrl]
            q_meas = Cq @ x[n:]
            if noise_q.shape[0]:
                q_meas = q_meas + noise_q[k_ctrl]
            history.append((theta, xd[:n].copy(), q_meas, Cq @ xd[n:]))
            theta, dtheta_meas, q_meas, dq_true = history[max(k_ctrl - delay, 0)]
            if slow_kind == 0:
                rate = np.zeros(n)
                for i in range(n):
                    td1[i] = _td_step(td1[i], ref_pos[k_ctrl, i], td_par[i, 0], td_par[i, 1], Tc)
                    td2[i] = _td_step(td2[i], td1[i, 1], td_par[i, 2], td_par[i, 3], Tc)
                    if eso_kind == 0:
                        xbar = eso_Phi[i] @ eso[i] + eso_Gamma[i] * u_prev[i]
                        eso[i] = xbar + eso_gain[i] * (theta[i] - xbar[0])
                    else:
                        e = y_prev[i] - eso[i, 0]
                        der = np.append(eso[i, 1:], 0.0) + eso_gain[i] * e
                        der[1] += eso_b0[i] * u_prev[i]
                        eso[i] = eso[i] + Tc * der
                    y_prev[i] = theta[i]
                    rate[i] = eso[i, 1]
                td_out = np.stack([td1[:, 0], td1[:, 1], td2[:, 1]], axis=1)
            else:
                rate = dtheta_meas.copy()
                td_out = np.stack([ref_pos[k_ctrl], ref_vel[k_ctrl], ref_acc[k_ctrl]], axis=1)
            xs = design.configuration(theta)
            vs = design.configuration(rate)
            M = design.mass_matrix(xs)
            H = design.bias_forces(xs, vs)
            if slow_kind == 0:
                u = np.empty(n)
                for i in range(n):
                    ep = td_out[i, 0] - eso[i, 0]
                    ed = td_out[i, 1] - eso[i, 1]
                    ff = td_out[i, 2] - eso[i, 2]
                    if fb_kind == 0:
                        u[i] = ff + kd[i] * ed + kp[i] * ep
                    else:
                        u[i] = ff + kp[i] * cref.fal_ref(ep, ap[i], dp[i]) + kd[i] * cref.fal_ref(ed, ad[i], dd[i])
                tau_s = M[:n, :n] @ u
                u_prev = u.copy()
            else:
                tau_s = tkp * (ref_pos[k_ctrl] - theta) + tkd * (ref_vel[k_ctrl] - dtheta_meas)
            aware = act_on and eso_input == 0
            if aware:
                # limit-aware controller: slow torque limited before the BLC uses it
                limited = _limit(tau_s, tau, tau_max, tau_rate * Tc)
                shortfall = limited - tau_s
                tau_s = limited
            tau_f = np.zeros(n)
            if use_fast:
                if rate_kind == 0:
                    for j in range(nqd):
                        qtd[j] = _td_step(qtd[j], q_meas[j], rtd_r, rtd_h0, Tc)
                    dq_est = qtd[:, 1].copy()
                else:
                    dq_est = dq_true
                qs = np.zeros(nqd)
                if use_blc:
                    theta_dd_s = np.linalg.solve(M[:n, :n], tau_s - H[:n])
                    qs = -d_stiff_inv @ (M[n:, :n] @ theta_dd_s + H[n:])
                G = Kf_table.shape[0]
                if G == 1:
                    Kf = Kf_table[0]
                else:
                    pos = (theta[1] % (2 * np.pi)) / (2 * np.pi) * G
                    g0 = int(np.floor(pos)) % G
                    w = pos - np.floor(pos)
                    Kf = (1 - w) * Kf_table[g0] + w * Kf_table[(g0 + 1) % G]
                tau_f = -Kf @ np.concatenate([(q_meas - qs) / mu**2, dq_est / mu])
            cmd = tau_s + tau_f
            if act_on:
                # actuators: rate limit then saturation (flexarm.simulation.actuation)
                applied = _limit(cmd, tau, tau_max, tau_rate * Tc)
                if aware and slow_kind == 0:
                    # ESO input: the virtual control actually applied, M_tt^-1 (tau_a - tau_f)
                    u_prev = u_prev + np.linalg.solve(M[:n, :n], shortfall + applied - cmd)
                tau = applied
            else:
                tau = cmd
            k_ctrl += 1
        if k % save_every == 0:
            rows["t"].append(k * dt)
            rows["x"].append(x.copy())
            rows["xd"].append(xd.copy())
            rows["td"].append(np.array(td_out))
            rows["eso"].append(eso.copy())
            rows["tau_s"].append(np.array(tau_s))
            rows["tau_f"].append(np.array(tau_f))
            rows["tau"].append(np.array(tau))
            rows["theta_m"].append(np.array(theta))
            rows["q_m"].append(np.array(q_meas))
        if k == n_steps:
            break
        if integrator == "rk4":
            x, xd = _rk4(lambda a, b: acc(a, b, tau), x, xd, dt)
        elif integrator == "dop853":
            N = x.size
            held = tau.copy()
            sol = solve_ivp(lambda t, y: np.concatenate([y[N:], acc(y[:N], y[N:], held)]), (0.0, dt),
                            np.concatenate([x, xd]), method="DOP853", rtol=rtol, atol=atol)
            x, xd = sol.y[:N, -1].copy(), sol.y[N:, -1].copy()
        else:
            raise ValueError(f"integrator = {integrator!r} must be 'rk4' or 'dop853'")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(xd))):
            raise FloatingPointError(f"reference loop diverged at t = {(k + 1) * dt:.6g} s")
    return {k: np.array(v) for k, v in rows.items()}
