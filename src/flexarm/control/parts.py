"""[control] Built-in controller parts on the contract of :mod:`flexarm.control.contract`.

Reference: Liu, Liu & Meng (2018), section 3 (equation numbers below are the paper's).

=====================  ==============  ==========================================================
part                   role            law
=====================  ==============  ==========================================================
:class:`TDPrefilter`   prefilter       two of Han's discrete TDs in series per joint (section 3.1)
:class:`ExtendedStateObserver`
                       estimator       linear ESO of any order per joint, ZOH current observer or
                                       forward Euler (section 3.1, Eq. 9 and the ESO equations)
:class:`DeflectionRateTD`
                       estimator       TD on every measured modal coordinate: ``dq_hat = x2``
:class:`ADRCFeedback`  slow law        ``v_i = -xhat_i3 + ubar_i`` (Eq. 12) with the PD law plus
                                       feedforward (Eq. 13) or the nonlinear PD with ``fal``
:class:`JointPD`       slow law        ``v_i = K_P,i (r_i - xhat_i1) + K_D,i (dr_i - xhat_i2)``
                                       (a torque: use it without decoupling)
:class:`MassDecoupling`
                       decoupling      ``tau_s = M_thetatheta,s(theta_m) v`` (section 3.1)
:class:`LQRFastLaw`    fast law        ``tau_f = -K_f [(q - q_s)/mu^2; dq/mu]`` (Eq. 15 with the
                                       boundary-layer correction, q_s from Eq. 7)
=====================  ==============  ==========================================================

Each part's compiled step is in :mod:`flexarm.control._kernels`, its Python step
here (plain NumPy, written from the equations and the reference blocks of
:mod:`flexarm.control._reference`); tests compare the two through the loops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .._validation import RANGES, boolean, choice, describe, integer_in, is_number, per_entry, physical, ranged, \
    real_array
from . import _kernels as ck
from . import _reference as cref
from .contract import Decoupling, Estimator, FastLaw, Prefilter, SlowLaw

__all__ = ["TDPrefilter", "ExtendedStateObserver", "DeflectionRateTD", "ADRCFeedback", "JointPD",
           "MassDecoupling", "LQRFastLaw"]


#: Largest number of extended states of the ESO (an observer of 2 + 10 states per joint): the ZOH pole
#: placement of higher orders is numerically meaningless at the bandwidths of RANGES["bandwidth"].
MAX_EXTENDED_STATES = 10


def _tuple(name, value, check):
    """A per-joint tuple: a number (all joints) or a non-empty sequence (length checked against the design arm by
    :meth:`check`); every entry checked by ``check(name, value)``."""
    return per_entry(name, value, check)


def _broadcast(name, values, n):
    if len(values) == 1:
        return values * n
    if len(values) != n:
        raise ValueError(f"{name} must have {n} entries (one per joint) or one for all, got {len(values)}")
    return values


def _nonzero(name, value):
    """The ESO's input gain: a real number whose magnitude lies in ``RANGES["eso_b0"]`` (either sign)."""
    if not is_number(value):
        physical(name, value, "eso_b0")  # raises, naming the type
    v = float(value)
    low, high, _, what = RANGES["eso_b0"]
    if not (math.isfinite(v) and low <= abs(v) <= high):
        raise ValueError(f"{name} = {describe(value)} is out of range: its magnitude must be in [{low:g}, {high:g}] "
                         f"({what})")
    return v


_alpha = ranged("fal_alpha", low_open=True)


# --------------------------------------------------------------------------------------------- prefilter
def _td_prefilter_py(k, t, bus, par, h, state):
    for i in range(bus.ref.shape[0]):
        state[i, 0], state[i, 1] = cref.td_step_ref(state[i, 0], state[i, 1], bus.ref[i, 0], par[i, 0], par[i, 1], h[0])
        state[i, 2], state[i, 3] = cref.td_step_ref(state[i, 2], state[i, 3], state[i, 1], par[i, 2], par[i, 3], h[0])
    bus.r[:, 0] = state[:, 0]
    bus.r[:, 1] = state[:, 1]
    bus.r[:, 2] = state[:, 3]
    return True


