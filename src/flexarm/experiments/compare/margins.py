"""[experiments] Linear stability margins of any contract controller, for ``flexarm compare``.

At the maneuver's target configuration ``a`` (where every run of the comparison comes to rest), the sampled-data
loop of the controller -- whatever its parts -- is linearised numerically over one control period
(:func:`flexarm.analysis.linearization.sampled_loop_numerically`) and broken at each actuator in turn, all
other loops closed: the loop-at-a-time gain, phase and vector margins per joint
(:func:`flexarm.analysis.linearization.joint_loop_margins` with ``method="numerical"``).  Over theta_2 (theta_1
= a_1; without gravity the loop depends on theta_2 only) the least stable eigenvalue of the same linearised
loop (:func:`flexarm.analysis.linearization.linearize_sampled`).  Runs in a worker process; never raises: a
controller that cannot be linearised (not at rest at the configuration, a part without a Python step) gets its
error text.
"""

from __future__ import annotations

import math

__all__ = ["controller_margins"]


def _clean(v):
    v = float(v)
    return v if math.isfinite(v) else None


def controller_margins(controller, theta, dt: float, scan_theta2=(), points: int = 400) -> dict:
    """The margins of ``controller`` at ``theta`` and its stability over ``scan_theta2``; plain data.

    Returns
    -------
    dict
        ``{"theta": [...], "closed_loop_stable": bool, "spectral_abscissa": 1/s, "joints": [per-joint rows of
        :meth:`~flexarm.analysis.linearization.JointLoopMargins.table`], "scan": [{"theta2", "spectral_abscissa",
        "stable", "frequency"}], "error": None}``; on failure the fields are ``None`` and ``error`` says why (a scan
        point that fails has its own ``error``).
    """
    import warnings


    from ...analysis.linearization import joint_loop_margins, linearize_sampled

    theta = [float(v) for v in theta]
    out = {"theta": theta, "closed_loop_stable": None, "spectral_abscissa": None, "joints": None, "scan": [],
           "error": None}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            m = joint_loop_margins(controller, theta, sampled=True, dt=dt, method="numerical", points=points)
            out.update(closed_loop_stable=bool(m.closed_loop_stable), spectral_abscissa=_clean(m.spectral_abscissa),
                       joints=m.table())
        except Exception as exc:  # reported, not raised: one controller must not stop the comparison
            out["error"] = f"{type(exc).__name__}: {exc}"
            return out
        for th2 in scan_theta2:
            point = [theta[0], float(th2)] + theta[2:]
            try:
                lin = linearize_sampled(controller, point, dt=dt)
                top = lin.table()[0]
                out["scan"].append({"theta2": float(th2), "spectral_abscissa": _clean(lin.spectral_abscissa),
                                    "stable": bool(lin.is_stable), "frequency": _clean(top["frequency"]),
                                    "error": None})
            except Exception as exc:
                out["scan"].append({"theta2": float(th2), "spectral_abscissa": None, "stable": None,
                                    "frequency": None, "error": f"{type(exc).__name__}: {exc}"})
    return out
