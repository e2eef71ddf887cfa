"""[simulation] Compiled pieces of the closed loop that do not depend on the controller: plant, sensors, actuators.

Private module.  The closed loop itself is generated for each controller
composition by :mod:`flexarm.simulation._loopgen` (the parts' compiled steps
called directly) and calls these kernels, compiled once and cached on disk:

* :func:`advance_k` -- one classical RK4 step of the plant (Eq. 1) with the torque
  held, and the divergence checks: generated source, the statements of the dynamics
  kernel pasted into the four stages (:func:`_advance_source`); the tests compare it
  bit for bit with the readable form, RK4 in NumPy around four calls of
  ``accelerations_k`` (tests/test_simulation_kernels.py);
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

import functools
import hashlib

import numpy as np
from numba import njit, types
from numba.extending import intrinsic
from numba.np.arrayobj import populate_array

from ..model import _kernels as _dk
from ..model._kernels import WORK_ROWS, _borrow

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


@intrinsic
def borrow_all(typingctx, tup):
    """A tuple of arrays as borrowed views (same data, shapes and strides, NULL meminfo); any length, any types.

    Only valid while the caller holds the tuple (see :func:`flexarm.model._kernels._borrow`).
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


def _advance_source(name: str) -> str:
    """Source of :func:`advance_k`: classical RK4 with the statements of
    :func:`flexarm.model._kernels.accelerations_k` pasted into one loop over the four stages.

    A call of ``accelerations_k`` passes ~30 arrays (each a struct of 7-9 words): the four calls'
    argument copies took about a third of the plant step's time (a profile of the compiled loop).
    numba's own inlining (``inline="always"``) deep-copies the IR of the generated dynamics for
    each inlining and took ~30 s per compilation.
    Pasted as text the dynamics are compiled once, inside this function, with the model's
    error model (``error_model="numpy"``).  The arithmetic of every stage is the same, operation for
    operation, as RK4 around four calls of ``accelerations_k`` (stage 1 reads a copy of the state):
    the results are bitwise equal (``tests/test_simulation_kernels.py``, whose reference is that RK4
    written in NumPy).
    """
    names = _dk._ARGS.split(", ")
    arm = names[3:names.index("stiff")]
    body = ["    " + line for line in _dk._accelerations_body()]  # body lines are indented 4: 8 in the loop
    src = [
        f"def {name}(x_state, xd_state, tau, dt, plant, stiff, bufs, stage, limits, rate_limit):",
        '    """One RK4 step of ``M xdd + H + K x = [tau; 0]`` with the torque held, then the divergence checks.',
        "",
        "    ``plant`` the tuple of arm arrays (``ArmArrays.dynamics_args()``), ``bufs`` (M, H, rhs, L, work),",
        "    ``stage`` a (6, N) scratch array; returns a status code (0: fine, 1-3: see the module).",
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
        "        # ---- accelerations_k(x, xd, tau, *plant, stiff, M, H, rhs, L, work, xdd), its statements",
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
def _model_text() -> bytes:
    """The bytes of ``flexarm/model/_kernels.py`` (read once: both generated kernels' names hash it)."""
    with open(_dk.__file__, "rb") as f:
        return f.read()


def _generated_kernel(prefix: str, source, first_line: int):
    """The dispatcher of ``source(name)`` (one of this module's generators), named ``prefix`` plus a hash of its
    source and of the model's kernel file: numba's on-disk cache checks only the stamp of the file a function is
    attributed to (this one), so an edit of the dynamics in ``flexarm/model/_kernels.py`` gives a new name, hence
    no stale cached kernel.  Attributed to this file from ``first_line`` on (past its end)."""
    src = source(prefix)
    name = f"{prefix}_{hashlib.sha1(src.encode() + _model_text()).hexdigest()[:12]}"
    src = src.replace(f"def {prefix}(", f"def {name}(", 1)
    ns = dict(vars(_dk))
    ns.update(np=np, borrow_all=borrow_all, _borrow=_borrow)
    exec(compile("\n" * first_line + src, __file__, "exec"), ns)
    return njit(**_dk._OPTS)(ns[name])  # the dynamics kernels' own options


#: The plant step of every generated closed loop (:func:`_advance_source`); ``__name__`` carries a hash.
advance_k = _generated_kernel("advance_k", _advance_source, 100_000)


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
    pasted after the state is set (one call of ~25 arrays less per control period; see :func:`_advance_source`)."""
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
design_model_k = _generated_kernel("design_model_k", _design_model_source, 200_000)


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