@dataclass(frozen=True, kw_only=True)
class TDPrefilter(Prefilter):
    """Two tracking differentiators in series per joint (section 3.1), the step being the control period.

    Stage 1 (``r1``, ``h10``) tracks ``theta_d``: ``x1 -> theta_d``, ``x2 -> dtheta_d``;
    stage 2 (``r2``, ``h20``) tracks stage 1's rate, its ``x2`` estimating
    ``ddtheta_d``.  ``r = [x1_1, x2_1, x2_2]``.  Stage 1 starts at the initial
    reference angle, everything else at zero.  Per-joint tuples (one value: all joints).
    """

    r1: tuple
    h10: tuple
    r2: tuple
    h20: tuple
    compiled_step = staticmethod(ck.td_prefilter_step_k)
    python_step = staticmethod(_td_prefilter_py)
    state_arrays = ("state",)

    def __post_init__(self):
        for name, rng in (("r1", "td_speed"), ("h10", "td_filter"), ("r2", "td_speed"), ("h20", "td_filter")):
            object.__setattr__(self, name, _tuple(name, getattr(self, name), ranged(rng)))

    def check(self, arm):
        for name in ("r1", "h10", "r2", "h20"):
            _broadcast(name, getattr(self, name), arm.n_joints)

    def arrays(self, ctx):
        n = ctx.n_joints
        par = np.array([_broadcast(k, getattr(self, k), n) for k in ("r1", "h10", "r2", "h20")], dtype=float).T.copy()
        state = np.zeros((n, 4))
        state[:, 0] = ctx.reference0[:, 0]
        return {"par": par, "h": np.array([ctx.control_period]), "state": state}


# --------------------------------------------------------------------------------------------- estimators
def _eso_py(k, t, bus, Phi, Gamma, gain, b0, kind, h, state, y_prev, work):
    for i in range(bus.theta_m.shape[0]):
        if kind[0] == 0:
            state[i] = cref.eso_step_zoh_ref(state[i], bus.theta_m[i], bus.u_prev[i], Phi[i], Gamma[i], gain[i])
        else:
            state[i] = cref.eso_step_euler_ref(state[i], y_prev[i], bus.u_prev[i], gain[i], b0[i], h[0])
        y_prev[i] = bus.theta_m[i]
    bus.xhat[:, :] = state[:, :3]
    return True


@dataclass(frozen=True, kw_only=True)
class ExtendedStateObserver(Estimator):
    """Linear ESO per joint with ``2 + extended_states`` states (section 3.1), fed ``theta_m`` and ``u_prev``.

    Gains from ``(s + omega0)^(2 + m)`` (:func:`flexarm.control.eso_gains`); input gain
    ``b0`` in ``x2' = x3 + b0 u`` (1: the virtual-control form of Eq. 9, the paper's).
    ``discretization="zoh"``: exact ZOH current observer (poles at ``exp(-omega0 T)``);
    ``"euler"``: forward Euler on the previous measurement
    (:class:`flexarm.control.LinearESO`).  Writes ``xhat = (x1, x2, x3)`` (angle,
    rate, total disturbance); records its whole state as the signal ``"eso"``.
    """

    omega0: tuple
    extended_states: int = 1
    discretization: str = "zoh"
    b0: tuple = (1.0,)
    compiled_step = staticmethod(ck.eso_estimator_step_k)
    python_step = staticmethod(_eso_py)
    state_arrays = ("state", "y_prev")
    signals = {"eso": "state"}
    is_eso = True

    def __post_init__(self):
        object.__setattr__(self, "omega0", _tuple("omega0", self.omega0, ranged("bandwidth")))
        object.__setattr__(self, "extended_states", integer_in(
            "extended_states", self.extended_states, 1, MAX_EXTENDED_STATES,
            "an observer of at most 12 states per joint; higher orders cannot be placed accurately"))
        choice("discretization", self.discretization, ("zoh", "euler"))

        object.__setattr__(self, "b0", _tuple("b0", self.b0, _nonzero))

    @property
    def n_states(self) -> int:
        return 2 + self.extended_states

    def check(self, arm):
        _broadcast("omega0", self.omega0, arm.n_joints)
        _broadcast("b0", self.b0, arm.n_joints)

    def observers(self, n, period):
        """The :class:`flexarm.control.LinearESO` of every joint at control period ``period``."""
        from .eso import LinearESO

        w = _broadcast("omega0", self.omega0, n)
        b = _broadcast("b0", self.b0, n)
        return [LinearESO(omega0=w[i], dt=period, extended_states=self.extended_states, b0=b[i],
                          discretization=self.discretization) for i in range(n)]

    def arrays(self, ctx):
        n, ne = ctx.n_joints, self.n_states
        Phi, Gamma, gain = np.zeros((n, ne, ne)), np.zeros((n, ne)), np.zeros((n, ne))
        b0 = np.array(_broadcast("b0", self.b0, n), dtype=float)
        for i, obs in enumerate(self.observers(n, ctx.control_period)):
            disc = obs.discrete()
            if self.discretization == "zoh":
                Phi[i], Gamma[i], gain[i] = disc
            else:
                gain[i] = disc[0]
        state = np.zeros((n, ne))
        state[:, 0] = ctx.theta0
        return {"Phi": Phi, "Gamma": Gamma, "gain": gain, "b0": b0,
                "kind": np.array([0 if self.discretization == "zoh" else 1], dtype=np.int64),
                "h": np.array([ctx.control_period]), "state": state, "y_prev": np.array(ctx.theta0, dtype=float),
                "work": np.zeros(ne)}


