"""[experiments] Robustness study 2, torque limits: saturation at fractions of each peak torque, and ESO wind-up.

``_torque_study(settings, outcomes, runs, nominal_peak)``: the runs ``runs["torque", c, eso_input, fraction]``
(the limit a fraction of the controller's own unlimited peak torque per joint; the ESO fed the applied virtual
control, flexarm's default, or the commanded one, which winds up) as rows and a verdict.
"""

from __future__ import annotations

import math

from .config import CONTROLLER_LABELS as LBL
from .config import CONTROLLERS
from .extended_runs import _loses, _ranked, _study_row
from .extended_settings import ADRC, _fmt


def _torque_study(s, outcomes, runs, nominal_peak):
    rows = []
    for c in CONTROLLERS:
        inputs = ("applied", "commanded") if c in ADRC else ("applied",)
        for ei in inputs:
            for f in (1.0,) + s.torque_fractions:
                o = outcomes[runs["torque", c, ei, f].key]
                limit = None if f == 1.0 else [f * p for p in nominal_peak[c]]
                rows.append({**_study_row(o, fraction=f, eso_input=ei, torque_limit=limit),
                             "saturation_fraction": o.get("saturation_fraction"),
                             "peak_disturbance_estimate": o.get("peak_disturbance_estimate")})
    verdict = []

    def row(c, f, ei="applied"):
        return next(r for r in rows if r["controller"] == c and r["fraction"] == f and r["eso_input"] == ei)

    for f in s.torque_fractions:
        sel = {c: row(c, f) for c in CONTROLLERS}
        vals = {c: sel[c]["rms_error_worst"] for c in CONTROLLERS}
        order = _ranked(vals)
        ovs = {c: sel[c]["overshoot_worst"] for c in CONTROLLERS}
        oo = _ranked(ovs)
        lose = [f"{t}: " + "; ".join(v) for key, t in (("rms_error", "RMS error"), ("overshoot", "overshoot"),
                                                       ("settling_time", "settling time")) if (v := _loses(sel, key))]
        verdict.append(f"Limit {f:g} x peak: RMS error best {LBL[order[0]]} ({_fmt(vals[order[0]])}), worst "
                       f"{LBL[order[-1]]} ({_fmt(vals[order[-1]])}); overshoot best {LBL[oo[0]]} ({_fmt(ovs[oo[0]])}), "
                       f"worst {LBL[oo[-1]]} ({_fmt(ovs[oo[-1]])})"
                       + (("; ADRC loses to PD on " + " | ".join(lose)) if lose else "; no ADRC controller is worse "
                          "than PD on RMS error, overshoot or settling time") + ".")
    settles = []
    for c in CONTROLLERS:
        ok = [f for f in (1.0,) + s.torque_fractions if math.isfinite(row(c, f)["settling_time_worst"])]
        settles.append(f"{LBL[c]} down to {min(ok):g} x" if ok else f"{LBL[c]} at no limit")
    verdict.append("Settles within the record (applied-torque ESO input): " + "; ".join(settles) + ".")
    wind = []
    for c in ADRC:
        for f in s.torque_fractions:
            a, b = row(c, f, "applied"), row(c, f, "commanded")
            ra, rb = a["rms_error_worst"], b["rms_error_worst"]
            da = max(a["peak_disturbance_estimate"] or [math.nan])
            db = max(b["peak_disturbance_estimate"] or [math.nan])
            if b["status"] != "ok":
                wind.append(f"{LBL[c]} at {f:g} x: commanded input diverges (t = {b['diverged_at']:.3g} s)")
            elif math.isfinite(ra) and ra > 0:
                wind.append(f"{LBL[c]} at {f:g} x: RMS error x{rb / ra:.3g}, peak disturbance estimate x"
                            f"{db / da:.3g}" + (", never settles" if math.isinf(b["settling_time_worst"]) else ""))
    if wind:
        verdict.append("ESO wind-up (commanded instead of applied virtual control fed to the observer): "
                       + "; ".join(wind) + ".")
    return {"rows": rows, "nominal_peak_torque": {c: list(v) for c, v in nominal_peak.items()}, "verdict": verdict}
