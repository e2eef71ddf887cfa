"""[report] ``report.md`` and ``report.html`` of the reproduction from its summary (the same content in both).

The first screen (:func:`_top`) says what was run, gives the headline comparison (overshoot, settling time and
RMS error of the three schemes at the slow and the fast speed, ours beside the paper's, with a small figure),
the claim counts and a table of contents; the sections follow (:data:`SECTIONS`), settings and design
quantities last.
"""

from __future__ import annotations

import math
from pathlib import Path

from ...model.cases import DEFAULT_CASE
from ...experiments.reproduce.claims import MOSTLY, NOT_TESTABLE, SIMILAR_RATIO, SIMILAR_RMS, SIMILAR_RMS_RATIO, TREND_RHO
from ...experiments.reproduce.config import CONTROLLER_LABELS as LBL
from ...experiments.reproduce.config import CONTROLLERS
from ...experiments.reproduce.stated_arm import STATED_CASE, growth_summary_rows
from ..document import Document

__all__ = ["write_report", "headline_rows", "SECTIONS"]



def _ran(summary) -> tuple:
    """The controllers the reproduction ran (the paper's three unless ``controllers=`` chose others)."""
    return tuple(summary["settings"].get("controllers", CONTROLLERS))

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
    for c in _ran(summary):
        rc = [r for r in runs if r["controller"] == c]
        d = [r for r in rc if r["status"] == "diverged"]
        if d:
            parts.append(f"{LBL[c]}: {len(d)} of {len(rc)} runs diverged (t = {min(r['diverged_at'] for r in d):.3g} to "
                         f"{max(r['diverged_at'] for r in d):.3g} s)")
    text = base
    if parts:
        text += " Diverged runs have no value and are marked x at the bottom of the axes: **" + "; ".join(parts) + "**."
    return text + " Data: " + ", ".join(f"`{f}`" for f in summary["figures"][fig]["data"]) + "."


SECTIONS = {
    "time": "1. Time responses (Figs. 4-7)",
    "speed": "2. Performance versus maneuver speed (Figs. 8-10)",
    "payload": "3. Payload (Fig. 11)",
    "animation": "4. Animation",
    "claims": "5. The paper's claims and our verdicts",
    "torque": "6. Drive torques",
    "stated": "7. The paper's stated arm (liu2018)",
    "diverged": "8. Diverged runs",
    "why": "9. Why our results differ from the paper's",
    "settings": "10. Settings used",
    "design": "11. Design quantities",
}
#: short labels of the table of contents
TOC_LABELS = {"time": "Figs. 4-7", "speed": "Figs. 8-10", "payload": "Fig. 11", "animation": "animation",
              "claims": "claims and verdicts", "torque": "drive torques", "stated": "the paper's stated arm (liu2018)",
              "diverged": "diverged runs", "why": "why we differ", "settings": "settings", "design": "design quantities"}


def _headline_cell(v, paper_v, status, digits=2, printed=True):
    """``"ours (paper's)"``; ``"ours (—)"`` where the paper prints no value, ``"ours"`` for a quantity it never
    prints (``printed=False``)."""
    if status != "ok":
        return "diverged"
    ours = _dec(v) if digits == 2 else _num(v, 3)
    if not printed:
        return ours
    return f"{ours} ({'—' if paper_v is None else _dec(paper_v)})"


def headline_rows(summary) -> list[list[str]]:
    """Rows of the headline table: omega, controller, overshoot / settling time (ours, the paper's in brackets)
    and RMS error of theta_1, theta_2, initial payload (from ``summary["tables"]["performance"]``)."""
    perf = summary["tables"]["performance"]
    rows = []
    for speed in (summary["settings"]["slow_speed"], summary["settings"]["fast_speed"]):
        for c in _ran(summary):
            r = {p["joint"]: p for p in perf if p["speed"] == speed and p["controller"] == c}
            if not r:
                continue
            st = r[1]["status"]
            ts = []
            for j in (1, 2):
                v = r[j]["settling_time"]
                if st == "ok" and v is None:
                    ts.append("not settled" + (f" ({_dec(r[j]['settling_time_paper'])})"
                                               if r[j]["settling_time_paper"] is not None else ""))
                else:
                    ts.append(_headline_cell(v, r[j]["settling_time_paper"], st))
            rows.append([f"{speed:g}", LBL[c],
                         _headline_cell(r[1]["overshoot"], r[1]["overshoot_paper"], st),
                         _headline_cell(r[2]["overshoot"], r[2]["overshoot_paper"], st), *ts,
                         _headline_cell(r[1]["rms_error"], None, st, 3, printed=False),
                         _headline_cell(r[2]["rms_error"], None, st, 3, printed=False)])
    return rows


