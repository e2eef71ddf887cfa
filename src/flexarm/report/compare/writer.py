"""[report] ``report.md`` and ``report.html`` of ``flexarm compare`` from its summary (the same content in both).

Sections: what was run; the overall ranking; the ranking per condition (slow / fast maneuver, nominal / heaviest
payload; value of the worst joint, rank, winner in bold); the time responses; the metrics versus speed and
payload; the linear stability margins at the design configuration and the stability over theta_2; the computed
notes (drive limits, diverged and unsettled runs, controllers that could not be built); the controllers; the
definitions; the files.  A diverged run reads "diverged at t = T s" wherever its value would be.
"""

from __future__ import annotations

import math
from pathlib import Path

from ...experiments.compare.config import METRIC_LABELS, METRIC_UNITS, METRICS
from ...experiments.compare.ranking import TIE_DIGITS
from ..document import Document

__all__ = ["write_report", "cell"]


def _n(v, digits=4):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v:.{digits}g}"


def cell(row: dict, metric: str, winner: bool) -> str:
    """The text of one ranking cell: the worst joint's value (bold for a winner) and its rank, or why none."""
    v = row["values"][metric]
    rank = row["ranks"][metric]
    if row["status"] != "ok":  # a diverged run says when; another failure (or a missing run) says so
        return row["status"] if row.get("diverged_at") is None else f"diverged at t = {row['diverged_at']:.3g} s"
    if v is None or (isinstance(v, float) and math.isinf(v)):
        return f"not settled (#{rank})"
    text = f"{v:.{TIE_DIGITS}g}"
    return (f"**{text}**" if winner else text) + f" (#{rank})"


def _ranking_table(doc, cond, runs_by_id, caption):
    t = cond["table"]
    headers = ["controller"] + [f"{METRIC_LABELS[m]} [{METRIC_UNITS[m]}]" for m in METRICS] + ["mean rank"]
    body = []
    for r in t["rows"]:
        r = dict(r, diverged_at=(runs_by_id.get(r["run_id"]) or {}).get("diverged_at"))
        cells = [r["controller"]] + [cell(r, m, r["controller"] in t["winners"][m]) for m in METRICS]
        mr = f"{r['mean_rank']:.2f} (#{r['ranks']['mean_rank']})"
        cells.append(f"**{mr}**" if r["controller"] in t["winners"]["mean_rank"] else mr)
        body.append(cells)
    win = ["winner"] + [", ".join(t["winners"][m]) or "none (no finite value)" for m in METRICS] + \
          [", ".join(t["winners"]["mean_rank"])]
    body.append(win)
    doc.table(headers, body, caption=caption)


def _margins_table(doc, margins):
    headers = ["controller", "joint", "closed loop", "stable gain range", "gain margin [dB]", "phase margin [deg]",
               "gain crossover [rad/s]", "vector margin", "at [rad/s]"]
    body = []
    for c, m in margins.items():
        if m.get("error"):
            body.append([c, "—", "not computed", m["error"][:120], "", "", "", "", ""])
            continue
        stable = "stable" if m["closed_loop_stable"] else "UNSTABLE"
        stable += f" (max Re = {_n(m['spectral_abscissa'], 3)} 1/s)"
        for j in m["joints"]:
            gm = j.get("gain_margin_db")
            lo, hi = j.get("gain_margin_lower"), j.get("gain_margin_upper")
            rng = f"{_n(lo, 3)} to {'inf' if hi is None else _n(hi, 3)}"
            body.append([c, j["joint"], stable, rng, "inf" if gm is None else _n(gm, 3), _n(j.get("phase_margin_deg"), 3),
                         _n(j.get("gain_crossover_rad_s"), 3), _n(j.get("vector_margin"), 3),
                         _n(j.get("vector_margin_rad_s"), 3)])
    doc.table(headers, body, caption="Loop-at-a-time margins (loop broken at one actuator, the others closed) of the "
                                     "linearised sampled-data loop at the target configuration; stable gain range: the "
                                     "factors k on the loop gain that keep it stable; gain margin: the nearer end, "
                                     "negative dB when it is a gain reduction")


def _scan_table(doc, margins):
    th = []
    for m in margins.values():
        for p in m["scan"]:
            if p["theta2"] not in th:
                th.append(p["theta2"])
    if not th:
        return
    body = []
    for c, m in margins.items():
        by = {p["theta2"]: p for p in m["scan"]}
        cells = [c]
        for v in th:
            p = by.get(v)
            if p is None or p.get("error"):
                cells.append("not computed")
            else:
                cells.append(("" if p["stable"] else "UNSTABLE ") + _n(p["spectral_abscissa"], 3))
        body.append(cells)
    doc.table(["controller"] + [f"theta_2 = {math.degrees(v):.0f} deg" for v in th], body,
              caption="Least stable eigenvalue's real part (1/s) of the linearised sampled loop over theta_2 "
                      "(theta_1 = a_1); negative: stable")


