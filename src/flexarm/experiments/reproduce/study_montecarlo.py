"""[experiments] Robustness study 4, Monte Carlo: plants with EI, rho and payload drawn uniformly within stated bounds.

:func:`mc_draws` draws them (``numpy.random.default_rng(seed)``, the same draws for the three controllers),
:func:`_mc_runs` makes one metrics-only run per draw and controller, and ``_mc_study(settings, draws, outcomes, runs,
payload_range)`` the rows, the settle-fraction curves and the verdict.
"""

from __future__ import annotations

import math

import numpy as np

from .config import CONTROLLER_LABELS as LBL
from .config import CONTROLLERS
from .extended_runs import WORSE_TOLERANCE, ExtRun, _ranked, settle_fraction, settle_time_of, worst
from .extended_settings import ADRC, ExtendedSettings, _fmt


def mc_draws(settings: ExtendedSettings, payload_range) -> list[dict]:
    """The Monte Carlo draws: ``numpy.random.default_rng(seed)``, uniform EI scale, rho scale, payload (in that
    order per draw)."""
    rng = np.random.default_rng(settings.seed)
    u = rng.uniform(size=(settings.draws, 3))
    lo = np.array([settings.ei_range[0], settings.rho_range[0], payload_range[0]])
    hi = np.array([settings.ei_range[1], settings.rho_range[1], payload_range[1]])
    v = lo + u * (hi - lo)
    return [{"draw": k, "ei_scale": float(v[k, 0]), "rho_scale": float(v[k, 1]), "payload": float(v[k, 2])}
            for k in range(settings.draws)]


