"""[control] Shared pieces of the built-in controllers beyond the paper (``ct-lqr``, ``adrc-bw``, ``lqr-full``).

* :class:`BuiltinController` -- a :class:`flexarm.controllers.Controller` that also keeps
  the resolved parameters (``settings``, plain data) and the design quantities
  (``design``: gains, poles, linear model) of the builder that made it;
* :func:`paper_fast_parts` -- exactly the paper's fast loop (section 3.2: LQR on the fast
  subsystem with ``Q_f``, ``R_f``, ``mu``, the boundary-layer correction of Eq. 15 and the
  TD on the measured deflections), built by :func:`flexarm.controllers.from_paper` so that it
  is the same code and the same numbers, with its overrides (:data:`FAST_PARAMETERS`);
* :func:`reference_prefilter` -- the paper's two cascaded TDs (section 4.1 values) or none;
* small validators for the builders' plain-number keyword arguments.

The controllers are in :mod:`flexarm.control.computed_torque`,
:mod:`flexarm.control.bandwidth_adrc` and :mod:`flexarm.control.full_lqr`;
``docs/controllers.md`` documents them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validation import choice, physical, positive
from .._validation import per_joint as _per_joint
from .contract import Controller, NoPrefilter
from .parts import DeflectionRateTD, TDPrefilter
from .tracking_differentiator import PAPER_TD_PARAMETERS

__all__ = ["BuiltinController", "FAST_PARAMETERS", "PREFILTER_PARAMETERS", "paper_fast_parts", "reference_prefilter",
           "deflection_rate_estimators", "paper_joint_values", "check_fast_parameters"]

#: Overrides of the paper's fast loop accepted by every builder that uses it (:func:`paper_fast_parts`).
FAST_PARAMETERS = ("fast", "boundary_layer_correction", "lqr_Q", "lqr_R", "lqr_Q_scale", "lqr_R_scale", "lqr_theta",
                   "mu", "mu_resolution", "lqr_schedule", "rate_source", "rate_td_r", "rate_td_h0")

#: The reference prefilter's parameters (:func:`reference_prefilter`).
PREFILTER_PARAMETERS = ("prefilter", "td_r1", "td_h10", "td_r2", "td_h20")


@dataclass(frozen=True, kw_only=True, eq=False)
class BuiltinController(Controller):
    """A :class:`flexarm.controllers.Controller` built by a registered builder, with what it was built from.

    Attributes
    ----------
    settings : dict
        The builder's resolved parameters (defaults filled in; plain numbers, strings,
        tuples): what :meth:`describe` reports next to the parts.
    design : dict
        Design quantities (gains, closed-loop poles of the design, linear model), arrays
        included; not part of :meth:`describe`.
    """

    settings: dict = field(default_factory=dict)
    design: dict = field(default_factory=dict, repr=False)

    def describe(self) -> dict:
        out = super().describe()
        out["settings"] = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.settings.items()}
        return out


def paper_joint_values(table, key, n) -> tuple:
    """Per-joint paper value ``key`` of a ``{joint: {key: value}}`` table; joints beyond 2 reuse joint 2's."""
    return tuple(float(table[min(i + 1, 2)][key]) for i in range(n))


def reference_prefilter(arm, prefilter="td", td_r1=None, td_h10=None, td_r2=None, td_h20=None):
    """The reference prefilter: the paper's two TDs in series (``"td"``, section 4.1 values) or ``"none"``.

    ``td_*`` (a number for every joint or one per joint; default the paper's, joint ``i > 2``
    reusing joint 2's) are the stage-1 and stage-2 speed and filter factors of
    :class:`flexarm.controllers.TDPrefilter`.  With ``"none"`` the loop uses the trajectory's
    analytic angle, rate and acceleration, and the ``td_*`` must not be given.
    Returns ``(part, settings)``.
    """
    choice("prefilter", prefilter, ("td", "none"))
    n = arm.n_joints
    given = {k: v for k, v in (("td_r1", td_r1), ("td_h10", td_h10), ("td_r2", td_r2), ("td_h20", td_h20))
             if v is not None}
    if prefilter == "none":
        if given:
            raise ValueError(f"{sorted(given)} set the TD prefilter, which prefilter='none' does not use")
        return NoPrefilter(), {"prefilter": "none"}
    vals = {}
    for key, paper in (("td_r1", "r1"), ("td_h10", "h10"), ("td_r2", "r2"), ("td_h20", "h20")):
        vals[key] = _per_joint(key, given.get(key, paper_joint_values(PAPER_TD_PARAMETERS, paper, n)), n, positive)
    part = TDPrefilter(r1=vals["td_r1"], h10=vals["td_h10"], r2=vals["td_r2"], h20=vals["td_h20"])
    return part, {"prefilter": "td", **vals}