def write_report(out, summary: dict, settings) -> None:
    """Write ``report.md`` and ``report.html`` into ``out`` from ``summary`` (the content of ``summary.json``)."""
    s = settings
    case = summary["case"]["name"]
    names = summary["controllers"]["compared"]
    runs_by_id = {r["case_id"]: r for r in summary["runs"]}
    doc = Document(f"Controller comparison on {case} — flexarm {summary['flexarm_version']}")
    c = summary["counts"]
    tm = summary["timings"]
    doc.p(f"{c['controllers']} controllers ({', '.join(names)}) on the arm **{case}**, rest-to-rest maneuver from 0 "
          f"to a = ({', '.join(f'{v:.4g}' for v in s.final)}) rad at speeds {', '.join(f'{w:g}' for w in s.speeds)} "
          f"rad/s and payload increases {', '.join(f'{p:g}' for p in s.payloads)} kg; {c['runs']} runs of "
          f"{s.duration:g} s at dt = {s.dt:g} s, {c['failed']} failed. Engine: {summary['sweeps'].get('responses', {}).get('engine', '?')}, "
          f"{summary['workers']} workers; numba cache {summary['numba_cache']}; computed in {tm['total_s']:.0f} s.",
          cls="lead", id="what-was-run")
    if summary.get("command"):
        doc.p(f"Command: `{summary['command']}`", cls="lead")
    ov = summary["overall"]
    order = sorted(names, key=lambda n: (ov["ranks"][n], n))
    doc.table(["rank", "controller", "mean rank over every metric and condition"],
              [[ov["ranks"][n], f"**{n}**" if n in ov["winners"] else n, f"{ov['mean_rank'][n]:.2f}"] for n in order],
              caption="Overall: the mean of every metric's rank over the ranking's conditions (lower is better)",
              id="overall")
    sections = ["1. Ranking per condition", "2. Time responses", "3. Metrics versus speed and payload",
                "4. Linear stability margins", "5. Notes", "6. Controllers", "7. Definitions and rules", "8. Files"]
    doc.toc([(t, t.split(". ", 1)[1]) for t in sections])

    doc.h(2, sections[0])
    doc.p(f"Each cell: the worst joint's value, its rank (#) among the controllers; the winner of each column in "
          f"bold and in the last row. Values equal to {TIE_DIGITS} significant digits tie. A diverged run ranks last "
          "in every column and says when it diverged; a run that did not settle in the record ranks after every "
          "settled one.")
    for cond in summary["ranking"]:
        _ranking_table(doc, cond, runs_by_id, f"omega = {cond['speed']:g} rad/s, payload +{cond['payload']:g} kg")

    doc.h(2, sections[1])
    figs = summary.get("figures", {})
    for name, f in figs.items():
        if f["kind"] == "responses" and f.get("file"):
            doc.img(f["file"], f["title"], f["title"] + ": joint angles with the reference (dashed), tip "
                    "deflections and joint torques; a diverged run is drawn up to its divergence (red cross).")
        elif f["kind"] == "responses":
            doc.p(f"The figure {name} could not be drawn.", cls="note")

    doc.h(2, sections[2])
    f = figs.get("metrics_speed.png")
    if f and f.get("file"):
        doc.img(f["file"], "metrics versus speed", f"The five metrics (worst joint) versus the maneuver speed at "
                f"payload +{f['payload']:g} kg; a cross at a panel's top marks a diverged run, a triangle a run that "
                "did not settle.")
    f = figs.get("metrics_payload.png")
    if f and f.get("file"):
        doc.img(f["file"], "metrics versus payload", "The five metrics (worst joint) versus the payload increase of "
                "the plant (the controllers are designed on the nominal arm), at the slow and the fast maneuver.")
    doc.p("Every run's metrics per joint: `compare_runs.csv`.")

    doc.h(2, sections[3])
    doc.p("At the maneuver's target a, the sampled-data loop of each controller (whatever its parts) is linearised "
          f"numerically over one control period (dt = {s.dt:g} s) and broken at one actuator at a time, the other "
          "loops closed (flexarm.analysis.linearization.joint_loop_margins, method = \"numerical\"): the classical "
          "gain and phase margins and the vector margin (the smallest distance of the loop's Nyquist curve to -1).")
    _margins_table(doc, summary["margins"])
    _scan_table(doc, summary["margins"])

    doc.h(2, sections[4])
    doc.ul(summary["notes"] or ["Nothing to note."])

    doc.h(2, sections[5])
    rows = [[n, summary["controllers"]["descriptions"].get(n, "")] for n in names]
    rows += [[n, f"NOT COMPARED: could not be built on {case}: {err}"]
             for n, err in summary["controllers"]["skipped"].items()]
    doc.table(["controller", "description"], rows)

    doc.h(2, sections[6])
    doc.ul([
        f"Every run starts at rest at theta = 0 and follows the maneuver of section 4.1 of the paper to a; "
        f"the plant of a payload increase dM is the arm with dM added at the tip, the controllers are designed on "
        "the nominal arm.",
        "overshoot: the largest excursion of a joint beyond its target, in % of the amplitude.",
        f"settling time: the last time a joint is outside the ±{s.band:.0%} band around its target "
        "(of the amplitude); 'not settled' if it is outside at the end of the record.",
        "RMS error: the root mean square of theta_d - theta over the record (Eq. 16 of the paper).",
        "residual vibration: the RMS tip deflection of a link after the reference has stopped.",
        "peak torque: the largest |tau| of a joint over the record (the torque applied, tau_s + tau_f).",
        "A run's value is its worst joint (link); lower is better for every metric; ranks are competition ranks "
        "(1, 2, 2, 4); a diverged run has no value and ranks last; the mean rank is the mean of a controller's "
        "ranks over the five metrics.",
    ])

    doc.h(2, sections[7])
    files = [["report.html, report.md", "this report"]]
    files += [[k, v] for k, v in summary["files"].items()]
    files += [[f["file"], f.get("title", name)] for name, f in figs.items() if f.get("file")]
    doc.table(["file", "content"], files)
    Path(out, "report.md").write_text(doc.markdown())
    Path(out, "report.html").write_text(doc.html())
