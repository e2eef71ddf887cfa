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

from .._validation import (angles, boolean, choice, describe, integer_at_least, integer_in, per_entry,
                           physical, ranged)
from .contract import (BUS_FIELDS, ROLES, Bus, Controller, Decoupling, Estimator, FastLaw, NoDecoupling, NoFastLaw,
                       NoPrefilter, Part, Prefilter, RunContext, SlowLaw, SlowPathWarning)
from .feedback import PAPER_NPD_PARAMETERS, pd_gains_from_poles
from .parts import (MAX_EXTENDED_STATES, ADRCFeedback, DeflectionRateTD, ExtendedStateObserver, JointPD, LQRFastLaw,
                    MassDecoupling, TDPrefilter)
from .tracking_differentiator import PAPER_TD_PARAMETERS
from ..model.timescale import fast_subsystem, inverse_mass_blocks, perturbation_parameter

__all__ = ["CompositeController", "PaperController", "from_paper", "CONTROLLER_NAMES", "PAPER_CONTROLLER_NAMES",
           "build", "register", "register_wrapper", "controller_names", "controller_parameters", "lqr_gain", "default_lqr_weights",
           "scheduled_lqr_gains", "scheduled_gain",
           # the contract (flexarm.control.contract) and the built-in parts (flexarm.control.parts)
           "Controller", "Part", "Prefilter", "Estimator", "SlowLaw", "Decoupling", "FastLaw", "NoPrefilter",
           "NoDecoupling", "NoFastLaw", "RunContext", "Bus", "BUS_FIELDS", "ROLES", "SlowPathWarning",
           "TDPrefilter", "ExtendedStateObserver", "DeflectionRateTD", "ADRCFeedback", "JointPD", "MassDecoupling",
           "LQRFastLaw"]

#: The paper's three schemes (section 4), the default set of ``flexarm reproduce``.
PAPER_CONTROLLER_NAMES = ("pd", "adrc-pd", "adrc-npd")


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
    import scipy.linalg

    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ P)


_alpha = ranged("fal_alpha", low_open=True)

#: Largest gain schedule (``lqr_schedule``): one LQR design per 0.1 degree of theta_2.
MAX_SCHEDULE_POINTS = 3600


def _per_joint(name, value, n, check, what="entries (one per joint)", scalar=True):
    """A number (broadcast to all ``n`` joints, if ``scalar``) or a sequence of ``n`` entries, each checked."""
    if scalar and not isinstance(value, (list, tuple, np.ndarray)):
        return tuple(check(name, value) for _ in range(n))
    if isinstance(value, np.ndarray) and value.ndim == 0 and scalar:
        return tuple(check(name, value) for _ in range(n))
    return per_entry(name, value, check, n, scalar=False, what=what)


def check_resolution(name, value, n_joints):
    """Grid points per joint of the perturbation-parameter search (:func:`perturbation_parameter`)."""
    from ..model.timescale import MAX_GRID_POINTS

    v = integer_at_least(name, value, 2)
    points = v ** max(n_joints - 1, 1)
    if points > MAX_GRID_POINTS:
        raise ValueError(f"{name} = {describe(value)} is out of range: {v} points per joint give {points:.3g} grid "
                         f"points on a {n_joints}-joint arm, more than {MAX_GRID_POINTS:,}")
    return v


def _fast_lqr(where, fs, Q, R, mu, theta):
    """The LQR gain of the fast subsystem, or a ``ValueError`` naming the settings if it has no stabilising one."""
    try:
        with np.errstate(all="ignore"):
            K = lqr_gain(fs.A, fs.B, Q, R)
        ok = np.all(np.isfinite(K)) and np.max(np.linalg.eigvals(fs.A - fs.B @ K).real) < 0.0
    except (np.linalg.LinAlgError, ValueError):
        ok = False
    if not ok:
        raise ValueError(
            f"{where}the fast-subsystem LQR (section 3.2) has no accurate stabilising solution for mu = {mu:.6g} s, "
            f"lqr_theta = {describe(tuple(float(t) for t in theta))}, lqr_Q = {describe(tuple(map(float, np.diag(Q))))}, "
            f"lqr_R = {describe(tuple(map(float, np.diag(R))))}: keep mu near the arm's perturbation parameter "
            f"(flexarm.perturbation_parameter) and the weights within a few decades of each other")
    return K


