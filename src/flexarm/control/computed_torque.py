"""[control] Composite computed torque + fast LQR (``"ct-lqr"``): the model-based slow law the paper's ADRC replaces.

Reference: B. Siciliano and W. J. Book, "A singular perturbation approach to control of
lightweight flexible manipulators", Int. J. Robotics Research 7(4):79-90, 1988 (composite
control: a slow law designed on the rigid, ``q = 0`` model plus a fast stabilising law for
the deflections); Liu, Liu & Meng (2018), section 3 (the fast LQR and the boundary-layer
correction, Eq. 15, used here unchanged).

Slow law: computed torque on the design model at the measured angles (the ",s" quantities,
``q = 0``),

    ``tau_s = M_thetatheta,s(theta) [ddr + kd (dr - dtheta_hat) + kp (r - theta_hat)] + H_theta,s(theta, dtheta_hat)``

with ``r, dr, ddr`` the shaped reference and ``theta_hat, dtheta_hat`` the joint estimates.
On the rigid model with exact measurements it gives every joint the designed error dynamics
``e'' + kd e' + kp e = 0``, ``e = r - theta`` (Siciliano & Book, section 3; the paper's Eq.
14 with the ESO's estimate of the total disturbance replaced by the model).  It is the
ADRC-PD scheme with the ESO removed: the same TD prefilter, the same PD + feedforward gains
(poles at -2.5: kp = 6.25, kd = 5), the same decoupling with ``M_thetatheta,s``, the same
fast LQR + BLC, and the model's ``H_theta,s`` where ADRC uses ``-xhat_3``.

Parts (:mod:`flexarm.control.contract`): :class:`ComputedTorquePD` (slow law, ``v``) and
:class:`InverseDynamicsDecoupling` (``tau_s = M_thetatheta,s v + H_theta,s``); the builder
:func:`ct_lqr` composes them with the TD prefilter and the paper's fast loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .._validation import choice, physical, positive, ranged
from .._validation import per_joint as _per_joint
from . import _kernels as ck
from ._builtin import (FAST_PARAMETERS, PREFILTER_PARAMETERS, BuiltinController, check_fast_parameters,
                       paper_fast_parts, reference_prefilter)
from .contract import Decoupling, SlowLaw
from .parts import ExtendedStateObserver, _broadcast, _mass_decoupling_inverse_py, _tuple

__all__ = ["ComputedTorquePD", "InverseDynamicsDecoupling", "ct_lqr", "CT_LQR_PARAMETERS"]


# --------------------------------------------------------------------------------------------- slow law
@numba.njit(cache=True)
def computed_torque_pd_step_k(k, t, bus, gains):
    """``v_i = ddr_i + kd_i (dr_i - xhat_i2) + kp_i (r_i - xhat_i1)``; ``gains`` (n, 2) = ``kp, kd``."""
    r = bus.r
    xhat = bus.xhat
    v = bus.v
    for i in range(v.shape[0]):
        v[i] = r[i, 2] + gains[i, 1] * (r[i, 1] - xhat[i, 1]) + gains[i, 0] * (r[i, 0] - xhat[i, 0])
    return True


def _computed_torque_pd_py(k, t, bus, gains):
    bus.v[:] = bus.r[:, 2] + gains[:, 1] * (bus.r[:, 1] - bus.xhat[:, 1]) + gains[:, 0] * (bus.r[:, 0] - bus.xhat[:, 0])
    return True


@dataclass(frozen=True, kw_only=True)
class ComputedTorquePD(SlowLaw):
    """Outer loop of computed torque: ``v_i = ddr_i + kd_i (dr_i - xhat_i2) + kp_i (r_i - xhat_i1)`` (rad/s^2).

    A commanded joint acceleration; with :class:`InverseDynamicsDecoupling` the rigid model
    follows it exactly, so that ``e'' + kd e' + kp e = 0`` (Siciliano & Book 1988).  Unlike
    :class:`flexarm.controllers.ADRCFeedback` it never uses ``xhat_i3`` (an estimator's
    disturbance estimate).  Per-joint tuples (one value: all joints).
    """

    kp: tuple = (6.25,)
    kd: tuple = (5.0,)
    compiled_step = staticmethod(computed_torque_pd_step_k)
    python_step = staticmethod(_computed_torque_pd_py)

    def __post_init__(self):
        object.__setattr__(self, "kp", _tuple("kp", self.kp, positive))
        object.__setattr__(self, "kd", _tuple("kd", self.kd, positive))

    def check(self, arm):
        _broadcast("kp", self.kp, arm.n_joints)
        _broadcast("kd", self.kd, arm.n_joints)

    def arrays(self, ctx):
        n = ctx.n_joints
        return {"gains": np.column_stack([np.array(_broadcast("kp", self.kp, n), float),
                                          np.array(_broadcast("kd", self.kd, n), float)])}


# --------------------------------------------------------------------------------------------- decoupling
@numba.njit(cache=True)
def inverse_dynamics_step_k(k, t, bus, L):
    """``tau_s = M_thetatheta,s v + H_theta,s`` (design model at the measured angles, ``q = 0``); ``L`` unused here."""
    M = bus.M
    H = bus.H
    v = bus.v
    tau_s = bus.tau_s
    n = v.shape[0]
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += M[i, j] * v[j]
        tau_s[i] = s + H[i]
    return True


def _inverse_dynamics_py(k, t, bus, L):
    n = bus.v.shape[0]
    bus.tau_s[:] = bus.M[:n, :n] @ bus.v + bus.H[:n]
    return True


@dataclass(frozen=True, kw_only=True)
class InverseDynamicsDecoupling(Decoupling):
    """Inverse dynamics of the rigid design model: ``tau_s = M_thetatheta,s(theta) v + H_theta,s(theta, dtheta_hat)``.

    ``M``, ``H`` are the loop's design-model evaluation at the measured angles and the joint
    rate estimate, ``q = dq = 0`` (the ",s" quantities of Eqs. 5-8).  The bias term is
    additive, so a torque correction maps back to ``v`` units by ``M_thetatheta,s^-1`` alone
    (the inverse, Cholesky; the compiled one is
    :func:`flexarm.control._kernels.mass_decoupling_inverse_k`).
    """

    compiled_step = staticmethod(inverse_dynamics_step_k)
    python_step = staticmethod(_inverse_dynamics_py)
    compiled_inverse = staticmethod(ck.mass_decoupling_inverse_k)
    python_inverse = staticmethod(_mass_decoupling_inverse_py)  # the same inverse: M_thetatheta,s^-1 dtau
    needs_design_model = True
    failure = "the design-model mass matrix lost positive definiteness"

    def arrays(self, ctx):
        return {"L": np.zeros((ctx.n_joints, ctx.n_joints))}


# --------------------------------------------------------------------------------------------- builder
#: Parameters of :func:`ct_lqr` (``build("ct-lqr", arm, **params)``).
CT_LQR_PARAMETERS = ("poles", "kp", "kd", "joint_rates", "observer_omega", "eso_discretization", "eso_input",
                     *PREFILTER_PARAMETERS, *FAST_PARAMETERS)


def ct_lqr(arm, *, poles=2.5, kp=None, kd=None, joint_rates="measured", observer_omega=20.0, eso_discretization="zoh",
           eso_input="applied", prefilter="td", td_r1=None, td_h10=None, td_r2=None, td_h20=None,
           **fast) -> BuiltinController:
    """Composite computed torque + the paper's fast LQR and BLC (``"ct-lqr"``; Siciliano & Book 1988).

    Parameters
    ----------
    arm : FlexibleArm
        Design model (the computed torque uses it rigid, ``q = 0``; the fast LQR flexible).
    poles : float or sequence of float
        Double pole of the error dynamics at ``-poles`` (default 2.5, the paper's):
        ``kp = poles^2``, ``kd = 2 poles``.
    kp, kd : float or sequence of float, optional
        The gains themselves (override those from ``poles``).
    joint_rates : {"measured", "observer"}
        ``"measured"`` (default): the measured joint angles and rates (``bus.theta_m``,
        ``bus.dtheta_m``), the same the paper's PD baseline uses: computed torque has the
        model, so it needs no estimator, and the comparison with ADRC isolates what the ESO
        adds.  ``"observer"``: the angle and rate of a linear observer fed the measured angle
        and the commanded acceleration ``v`` (the :class:`flexarm.controllers.ExtendedStateObserver`
        part, 3 states per joint, poles at ``-observer_omega``); its disturbance estimate is
        *not* fed back (that would be ADRC).
    observer_omega : float
        Observer bandwidth (rad/s, default 20 = the paper's ESO), with ``joint_rates="observer"``.
    eso_discretization : {"zoh", "euler"}
        The observer's discretisation.
    eso_input : {"applied", "commanded"}
        With limited actuators, what ``u_prev`` holds (:class:`flexarm.controllers.Controller`).
    prefilter : {"td", "none"}
        ``"td"`` (default): the paper's two TDs in series, so that ``r, dr, ddr`` are the
        same shaped reference as ADRC's (and the feedforward ``M ddr`` stays bounded by the
        TD's speed factor on the fast maneuvers, whose raw acceleration jumps by
        ``A omega^2 / 2`` at the start); ``"none"``: the trajectory's analytic reference.
    td_r1, td_h10, td_r2, td_h20 : float or sequence of float, optional
        TD settings (default the paper's, section 4.1).
    **fast
        Overrides of the paper's fast loop, :data:`flexarm.control._builtin.FAST_PARAMETERS`
        (``fast``, ``boundary_layer_correction``, ``lqr_Q``, ``lqr_R``, ``lqr_Q_scale``,
        ``lqr_R_scale``, ``lqr_theta``, ``mu``, ``mu_resolution``, ``lqr_schedule``,
        ``rate_source``, ``rate_td_r``, ``rate_td_h0``).

    Returns
    -------
    BuiltinController
        Named ``"ct-lqr"``: prefilter, (observer), deflection-rate TD,
        :class:`ComputedTorquePD`, :class:`InverseDynamicsDecoupling`, :class:`flexarm.controllers.LQRFastLaw`.
    """
    from ..model.arm import FlexibleArm

    if not isinstance(arm, FlexibleArm):
        raise TypeError(f"arm must be a flexarm.FlexibleArm, got {type(arm).__name__}")
    check_fast_parameters(fast)
    n = arm.n_joints
    p = _per_joint("poles", poles, n, ranged("bandwidth"))
    kp = _per_joint("kp", tuple(x * x for x in p) if kp is None else kp, n, ranged("virtual_kp"))
    kd = _per_joint("kd", tuple(2.0 * x for x in p) if kd is None else kd, n, ranged("virtual_kd"))
    choice("joint_rates", joint_rates, ("measured", "observer"))
    observer_omega = physical("observer_omega", observer_omega, "bandwidth")
    choice("eso_discretization", eso_discretization, ("zoh", "euler"))
    choice("eso_input", eso_input, ("applied", "commanded"))
    pre, pre_settings = reference_prefilter(arm, prefilter, td_r1, td_h10, td_r2, td_h20)
    rate_est, fast_law, fast_settings = paper_fast_parts(arm, **fast)
    estimators = rate_est
    if joint_rates == "observer":
        estimators = (ExtendedStateObserver(omega0=observer_omega, extended_states=1,
                                            discretization=eso_discretization),) + rate_est
    settings = {"poles": p, "kp": kp, "kd": kd, "joint_rates": joint_rates, "observer_omega": observer_omega,
                "eso_discretization": eso_discretization, "eso_input": eso_input, **pre_settings, **fast_settings}
    return BuiltinController(name="ct-lqr", design_arm=arm, prefilter=pre, estimator=estimators,
                             slow_law=ComputedTorquePD(kp=kp, kd=kd), decoupling=InverseDynamicsDecoupling(),
                             fast_law=fast_law, eso_input=eso_input, settings=settings,
                             design={"mu": fast_settings["mu"], "K_f": fast_law.gains[0] if fast_settings["fast"]
                                     else None})


def _register():
    from .composite import register

    register("ct-lqr", ct_lqr, parameters=CT_LQR_PARAMETERS,
             description="composite computed torque on the rigid model (Siciliano & Book 1988) + the paper's fast "
                         "LQR with BLC")


_register()