def _rate_td_py(k, t, bus, par, state):
    for j in range(bus.q_m.shape[0]):
        state[j, 0], state[j, 1] = cref.td_step_ref(state[j, 0], state[j, 1], bus.q_m[j], par[0], par[1], par[2])
    bus.dq_hat[:] = state[:, 1]
    return True


@dataclass(frozen=True, kw_only=True)
class DeflectionRateTD(Estimator):
    """Tracking differentiator on every measured modal coordinate: ``dq_hat = x2`` (the paper's source of ``dq``).

    ``r`` speed factor, ``h0`` filter factor (``None``: the control period, the
    fastest the TD allows).  In its linear zone it is the critically damped filter
    ``1 / (h0 s + 1)^2`` on ``q`` with ``x2`` its rate.  Starts at the initial
    measured deflection, rate zero.
    """

    r: float = 1.0e6
    h0: float | None = None
    compiled_step = staticmethod(ck.deflection_rate_td_step_k)
    python_step = staticmethod(_rate_td_py)
    state_arrays = ("state",)

    def __post_init__(self):
        object.__setattr__(self, "r", physical("r", self.r, "td_speed"))
        if self.h0 is not None:
            object.__setattr__(self, "h0", physical("h0", self.h0, "td_filter"))

    def filter_factor(self, period) -> float:
        return float(period if self.h0 is None else self.h0)

    def arrays(self, ctx):
        state = np.zeros((ctx.n_modes, 2))
        state[:, 0] = ctx.q0
        return {"par": np.array([self.r, self.filter_factor(ctx.control_period), ctx.control_period]),
                "state": state}


# --------------------------------------------------------------------------------------------- slow laws
def _adrc_feedback_py(k, t, bus, gains, kind):
    for i in range(bus.v.shape[0]):
        kp, kd, ap, dp, ad, dd = gains[i]
        bus.v[i] = cref.virtual_control_ref(int(kind[0]), bus.r[i, 0], bus.r[i, 1], bus.r[i, 2], bus.xhat[i, 0],
                                            bus.xhat[i, 1], bus.xhat[i, 2], kp, kd, ap, dp, ad, dd)
    return True


@dataclass(frozen=True, kw_only=True)
class ADRCFeedback(SlowLaw):
    """ESO-compensated virtual control ``v_i = -xhat_i3 + ubar_i`` (Eq. 12).

    ``law="pd"``: ``ubar_i = ddr_i + kd (dr_i - xhat_i2) + kp (r_i - xhat_i1)`` (Eq. 13);
    ``law="npd"``: the errors through ``fal(e, alpha, delta)`` (section 3.1).  On the
    shaped reference ``r`` and the estimates ``xhat``; an acceleration, to be decoupled
    (:class:`MassDecoupling`).  Per-joint tuples (one value: all joints).
    """

    law: str = "pd"
    kp: tuple = (6.25,)
    kd: tuple = (5.0,)
    alpha_p: tuple = (1.0,)
    delta_p: tuple = (1.0,)
    alpha_d: tuple = (1.0,)
    delta_d: tuple = (1.0,)
    compiled_step = staticmethod(ck.adrc_feedback_step_k)
    python_step = staticmethod(_adrc_feedback_py)

    def __post_init__(self):
        choice("law", self.law, ("pd", "npd"))
        for name, check in (("kp", ranged("virtual_kp")), ("kd", ranged("virtual_kd")), ("alpha_p", _alpha),
                            ("delta_p", ranged("fal_delta")), ("alpha_d", _alpha), ("delta_d", ranged("fal_delta"))):
            object.__setattr__(self, name, _tuple(name, getattr(self, name), check))

    def check(self, arm):
        for name in ("kp", "kd", "alpha_p", "delta_p", "alpha_d", "delta_d"):
            _broadcast(name, getattr(self, name), arm.n_joints)

    def slopes(self, n):
        """``(kp, kd)`` of the law linearised at zero error (``kp fal'(0)`` for NPD: ``delta^(alpha - 1)``)."""
        kp = np.array(_broadcast("kp", self.kp, n), float)
        kd = np.array(_broadcast("kd", self.kd, n), float)
        if self.law == "npd":
            kp = kp * np.array(_broadcast("delta_p", self.delta_p, n)) ** (np.array(_broadcast("alpha_p", self.alpha_p, n)) - 1.0)
            kd = kd * np.array(_broadcast("delta_d", self.delta_d, n)) ** (np.array(_broadcast("alpha_d", self.alpha_d, n)) - 1.0)
        return kp, kd

    def arrays(self, ctx):
        n = ctx.n_joints
        g = np.array([_broadcast(k, getattr(self, k), n) for k in ("kp", "kd", "alpha_p", "delta_p", "alpha_d",
                                                                   "delta_d")], dtype=float).T.copy()
        return {"gains": g, "kind": np.array([0 if self.law == "pd" else 1], dtype=np.int64)}