@dataclass(frozen=True, kw_only=True, eq=False)
class PaperController(Controller):
    """The paper's composite slow + fast schemes (Fig. 2) on the contract.  Build with :func:`from_paper`.

    A :class:`flexarm.controllers.Controller` whose parts are derived from the paper's
    flat settings below when it is built (so ``dataclasses.replace`` keeps them
    consistent):

    ============== ============================== ==================================
    part           ``"adrc-pd"`` / ``"adrc-npd"``  ``"pd"``
    ============== ============================== ==================================
    prefilter      :class:`TDPrefilter`            :class:`NoPrefilter`
    estimator      :class:`ExtendedStateObserver`, (:class:`DeflectionRateTD`)
                   (:class:`DeflectionRateTD`)
    slow law       :class:`ADRCFeedback` pd / npd  :class:`JointPD` (torque gains)
    decoupling     :class:`MassDecoupling`         :class:`NoDecoupling`
    fast law       :class:`LQRFastLaw` (``fast``), else :class:`NoFastLaw`
    ============== ============================== ==================================

    (:class:`DeflectionRateTD` when ``fast`` and ``rate_source="td"``; with
    ``rate_source="true"`` the fast law gets the true deflection rates.)  All
    per-joint parameters are tuples of length ``n``.  The fast gain ``K_f``
    (``n x 2 sum m_i``), the perturbation parameter ``mu`` and the design
    configuration are computed when the controller is built and kept here.

    Attributes
    ----------
    name : str
        "pd", "adrc-pd" or "adrc-npd".
    design_arm : FlexibleArm
        The model the controller is designed on (decoupling law, slow manifold, LQR).
    slow_kind : {"adrc", "pd"}
        ESO-based ADRC (TD, ESO, Eq. 12-13, decoupling) or the joint PD baseline.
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

    slow_law: SlowLaw = None
    slow_kind: str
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
    lqr_schedule: int | None = None
    K_f_schedule: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self):
        adrc = self.slow_kind == "adrc"
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        K_sched = self.K_f_schedule if self.K_f_schedule is not None else np.asarray(self.K_f)[None]
        estimators = []
        if adrc:
            set_("prefilter", TDPrefilter(r1=self.td_r1, h10=self.td_h10, r2=self.td_r2, h20=self.td_h20))
            estimators.append(ExtendedStateObserver(omega0=self.eso_omega0, extended_states=self.eso_extended_states,
                                                    discretization=self.eso_discretization))
            set_("slow_law", ADRCFeedback(law=self.feedback, kp=self.kp, kd=self.kd, alpha_p=self.alpha_p,
                                          delta_p=self.delta_p, alpha_d=self.alpha_d, delta_d=self.delta_d))
            set_("decoupling", MassDecoupling())
        else:
            set_("prefilter", NoPrefilter())
            set_("slow_law", JointPD(kp=self.torque_kp, kd=self.torque_kd))
            set_("decoupling", NoDecoupling())
        if self.fast and self.rate_source == "td":
            estimators.append(DeflectionRateTD(r=self.rate_td_r, h0=self.rate_td_h0))
        set_("estimator", tuple(estimators))
        set_("fast_law", LQRFastLaw(gains=K_sched, mu=self.mu, boundary_layer_correction=self.boundary_layer_correction)
             if self.fast else NoFastLaw())
        super().__post_init__()

    @property
    def uses_adrc(self) -> bool:
        return self.slow_kind == "adrc"

    def describe(self) -> dict:
        """Plain-data summary of the settings (for reports and result metadata)."""
        out = {}
        skip = ("design_arm", "K_f_schedule", "prefilter", "estimator", "slow_law", "decoupling", "fast_law")
        for f in dataclasses.fields(self):
            if f.name in skip:
                continue
            v = getattr(self, f.name)
            out["slow_law" if f.name == "slow_kind" else f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out


#: The earlier name of :class:`PaperController`.
CompositeController = PaperController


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
        One of :data:`PAPER_CONTROLLER_NAMES`.
    arm : FlexibleArm
        Design model.  Per-joint paper values (TD, NPD) are given for two
        joints; for other arms joint ``i > 2`` reuses joint 2's values.
    **overrides
        Any attribute of :class:`CompositeController` except ``name``,
        ``design_arm``, ``K_f`` (which is computed), plus ``poles`` (slow
        closed-loop poles, default 2.5 -> kp = 6.25, kd = 5), ``initial_theta``
        (configuration of the PD baseline's inertia, default zeros) and
        ``mu_resolution`` (grid for mu, default 73).

    Raises
    ------
    ValueError, TypeError
        Before any design work, for any override that is not of its type (a number is
        never a string, a boolean never ``"no"`` or ``0``), not of the arm's size (per-joint
        tuples, ``2 sum m_i`` LQR state weights) or outside its range
        (``flexarm._validation.RANGES``: bandwidths and poles 1e-6 .. 1e6 rad/s, ``mu``
        1e-8 .. 1e4 s, angles within 1000 rad, ...; ``docs/reliability.md``); and when the
        fast-subsystem Riccati equation has no accurate stabilising solution for the
        given ``mu``, weights and configuration (the message names them).

    Examples
    --------
    >>> ctrl = from_paper("adrc-npd", flexarm.cases.liu2018(), eso_omega0=30.0)  # doctest: +SKIP
    """
    choice("name", name, PAPER_CONTROLLER_NAMES)
    from ..model.arm import FlexibleArm

    if not isinstance(arm, FlexibleArm):
        raise TypeError(f"arm must be a flexarm.FlexibleArm, got {describe(arm)} of type {type(arm).__name__}")
    unknown = set(overrides) - _OVERRIDABLE
    if unknown:
        raise ValueError(f"unknown controller parameter(s) {sorted(unknown)}: allowed are {sorted(_OVERRIDABLE)}")
    n = arm.n_joints
    o = dict(overrides)

    # every override is checked here, before the (costly) perturbation parameter and LQR design
    poles = o.pop("poles", 2.5)
    pk = _per_joint("poles", poles, n, ranged("bandwidth"))
    gains = [pd_gains_from_poles(p) for p in pk]
    kp = _per_joint("kp", o.pop("kp", [g[0] for g in gains]), n, ranged("virtual_kp"))
    kd = _per_joint("kd", o.pop("kd", [g[1] for g in gains]), n, ranged("virtual_kd"))

    npd = PAPER_NPD_PARAMETERS
    tdp = PAPER_TD_PARAMETERS

    def paper_joint(table, key):
        # tables are keyed per joint 1..2 in the paper; extra joints reuse joint 2's values
        return tuple(_lookup(table, key, min(i + 1, 2)) for i in range(n))

    alpha_p = _per_joint("alpha_p", o.pop("alpha_p", paper_joint(npd, "alpha_p")), n, _alpha)
    delta_p = _per_joint("delta_p", o.pop("delta_p", paper_joint(npd, "delta_p")), n, ranged("fal_delta"))
    alpha_d = _per_joint("alpha_d", o.pop("alpha_d", paper_joint(npd, "alpha_d")), n, _alpha)
    delta_d = _per_joint("delta_d", o.pop("delta_d", paper_joint(npd, "delta_d")), n, ranged("fal_delta"))
    td_r1 = _per_joint("td_r1", o.pop("td_r1", paper_joint(tdp, "r1")), n, ranged("td_speed"))
    td_h10 = _per_joint("td_h10", o.pop("td_h10", paper_joint(tdp, "h10")), n, ranged("td_filter"))
    td_r2 = _per_joint("td_r2", o.pop("td_r2", paper_joint(tdp, "r2")), n, ranged("td_speed"))
    td_h20 = _per_joint("td_h20", o.pop("td_h20", paper_joint(tdp, "h20")), n, ranged("td_filter"))
    eso_omega0 = _per_joint("eso_omega0", o.pop("eso_omega0", 20.0), n, ranged("bandwidth"))
    eso_ext = integer_in("eso_extended_states", o.pop("eso_extended_states", 1), 1, MAX_EXTENDED_STATES,
                         "an observer of at most 12 states per joint; higher orders cannot be placed accurately")
    eso_disc = choice("eso_discretization", o.pop("eso_discretization", "zoh"), ("zoh", "euler"))
    theta0 = np.array(angles("initial_theta", o.pop("initial_theta", (0.0,) * n), n))
    user_torque_kp, user_torque_kd = o.pop("torque_kp", None), o.pop("torque_kd", None)
    if user_torque_kp is not None:
        user_torque_kp = _per_joint("torque_kp", user_torque_kp, n, ranged("torque_kp"))
    if user_torque_kd is not None:
        user_torque_kd = _per_joint("torque_kd", user_torque_kd, n, ranged("torque_kd"))
    fast = boolean("fast", o.pop("fast", True))
    blc = boolean("boundary_layer_correction", o.pop("boundary_layer_correction", True))
    Qd, Rd = default_lqr_weights(arm)
    nz = 2 * arm.n_modes
    lqr_Q = _per_joint("lqr_Q", o.pop("lqr_Q", Qd), nz, ranged("lqr_Q"), what="diagonal entries (2 x modal coordinates)",
                       scalar=False)
    lqr_R = _per_joint("lqr_R", o.pop("lqr_R", Rd), n, ranged("lqr_R"), what="diagonal entries (one per joint)",
                       scalar=False)
    mu = o.pop("mu", None)
    mu = None if mu is None else physical("mu", mu, "perturbation")
    lqr_theta = o.pop("lqr_theta", None)
    lqr_theta = None if lqr_theta is None else angles("lqr_theta", lqr_theta, n)
    resolution = o.pop("mu_resolution", None)
    resolution = None if resolution is None else check_resolution("mu_resolution", resolution, n)
    rate_source = choice("rate_source", o.pop("rate_source", "td"), ("td", "true"))
    rate_td_r = physical("rate_td_r", o.pop("rate_td_r", 1.0e6), "td_speed")
    h0 = o.pop("rate_td_h0", None)
    rate_td_h0 = None if h0 is None else physical("rate_td_h0", h0, "td_filter")
    eso_input = choice("eso_input", o.pop("eso_input", "applied"), ("applied", "commanded"))
    schedule = o.pop("lqr_schedule", None)
    if schedule is not None:
        schedule = integer_in("lqr_schedule", schedule, 2, MAX_SCHEDULE_POINTS,
                              "gain points over theta_2 in [0, 2 pi), at most one per 0.1 degree")
        if n != 2:
            raise ValueError(f"lqr_schedule is available for two-link arms (the fast subsystem then depends on "
                             f"theta_2 only), got an arm with {n} joints; use lqr_schedule=None")

    # the design: PD torque gains at the initial configuration, mu, the fast LQR
    Mdiag = np.diag(inverse_mass_blocks(arm, theta0).M_tt)
    torque_kp = user_torque_kp if user_torque_kp is not None else _per_joint(
        "torque_kp (kp M_ii at initial_theta)", tuple(np.array(kp) * Mdiag), n, ranged("torque_kp"))
    torque_kd = user_torque_kd if user_torque_kd is not None else _per_joint(
        "torque_kd (kd M_ii at initial_theta)", tuple(np.array(kd) * Mdiag), n, ranged("torque_kd"))
    if mu is None or lqr_theta is None:
        pp = perturbation_parameter(arm, resolution=resolution)
        mu = physical("mu (the arm's perturbation parameter)", pp.mu, "perturbation") if mu is None else mu
        lqr_theta = tuple(float(t) for t in pp.theta) if lqr_theta is None else lqr_theta
    fs = fast_subsystem(arm, lqr_theta, mu)
    K_f = _fast_lqr("", fs, np.diag(lqr_Q), np.diag(lqr_R), mu, lqr_theta)
    if schedule is None:
        K_sched = K_f[None, :, :].copy()
    else:
        K_sched = scheduled_lqr_gains(arm, mu, schedule, np.diag(lqr_Q), np.diag(lqr_R))
    return PaperController(
        name=name, design_arm=arm, slow_kind="pd" if name == "pd" else "adrc",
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
        out.append(_fast_lqr(f"lqr_schedule = {count}: at theta_2 = {th[1]:.4g} rad ", fs, Q, R, mu, th))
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


# --------------------------------------------------------------------------------------------- registry
@dataclass(frozen=True)
class _Entry:
    name: str
    builder: object
    parameters: frozenset | None
    description: str
    check: object = None


_REGISTRY: dict[str, _Entry] = {}
_WRAPPERS: dict[str, _Entry] = {}


def register(name: str, builder, *, parameters=None, description: str = "", replace: bool = False) -> None:
    """Register a controller under ``name`` for :func:`build`, the CLI, sweep specs and ``flexarm reproduce``.

    Parameters
    ----------
    name : str
        Registry name (lower case, e.g. ``"ct-lqr"``).
    builder : callable
        ``builder(arm, **params) -> Controller``; it validates its parameters.
    parameters : iterable of str, optional
        The parameter names ``builder`` accepts (for sweep specs and error messages);
        ``None``: not declared (anything is passed on).
    description : str
        One line for ``--help`` texts and ``docs/controllers.md``.
    replace : bool
        Allow replacing an existing entry.
    """
    if not isinstance(name, str) or not name or name != name.strip():
        raise ValueError(f"name must be a non-empty string without surrounding spaces, got {name!r}")
    if name in _REGISTRY and not replace:
        raise ValueError(f"controller {name!r} is already registered (pass replace=True to replace it)")
    if not callable(builder):
        raise TypeError(f"builder must be callable, got {type(builder).__name__}")
    _REGISTRY[name] = _Entry(name, builder, None if parameters is None else frozenset(parameters), str(description))


def register_wrapper(prefix: str, builder, *, parameters=None, description: str = "", replace: bool = False,
                     check=None) -> None:
    """Register a wrapper: ``PREFIX+NAME`` is then a controller for every registered ``NAME``.

    ``build("PREFIX+NAME", arm, **params)`` builds ``NAME`` with the parameters the wrapper
    does not declare and calls ``builder(inner, name="PREFIX+NAME", **own)`` with the
    wrapper's own ones; it returns the wrapped :class:`Controller` (e.g. an input shaper put
    in front of the inner controller's prefilter, :mod:`flexarm.control.input_shaping`).
    ``parameters`` must be declared (they are how the two sets are told apart).  ``check``
    (optional), ``check(**own)``, validates the wrapper's own parameters *before* the inner
    controller is built (so a bad one is refused before any design work, naming it).
    """
    if not isinstance(prefix, str) or not prefix or "+" in prefix or prefix != prefix.strip():
        raise ValueError(f"prefix must be a non-empty string without '+' or surrounding spaces, got {prefix!r}")
    if prefix in _WRAPPERS and not replace:
        raise ValueError(f"wrapper {prefix!r} is already registered (pass replace=True to replace it)")
    if not callable(builder):
        raise TypeError(f"builder must be callable, got {type(builder).__name__}")
    if parameters is None:
        raise TypeError("parameters must name the wrapper's own parameters (an iterable of str)")
    if check is not None and not callable(check):
        raise TypeError(f"check must be callable or None, got {type(check).__name__}")
    _WRAPPERS[prefix] = _Entry(prefix, builder, frozenset(parameters), str(description), check)


def _wrapped(name: str):
    """``(wrapper entry, inner name)`` if ``name`` is ``PREFIX+NAME`` of a registered wrapper and controller."""
    if name in _REGISTRY or not isinstance(name, str) or "+" not in name:
        return None
    prefix, inner = name.split("+", 1)
    if prefix in _WRAPPERS and inner in _REGISTRY:
        return _WRAPPERS[prefix], inner
    return None


def controller_names() -> tuple:
    """Every registered controller name (built-in first, in registration order), then every ``PREFIX+NAME``
    of a registered wrapper (:func:`register_wrapper`) and a registered controller."""
    return tuple(_REGISTRY) + tuple(f"{p}+{name}" for p in _WRAPPERS for name in _REGISTRY)


def controller_parameters(name: str) -> frozenset | None:
    """The parameter names the builder of ``name`` accepts (``None``: not declared)."""
    choice("controller", name, controller_names())
    w = _wrapped(name)
    if w is not None:
        inner = _REGISTRY[w[1]].parameters
        return None if inner is None else inner | w[0].parameters
    return _REGISTRY[name].parameters


def controller_description(name: str) -> str:
    choice("controller", name, controller_names())
    w = _wrapped(name)
    if w is not None:
        return f"{w[0].description} in front of {w[1]} ({_REGISTRY[w[1]].description})"
    return _REGISTRY[name].description


def build(name: str, arm, **params) -> Controller:
    """Build the registered controller ``name`` on the design model ``arm`` with ``params``.

    The paper's schemes are :func:`from_paper` (``build("adrc-npd", arm, eso_omega0=30)``);
    ``"PREFIX+NAME"`` wraps the registered ``NAME`` (:func:`register_wrapper`, e.g. the input
    shapers ``"zvd+adrc-pd"``); :func:`controller_names` lists every name.  Unknown parameters raise ``ValueError``
    naming them and the allowed ones.
    """
    from ..model.arm import FlexibleArm

    choice("controller", name, controller_names())
    if not isinstance(arm, FlexibleArm):
        raise TypeError(f"arm must be a flexarm.FlexibleArm (the design model), got {describe(arm)} of type "
                        f"{type(arm).__name__}")
    w = _wrapped(name)
    if w is not None:
        wrapper, inner_name = w
        accepted = controller_parameters(name)
        if accepted is not None:
            unknown = set(params) - accepted
            if unknown:
                raise ValueError(f"unknown parameter(s) {sorted(unknown)} for controller {name!r}: allowed are "
                                 f"{sorted(accepted)}")
        own = {k: v for k, v in params.items() if k in wrapper.parameters}
        if wrapper.check is not None:
            wrapper.check(**own)  # the wrapper's own parameters, before the inner design
        inner = build(inner_name, arm, **{k: v for k, v in params.items() if k not in wrapper.parameters})
        ctrl = wrapper.builder(inner, name=name, **own)
        if not isinstance(ctrl, Controller):
            raise TypeError(f"the wrapper {wrapper.name!r} returned {type(ctrl).__name__}, not a "
                            "flexarm.controllers.Controller")
        return ctrl
    entry = _REGISTRY[name]
    if entry.parameters is not None:
        unknown = set(params) - entry.parameters
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)} for controller {name!r}: allowed are "
                             f"{sorted(entry.parameters)}")
    ctrl = entry.builder(arm, **params)
    if not isinstance(ctrl, Controller):
        raise TypeError(f"the builder of {name!r} returned {type(ctrl).__name__}, not a flexarm.controllers.Controller")
    return ctrl


for _name, _text in (("pd", "the paper's PD baseline (independent joint PD) + fast LQR with BLC"),
                     ("adrc-pd", "the paper's ADRC-PD: TD, ESO, PD + feedforward (Eq. 13), decoupling, fast LQR + BLC"),
                     ("adrc-npd", "the paper's ADRC-NPD: as ADRC-PD with the nonlinear fal PD law")):
    register(_name, (lambda nm: lambda arm, **p: from_paper(nm, arm, **p))(_name), parameters=_OVERRIDABLE,
             description=_text)

from . import bandwidth_adrc, computed_torque, full_lqr, strain_feedback  # noqa: E402,F401  they register

#: Every built-in controller (the paper's three first, then ct-lqr, adrc-bw, lqr-full, pd-strain).  The
#: input-shaper wrappers ``zv+NAME``, ``zvd+NAME``, ``ei+NAME`` and names registered by users are in
#: :func:`controller_names`.
CONTROLLER_NAMES = controller_names()

from . import input_shaping  # noqa: E402,F401  registers the shaper wrappers
# controllers registered by their own modules, one import line each
from . import payload as _payload  # noqa: E402,F401 - "adrc-payload" (flexarm.control.payload)
