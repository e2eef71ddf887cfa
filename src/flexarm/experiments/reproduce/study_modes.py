"""[experiments] Robustness study 3, unmodelled modes (spillover): plants with more assumed modes than the design model.

``_modes_study(settings, arm, outcomes, runs, linear)``: the runs ``runs["modes", c, extra]`` (and the
``"modes-fine"`` runs with smaller RK4 steps that tell physics from integration error) as rows with the peak
amplitude and strain energy of the unmodelled modes, and a verdict that confronts them with the linearised loop
(:func:`_linear_rows`: least stable eigenvalue of the sampled loop on the larger plant, and the plant mode nearest
to it).
"""

from __future__ import annotations

import math
import warnings

from .config import CONTROLLER_LABELS as LBL
from .config import CONTROLLERS
from .extended_runs import WORSE_TOLERANCE, _loses, _study_row
from .extended_settings import ADRC


def _higher(md, m0):
    """Indices of the plant modes beyond the design model's, from labels ``q<link><mode>``."""
    out = []
    for k, lab in enumerate(md["labels"]):
        try:
            link, mode = int(lab[1]), int(lab[2:])
        except (ValueError, IndexError):
            continue
        if mode > m0[link - 1]:
            out.append(k)
    return out


def _modes_study(s, arm, outcomes, runs, linear):
    m0 = list(arm.modes)
    rows = []
    for c in CONTROLLERS:
        for e in (0,) + s.extra_modes:
            o = outcomes[runs["modes", c, e].key]
            md = o["modal"]
            labels = md["labels"]
            high = _higher(md, m0)
            total = sum(md["peak_energy"]) or math.nan
            fine = outcomes.get(runs["modes-fine", c, e].key) if ("modes-fine", c, e) in runs else None
            fine_high = _higher(fine["modal"], m0) if fine else []
            rows.append({**_study_row(o, extra_modes=e, plant_modes=[m + e for m in m0]),
                         "mode_labels": labels, "mode_peak": md["peak"], "mode_peak_energy": md["peak_energy"],
                         "higher_modes": [labels[k] for k in high],
                         "higher_peak": max((md["peak"][k] for k in high), default=0.0),
                         "higher_energy_fraction": (sum(md["peak_energy"][k] for k in high) / total) if high else 0.0,
                         "partial": md["partial"], "plant_frequencies": md["frequencies"],
                         "linear": linear.get((c, e)),
                         "fine": None if fine is None else {
                             "substeps": s.fine_substeps, "dt": s.dt / s.fine_substeps, "run_id": fine["id"],
                             "status": fine["status"], "diverged_at": fine["diverged_at"],
                             "higher_peak": max((fine["modal"]["peak"][k] for k in fine_high), default=0.0),
                             "rms_error": [m["rms_error"] for m in fine["metrics"]]}})
    verdict = []
    for e in s.extra_modes:
        sel = {c: next(r for r in rows if r["controller"] == c and r["extra_modes"] == e) for c in CONTROLLERS}
        pm = sel[CONTROLLERS[0]]["plant_modes"]
        div = [c for c in CONTROLLERS if sel[c]["status"] != "ok"]
        txt = f"Plant with {pm[0]} modes per link (design {m0[0]}): "
        if len(div) == len(CONTROLLERS):
            txt += ("every controller diverges (t = " + ", ".join(f"{LBL[c]} {sel[c]['diverged_at']:.3g} s"
                                                                  for c in CONTROLLERS) + ")")
        elif div:
            txt += "; ".join(f"{LBL[c]} diverges at t = {sel[c]['diverged_at']:.3g} s" for c in div)
            txt += "; " + ", ".join(LBL[c] for c in CONTROLLERS if c not in div) + " stay(s) stable"
        else:
            txt += "every controller stays stable and settles as before" if all(
                math.isfinite(sel[c]["settling_time_worst"]) for c in CONTROLLERS) else "every controller stays stable"
        fine_ok = [c for c in CONTROLLERS if sel[c]["fine"] and sel[c]["fine"]["status"] == "ok"]
        fine_div = [c for c in CONTROLLERS if sel[c]["fine"] and sel[c]["fine"]["status"] != "ok"]
        if sel[CONTROLLERS[0]]["fine"]:
            f = sel[CONTROLLERS[0]]["fine"]
            same = (set(fine_div) == set(div))
            txt += (f"; with a {s.fine_substeps} x finer integration step (dt = {f['dt'] * 1e3:.3g} ms, the same "
                    f"{s.dt * 1e3:g} ms control period) " + ("the outcome is the same" if same else
                    "the outcome differs (" + ", ".join(f"{LBL[c]} {'diverges' if c in fine_div else 'stays stable'}"
                                                         for c in CONTROLLERS) + ")"))
        unstable = [c for c in CONTROLLERS if sel[c]["linear"] and not sel[c]["linear"]["stable"]]
        if unstable:
            c = max(unstable, key=lambda c: sel[c]["linear"]["spectral_abscissa"])
            L = sel[c]["linear"]
            txt += (f"; the linearised sampled loop at rest (flexarm.analysis.linearization, {L['configuration']}) of "
                    + ", ".join(LBL[u] for u in unstable) + f" has eigenvalues in the right half plane (up to "
                    f"{L['spectral_abscissa']:+.4g} 1/s at {L['frequency']:.4g} rad/s, {LBL[c]}, next to the plant's "
                    f"mode {L['nearest_mode']} at {L['nearest_frequency']:.4g} rad/s)")
            confirmed = [u for u in unstable if sel[u]["status"] != "ok"]
            contradicted = [u for u in unstable if sel[u]["status"] == "ok" and u in fine_ok]
            if confirmed:
                txt += (": spillover — the fast loop's deflection feedback, reconstructed from the plant's strain, "
                        "drives the unmodelled mode unstable, and the simulation diverges (" +
                        ", ".join(LBL[u] for u in confirmed) + ")")
            if contradicted:
                txt += (". **The linear analysis and the simulation disagree** for " + ", ".join(LBL[u] for u in
                        contradicted) + ": the simulated loop stays bounded for the whole record at both integration "
                        "steps, with the unmodelled modes' amplitude at " + ", ".join(
                            f"{LBL[u]} {sel[u]['higher_peak']:.3g} m" for u in contradicted) + "; this study reports "
                        "the simulation and leaves the discrepancy open (an unstable mode at that rate would grow by "
                        f"e^{sel[c]['linear']['spectral_abscissa'] * s.duration:.3g} over the record)")
        elif any(sel[c]["linear"] for c in CONTROLLERS):
            txt += "; the linearised sampled loops at rest are stable"
            lin_ok_div = [c for c in div if sel[c]["linear"] and sel[c]["linear"]["stable"]]
            if lin_ok_div:
                txt += (" (yet " + ", ".join(LBL[c] for c in lin_ok_div) + " diverge(s) in the simulation: a "
                        "nonlinear or large-motion effect)")
        hp = {c: sel[c]["higher_peak"] for c in CONTROLLERS}
        txt += ("; peak amplitude of the unmodelled modes " + ", ".join(
            f"{LBL[c]} {hp[c]:.3g} m" + (" (up to the divergence)" if sel[c]["partial"] else "") for c in CONTROLLERS))
        txt += (" (share of the peak strain energy " + ", ".join(
            f"{LBL[c]} {100 * sel[c]['higher_energy_fraction']:.3g} %" for c in CONTROLLERS) + ")")
        if not div:
            for key, tt in (("rms_error", "RMS error"), ("residual_vibration", "residual vibration")):
                ch = []
                for c in CONTROLLERS:
                    base = next(r for r in rows if r["controller"] == c and r["extra_modes"] == 0)[f"{key}_worst"]
                    v = sel[c][f"{key}_worst"]
                    if math.isfinite(base) and base > 0 and math.isfinite(v):
                        ch.append(f"{LBL[c]} {100 * (v / base - 1):+.2g} %")
                if ch:
                    txt += f"; {tt} vs the design-mode plant: " + ", ".join(ch)
            lose = [f"{tt}: " + "; ".join(v) for key, tt in (("rms_error", "RMS error"),
                                                             ("residual_vibration", "residual vibration"))
                    if (v := _loses(sel, key))]
            if lose:
                txt += "; ADRC loses to PD on " + " | ".join(lose)
            hl = [c for c in ADRC if hp[c] > hp["pd"] * (1 + WORSE_TOLERANCE)]
            if hl:
                txt += ("; the unmodelled modes ring more under " + ", ".join(LBL[c] for c in hl)
                        + " than under PD (ADRC loses here)")
        verdict.append(txt + ".")
    return {"rows": rows, "design_modes": m0, "verdict": verdict}


