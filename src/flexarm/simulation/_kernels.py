"""[simulation] Compiled pieces of the closed loop that do not depend on the controller: plant, sensors, actuators.

Private module.  The closed loop itself is generated for each controller
composition by :mod:`flexarm.simulation._loopgen` (the parts' compiled steps
called directly) and calls these kernels, compiled once and cached on disk:

* :func:`advance_k` -- one classical RK4 step of the plant (Eq. 1) with the torque
  held, and the divergence checks: generated source, the statements of the dynamics
  pasted into the four stages (:func:`flexarm.model._kernels._advance_source`; defined
  with the dynamics kernels, whose ``accelerations_k`` is this step with ``dt = 0``, and
  re-exported here); the tests compare it bit for bit with the readable form, RK4 in
  NumPy around four evaluations of the accelerations (tests/test_simulation_kernels.py);
* :func:`measure_k` -- the sensors of :mod:`flexarm.simulation.sensing`
  (quantisation, noise, delay) and the strain-gauge fit ``q_d = C_q q``;
* :func:`design_model_k` -- the design model's slow quantities ``M(theta_m, 0)``,
  ``H(theta_m, xhat_2, 0, 0)`` (Eqs. 5-8) for the parts that need them (generated
  the same way around the statements of ``slow_mass_bias_k``);
* :func:`limit_slow_k`, :func:`actuate_k` -- the actuator model of
  :mod:`flexarm.simulation.actuation` (rate limit then saturation) and the
  limit-aware bookkeeping of the ESO's input;
* :func:`save_k`, :func:`record_k` -- the saved rows.

Arrays are passed as borrowed views (:func:`borrow_all`): numba emits no
reference counting for them, which costs more than the arithmetic otherwise.
The plant's arrays come as the tuple ``ArmArrays.dynamics_args()``; the generated
kernels unpack it by the names of the dynamics kernels' arguments (``_ARGS`` of
:mod:`flexarm.model._kernels`), so their number is not hard-coded here.

Status codes: 0 finished, 1 state not finite, 2 state beyond its limit,
3 plant mass matrix not positive definite, ``10 + j``: part ``j`` of the
controller (execution order, :attr:`flexarm.controllers.Controller.parts`)
returned False (:attr:`Part.failure`), ``30``: the decoupling's inverse did.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..model import _kernels as _dk
from ..model._kernels import WORK_ROWS, _borrow, advance_k, borrow_all

__all__ = ["STATUS_MESSAGES", "PART_STATUS", "INVERSE_STATUS", "borrow_all", "advance_k", "measure_k",
           "design_model_k", "limit_slow_k", "actuate_k", "save_k", "record_k", "WORK_ROWS"]

STATUS_MESSAGES = {
    1: "the state became non-finite",
    2: "the state exceeded its divergence limit",
    3: "the plant mass matrix lost positive definiteness",
}
#: ``10 + j``: part ``j`` (execution order) returned False.
PART_STATUS = 10
#: the decoupling's inverse returned False.
INVERSE_STATUS = 30


@njit(cache=True)
def measure_k(k_ctrl, x, xd, Cq, quantum, noise_theta, noise_q, delay, ring, theta_m, dtheta_m, q_m, dq_m):
    """Sensors at control instant ``k_ctrl`` (:mod:`flexarm.simulation.sensing`): quantise, add noise, then delay.

    ``theta_m`` = quantised angles plus noise, ``dtheta_m`` the rates; ``q_m = C_q q + noise``,
    ``dq_m = C_q dq`` (design-model coordinates); with ``delay > 0`` every signal is the one
    of ``delay`` instants earlier (the first one before that), from the ring buffer
    ``ring`` (delay + 1, 2 Nd).
    """
    x, xd, Cq, ring = _borrow(x), _borrow(xd), _borrow(Cq), _borrow(ring)
    noise_theta, noise_q = _borrow(noise_theta), _borrow(noise_q)
    theta_m, dtheta_m, q_m, dq_m = _borrow(theta_m), _borrow(dtheta_m), _borrow(q_m), _borrow(dq_m)
    n = theta_m.shape[0]
    nqd = q_m.shape[0]
    nqp = x.shape[0] - n
    Nd = n + nqd
    for i in range(n):
        th = x[i]
        if quantum > 0.0:
            th = quantum * np.floor(th / quantum + 0.5)
        if noise_theta.shape[0] > 0:
            th += noise_theta[k_ctrl, i]
        theta_m[i] = th
        dtheta_m[i] = xd[i]
    for j in range(nqd):
        s = 0.0
        sd = 0.0
        for l in range(nqp):
            s += Cq[j, l] * x[n + l]
            sd += Cq[j, l] * xd[n + l]
        if noise_q.shape[0] > 0:
            s += noise_q[k_ctrl, j]
        q_m[j] = s
        dq_m[j] = sd
    if delay > 0:
        slot = k_ctrl % (delay + 1)
        for i in range(n):
            ring[slot, i] = theta_m[i]
            ring[slot, Nd + i] = dtheta_m[i]
        for j in range(nqd):
            ring[slot, n + j] = q_m[j]
            ring[slot, Nd + n + j] = dq_m[j]
        src = (k_ctrl - delay) % (delay + 1) if k_ctrl >= delay else 0
        for i in range(n):
            theta_m[i] = ring[src, i]
            dtheta_m[i] = ring[src, Nd + i]
        for j in range(nqd):
            q_m[j] = ring[src, n + j]
            dq_m[j] = ring[src, Nd + n + j]


@njit(cache=True)
def estimator_defaults_k(theta_m, dtheta_m, dq_m, xhat, dq_hat):
    """The estimates before the estimators run: ``xhat = [theta_m, dtheta_m, 0]``, ``dq_hat = dq_m``."""
    theta_m, dtheta_m, dq_m, xhat, dq_hat = _borrow(theta_m), _borrow(dtheta_m), _borrow(dq_m), _borrow(xhat), _borrow(dq_hat)
    for i in range(theta_m.shape[0]):
        xhat[i, 0] = theta_m[i]
        xhat[i, 1] = dtheta_m[i]
        xhat[i, 2] = 0.0
    for j in range(dq_m.shape[0]):
        dq_hat[j] = dq_m[j]


def _design_model_source(name: str) -> str:
    """Source of :func:`design_model_k`: the statements of :func:`flexarm.model._kernels.slow_mass_bias_k`
    pasted after the state is set (one call of ~25 arrays less per control period; see
    :func:`flexarm.model._kernels._advance_source`)."""
    arm = _dk._SLOW_ARGS.split(", ")[2:-3]
    src = [
        f"def {name}(theta_m, xhat, design, M, H, xs, vs, work):",
        '    """``M(theta_m, 0)`` and ``H(theta_m, xhat[:, 1], 0, 0)`` of the design model (slow quantities, Eqs. 5-8)."""',
        f"    {', '.join(arm)} = borrow_all(design)",
        "    theta_m, xhat, M, H = _borrow(theta_m), _borrow(xhat), _borrow(M), _borrow(H)",
        "    xs, vs, work = _borrow(xs), _borrow(vs), _borrow(work)",
        "    for r in range(xs.shape[0]):",
        "        xs[r] = 0.0",
        "        vs[r] = 0.0",
        "    for i in range(theta_m.shape[0]):",
        "        xs[i] = theta_m[i]",
        "        vs[i] = xhat[i, 1]",
        "    x = xs",
        "    xd = vs",
        "    # ---- slow_mass_bias_k(x, xd, *design, M, H, work), its statements",
        *_dk._slow_mass_bias_body(),
        "",
    ]
    return "\n".join(src)


#: The design model's slow quantities for the controller parts (:func:`_design_model_source`); hashed name.
design_model_k = _dk._generated_kernel("design_model_k", _design_model_source, 200_000, __file__)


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


@njit(cache=True)
def limit_slow_k(tau_s, tau, tau_max, tau_rate, Tc, dtau):
    """Limit-aware controller: ``tau_s`` within the actuators' reach from ``tau`` (the previous applied torque).

    ``dtau = limited - tau_s`` (the shortfall), then ``tau_s = limited``.
    """
    tau_s, tau, tau_max, tau_rate, dtau = _borrow(tau_s), _borrow(tau), _borrow(tau_max), _borrow(tau_rate), _borrow(dtau)
    for i in range(tau_s.shape[0]):
        lim = _limit_torque(tau_s[i], tau[i], tau_max[i], tau_rate[i] * Tc)
        dtau[i] = lim - tau_s[i]
        tau_s[i] = lim


@njit(cache=True)
def actuate_k(act_on, aware, tau_s, tau_f, tau, tau_max, tau_rate, Tc, dtau):
    """Applied torque ``tau`` from the command ``tau_s + tau_f`` (:mod:`flexarm.simulation.actuation`).

    With limits (``act_on``): rate limit from the previous ``tau``, then saturation;
    limit-aware (``aware``): ``dtau += applied - command``.  Without limits ``tau = tau_s + tau_f``.
    """
    tau_s, tau_f, tau, tau_max, tau_rate, dtau = (_borrow(tau_s), _borrow(tau_f), _borrow(tau), _borrow(tau_max),
                                                  _borrow(tau_rate), _borrow(dtau))
    n = tau.shape[0]
    if act_on:
        for i in range(n):
            cmd = tau_s[i] + tau_f[i]
            a = _limit_torque(cmd, tau[i], tau_max[i], tau_rate[i] * Tc)
            tau[i] = a
            if aware:
                dtau[i] += a - cmd
    else:
        for i in range(n):
            tau[i] = tau_s[i] + tau_f[i]


@njit(cache=True)
def save_k(row, t, x, xd, bus, outs):
    """Store the plant state and the held controller signals in row ``row`` of the outputs.

    ``outs`` = (t, x, xd, r, tau_s, tau_f, tau, theta_m, q_m) arrays.
    """
    out_t, out_x, out_xd, out_r, out_taus, out_tauf, out_tau, out_thm, out_qm = borrow_all(outs)
    x, xd = _borrow(x), _borrow(xd)
    r, tau_s, tau_f, tau = _borrow(bus.r), _borrow(bus.tau_s), _borrow(bus.tau_f), _borrow(bus.tau)
    theta_m, q_m = _borrow(bus.theta_m), _borrow(bus.q_m)
    out_t[row] = t
    for c in range(x.shape[0]):
        out_x[row, c] = x[c]
        out_xd[row, c] = xd[c]
    for i in range(tau.shape[0]):
        out_taus[row, i] = tau_s[i]
        out_tauf[row, i] = tau_f[i]
        out_tau[row, i] = tau[i]
        out_thm[row, i] = theta_m[i]
        for j in range(3):
            out_r[row, i, j] = r[i, j]
    for j in range(q_m.shape[0]):
        out_qm[row, j] = q_m[j]


@njit(cache=True)
def record_k(src, out, row):
    """``out[row] = src`` (a part's recorded signal: a flat view of one of its arrays)."""
    src, out = _borrow(src), _borrow(out)
    for c in range(src.shape[0]):
        out[row, c] = src[c]
