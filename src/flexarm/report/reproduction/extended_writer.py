"""[report] The robustness sections of report.md / report.html (``flexarm reproduce --extended``).

:func:`write_sections` writes the common part (the arm, why not liu2018, the common setup, the nominal runs)
and then, in the order of ``summary["extended"]["studies"]``, the section of every study that has a writer in
:data:`STUDY_SECTIONS`: ``section(doc, ext, number)`` with ``number`` the section's number ("12.1"), the study's
data in ``ext["studies"][key]`` (:mod:`flexarm.experiments.reproduce.extended`) and its figure
``ext_<key>.png`` (:data:`flexarm.report.reproduction.extended_figures.STUDY_FIGURES`).
"""

from __future__ import annotations

import math

from ...experiments.reproduce.config import CONTROLLER_LABELS as LBL
from ...experiments.reproduce.config import CONTROLLERS

__all__ = ["write_sections", "EXTENDED_FILES", "STUDY_SECTIONS"]

EXTENDED_FILES = [
    ["ext_sensors.png, ext_torque.png, ext_modes.png, ext_montecarlo.png", "figures of the robustness studies"],
    ["ext_sensors.csv, ext_torque.csv, ext_modes.csv", "one row per run of robustness studies 1-3 (per joint)"],
    ["ext_montecarlo.csv", "one row per Monte Carlo draw and controller: the drawn EI, rho scales and payload, "
                           "status, metrics"],
    ["ext_settle_fraction.csv", "fraction of the draws settled by time t, per controller"],
    ["ext_series.npz", "decimated time series of the runs drawn as time responses (numpy.load)"],
]


def _n(v, digits=3):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    if isinstance(v, float) and math.isinf(v):
        return "not settled"
    return f"{v:.{digits}g}"


def _pair(values, digits=3, settling=False):
    out = []
    for v in values:
        if settling and (v is None or (isinstance(v, float) and not math.isfinite(v))):
            out.append("not settled")
        else:
            out.append(_n(v, digits))
    return " / ".join(out)


def _status(r):
    return "ok" if r["status"] == "ok" else f"diverged at t = {r['diverged_at']:.3g} s"


def _metric_cells(r):
    if r["status"] != "ok":
        return ["—"] * 5
    return [_pair(r["overshoot"]), _pair(r["settling_time"], settling=True), _pair(r["rms_error"]),
            _pair(r["residual_vibration"]), _pair(r["peak_torque"])]


METRIC_HEADERS = ["overshoot [%] j1 / j2", "settling time [s] j1 / j2", "RMS error [rad] j1 / j2",
                  "residual vibration [m] l1 / l2", "peak torque [N m] j1 / j2"]


def _sensor_condition(r, dt):
    """The 'condition' cell of a study-1 row."""
    k = r["kind"]
    if k == "noise":
        return f"noise {r['level']:g} rad" if r["level"] else "ideal sensors"
    if k == "encoder":
        return f"encoder {r['level']} counts"
    if k == "delay":
        return f"delay {r['level']} sample(s)"
    return (f"control period {r['level'] * dt * 1e3:g} ms (every {r['level']} step(s))"
            + _linear_note(r.get("linear")))


def _linear_note(L):
    """'; linearised loop +5.93 1/s (unstable)' for a control-period row."""
    if not L:
        return ""
    return f"; linearised loop {L['spectral_abscissa']:+.3g} 1/s" + ("" if L["stable"] else " (unstable)")


def _verdict(doc, sentences):
    doc.p("**Verdict.** " + " ".join(sentences))


