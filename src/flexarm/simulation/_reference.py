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

__all__ = ["simulate_reference", "ReferenceController"]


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


class ReferenceController:
    """The sampled-data controller of the loop, in plain Python, driven by measurements.

    Holds the state of the sensors (delay line), the tracking differentiators,
    the ESO, the modal-rate TD and the actuators of the loop described by a
    :class:`flexarm.simulation.LoopSetup`; :meth:`step` runs one control
    instant.  :func:`simulate_reference` drives it with its own plant; the
    EXUDYN validation (``tests/exudyn_reference.py``) drives it with another.
    """

    def __init__(self, setup):
        a = setup.arg
        self.d_stiff_inv, self.Cq, ipar, fpar = a("d_stiff_inv"), a("Cq"), a("ipar"), a("fpar")
        (self.kp, self.kd, self.tkp, self.tkd, self.ap, self.dp, self.ad, self.dd,
         self.td_par) = (a(k) for k in ("kp", "kd", "tkp", "tkd", "ap", "dp", "ad", "dd", "td_par"))
        (self.eso_Phi, self.eso_Gamma, self.eso_gain, self.eso_b0) = (
            a(k) for k in ("eso_Phi", "eso_Gamma", "eso_gain", "eso_b0"))
        self.Kf_table, self.ref_pos, self.ref_vel, self.ref_acc = a("Kf_table"), a("ref_pos"), a("ref_vel"), a("ref_acc")
        self.noise_theta, self.noise_q, self.tau_max, self.tau_rate = (
            a("noise_theta"), a("noise_q"), a("tau_max"), a("tau_rate"))
        self.design = setup.controller.design_arm
        x0 = np.array(a("x"), dtype=float)
        n = self.n = self.design.n_joints
        nqd = self.design.n_modes
        (self.slow_kind, self.fb_kind, self.eso_kind, self.use_fast, self.use_blc, self.rate_kind, self.eso_input,
         self.act_on, self.delay) = (int(v) for v in ipar)
        self.Tc, self.mu, self.rtd_r, self.rtd_h0, self.quantum = fpar
        self.history = []  # measurements of past control instants (for the delay)
        self.td1 = np.array([[self.ref_pos[0, i], 0.0] for i in range(n)])
        self.td2 = np.zeros((n, 2))
        self.eso = np.array(a("eso_x0"), dtype=float)
        self.u_prev = np.zeros(n)
        self.y_prev = x0[:n].copy()
        self.qtd = np.zeros((nqd, 2))
        self.qtd[:, 0] = self.Cq @ x0[n:]
        self.tau = np.zeros(n)
        self.tau_s = np.zeros(n)
        self.tau_f = np.zeros(n)
        self.td_out = np.zeros((n, 3))
        self.k_ctrl = 0
        self.theta = x0[:n].copy()
        self.q_meas = self.Cq @ x0[n:]

    def step(self, theta_true, dtheta_true, q_true, dq_true) -> np.ndarray:
        """One control instant: true joint angles and rates (n,), the design model's modal coordinates and rates.

        Applies the sensor models, runs the controller and the actuator models;
        returns the torque applied until the next instant (also ``self.tau``).
        """
        n, nqd = self.n, self.design.n_modes
        k_ctrl = self.k_ctrl
        eso, td1, td2, qtd = self.eso, self.td1, self.td2, self.qtd
        Tc, mu = self.Tc, self.mu
        # sensors: quantise, add noise, delay (flexarm.simulation.sensing)
        theta = np.array(theta_true, dtype=float)
        if self.quantum > 0:
            theta = self.quantum * np.floor(theta / self.quantum + 0.5)
        if self.noise_theta.shape[0]:
            theta = theta + self.noise_theta[k_ctrl]
        q_meas = np.array(q_true, dtype=float)
        if self.noise_q.shape[0]:
            q_meas = q_meas + self.noise_q[k_ctrl]
        self.history.append((theta, np.array(dtheta_true, dtype=float), q_meas, np.array(dq_true, dtype=float)))
        theta, dtheta_meas, q_meas, dq_true = self.history[max(k_ctrl - self.delay, 0)]
        if self.slow_kind == 0:
            rate = np.zeros(n)
            for i in range(n):
                td1[i] = _td_step(td1[i], self.ref_pos[k_ctrl, i], self.td_par[i, 0], self.td_par[i, 1], Tc)
                td2[i] = _td_step(td2[i], td1[i, 1], self.td_par[i, 2], self.td_par[i, 3], Tc)
                if self.eso_kind == 0:
                    xbar = self.eso_Phi[i] @ eso[i] + self.eso_Gamma[i] * self.u_prev[i]
                    eso[i] = xbar + self.eso_gain[i] * (theta[i] - xbar[0])
                else:
                    e = self.y_prev[i] - eso[i, 0]
                    der = np.append(eso[i, 1:], 0.0) + self.eso_gain[i] * e
                    der[1] += self.eso_b0[i] * self.u_prev[i]
                    eso[i] = eso[i] + Tc * der
                self.y_prev[i] = theta[i]
                rate[i] = eso[i, 1]
            td_out = np.stack([td1[:, 0], td1[:, 1], td2[:, 1]], axis=1)
        else:
            rate = dtheta_meas.copy()
            td_out = np.stack([self.ref_pos[k_ctrl], self.ref_vel[k_ctrl], self.ref_acc[k_ctrl]], axis=1)
        design = self.design
        xs = design.configuration(theta)
        vs = design.configuration(rate)
        M = design.mass_matrix(xs)
        H = design.bias_forces(xs, vs)
        if self.slow_kind == 0:
            u = np.empty(n)
            for i in range(n):
                ep = td_out[i, 0] - eso[i, 0]
                ed = td_out[i, 1] - eso[i, 1]
                ff = td_out[i, 2] - eso[i, 2]
                if self.fb_kind == 0:
                    u[i] = ff + self.kd[i] * ed + self.kp[i] * ep
                else:
                    u[i] = (ff + self.kp[i] * cref.fal_ref(ep, self.ap[i], self.dp[i])
                            + self.kd[i] * cref.fal_ref(ed, self.ad[i], self.dd[i]))
            tau_s = M[:n, :n] @ u
            self.u_prev = u.copy()
        else:
            tau_s = self.tkp * (self.ref_pos[k_ctrl] - theta) + self.tkd * (self.ref_vel[k_ctrl] - dtheta_meas)
        aware = self.act_on and self.eso_input == 0
        if aware:
            # limit-aware controller: slow torque limited before the BLC uses it
            limited = _limit(tau_s, self.tau, self.tau_max, self.tau_rate * Tc)
            shortfall = limited - tau_s
            tau_s = limited
        tau_f = np.zeros(n)
        if self.use_fast:
            if self.rate_kind == 0:
                for j in range(nqd):
                    qtd[j] = _td_step(qtd[j], q_meas[j], self.rtd_r, self.rtd_h0, Tc)
                dq_est = qtd[:, 1].copy()
            else:
                dq_est = dq_true
            qs = np.zeros(nqd)
            if self.use_blc:
                theta_dd_s = np.linalg.solve(M[:n, :n], tau_s - H[:n])
                qs = -self.d_stiff_inv @ (M[n:, :n] @ theta_dd_s + H[n:])
            G = self.Kf_table.shape[0]
            if G == 1:
                Kf = self.Kf_table[0]
            else:
                pos = (theta[1] % (2 * np.pi)) / (2 * np.pi) * G
                g0 = int(np.floor(pos)) % G
                w = pos - np.floor(pos)
                Kf = (1 - w) * self.Kf_table[g0] + w * self.Kf_table[(g0 + 1) % G]
            tau_f = -Kf @ np.concatenate([(q_meas - qs) / mu**2, dq_est / mu])
        cmd = tau_s + tau_f
        if self.act_on:
            # actuators: rate limit then saturation (flexarm.simulation.actuation)
            applied = _limit(cmd, self.tau, self.tau_max, self.tau_rate * Tc)
            if aware and self.slow_kind == 0:
                # ESO input: the virtual control actually applied, M_tt^-1 (tau_a - tau_f)
                self.u_prev = self.u_prev + np.linalg.solve(M[:n, :n], shortfall + applied - cmd)
            self.tau = applied
        else:
            self.tau = cmd
        self.tau_s, self.tau_f, self.td_out, self.theta, self.q_meas = tau_s, tau_f, td_out, theta, q_meas
        self.k_ctrl = k_ctrl + 1
        return self.tau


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
    Cq = a("Cq")
    x0, xd0, dt, n_steps, control_every, save_every = (a(k) for k in ("x", "xd", "dt", "n_steps", "control_every",
                                                                      "save_every"))
    plant = setup.plant
    n = plant.n_joints
    if dynamics == "compiled":
        def acc(x, xd, tau):
            return plant.accelerations(x, xd, tau)
    elif dynamics == "numpy":
        def acc(x, xd, tau):
            return _dynamics_reference.accelerations(plant, x, xd, tau)
    else:
        raise ValueError(f"dynamics = {dynamics!r} must be 'compiled' or 'numpy'")
    ctrl = ReferenceController(setup)
    x = np.array(x0, dtype=float)
    xd = np.array(xd0, dtype=float)
    tau = np.zeros(n)
    rows = {k: [] for k in ("t", "x", "xd", "td", "eso", "tau_s", "tau_f", "tau", "theta_m", "q_m")}
    for k in range(n_steps + 1):
        if k % control_every == 0:
            tau = ctrl.step(x[:n], xd[:n], Cq @ x[n:], Cq @ xd[n:])
        if k % save_every == 0:
            rows["t"].append(k * dt)
            rows["x"].append(x.copy())
            rows["xd"].append(xd.copy())
            rows["td"].append(np.array(ctrl.td_out))
            rows["eso"].append(ctrl.eso.copy())
            rows["tau_s"].append(np.array(ctrl.tau_s))
            rows["tau_f"].append(np.array(ctrl.tau_f))
            rows["tau"].append(np.array(tau))
            rows["theta_m"].append(np.array(ctrl.theta))
            rows["q_m"].append(np.array(ctrl.q_meas))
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
