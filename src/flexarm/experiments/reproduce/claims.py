"""[experiments] The paper's qualitative claims, each with a numeric criterion and a verdict computed from our runs.

Verdicts:

``"holds"``
    The criterion is met by our numbers.
``"does not hold"``
    It is not.
``"not testable: the runs it rests on diverged"`` (:data:`NOT_TESTABLE`)
    At least one run the claim needs diverged (its metrics are NaN): the
    numbers the criterion compares do not exist, so the claim is neither
    confirmed nor refuted by this arm (the divergence itself is claim S1's
    subject, which is judged holds / does not hold).
``"not evaluated"``
    A run the claim needs is not in the experiment set (custom settings).

Criteria are fixed here, before any run, and never adjusted to the outcome;
the report prints them next to the verdicts.  A settling time (or vibration
decay time) that is NaN because the response was still outside its band at
the end of the record (not because of a divergence) counts as longer than the
record (``inf``).

Every verdict comes with ``evidence`` (the numbers the criterion compared, in
full, for ``claims.csv``) and ``evidence_line`` (one line for the report's table:
the runs it rests on and the start of the evidence; :func:`evidence_line`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .config import CONTROLLER_LABELS as LBL
from .measures import METRIC_KEYS

__all__ = ["Claim", "CLAIMS", "Evidence", "evaluate_claims", "evidence_line", "VERDICTS", "NOT_TESTABLE", "MissingRun",
           "EVIDENCE_LINE_CHARS"]

NOT_TESTABLE = "not testable: the runs it rests on diverged"
VERDICTS = ("holds", "does not hold", NOT_TESTABLE, "not evaluated")
#: longest ``evidence_line`` (characters)
EVIDENCE_LINE_CHARS = 160
ADRC = ("adrc-pd", "adrc-npd")
ALL = ("pd", "adrc-pd", "adrc-npd")
JOINTS = (1, 2)

#: thresholds of the criteria (stated in the report)
SIMILAR_RATIO = 2.0          # "similar" vibration: max/min <= 2
SIMILAR_RMS = 0.25           # "similar" responses: relative change of the RMS error <= 25 %
SIMILAR_RMS_RATIO = 1.25     # "similar" RMS errors of two controllers: ratio within [1/1.25, 1.25]
SLIGHT_PP = 5.0              # "slightly" larger overshoot: by at most 5 percentage points
NO_OVERSHOOT = 0.1           # "no overshoot": below 0.1 %
MUCH_LARGER = 2.0            # "much larger": at least twice
TREND_RHO = 0.5              # "increases/decreases with omega": Spearman |rho| >= 0.5
MOSTLY = 0.75                # "generally": at >= 75 % of the grid
MUCH_SMALLER = 5.0           # "much smaller" bandwidth: ratio >= 5
INITIAL_STAGE = 0.5          # "cannot follow at the initial stage": < 50 % of the amplitude at t = pi/omega


class MissingRun(KeyError):
    pass


class Evidence:
    """Access to the run outcomes that records which runs a claim used and which of them diverged."""

    def __init__(self, outcomes: dict, settings, design: dict | None = None):
        self.outcomes = outcomes
        self.settings = settings
        self.design = design or {}
        self.reset()

    def reset(self):
        self.used = []
        self.diverged = []

    def run(self, ctrl, speed, payload=0.0):
        key = (ctrl, round(float(speed), 10), round(float(payload), 10))
        if key not in self.outcomes:
            raise MissingRun(key)
        o = self.outcomes[key]
        if o not in self.used:
            self.used.append(o)
        if o.diverged and o not in self.diverged:
            self.diverged.append(o)
        return o

    def value(self, ctrl, speed, payload, name, joint) -> float:
        o = self.run(ctrl, speed, payload)
        if o.diverged:
            return math.nan
        v = o.metrics[joint - 1][name] if name in METRIC_KEYS else o.extras[name][joint - 1]
        v = math.nan if v is None else float(v)
        if name in ("settling_time", "vibration_decay_time") and math.isnan(v):
            return math.inf  # still outside the band at the end of the record

        return v

    def series(self, ctrl, name, joint, speeds, payload=0.0) -> np.ndarray:
        return np.array([self.value(ctrl, w, payload, name, joint) for w in speeds])


@dataclass(frozen=True)
class Claim:
    id: str
    source: str
    text: str
    criterion: str
    figure: str
    check: Callable  # Evidence -> (bool, str)


def fmt(v, unit="") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "diverged"
    if math.isinf(v):
        return "not settled"
    return f"{v:.3g}{unit}"


def _vals(ev, ctrls, speed, payload, name, joints=JOINTS):
    return {(c, j): ev.value(c, speed, payload, name, j) for c in ctrls for j in joints}


def _text(vals, unit="", sym=None):
    parts = []
    for j in sorted({j for _, j in vals}):
        s = sym or "θ"
        parts.append(f"{s}{j}: " + ", ".join(f"{LBL[c]} {fmt(v, unit)}" for (c, jj), v in vals.items() if jj == j))
    return "; ".join(parts)


def _lt(a, b):
    return bool(a < b) if not (math.isnan(a) or math.isnan(b)) else False


def _spearman(x, y) -> float:
    from scipy.stats import spearmanr

    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = ~np.isnan(y)
    if ok.sum() < 3:
        return math.nan
    yy = np.where(np.isinf(y[ok]), np.finfo(float).max, y[ok])
    if np.all(yy == yy[0]):
        return 0.0
    return float(spearmanr(x[ok], yy).statistic)


# --------------------------------------------------------------------------- claim checks
def _stable(ev):
    total = len(ev.outcomes)
    div = [o for o in ev.outcomes.values() if o.diverged]
    for o in ev.outcomes.values():
        ev.run(o.spec.controller, o.spec.speed, o.spec.payload)
    per = []
    for c in ALL:
        dc = [o for o in div if o.spec.controller == c]
        nc = sum(1 for o in ev.outcomes.values() if o.spec.controller == c)
        if dc:
            ts = [o.diverged_at for o in dc]
            per.append(f"{LBL[c]} {len(dc)}/{nc} diverged (t = {min(ts):.3g}..{max(ts):.3g} s)")
        else:
            per.append(f"{LBL[c]} 0/{nc} diverged")
    return not div, f"{len(div)} of {total} runs diverged: " + "; ".join(per)


def _separation(ev):
    s = ev.design.get("separation", {})
    r = s.get("free_over_bandwidth", math.nan)
    return r >= MUCH_SMALLER, (f"smallest free natural frequency {s.get('omega_min_free_rad_s', math.nan):.4g} rad/s / "
                               f"slow-loop bandwidth {s.get('slow_bandwidth_rad_s', math.nan):.4g} rad/s = {r:.3g} "
                               f"(lowest locked-joint frequency {s.get('lowest_locked_rad_s', math.nan):.3g} rad/s, "
                               f"ESO omega_0 {s.get('eso_omega0_rad_s', math.nan):.3g} rad/s)")


def _all_less(ev, better, worse, speed, payload, name, unit, sym=None, strict=True):
    vals = _vals(ev, tuple(dict.fromkeys(better + worse)), speed, payload, name)
    ok = all((vals[(b, j)] < vals[(w, j)]) if strict else (vals[(b, j)] <= vals[(w, j)])
             for b in better for w in worse for j in JOINTS if b != w)
    ok = ok and not any(math.isnan(v) for v in vals.values())
    return ok, _text(vals, unit, sym)


def _extreme(ev, ctrl, speed, payload, name, unit, smallest=True):
    vals = _vals(ev, ALL, speed, payload, name)
    ok = True
    for j in JOINTS:
        mine = vals[(ctrl, j)]
        others = [vals[(c, j)] for c in ALL if c != ctrl]
        if math.isnan(mine) or any(math.isnan(o) for o in others):
            ok = False
        elif smallest and not all(mine < o for o in others):
            ok = False
        elif not smallest and not all(mine > o for o in others):
            ok = False
    return ok, vals, _text(vals, unit)


def c42_error(ev):
    S = ev.settings.slow_speed
    return _all_less(ev, ADRC, ("pd",), S, 0.0, "rms_error", " rad")


def c42_vibration(ev):
    S = ev.settings.slow_speed
    return _all_less(ev, ADRC, ("pd",), S, 0.0, "residual_vibration", " m", sym="link ")


def c42_pd_vs_adrcpd(ev):
    S = ev.settings.slow_speed
    ok1, t1 = _all_less(ev, ("adrc-pd",), ("pd",), S, 0.0, "overshoot", " %")
    ok2, t2 = _all_less(ev, ("adrc-pd",), ("pd",), S, 0.0, "settling_time", " s")
    return ok1 and ok2, f"overshoot {t1}. settling time {t2}"


def c42_npd_vs_pd(ev):
    S = ev.settings.slow_speed
    ok1, t1 = _all_less(ev, ("adrc-npd",), ("adrc-pd",), S, 0.0, "overshoot", " %", strict=False)
    ok2, t2 = _all_less(ev, ("adrc-npd",), ("adrc-pd",), S, 0.0, "settling_time", " s", strict=False)
    return ok1 and ok2, f"overshoot {t1}. settling time {t2}"


def _similar_vibration(ev, speed, payload):
    vals = _vals(ev, ALL, speed, payload, "residual_vibration")
    ok = True
    ratios = []
    for j in JOINTS:
        v = [vals[(c, j)] for c in ALL]
        if any(math.isnan(x) for x in v) or min(v) <= 0:
            ok = False
            ratios.append(math.nan)
            continue
        r = max(v) / min(v)
        ratios.append(r)
        ok = ok and r <= SIMILAR_RATIO
    return ok, _text(vals, " m", "link ") + "; max/min " + ", ".join(fmt(r) for r in ratios)


def c42_similar_vibration(ev):
    return _similar_vibration(ev, ev.settings.slow_speed, 0.0)


def c42_payload_similar(ev):
    S, P = ev.settings.slow_speed, ev.settings.payload_increase
    a = _vals(ev, ALL, S, 0.0, "rms_error")
    b = _vals(ev, ALL, S, P, "rms_error")
    ok = True
    parts = []
    for k in a:
        change = (b[k] - a[k]) / a[k] if a[k] else math.nan
        ok = ok and not math.isnan(change) and abs(change) <= SIMILAR_RMS
        parts.append(f"{LBL[k[0]]} θ{k[1]} {fmt(a[k], ' rad')} -> {fmt(b[k], ' rad')}")
    return ok, "; ".join(parts)


def c42_payload_vibration(ev):
    S, P = ev.settings.slow_speed, ev.settings.payload_increase
    ok, vals, text = _extreme(ev, "pd", S, P, "residual_vibration", " m", smallest=False)
    return ok, text.replace("θ", "link ")


def c43_initial(ev):
    F = ev.settings.fast_speed
    vals = _vals(ev, ALL, F, 0.0, "reference_end_fraction")
    ok = all(not math.isnan(v) and v < INITIAL_STAGE for v in vals.values())
    return ok, f"fraction of the amplitude reached at t = pi/omega = {math.pi / F:.3g} s: " + _text(vals)


def c43_npd_best(ev):
    F = ev.settings.fast_speed
    ok1, _, t1 = _extreme(ev, "adrc-npd", F, 0.0, "overshoot", " %")
    ok2, _, t2 = _extreme(ev, "adrc-npd", F, 0.0, "settling_time", " s")
    return ok1 and ok2, f"overshoot {t1}. settling time {t2}"


def c43_pd_worst(ev):
    F = ev.settings.fast_speed
    ok1, _, t1 = _extreme(ev, "pd", F, 0.0, "overshoot", " %", smallest=False)
    ok2, _, t2 = _extreme(ev, "pd", F, 0.0, "settling_time", " s", smallest=False)
    return ok1 and ok2, f"overshoot {t1}. settling time {t2}"


def c43_smooth(ev):
    F = ev.settings.fast_speed
    return _all_less(ev, ADRC, ("pd",), F, 0.0, "vibration_decay_time", " s", sym="link ")


def c43_payload_os1(ev):
    F, P = ev.settings.fast_speed, ev.settings.payload_increase
    ok = True
    parts = []
    for c in ADRC:
        a, b = ev.value(c, F, 0.0, "overshoot", 1), ev.value(c, F, P, "overshoot", 1)
        ok = ok and _lt(a, b) and (b - a) <= SLIGHT_PP
        parts.append(f"{LBL[c]} {fmt(a, ' %')} -> {fmt(b, ' %')}")
    return ok, "overshoot θ1 without -> with the payload increase: " + "; ".join(parts)


def c43_payload_pd(ev):
    F, P = ev.settings.fast_speed, ev.settings.payload_increase
    os_ = ev.value("pd", F, P, "overshoot", 1)
    a, b = ev.value("pd", F, 0.0, "settling_time", 1), ev.value("pd", F, P, "settling_time", 1)
    ok = (not math.isnan(os_)) and os_ < NO_OVERSHOOT and _lt(a, b)
    return ok, f"PD overshoot θ1 with the payload {fmt(os_, ' %')}; settling time θ1 {fmt(a, ' s')} -> {fmt(b, ' s')}"


def c43_payload_os2(ev):
    F, P = ev.settings.fast_speed, ev.settings.payload_increase
    ok = True
    parts = []
    for c in ALL:
        a, b = ev.value(c, F, 0.0, "overshoot", 2), ev.value(c, F, P, "overshoot", 2)
        ok = ok and _lt(b, a)
        parts.append(f"{LBL[c]} {fmt(a, ' %')} -> {fmt(b, ' %')}")
    return ok, "overshoot θ2 without -> with the payload increase: " + "; ".join(parts)


def c43_payload_link2(ev):
    F, P = ev.settings.fast_speed, ev.settings.payload_increase
    vals = {c: ev.value(c, F, P, "residual_vibration", 2) for c in ALL}
    ok = all(not math.isnan(v) for v in vals.values()) and all(vals["pd"] >= MUCH_LARGER * vals[c] for c in ADRC)
    return ok, "residual vibration link 2: " + ", ".join(f"{LBL[c]} {fmt(v, ' m')}" for c, v in vals.items())


def _trend(ev, ctrls, name, sign, speeds=None, payload=0.0):
    speeds = ev.settings.speed_grid if speeds is None else speeds
    ok = True
    parts = []
    for c in ctrls:
        for j in JOINTS:
            y = ev.series(c, name, j, speeds, payload)
            rho = _spearman(speeds, y)
            ok = ok and not math.isnan(rho) and sign * rho >= TREND_RHO and not np.any(np.isnan(y))
            parts.append(f"{LBL[c]} θ{j} {fmt(rho)}")
    return ok, "Spearman rho(omega, value): " + ", ".join(parts)


def c44_ts_decreases(ev):
    return _trend(ev, ALL, "settling_time", -1)


def _nearest(grid, v):
    grid = np.asarray(grid)
    return float(grid[np.argmin(np.abs(np.log(grid) - np.log(v)))])


def c44_ts_knee(ev):
    g = ev.settings.speed_grid
    lo, mid, hi = g[0], _nearest(g, 10.0), g[-1]
    ok = True
    parts = []
    for c in ALL:
        for j in JOINTS:
            a, b, d = (ev.value(c, w, 0.0, "settling_time", j) for w in (lo, mid, hi))
            drop_lo, drop_hi = a - b, b - d
            good = all(math.isfinite(x) for x in (a, b, d)) and drop_lo > 0 and drop_lo > drop_hi
            ok = ok and good
            parts.append(f"{LBL[c]} θ{j} {fmt(a)}/{fmt(b)}/{fmt(d)} s")
    return ok, f"settling time at omega = {lo:.3g}/{mid:.3g}/{hi:.3g} rad/s: " + "; ".join(parts)


def _mostly_extreme(ev, ctrl, name, smallest, speeds=None):
    speeds = ev.settings.speed_grid if speeds is None else speeds
    ok = True
    parts = []
    for j in JOINTS:
        count = 0
        for w in speeds:
            mine = ev.value(ctrl, w, 0.0, name, j)
            others = [ev.value(c, w, 0.0, name, j) for c in ALL if c != ctrl]
            if math.isnan(mine) or any(math.isnan(o) for o in others):
                continue
            if (smallest and all(mine < o for o in others)) or (not smallest and all(mine > o for o in others)):
                count += 1
        frac = count / len(speeds)
        ok = ok and frac >= MOSTLY
        parts.append(f"θ{j}: {count}/{len(speeds)} speeds")
    return ok, "; ".join(parts)


def c44_ts_order(ev):
    ok1, t1 = _mostly_extreme(ev, "adrc-npd", "settling_time", True)
    ok2, t2 = _mostly_extreme(ev, "pd", "settling_time", False)
    return ok1 and ok2, f"ADRC-NPD smallest at {t1}. PD largest at {t2}"


def c44_os_increases(ev):
    return _trend(ev, ("adrc-pd", "pd"), "overshoot", +1)


def c44_npd_hump(ev):
    g = ev.settings.speed_grid
    ok = True
    parts = []
    for j in JOINTS:
        y = ev.series("adrc-npd", "overshoot", j, g)
        if np.any(np.isnan(y)):
            ok = False
            parts.append(f"θ{j}: diverged at some speeds")
            continue
        k = int(np.argmax(y))
        peak = float(y[k])
        good = 0 < k < len(g) - 1 and y[0] <= 0.9 * peak and y[-1] <= 0.9 * peak
        ok = ok and good
        parts.append(f"θ{j}: {fmt(y[0], ' %')} at {g[0]:.3g}, max {fmt(peak, ' %')} at {g[k]:.3g}, "
                     f"{fmt(y[-1], ' %')} at {g[-1]:.3g} rad/s")
    return ok, "; ".join(parts)


def _mostly_less(ev, better, worse, name, speeds=None, frac_needed=MOSTLY, joints=JOINTS, payload=0.0):
    speeds = ev.settings.speed_grid if speeds is None else speeds
    ok = True
    parts = []
    for b in better:
        for j in joints:
            count = 0
            for w in speeds:
                x, y = ev.value(b, w, payload, name, j), ev.value(worse, w, payload, name, j)
                count += _lt(x, y)
            ok = ok and count / len(speeds) >= frac_needed
            parts.append(f"{LBL[b]} θ{j}: {count}/{len(speeds)}")
    return ok, f"speeds where smaller than {LBL[worse]}: " + ", ".join(parts)


def c44_os_adrc_smaller(ev):
    return _mostly_less(ev, ADRC, "pd", "overshoot")


def c44_rms_increases(ev):
    return _trend(ev, ALL, "rms_error", +1)


def c44_rms_similar(ev):
    g = ev.settings.speed_grid
    ok = True
    parts = []
    for j in JOINTS:
        count = 0
        for w in g:
            a, b = ev.value("adrc-pd", w, 0.0, "rms_error", j), ev.value("adrc-npd", w, 0.0, "rms_error", j)
            if not (math.isnan(a) or math.isnan(b)) and b > 0 and 1 / SIMILAR_RMS_RATIO <= a / b <= SIMILAR_RMS_RATIO:
                count += 1
        ok = ok and count / len(g) >= MOSTLY
        parts.append(f"θ{j}: {count}/{len(g)} speeds")
    return ok, f"ADRC-PD/ADRC-NPD RMS ratio within [{1 / SIMILAR_RMS_RATIO:.2f}, {SIMILAR_RMS_RATIO}] at " + "; ".join(parts)


def c44_rms_theta2(ev):
    return _mostly_less(ev, ADRC, "pd", "rms_error", frac_needed=1.0, joints=(2,))


def _ends(ev, better, worse, name, joint, speeds, payload=0.0):
    lo, hi = speeds[0], speeds[-1]
    a_lo, p_lo = ev.value(better, lo, payload, name, joint), ev.value(worse, lo, payload, name, joint)
    a_hi, p_hi = ev.value(better, hi, payload, name, joint), ev.value(worse, hi, payload, name, joint)
    ok = _lt(a_lo, p_lo) and _lt(p_hi, a_hi)
    return ok, (f"{LBL[better]} vs {LBL[worse]}: {fmt(a_lo)} vs {fmt(p_lo)} rad at {lo:.3g} rad/s, "
                f"{fmt(a_hi)} vs {fmt(p_hi)} rad at {hi:.3g} rad/s")


def c44_rms_theta1(ev):
    g = ev.settings.speed_grid
    ok = True
    parts = []
    for c in ADRC:
        o, t = _ends(ev, c, "pd", "rms_error", 1, g)
        ok = ok and o
        parts.append(t)
    return ok, "RMS error θ1: " + "; ".join(parts)


def c44_delay(ev):
    E = ev.settings.error_speed
    vals = _vals(ev, ALL, E, 0.0, "initial_stage_peak_error", (1,))
    ok = all(_lt(vals[("pd", 1)], vals[(c, 1)]) for c in ADRC)
    return ok, f"peak |e_θ1| for t <= 2 pi/omega = {2 * math.pi / E:.3g} s: " + _text(vals, " rad")


def c44_payload_robust(ev):
    s = ev.settings
    speeds = [w for w in s.payload_speed_grid if w <= 10.0 + 1e-9]
    ok = bool(speeds)
    worst = 0.0
    for c in ALL:
        for j in JOINTS:
            for w in speeds:
                v = [ev.value(c, w, p, "rms_error", j) for p in s.payload_levels]
                if any(math.isnan(x) for x in v) or min(v) <= 0:
                    ok = False
                    continue
                r = max(v) / min(v)
                worst = max(worst, r)
                ok = ok and r <= SIMILAR_RMS_RATIO
    return ok, (f"largest max/min of the RMS error over payloads {list(s.payload_levels)} kg at omega <= 10 rad/s "
                f"(omega in {speeds}): {fmt(worst) if worst else 'n/a'}")


def c44_payload_increase(ev):
    s = ev.settings
    ok = True
    bad = []
    rhos = []
    for p in s.payload_levels:
        o, t = _trend(ev, ALL, "rms_error", +1, speeds=s.payload_speed_grid, payload=p)
        ok = ok and o
        if not o:
            bad.append(f"{p:g} kg")
        rhos.append(t.split(": ", 1)[1])
    return ok, ("every payload level" if ok else "fails at payload " + ", ".join(bad)) + \
        f"; Spearman rho at ΔM = {s.payload_levels[-1]:g} kg: {rhos[-1]}"


def c44_payload_theta1(ev):
    s = ev.settings
    ok = True
    parts = []
    for p in s.payload_levels:
        o, t = _ends(ev, "adrc-npd", "pd", "rms_error", 1, s.payload_speed_grid, payload=p)
        ok = ok and o
        parts.append(f"ΔM = {p:g} kg: {t.split(': ', 1)[1]}")
    return ok, "RMS error θ1, ADRC-NPD vs PD: " + "; ".join(parts)


def c44_payload_theta2(ev):
    s = ev.settings
    ok = True
    count = total = 0
    for p in s.payload_levels:
        for w in s.payload_speed_grid:
            a, b = ev.value("adrc-npd", w, p, "rms_error", 2), ev.value("pd", w, p, "rms_error", 2)
            total += 1
            count += _lt(a, b)
    ok = count == total
    return ok, f"ADRC-NPD RMS error θ2 below PD's at {count}/{total} (payload, speed) points"


def a_overshoot(ev):
    s = ev.settings
    ok1, t1 = _all_less(ev, ADRC, ("pd",), s.slow_speed, 0.0, "overshoot", " %")
    ok2, t2 = _all_less(ev, ADRC, ("pd",), s.fast_speed, 0.0, "overshoot", " %")
    return ok1 and ok2, f"omega = {s.slow_speed:g}: {t1}. omega = {s.fast_speed:g}: {t2}"


def a_settling(ev):
    s = ev.settings
    ok1, t1 = _all_less(ev, ADRC, ("pd",), s.slow_speed, 0.0, "settling_time", " s")
    ok2, t2 = _all_less(ev, ADRC, ("pd",), s.fast_speed, 0.0, "settling_time", " s")
    return ok1 and ok2, f"omega = {s.slow_speed:g}: {t1}. omega = {s.fast_speed:g}: {t2}"


def a_vibration(ev):
    s = ev.settings
    ok1, t1 = _all_less(ev, ADRC, ("pd",), s.slow_speed, 0.0, "vibration_decay_time", " s", sym="link ")
    ok2, t2 = _all_less(ev, ADRC, ("pd",), s.fast_speed, 0.0, "vibration_decay_time", " s", sym="link ")
    return ok1 and ok2, f"vibration decay time, omega = {s.slow_speed:g}: {t1}. omega = {s.fast_speed:g}: {t2}"


def a_robust(ev):
    g = ev.settings.speed_grid
    ok = True
    parts = []
    for name, unit in (("overshoot", " %"), ("settling_time", " s")):
        for j in JOINTS:
            spread = {}
            for c in ALL:
                y = ev.series(c, name, j, g)
                if np.any(np.isnan(y)):
                    spread[c] = math.nan
                elif np.all(np.isfinite(y)):
                    spread[c] = float(np.max(y) - np.min(y))
                else:
                    spread[c] = math.inf  # some responses did not settle within the record
            ok = ok and all(_lt(spread[c], spread["pd"]) for c in ADRC)
            parts.append(f"{name.replace('_', ' ')} θ{j}: " + ", ".join(f"{LBL[c]} {fmt(v, unit)}" for c, v in spread.items()))
    return ok, "spread (max - min) over the speed grid: " + "; ".join(parts)


def a_npd_best(ev):
    g = ev.settings.speed_grid
    wins = total = 0
    for name in ("overshoot", "settling_time", "rms_error"):
        for j in JOINTS:
            for w in g:
                v = {c: ev.value(c, w, 0.0, name, j) for c in ALL}
                total += 1
                if not any(math.isnan(x) for x in v.values()) and all(v["adrc-npd"] < v[c] for c in ("pd", "adrc-pd")):
                    wins += 1
    return wins / total > 0.5, f"ADRC-NPD best (smallest) in {wins}/{total} comparisons (overshoot, settling time, " \
                               f"RMS error; θ1, θ2; every speed of Figs. 8-9)"


CLAIMS: tuple[Claim, ...] = (
    Claim("S1", "sections 4.2-4.4 (every figure)",
          "With the section 4.1 settings the closed loops of all three controllers are stable: every response shown "
          "converges.", "no run of the reproduction diverges", "all", _stable),
    Claim("P1", "sections 2.2 and 4.1",
          "Time-scale separation: the slow-loop bandwidth (6.20 rad/s) is much smaller than the first flexible mode "
          "(59.81 rad/s).", f"smallest free natural frequency >= {MUCH_SMALLER:g} x slow-loop bandwidth", "design table",
          _separation),
    Claim("4.2a", "section 4.2, Fig. 4",
          "At omega = 2 rad/s the ADRC controllers reduce the tracking error compared with PD.",
          "RMS error (Eq. 16) of θ1 and θ2 of ADRC-PD and ADRC-NPD below PD's", "fig04", c42_error),
    Claim("4.2b", "section 4.2, Fig. 4",
          "At omega = 2 rad/s the ADRC controllers reduce the vibration compared with PD.",
          "residual vibration (RMS tip deflection after the desired maneuver) of both links of both ADRC "
          "controllers below PD's", "fig04", c42_vibration),
    Claim("4.2c", "section 4.2, Fig. 4",
          "At omega = 2 rad/s ADRC-PD has smaller overshoot (4.75/4.82 % vs 8.76/13.20 %) and shorter settling time "
          "(2.49/2.29 s vs 2.99/3.17 s) than PD.", "overshoot and settling time of θ1 and θ2: ADRC-PD < PD", "fig04",
          c42_pd_vs_adrcpd),
    Claim("4.2d", "section 4.2, Fig. 4",
          "At omega = 2 rad/s ADRC-NPD improves slightly on ADRC-PD (4.74/3.54 %, 2.05/1.79 s).",
          "overshoot and settling time of θ1 and θ2: ADRC-NPD <= ADRC-PD", "fig04", c42_npd_vs_pd),
    Claim("4.2e", "section 4.2, Figs. 4(c)-(d)",
          "At omega = 2 rad/s all three controllers have similar performance in reducing the oscillations of both links.",
          f"per link, max/min of the residual vibration over the three controllers <= {SIMILAR_RATIO:g}", "fig04",
          c42_similar_vibration),
    Claim("4.2f", "section 4.2, Fig. 5",
          "With the payload increase (24.75 kg) at omega = 2 rad/s the joint responses are similar to those with the "
          "initial payload.", f"RMS error of every controller and joint changes by at most {SIMILAR_RMS:.0%}", "fig05",
          c42_payload_similar),
    Claim("4.2g", "section 4.2, Fig. 5",
          "With the payload increase at omega = 2 rad/s there is a slight vibration of the links, especially with PD.",
          "PD has the largest residual vibration of both links", "fig05", c42_payload_vibration),
    Claim("4.3a", "section 4.3, Figs. 6(a)-(b)",
          "At omega = 50 rad/s, due to the bandwidth limitation, no controller can follow the desired trajectory at the "
          "initial stage.", f"at the end of the desired maneuver (t = pi/omega) every joint of every controller has "
          f"covered < {INITIAL_STAGE:.0%} of its amplitude", "fig06", c43_initial),
    Claim("4.3b", "section 4.3, Fig. 6",
          "At omega = 50 rad/s ADRC-NPD has the smallest overshoot and settling time (3.60 %, 0.94 s for θ1; "
          "7.24 %, 0.74 s for θ2).", "overshoot and settling time of θ1 and θ2: ADRC-NPD smallest of the three", "fig06",
          c43_npd_best),
    Claim("4.3c", "section 4.3, Fig. 6",
          "At omega = 50 rad/s PD has the worst performance (11.25/22.08 %, 2.14/2.35 s).",
          "overshoot and settling time of θ1 and θ2: PD largest of the three", "fig06", c43_pd_worst),
    Claim("4.3d", "section 4.3, Figs. 6(c)-(d)",
          "At omega = 50 rad/s ADRC-PD and ADRC-NPD smooth down the oscillations of both links more quickly than PD.",
          "vibration decay time (last time |tip deflection| > 5 % of its peak) of both links: both ADRC < PD", "fig06",
          c43_smooth),
    Claim("4.3e", "section 4.3, Fig. 7",
          "With the payload increase at omega = 50 rad/s the overshoot of θ1 increases slightly for ADRC-PD and ADRC-NPD.",
          f"overshoot θ1 larger with the payload, by at most {SLIGHT_PP:g} percentage points", "fig07",
          c43_payload_os1),
    Claim("4.3f", "section 4.3, Fig. 7",
          "With the payload increase at omega = 50 rad/s PD gives no overshoot of θ1 and a slower response.",
          f"PD overshoot θ1 < {NO_OVERSHOOT:g} % and its settling time θ1 longer than without the payload increase",
          "fig07", c43_payload_pd),
    Claim("4.3g", "section 4.3, Fig. 7",
          "With the payload increase at omega = 50 rad/s the overshoot of θ2 decreases for all three controllers.",
          "overshoot θ2 smaller with the payload for every controller", "fig07", c43_payload_os2),
    Claim("4.3h", "section 4.3, Fig. 7",
          "With the payload increase at omega = 50 rad/s the oscillation of link 2 is much larger with PD.",
          f"residual vibration of link 2 with PD >= {MUCH_LARGER:g} x that of each ADRC controller", "fig07",
          c43_payload_link2),
    Claim("4.4a", "section 4.4, Fig. 8(a)-(b)",
          "The settling time of all three controllers generally decreases with omega.",
          f"Spearman rho(omega, settling time) <= -{TREND_RHO:g} for every controller and joint", "fig08",
          c44_ts_decreases),
    Claim("4.4b", "section 4.4, Fig. 8(a)-(b)",
          "The settling time decreases rapidly for omega < 10 rad/s and only slightly above.",
          "drop of the settling time from the smallest speed to 10 rad/s is positive and larger than the drop from "
          "10 rad/s to the largest speed, every controller and joint", "fig08", c44_ts_knee),
    Claim("4.4c", "section 4.4, Fig. 8(a)-(b)",
          "ADRC-NPD achieves the smallest settling time and PD the largest.",
          f"at >= {MOSTLY:.0%} of the speeds, for θ1 and θ2", "fig08", c44_ts_order),
    Claim("4.4d", "section 4.4, Fig. 8(c)-(d)",
          "For ADRC-PD and PD a faster maneuver generally causes a larger overshoot.",
          f"Spearman rho(omega, overshoot) >= {TREND_RHO:g} for both controllers and joints", "fig08", c44_os_increases),
    Claim("4.4e", "section 4.4, Fig. 8(c)-(d)",
          "For ADRC-NPD the overshoot first increases and then decreases with omega.",
          "for θ1 and θ2 the largest overshoot is at an interior speed and the overshoot at both ends of the grid is "
          "<= 90 % of it", "fig08", c44_npd_hump),
    Claim("4.4f", "section 4.4, Fig. 8(c)-(d)",
          "Compared with PD, both ADRC-PD and ADRC-NPD realise a smaller overshoot.",
          f"at >= {MOSTLY:.0%} of the speeds, both joints", "fig08", c44_os_adrc_smaller),
    Claim("4.4g", "section 4.4, Fig. 9",
          "The RMS errors (the paper's MSE, Eq. 16) of the three controllers increase with omega.",
          f"Spearman rho(omega, RMS error) >= {TREND_RHO:g} for every controller and joint", "fig09", c44_rms_increases),
    Claim("4.4h", "section 4.4, Fig. 9",
          "ADRC-PD and ADRC-NPD have similar RMS errors.",
          f"ratio within [{1 / SIMILAR_RMS_RATIO:.2f}, {SIMILAR_RMS_RATIO}] at >= {MOSTLY:.0%} of the speeds, both joints",
          "fig09", c44_rms_similar),
    Claim("4.4i", "section 4.4, Fig. 9",
          "For θ2 ADRC-PD and ADRC-NPD are always better (smaller RMS error) than PD.",
          "at every speed of the grid", "fig09", c44_rms_theta2),
    Claim("4.4j", "section 4.4, Fig. 9",
          "For θ1 ADRC-PD and ADRC-NPD have a smaller RMS error than PD only when the maneuver speed is small.",
          "both ADRC below PD at the smallest speed and above PD at the largest", "fig09", c44_rms_theta1),
    Claim("4.4k", "section 4.4, Fig. 10",
          "At omega = 10 rad/s the ESO/TD bandwidth limit delays the ADRC responses at the initial stage, which gives a "
          "larger error of θ1 there.", "peak |θ_d1 - θ1| for t <= 2 pi/omega: both ADRC controllers above PD",
          "fig10", c44_delay),
    Claim("4.4l", "section 4.4, Fig. 11",
          "For omega <= 10 rad/s the RMS errors of θ1 and θ2 are robust to the payload mass for all three controllers.",
          f"at every speed <= 10 rad/s of the Fig. 11 grid, max/min of the RMS error over the payload levels <= "
          f"{SIMILAR_RMS_RATIO}", "fig11", c44_payload_robust),
    Claim("4.4m", "section 4.4, Fig. 11",
          "With every payload the RMS errors of θ1 and θ2 increase with the maneuver speed.",
          f"Spearman rho(omega, RMS error) >= {TREND_RHO:g} at every payload level, controller and joint", "fig11",
          c44_payload_increase),
    Claim("4.4n", "section 4.4, Fig. 11",
          "For θ1 ADRC-NPD is better than PD at small maneuver speeds but worse at large ones, whatever the payload.",
          "ADRC-NPD RMS error θ1 below PD's at the smallest and above at the largest speed of the Fig. 11 grid, every "
          "payload level", "fig11", c44_payload_theta1),
    Claim("4.4o", "section 4.4, Fig. 11 (the paper prints θ1 twice; the second is read as θ2)",
          "For θ2 ADRC-NPD performs better than PD whatever the payload mass and the maneuver speed.",
          "ADRC-NPD RMS error θ2 below PD's at every (payload, speed) point of Fig. 11", "fig11", c44_payload_theta2),
    Claim("A1", "abstract; conclusions",
          "Compared with the traditional PD controller, the ADRC-based schemes have a smaller overshoot.",
          "both ADRC < PD, θ1 and θ2, at omega = 2 and 50 rad/s (initial payload)", "fig04, fig06", a_overshoot),
    Claim("A2", "abstract; conclusions",
          "Compared with PD, the ADRC-based schemes have a shorter settling time.",
          "both ADRC < PD, θ1 and θ2, at omega = 2 and 50 rad/s (initial payload)", "fig04, fig06", a_settling),
    Claim("A3", "abstract; conclusions",
          "The ADRC-based schemes suppress vibration quickly (better vibration cancelling than PD).",
          "vibration decay time of both links: both ADRC < PD at omega = 2 and 50 rad/s", "fig04, fig06", a_vibration),
    Claim("A4", "abstract; conclusions",
          "The ADRC-based schemes are robust to the maneuver speed.",
          "over the Fig. 8 speed grid, the spread (max - min) of overshoot and of settling time of θ1 and θ2 of both "
          "ADRC controllers is smaller than PD's", "fig08", a_robust),
    Claim("A5", "abstract; conclusions",
          "In general, the scheme with ADRC structure and NPD feedback shows the best performance.",
          "ADRC-NPD has the smallest value in more than half of the comparisons (overshoot, settling time, RMS error; "
          "θ1, θ2; every speed of Figs. 8-9)", "fig08, fig09", a_npd_best),
)


def _runs_text(used) -> str:
    """``"6 runs (omega = 2 rad/s; ΔM = 0 kg)"``: the runs a claim rests on, named by their grid."""
    speeds = sorted({o.spec.speed for o in used})
    payloads = sorted({o.spec.payload for o in used})

    def grid(vals, unit):
        if len(vals) <= 3:
            return ", ".join(f"{v:.4g}" for v in vals) + f" {unit}"
        return f"{len(vals)} values {vals[0]:.4g}..{vals[-1]:.4g} {unit}"

    return f"{len(used)} runs (omega = {grid(speeds, 'rad/s')}; ΔM = {grid(payloads, 'kg')})"


def _shorten(text: str, limit: int) -> str:
    """``text`` cut at the last clause boundary ("; " or ". ") that keeps it within ``limit`` characters."""
    if len(text) <= limit:
        return text
    head = text[: limit - 2]
    cut = max(head.rfind("; "), head.rfind(". "))
    if cut < limit // 3:
        cut = head.rfind(" ")
    return head[: max(cut, 1)].rstrip(" ;,.:") + " …"


def evidence_line(verdict: str, evidence: str, used, diverged, limit: int = EVIDENCE_LINE_CHARS) -> str:
    """One line naming what a verdict rests on (for the report's table; the full evidence is in claims.csv).

    A claim whose runs diverged: how many of the runs it rests on diverged, per controller.  Otherwise the
    runs it rests on (their speeds and payloads) and the evidence, cut at a clause boundary if too long.
    """
    if diverged:
        per = []
        for c in ALL:
            n_used = sum(1 for o in used if o.spec.controller == c)
            n_div = sum(1 for o in diverged if o.spec.controller == c)
            if n_used:
                per.append(f"{LBL[c]} {n_div}/{n_used}")
        return _shorten(f"{len(diverged)} of the {len(used)} runs it rests on diverged ({', '.join(per)})", limit)
    if not used:
        return _shorten(evidence, limit)
    return _shorten(f"{_runs_text(used)}: {evidence}", limit)


def evaluate_claims(outcomes: dict, settings, design: dict | None = None, claims=CLAIMS) -> list[dict]:
    """Verdict and evidence of every claim, as plain data."""
    ev = Evidence(outcomes, settings, design)
    out = []
    for claim in claims:
        ev.reset()
        try:
            ok, evidence = claim.check(ev)
        except MissingRun as exc:
            ok, evidence = None, f"run {exc.args[0]} is not in the experiment set"
        diverged = [o for o in ev.diverged]
        if ok is None:
            verdict = "not evaluated"
        elif diverged and claim.check is not _stable:  # S1 is about the divergences themselves
            verdict = NOT_TESTABLE
        else:
            verdict = "holds" if ok else "does not hold"
        line = evidence_line(verdict, evidence, ev.used, diverged if verdict == NOT_TESTABLE else [])
        if diverged:
            shown = sorted(diverged, key=lambda o: (o.spec.controller, o.spec.speed, o.spec.payload))
            lst = ", ".join(f"{o.spec.run_id} at t = {o.diverged_at:.3g} s" for o in shown)
            evidence = f"{len(shown)} of the {len(ev.used)} runs used diverged: {lst}. " + evidence
        out.append({"id": claim.id, "source": claim.source, "claim": claim.text, "criterion": claim.criterion,
                    "verdict": verdict, "evidence": evidence, "evidence_line": line, "figure": claim.figure,
                    "runs_used": len(ev.used), "runs_diverged": len(diverged),
                    "used_runs": [o.spec.run_id for o in ev.used],
                    "diverged_runs": [o.spec.run_id for o in diverged]})
    return out