def write_sections(doc, ext: dict, number: int, base_summary: dict | None = None) -> None:
    """Append section ``number`` (the common setup, then one subsection per study) to the Document ``doc``."""
    s = ext["settings"]
    case = ext["case"]
    facts = case["facts"]
    st = ext["studies"]
    doc.h(1, f"{number}. Robustness studies (`--extended`)")
    doc.p(f"Four studies of the three controllers (issue 6): sensor imperfections, torque limits, unmodelled modes "
          f"and a Monte Carlo over the arm's parameters, on the arm **{case['name']}** ({case['origin']}). Each states "
          f"its setup, a table, a figure and a verdict computed from the numbers. {ext['counts']['runs']} closed-loop "
          f"runs ({ext['counts']['montecarlo_runs']} of them Monte Carlo), {ext['counts']['diverged']} diverged, in "
          f"{ext['timings']['total_s']:.0f} s.")
    # why not liu2018
    liu = ext.get("liu2018_record") or []
    why = ("**Why not liu2018.** On flexarm's liu2018 substitute for the paper's lost Table 1 every closed loop with "
           "the paper's settings diverges (the loops are linearly unstable: docs/control.md, "
           "docs/table1_reconstruction.md)")
    if base_summary is not None and base_summary.get("case", {}).get("name") == "liu2018":
        c = base_summary["counts"]
        why += f"; in sections 1-9 of this report {c['diverged']} of {c['runs']} runs diverged"
    if liu:
        d = [r for r in liu if r["status"] != "ok"]
        why += (f"; of the {len(liu)} liu2018 runs of the studies below (one row of each study, for the record) "
                f"{len(d)} diverged" + (f", at t = {min(r['diverged_at'] for r in d):.3g} to "
                                        f"{max(r['diverged_at'] for r in d):.3g} s" if d else ""))
    why += (". Robustness studies there would compare divergence times only, so the studies use an arm on which the "
            "three nominal loops are stable.")
    doc.p(why)
    arm = case["parameters"]
    doc.table(["link", "length l [m]", "density rho [kg/m]", "rigidity EI [N m^2]", "tip mass [kg]",
               "tip inertia [kg m^2]", "hub inertia [kg m^2]"],
              [[i + 1, k["length"], k["density"], k["rigidity"], k["tip_mass"], k["tip_inertia"],
                arm["arm"]["hub_inertia"][i]] for i, k in enumerate(arm["link"])],
              caption=f"Arm '{case['name']}' of the robustness studies: design model with {arm['arm']['modes']} "
                      f"assumed mode(s) per link, damping ratio {arm['arm']['damping_ratio']}, mode boundary "
                      f"'{arm['arm']['mode_boundary']}'")
    mf = "; ".join(f"link {i + 1}: " + ", ".join(f"{w:.4g}" for w in f) for i, f in enumerate(facts["mode_frequencies"]))
    nom = ", ".join(f"{LBL[c]} {facts['nominal'][c]['spectral_abscissa']:+.3g} 1/s" for c in CONTROLLERS)
    items = [f"Clamped-mass mode frequencies {mf} rad/s; natural frequencies at theta = 0 with the joints locked "
             + ", ".join(f"{w:.4g}" for w in facts["locked_frequencies"]) + " rad/s, joints free "
             + ", ".join(f"{w:.4g}" for w in facts["free_frequencies"]) + f" rad/s; the ESO bandwidth is "
             f"{facts['eso_omega0']:g} rad/s and the slow-loop bandwidth 6.2 rad/s, so the time scales are separated.",
             f"Linearised sampled loops at rest (theta = 0), least stable eigenvalue's real part: {nom} "
             f"({'all stable' if all(facts['nominal'][c]['stable'] for c in CONTROLLERS) else 'NOT all stable'})."]
    two = facts.get("two_mode_design")
    if two:
        items.append("Why one mode per link in the design model: with two modes per link (the same arm, "
                     "`fallback_arm(modes=2)`), the paper's fast LQR destabilises the second modes of the nominal "
                     "loop — least stable eigenvalue " + ", ".join(
                         f"{LBL[c]} {two[c]['spectral_abscissa']:+.3g} 1/s at {two[c]['frequency']:.4g} rad/s"
                         for c in CONTROLLERS) + " — so the second and third modes appear only in the plant of study 3.")
    doc.ul(items)
    doc.p("**Common setup.** " + (
        f"Maneuver of section 4.1, a = ({s['final'][0]:.4f}, {s['final'][1]:.4f}) rad at omega = {s['speed']:g} rad/s "
        f"(the desired motion ends at {math.pi / s['speed']:.3g} s); {s['duration']:g} s per run at dt = control "
        f"period = {s['dt'] * 1e3:g} ms (RK4; longer control periods only in the control-period rows of study 1); settling band {s['band']:.0%} of the amplitude; controllers "
        f"`flexarm.controllers.from_paper(name, design_arm)` with the paper's settings (section 10), designed on the "
        f"nominal arm — the plant's changes are never seen by the controller. A run diverged when flexarm.simulate "
        f"raises SimulationDiverged or a tip deflection exceeds {s['deflection_limit']:g} x its link length; its "
        f"metrics are empty ('—') and it is counted, never dropped. 'Worst joint' = the larger of the two joints' "
        f"values (a settling time only when both joints settle). Metrics as in section 10; peak torque is of the "
        f"applied torque."))
    doc.table(["controller", *METRIC_HEADERS],
              [[LBL[c], *_metric_cells({"status": "ok", **{k: [m[k] for m in ext["nominal"][c]["metrics"]]
                                                           for k in ("overshoot", "settling_time", "rms_error",
                                                                     "residual_vibration", "peak_torque")}})]
               for c in CONTROLLERS], caption="Nominal runs (ideal sensors and actuators, design plant): the reference "
                                              "of every study")
    keys = [k for k in st if k in STUDY_SECTIONS]  # the studies written, in the order of the summary
    glance = []
    for k, key in enumerate(keys):
        glance += [f"Study {k + 1}: {v}" for v in st[key]["verdict"] if "ADRC loses" in v or "Where ADRC loses" in v]
    if glance:
        doc.p("**Where ADRC loses, at a glance** (details in each study):")
        doc.ul(glance)

    for k, key in enumerate(keys):
        STUDY_SECTIONS[key](doc, ext, f"{number}.{k + 1}")
    if liu:
        doc.h(2, f"{number}.{len(keys) + 1} liu2018, for the record")
        rows = []
        for r in liu:
            p = r["plant"]
            sens = r["sensors"]
            cond = {"nominal": "nominal", "noise": f"angle noise {sens['angle_noise']:g} rad" if sens else "noise",
                    "modes": f"plant {p['modes']} modes per link",
                    "mc": f"Monte Carlo draw 0 (EI x {p['ei_scale']:.3g}, rho x {p['rho_scale']:.3g}, +{p['payload']:.3g} kg)"
                    }[r["study"]]
            rows.append([cond, LBL[r["controller"]], _status(r)])
        doc.table(["condition", "controller", "run"], rows,
                  caption="One row of studies 1, 3 and 4 on liu2018 (study 2 needs an unlimited run's peak torque, "
                          "which a diverging run does not have)")


