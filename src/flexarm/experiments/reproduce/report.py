"""[experiments] ``report.md`` and ``report.html`` from the summary (the same content in both)."""

from __future__ import annotations

import math
from pathlib import Path

from .claims import (MOSTLY, SIMILAR_RATIO, SIMILAR_RMS, SIMILAR_RMS_RATIO, TREND_RHO)
from .config import CONTROLLER_LABELS as LBL
from .config import CONTROLLERS
from ...report.document import Document

__all__ = ["write_report"]


def _num(v, digits=3, unit=""):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v:.{digits}g}{unit}"


def _dec(v):
    """Two decimals, as the paper prints its overshoots and settling times."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v:.2f}"


def _value(v):
    """Compact text of a controller setting (6 significant digits)."""
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return str(v)


def _run(summary, run_id):
    for r in summary["runs"]:
        if r["id"] == run_id:
            return r
    raise KeyError(run_id)


def _status_text(r):
    if r["status"] == "diverged":
        return f"diverged at t = {r['diverged_at']:.3g} s"
    return "ok"


def _figure_caption(summary, fig, base):
    runs = [r for r in summary["runs"] if fig in r["figures"] and r["file"]]
    div = [f"{LBL[r['controller']]} diverged at t = {r['diverged_at']:.3g} s" for r in runs if r["status"] == "diverged"]
    data = ", ".join(f"`{f}`" for f in summary["figures"][fig]["data"])
    text = base
    if div:
        text += " **" + "; ".join(div) + "** (drawn up to the divergence, dotted line and x)."
    return text + f" Data: {data}."


def _sweep_caption(summary, fig, base, payload_sweep=False):
    runs = [r for r in summary["runs"] if fig in r["figures"]]
    parts = []
    for c in summary["settings"].get("controllers", CONTROLLERS):
        rc = [r for r in runs if r["controller"] == c]
        d = [r for r in rc if r["status"] == "diverged"]
        if d:
            parts.append(f"{LBL[c]}: {len(d)} of {len(rc)} runs diverged (t = {min(r['diverged_at'] for r in d):.3g} to "
                         f"{max(r['diverged_at'] for r in d):.3g} s)")
    text = base
    if parts:
        text += " Diverged runs have no value and are marked x at the bottom of the axes: **" + "; ".join(parts) + "**."
    return text + " Data: " + ", ".join(f"`{f}`" for f in summary["figures"][fig]["data"]) + "."


def write_report(out: Path, summary: dict, settings) -> None:
    doc = Document(summary["title"] + f" — flexarm {summary['flexarm_version']}")
    s = summary["settings"]
    counts = summary["counts"]
    vc = counts["verdicts"]
    n_claims = len(summary["claims"])

    # ------------------------------------------------------------------ summary
    doc.p(f"Liu, Liu & Meng, *Active Disturbance Rejection Control for a Multiple-Flexible-Link Manipulator*, "
          f"J. Harbin Inst. Technol. 25(1):18-28, 2018 — every simulation of section 4 redone with flexarm on the case "
          f"**{summary['case']['name']}**, next to the numbers the paper prints, with a verdict on each of its claims.")
    cmd = summary.get("command") or "flexarm.experiments.reproduce.run_reproduction(...)"
    doc.p(f"Generated {summary['generated']} by `{cmd}` in {summary['timings']['total_s']:.0f} s with "
          f"{summary['workers']} worker process(es) ({'quick' if s['quick'] else 'full'} experiment set; numba cache "
          f"{summary.get('numba_cache', 'unknown')}).")
    CONTROLLERS = tuple(settings.controllers)
    per = [f"{LBL[c]} {counts['diverged_by_controller'][c]} of {counts['runs_by_controller'][c]}" for c in CONTROLLERS]
    doc.p(f"**{counts['runs']} closed-loop runs, {counts['diverged']} diverged** ({'; '.join(per)}). "
          f"**Verdicts on {n_claims} claims: {vc.get('holds', 0)} hold, {vc.get('does not hold', 0)} do not hold, "
          f"{vc.get('does not hold (diverged)', 0)} do not hold because runs they rest on diverged"
          + (f", {vc['not evaluated']} not evaluated" if vc.get("not evaluated") else "") + ".**")
    if counts["diverged"]:
        doc.p("Closed loops diverged. A diverged run is recorded with its time and message, drawn up to the "
              "divergence, marked in every figure and table, and its metrics are NaN (`null` in summary.json); a claim "
              "that needs such a run is judged \"does not hold (diverged)\". Nothing was tuned toward the paper's "
              "numbers: the controllers use the settings of section 4.1 (overrides below, if any).", "note")

    # ------------------------------------------------------------------ settings
    doc.h(1, "1. Settings used")
    arm = summary["case"]["parameters"]
    doc.table(["link", "length l [m]", "density rho [kg/m]", "rigidity EI [N m^2]", "tip mass [kg]",
               "tip inertia [kg m^2]", "hub inertia [kg m^2]"],
              [[i + 1, l["length"], l["density"], l["rigidity"], l["tip_mass"], l["tip_inertia"],
                arm["arm"]["hub_inertia"][i]] for i, l in enumerate(arm["link"])],
              caption=f"Arm '{summary['case']['name']}': modes per link {arm['arm']['modes']}, mode boundary "
                      f"'{arm['arm']['mode_boundary']}', damping ratio {arm['arm']['damping_ratio']}, gravity "
                      f"{arm['arm']['gravity']}")
    if summary["case"]["name"] == "liu2018":
        doc.p("liu2018 is flexarm's substitute for the paper's lost Table 1, chosen to reproduce only the two "
              "design quantities the paper states (mu = 0.0167 s, smallest natural frequency 59.81 rad/s); see "
              "docs/model.md. The plant of a payload increase dM adds dM to both lumped masses (m_i = m_i0 + dM).")
    doc.ul([
        f"Simulation: full assumed-modes model (Eq. 1), classical RK4, step = control period = {s['dt']:g} s, "
        f"**{s['duration']:g} s per run**: the slowest desired maneuver (omega = {min(s['speed_grid']):g} rad/s) ends "
        f"at {math.pi / min(s['speed_grid']):.3g} s, which leaves {s['duration'] - math.pi / min(s['speed_grid']):.3g} s "
        f"to settle" + (" (quick set, for tests; the full set runs 8 s)" if s["quick"] else "")
        + "; metrics from the full-rate series (every 0.5 ms sample).",
        f"Maneuver (section 4.1): theta_i = a_i/2 [sin(omega t - pi/2) + 1] for omega t <= pi, a = "
        f"({s['final'][0]:.4f}, {s['final'][1]:.4f}) rad = (pi/3, pi/4), omega_1 = omega_2 = omega.",
        f"Figs. 4-7: omega = {s['slow_speed']:g} and {s['fast_speed']:g} rad/s, payload increase 0 and "
        f"{s['payload_increase']:g} kg. Fig. 10: omega = {s['error_speed']:g} rad/s.",
        f"Figs. 8-9: {len(s['speed_grid'])} speeds from {min(s['speed_grid']):g} to {max(s['speed_grid']):g} rad/s: "
        + ", ".join(f"{w:.3g}" for w in s["speed_grid"]) + ".",
        "Fig. 11: payload increases " + ", ".join(f"{p:g}" for p in s["payload_levels"]) + " kg at omega = "
        + ", ".join(f"{w:g}" for w in s["payload_speed_grid"]) + " rad/s.",
        f"Metrics: overshoot = largest excursion beyond the target in % of the amplitude; settling time = first time "
        f"after which |theta - a| stays within {s['band']:.0%} of the amplitude (the paper does not state its band); "
        f"RMS error = the paper's 'MSE' of Eq. (16), sqrt(mean (theta_d - theta)^2) over the whole record (it is a "
        f"root-mean-square); residual vibration = RMS tip deflection after the desired maneuver ends (t > pi/omega); "
        f"vibration decay time = last time |tip deflection| exceeds {s['vibration_fraction']:.0%} of its peak.",
        "A run **diverged** when flexarm.simulate raises SimulationDiverged (state non-finite or beyond its "
        "limits: 1000 rad on angles, one link length on every modal coordinate)"
        + (f" or, from the first such sample on, when a link's tip deflection exceeds {s['deflection_limit']:g} x "
           f"its length (the assumed-modes model describes small deflections)" if s.get("deflection_limit") else "")
        + "; the run is cut there, its metrics are NaN.",
        f"Animation: omega = {s['fast_speed']:g} rad/s, first {s['animation_duration']:g} s, a frame every "
        f"{s['animation_frame_step']:g} s at {s['animation_fps']} frames/s.",
    ])
    ctrl = summary["controllers"]
    keys = list(dict.fromkeys(k for c in CONTROLLERS for k in ctrl[c] if k not in ("name", "K_f")))
    doc.table(["parameter"] + [LBL[c] for c in CONTROLLERS],
              [[k] + [_value(ctrl[c].get(k, "")) for c in CONTROLLERS] for k in keys],
              caption="Controller settings (flexarm.controllers.from_paper; K_f in section 2)")
    ov = summary["controller_overrides"]
    doc.p("Controller overrides: " + ("; ".join(f"{LBL[c]}: {v}" for c, v in ov.items()) if ov else
                                      "none (the paper's section 4.1 settings)."))
    doc.p("Rerun with other settings: `flexarm reproduce --set eso_omega0=30 --set adrc-npd.kp=[4,4]` or "
          "`flexarm.experiments.reproduce.run_reproduction(out_dir, controller_overrides={...}, case=..., settings=...)`.")

    # ------------------------------------------------------------------ design
    doc.h(1, "2. Design quantities")
    rows = [[r["quantity"], r["unit"], r["ours"], r["paper"], r["note"]] for r in summary["design"]["rows"]]
    doc.table(["quantity", "unit", "ours", "paper", "note"], rows, caption="Design quantities, ours next to the paper's")
    doc.p("The slow-loop bandwidth is computed as the paper describes it: the -3 dB bandwidth of the closed slow loop "
          "without the feedforward term, G(s) = (kd s + kp)/(s^2 + kd s + kp); with poles at -2.5 (kp = 6.25, kd = 5) "
          "the exact root of |G(j w)|^2 = 1/2 is w = 6.206 rad/s (the paper: 6.20).")
    kf = summary["design"]["K_f"]
    cols = kf["columns"]
    doc.table(["", *cols], [[f"ours, row {i + 1}", *[f"{v:.4f}" for v in row]] for i, row in enumerate(kf["ours"])]
              + [[f"paper, row {i + 1}", *[f"{v:.4f}" for v in row]] for i, row in enumerate(kf["paper"])],
              caption="Fast LQR gain K_f (2 x 8, fast time scale, tau_f = -K_f x_f): ours and the paper's printed "
                      "K_f^T, transposed")
    if "max_abs_difference" in kf:
        doc.p(f"K_f: largest |entry| ours {kf['max_abs_ours']:.3g}, paper {kf['max_abs_paper']:.3g}; largest "
              f"|difference| {kf['max_abs_difference']:.3g}; signs agree in {kf['sign_agreement']:.0%} of the entries. "
              f"K_f depends on N_qq, K and mu of the arm at the design configuration, so it carries the lost Table 1: "
              f"the mismatch says the substitute arm is not the paper's. The paper's sign slip (K = -R^-1 B^T P next to "
              f"tau_f = -K_f x_f) is read as K_f = R^-1 B^T P." + ("" if kf["same_for_all_controllers"] else
                                                                   " The controllers have different K_f (overrides)."))

    ls = summary["design"].get("linear_stability") or {"rows": [], "error": "not computed"}
    if ls["rows"]:
        doc.table(["controller", "configuration", "loop", "largest real part [1/s]", "least stable eigenvalue [1/s]",
                   "its frequency [rad/s]", "linearly stable"],
                  [[LBL[r["controller"]], r["configuration"], r["loop"], f"{r['spectral_abscissa']:+.4g}",
                    f"{r['eig_real']:+.4g} ± {r['eig_imag']:.4g}j", f"{r['eig_frequency']:.4g}",
                    "yes" if r["stable"] else "no"] for r in ls["rows"]],
                  caption="Linearised closed loops at rest (flexarm.analysis.linearization.linearize_closed_loop: TDs "
                          "on the reference bypassed, NPD replaced by its slope at zero error, the deflection "
                          "rate as the controller gets it: TD on the measured deflections in its linear zone)")
    if ls.get("error"):
        doc.p(f"Linear stability analysis: {ls['error']}.")

    # ------------------------------------------------------------------ time responses
    doc.h(1, "3. Time responses (Figs. 4-7) and the tables of sections 4.2-4.3")
    perf = summary["tables"]["performance"]
    rows = []
    for r in perf:
        st = "ok" if r["status"] == "ok" else f"diverged at t = {r['diverged_at']:.3g} s"
        os_, ts = r["overshoot"], r["settling_time"]
        ts_txt = _dec(ts) if ts is not None else ("not settled" if r["status"] == "ok" else "—")
        rows.append([f"{r['speed']:g}", LBL[r["controller"]], f"θ{r['joint']}", _dec(os_), _dec(r["overshoot_paper"]),
                     ts_txt, _dec(r["settling_time_paper"]), _num(r["rms_error"], 3), st])
    doc.table(["omega [rad/s]", "controller", "joint", "overshoot ours [%]", "overshoot paper [%]",
               "settling time ours [s]", "settling time paper [s]", "RMS error ours [rad]", "run"], rows,
              caption="Overshoot and settling time, initial payload (data: table_performance.csv)")
    for fig, base in (
        ("fig04", f"Fig. 4 — omega = {s['slow_speed']:g} rad/s, initial payload: (a) theta_1 and (b) theta_2 with the "
                  f"desired trajectory, tip deflection of (c) link 1 and (d) link 2."),
        ("fig05", f"Fig. 5 — as Fig. 4 with the payload increase {s['payload_increase']:g} kg."),
        ("fig06", f"Fig. 6 — omega = {s['fast_speed']:g} rad/s, initial payload."),
        ("fig07", f"Fig. 7 — omega = {s['fast_speed']:g} rad/s with the payload increase {s['payload_increase']:g} kg."),
    ):
        doc.img(f"{fig}.png", summary["figures"][fig]["title"], _figure_caption(summary, fig, base))

    doc.h(1, "4. Performance versus maneuver speed (Figs. 8-10)")
    doc.img("fig08.png", summary["figures"]["fig08"]["title"], _sweep_caption(
        summary, "fig08", f"Fig. 8 — settling time (a, b) and overshoot (c, d) of theta_1 and theta_2 versus omega, "
                          f"initial payload; hollow squares: the paper's values at omega = {s['slow_speed']:g} and "
                          f"{s['fast_speed']:g} rad/s."))
    doc.img("fig09.png", summary["figures"]["fig09"]["title"], _sweep_caption(
        summary, "fig09", "Fig. 9 — RMS error (Eq. 16) of theta_1 (a) and theta_2 (b) versus omega, initial payload."))
    doc.img("fig10.png", summary["figures"]["fig10"]["title"], _figure_caption(
        summary, "fig10", f"Fig. 10 — tracking error theta_d1 - theta_1 at omega = {s['error_speed']:g} rad/s: "
                          f"(a) the whole record, (b) the initial stage."))
    doc.h(1, "5. Payload (Fig. 11)")
    doc.img("fig11.png", summary["figures"]["fig11"]["title"], _sweep_caption(
        summary, "fig11", "Fig. 11 — RMS error of theta_1 (top) and theta_2 (bottom) versus omega, one line per payload "
                          "increase, one column per controller."))

    doc.h(1, "6. Animation")
    an = summary["animation"]
    runs6 = [r for r in summary["runs"] if "fig06" in r["figures"] and r["file"]]
    div6 = "; ".join(f"{LBL[r['controller']]} diverged at t = {r['diverged_at']:.3g} s" for r in runs6
                     if r["status"] == "diverged")
    doc.img("animation.gif", "animation of the omega = 50 rad/s maneuver",
            f"The omega = {s['fast_speed']:g} rad/s maneuver (initial payload), the three controllers side by side: "
            f"link centre lines from the mode shapes, **deflections magnified x{an['magnification']:g}** (modal "
            f"coordinates multiplied by {an['magnification']:g}); grey: the rigid arm (q = 0), dashed: the target "
            f"configuration; {an['frames']} frames, one every {an['frame_step']:g} s."
            + (f" {div6}: the panel freezes at the last state before the divergence." if div6 else "")
            + " Data: " + ", ".join(f"`{f}`" for f in an["data"]) + ".")

    # ------------------------------------------------------------------ claims
    doc.h(1, "7. The paper's claims and our verdicts")
    doc.p(f"Each claim of the abstract, sections 4.2-4.4 and the conclusions, with the numeric criterion fixed before "
          f"the runs (thresholds: 'similar' vibration max/min <= {SIMILAR_RATIO:g}; 'similar' responses RMS change <= "
          f"{SIMILAR_RMS:.0%}; 'similar' RMS errors ratio <= {SIMILAR_RMS_RATIO}; trends Spearman |rho| >= "
          f"{TREND_RHO:g}; 'generally' at >= {MOSTLY:.0%} of the speeds; a not-settled response counts as a settling "
          f"time longer than the record). 'does not hold (diverged)': a run the claim needs diverged.")
    doc.table(["id", "source", "claim", "criterion", "verdict", "evidence", "figure"],
              [[c["id"], c["source"], c["claim"], c["criterion"], c["verdict"], c["evidence"], c["figure"]]
               for c in summary["claims"]], caption="Claims (data: claims.csv)", verdict_column=4)

    # ------------------------------------------------------------------ divergence
    doc.h(1, "8. Diverged runs")
    fig_runs = [r for r in summary["runs"] if r["file"]]
    div_rows = [[LBL[r["controller"]], f"{r['speed']:g}", f"{r['payload']:g}", _status_text(r), r["message"] or "",
                 ", ".join(r["figures"])] for r in fig_runs if r["status"] == "diverged"]
    if div_rows:
        doc.table(["controller", "omega [rad/s]", "payload increase [kg]", "status", "message", "figures"], div_rows,
                  caption="Figure runs that diverged (every run: runs.csv and summary.json)")
    else:
        doc.p("No figure run diverged.")
    sweep_rows = []
    for c in CONTROLLERS:
        for label, fig in (("speed sweep (Figs. 8-9)", "fig08"), ("payload sweep (Fig. 11)", "fig11")):
            rc = [r for r in summary["runs"] if r["controller"] == c and fig in r["figures"]]
            d = [r for r in rc if r["status"] == "diverged"]
            sweep_rows.append([LBL[c], label, f"{len(d)} of {len(rc)}",
                               f"{min(r['diverged_at'] for r in d):.3g} .. {max(r['diverged_at'] for r in d):.3g}" if d
                               else "—"])
    doc.table(["controller", "experiment", "diverged", "divergence times [s]"], sweep_rows, caption="Sweeps")

    # ------------------------------------------------------------------ why we differ
    doc.h(1, "9. Why our results differ from the paper's")
    sep = summary["design"]["separation"]
    if summary["case"]["name"] == "liu2018":
        first = ("**The physical parameters are not the paper's.** Table 1 was lost from the published text; the "
                 "substitute reproduces mu and the smallest free natural frequency, nothing else. Everything downstream "
                 "of the arm — the fast gain K_f (section 2 above), the decoupling law, the slow manifold, the PD "
                 "baseline's torque gains — differs from the paper's, and so do the closed loops.")
    else:
        first = (f"**The arm is '{summary['case']['name']}'**, not flexarm's liu2018 substitute; the paper's Table 1 "
                 f"is lost, so any arm is a reconstruction. Design quantities in section 2 show how close it comes.")
    items = [
        first,
        f"**Time-scale separation.** By the paper's own measure (smallest natural frequency with the joints free, "
        f"{sep['omega_min_free_rad_s']:.4g} rad/s, over the slow-loop bandwidth {sep['slow_bandwidth_rad_s']:.4g} rad/s) "
        f"the ratio is {sep['free_over_bandwidth']:.3g}. But while the controller holds the joints, the arm vibrates "
        f"near its locked-joint frequencies: the lowest is {sep['lowest_locked_rad_s']:.3g} rad/s, "
        f"{sep['locked_over_bandwidth']:.3g} x the slow-loop bandwidth and {sep['locked_over_eso']:.3g} x the ESO "
        f"bandwidth omega_0 = {sep['eso_omega0_rad_s']:.3g} rad/s"
        + (" — inside the band of the slow loop and the observer, so the separation the design relies on does not "
           "hold for the substitute arm." if sep["locked_over_eso"] < 1 else "."),
        "**The PD baseline** is the paper's Ref. [14], whose law the paper does not print; flexarm uses independent "
        "joint PD on the raw reference with torque gains kp M_ii, kd M_ii (poles at -2.5 per joint) plus the same fast "
        "LQR (docs/model.md, flexarm.controllers).",
        "**Readings of the paper** (docs/model.md): the ESO innovation sign and the LQR gain sign are printed with slips "
        "that make the loops unstable as printed; Eq. (7) prints a matrix the model does not have; Eq. (16)'s 'MSE' is "
        "an RMS error. The settling band is not stated (we use " + f"{s['band']:.0%}).",
    ]
    pd_div = [r for r in summary["runs"] if r["controller"] == "pd" and r["status"] == "diverged"]
    if pd_div:
        items.append(f"**The PD baseline diverged in {len(pd_div)} of {counts['runs_by_controller']['pd']} runs**, at "
                     f"t = {min(r['diverged_at'] for r in pd_div):.3g} to {max(r['diverged_at'] for r in pd_div):.3g} s "
                     f"of the {s['dt'] * 1e3:g} ms sampled loop.")
    unstable = [r for r in ls["rows"] if not r["stable"]]
    if unstable:
        parts = []
        for c in CONTROLLERS:
            rc = [r for r in unstable if r["controller"] == c]
            if rc:
                w = max(rc, key=lambda r: r["spectral_abscissa"])
                parts.append(f"{LBL[c]} up to {w['spectral_abscissa']:+.3g} 1/s at {w['eig_frequency']:.3g} rad/s "
                             f"({w['loop']}, {w['configuration']})")
        items.append("**Linear stability.** The linearised closed loops at rest have eigenvalues in the right half "
                     "plane: " + "; ".join(parts) + ". An unstable equilibrium cannot be tracked to, whatever the "
                     "maneuver; the divergences recorded here are the simulation's side of it (docs/control.md).")
    elif ls["rows"]:
        items.append("**Linear stability.** Every linearised closed loop at rest is stable (section 2).")
    items += [
        "**Nothing was tuned.** Every number here comes from the settings stated in section 1; a different "
        "reconstruction of Table 1 or other controller settings can be evaluated by rerunning with `--case` / `--set` "
        "(or run_reproduction's case and controller_overrides).",
    ]
    doc.ul(items)

    # ------------------------------------------------------------------ robustness (--extended)
    ext = summary.get("extended")
    if ext:
        from .extended_report import write_sections

        write_sections(doc, ext, 10, summary)
        if ext.get("tuning"):
            from .study_tuning import write_section as write_tuning_section

            write_tuning_section(doc, ext["tuning"], 11)

    # ------------------------------------------------------------------ files
    doc.h(1, f"{11 + bool(ext.get('tuning'))}. Files" if ext else "10. Files")
    files = [["report.html, report.md", "this report"], ["summary.json", "every number of the report (NaN as null)"],
             ["fig04.png ... fig11.png", "the figures"], ["animation.gif", "the omega = 50 rad/s animation"],
             ["runs/*.nc", "full-rate time series of the figure runs (flexarm.load_result; partial up to the "
                           "divergence for diverged runs)"],
             ["sweep_speed.csv", "metrics of the speed sweep (Figs. 8, 9)"],
             ["sweep_payload.csv", "metrics of the payload sweep (Fig. 11)"],
             ["runs.csv", "every run: status, divergence time and message, metrics"],
             ["table_performance.csv", "overshoot / settling time table, ours and the paper's"],
             ["table_design.csv, table_kf.csv", "design quantities and K_f"], ["claims.csv", "claims and verdicts"]]
    if ext:
        from .extended_report import EXTENDED_FILES

        files += EXTENDED_FILES
        if ext.get("tuning"):
            files.append([", ".join(ext["tuning"]["files"]), "tuned and payload-aware designs: figure, the paper's "
                                                              "maneuvers, the Monte Carlo draws"])
    doc.table(["file", "content"], files)
    doc.p("Timings [s]: " + ", ".join(f"{k.removesuffix('_s')} {v:.1f}" for k, v in summary["timings"].items()) + ".")

    Path(out, "report.md").write_text(doc.markdown())
    Path(out, "report.html").write_text(doc.html())