def _mc_study(s, draws, outcomes, runs, payload_range):
    rows = []
    per = {c: [] for c in CONTROLLERS}
    for d in draws:
        for c in CONTROLLERS:
            o = outcomes[runs["mc", c, d["draw"]].key]
            per[c].append(o)
            rows.append({**d, "controller": c, "run_id": o["id"], "status": o["status"], "diverged_at": o["diverged_at"],
                         **{f"{k}_{j + 1}": o["metrics"][j][k] for k in ("overshoot", "settling_time", "rms_error",
                                                                          "peak_torque", "residual_vibration")
                            for j in range(len(o["metrics"]))},
                         "settle_time": settle_time_of(o)})
    grid = np.round(np.linspace(0.0, s.duration, int(round(s.duration / 0.05)) + 1), 10)
    agg = {}
    for c in CONTROLLERS:
        os_ = [worst(o, "overshoot") for o in per[c] if o["status"] == "ok"]
        ts = [settle_time_of(o) for o in per[c] if o["status"] == "ok"]
        rms = [worst(o, "rms_error") for o in per[c] if o["status"] == "ok"]
        fin = [v for v in ts if math.isfinite(v)]

        def q(v, p):
            return float(np.percentile(v, p)) if v else math.nan

        agg[c] = {
            "runs": len(per[c]), "diverged": sum(o["status"] != "ok" for o in per[c]),
            "not_settled": sum(math.isinf(v) for v in ts),
            "settled_by": {"t": s.settle_time, "fraction": settle_fraction(per[c], s.settle_time)},
            "settled_in_record": settle_fraction(per[c], s.duration),
            "overshoot": {"median": q(os_, 50), "p90": q(os_, 90), "max": max(os_) if os_ else math.nan},
            "settling_time": {"median": q(fin, 50), "p90": q(fin, 90), "max": max(fin) if fin else math.nan},
            "rms_error": {"median": q(rms, 50), "p90": q(rms, 90), "max": max(rms) if rms else math.nan},
            "curve": [settle_fraction(per[c], float(t)) for t in grid],
        }
    verdict = []
    fr = {c: agg[c]["settled_by"]["fraction"] for c in CONTROLLERS}
    order = _ranked(fr, lower_better=False)
    verdict.append(f"Settled within {s.band:.0%} by t = {s.settle_time:g} s: " + ", ".join(
        f"{LBL[c]} {100 * fr[c]:.1f} %" for c in order) + f" of {s.draws} draws (best {LBL[order[0]]}, worst "
        f"{LBL[order[-1]]}); within the {s.duration:g} s record: " + ", ".join(
        f"{LBL[c]} {100 * agg[c]['settled_in_record']:.1f} %" for c in CONTROLLERS) + ".")
    verdict.append("Diverged: " + ", ".join(f"{LBL[c]} {agg[c]['diverged']}" for c in CONTROLLERS)
                   + "; stable but not settled within the record: "
                   + ", ".join(f"{LBL[c]} {agg[c]['not_settled']}" for c in CONTROLLERS) + ".")
    for key, t in (("overshoot", "overshoot"), ("rms_error", "RMS error"), ("settling_time", "settling time")):
        med = {c: agg[c][key]["median"] for c in CONTROLLERS}
        p90 = {c: agg[c][key]["p90"] for c in CONTROLLERS}
        o1, o2 = _ranked(med), _ranked(p90)
        verdict.append(f"{t[0].upper() + t[1:]} (worst joint, stable runs): median best {LBL[o1[0]]} ({_fmt(med[o1[0]])}), "
                       f"worst {LBL[o1[-1]]} ({_fmt(med[o1[-1]])}); 90th percentile best {LBL[o2[0]]} "
                       f"({_fmt(p90[o2[0]])}), worst {LBL[o2[-1]]} ({_fmt(p90[o2[-1]])}).")
    lose = []
    for c in ADRC:
        if fr[c] < fr["pd"] - 1e-12:
            lose.append(f"{LBL[c]} settles by {s.settle_time:g} s in fewer draws than PD")
        if agg[c]["diverged"] > agg["pd"]["diverged"]:
            lose.append(f"{LBL[c]} diverges in more draws than PD")
        for key, t in (("overshoot", "overshoot"), ("rms_error", "RMS error")):
            for stat in ("median", "p90", "max"):
                if agg[c][key][stat] > agg["pd"][key][stat] * (1 + WORSE_TOLERANCE):
                    lose.append(f"{LBL[c]} {stat} {t} {_fmt(agg[c][key][stat])} > PD {_fmt(agg['pd'][key][stat])}")
    # the worst draws of the ADRC controllers: where in the parameter box they are
    for c in ADRC:
        bad = [r for r in rows if r["controller"] == c and not math.isfinite(r["settle_time"])]
        if bad:
            verdict.append(f"{LBL[c]} does not settle in {len(bad)} draws, with payload {min(r['payload'] for r in bad):.3g}"
                           f" to {max(r['payload'] for r in bad):.3g} kg and EI scale {min(r['ei_scale'] for r in bad):.3g}"
                           f" to {max(r['ei_scale'] for r in bad):.3g} (the box: payload {payload_range[0]:g} to "
                           f"{payload_range[1]:g} kg, EI scale {s.ei_range[0]:g} to {s.ei_range[1]:g}).")
    a, b = agg["adrc-npd"], agg["adrc-pd"]
    cmp_ = []
    for label, va, vb, lower in (
            (f"settled by {s.settle_time:g} s", a["settled_by"]["fraction"], b["settled_by"]["fraction"], False),
            ("settled within the record", a["settled_in_record"], b["settled_in_record"], False),
            ("median overshoot", a["overshoot"]["median"], b["overshoot"]["median"], True),
            ("median RMS error", a["rms_error"]["median"], b["rms_error"]["median"], True),
            ("90th-percentile settling time", a["settling_time"]["p90"], b["settling_time"]["p90"], True)):
        if not (math.isfinite(va) and math.isfinite(vb)):
            continue
        better = (va < vb) if lower else (va > vb)
        fmt = (lambda v: f"{100 * v:.1f} %") if not lower else _fmt
        cmp_.append(f"{label} {fmt(va)} vs {fmt(vb)} ({'NPD better' if better else 'NPD worse' if va != vb else 'equal'})")
    if cmp_:
        verdict.append("ADRC-NPD against ADRC-PD (the nonlinear against the linear PD law, same observer): "
                       + "; ".join(cmp_) + ".")
    verdict.append(("Where ADRC loses to PD: " + "; ".join(lose) + ".") if lose else
                   "No ADRC controller is worse than PD on the settle fraction, divergences, or the median, 90th "
                   "percentile and maximum of overshoot and RMS error.")
    return {"rows": rows, "aggregate": agg, "t_grid": grid.tolist(), "draws": draws,
            "payload_range": list(payload_range), "verdict": verdict}


def _mc_runs(draws, controllers=CONTROLLERS):
    return {("mc", c, d["draw"]): ExtRun(c, ei_scale=d["ei_scale"], rho_scale=d["rho_scale"], payload=d["payload"],
                                         draw=d["draw"], modal=False)
            for d in draws for c in controllers}