def _linear_rows(controllers, arm, plants: dict, dt, final) -> dict:
    """``{(controller, extra): {...}}``: least stable eigenvalue of the sampled loop at rest, the worse of
    theta = 0 and theta = a, with the plant mode nearest to its frequency."""
    try:
        from ...analysis.linearization import linearize_closed_loop
    except Exception:  # pragma: no cover
        return {}
    out = {}
    for (c, e), plant in plants.items():
        try:
            best = None
            for label, theta in (("theta = 0", (0.0,) * arm.n_joints), ("theta = a", tuple(final))):
                lin = linearize_closed_loop(controllers[c], theta, plant=plant, sampled=True, dt=dt)
                if best is None or lin.spectral_abscissa > best[1].spectral_abscissa:
                    best = (label, lin)
            label, lin = best
            top = lin.table()[0]
            freqs = [(f"q{i + 1}{j + 1}", float(w)) for i, f in enumerate(plant.mode_frequencies())
                     for j, w in enumerate(f)]
            lab, w = min(freqs, key=lambda x: abs(x[1] - top["frequency"]))
            out[(c, e)] = {"spectral_abscissa": float(lin.spectral_abscissa), "stable": bool(lin.is_stable),
                           "frequency": float(top["frequency"]), "configuration": label, "nearest_mode": lab,
                           "nearest_frequency": w}
        except Exception as exc:  # pragma: no cover - report, do not fail
            out[(c, e)] = None
            warnings.warn(f"linearisation of {c} with {e} extra modes failed: {exc}")
    return out
