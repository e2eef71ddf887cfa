"""[report] The report of a tuning (``flexarm tune``): the Pareto front figure, tables, and report.html / report.md.

:func:`write_tuning_report` reads what :func:`flexarm.experiments.tune.run_tuning` wrote (``tuning.json``,
``trials.csv``) -- a :class:`~flexarm.experiments.tune.TuningResult` or the tuning directory -- and writes
``pareto.png``, ``report.html`` (self-contained but for the figure file next to it) and ``report.md``: the
problem as stated, every trial's fate, the Pareto front, and the chosen design against the baseline on every
scenario, with the linearised loop's stability and vector margins of both.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from .document import Document

__all__ = ["write_tuning_report", "pareto_figure", "scenario_label"]


def _n(v, digits=4):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if isinstance(v, (int, float)):
        return f"{v:.{digits}g}"
    return str(v)


def scenario_label(params: dict) -> str:
    """``speed 2, payload 24.75`` from a scenario's parameters (the swept ones)."""
    keys = [k for k in params if k not in ("seed", "controller")]
    return ", ".join(f"{k} {_n(params[k])}" if k != "draw" else f"draw {params[k]}" for k in keys) or "nominal"


_UNITS = {"settling_time": "s", "overshoot": "%", "rms_error": "rad", "residual_vibration": "m", "peak_torque": "N m",
          "peak_deflection": "m", "control_effort": "N^2 m^2 s"}


def _axis_label(col: str) -> str:
    how, _, metric = col.partition("_")
    return f"{how} {metric.replace('_', ' ')} [{_UNITS.get(metric, '')}]"