def sensors_section(doc, ext: dict, number: str) -> None:
    """Study 1: sensor noise, encoder quantisation, measurement delay, control period."""
    s = ext["settings"]
    st = ext["studies"]
    periods = s.get("control_periods") or [1]
    doc.h(2, f"{number} Sensor noise, encoder quantisation, measurement delay" + (" and control period"
                                                                                   if len(periods) > 1 else ""))
    levels = s["noise_levels"]
    r0 = st["sensors"]["rows"]
    nom1 = ext["nominal"]["adrc-npd"]["metrics"][0]["peak_deflection"]
    mid = levels[len(levels) // 2] if len(levels) > 1 else 0.0
    doc.p("**Setup.** Zero-mean white Gaussian noise on the joint angles with standard deviation "
          + ", ".join(f"{v:g}" for v in levels) + f" rad and, in the same runs, on the measured modal coordinates with "
          f"standard deviation {s['deflection_noise_ratio']:g} m per rad of angle noise (at {mid:g} rad: "
          f"{mid * s['deflection_noise_ratio']:.3g} m, {100 * mid * s['deflection_noise_ratio'] / nom1:.3g} % of "
          f"ADRC-NPD's nominal peak tip deflection of link 1, {nom1:.3g} m); the same noise sequence (seed "
          f"{s['noise_seed']}) scaled at every level. Encoder quantisation without noise: "
          + ", ".join(f"{c} counts/rev ({2 * math.pi / c:.3g} rad)" for c in s["encoder_counts"])
          + ". Measurement delay of " + ", ".join(str(d) for d in s["delays"]) + f" control samples "
          f"({s['dt'] * 1e3:g} ms each) on every measurement. flexarm.Sensors; joint rates (PD baseline) are "
          f"delayed but not noisy."
          + (" Control period (ideal sensors): the controller runs every k RK4 steps of "
             f"{s['dt'] * 1e3:g} ms, k = " + ", ".join(str(k) for k in periods) + " ("
             + ", ".join(f"{k * s['dt'] * 1e3:g}" for k in periods) + " ms; `flexarm.simulate(..., "
             "control_every=k)`), the torque held constant in between (zero-order hold); the ESO is discretised "
             "exactly at the control period and the TDs run at it; the RK4 step stays "
             f"{s['dt'] * 1e3:g} ms; k = 1 is the nominal run. For each controller the linearised sampled loop at "
             "rest (flexarm.analysis.linearization.linearize_closed_loop(..., sampled=True, control_every=k), the worse of "
             "theta = 0 and theta = a) is also computed for every k up to the longest period."
             if len(periods) > 1 else ""))
    rows = []
    for r in r0:
        rows.append([_sensor_condition(r, s["dt"]), LBL[r["controller"]], _status(r), *_metric_cells(r)])
    doc.table(["condition", "controller", "run", *METRIC_HEADERS], rows,
              caption="Study 1 — sensors (data: ext_sensors.csv)")
    doc.img("ext_sensors.png", ext["figures"]["ext_sensors"]["title"],
            "Study 1 — (a)-(e) the metrics versus the angle-noise level (lines) and with encoder quantisation "
            "(unjoined points right of the dotted line); joint 1 solid circles, joint 2 dashed squares; (f) RMS error "
            "(worst joint) versus the measurement delay, diverged runs as x with their divergence time"
            + ("; (g) settling time, (h) RMS error and (i) residual vibration versus the control period (ideal "
               "sensors), per joint, diverged runs as x with their divergence time" if len(periods) > 1 else "")
            + ". Data: `ext_sensors.csv`.")
    _verdict(doc, st["sensors"]["verdict"])


def torque_section(doc, ext: dict, number: str) -> None:
    """Study 2: torque limits and ESO wind-up."""
    s = ext["settings"]
    st = ext["studies"]
    doc.h(2, f"{number} Torque limits and ESO wind-up")
    tq = st["torque"]
    peaks = "; ".join(f"{LBL[c]} " + " / ".join(f"{v:.3g}" for v in tq["nominal_peak_torque"][c]) for c in CONTROLLERS)
    doc.p("**Setup.** Symmetric saturation |tau_i| <= f x (the controller's own unlimited peak torque of joint i), "
          "f = " + ", ".join(f"{f:g}" for f in s["torque_fractions"]) + f" (unlimited peak torques, joints 1 / 2 "
          f"[N m]: {peaks}); flexarm.Actuators(torque_limit=...). The ADRC controllers run twice: with the ESO fed "
          "the virtual control that was actually applied (`eso_input=\"applied\"`, flexarm's default: the torque "
          "difference mapped back through the decoupling law) and fed the commanded one (`eso_input=\"commanded\"`, "
          "the naive implementation, in which the observer attributes the missing torque to the disturbance and "
          "winds up). The PD baseline has no observer.")
    rows = []
    for r in tq["rows"]:
        lim = "unlimited" if r["fraction"] == 1.0 else f"{r['fraction']:g} x (" + " / ".join(
            f"{v:.3g}" for v in r["torque_limit"]) + " N m)"
        sat = "—" if r["fraction"] == 1.0 or r["status"] != "ok" else " / ".join(
            f"{100 * v:.0f} %" for v in r["saturation_fraction"])
        pde = "—" if r["controller"] == "pd" else _pair(r["peak_disturbance_estimate"])
        rows.append([lim, LBL[r["controller"]], r["eso_input"] if r["controller"] != "pd" else "—", _status(r),
                     *_metric_cells(r)[:4], sat, pde])
    doc.table(["torque limit", "controller", "ESO input", "run", *METRIC_HEADERS[:4], "time at the limit j1 / j2",
               "peak |ESO disturbance estimate| j1 / j2 [rad/s^2]"], rows,
              caption="Study 2 — torque limits (data: ext_torque.csv)")
    doc.img("ext_torque.png", ext["figures"]["ext_torque"]["title"],
            "Study 2 — (a) RMS error and (b) overshoot (worst joint) versus the torque limit; solid: ESO fed the "
            "applied control, dashed: the commanded one; (c) theta_1 and (d) the ESO's estimate of the total "
            "disturbance of joint 1 at the middle limit. Data: `ext_torque.csv`, `ext_series.npz`.")
    _verdict(doc, tq["verdict"])


def modes_section(doc, ext: dict, number: str) -> None:
    """Study 3: unmodelled modes (spillover)."""
    st = ext["studies"]
    doc.h(2, f"{number} Unmodelled modes (spillover)")
    md = st["modes"]
    m0 = md["design_modes"][0]
    plants = sorted({r["plant_modes"][0] for r in md["rows"]})
    doc.p(f"**Setup.** The controllers are designed on {m0} assumed mode(s) per link; the plant has "
          + ", ".join(str(p) for p in plants) + " modes per link (`arm.replace(modes=...)`, the same links). The "
          "controller measures the design model's modal coordinates, reconstructed from the plant's strain "
          "(flexarm.simulation.measurement_matrix), so the unmodelled modes enter its deflection feedback. Reported: "
          "the peak amplitude |q_ij| and peak strain energy 0.5 k_ij q_ij^2 of every plant mode (up to the divergence "
          "for a diverged run), the share of the unmodelled modes in it, and the least stable eigenvalue of the "
          "linearised sampled loop at rest (flexarm.analysis.linearization.linearize_closed_loop with the plant).")
    rows = []
    for r in md["rows"]:
        L = r["linear"]
        lin = "—" if not L else (f"{L['spectral_abscissa']:+.4g} 1/s at {L['frequency']:.4g} rad/s"
                                 + ("" if L["stable"] else " (unstable)"))
        hi = ", ".join(f"{lab} {r['mode_peak'][r['mode_labels'].index(lab)]:.3g}" for lab in r["higher_modes"]) or "—"
        share = "—" if not r["higher_modes"] else f"{100 * r['higher_energy_fraction']:.3g} %"
        rows.append([f"{r['plant_modes'][0]}" + (" (design)" if r["extra_modes"] == 0 else ""), LBL[r["controller"]],
                     _status(r), lin, hi, share, *_metric_cells(r)[:4]])
    doc.table(["plant modes per link", "controller", "run", "linearised loop: least stable eigenvalue",
               "peak |q| of the unmodelled modes [m]", "their share of the peak strain energy", *METRIC_HEADERS[:4]],
              rows, caption="Study 3 — unmodelled modes (data: ext_modes.csv)")
    doc.img("ext_modes.png", ext["figures"]["ext_modes"]["title"],
            "Study 3 — top: peak amplitude of every plant mode per controller, one bar per plant (hatched: up to "
            "the divergence); bottom: amplitude of the first unmodelled mode of each link (solid: link 1, dashed: "
            "link 2; grey: the tip deflection of link 1 with the design plant, for scale) on log-log axes — a "
            "straight rise would be the exponential growth of an unstable mode, x a divergence. Data: "
            "`ext_modes.csv`, `ext_series.npz`.")
    _verdict(doc, md["verdict"])


def montecarlo_section(doc, ext: dict, number: str) -> None:
    """Study 4: Monte Carlo over EI, rho and payload."""
    s = ext["settings"]
    st = ext["studies"]
    pr = ext["payload_range"]
    doc.h(2, f"{number} Monte Carlo over EI, rho and payload")
    mc = st["montecarlo"]
    agg = mc["aggregate"]
    doc.p(f"**Setup.** {s['draws']} draws (numpy.random.default_rng({s['seed']})), each with EI of every link x "
          f"U({s['ei_range'][0]:g}, {s['ei_range'][1]:g}), rho of every link x U({s['rho_range'][0]:g}, "
          f"{s['rho_range'][1]:g}) and a payload increase U({pr[0]:g}, {pr[1]:g}) kg added to every tip mass "
          f"(bound: {ext['payload_rule']}); the same draws for "
          f"the three controllers; only metrics are kept. A draw settles at the time after which both joints stay "
          f"within {s['band']:.0%}; diverged draws and draws not settled within the {s['duration']:g} s record count "
          f"as never settled in the settle fraction, and are counted (not shown) in the box plots.")
    rows = []
    for c in CONTROLLERS:
        a = agg[c]
        rows.append([LBL[c], a["runs"], a["diverged"], a["not_settled"],
                     f"{100 * a['settled_by']['fraction']:.1f} %", f"{100 * a['settled_in_record']:.1f} %",
                     " / ".join(_n(a["overshoot"][k]) for k in ("median", "p90", "max")),
                     " / ".join(_n(a["settling_time"][k]) for k in ("median", "p90", "max")),
                     " / ".join(_n(a["rms_error"][k]) for k in ("median", "p90", "max"))])
    doc.table(["controller", "draws", "diverged", "not settled", f"settled by {s['settle_time']:g} s",
               f"settled in {s['duration']:g} s", "overshoot [%] median / p90 / max",
               "settling time [s] median / p90 / max (settled runs)", "RMS error [rad] median / p90 / max"], rows,
              caption="Study 4 — Monte Carlo, worst joint (data: ext_montecarlo.csv, ext_settle_fraction.csv)")
    doc.img("ext_montecarlo.png", ext["figures"]["ext_montecarlo"]["title"],
            f"Study 4 — (a) overshoot, (b) settling time, (c) RMS error (worst joint) over the stable draws as box "
            f"plots (box: quartiles, whiskers: 5-95 %, points beyond), with the number of diverged (and not settled) "
            f"draws under each box; (d) the fraction of draws settled within {s['band']:.0%} by time t. Data: "
            f"`ext_montecarlo.csv`, `ext_settle_fraction.csv`.")
    _verdict(doc, mc["verdict"])


#: study key -> ``section(doc, ext, number)``, the report section of the study (a new study adds its writer)
STUDY_SECTIONS = {"sensors": sensors_section, "torque": torque_section, "modes": modes_section,
                  "montecarlo": montecarlo_section}