def check_fast_parameters(fast: dict) -> None:
    """``ValueError`` naming any key of ``fast`` that is not in :data:`FAST_PARAMETERS`."""
    unknown = set(fast) - set(FAST_PARAMETERS)
    if unknown:
        raise ValueError(f"unknown parameter(s) {sorted(unknown)}: the fast-loop overrides are "
                         f"{sorted(FAST_PARAMETERS)}")


def deflection_rate_estimators(rate_source="td", rate_td_r=1.0e6, rate_td_h0=None) -> tuple:
    """``(DeflectionRateTD(...),)`` for ``rate_source="td"`` (the paper's), ``()`` for ``"true"`` (true rates)."""
    choice("rate_source", rate_source, ("td", "true"))
    r = physical("rate_td_r", rate_td_r, "td_speed")  # checked with "true" too: a bad value is never ignored
    h0 = None if rate_td_h0 is None else physical("rate_td_h0", rate_td_h0, "td_filter")
    if rate_source == "true":
        return ()
    return (DeflectionRateTD(r=r, h0=h0),)


def paper_fast_parts(arm, **fast):
    """The paper's fast loop (section 3.2) with the overrides of :data:`FAST_PARAMETERS`.

    Built by :func:`flexarm.controllers.from_paper` (the same code and numbers as the paper's
    schemes): :class:`flexarm.controllers.LQRFastLaw` on the fast subsystem at ``lqr_theta``
    (default: where ``mu`` is attained) with ``Q_f = diag(100, 10, ..., 10)``, ``R_f =
    diag(100, 10, ...)`` (or ``lqr_Q``, ``lqr_R``), each multiplied by ``lqr_Q_scale`` /
    ``lqr_R_scale`` (plain numbers, default 1; only their ratio changes the gain), the
    boundary-layer correction (``boundary_layer_correction``), and the deflection-rate TD
    (``rate_source="td"``, ``rate_td_r``, ``rate_td_h0``) or the true rates (``"true"``);
    ``fast=False`` gives no fast loop.  Returns ``(estimators, fast_law, settings)``.
    """
    from .composite import default_lqr_weights, from_paper

    check_fast_parameters(fast)
    f = dict(fast)
    qs = positive("lqr_Q_scale", f.pop("lqr_Q_scale", 1.0))
    rs = positive("lqr_R_scale", f.pop("lqr_R_scale", 1.0))
    Qd, Rd = default_lqr_weights(arm)
    if qs != 1.0 or rs != 1.0:
        for key, default, scale in (("lqr_Q", Qd, qs), ("lqr_R", Rd, rs)):
            value = f.get(key, default)
            if np.isscalar(value) or isinstance(value, (str, bytes)):
                raise ValueError(f"{key} must be a sequence of diagonal weights, got {value!r}")
            try:
                f[key] = tuple(float(v) * scale for v in value)
            except (TypeError, ValueError):
                raise ValueError(f"{key} must be a sequence of numbers, got {value!r}") from None
    paper = from_paper("adrc-pd", arm, **f)
    base_Q = paper.lqr_Q if qs == 1.0 else tuple(float(v) for v in fast.get("lqr_Q", Qd))
    base_R = paper.lqr_R if rs == 1.0 else tuple(float(v) for v in fast.get("lqr_R", Rd))
    estimators = tuple(e for e in paper.estimator if isinstance(e, DeflectionRateTD))
    settings = {"fast": paper.fast, "boundary_layer_correction": paper.boundary_layer_correction,
                "lqr_Q": base_Q, "lqr_R": base_R, "lqr_Q_scale": qs, "lqr_R_scale": rs,
                "lqr_theta": tuple(float(v) for v in paper.lqr_theta), "mu": float(paper.mu),
                "lqr_schedule": paper.lqr_schedule, "rate_source": paper.rate_source, "rate_td_r": paper.rate_td_r,
                "rate_td_h0": paper.rate_td_h0}
    return estimators, paper.fast_law, settings