def _verdict_counts_text(summary) -> str:
    vc = summary["counts"]["verdicts"]
    n = len(summary["claims"])
    parts = [f"{vc.get('holds', 0)} hold", f"{vc.get('does not hold', 0)} do not hold",
             f"{vc.get(NOT_TESTABLE, 0)} not testable (the runs they rest on diverged)"]
    if vc.get("not evaluated"):
        parts.append(f"{vc['not evaluated']} not evaluated")
    return f"**The paper's {n} claims: " + ", ".join(parts) + "**"


def _torque_text(summary) -> str:
    tq = summary.get("torque") or {}
    if tq.get("limits") is None:
        return "no drive torque limits are stated for this arm"
    if tq["exceeding"]:
        runs = sorted({e["run_id"] for e in tq["exceeding"]})
        return f"**{len(runs)} runs exceed the drive torque limits** ({', '.join(f'{v:g}' for v in tq['limits'])} N m)"
    return f"every finished run stays within the drive torque limits ({', '.join(f'{v:g}' for v in tq['limits'])} N m)"


def _top(doc, summary):
    """The first screen: what was run, the headline comparison (table and figure), the claim counts, contents."""
    s = summary["settings"]
    counts = summary["counts"]
    case = summary["case"]["name"]
    speeds = s["speed_grid"]
    if case == STATED_CASE:
        arm_text = (f"the arm **{case}** (flexarm's substitute for the paper's lost Table 1, matching its two stated "
                    f"numbers; the paper's design fails on it, section 7)")
    elif case == DEFAULT_CASE:
        arm_text = (f"the arm **{case}** (flexarm's default arm: the paper's geometry and masses with stiffer links "
                    f"and geared joint drives, on which the paper's design can work; the paper's stated arm, "
                    f"liu2018, is in section 7)")
    else:
        arm_text = f"the arm **{case}**"
    per = [f"{LBL[c]} {counts['diverged_by_controller'].get(c, 0)}" for c in _ran(summary)]
    ran = _ran(summary)
    what = ("the three controllers of Liu, Liu & Meng (2018) — PD, ADRC-PD, ADRC-NPD with the section 4.1 "
            "settings —" if ran == CONTROLLERS else "the controllers " + ", ".join(LBL[c] for c in ran))
    doc.p(f"**What was run:** {what} on {arm_text}; the maneuver to ({s['final'][0]:.3g}, {s['final'][1]:.3g}) rad at "
          f"omega = {min(speeds):g}..{max(speeds):g} rad/s ({len(speeds)} speeds) with payload increases "
          f"{min(s['payload_levels']):g}..{max(s['payload_levels']):g} kg: **{counts['runs']} closed-loop runs of "
          f"{s['duration']:g} s, {counts['diverged']} diverged**"
          + (f" ({', '.join(per)})" if counts["diverged"] else "") + ".", cls="lead", id="what-was-run")
    left = Document("")
    left.table(["omega [rad/s]", "controller", "overshoot θ1 [%]", "overshoot θ2 [%]", "settling θ1 [s]",
                "settling θ2 [s]", "RMS error θ1 [rad]", "RMS error θ2 [rad]"], headline_rows(summary),
               caption="Headline: ours, the paper's in brackets (— : not printed), initial payload", id="headline")
    left.p(f"Settling: {s['band']:.0%} band; RMS error: the paper's 'MSE' of Eq. (16), not printed by the paper. "
           f"Full table: section 1; every run: runs.csv.")
    right = Document("")
    right.img("headline.png", "joint angles at omega = 2 and 50 rad/s",
              f"θ1, θ2 at omega = {s['slow_speed']:g} and {s['fast_speed']:g} rad/s (Figs. 4, 6).",
              id="headline-figure")
    doc.columns(left, right, id="headline-block")
    doc.p(_verdict_counts_text(summary) + " (section 5; criteria fixed before the runs). Drive torques: "
          + _torque_text(summary) + " (section 6).", cls="counts", id="claim-counts")
    doc.toc([(SECTIONS[k], TOC_LABELS[k]) for k in SECTIONS]
            + ([("12. Robustness studies (`--extended`)", "robustness")] if summary.get("extended") else [])
            + [(_files_heading(summary), "files")])


