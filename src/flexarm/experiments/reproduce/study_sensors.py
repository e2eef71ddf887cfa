"""[experiments] Robustness study 1, sensors: angle and deflection noise, encoder quantisation, delay, control period.

``_sensor_study(settings, outcomes, runs, period_linear)`` turns the outcomes of the runs ``runs["noise", c,
level]``, ``["encoder", c, counts]``, ``["delay", c, samples]`` and ``["period", c, k]`` (planned by
:func:`flexarm.experiments.reproduce.extended.plan_runs`) into the study's rows and verdict;
:func:`_period_linear` is the linearised sampled loop's least stable eigenvalue for each control period ``k * dt``
(:func:`flexarm.analysis.linearization.linearize_closed_loop`), which the verdict compares with the simulations.
"""

from __future__ import annotations

import math
import warnings

from .config import CONTROLLER_LABELS as LBL
from .config import CONTROLLERS
from .extended_runs import WORSE_TOLERANCE, _loses, _ranked, _study_row
from .extended_settings import _fmt


def _sensor_study(s, outcomes, runs, period_linear=None):
    period_linear = period_linear or {}
    rows = []
    for c in CONTROLLERS:
        for lv in s.noise_levels:
            o = outcomes[runs["noise", c, lv].key]
            rows.append(_study_row(o, kind="noise", level=lv, angle_noise=lv, deflection_noise=lv * s.deflection_noise_ratio))
        for counts in s.encoder_counts:
            o = outcomes[runs["encoder", c, counts].key]
            rows.append(_study_row(o, kind="encoder", level=counts, encoder_counts=counts))
        for d in s.delays:
            o = outcomes[runs["delay", c, d].key]
            rows.append(_study_row(o, kind="delay", level=d, delay=d, delay_s=d * s.dt))
        for k in s.control_periods:
            o = outcomes[runs["period", c, k].key]
            rows.append(_study_row(o, kind="period", level=k, control_every=k, control_period_s=k * s.dt,
                                   linear=period_linear.get(c, {}).get(k)))
    verdict = []
    noise = {c: [r for r in rows if r["controller"] == c and r["kind"] == "noise"] for c in CONTROLLERS}
    top = s.noise_levels[-1]
    at_top = {c: next(r for r in noise[c] if r["level"] == top) for c in CONTROLLERS}
    at_zero = {c: next(r for r in noise[c] if r["level"] == 0.0) for c in CONTROLLERS}
    div = {c: [r for r in noise[c] if r["status"] != "ok"] for c in CONTROLLERS}
    unsettled = {c: [r for r in noise[c] if r["status"] == "ok" and math.isinf(r["settling_time_worst"])]
                 for c in CONTROLLERS}
    parts = []
    for c in CONTROLLERS:
        if div[c]:
            parts.append(f"{LBL[c]} diverges from {div[c][0]['level']:g} rad on")
        elif unsettled[c]:
            parts.append(f"{LBL[c]} stops settling from {unsettled[c][0]['level']:g} rad on")
    if parts:
        verdict.append("Angle noise up to " + f"{top:g} rad: " + "; ".join(parts) + ".")
    else:
        verdict.append(f"Every controller stays stable and settles at every angle-noise level up to {top:g} rad.")
    if top > 0:
        for key, text in (("rms_error", "RMS error"), ("overshoot", "overshoot"), ("peak_torque", "peak torque")):
            vals = {c: at_top[c][f"{key}_worst"] for c in CONTROLLERS}
            order = _ranked(vals)
            verdict.append(f"At {top:g} rad, {text} (worst joint): best {LBL[order[0]]} ({_fmt(vals[order[0]])}), "
                           f"worst {LBL[order[-1]]} ({_fmt(vals[order[-1]])}).")
        for key, what in (("peak_torque", "the peak torque"), ("residual_vibration", "the residual vibration")):
            grow = []
            for c in CONTROLLERS:
                a, b = at_zero[c][key], at_top[c][key]
                if at_top[c]["status"] == "ok" and all(math.isfinite(x) and x > 0 for x in a + b):
                    grow.append(f"{LBL[c]} x" + " / x".join(f"{bj / aj:.3g}" for aj, bj in zip(a, b)))
            if grow:
                verdict.append(f"From the noise-free run to {top:g} rad, {what} (joint / link 1 / 2) grows by "
                               + ", ".join(grow) + ".")
        rms_change = []
        for c in CONTROLLERS:
            a, b = at_zero[c]["rms_error_worst"], at_top[c]["rms_error_worst"]
            if math.isfinite(a) and math.isfinite(b) and a > 0:
                rms_change.append(f"{LBL[c]} {100 * (b / a - 1):+.2g} %")
        if rms_change:
            verdict.append("RMS tracking error change at that level: " + ", ".join(rms_change) + ".")
        lose = [f"{t}: " + "; ".join(v) for key, t in (("rms_error", "RMS error"), ("overshoot", "overshoot"),
                                                       ("peak_torque", "peak torque"),
                                                       ("residual_vibration", "residual vibration"))
                if (v := _loses(at_top, key))]
        verdict.append(("Where ADRC loses to PD at the highest noise level — " + " | ".join(lose) + ".") if lose else
                       "At the highest noise level no ADRC controller is worse than PD on RMS error, overshoot, "
                       "peak torque or residual vibration.")
    enc = []
    for counts in s.encoder_counts:
        for c in CONTROLLERS:
            r = next(r for r in rows if r["controller"] == c and r["kind"] == "encoder" and r["level"] == counts)
            base = at_zero[c]
            if r["status"] != "ok":
                enc.append(f"{LBL[c]} diverges with {counts} counts")
            elif math.isfinite(base["residual_vibration_worst"]) and base["residual_vibration_worst"] > 0:
                enc.append(f"{LBL[c]} {counts} counts: residual vibration x"
                           f"{r['residual_vibration_worst'] / base['residual_vibration_worst']:.3g}, RMS error "
                           f"{100 * (r['rms_error_worst'] / base['rms_error_worst'] - 1):+.2g} %")
    if enc:
        verdict.append("Encoder quantisation (no noise): " + "; ".join(enc) + ".")
    dl = []
    for c in CONTROLLERS:
        dr = sorted([r for r in rows if r["controller"] == c and r["kind"] == "delay"], key=lambda r: r["level"])
        bad = [r for r in dr if r["status"] != "ok"]
        uns = [r for r in dr if r["status"] == "ok" and math.isinf(r["settling_time_worst"])]
        settled = [r["level"] for r in dr if r["status"] == "ok" and math.isfinite(r["settling_time_worst"])]
        part = f"{LBL[c]} settles with up to {max(settled)} sample(s)" if settled else f"{LBL[c]} settles at no delay"
        if uns:
            part += f", stops settling from {uns[0]['level']}"
        if bad:
            part += (f", diverges from {bad[0]['level']} sample(s) ({bad[0]['level'] * s.dt * 1e3:g} ms; t = "
                     f"{bad[0]['diverged_at']:.3g} s)")
        elif not uns:
            part += f" (every delay tested, up to {dr[-1]['level']})"
        dl.append(part)
    verdict.append("Measurement delay: " + "; ".join(dl) + ".")
    verdict += _period_verdict(s, rows, period_linear)
    return {"rows": rows, "verdict": verdict,
            "linear_scan": {c: [{"control_every": k, "control_period_s": k * s.dt, **(v or {})}
                                for k, v in sorted(period_linear.get(c, {}).items())] for c in period_linear}}