def _joint_pd_py(k, t, bus, gains):
    bus.v[:] = gains[:, 0] * (bus.r[:, 0] - bus.xhat[:, 0]) + gains[:, 1] * (bus.r[:, 1] - bus.xhat[:, 1])
    return True


@dataclass(frozen=True, kw_only=True)
class JointPD(SlowLaw):
    """Independent joint PD, a torque: ``v_i = K_P,i (r_i - xhat_i1) + K_D,i (dr_i - xhat_i2)`` (N m).

    Without an estimator ``xhat`` is the measured angle and rate (the paper's PD
    baseline, its Ref. [14]); use with :class:`flexarm.controllers.NoDecoupling`.
    """

    kp: tuple
    kd: tuple
    compiled_step = staticmethod(ck.joint_pd_step_k)
    python_step = staticmethod(_joint_pd_py)

    def __post_init__(self):
        object.__setattr__(self, "kp", _tuple("kp", self.kp, ranged("torque_kp")))
        object.__setattr__(self, "kd", _tuple("kd", self.kd, ranged("torque_kd")))

    def check(self, arm):
        _broadcast("kp", self.kp, arm.n_joints)
        _broadcast("kd", self.kd, arm.n_joints)

    def gains(self, n):
        return np.array(_broadcast("kp", self.kp, n), float), np.array(_broadcast("kd", self.kd, n), float)

    def arrays(self, ctx):
        kp, kd = self.gains(ctx.n_joints)
        return {"gains": np.column_stack([kp, kd])}


# --------------------------------------------------------------------------------------------- decoupling
def _mass_decoupling_py(k, t, bus, L):
    n = bus.v.shape[0]
    bus.tau_s[:] = bus.M[:n, :n] @ bus.v
    return True


def _mass_decoupling_inverse_py(k, t, bus, dtau, L):
    n = dtau.shape[0]
    Mtt = bus.M[:n, :n]
    if not np.all(np.linalg.eigvalsh(Mtt) > 0):
        return False
    dtau[:] = np.linalg.solve(Mtt, dtau)
    return True


@dataclass(frozen=True, kw_only=True)
class MassDecoupling(Decoupling):
    """Decoupling law ``tau_s = M_thetatheta,s(theta_m) v`` on the design model (section 3.1, ``q = 0``)."""

    compiled_step = staticmethod(ck.mass_decoupling_step_k)
    python_step = staticmethod(_mass_decoupling_py)
    compiled_inverse = staticmethod(ck.mass_decoupling_inverse_k)
    python_inverse = staticmethod(_mass_decoupling_inverse_py)
    needs_design_model = True
    failure = "the design-model mass matrix lost positive definiteness"

    def arrays(self, ctx):
        return {"L": np.zeros((ctx.n_joints, ctx.n_joints))}


