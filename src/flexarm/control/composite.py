"""[control] Composite controllers tau = tau_s + tau_f of section 3 (Fig. 2), and the PD baseline.

Reference: Liu, Liu & Meng (2018), section 3 and the settings of section 4.1.

Three schemes, by name:

``"adrc-pd"``
    Slow: tracking differentiator (TD) on ``theta_d``, linear ESO per joint,
    virtual control ``u_i = -xhat_i3 + ubar_i`` (Eq. 12) with the PD law plus
    feedforward (Eq. 13) on the TD estimates; slow torque by the decoupling law
    ``tau_s = M_thetatheta,s(theta) u`` evaluated on the design model at the
    measured angles.  Fast: LQR with boundary-layer correction (Eq. 15).
``"adrc-npd"``
    As ``"adrc-pd"`` with the nonlinear PD (``fal``) law.
``"pd"``
    The paper's comparison controller (its Ref. [14], whose exact law the
    paper does not print).  flexarm uses independent joint PD on the raw
    desired trajectory and the measured joint rates,
    ``tau_s,i = K_P,i (theta_d,i - theta_i) + K_D,i (dtheta_d,i - dtheta_i)``,
    with torque gains ``K_P,i = kp_i M_ii``, ``K_D,i = kd_i M_ii`` where
    ``M_ii`` is the diagonal of ``M_thetatheta`` of the design model at the
    trajectory's initial configuration, so that each joint alone has the
    nominal slow poles of the ADRC schemes (-2.5, -2.5); plus the same fast LQR.

Fast subsystem (section 3.2): the LQR is designed on ``(A_f, B_f)`` in the
fast time scale with ``K~ = mu^2 K`` at a configuration (default: where the
perturbation parameter is attained), weights ``Q_f = diag(100, 10, ..., 10)``
and ``R_f = diag(100, 10, ...)``.  Eq. (15) is read so that the feedback acts on
the fast variable: ``tau_f = -K_f x_f + K_f [z_s; 0] = -K_f [z - z_s; dz/dsigma]``
with ``z = q / mu^2`` and ``dz/dsigma = mu dz/dt = qdot / mu`` (the
boundary-layer correction removes the slow-manifold part of the deflection,
Remark 3.3).  ``z_s`` is Eq. (7) on the design model at the measured angles,
the controller's joint-rate estimate and ``tau_s``; it simplifies, with the
block-inverse identity ``N_qq^-1 N_thetaq^T = -M_qtheta M_thetatheta^-1``, to
``q_s = mu^2 z_s = -K^-1 [M_qtheta M_thetatheta^-1 (tau_s - H_theta,s) + H_q,s]``.
The rate of ``q`` comes from a TD on the measured ``q`` (the paper's choice)
or, optionally, from the true state.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from .._validation import choice, integer_at_least, nonnegative, positive
from .._validation import per_joint as _per_joint
from .feedback import PAPER_NPD_PARAMETERS, pd_gains_from_poles
from .tracking_differentiator import PAPER_TD_PARAMETERS
from ..model.timescale import fast_subsystem, inverse_mass_blocks, perturbation_parameter

__all__ = ["CompositeController", "from_paper", "CONTROLLER_NAMES", "lqr_gain", "default_lqr_weights",
           "scheduled_lqr_gains", "scheduled_gain"]

CONTROLLER_NAMES = ("pd", "adrc-pd", "adrc-npd")


def default_lqr_weights(arm) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The paper's ``Q_f = diag(100, 10, ..., 10)`` (2 sum m_i) and ``R_f = diag(100, 10, ...)`` (n)."""
    nq = arm.n_modes
    return (100.0,) + (10.0,) * (2 * nq - 1), (100.0,) + (10.0,) * (arm.n_joints - 1)


def lqr_gain(A, B, Q, R) -> np.ndarray:
    """Infinite-horizon LQR gain ``K = R^-1 B^T P`` with ``P`` from the algebraic Riccati equation.

    ``A^T P + P A - P B R^-1 B^T P + Q = 0`` (the stationary form of the
    paper's Riccati equation, section 3.2), solved by
    :func:`scipy.linalg.solve_continuous_are`.  The control is ``u = -K x``
    (the paper prints ``K = -R^-1 B^T P`` next to ``tau_f = -K_f x_f``, a sign
    slip: with both minus signs the loop would be unstable).
    """
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ P)


def _alpha(name, value):
    v = positive(name, value)
    if v > 1.0:
        raise ValueError(f"{name} = {value!r} is out of range: must be in (0, 1]")
    return v