def _ms(k, dt):
    return f"{k * dt * 1e3:g} ms"


def _period_verdict(s, rows, linear) -> list[str]:
    """Sentences of the control-period rows: who keeps settling, who degrades against its own nominal run
    (by more than :data:`WORSE_TOLERANCE`, and 0.1 percentage point of overshoot), the linearised loops, and where
    ADRC loses to PD."""
    if len(s.control_periods) < 2:
        return []
    per = {c: sorted([r for r in rows if r["controller"] == c and r["kind"] == "period"], key=lambda r: r["level"])
           for c in CONTROLLERS}
    out = []
    parts = []
    for c in CONTROLLERS:
        pr = per[c]
        settled = [r["level"] for r in pr if r["status"] == "ok" and math.isfinite(r["settling_time_worst"])]
        uns = [r["level"] for r in pr if r["status"] == "ok" and math.isinf(r["settling_time_worst"])]
        bad = [r for r in pr if r["status"] != "ok"]

        def ms_list(ks):
            return ", ".join(f"{k * s.dt * 1e3:g}" for k in ks) + " ms"

        bits = []
        if settled:
            bits.append("settles at every period tested" if len(settled) == len(pr) else f"settles at {ms_list(settled)}")
        if uns:
            bits.append(f"stable but not settled within the record at {ms_list(uns)}")
        if bad:
            bits.append(f"diverges at {ms_list([r['level'] for r in bad])} (t = "
                        + ", ".join(f"{r['diverged_at']:.3g}" for r in bad) + " s)")
        parts.append(f"{LBL[c]} " + ", ".join(bits))
    out.append(f"Control period (controller and ESO every k RK4 steps of {s.dt * 1e3:g} ms, zero-order hold, ideal "
               f"sensors; periods " + ", ".join(_ms(k, s.dt) for k in s.control_periods) + "): "
               + "; ".join(parts) + ".")
    keys = (("rms_error", "RMS error"), ("overshoot", "overshoot"), ("settling_time", "settling time"),
            ("residual_vibration", "residual vibration"))
    change, degrade, steady = [], [], []
    for c in CONTROLLERS:
        base = per[c][0]
        ok = [r for r in per[c][1:] if r["status"] == "ok"]
        worse = []
        for r in per[c][1:]:
            if r["status"] != "ok":
                worse.append(f"diverges at {_ms(r['level'], s.dt)}")
                continue
            for key, text in keys:
                a, b = base[f"{key}_worst"], r[f"{key}_worst"]
                if (math.isinf(b) and not math.isinf(a)) or (
                        math.isfinite(a) and math.isfinite(b) and b > a * (1 + WORSE_TOLERANCE) + (
                            0.1 if key == "overshoot" else 0.0)):
                    worse.append(f"{text} {_fmt(a)} -> {_fmt(b)} at {_ms(r['level'], s.dt)}")
        (degrade if worse else steady).append((c, worse))
        if ok:
            r = ok[-1]
            bits = []
            for key, text in (("rms_error", "RMS error"), ("residual_vibration", "residual vibration"),
                              ("peak_torque", "peak torque")):
                a, b = base[f"{key}_worst"], r[f"{key}_worst"]
                if math.isfinite(a) and math.isfinite(b) and a > 0:
                    bits.append(f"{text} {100 * (b / a - 1):+.2g} %")
            bits.append(f"overshoot {_fmt(base['overshoot_worst'])} -> {_fmt(r['overshoot_worst'])} %")
            bits.append(f"settling time {_fmt(base['settling_time_worst'])} -> {_fmt(r['settling_time_worst'])} s")
            change.append(f"{LBL[c]} at {_ms(r['level'], s.dt)}: " + ", ".join(bits))
    if change:
        out.append(f"From {_ms(1, s.dt)} to the longest control period at which each loop stays stable (worst joint): "
                   + "; ".join(change) + ".")
    txt = []
    if steady:
        txt.append(", ".join(LBL[c] for c, _ in steady) + (" do" if len(steady) > 1 else " does")
                   + f" not degrade against {'their' if len(steady) > 1 else 'its'} own {_ms(1, s.dt)} run by more than {WORSE_TOLERANCE:.0%} on RMS error, overshoot, settling time or "
                   "residual vibration at any period tested")
    for c, worse in degrade:
        txt.append(f"{LBL[c]} degrades: " + ", ".join(worse))
    out.append("; ".join(txt) + ".")
    if linear:
        ks = sorted(next(iter(linear.values())))
        lp = []
        for c in CONTROLLERS:
            lc = linear.get(c, {})
            unstable = [k for k in ks if lc.get(k) and not lc[k]["stable"]]
            if not unstable:
                lp.append(f"{LBL[c]} stable at every k")
                continue
            k0 = unstable[0]
            stable_below = [k for k in ks if k < k0 and lc.get(k) and lc[k]["stable"]]
            worst_k = max(k for k in ks if lc.get(k))
            L0, Lw = lc[k0], lc[worst_k]
            tail = unstable == [k for k in ks if k >= k0]
            lp.append(f"{LBL[c]} " + (f"stable up to k = {max(stable_below)} ({_ms(max(stable_below), s.dt)}), "
                                       if stable_below else "") +
                      (f"unstable from k = {k0}" if tail else "unstable at k = " + ", ".join(map(str, unstable)))
                      + f" ({_ms(k0, s.dt)}: {L0['spectral_abscissa']:+.3g} 1/s at "
                      f"{L0['frequency']:.4g} rad/s" + (f"; {_ms(worst_k, s.dt)}: {Lw['spectral_abscissa']:+.3g} 1/s "
                                                        f"at {Lw['frequency']:.4g} rad/s" if worst_k != k0 else "")
                      + ")")
        disagree = []
        for c in CONTROLLERS:
            for r in per[c]:
                L = linear.get(c, {}).get(r["level"])
                if L is None:
                    continue
                if L["stable"] and r["status"] != "ok":
                    disagree.append(f"{LBL[c]} at {_ms(r['level'], s.dt)} diverges although the linearised loop is "
                                    "stable (a large-motion effect)")
                elif not L["stable"] and r["status"] == "ok":
                    disagree.append(f"{LBL[c]} at {_ms(r['level'], s.dt)} stays bounded for the {s.duration:g} s record "
                                    f"although the linearised loop is unstable (growth e^"
                                    f"{L['spectral_abscissa'] * s.duration:.3g} over the record from a tiny amplitude)")
        out.append(f"Linearised sampled loop at rest (the worse of theta = 0 and theta = a), control period k x "
                   f"{s.dt * 1e3:g} ms for k = {ks[0]} to {ks[-1]}: " + "; ".join(lp) + "; "
                   + ("the simulations agree at every period tested" if not disagree else "; ".join(disagree))
                   + ".")
    lose = []
    for k in s.control_periods[1:]:
        sel = {c: next(r for r in per[c] if r["level"] == k) for c in CONTROLLERS}
        ll = [f"{t}: " + "; ".join(v) for key, t in keys if (v := _loses(sel, key))]
        if ll:
            lose.append(f"at {_ms(k, s.dt)} — " + " | ".join(ll))
    out.append(("Where ADRC loses to PD with a longer control period: " + "; ".join(lose) + ".") if lose else
               "With a longer control period no ADRC controller is worse than PD on RMS error, overshoot, settling "
               "time or residual vibration at any period tested.")
    return out


