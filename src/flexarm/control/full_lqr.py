"""[control] LQR on the full linearised model (``"lqr-full"``): a model-based reference for the other controllers.

References: B. D. O. Anderson and J. B. Moore, *Optimal Control: Linear Quadratic Methods*
(LQR, integral action by state augmentation); A. E. Bryson and Y.-C. Ho, *Applied Optimal
Control* (1975), section 5.4 (the weights: ``Q_ii = 1 / (largest acceptable x_i)^2``,
``R_jj = 1 / (largest acceptable u_j)^2``); Liu, Liu & Meng (2018), Eq. (1) (the model)
and Eq. (7) (the slow manifold used for the deflection reference).

Design: Eq. (1) linearised about rest at the design configuration ``theta*`` (``q = 0``,
no gravity), ``x = [theta - theta*; q; dtheta; dq]`` (joint angles, design-model modal
coordinates, their rates: ``2 (n + nq)`` states),

    ``dx/dt = A x + B tau``,  ``A = [[0, I], [-M^-1 K, -M^-1 D]]``,  ``B = [0; M^-1 [I; 0]]``

(``M`` the full mass matrix at ``theta*``, ``K`` and ``D`` the modal stiffness and damping on
the full coordinates: the joints' rigid motion and the links' flexible modes together, not
split into slow and fast parts).  With ``integral=True`` the state is augmented by
``z' = r - theta`` (the integral of the joint errors).  ``tau = -K_lqr x`` minimises
``int x^T Q x + tau^T R tau dt`` (:func:`control.lqr`, the continuous algebraic Riccati
equation), ``Q``, ``R`` diagonal by Bryson's rule from stated largest errors
(:func:`bryson_weights`).  With ``design_period = T`` the LQR is instead designed for the
sampled-data loop (zero-order-hold model, :func:`control.dlqr`), whose linearised loop then has
exactly the design's poles.

Law (:class:`FullStateLQR`, at every control instant)::

    tau_ff = M_thetatheta,s(theta_m) ddr + H_theta,s(theta_m, dtheta_m)          (rigid inverse dynamics)
    q_ref  = -K^-1 [M_qtheta,s M_thetatheta,s^-1 (tau_ff - H_theta,s) + H_q,s]   (Eq. 7 x mu^2 under tau_ff)
    tau    = tau_ff - K_lqr [theta_m - r; q_m - q_ref; dtheta_m - dr; dq_hat] - K_z z,   z += T (r - theta_m)

(``feedforward="none"``: ``tau_ff = 0``, ``q_ref = 0``).  The reference ``x_ref = [r; q_ref;
dr; 0]`` is the rigid reference with the deflection the feedforward torque holds on the slow
manifold, so the LQR does not fight the deflection the maneuver needs.  At rest on a
constant reference both feedforward terms vanish to first order, so the linearised loop is
exactly ``tau = -K_lqr x`` (tested).  State estimate: measured joint angles and rates
(``bus.theta_m``, ``bus.dtheta_m``), the strain gauges' modal coordinates ``q_m`` and the
deflection rates of the paper's TD on them (``rate_source="td"``) or the true ones
(``"true"``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

from .._validation import angles, boolean, choice, finite_vector, physical, positive, ranged
from .._validation import per_joint as _per_joint
from ..model._kernels import quasi_static_deflection_k
from ._builtin import BuiltinController, PREFILTER_PARAMETERS, deflection_rate_estimators, reference_prefilter
from .contract import NoDecoupling, NoFastLaw, SlowLaw

__all__ = ["FullStateLQR", "lqr_full", "LQR_FULL_PARAMETERS", "linear_model", "bryson_weights", "full_lqr_design",
           "FullLQRDesign", "BRYSON_DEFAULTS"]

#: Bryson's-rule defaults of :func:`lqr_full`: the largest acceptable value of each state and input.
BRYSON_DEFAULTS = {
    "max_angle_error": 0.01,       # rad, joint angle error
    "max_rate_error": 0.1,         # rad/s, joint rate error
    "max_deflection": 1.0e-3,      # m, each modal coordinate (metres of tip deflection, phi(l) = 1)
    "max_deflection_rate": 0.1,    # m/s, each modal rate
    "max_integral_error": 0.01,    # rad s, integral of the joint error (integral=True)
    "max_acceleration": 5.0,       # rad/s^2: max_torque_i = M_thetatheta,ii(theta*) * max_acceleration
}


def linear_model(arm, theta):
    """``(A, B, M)`` of Eq. (1) linearised about rest at ``theta`` (``q = 0``): ``d/dt [x; xd] = A [x; xd] + B tau``.

    ``A = [[0, I], [-M^-1 K, -M^-1 D]]``, ``B = [0; M^-1 [I; 0]]``; Coriolis and centrifugal
    forces are quadratic in the rates and vanish to first order at rest.  The arm must be
    horizontal (no gravity): the resting configuration is then an equilibrium with zero torque.
    """
    if any(g != 0.0 for g in arm.gravity):
        raise ValueError(f"the design arm must have no gravity (a horizontal arm), got gravity = {arm.gravity}: the "
                         "linearisation is about a resting configuration with zero torque")
    theta = np.array(finite_vector("lqr_theta", theta, arm.n_joints))
    return arm.rest_linearization(theta)


def bryson_weights(arm, *, integral=False, max_angle_error, max_rate_error, max_deflection, max_deflection_rate,
                   max_integral_error, max_torque):
    """Diagonal ``Q`` and ``R`` by Bryson's rule: ``1 / (largest acceptable value)^2`` per state and input.

    State order ``[theta (n); q (nq); dtheta (n); dq (nq); z (n) if integral]``; ``max_torque``
    per joint (N m).  Returns ``(Q, R)`` as diagonal matrices.
    """
    n, nq = arm.n_joints, arm.n_modes
    diag = ([max_angle_error] * n + [max_deflection] * nq + [max_rate_error] * n + [max_deflection_rate] * nq
            + ([max_integral_error] * n if integral else []))
    return np.diag(1.0 / np.square(diag)), np.diag(1.0 / np.square(np.asarray(max_torque, float)))


@dataclass(frozen=True, eq=False)
class FullLQRDesign:
    """The LQR on the full linearised model (:func:`full_lqr_design`).

    Attributes
    ----------
    A, B : numpy.ndarray
        The (augmented, with ``integral``) linear model.
    Q, R : numpy.ndarray
        The weights.
    K : numpy.ndarray
        ``(n, 2 Nd [+ n])`` gain, ``tau = -K x``.
    poles : numpy.ndarray
        Closed-loop poles of the design (1/s): eigenvalues of ``A - B K`` (continuous design,
        from :func:`control.lqr`), or ``log(z) / T`` of the discrete design's ``z``.
    theta : numpy.ndarray
        The design configuration.
    integral : bool
    period : float or None
        ``None``: continuous-time design; else the control period ``T`` of the discrete design.
    Ad, Bd : numpy.ndarray or None
        The (augmented) model discretised with a zero-order hold at ``period``.
    z_poles : numpy.ndarray or None
        Eigenvalues of ``Ad - Bd K`` (from :func:`control.dlqr`).
    """

    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    K: np.ndarray
    poles: np.ndarray
    theta: np.ndarray
    integral: bool
    period: float | None = None
    Ad: np.ndarray | None = None
    Bd: np.ndarray | None = None
    z_poles: np.ndarray | None = None

    @property
    def state_gain(self) -> np.ndarray:
        """The gain on ``[theta; q; dtheta; dq]`` (n, 2 Nd)."""
        return self.K[:, :self.K.shape[1] - (self.K.shape[0] if self.integral else 0)]

    @property
    def integral_gain(self) -> np.ndarray:
        """The gain on ``z`` (n, n); zeros without integral action."""
        n = self.K.shape[0]
        return self.K[:, -n:] if self.integral else np.zeros((n, n))


def full_lqr_design(arm, theta, Q, R, integral=False, period=None) -> FullLQRDesign:
    """LQR on Eq. (1) linearised at ``theta`` (:func:`linear_model`), augmented by ``z' = r - theta`` if ``integral``.

    ``period=None``: continuous time, :func:`control.lqr` (python-control; the algebraic
    Riccati equation ``A^T P + P A - P B R^-1 B^T P + Q = 0``, ``K = R^-1 B^T P``).  A period
    ``T``: the sampled-data design for the loop as the simulator runs it -- the model
    discretised exactly with a zero-order hold (``Ad = e^(A T)``, ``Bd = int_0^T e^(A s) ds B``),
    the integral as the part computes it (``z_{k+1} = z_k + T (r_k - theta_k)``), weights
    ``Q T``, ``R T`` (the rectangle rule of the cost integral; only their ratio matters) and
    :func:`control.dlqr` (the discrete Riccati equation).
    """
    import control
    import scipy.linalg

    A, B, _ = linear_model(arm, theta)
    n = arm.n_joints
    ns = A.shape[0]
    C = np.zeros((n, ns))
    C[:, :n] = np.eye(n)
    Q = np.asarray(Q, float)
    R = np.asarray(R, float)
    if period is None:
        if integral:
            A = np.block([[A, np.zeros((ns, n))], [-C, np.zeros((n, n))]])
            B = np.vstack([B, np.zeros((n, n))])
        K, _, E = control.lqr(A, B, Q, R)
        return FullLQRDesign(A=A, B=B, Q=Q, R=R, K=np.asarray(K, float), poles=np.asarray(E),
                             theta=np.asarray(theta, float), integral=bool(integral))
    T = positive("design_period", period)
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((n, ns + n))]]) * T)
    Ad, Bd = E[:ns, :ns], E[:ns, ns:]
    if integral:
        Ad = np.block([[Ad, np.zeros((ns, n))], [-T * C, np.eye(n)]])
        Bd = np.vstack([Bd, np.zeros((n, n))])
        A = np.block([[A, np.zeros((ns, n))], [-C, np.zeros((n, n))]])
        B = np.vstack([B, np.zeros((n, n))])
    K, _, z = control.dlqr(Ad, Bd, Q * T, R * T)
    z = np.asarray(z)
    return FullLQRDesign(A=A, B=B, Q=Q, R=R, K=np.asarray(K, float), poles=np.log(z.astype(complex)) / T,
                         theta=np.asarray(theta, float), integral=bool(integral), period=T, Ad=Ad, Bd=Bd, z_poles=z)


# --------------------------------------------------------------------------------------------- the part
@numba.njit(cache=True)
def full_state_lqr_step_k(k, t, bus, K, Kz, flags, par, K_inv, integ, L, acc, rhs_q, qs, tff):
    """``v = tau_ff - K [theta - r; q - q_ref; dtheta - dr; dq] - K_z z``, then ``z += T (r - theta)`` (a torque).

    ``K`` (n, 2 Nd), ``Kz`` (n, n), ``flags`` (2,) = feedforward, integral; ``par`` (1,) = ``T``;
    ``K_inv`` (nq, nq) the inverse modal stiffness; ``integ`` (n,) the state ``z`` ((0,) without integral action); ``L``,
    ``acc``, ``rhs_q``, ``qs``, ``tff`` scratch.  ``q_ref`` by
    :func:`flexarm.model._kernels.quasi_static_deflection_k` under ``tau_ff``.  False if the
    design mass matrix is not positive definite.
    """
    r = bus.r
    xhat = bus.xhat
    q_m = bus.q_m
    dq = bus.dq_hat
    M = bus.M
    H = bus.H
    v = bus.v
    n = v.shape[0]
    nq = q_m.shape[0]
    if flags[0] == 1:
        for i in range(n):
            s = H[i]
            for j in range(n):
                s += M[i, j] * r[j, 2]
            tff[i] = s
        if not quasi_static_deflection_k(M, H, tff, K_inv, L, acc, rhs_q, qs):
            return False
    else:
        for i in range(n):
            tff[i] = 0.0
        for j in range(nq):
            qs[j] = 0.0
    Nd = n + nq
    use_z = flags[1] == 1
    for i in range(n):
        s = tff[i]
        for j in range(n):
            s -= K[i, j] * (xhat[j, 0] - r[j, 0]) + K[i, Nd + j] * (xhat[j, 1] - r[j, 1])
        for j in range(nq):
            s -= K[i, n + j] * (q_m[j] - qs[j]) + K[i, Nd + n + j] * dq[j]
        if use_z:
            for j in range(n):
                s -= Kz[i, j] * integ[j]
        v[i] = s
    if use_z:
        T = par[0]
        for i in range(n):
            integ[i] += T * (r[i, 0] - xhat[i, 0])
    return True


def _full_state_lqr_py(k, t, bus, K, Kz, flags, par, K_inv, integ, L, acc, rhs_q, qs, tff):
    from ..model import _reference as mref

    n = bus.v.shape[0]
    nq = bus.q_m.shape[0]
    if flags[0] == 1:
        tau_ff = bus.M[:n, :n] @ bus.r[:, 2] + bus.H[:n]
        if not np.all(np.linalg.eigvalsh(bus.M[:n, :n]) > 0):
            return False
        q_ref = mref.quasi_static_deflection_blocks(bus.M, bus.H, tau_ff, K_inv, n)
    else:
        tau_ff, q_ref = np.zeros(n), np.zeros(nq)
    err = np.concatenate([bus.xhat[:, 0] - bus.r[:, 0], bus.q_m - q_ref, bus.xhat[:, 1] - bus.r[:, 1], bus.dq_hat])
    bus.v[:] = tau_ff - K @ err
    if flags[1] == 1:
        bus.v[:] -= Kz @ integ
        integ += par[0] * (bus.r[:, 0] - bus.xhat[:, 0])
    return True


@dataclass(frozen=True, kw_only=True, eq=False)
class FullStateLQR(SlowLaw):
    """Full-state LQR on the joints and modes with rigid inverse-dynamics feedforward (a torque; no decoupling).

    ``v = tau_ff - K [theta - r; q - q_ref; dtheta - dr; dq] - K_z z`` with ``tau_ff = M_thetatheta,s ddr +
    H_theta,s``, ``q_ref`` the slow-manifold deflection under ``tau_ff`` (Eq. 7 times ``mu^2``,
    :func:`flexarm.model.timescale.quasi_static_deflection`) and ``z`` the integral of
    ``r - theta`` (forward Euler at the control period) when ``integral``; ``feedforward=False``:
    ``tau_ff = 0``, ``q_ref = 0``.  ``gains`` ``(n, 2 (n + nq))`` on ``[theta; q; dtheta; dq]``;
    ``integral_gains`` ``(n, n)``; ``design_period``: the control period a sampled-data design
    is for (``None``: a continuous design, any period; else a run at another period is refused).  Use with :class:`flexarm.controllers.NoDecoupling` and
    :class:`flexarm.controllers.NoFastLaw` (it is the whole law).
    """

    gains: np.ndarray = field(repr=False)
    integral_gains: np.ndarray | None = field(default=None, repr=False)
    feedforward: bool = True
    integral: bool = False
    design_period: float | None = None
    compiled_step = staticmethod(full_state_lqr_step_k)
    python_step = staticmethod(_full_state_lqr_py)
    needs_design_model = True
    state_arrays = ("integ",)
    failure = "the design-model mass matrix lost positive definiteness"

    def __post_init__(self):
        K = np.array(self.gains, dtype=float)
        if K.ndim != 2 or K.shape[1] % 2 or not np.all(np.isfinite(K)):
            raise ValueError(f"gains must be a finite (n, 2 (n + nq)) array, got shape {np.shape(self.gains)}")
        K.flags.writeable = False
        object.__setattr__(self, "gains", K)
        object.__setattr__(self, "feedforward", boolean("feedforward", self.feedforward))
        object.__setattr__(self, "integral", boolean("integral", self.integral))
        if self.design_period is not None:
            object.__setattr__(self, "design_period", positive("design_period", self.design_period))
        n = K.shape[0]
        if self.integral_gains is None:
            if self.integral:
                raise ValueError("integral=True needs integral_gains (n, n)")
            Kz = np.zeros((n, n))
        else:
            Kz = np.array(self.integral_gains, dtype=float)
            if Kz.shape != (n, n) or not np.all(np.isfinite(Kz)):
                raise ValueError(f"integral_gains must be a finite ({n}, {n}) array, got shape "
                                 f"{np.shape(self.integral_gains)}")
        Kz.flags.writeable = False
        object.__setattr__(self, "integral_gains", Kz)

    def check(self, arm):
        want = (arm.n_joints, 2 * arm.n_coordinates)
        if self.gains.shape != want:
            raise ValueError(f"gains must have shape {want} for the design arm, got {self.gains.shape}")

    def describe(self):
        return {"part": self.label, "feedforward": self.feedforward, "integral": self.integral,
                "design_period": self.design_period, "gains": self.gains.tolist(), "integral_gains": self.integral_gains.tolist()}

    def arrays(self, ctx):
        arm = ctx.design_arm
        n, nq = ctx.n_joints, ctx.n_modes
        T = self.design_period
        if T is not None and abs(ctx.control_period - T) > 1e-9 * T:
            raise ValueError(f"design_period = {T!r} s: the gains were designed for that control period, the run's is "
                             f"{ctx.control_period!r} s (dt * control_every); design for the run's period")
        return {"K": np.ascontiguousarray(self.gains), "Kz": np.ascontiguousarray(self.integral_gains),
                "flags": np.array([int(self.feedforward), int(self.integral)], dtype=np.int64),
                "par": np.array([ctx.control_period]), "K_inv": np.linalg.inv(arm.arrays.stiff[n:, n:]),
                "integ": np.zeros(n if self.integral else 0), "L": np.zeros((n, n)), "acc": np.zeros(n), "rhs_q": np.zeros(nq),
                "qs": np.zeros(nq), "tff": np.zeros(n)}


# --------------------------------------------------------------------------------------------- builder
#: Parameters of :func:`lqr_full` (``build("lqr-full", arm, **params)``).
LQR_FULL_PARAMETERS = ("integral", "feedforward", "design_period", "lqr_theta", "mu_resolution", *BRYSON_DEFAULTS, "max_torque",
                       "rate_source", "rate_td_r", "rate_td_h0", "eso_input", *PREFILTER_PARAMETERS)


def lqr_full(arm, *, integral=False, feedforward="rigid", design_period=None, lqr_theta=None, mu_resolution=None,
             max_angle_error=BRYSON_DEFAULTS["max_angle_error"], max_rate_error=BRYSON_DEFAULTS["max_rate_error"],
             max_deflection=BRYSON_DEFAULTS["max_deflection"],
             max_deflection_rate=BRYSON_DEFAULTS["max_deflection_rate"],
             max_integral_error=BRYSON_DEFAULTS["max_integral_error"],
             max_acceleration=BRYSON_DEFAULTS["max_acceleration"], max_torque=None, rate_source="td", rate_td_r=1.0e6,
             rate_td_h0=None, eso_input="applied", prefilter="td", td_r1=None, td_h10=None, td_r2=None,
             td_h20=None) -> BuiltinController:
    """LQR on the full linearised model with rigid feedforward (``"lqr-full"``).

    Parameters
    ----------
    arm : FlexibleArm
        Design model (horizontal: no gravity).
    integral : bool
        Integral action on the joint errors (state ``z' = r - theta``, default False).
    feedforward : {"rigid", "none"}
        ``"rigid"`` (default): ``tau_ff = M_thetatheta,s ddr + H_theta,s`` and the deflection
        reference ``q_ref`` it holds on the slow manifold; ``"none"``: regulate to ``[r; 0; dr; 0]``.
    design_period : float, optional
        ``None`` (default): continuous-time LQR (any control period).  A period ``T`` (s): the
        LQR of the sampled-data loop at that control period (zero-order-hold model,
        :func:`control.dlqr`); a run must then use ``dt * control_every = T``.  Needed where the
        continuous design does not survive sampling (``liu2018``: hub-less joints whose
        high-frequency inertia is 0.05-0.17 kg m^2).
    lqr_theta : sequence of float, optional
        Design configuration ``theta*`` (default: where the paper designs its fast LQR, the
        configuration at which the perturbation parameter ``mu`` is attained; ``mu_resolution``
        its grid).
    max_angle_error, max_rate_error, max_deflection, max_deflection_rate, max_integral_error : float
        Bryson's rule (:data:`BRYSON_DEFAULTS`: 0.01 rad, 0.1 rad/s, 1 mm, 0.1 m/s, 0.01 rad s).
    max_acceleration : float
        With ``max_torque`` not given, ``max_torque_i = M_thetatheta,ii(theta*) max_acceleration``
        (the torque that accelerates joint i's rigid inertia alone at it; default 5 rad/s^2).
    max_torque : float or sequence of float, optional
        Largest acceptable feedback torque per joint (N m).
    rate_source, rate_td_r, rate_td_h0
        Deflection rates: the paper's TD on the measured modal coordinates (default) or ``"true"``.
    eso_input : {"applied", "commanded"}
        Controller option with limited actuators (no ESO here: it only sets what ``u_prev`` records).
    prefilter, td_r1, td_h10, td_r2, td_h20
        The reference TDs (default the paper's) or ``"none"``.

    Returns
    -------
    BuiltinController
        Named ``"lqr-full"``; ``design["lqr"]`` is the :class:`FullLQRDesign` (``K``, ``poles``,
        ``A``, ``B``, ``Q``, ``R``).
    """
    from ..model.arm import FlexibleArm
    from ..model.timescale import perturbation_parameter

    if not isinstance(arm, FlexibleArm):
        raise TypeError(f"arm must be a flexarm.FlexibleArm, got {type(arm).__name__}")
    n = arm.n_joints
    integral = boolean("integral", integral)
    choice("feedforward", feedforward, ("rigid", "none"))
    choice("eso_input", eso_input, ("applied", "commanded"))
    estimators = deflection_rate_estimators(rate_source, rate_td_r, rate_td_h0)
    if design_period is not None:
        design_period = physical("design_period", design_period, "control_period")
    pre, pre_settings = reference_prefilter(arm, prefilter, td_r1, td_h10, td_r2, td_h20)
    bry = {}
    for key, value in (("max_angle_error", max_angle_error), ("max_rate_error", max_rate_error),
                       ("max_deflection", max_deflection), ("max_deflection_rate", max_deflection_rate),
                       ("max_integral_error", max_integral_error), ("max_acceleration", max_acceleration)):
        bry[key] = positive(key, value)
    tau_given = None if max_torque is None else _per_joint("max_torque", max_torque, n, ranged("torque_limit"))
    if any(g != 0.0 for g in arm.gravity):
        raise ValueError(f"the design arm must have no gravity (a horizontal arm), got gravity = {arm.gravity}")
    if lqr_theta is None:
        if mu_resolution is not None:
            from .composite import check_resolution

            mu_resolution = check_resolution("mu_resolution", mu_resolution, n)
        lqr_theta = perturbation_parameter(arm, resolution=mu_resolution).theta
    theta = np.array(angles("lqr_theta", lqr_theta, n))
    M = arm.mass_matrix(arm.configuration(theta))
    tau_max = tau_given if tau_given is not None else tuple(float(M[i, i]) * bry["max_acceleration"] for i in range(n))
    Q, R = bryson_weights(arm, integral=integral, max_torque=tau_max,
                          **{k: v for k, v in bry.items() if k != "max_acceleration"})
    design = full_lqr_design(arm, theta, Q, R, integral, design_period)
    law = FullStateLQR(gains=design.state_gain, integral_gains=design.integral_gain if integral else None,
                       feedforward=feedforward == "rigid", integral=integral, design_period=design_period)
    settings = {"integral": integral, "feedforward": feedforward, "design_period": design_period,
                "lqr_theta": tuple(float(v) for v in theta), **bry, "max_torque": tau_max, "rate_source": rate_source,
                "rate_td_r": float(rate_td_r), "rate_td_h0": None if rate_td_h0 is None else float(rate_td_h0),
                "eso_input": eso_input, **pre_settings}
    return BuiltinController(name="lqr-full", design_arm=arm, prefilter=pre, estimator=estimators, slow_law=law,
                             decoupling=NoDecoupling(), fast_law=NoFastLaw(), eso_input=eso_input, settings=settings,
                             design={"lqr": design})


def _register():
    from .composite import register

    register("lqr-full", lqr_full, parameters=LQR_FULL_PARAMETERS,
             description="LQR on the full linearised model (joints and modes, Bryson weights, optional integral "
                         "action) with rigid inverse-dynamics feedforward")


_register()
