"""[control] Payload-aware ADRC: online least-squares estimate of the payload, decoupling law updated from it.

The paper (Liu, Liu & Meng 2018, section 5) leaves "how to handle the uncertain payload" open: its
decoupling law ``tau_s = M_thetatheta,s(theta) u`` uses the nominal inertia, and the ESO absorbs the
mismatch ``(M_true^-1 M_nom - I) u`` as part of the total disturbance -- with the +24.75 kg payload
increase of its section 4.2 a large, state-dependent share that the ESO tracks only with its lag.

This module adds the classical remedy of adaptive robot control inside the ADRC structure: the payload
enters the rigid-body joint equation *linearly*, so it can be identified online by recursive least
squares (RLS) on the joint torques and the joint accelerations the ESO already estimates, and the
decoupling law is updated with the estimate (certainty equivalence; Slotine & Li 1991, ch. 8.7 and 9.2;
Khalil & Dombre 2002, ch. 12-13, the "payload identification" of the dynamic model).  With the
inertia right, the ESO's input gain ``b0 = 1`` of the virtual-control form is right again (updating the
decoupling inertia is the multi-joint form of updating ``b0``, cf. the adaptive-``b0`` ADRC of
Gao's bandwidth parameterisation, where ``b0`` stands for the inverse inertia).

Model and regressor
-------------------
A payload increase ``dm`` adds point masses ``w_k dm`` at the link tips ``k = 1..n`` (default
``w_k = 1``: :meth:`flexarm.FlexibleArm.with_payload_increase`, the paper's "m_i = m_i0 + dM_p"; a
payload at the end effector only is ``w = (0, ..., 0, 1)``).  At zero deflection a point mass ``m``
at tip ``k`` with position ``p_k(theta)`` adds ``m J_k^T J_k`` to ``M_thetatheta`` and ``m J_k^T
(dJ_k dtheta)`` to the joint bias forces (``J_k = dp_k/dtheta``), so the joint equation
``tau = M_thetatheta ddtheta + H_theta + (flexible coupling)`` reads

.. math::

    \\underbrace{\\tau - M_{\\theta\\theta,0}(\\theta)\\,\\ddot\\theta - H_{\\theta,0}(\\theta, \\dot\\theta)}_{y}
    = dm\\,\\underbrace{\\sum_k w_k J_k^T a_k}_{\\varphi},
    \\qquad a_k = J_k \\ddot\\theta + \\dot J_k \\dot\\theta \\ \\text{(tip acceleration)},

with ``M_0``, ``H_0`` of the nominal design model (:attr:`flexarm.controllers.Bus` ``M``, ``H``).  With
relative joint angles, ``alpha_i = theta_1 + ... + theta_i``, ``omega_i``, ``beta_i`` the same sums of
rates and accelerations: ``J_k[:, j] = sum_{i=j..k} l_i (-sin alpha_i, cos alpha_i)`` and ``a_k =
sum_{i<=k} l_i [(-sin alpha_i, cos alpha_i) beta_i - (cos alpha_i, sin alpha_i) omega_i^2]``.

Measured quantities at control instant ``k``: ``tau`` the torque applied over the previous period
(``bus.tau`` on entry), ``theta_m`` and the ESO's rate and acceleration estimates, ``ddtheta ~ xhat_3 +
b0 u_prev`` (the ESO's model ``x2' = x3 + b0 u``; the acceleration error equals the disturbance error,
whose transfer ``1 - (3 w^2 s + w^3)/(s + w)^3`` is second order in ``s / omega_0`` at low frequency).

Estimator
---------
``y`` and ``varphi`` are filtered by the same first-order low-pass ``lambda / (s + lambda)`` (exact ZOH,
``filter_bandwidth``): since ``y = varphi dm`` holds at every instant, it holds for the filtered
signals too (filtered regression, Slotine & Li 1991, 8.7.4), while the vibration and the noise in
``y`` are attenuated.  Scalar-parameter RLS in information form, with exponential forgetting and a
bounded gain (Slotine & Li 1991, 8.7.6):

.. math::

    R_k = \\max(\\lambda_f R_{k-1} + \\varphi_f^T W \\varphi_f,\\ R_{min}), \\qquad
    \\hat{dm}_k = \\Pi_{[lo, hi]}\\left(\\hat{dm}_{k-1} + R_k^{-1} \\varphi_f^T W (y_f - \\varphi_f \\hat{dm}_{k-1})\\right),

``lambda_f = exp(-T / forgetting_time)`` (1: no forgetting), ``R_0 = 1 / prior_std^2``, ``R_min =
R_0`` (the gain never exceeds the prior's), ``W = diag(1 / torque_scale_i^2)``, and a projection on the
stated payload bounds.

Decoupling: ``tau_s = (M_thetatheta,0(theta_m) + dm_hat Delta M(theta_m)) v`` with ``Delta M = sum_k
w_k J_k^T J_k``; its inverse (for the ESO input under torque limits) is the same matrix's.  With
``dm_hat = 0`` the law is the paper's bit for bit (``adapt=False`` freezes the estimate; tested); the
fast LQR and its boundary-layer correction stay those of the nominal design model.

Linearisation: at rest ``varphi = 0`` and ``v = 0``, so the estimate's update and its effect on the
torque are second order; the estimate is a *parameter* of the linearised loop (held at its current
value), which is why it is not in :attr:`state_arrays` (an undriven integrator would put an eigenvalue
at ``z = 1``); the filter states do not feed back to first order either.

References
----------
J.-J. E. Slotine, W. Li, *Applied Nonlinear Control*, Prentice Hall, 1991, sections 8.7 (parameter
estimation: filtered regression, least squares with forgetting and bounded gain) and 9.2 (adaptive
control of manipulators, linear parameterisation of the rigid-body dynamics).
W. Khalil, E. Dombre, *Modeling, Identification and Control of Robots*, Hermes Penton, 2002, chapters 12
(identification of the dynamic parameters, filtered models, payload identification) and 14.
Z. Gao, "Scaling and bandwidth-parameterization based controller tuning", Proc. American Control
Conference, 2003 (``b0`` and the bandwidths of linear ADRC).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numba
import numpy as np

from .._validation import boolean, choice, describe, in_interval, is_number, physical
from .contract import Controller, Decoupling

__all__ = ["PayloadAdaptiveDecoupling", "adrc_payload", "payload_regressor", "payload_mass_increment",
           "PAYLOAD_PARAMETERS"]


# --------------------------------------------------------------------------------------------- kinematics
def payload_mass_increment(lengths, weights, theta) -> np.ndarray:
    """``Delta M(theta) = sum_k w_k J_k^T J_k`` (n, n): the joint inertia of unit point masses ``w_k`` at the tips."""
    lengths, weights, theta = (np.asarray(a, dtype=float) for a in (lengths, weights, theta))
    n = lengths.size
    alpha = np.cumsum(theta)
    e = np.stack([-np.sin(alpha), np.cos(alpha)], axis=1) * lengths[:, None]   # (n, 2): l_i (-s_i, c_i)
    dM = np.zeros((n, n))
    for k in range(n):
        J = np.zeros((2, n))
        for j in range(k + 1):
            J[:, j] = e[j:k + 1].sum(axis=0)
        dM += weights[k] * J.T @ J
    return dM


def payload_regressor(lengths, weights, theta, dtheta, ddtheta) -> np.ndarray:
    """``varphi = sum_k w_k J_k^T a_k`` (n,): the joint torques of unit point masses ``w_k`` at the tips.

    ``a_k`` is tip ``k``'s acceleration ``J_k ddtheta + dJ_k dtheta`` of the rigid arm (relative angles).
    """
    lengths, weights, theta, dtheta, ddtheta = (np.asarray(a, dtype=float)
                                                for a in (lengths, weights, theta, dtheta, ddtheta))
    n = lengths.size
    alpha, omega, beta = np.cumsum(theta), np.cumsum(dtheta), np.cumsum(ddtheta)
    t = np.stack([-np.sin(alpha), np.cos(alpha)], axis=1) * lengths[:, None]    # tangential, per unit rate
    r = np.stack([np.cos(alpha), np.sin(alpha)], axis=1) * lengths[:, None]     # radial
    phi = np.zeros(n)
    for k in range(n):
        a_k = (t[:k + 1] * beta[:k + 1, None] - r[:k + 1] * omega[:k + 1, None] ** 2).sum(axis=0)
        for j in range(k + 1):
            phi[j] += weights[k] * t[j:k + 1].sum(axis=0) @ a_k
    return phi


# --------------------------------------------------------------------------------------------- steps
@numba.njit(cache=True)
def _kinematics_k(theta, dtheta, ddtheta, geo, dM, phi, work):
    """``dM = sum_k w_k J_k^T J_k`` and ``phi = sum_k w_k J_k^T a_k`` in place (rows 0, 1 of ``geo``: lengths, weights).

    ``work`` rows 0-4 (n,): per link ``l_i (-sin alpha_i, cos alpha_i)``, ``l_i omega_i^2 (cos alpha_i, sin alpha_i)``
    and ``beta_i``; row 5 is left alone (the caller may pass it as ``dtheta``: it is read first).
    """
    n = theta.shape[0]
    alpha = 0.0
    omega = 0.0
    beta = 0.0
    for i in range(n):
        alpha += theta[i]
        omega += dtheta[i]
        beta += ddtheta[i]
        c = math.cos(alpha)
        s = math.sin(alpha)
        work[0, i] = -s * geo[0, i]
        work[1, i] = c * geo[0, i]
        work[2, i] = c * geo[0, i] * omega * omega
        work[3, i] = s * geo[0, i] * omega * omega
        work[4, i] = beta
    for i in range(n):
        phi[i] = 0.0
        for j in range(n):
            dM[i, j] = 0.0
    for k in range(n):
        w = geo[1, k]
        if w == 0.0:
            continue
        ax = 0.0
        ay = 0.0
        for i in range(k + 1):
            ax += work[0, i] * work[4, i] - work[2, i]
            ay += work[1, i] * work[4, i] - work[3, i]
        for j in range(k + 1):
            jx = 0.0
            jy = 0.0
            for i in range(j, k + 1):
                jx += work[0, i]
                jy += work[1, i]
            phi[j] += w * (jx * ax + jy * ay)
            for m in range(k + 1):
                mx = 0.0
                my = 0.0
                for i in range(m, k + 1):
                    mx += work[0, i]
                    my += work[1, i]
                dM[j, m] += w * (jx * mx + jy * my)


@numba.njit(cache=True)
def payload_decoupling_step_k(k, t, bus, geo, par, est, filt, dM, phi, y, work, L):
    """RLS update of the payload estimate, then ``tau_s = (M_tt,0 + dm_hat Delta M) v`` (module docstring).

    ``geo`` (3, n): link lengths, tip weights ``w_k``, residual weights ``W_ii``; ``par`` (8,) = ``b0``,
    filter pole ``exp(-lambda T)``, forgetting factor, ``R_min``, low, high bound, adapt (0/1), spare;
    ``est`` (2,) = ``dm_hat, R``; ``filt`` (2, n) = filtered ``y`` and ``varphi``; ``dM`` (n, n) holds
    ``Delta M(theta_m)`` of the instant (the inverse uses it); ``phi``, ``y`` (n,), ``work`` (6, n), ``L`` (n, n)
    scratch.
    """
    n = bus.v.shape[0]
    M = bus.M
    xhat = bus.xhat
    for i in range(n):
        y[i] = xhat[i, 2] + par[0] * bus.u_prev[i]   # the ESO's acceleration estimate
        work[5, i] = xhat[i, 1]                      # and rate
    _kinematics_k(bus.theta_m, work[5], y, geo, dM, phi, work)
    if par[6] != 0.0:
        a = par[1]
        num = 0.0
        info = 0.0
        for i in range(n):
            s = bus.tau[i] - bus.H[i]
            for j in range(n):
                s -= M[i, j] * y[j]
            filt[0, i] = a * filt[0, i] + (1.0 - a) * s
            filt[1, i] = a * filt[1, i] + (1.0 - a) * phi[i]
        for i in range(n):
            wgt = geo[2, i]
            info += wgt * filt[1, i] * filt[1, i]
            num += wgt * filt[1, i] * (filt[0, i] - filt[1, i] * est[0])
        R = par[2] * est[1] + info
        if R < par[3]:
            R = par[3]
        est[1] = R
        p = est[0] + num / R
        if p < par[4]:
            p = par[4]
        elif p > par[5]:
            p = par[5]
        est[0] = p
    p = est[0]
    v = bus.v
    tau_s = bus.tau_s
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += (M[i, j] + p * dM[i, j]) * v[j]
        tau_s[i] = s
    return True


@numba.njit(cache=True)
def payload_decoupling_inverse_k(k, t, bus, dtau, geo, par, est, filt, dM, phi, y, work, L):
    """``dtau <- (M_tt,0 + dm_hat Delta M)^-1 dtau`` (Cholesky; ``dM`` holds Delta M of this instant's step)."""
    n = dtau.shape[0]
    p = est[0]
    for i in range(n):
        for j in range(i + 1):
            s = bus.M[i, j] + p * dM[i, j]
            for m in range(j):
                s -= L[i, m] * L[j, m]
            if i == j:
                if not s > 0.0:
                    return False
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    for i in range(n):          # forward: L z = dtau
        s = dtau[i]
        for m in range(i):
            s -= L[i, m] * dtau[m]
        dtau[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):  # backward: L^T x = z
        s = dtau[i]
        for m in range(i + 1, n):
            s -= L[m, i] * dtau[m]
        dtau[i] = s / L[i, i]
    return True


def _payload_decoupling_py(k, t, bus, geo, par, est, filt, dM, phi, y, work, L):
    n = bus.v.shape[0]
    lengths, weights, wgt = geo[0], geo[1], geo[2]
    acc = bus.xhat[:, 2] + par[0] * bus.u_prev
    if par[6] != 0.0:  # RLS on the filtered regression (module docstring)
        reg = payload_regressor(lengths, weights, bus.theta_m, bus.xhat[:, 1], acc)
        meas = bus.tau - bus.H[:n] - bus.M[:n, :n] @ acc
        a = par[1]
        filt[0] = a * filt[0] + (1.0 - a) * meas
        filt[1] = a * filt[1] + (1.0 - a) * reg
        R = max(par[2] * est[1] + float(np.sum(wgt * filt[1] ** 2)), par[3])
        est[1] = R
        est[0] = min(max(est[0] + float(np.sum(wgt * filt[1] * (filt[0] - filt[1] * est[0]))) / R, par[4]), par[5])
    dM[:] = payload_mass_increment(lengths, weights, bus.theta_m)
    bus.tau_s[:] = (bus.M[:n, :n] + est[0] * dM) @ bus.v
    return True


def _payload_decoupling_inverse_py(k, t, bus, dtau, geo, par, est, filt, dM, phi, y, work, L):
    n = dtau.shape[0]
    A = bus.M[:n, :n] + est[0] * dM
    if not np.all(np.linalg.eigvalsh(A) > 0):
        return False
    dtau[:] = np.linalg.solve(A, dtau)
    return True


def _weights(name, value, n):
    w = np.array([in_interval(f"{name}[{i}]", v, 0.0, 1e6, closed_high=True) for i, v in
                  enumerate(np.atleast_1d(value))], dtype=float)
    if w.size == 1:
        w = np.repeat(w, n)
    if w.size != n:
        raise ValueError(f"{name} must have {n} entries (one per link) or one for all, got {w.size}")
    return w


#: Largest payload magnitude (kg) of ``payload_bounds``, ``initial_payload``, ``prior_std`` (as the model's payloads).
PAYLOAD_LIMIT = 1e6
#: Finite range of ``forgetting_time`` (s); ``inf`` (no forgetting) is allowed too.
FORGETTING_TIME_RANGE = (1e-6, 1e9)


def _forgetting_time(value) -> float:
    """``forgetting_time`` (s): a real number in :data:`FORGETTING_TIME_RANGE` or ``+inf`` (no forgetting)."""
    low, high = FORGETTING_TIME_RANGE
    if is_number(value) and float(value) == math.inf:
        return math.inf
    if not is_number(value):
        raise ValueError(f"forgetting_time must be a real number (s) or inf (no forgetting), got {describe(value)} of "
                         f"type {type(value).__name__}")
    v = float(value)
    if not low <= v <= high:  # NaN fails too
        raise ValueError(f"forgetting_time = {describe(value)} is out of range: must be in [{low:g}, {high:g}] s or "
                         "inf (no forgetting)")
    return v


@dataclass(frozen=True, kw_only=True)
class PayloadAdaptiveDecoupling(Decoupling):
    """Decoupling ``tau_s = (M_tt,0 + dm_hat Delta M) v`` with ``dm_hat`` from RLS on the joint torques (module doc).

    Parameters
    ----------
    payload_bounds : (float, float)
        Projection interval of the estimate (kg): ``low <= dm_hat <= high``, ``low`` may be negative
        (a lighter arm than designed).
    initial_payload : float
        ``dm_hat`` at ``t = 0`` (kg), within the bounds.
    prior_std : float
        Standard deviation of the prior on ``dm`` (kg): ``R_0 = R_min = 1 / prior_std^2``.
    filter_bandwidth : float
        ``lambda`` of the regression filter ``lambda / (s + lambda)`` (rad/s).
    forgetting_time : float
        Time constant of the exponential forgetting (s); ``inf``: none.
    tip_weights : float or sequence of float
        ``w_k``: how the payload is distributed over the tips (default 1 on every tip: the
        ``payload_increase`` convention of :mod:`flexarm.model.cases`).
    torque_scale : float or sequence of float
        Per-joint scale of the regression residual (N m): ``W = diag(1 / torque_scale^2)``.
    eso_b0 : float
        The ESO's input gain (its model ``x2' = x3 + b0 u``), for the acceleration estimate.
    adapt : bool
        ``False`` freezes the estimate at ``initial_payload`` (``0``: the paper's decoupling law).
    """

    payload_bounds: tuple = (0.0, 50.0)
    initial_payload: float = 0.0
    prior_std: float = 25.0
    filter_bandwidth: float = 10.0
    forgetting_time: float = 0.5
    tip_weights: tuple = (1.0,)
    torque_scale: tuple = (1.0,)
    eso_b0: float = 1.0
    adapt: bool = True
    compiled_step = staticmethod(payload_decoupling_step_k)
    python_step = staticmethod(_payload_decoupling_py)
    compiled_inverse = staticmethod(payload_decoupling_inverse_k)
    python_inverse = staticmethod(_payload_decoupling_inverse_py)
    needs_design_model = True
    signals = {"payload_estimate": "est"}
    failure = "the payload-updated design mass matrix lost positive definiteness"

    def __post_init__(self):
        b = tuple(np.atleast_1d(self.payload_bounds).tolist()) if not isinstance(self.payload_bounds, str) else ()
        if len(b) != 2:
            raise ValueError(f"payload_bounds must be (low, high) in kg, got {self.payload_bounds!r}")
        lo, hi = (in_interval(f"payload_bounds[{i}]", b[i], -PAYLOAD_LIMIT, PAYLOAD_LIMIT, closed_high=True)
                  for i in range(2))
        if not lo < hi:
            raise ValueError(f"payload_bounds = {self.payload_bounds!r} is out of range: must have low < high")
        object.__setattr__(self, "payload_bounds", (lo, hi))
        p0 = in_interval("initial_payload", self.initial_payload, -PAYLOAD_LIMIT, PAYLOAD_LIMIT, closed_high=True)
        if not lo <= p0 <= hi:
            raise ValueError(f"initial_payload = {p0!r} is out of range: must be in payload_bounds [{lo}, {hi}]")
        object.__setattr__(self, "initial_payload", p0)
        object.__setattr__(self, "prior_std", in_interval("prior_std", self.prior_std, 1e-6, PAYLOAD_LIMIT,
                                                          closed_high=True))
        object.__setattr__(self, "filter_bandwidth", physical("filter_bandwidth", self.filter_bandwidth, "bandwidth"))
        object.__setattr__(self, "forgetting_time", _forgetting_time(self.forgetting_time))
        object.__setattr__(self, "tip_weights", tuple(_weights("tip_weights", self.tip_weights, len(
            np.atleast_1d(self.tip_weights)))))
        ts = np.atleast_1d(self.torque_scale)
        object.__setattr__(self, "torque_scale", tuple(physical(f"torque_scale[{i}]" if ts.size > 1 else "torque_scale",
                                                                v, "torque_limit") for i, v in enumerate(ts)))
        object.__setattr__(self, "eso_b0", physical("eso_b0", self.eso_b0, "eso_b0"))
        object.__setattr__(self, "adapt", boolean("adapt", self.adapt))

    def check(self, arm):
        n = arm.n_joints
        _weights("tip_weights", self.tip_weights, n)
        if len(self.torque_scale) not in (1, n):
            raise ValueError(f"torque_scale must have {n} entries (one per joint) or one for all")
        if not any(self.tip_weights):
            raise ValueError("tip_weights must not all be zero (the payload would have no effect)")

    def arrays(self, ctx):
        n = ctx.n_joints
        arm = ctx.design_arm
        T = ctx.control_period
        ts = np.array(self.torque_scale if len(self.torque_scale) == n else self.torque_scale * n, dtype=float)
        geo = np.array([[link.length for link in arm.links], _weights("tip_weights", self.tip_weights, n),
                        1.0 / ts ** 2])
        r0 = 1.0 / self.prior_std ** 2
        lam = 1.0 if math.isinf(self.forgetting_time) else math.exp(-T / self.forgetting_time)
        par = np.array([self.eso_b0, math.exp(-self.filter_bandwidth * T), lam, r0, self.payload_bounds[0],
                        self.payload_bounds[1], 1.0 if self.adapt else 0.0, 0.0])
        return {"geo": geo, "par": par, "est": np.array([self.initial_payload, r0]), "filt": np.zeros((2, n)),
                "dM": np.zeros((n, n)), "phi": np.zeros(n), "y": np.zeros(n), "work": np.zeros((6, n)),
                "L": np.zeros((n, n))}


#: Parameters of ``"adrc-payload"`` beyond the paper's ``from_paper`` overrides.
PAYLOAD_PARAMETERS = ("feedback", "payload_bounds", "initial_payload", "prior_std", "filter_bandwidth",
                      "forgetting_time", "tip_weights", "torque_scale", "adapt")


def adrc_payload(arm, *, feedback: str = "npd", payload_bounds=(0.0, 50.0), initial_payload: float = 0.0,
                 prior_std: float = 25.0, filter_bandwidth: float = 10.0, forgetting_time: float = 0.5,
                 tip_weights=1.0, torque_scale=None, adapt: bool = True, **paper) -> Controller:
    """The paper's ADRC (``feedback`` ``"npd"`` or ``"pd"``) with the payload-adaptive decoupling law.

    Every part but the decoupling is the paper's scheme built by
    :func:`flexarm.controllers.from_paper` with ``paper`` overrides (``poles``, ``eso_omega0``,
    ``lqr_Q``, ...); the decoupling is :class:`PayloadAdaptiveDecoupling`.  ``torque_scale``
    default: the diagonal of ``M_thetatheta`` at zero angles times 1 rad/s^2 (N m), so both
    joints weigh alike in the regression.  Registered as ``"adrc-payload"``.
    """
    from .composite import from_paper
    from ..model.timescale import inverse_mass_blocks

    from .._validation import instance
    from ..model.arm import FlexibleArm

    instance("arm", arm, FlexibleArm, "a flexarm.FlexibleArm (the design model)")
    feedback = choice("feedback", feedback, ("pd", "npd"))
    # the payload law's parameters are checked (and against the arm) before the paper's design runs; the
    # default torque_scale (a mass matrix) and the ESO's b0 are filled in after it
    dec = PayloadAdaptiveDecoupling(payload_bounds=payload_bounds, initial_payload=initial_payload,
                                    prior_std=prior_std, filter_bandwidth=filter_bandwidth,
                                    forgetting_time=forgetting_time, tip_weights=tip_weights,
                                    torque_scale=(1.0,) if torque_scale is None else torque_scale, eso_b0=1.0,
                                    adapt=adapt)
    dec.check(arm)
    base = from_paper(f"adrc-{feedback}", arm, **paper)
    if torque_scale is None:
        torque_scale = tuple(float(v) for v in np.diag(inverse_mass_blocks(arm, np.zeros(arm.n_joints)).M_tt))
    eso = next(e for e in base.estimator if getattr(e, "is_eso", False))
    b0 = eso.b0[0] if len(set(eso.b0)) == 1 else None
    if b0 is None:  # pragma: no cover - from_paper builds one b0
        raise ValueError("the ESO must have one input gain b0 for every joint")
    dec = dataclasses.replace(dec, eso_b0=abs(b0), torque_scale=torque_scale)
    return Controller(name="adrc-payload", design_arm=arm, prefilter=base.prefilter, estimator=base.estimator,
                      slow_law=base.slow_law, decoupling=dec, fast_law=base.fast_law, eso_input=base.eso_input)


def _register():
    from .composite import _OVERRIDABLE, register

    register("adrc-payload", adrc_payload, parameters=set(_OVERRIDABLE) | set(PAYLOAD_PARAMETERS),
             description="the paper's ADRC with the decoupling law updated from an online RLS estimate of the "
                         "payload (control/payload.py)")


_register()