#: the control-period scan of the linear analysis covers every k up to this (and the tested periods beyond)
PERIOD_SCAN_MAX = 20


def _period_linear(controllers, arm, settings) -> dict:
    """``{controller: {k: {...}}}``: least stable eigenvalue of the linearised sampled loop at rest (the worse of
    theta = 0 and theta = a) with the control period ``k * dt``, for every k from 1 to the longest control period
    (at most :data:`PERIOD_SCAN_MAX`) and the tested periods; ``{}`` without control-period rows."""
    s = settings
    if len(s.control_periods) < 2:
        return {}
    try:
        from ...analysis.linearization import linearize_closed_loop
    except Exception:  # pragma: no cover
        return {}
    ks = sorted(set(range(1, min(max(s.control_periods), PERIOD_SCAN_MAX) + 1)) | set(s.control_periods))
    out = {}
    for c in CONTROLLERS:
        out[c] = {}
        for k in ks:
            try:
                best = None
                for label, theta in (("theta = 0", (0.0,) * arm.n_joints), ("theta = a", tuple(s.final))):
                    lin = linearize_closed_loop(controllers[c], theta, sampled=True, dt=s.dt, control_every=k)
                    if best is None or lin.spectral_abscissa > best[1].spectral_abscissa:
                        best = (label, lin)
                label, lin = best
                out[c][k] = {"spectral_abscissa": float(lin.spectral_abscissa), "stable": bool(lin.is_stable),
                             "frequency": float(lin.table()[0]["frequency"]), "configuration": label}
            except Exception as exc:  # pragma: no cover - report, do not fail
                out[c][k] = None
                warnings.warn(f"linearisation of {c} with control_every = {k} failed: {exc}")
    return out
