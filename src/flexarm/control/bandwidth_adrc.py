"""[control] Bandwidth-parameterised ADRC (``"adrc-bw"``): the paper's ADRC tuned by two bandwidths and an input gain.

Reference: Z. Gao, "Scaling and bandwidth-parameterization based controller tuning",
Proc. American Control Conference 2003, pp. 4989-4996 (the controller's poles all at
``-omega_c``, the ESO's all at ``-omega_o``, ``b0`` the estimate of the input gain);
Liu, Liu & Meng (2018), section 3.1 (the scheme tuned here).

Per joint, with the plant read as ``theta'' = f + b u`` and its input gain estimated by
``b0 = b0_scale M_thetatheta,s(theta)^-1`` (the design model's rigid inertia, ``q = 0``):

* ESO of ``2 + m`` states (``m = extended_states``), gains of ``(s + omega_o)^(2+m)``, fed
  the measured angle and the virtual control ``v = b0 u`` (the paper's virtual-control form,
  Eq. 9: unit input gain on ``v``);
* ``v_i = -xhat_i3 + ddr_i + kd (dr_i - xhat_i2) + kp (r_i - xhat_i1)`` (Eqs. 12-13) with
  ``kp = omega_c^2``, ``kd = 2 omega_c`` (double pole at ``-omega_c``), or the NPD law with
  ``fal`` (the paper's alpha, delta);
* ``tau_s = b0^-1 v = M_thetatheta,s v / b0_scale`` (:class:`ScaledMassDecoupling`): the
  decoupling law with a scaled inertia; ``b0_scale = 1`` is the paper's;
* the paper's TD prefilter and fast LQR + BLC unchanged.

The paper's settings are the special case ``omega_c = 2.5``, ``omega_o = 20`` (``observer_ratio
= 8``), ``b0_scale = 1``, ``extended_states = 1``: ``build("adrc-bw", arm)`` is
``from_paper("adrc-pd", arm)`` (bit for bit in simulation, tested) and ``feedback="npd"`` is
``"adrc-npd"``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .._validation import choice, in_interval, integer_in, physical, positive, ranged
from .._validation import per_joint as _per_joint
from ..model._kernels import cholesky_solve_k
from ._builtin import (FAST_PARAMETERS, PREFILTER_PARAMETERS, BuiltinController, check_fast_parameters,
                       paper_fast_parts, paper_joint_values, reference_prefilter)
from .contract import Decoupling
from .feedback import PAPER_NPD_PARAMETERS
from .parts import MAX_EXTENDED_STATES, ADRCFeedback, ExtendedStateObserver, _alpha

__all__ = ["ScaledMassDecoupling", "adrc_bw", "ADRC_BW_PARAMETERS", "bandwidth_gains"]


def bandwidth_gains(omega_c) -> tuple[float, float]:
    """``(kp, kd) = (omega_c^2, 2 omega_c)``: ``s^2 + kd s + kp = (s + omega_c)^2`` (Gao 2003)."""
    w = positive("omega_c", omega_c)
    return w * w, 2.0 * w


# --------------------------------------------------------------------------------------------- decoupling
@numba.njit(cache=True)
def scaled_mass_decoupling_step_k(k, t, bus, L, scale):
    """``tau_s = (M_thetatheta,s v) / b0_scale``; ``scale`` (2,) = ``b0_scale, 1 / b0_scale``; ``L`` (n, n) scratch."""
    M = bus.M
    v = bus.v
    tau_s = bus.tau_s
    inv = scale[1]
    n = v.shape[0]
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += M[i, j] * v[j]
        tau_s[i] = s * inv
    return True


@numba.njit(cache=True)
def scaled_mass_decoupling_inverse_k(k, t, bus, dtau, L, scale):
    """``dtau <- b0_scale M_thetatheta,s^-1 dtau`` (Cholesky); False if ``M_thetatheta,s`` is not positive definite."""
    n = dtau.shape[0]
    if not cholesky_solve_k(bus.M[:n, :n], dtau, L, dtau):
        return False
    b = scale[0]
    for i in range(n):
        dtau[i] = dtau[i] * b
    return True


def _scaled_mass_decoupling_py(k, t, bus, L, scale):
    n = bus.v.shape[0]
    bus.tau_s[:] = (bus.M[:n, :n] @ bus.v) * scale[1]
    return True


def _scaled_mass_decoupling_inverse_py(k, t, bus, dtau, L, scale):
    n = dtau.shape[0]
    Mtt = bus.M[:n, :n]
    if not np.all(np.linalg.eigvalsh(Mtt) > 0):
        return False
    dtau[:] = np.linalg.solve(Mtt, dtau) * scale[0]
    return True


@dataclass(frozen=True, kw_only=True)
class ScaledMassDecoupling(Decoupling):
    """``tau_s = b0^-1 v`` with ``b0 = b0_scale M_thetatheta,s(theta_m)^-1``: ``tau_s = M_thetatheta,s v / b0_scale``.

    The decoupling law of section 3.1 with the inertia scaled by ``1 / b0_scale`` (Gao's
    input-gain estimate ``b0``; ``b0_scale > 1``: the controller assumes the plant
    accelerates more per unit torque than the design model says).  ``b0_scale = 1`` is
    :class:`flexarm.controllers.MassDecoupling` (same floating-point results).  Inverse:
    ``dtau <- b0_scale M_thetatheta,s^-1 dtau``.
    """

    b0_scale: float = 1.0
    compiled_step = staticmethod(scaled_mass_decoupling_step_k)
    python_step = staticmethod(_scaled_mass_decoupling_py)
    compiled_inverse = staticmethod(scaled_mass_decoupling_inverse_k)
    python_inverse = staticmethod(_scaled_mass_decoupling_inverse_py)
    needs_design_model = True
    failure = "the design-model mass matrix lost positive definiteness"

    def __post_init__(self):
        object.__setattr__(self, "b0_scale", positive("b0_scale", self.b0_scale))

    def arrays(self, ctx):
        return {"L": np.zeros((ctx.n_joints, ctx.n_joints)), "scale": np.array([self.b0_scale, 1.0 / self.b0_scale])}


# --------------------------------------------------------------------------------------------- builder
#: Parameters of :func:`adrc_bw` (``build("adrc-bw", arm, **params)``).
ADRC_BW_PARAMETERS = ("omega_c", "omega_o", "observer_ratio", "b0_scale", "extended_states", "feedback", "alpha_p",
                      "delta_p", "alpha_d", "delta_d", "eso_discretization", "eso_input", *PREFILTER_PARAMETERS,
                      *FAST_PARAMETERS)


def adrc_bw(arm, *, omega_c=2.5, omega_o=None, observer_ratio=None, b0_scale=1.0, extended_states=1, feedback="pd",
            alpha_p=None, delta_p=None, alpha_d=None, delta_d=None, eso_discretization="zoh", eso_input="applied",
            prefilter="td", td_r1=None, td_h10=None, td_r2=None, td_h20=None, **fast) -> BuiltinController:
    """Bandwidth-parameterised ADRC (``"adrc-bw"``; Gao 2003) on the paper's scheme.

    Parameters
    ----------
    arm : FlexibleArm
        Design model.
    omega_c : float or sequence of float
        Controller bandwidth (rad/s, default 2.5): ``kp = omega_c^2``, ``kd = 2 omega_c``.
    omega_o : float or sequence of float, optional
        Observer bandwidth (rad/s): every ESO pole at ``-omega_o``.  Default 20 (the
        paper's ``omega_0``) unless ``observer_ratio`` is given.
    observer_ratio : float, optional
        ``k`` in ``omega_o = k omega_c`` (Gao's rule of thumb: 3-10); exclusive with ``omega_o``.
    b0_scale : float
        ``b0 = b0_scale M_thetatheta,s^-1`` (default 1, the paper's decoupling).
    extended_states : int
        ESO order beyond the plant's two states (``m >= 1``, default 1): ``2 + m`` states,
        the disturbance and its first ``m - 1`` derivatives; only ``xhat_3`` is fed back.
    feedback : {"pd", "npd"}
        Eq. (13) or the ``fal`` law (section 3.1).
    alpha_p, delta_p, alpha_d, delta_d : float or sequence of float, optional
        ``fal`` parameters of ``"npd"`` (default the paper's: 0.3/0.2, 0.2/0.2 and
        0.5/0.7, 0.4/0.9 for joints 1/2; joints beyond 2 reuse joint 2's).
    eso_discretization : {"zoh", "euler"}
        ESO discretisation (default the exact ZOH current observer, poles at
        ``exp(-omega_o T)``).
    eso_input : {"applied", "commanded"}
        With limited actuators, the virtual control fed to the ESO.
    prefilter, td_r1, td_h10, td_r2, td_h20
        The reference TDs (default the paper's), :func:`flexarm.control._builtin.reference_prefilter`.
    **fast
        Overrides of the paper's fast loop (:data:`flexarm.control._builtin.FAST_PARAMETERS`).

    Returns
    -------
    BuiltinController
        Named ``"adrc-bw"``; ``settings`` holds the resolved values (``kp``, ``kd``, ``omega_o``, ...).
    """
    from ..model.arm import FlexibleArm

    if not isinstance(arm, FlexibleArm):
        raise TypeError(f"arm must be a flexarm.FlexibleArm, got {type(arm).__name__}")
    check_fast_parameters(fast)
    n = arm.n_joints
    wc = _per_joint("omega_c", omega_c, n, ranged("bandwidth"))
    if omega_o is not None and observer_ratio is not None:
        raise ValueError(f"give omega_o or observer_ratio, not both (got omega_o = {omega_o!r}, observer_ratio = "
                         f"{observer_ratio!r})")
    if observer_ratio is not None:
        k = in_interval("observer_ratio", observer_ratio, 1e-3, 1e3, closed_high=True)
        wo = tuple(physical(f"observer_ratio * omega_c[{i}]", k * w, "bandwidth") for i, w in enumerate(wc))
    else:
        wo = _per_joint("omega_o", 20.0 if omega_o is None else omega_o, n, ranged("bandwidth"))
    gains = [bandwidth_gains(w) for w in wc]
    kp, kd = tuple(g[0] for g in gains), tuple(g[1] for g in gains)
    b0_scale = in_interval("b0_scale", b0_scale, 1e-6, 1e6, closed_high=True)
    m = integer_in("extended_states", extended_states, 1, MAX_EXTENDED_STATES, "as eso_extended_states")
    choice("feedback", feedback, ("pd", "npd"))
    npd = {}
    for key, check in (("alpha_p", _alpha), ("delta_p", ranged("fal_delta")), ("alpha_d", _alpha),
                       ("delta_d", ranged("fal_delta"))):
        given = {"alpha_p": alpha_p, "delta_p": delta_p, "alpha_d": alpha_d, "delta_d": delta_d}[key]
        npd[key] = _per_joint(key, paper_joint_values(PAPER_NPD_PARAMETERS, key, n) if given is None else given, n,
                              check)
    choice("eso_discretization", eso_discretization, ("zoh", "euler"))
    choice("eso_input", eso_input, ("applied", "commanded"))
    pre, pre_settings = reference_prefilter(arm, prefilter, td_r1, td_h10, td_r2, td_h20)
    rate_est, fast_law, fast_settings = paper_fast_parts(arm, **fast)
    eso = ExtendedStateObserver(omega0=wo, extended_states=m, discretization=eso_discretization)
    law = ADRCFeedback(law=feedback, kp=kp, kd=kd, **npd)
    settings = {"omega_c": wc, "omega_o": wo, "observer_ratio": tuple(o / c for o, c in zip(wo, wc)), "kp": kp,
                "kd": kd, "b0_scale": b0_scale, "extended_states": m, "feedback": feedback, **npd,
                "eso_discretization": eso_discretization, "eso_input": eso_input, **pre_settings, **fast_settings}
    return BuiltinController(name="adrc-bw", design_arm=arm, prefilter=pre, estimator=(eso,) + rate_est,
                             slow_law=law, decoupling=ScaledMassDecoupling(b0_scale=b0_scale), fast_law=fast_law,
                             eso_input=eso_input, settings=settings,
                             design={"mu": fast_settings["mu"], "K_f": fast_law.gains[0] if fast_settings["fast"]
                                     else None})


def _register():
    from .composite import register

    register("adrc-bw", adrc_bw, parameters=ADRC_BW_PARAMETERS,
             description="bandwidth-parameterised ADRC (Gao 2003): omega_c, omega_o, b0 scale, ESO order; the "
                         "paper's TD and fast LQR + BLC (defaults = adrc-pd)")


_register()