def _files_heading(summary) -> str:
    ext = summary.get("extended")
    return (f"{13 + bool(ext.get('tuning'))}. Files" if ext else "12. Files")


def _claims_section(doc, summary):
    doc.h(1, SECTIONS["claims"])
    doc.p(f"Each claim of the abstract, sections 4.2-4.4 and the conclusions, with the numeric criterion fixed before "
          f"the runs (thresholds: 'similar' vibration max/min <= {SIMILAR_RATIO:g}; 'similar' responses RMS change <= "
          f"{SIMILAR_RMS:.0%}; 'similar' RMS errors ratio <= {SIMILAR_RMS_RATIO}; trends Spearman |rho| >= "
          f"{TREND_RHO:g}; 'generally' at >= {MOSTLY:.0%} of the speeds; a not-settled response counts as a settling "
          f"time longer than the record). Verdicts: **holds**, **does not hold**, **{NOT_TESTABLE}** (a run the "
          f"criterion compares diverged, so there is no number to compare). Under each claim, one line names the "
          f"evidence; claims.csv has it in full, with every run used.")
    rows = []
    for c in summary["claims"]:
        rows.append([c["id"], c["claim"] + f" ({c['source']})", c["criterion"], c["verdict"], c["figure"]])
        rows.append(["Evidence: " + c["evidence_line"]])
    doc.table(["id", "claim (source)", "criterion", "verdict", "figure"], rows,
              caption="Claims (data: claims.csv)", verdict_column=3, id="claims", one_line_column="span")


def _torque_section(doc, summary):
    doc.h(1, SECTIONS["torque"])
    tq = summary["torque"]
    case = summary["case"]["name"]
    peak = tq["peak"]
    if tq["limits"] is None:
        doc.p(f"flexarm.cases.torque_limits({case!r}) states no peak torque for the joint drives of this arm, so no "
              f"run is checked against a limit. The largest peak |tau| of each controller over its "
              f"{tq['runs_checked']} finished runs is below; every run's peaks are in runs.csv (peak_torque_1, _2).")
    else:
        lim = ", ".join(f"joint {j + 1}: {v:g} N m" for j, v in enumerate(tq["limits"]))
        doc.p(f"Peak torque of the joint drives (flexarm.cases.torque_limits({case!r})): {lim}. Each finished run's "
              f"peak |tau| (the torque applied, both joints) is compared with them; "
              + (f"**{len({e['run_id'] for e in tq['exceeding']})} of {tq['runs_checked']} finished runs exceed them**:"
                 if tq["exceeding"] else f"all {tq['runs_checked']} finished runs stay within them."))
        if tq["exceeding"]:
            doc.table(["run", "controller", "omega [rad/s]", "payload increase [kg]", "joint", "peak |tau| [N m]",
                       "limit [N m]", "peak / limit"],
                      [[e["run_id"], LBL[e["controller"]], f"{e['speed']:.3g}", f"{e['payload']:g}", e["joint"],
                        f"{e['peak_torque']:.4g}", f"{e['limit']:g}", f"{e['peak_torque'] / e['limit']:.2f}"]
                       for e in tq["exceeding"]], caption="Runs whose peak torque exceeds the drive limit",
                      id="torque-exceeding")
    doc.table(["controller", "largest peak |tau_1| [N m]", "largest peak |tau_2| [N m]"],
              [[LBL[c], *[f"{v:.4g}" for v in peak[c]]] for c in _ran(summary) if c in peak],
              caption="Largest peak torque over the finished runs")
    if tq["runs_diverged"]:
        doc.p(f"{len(tq['runs_diverged'])} diverged runs have no peak torque (their torque grows without bound).")