# --------------------------------------------------------------------------------------------- fast law
def _lqr_fast_py(k, t, bus, K_table, K_work, par, flags, K_inv, L, acc, rhs_q, qs):
    from ..model import _reference as mref

    G = K_table.shape[0]
    if G == 1:
        K = K_table[0]
    else:
        pos = (bus.theta_m[1] % (2 * np.pi)) / (2 * np.pi) * G
        g0 = int(np.floor(pos)) % G
        w = pos - np.floor(pos)
        K = (1 - w) * K_table[g0] + w * K_table[(g0 + 1) % G]
    mu = par[0]
    n = bus.tau_f.shape[0]
    zs = np.zeros(bus.q_m.shape[0])
    if flags[0] == 1:
        try:
            zs = mref.quasi_static_deflection_blocks(bus.M, bus.H, bus.tau_s, K_inv, n) / mu**2
        except np.linalg.LinAlgError:
            return False
    from ..model.timescale import boundary_layer_correction

    # Eq. (15): tau_f = -K_f x_f + K_f [z_s; 0] with x_f = [z; dz/dsigma] = [q / mu^2; dq / mu]
    bus.tau_f[:] = -K @ np.concatenate([bus.q_m / mu**2, bus.dq_hat / mu]) + boundary_layer_correction(K, zs)
    return True


@dataclass(frozen=True, kw_only=True, eq=False)
class LQRFastLaw(FastLaw):
    """LQR on the fast subsystem with the boundary-layer correction (section 3.2, Eq. 15).

    ``tau_f = -K_f x_f + K_f [z_s; 0] = -K_f [(q - q_s)/mu^2; dq/mu]`` with ``z = q / mu^2``,
    ``dz/dsigma = dq / mu`` and ``q_s = mu^2 z_s`` the slow manifold (Eq. 7) on the design
    model at the measured angles, the rate estimate and ``tau_s``
    (:func:`flexarm.model.timescale.quasi_static_deflection`).  ``gains`` is ``(n, 2 nq)``
    (one gain) or ``(G, n, 2 nq)``: a schedule over ``theta_2`` in ``[0, 2 pi)``,
    interpolated linearly and periodically at the measured ``theta_2``
    (:func:`flexarm.controllers.scheduled_gain`).  ``dq`` is ``bus.dq_hat``
    (:class:`DeflectionRateTD`, or the true rate without one).
    """

    gains: np.ndarray = field(repr=False)
    mu: float
    boundary_layer_correction: bool = True
    compiled_step = staticmethod(ck.lqr_fast_step_k)
    python_step = staticmethod(_lqr_fast_py)
    needs_design_model = True
    failure = "the design-model mass matrix lost positive definiteness"

    def __post_init__(self):
        K = real_array("gains", self.gains)
        if K.ndim == 2:
            K = K[None]
        if K.ndim != 3 or K.shape[0] < 1 or K.size == 0 or not np.all(np.isfinite(K)):
            raise ValueError(f"gains must be a finite (n, 2 nq) or (G, n, 2 nq) array, got shape {K.shape}"
                             + ("" if K.size == 0 or np.all(np.isfinite(K)) else " with non-finite entries"))
        K.flags.writeable = False
        object.__setattr__(self, "gains", K)
        object.__setattr__(self, "mu", physical("mu", self.mu, "perturbation"))
        object.__setattr__(self, "boundary_layer_correction",
                           boolean("boundary_layer_correction", self.boundary_layer_correction))

    @property
    def K_f(self) -> np.ndarray:
        """The (first) gain, ``(n, 2 nq)``."""
        return self.gains[0]

    def check(self, arm):
        want = (arm.n_joints, 2 * arm.n_modes)
        if self.gains.shape[1:] != want:
            raise ValueError(f"gains must have shape (G, {want[0]}, {want[1]}) for the design arm, got {self.gains.shape}")
        if self.gains.shape[0] > 1 and arm.n_joints != 2:
            raise ValueError("a gain schedule (G > 1) is over theta_2 and needs a two-link arm")

    def describe(self):
        return {"part": self.label, "mu": self.mu, "boundary_layer_correction": self.boundary_layer_correction,
                "schedule_points": int(self.gains.shape[0]), "K_f": self.gains[0].tolist()}

    def arrays(self, ctx):
        arm = ctx.design_arm
        n, nq = ctx.n_joints, ctx.n_modes
        K_inv = np.linalg.inv(arm.arrays.stiff[n:, n:])
        return {"K_table": np.ascontiguousarray(self.gains), "K_work": np.zeros((n, 2 * nq)),
                "par": np.array([self.mu]), "flags": np.array([int(self.boundary_layer_correction)], dtype=np.int64),
                "K_inv": K_inv, "L": np.zeros((n, n)), "acc": np.zeros(n), "rhs_q": np.zeros(nq), "qs": np.zeros(nq)}