def pareto_figure(summary: dict, trials, path, dpi: int = 120) -> str:
    """Objective space of every simulated trial, the feasible front and the chosen design; returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    cols = summary["objective_columns"]
    fig, ax = plt.subplots(figsize=(7.2, 5.0))
    sim = trials[trials[cols[0]].notna()] if len(trials) else trials
    feas = sim[sim["feasible"]] if len(sim) else sim
    infeas = sim[~sim["feasible"]] if len(sim) else sim
    front = [r for r in summary["pareto"]]
    if len(cols) == 1:
        x, y = "trial", cols[0]
        ax.set_xlabel("trial")
        ax.set_ylabel(_axis_label(cols[0]))
    else:
        x, y = cols[0], cols[1]
        ax.set_xlabel(_axis_label(x))
        ax.set_ylabel(_axis_label(y))
    if len(infeas):
        ax.scatter(infeas[x], infeas[y], marker="x", color="0.6", label="simulated, infeasible")
    if len(feas):
        ax.scatter(feas[x], feas[y], s=18, color="tab:blue", alpha=0.6, label="feasible")
    if front:
        fx = np.array([r[x] for r in front], dtype=float)
        fy = np.array([r[y] for r in front], dtype=float)
        o = np.argsort(fx)
        ax.plot(fx[o], fy[o], "-o", color="tab:orange", ms=5, label="Pareto front")
    ch = summary.get("chosen")
    if ch is not None:
        vals = dict(zip(cols, ch["objectives"]))
        vals["trial"] = ch["trial"]
        ax.plot([vals[x]], [vals[y]], "*", ms=16, color="tab:red", label=f"chosen (trial {ch['trial']})")
    base = summary["baseline"].get("objectives")
    if base and all(b is not None for b in base):
        bv = dict(zip(cols, base))
        if len(cols) == 1:
            ax.axhline(bv[cols[0]], color="k", ls="--", lw=1, label=f"baseline ({summary['baseline_controller']['name']})")
        else:
            ax.plot([bv[x]], [bv[y]], "D", ms=8, color="k", label=f"baseline ({summary['baseline_controller']['name']})")
    pruned = int(summary["counts"].get("pruned", 0))
    ax.set_title(f"{summary['controller']['name']}: {summary['counts']['finished']} trials, {pruned} pruned "
                 f"(a linear constraint failed, or a scenario diverged), {summary['counts']['feasible']} feasible",
                 fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return str(path)


def _case_rows(summary):
    base = {c["case_id"]: c for c in summary["baseline"].get("cases", [])}
    ch = summary["chosen"]
    rows = []
    for c in (ch or {}).get("cases", []) or []:
        b = base.get(c["case_id"], {})
        params = {k: v for k, v in c.items() if k in summary["scenarios"][0]} if summary["scenarios"] else {}
        for who, r in (("baseline", b), ("tuned", c)):
            if not r:
                continue
            st = r.get("settling_time")
            rows.append([scenario_label(params), who, r.get("status", "—"),
                         "not settled" if r.get("status") == "ok" and not r.get("settled", True) else _n(st),
                         _n(r.get("overshoot")), _n(r.get("rms_error")), _n(r.get("residual_vibration")),
                         " / ".join(_n(v) for v in r.get("peak_torque_joints") or []), _n(r.get("peak_deflection"))])
    return rows


def write_tuning_report(result, out=None) -> Path:
    """Write ``pareto.png``, ``report.html`` and ``report.md`` of a tuning; returns the HTML path.

    ``result``: a :class:`flexarm.experiments.tune.TuningResult` or the tuning directory.
    """
    import pandas as pd

    folder = Path(result.out if hasattr(result, "out") else result)
    out = Path(out) if out is not None else folder
    summary = result.summary if hasattr(result, "summary") else json.loads((folder / "tuning.json").read_text())
    trials = pd.read_csv(folder / "trials.csv") if (folder / "trials.csv").exists() else pd.DataFrame()
    out.mkdir(parents=True, exist_ok=True)
    pareto_figure(summary, trials, out / "pareto.png")
    ctrl, base = summary["controller"], summary["baseline_controller"]
    doc = Document(f"Tuning of {ctrl['name']} on {summary['arm_source']}")
    c = summary["counts"]
    ch = summary["chosen"]
    doc.p(f"{c['finished']} trials ({summary['search']['sampler']} sampler, seed {summary['search']['seed']}, batches of "
          f"{summary['search']['batch']}): {c.get('complete', 0)} simulated, {c.get('pruned', 0)} pruned (a linear "
          f"constraint failed before simulation, or a scenario diverged), {c.get('fail', 0)} failed; {c['feasible']} "
          f"feasible, {c['pareto']} on the Pareto front.")
    doc.h(1, "1. The problem")
    doc.table(["parameter", "search space"],
              [[k, (f"choices {v['choices']}" if v["kind"] == "categorical" else
                    f"{v['kind']} in [{_n(v['low'])}, {_n(v['high'])}]" + (" (log)" if v.get("log") else ""))
                + (f", {v['size']} values" if v.get("size") else "")
                + (f", times {v['scale_of']}" if v.get("scale_of") else "")]
               for k, v in summary["parameters"].items()],
              caption=f"Searched parameters of {ctrl['name']} (fixed: {ctrl['params'] or 'none'})")
    sc = summary["scenarios"]
    doc.p(f"**Scenarios** ({len(sc)}): " + "; ".join(scenario_label(p) for p in sc[:12])
          + (" ..." if len(sc) > 12 else "") + ". **Objectives** (minimised): " + ", ".join(
              f"{how} over the scenarios of the worst joint's {m.replace('_', ' ')}" for m, how in summary["objectives"])
          + " (a settling time not reached is the record length).")
    cons = summary["constraints"]
    items = [f"linearised sampled loop stable at {cons['theta2_points']} values of theta_2 in [0, 2 pi) for payloads "
             f"{cons['payloads']} kg; vector margin min |1 + L_i| >= {cons['min_vector_margin']:g} at every "
             f"{cons['margin_every']}-th of them (checked before any simulation: a failing candidate is pruned)"
             + (f"; each plant also with the controller's `{cons['converged_parameter']}` set to its payload (the "
                f"loop after the payload estimate has converged)" if cons.get("converged_parameter") else "")]
    if cons.get("max_peak_torque_ratio"):
        items.append(f"peak torque <= {cons['max_peak_torque_ratio']:g} x the baseline's in every scenario, per joint")
    if cons.get("max_peak_torque"):
        items.append(f"peak torque <= {cons['max_peak_torque']} N m per joint")
    if cons.get("max_tip_deflection"):
        items.append(f"peak tip deflection <= {cons['max_tip_deflection']:g} x the link length")
    items.append("no scenario diverges")
    doc.ul(items)

    doc.h(1, "2. Pareto front")
    doc.img("pareto.png", "Pareto front", "Objective space: every simulated trial, the feasible non-dominated ones "
            "(the front), the chosen design and the baseline.")
    cols = summary["objective_columns"]
    pcols = [k for k in (summary["pareto"][0] if summary["pareto"] else {}) if k.startswith("param.")]
    doc.table(["trial"] + cols + ["min vector margin", "balanced score"] + [p[6:] for p in pcols],
              [[r["trial"]] + [_n(r[k]) for k in cols] + [_n(r.get("min_vector_margin")), _n(r.get("balanced_score"))]
               + [_n(r[p]) for p in pcols] for r in summary["pareto"]],
              caption="Pareto front (feasible, non-dominated); balanced score = sum of the objectives relative to "
                      "the baseline's")

    doc.h(1, "3. Chosen design against the baseline")
    if ch is None:
        doc.p("No feasible trial: no design was written. trials.csv gives every trial's violations.", cls="note")
    else:
        doc.p(f"Trial {ch['trial']}, rule '{ch['rule']}' (lowest " + ("balanced score" if ch["rule"] == "balanced"
              else ch["rule"].replace("_", " ")) + " on the front); written to `design.toml`. Parameters: "
              + ", ".join(f"`{k} = {json.dumps(v)}`" for k, v in ch["params"].items()) + ".")
        bo = summary["baseline"].get("objectives") or [None] * len(cols)
        doc.table(["objective", f"baseline ({base['name']})", "tuned", "change"],
                  [[k, _n(b), _n(v), (f"{100 * (v - b) / b:+.1f} %" if b else "—") if v is not None and b is not None
                    else "—"] for k, b, v in zip(cols, bo, ch["objectives"])])
        doc.table(["scenario", "design", "status", "settling [s]", "overshoot [%]", "RMS error [rad]",
                   "residual vibration [m]", "peak torque [N m] per joint", "peak deflection [m]"], _case_rows(summary),
                  caption="Every scenario, worst joint (link) of each metric")
        bl, tl = summary["baseline"].get("linear") or {}, ch.get("linear") or {}
        doc.table(["design", "stable on the grid", "largest real part [1/s]", "min vector margin per joint", "at (payload, theta_2)"],
                  [[nm, str(lin.get("stable")), _n(lin.get("spectral_abscissa")),
                    " / ".join(_n(v, 3) for v in lin.get("vector_margin") or []),
                    "; ".join(f"({_n(a[0])} kg, {_n(a[1], 3)} rad" + (f", {a[2]})" if len(a) > 2 else ")")
                              for a in lin.get("vector_margin_at") or [] if a)]
                   for nm, lin in ((f"baseline ({base['name']})", bl), ("tuned", tl))],
                  caption="Linearised sampled loop over the theta_2 grid and the payloads")
        verdict = []
        for k, b, v in zip(cols, bo, ch["objectives"]):
            if b is None or v is None:
                continue
            verdict.append(f"{k}: " + ("better than the baseline" if v < b * (1 - 1e-9) else
                                       "no better than the baseline (tuning does not help here)"))
        doc.ul(verdict)
    doc.h(1, "4. Reproduce")
    src = summary.get("spec_path") or "SPEC.toml"
    doc.pre("\n".join([f"flexarm tune {src} --out {summary['out']}   # resumes if interrupted",
                       f"flexarm simulate {summary['out']}/design.toml --speed 2 --payload 24.75",
                       f"flexarm sweep {summary['out']}/design.toml --speed 2,50 --payload 0,24.75 --out sweep-tuned"]))
    t = summary.get("timings") or {}
    if t:
        doc.p(f"This run: {t.get('trials_this_run', 0)} trials in {t.get('this_run_s', 0):.0f} s "
              f"({t.get('workers')} workers).")
    html_path = out / "report.html"
    html_path.write_text(doc.html())
    (out / "report.md").write_text(doc.markdown())
    return html_path