def _stated_section(doc, summary):
    st = summary["stated_arm"]
    doc.h(1, SECTIONS["stated"])
    pert = st["perturbation"]
    s = summary["settings"]
    doc.p(f"liu2018 is flexarm's substitute for the paper's lost Table 1 (docs/model.md): it reproduces the two "
          f"numbers the paper states for its arm, mu = {pert['mu_s']:.4g} s (paper 0.0167 s) and smallest natural "
          f"frequency {pert['omega_min_rad_s']:.4g} rad/s (paper 59.81 rad/s). With the paper's settings"
          + (" (and this report's overrides)" if summary["controller_overrides"] else "")
          + " its three closed loops are unstable. "
          + ("This report's case study runs on it (sections 1-6)." if st["is_main_case"] else
             "This section shows the linear analysis, the growing mode and one short run per controller; "
             "`flexarm reproduce --case liu2018` redoes the whole case study on it."))
    lin = st.get("linear_stability") or {"rows": []}
    if lin["rows"]:
        doc.table(["controller", "configuration", "loop", "least stable eigenvalue [1/s]", "its frequency [rad/s]",
                   "linearly stable"],
                  [[LBL[r["controller"]], r["configuration"], r["loop"], f"{r['eig_real']:+.4g} ± {r['eig_imag']:.4g}j",
                    f"{r['eig_frequency']:.4g}", "yes" if r["stable"] else "**no**"] for r in lin["rows"]],
                  caption="liu2018: linearised closed loops at rest (flexarm.analysis.linearization.linearize_closed_loop)",
                  id="stated-linear")
    if lin.get("error"):
        doc.p(f"Linear stability analysis: {lin['error']}.")
    doc.p("**Mechanism.** " + " ".join(st["sentences"]), id="stated-mechanism")
    doc.table(["controller", "predicted growth rate sigma [1/s]", "mode frequency [rad/s]",
               "growth rate fitted to the simulation [1/s]", "growth run diverged at [s]"],
              growth_summary_rows(st["growth"]),
              caption="The growing mode: the nonlinear loop at rest at the target configuration, started from a "
                      f"{next(iter(st['growth'].values()))['seed']:g} m deflection of every mode; its envelope grows "
                      "at the rate the linearised sampled loop predicts", id="stated-growth")
    runs = st["runs"]
    doc.p(f"The paper's maneuver at omega = {s['slow_speed']:g} rad/s on liu2018: "
          + "; ".join(f"{LBL[c]} " + (f"diverged at t = {r['diverged_at']:.3g} s" if r["status"] == "diverged"
                                      else "finished") for c, r in runs.items() if r)
          + ". Data: " + ", ".join(f"`{r['file']}`" for r in runs.values() if r and r.get("file")) + ".")
    doc.img(st["figure"], "liu2018: the growing mode and the maneuver up to the divergence",
            "The paper's stated arm with the paper's settings. Top: the largest tip deflection of each loop at rest "
            "(log scale) against the linear prediction seed x exp(sigma t), grey the fit window. Bottom: the "
            f"omega = {s['slow_speed']:g} rad/s maneuver, joint angles (dashed: desired) up to the divergence "
            "(dotted line).", id="stated-figure")