@dataclass(frozen=True, kw_only=True, eq=False)
class CompositeController:
    """A composite slow + fast controller (Fig. 2).  Build with :func:`from_paper`.

    All per-joint parameters are tuples of length ``n``.  The fast gain
    ``K_f`` (``n x 2 sum m_i``), the perturbation parameter ``mu`` and the
    design configuration are computed when the controller is built and kept
    here, so a controller is a complete, immutable description.

    Attributes
    ----------
    name : str
        "pd", "adrc-pd" or "adrc-npd".
    design_arm : FlexibleArm
        The model the controller is designed on (decoupling law, slow manifold, LQR).
    slow_law : {"adrc", "pd"}
    feedback : {"pd", "npd"}
        Feedback law of the ADRC schemes (Eq. 13 or the ``fal`` law).
    kp, kd : tuple of float
        Virtual-control gains of Eq. (13); poles at -2.5 give 6.25 and 5.
    torque_kp, torque_kd : tuple of float
        Joint-torque gains of the PD baseline (N m/rad, N m s/rad).
    alpha_p, delta_p, alpha_d, delta_d : tuple of float
        ``fal`` parameters of the NPD law.
    td_r1, td_h10, td_r2, td_h20 : tuple of float
        The two cascaded TDs per joint (section 4.1).
    eso_omega0 : tuple of float
        ESO bandwidth per joint (rad/s).
    eso_extended_states : int
        Number of extended states (the paper's m), >= 1.
    eso_discretization : {"zoh", "euler"}
    fast : bool
        Use the fast LQR.
    boundary_layer_correction : bool
        Use the BLC term of Eq. (15).
    lqr_Q, lqr_R : tuple of float
        Diagonal weights.
    lqr_theta : tuple of float
        Configuration the LQR is designed at.
    mu : float
        Perturbation parameter used for the fast scaling (s).
    K_f : numpy.ndarray
        Fast gain in the fast time scale, ``tau_f = -K_f x_f``.
    rate_source : {"td", "true"}
        Source of ``dq/dt`` for the fast loop.
    rate_td_r, rate_td_h0 : float
        TD on the measured deflections (``h0 = None``: the control period).
    eso_input : {"applied", "commanded"}
        Virtual control fed to the ESO when the actuators limit the torque
        (:class:`flexarm.simulation.actuation.Actuators`): the one actually applied
        (default, no observer wind-up) or the commanded one.
    lqr_schedule : int or None
        ``None``: one LQR gain, designed at ``lqr_theta``.  An integer ``G``:
        the gain is scheduled over the configuration, designed on ``G``
        equally spaced values of ``theta_2`` in ``[0, 2 pi)`` (the fast
        subsystem of a two-link arm depends on ``theta_2`` only) and
        interpolated linearly and periodically at the measured ``theta_2``.
    K_f_schedule : numpy.ndarray
        ``(G, n, 2 sum m_i)`` gains of the schedule (``(1, ...)`` = ``K_f`` without one).
    """

    name: str
    design_arm: object
    slow_law: str
    feedback: str
    kp: tuple
    kd: tuple
    torque_kp: tuple
    torque_kd: tuple
    alpha_p: tuple
    delta_p: tuple
    alpha_d: tuple
    delta_d: tuple
    td_r1: tuple
    td_h10: tuple
    td_r2: tuple
    td_h20: tuple
    eso_omega0: tuple
    eso_extended_states: int
    eso_discretization: str
    fast: bool
    boundary_layer_correction: bool
    lqr_Q: tuple
    lqr_R: tuple
    lqr_theta: tuple
    mu: float
    K_f: np.ndarray = field(repr=False)
    rate_source: str
    rate_td_r: float
    rate_td_h0: float | None
    eso_input: str = "applied"
    lqr_schedule: int | None = None
    K_f_schedule: np.ndarray | None = field(default=None, repr=False)

    @property
    def n_joints(self) -> int:
        return self.design_arm.n_joints

    @property
    def uses_adrc(self) -> bool:
        return self.slow_law == "adrc"

    def describe(self) -> dict:
        """Plain-data summary of the settings (for reports and result metadata)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("design_arm", "K_f_schedule"):
                continue
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out


_OVERRIDABLE = {
    "kp", "kd", "poles", "torque_kp", "torque_kd", "alpha_p", "delta_p", "alpha_d", "delta_d",
    "td_r1", "td_h10", "td_r2", "td_h20", "eso_omega0", "eso_extended_states", "eso_discretization",
    "fast", "boundary_layer_correction", "lqr_Q", "lqr_R", "lqr_theta", "mu", "rate_source", "rate_td_r",
    "rate_td_h0", "initial_theta", "mu_resolution", "eso_input", "lqr_schedule",
}


def from_paper(name: str, arm, **overrides) -> CompositeController:
    """Build ``"pd"``, ``"adrc-pd"`` or ``"adrc-npd"`` with the paper's section 4.1 settings.

    Parameters
    ----------
    name : str
        One of :data:`CONTROLLER_NAMES`.
    arm : FlexibleArm
        Design model.  Per-joint paper values (TD, NPD) are given for two
        joints; for other arms joint ``i > 2`` reuses joint 2's values.
    **overrides
        Any attribute of :class:`CompositeController` except ``name``,
        ``design_arm``, ``K_f`` (which is computed), plus ``poles`` (slow
        closed-loop poles, default 2.5 -> kp = 6.25, kd = 5), ``initial_theta``
        (configuration of the PD baseline's inertia, default zeros) and
        ``mu_resolution`` (grid for mu, default 73).

    Examples
    --------
    >>> ctrl = from_paper("adrc-npd", flexarm.cases.liu2018(), eso_omega0=30.0)  # doctest: +SKIP
    """
    choice("name", name, CONTROLLER_NAMES)
    unknown = set(overrides) - _OVERRIDABLE
    if unknown:
        raise ValueError(f"unknown controller parameter(s) {sorted(unknown)}: allowed are {sorted(_OVERRIDABLE)}")
    n = arm.n_joints
    o = dict(overrides)

    poles = o.pop("poles", 2.5)
    pk = _per_joint("poles", poles, n, positive)
    gains = [pd_gains_from_poles(p) for p in pk]
    kp = _per_joint("kp", o.pop("kp", [g[0] for g in gains]), n, positive)
    kd = _per_joint("kd", o.pop("kd", [g[1] for g in gains]), n, positive)

    npd = PAPER_NPD_PARAMETERS
    tdp = PAPER_TD_PARAMETERS

    def paper_joint(table, key):
        # tables are keyed per joint 1..2 in the paper; extra joints reuse joint 2's values
        return tuple(_lookup(table, key, min(i + 1, 2)) for i in range(n))

    alpha_p = _per_joint("alpha_p", o.pop("alpha_p", paper_joint(npd, "alpha_p")), n, _alpha)
    delta_p = _per_joint("delta_p", o.pop("delta_p", paper_joint(npd, "delta_p")), n, positive)
    alpha_d = _per_joint("alpha_d", o.pop("alpha_d", paper_joint(npd, "alpha_d")), n, _alpha)
    delta_d = _per_joint("delta_d", o.pop("delta_d", paper_joint(npd, "delta_d")), n, positive)
    td_r1 = _per_joint("td_r1", o.pop("td_r1", paper_joint(tdp, "r1")), n, positive)
    td_h10 = _per_joint("td_h10", o.pop("td_h10", paper_joint(tdp, "h10")), n, positive)
    td_r2 = _per_joint("td_r2", o.pop("td_r2", paper_joint(tdp, "r2")), n, positive)
    td_h20 = _per_joint("td_h20", o.pop("td_h20", paper_joint(tdp, "h20")), n, positive)
    eso_omega0 = _per_joint("eso_omega0", o.pop("eso_omega0", 20.0), n, positive)
    eso_ext = integer_at_least("eso_extended_states", o.pop("eso_extended_states", 1), 1)
    eso_disc = choice("eso_discretization", o.pop("eso_discretization", "zoh"), ("zoh", "euler"))

    theta0 = np.asarray(o.pop("initial_theta", np.zeros(n)), dtype=float)
    if theta0.shape != (n,) or not np.all(np.isfinite(theta0)):
        raise ValueError(f"initial_theta must be {n} finite angles, got {theta0!r}")
    Mdiag = np.diag(inverse_mass_blocks(arm, theta0).M_tt)
    torque_kp = _per_joint("torque_kp", o.pop("torque_kp", tuple(np.array(kp) * Mdiag)), n, positive)
    torque_kd = _per_joint("torque_kd", o.pop("torque_kd", tuple(np.array(kd) * Mdiag)), n, positive)

    fast = bool(o.pop("fast", True))
    blc = bool(o.pop("boundary_layer_correction", True))
    Qd, Rd = default_lqr_weights(arm)
    lqr_Q = tuple(float(v) for v in o.pop("lqr_Q", Qd))
    lqr_R = tuple(float(v) for v in o.pop("lqr_R", Rd))
    if len(lqr_Q) != 2 * arm.n_modes:
        raise ValueError(f"lqr_Q must have {2 * arm.n_modes} diagonal entries (2 x modal coordinates), got {len(lqr_Q)}")
    if len(lqr_R) != n:
        raise ValueError(f"lqr_R must have {n} diagonal entries (one per joint), got {len(lqr_R)}")
    for i, v in enumerate(lqr_Q):
        nonnegative(f"lqr_Q[{i}]", v)
    for i, v in enumerate(lqr_R):
        positive(f"lqr_R[{i}]", v)
    mu = o.pop("mu", None)
    lqr_theta = o.pop("lqr_theta", None)
    resolution = o.pop("mu_resolution", None)
    if mu is None or lqr_theta is None:
        pp = perturbation_parameter(arm, resolution=resolution)
        mu = pp.mu if mu is None else mu
        lqr_theta = pp.theta if lqr_theta is None else lqr_theta
    mu = positive("mu", mu)
    lqr_theta = tuple(float(v) for v in np.asarray(lqr_theta, dtype=float).ravel())
    if len(lqr_theta) != n:
        raise ValueError(f"lqr_theta must have {n} entries (one per joint), got {len(lqr_theta)}")
    fs = fast_subsystem(arm, lqr_theta, mu)
    K_f = lqr_gain(fs.A, fs.B, np.diag(lqr_Q), np.diag(lqr_R))
    rate_source = choice("rate_source", o.pop("rate_source", "td"), ("td", "true"))
    rate_td_r = positive("rate_td_r", o.pop("rate_td_r", 1.0e6))
    h0 = o.pop("rate_td_h0", None)
    rate_td_h0 = None if h0 is None else positive("rate_td_h0", h0)
    eso_input = choice("eso_input", o.pop("eso_input", "applied"), ("applied", "commanded"))
    schedule = o.pop("lqr_schedule", None)
    if schedule is None:
        K_sched = K_f[None, :, :].copy()
    else:
        schedule = integer_at_least("lqr_schedule", schedule, 2)
        if n != 2:
            raise ValueError(f"lqr_schedule is available for two-link arms (the fast subsystem then depends on "
                             f"theta_2 only), got an arm with {n} joints; use lqr_schedule=None")
        K_sched = scheduled_lqr_gains(arm, mu, schedule, np.diag(lqr_Q), np.diag(lqr_R))
    return CompositeController(
        name=name, design_arm=arm, slow_law="pd" if name == "pd" else "adrc",
        feedback="npd" if name == "adrc-npd" else "pd", kp=kp, kd=kd, torque_kp=torque_kp, torque_kd=torque_kd,
        alpha_p=alpha_p, delta_p=delta_p, alpha_d=alpha_d, delta_d=delta_d, td_r1=td_r1, td_h10=td_h10,
        td_r2=td_r2, td_h20=td_h20, eso_omega0=eso_omega0, eso_extended_states=eso_ext,
        eso_discretization=eso_disc, fast=fast, boundary_layer_correction=blc, lqr_Q=lqr_Q, lqr_R=lqr_R,
        lqr_theta=lqr_theta, mu=mu, K_f=K_f, rate_source=rate_source, rate_td_r=rate_td_r, rate_td_h0=rate_td_h0,
        eso_input=eso_input, lqr_schedule=schedule, K_f_schedule=K_sched,
    )


def scheduled_lqr_gains(arm, mu, count, Q, R) -> np.ndarray:
    """LQR gains of the fast subsystem (section 3.2) on ``count`` values ``theta_2 = 2 pi g / count``.

    Returns an array ``(count, n, 2 sum m_i)``; ``theta_1`` is irrelevant (the
    fast subsystem of a planar arm depends on the relative angles only).
    Between grid points the simulator interpolates linearly (periodic in theta_2).
    """
    out = []
    for g in range(count):
        th = np.array([0.0, 2.0 * np.pi * g / count])
        fs = fast_subsystem(arm, th, mu)
        out.append(lqr_gain(fs.A, fs.B, Q, R))
    return np.ascontiguousarray(np.array(out))


def scheduled_gain(controller, theta) -> np.ndarray:
    """The fast gain the controller applies at configuration ``theta`` (schedule interpolated, if any)."""
    Ks = controller.K_f_schedule
    if Ks is None or Ks.shape[0] == 1:
        return controller.K_f
    G = Ks.shape[0]
    pos = (float(theta[1]) % (2.0 * np.pi)) / (2.0 * np.pi) * G
    g0 = int(np.floor(pos)) % G
    w = pos - np.floor(pos)
    return (1.0 - w) * Ks[g0] + w * Ks[(g0 + 1) % G]


def _lookup(table, key, joint):
    """Paper parameter ``key`` of joint ``joint`` (1-based) from a ``{joint: {key: value}}`` table."""
    return float(table[joint][key])