def write_report(out: Path, summary: dict, settings) -> None:
    case = summary["case"]["name"]
    doc = Document(f"Liu, Liu & Meng (2018), section 4, redone on {case} — flexarm {summary['flexarm_version']}")
    s = summary["settings"]
    counts = summary["counts"]
    ls = summary["design"].get("linear_stability") or {"rows": [], "error": "not computed"}

    # ------------------------------------------------------------------ first screen
    _top(doc, summary)
    if counts["diverged"]:
        doc.p("Closed loops diverged. A diverged run is recorded with its time and message, drawn up to the "
              "divergence, marked in every figure and table, and its metrics are NaN (`null` in summary.json); a claim "
              f"that needs such a run is judged \"{NOT_TESTABLE}\". Nothing was tuned toward the paper's "
              "numbers: the controllers use the settings of section 4.1 (overrides in section 10, if any).", "note")
    cmd = summary.get("command") or "flexarm.reproduce(...)"
    doc.p(f"Generated {summary['generated']} by `{cmd}` in {summary['timings']['total_s']:.0f} s with "
          f"{summary['workers']} worker process(es) ({'quick' if s['quick'] else 'full'} experiment set; numba cache "
          f"{summary.get('numba_cache', 'unknown')}). Liu, Liu & Meng, *Active Disturbance Rejection Control for a "
          f"Multiple-Flexible-Link Manipulator*, J. Harbin Inst. Technol. 25(1):18-28, 2018.")

    # ------------------------------------------------------------------ time responses
    doc.h(1, SECTIONS["time"])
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
              caption="Overshoot and settling time, initial payload: the tables of sections 4.2-4.3 (data: table_performance.csv)")
    for fig, base in (
        ("fig04", f"Fig. 4 — omega = {s['slow_speed']:g} rad/s, initial payload: (a) theta_1 and (b) theta_2 with the "
                  f"desired trajectory, tip deflection of (c) link 1 and (d) link 2."),
        ("fig05", f"Fig. 5 — as Fig. 4 with the payload increase {s['payload_increase']:g} kg."),
        ("fig06", f"Fig. 6 — omega = {s['fast_speed']:g} rad/s, initial payload."),
        ("fig07", f"Fig. 7 — omega = {s['fast_speed']:g} rad/s with the payload increase {s['payload_increase']:g} kg."),
    ):
        doc.img(f"{fig}.png", summary["figures"][fig]["title"], _figure_caption(summary, fig, base))

    doc.h(1, SECTIONS["speed"])
    doc.img("fig08.png", summary["figures"]["fig08"]["title"], _sweep_caption(
        summary, "fig08", f"Fig. 8 — settling time (a, b) and overshoot (c, d) of theta_1 and theta_2 versus omega, "
                          f"initial payload; hollow squares: the paper's values at omega = {s['slow_speed']:g} and "
                          f"{s['fast_speed']:g} rad/s."))
    doc.img("fig09.png", summary["figures"]["fig09"]["title"], _sweep_caption(
        summary, "fig09", "Fig. 9 — RMS error (Eq. 16) of theta_1 (a) and theta_2 (b) versus omega, initial payload."))
    doc.img("fig10.png", summary["figures"]["fig10"]["title"], _figure_caption(
        summary, "fig10", f"Fig. 10 — tracking error theta_d1 - theta_1 at omega = {s['error_speed']:g} rad/s: "
                          f"(a) the whole record, (b) the initial stage."))
    doc.h(1, SECTIONS["payload"])
    doc.img("fig11.png", summary["figures"]["fig11"]["title"], _sweep_caption(
        summary, "fig11", "Fig. 11 — RMS error of theta_1 (top) and theta_2 (bottom) versus omega, one line per payload "
                          "increase, one column per controller."))

    doc.h(1, SECTIONS["animation"])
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


    _claims_section(doc, summary)
    _torque_section(doc, summary)
    _stated_section(doc, summary)

    # ------------------------------------------------------------------ divergence
    doc.h(1, SECTIONS["diverged"])
    fig_runs = [r for r in summary["runs"] if r["file"]]
    div_rows = [[LBL[r["controller"]], f"{r['speed']:g}", f"{r['payload']:g}", _status_text(r), r["message"] or "",
                 ", ".join(r["figures"])] for r in fig_runs if r["status"] == "diverged"]
    if div_rows:
        doc.table(["controller", "omega [rad/s]", "payload increase [kg]", "status", "message", "figures"], div_rows,
                  caption="Figure runs that diverged (every run: runs.csv and summary.json)")
    else:
        doc.p("No figure run diverged.")
    sweep_rows = []
    for c in _ran(summary):
        for label, fig in (("speed sweep (Figs. 8-9)", "fig08"), ("payload sweep (Fig. 11)", "fig11")):
            rc = [r for r in summary["runs"] if r["controller"] == c and fig in r["figures"]]
            d = [r for r in rc if r["status"] == "diverged"]
            sweep_rows.append([LBL[c], label, f"{len(d)} of {len(rc)}",
                               f"{min(r['diverged_at'] for r in d):.3g} .. {max(r['diverged_at'] for r in d):.3g}" if d
                               else "—"])
    doc.table(["controller", "experiment", "diverged", "divergence times [s]"], sweep_rows, caption="Sweeps")


    # ------------------------------------------------------------------ why we differ
    doc.h(1, SECTIONS["why"])
    sep = summary["design"]["separation"]
    if summary["case"]["name"] == "liu2018":
        first = ("**The physical parameters are not the paper's.** Table 1 was lost from the published text; the "
                 "substitute reproduces mu and the smallest free natural frequency, nothing else. Everything downstream "
                 "of the arm — the fast gain K_f (section 11), the decoupling law, the slow manifold, the PD "
                 "baseline's torque gains — differs from the paper's, and so do the closed loops.")
    else:
        first = (f"**The arm is '{summary['case']['name']}'**, not flexarm's liu2018 substitute; the paper's Table 1 "
                 f"is lost, so any arm is a reconstruction. The design quantities in section 11 show how close it comes.")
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
        for c in _ran(summary):
            rc = [r for r in unstable if r["controller"] == c]
            if rc:
                w = max(rc, key=lambda r: r["spectral_abscissa"])
                parts.append(f"{LBL[c]} up to {w['spectral_abscissa']:+.3g} 1/s at {w['eig_frequency']:.3g} rad/s "
                             f"({w['loop']}, {w['configuration']})")
        items.append("**Linear stability.** The linearised closed loops at rest have eigenvalues in the right half "
                     "plane: " + "; ".join(parts) + ". An unstable equilibrium cannot be tracked to, whatever the "
                     "maneuver; the divergences recorded here are the simulation's side of it (docs/control.md).")
    elif ls["rows"]:
        items.append("**Linear stability.** Every linearised closed loop at rest is stable (section 11).")
    items += [
        "**Nothing was tuned.** Every number here comes from the settings stated in section 10; a different "
        "reconstruction of Table 1 or other controller settings can be evaluated by rerunning with `--case` / `--set` "
        "(or flexarm.reproduce's case and controller_overrides).",
    ]
    doc.ul(items)


    # ------------------------------------------------------------------ settings
    doc.h(1, SECTIONS["settings"])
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
    shown = [c for c in _ran(summary) if c in ctrl]
    keys = list(dict.fromkeys(k for c in shown for k in ctrl[c] if k not in ("name", "K_f")))
    doc.table(["parameter"] + [LBL[c] for c in shown],
              [[k] + [_value(ctrl[c].get(k, "")) for c in shown] for k in keys],
              caption="Controller settings (flexarm.controllers.from_paper; K_f in section 11)")
    ov = summary["controller_overrides"]
    doc.p("Controller overrides: " + ("; ".join(f"{LBL[c]}: {v}" for c, v in ov.items()) if ov else
                                      "none (the paper's section 4.1 settings)."))
    doc.p("Rerun with other settings: `flexarm reproduce --set eso_omega0=30 --set adrc-npd.kp=[4,4]` or "
          "`flexarm.reproduce(out_dir, controller_overrides={...}, case=..., settings=...)`.")


    # ------------------------------------------------------------------ design
    doc.h(1, SECTIONS["design"])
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


    # ------------------------------------------------------------------ robustness (--extended)
    ext = summary.get("extended")
    if ext:
        from .extended_writer import write_sections

        write_sections(doc, ext, 12, summary)
        if ext.get("tuning"):
            from .tuning_section import write_section as write_tuning_section

            write_tuning_section(doc, ext["tuning"], 13)

    # ------------------------------------------------------------------ files
    doc.h(1, _files_heading(summary))
    files = [["report.html, report.md", "this report"], ["summary.json", "every number of the report (NaN as null)"],
             ["fig04.png ... fig11.png", "the figures"], ["animation.gif", "the omega = 50 rad/s animation"],
             ["headline.png", "the first screen's figure (theta_1, theta_2 at omega = 2 and 50 rad/s)"],
             ["stated_arm.png, stated_arm/runs/*.nc", "the paper's stated arm (liu2018): growing mode and maneuver runs"],
             ["runs/*.nc", "full-rate time series of the figure runs (flexarm.load_result; partial up to the "
                           "divergence for diverged runs)"],
             ["sweep_speed.csv", "metrics of the speed sweep (Figs. 8, 9)"],
             ["sweep_payload.csv", "metrics of the payload sweep (Fig. 11)"],
             ["runs.csv", "every run: status, divergence time and message, metrics"],
             ["table_performance.csv", "overshoot / settling time table, ours and the paper's"],
             ["table_design.csv, table_kf.csv", "design quantities and K_f"], ["claims.csv", "claims, verdicts, the full evidence and every run used"]]
    if ext:
        from .extended_writer import EXTENDED_FILES

        files += EXTENDED_FILES
        if ext.get("tuning"):
            files.append([", ".join(ext["tuning"]["files"]), "tuned and payload-aware designs: figure, the paper's "
                                                              "maneuvers, the Monte Carlo draws"])
    doc.table(["file", "content"], files)
    doc.p("Timings [s]: " + ", ".join(f"{k.removesuffix('_s')} {v:.1f}" for k, v in summary["timings"].items()) + ".")

    Path(out, "report.md").write_text(doc.markdown())
    Path(out, "report.html").write_text(doc.html())
