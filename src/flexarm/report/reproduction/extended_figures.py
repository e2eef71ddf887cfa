"""[report] Figures of the robustness studies (``flexarm reproduce --extended``); each function writes one PNG.

Inputs are the plain-data study summaries of :mod:`flexarm.experiments.reproduce.extended` (and, for the time-response
panels, the decimated series of a few runs), so the functions run in worker processes.  Diverged runs have
no metric value: they are marked x at the bottom of the axes; a settling time not reached within the record
is marked ^ at the top.

Every study's figure has the signature ``figure(study, series, settings, path) -> path`` (``study``: the
study's entry of ``summary["extended"]["studies"]``; ``series``: the study's figure inputs that
:func:`flexarm.experiments.reproduce.extended.run_extended` hands over, ``{}`` if it draws none) and is listed
in :data:`STUDY_FIGURES` under the study's key; :func:`figure_tasks` turns that table into the tasks of the
figure map.  A new study adds its function there (docs/robustness.md, "Adding a study").
"""

from __future__ import annotations

import math

import numpy as np

from ...experiments.reproduce.config import CONTROLLER_LABELS as LBL
from ...experiments.reproduce.config import CONTROLLERS
from .figures import COLORS, FIGSIZE, _plt, finish_figure, legends_to_figure

__all__ = ["sensors_figure", "torque_figure", "modes_figure", "montecarlo_figure", "STUDY_FIGURES", "figure_tasks"]

_MLAB = {"overshoot": "Overshoot [%]", "settling_time": "Settling time [s]", "rms_error": "RMS error [rad]",
         "residual_vibration": "Residual vibration (RMS tip deflection) [m]", "peak_torque": "Peak torque [N m]"}
_LOG = {"rms_error", "residual_vibration", "peak_torque"}


def _short(v):
    """0, 1e-4, 3e-3, 0.01 ... (compact tick labels)."""
    if v == 0:
        return "0"
    m, e = f"{v:.0e}".split("e")
    e = int(e)
    return f"{v:g}" if e >= -2 else f"{m}e{e}"


def _val(v):
    return math.nan if v is None else float(v)


def _markers(ax, x, diverged, unsettled, color, slot):
    import matplotlib.transforms as mtransforms

    trans = mtransforms.blended_transform_factory(ax.transData, ax.transAxes)
    x = np.asarray(x, dtype=float)
    if np.any(diverged):
        ax.plot(x[diverged], np.full(int(np.sum(diverged)), 0.03 + 0.035 * slot), linestyle="none", marker="x",
                color=color, markersize=7, markeredgewidth=1.8, transform=trans, clip_on=False)
    if np.any(unsettled):
        ax.plot(x[unsettled], np.full(int(np.sum(unsettled)), 0.97 - 0.035 * slot), linestyle="none", marker="^",
                color=color, markersize=7, transform=trans, clip_on=False)


def _legend_notes(ax, any_div, any_unsettled, extra=(), loc="best", **legend_kw):
    from matplotlib.lines import Line2D

    handles, labels = ax.get_legend_handles_labels()
    for h, lab in extra:
        handles.append(h)
        labels.append(lab)
    if any_div:
        handles.append(Line2D([], [], color="gray", marker="x", linestyle="none", markeredgewidth=1.8))
        labels.append("diverged (no value)")
    if any_unsettled:
        handles.append(Line2D([], [], color="gray", marker="^", linestyle="none"))
        labels.append("not settled in the record")
    ax.legend(handles, labels, loc=loc, fontsize="x-small", **legend_kw)


def _metric_panel(ax, rows, key, xpos, xlabels, group_of):
    """Per controller and joint, ``key`` at categorical positions; groups (noise line / encoder points) are not
    joined by lines."""
    any_div = any_uns = False
    for slot, c in enumerate(CONTROLLERS):
        rc = [r for r in rows if r["controller"] == c]
        for j, ls in ((0, "-"), (1, "--")):
            for group in sorted({group_of(r) for r in rc}):
                rg = [r for r in rc if group_of(r) == group]
                x = np.array([xpos(r) for r in rg], dtype=float)
                y = np.array([_val(r[key][j]) if r["status"] == "ok" else math.nan for r in rg])
                div = np.array([r["status"] != "ok" for r in rg])
                uns = np.array([r["status"] == "ok" and key == "settling_time" and not math.isfinite(_val(r[key][j]))
                                for r in rg])
                yy = np.where(np.isfinite(y), y, np.nan)
                label = f"{LBL[c]}, joint {j + 1}" if group == 0 else None
                ax.plot(x, yy, color=COLORS[c], linestyle=ls if group == 0 else "none", marker="o" if j == 0 else "s",
                        markersize=4.5, label=label, markerfacecolor=COLORS[c] if j == 0 else "none")
                if j == 0:
                    _markers(ax, x, div, uns, COLORS[c], slot)
                any_div |= bool(div.any())
                any_uns |= bool(uns.any())
    ax.set_xticks(list(xlabels))
    ax.set_xticklabels(list(xlabels.values()), fontsize="small")
    if key in _LOG:
        ax.set_yscale("log")
    ax.set_ylabel(_MLAB[key])
    ax.grid(True, alpha=0.3)
    return any_div, any_uns


def sensors_figure(study, series, settings, path) -> str:
    """(a)-(e) the metrics vs angle-noise level (and the encoder rows, unjoined), (f) RMS error vs delay; with
    control-period rows a third row: (g) settling time, (h) RMS error, (i) residual vibration vs control period."""
    plt = _plt()
    rows = [r for r in study["rows"] if r["kind"] in ("noise", "encoder")]
    levels = list(settings.noise_levels)
    counts = list(settings.encoder_counts)
    xl = {float(k): _short(v) for k, v in enumerate(levels)}
    xl.update({len(levels) + 0.5 + k: f"{c}" for k, c in enumerate(counts)})

    def xpos(r):
        return levels.index(r["level"]) if r["kind"] == "noise" else len(levels) + 0.5 + counts.index(r["level"])

    def group(r):
        return 0 if r["kind"] == "noise" else 1

    periods = list(getattr(settings, "control_periods", (1,)))
    prows = [r for r in study["rows"] if r["kind"] == "period"]
    n_rows = 3 if len(periods) > 1 and prows else 2
    fig, grid = plt.subplots(n_rows, 3, figsize=(FIGSIZE[0], FIGSIZE[1] * n_rows / 2 * 0.95), layout="constrained")
    notes = [False, False]
    for ax, key, letter in zip(grid.ravel()[:5], ("overshoot", "settling_time", "rms_error", "residual_vibration",
                                                   "peak_torque"), "abcde"):
        d, u = _metric_panel(ax, rows, key, xpos, xl, group)
        notes = [notes[0] or d, notes[1] or u]
        if counts:
            ax.axvline(len(levels) - 0.25, color="k", linewidth=0.8, linestyle=":")
        ax.set_title(f"({letter}) {_MLAB[key].split(' [')[0]}", fontsize="medium")
        ax.set_xlabel("angle noise std [rad]  |  encoder counts/rev", fontsize="small")
        ax.tick_params(axis="x", labelrotation=35)
    _legend_notes(grid[0, 0], *notes, loc="center right")
    ax = grid[1, 2]
    drows = [r for r in study["rows"] if r["kind"] == "delay"]
    any_div = False
    for slot, c in enumerate(CONTROLLERS):
        rc = sorted([r for r in drows if r["controller"] == c], key=lambda r: r["level"])
        x = np.array([r["level"] for r in rc], dtype=float) + 0.06 * (slot - 1)
        y = np.array([_val(r["rms_error_worst"]) if r["status"] == "ok" else math.nan for r in rc])
        div = np.array([r["status"] != "ok" for r in rc])
        ax.plot(x, y, color=COLORS[c], marker="o", label=LBL[c])
        _markers(ax, x, div, np.zeros_like(div), COLORS[c], slot)
        for xi, r in zip(x, rc):
            if r["status"] != "ok":
                ax.annotate(f"{r['diverged_at']:.2g} s", (xi, 0.08 + 0.06 * slot), xycoords=("data", "axes fraction"),
                            color=COLORS[c], fontsize="x-small", ha="center")
        any_div |= bool(div.any())
    ax.set_yscale("log")
    ax.set_xticks(list(settings.delays))
    ax.set_xlabel(f"delay [control samples of {settings.dt * 1e3:g} ms]")
    ax.set_ylabel("RMS error, worst joint [rad]")
    ax.set_title("(f) delay (x: diverged, at the time shown)", fontsize="medium")
    ax.grid(True, alpha=0.3)
    _legend_notes(ax, any_div, False)
    if n_rows == 3:
        _period_panels(grid[2], prows, periods, settings)
    fig.suptitle("Robustness 1 - sensor noise, encoder quantisation, delay" + (" and control period" if n_rows == 3
                                                                                else "")
                 + "\n(joint 1 solid, joint 2 dashed; "
                 f"deflection noise std = {settings.deflection_noise_ratio:g} m per rad of angle noise"
                 + ("; control-period runs with ideal sensors)" if n_rows == 3 else ")"))
    legends_to_figure(fig)  # one legend, below the panels: it covers no data
    return finish_figure(fig, path, settings.figure_dpi)


def _period_panels(axes, rows, periods, settings):
    """(g) settling time, (h) RMS error, (i) residual vibration vs the control period (categorical axis; the
    RK4 step stays ``settings.dt``); diverged runs as x, their divergence times under the tick label."""
    ticks = {}
    for i, k in enumerate(periods):
        div = [r for c in CONTROLLERS for r in rows if r["controller"] == c and r["level"] == k and r["status"] != "ok"]
        ticks[float(i)] = f"{k * settings.dt * 1e3:g}" + "".join(
            f"\n{LBL[r['controller']]} diverged\nat {r['diverged_at']:.2g} s" for r in div)

    def xpos(r):
        return periods.index(r["level"])

    notes = [False, False]
    titles = {"settling_time": "Settling time", "rms_error": "RMS error", "residual_vibration": "Residual vibration"}
    for ax, key, letter in zip(axes, ("settling_time", "rms_error", "residual_vibration"), "ghi"):
        d, u = _metric_panel(ax, rows, key, xpos, ticks, lambda r: 0)
        notes = [notes[0] or d, notes[1] or u]
        ax.set_xlim(-0.3, len(periods) - 0.7)
        ax.set_title(f"({letter}) {titles[key]} vs control period", fontsize="medium")
        ax.set_xlabel(f"control period [ms] (RK4 step {settings.dt * 1e3:g} ms)", fontsize="small")
    from matplotlib.lines import Line2D

    extra = []
    if notes[0]:
        extra.append((Line2D([], [], color="gray", marker="x", linestyle="none", markeredgewidth=1.8),
                      "diverged (no value)"))
    if notes[1]:
        extra.append((Line2D([], [], color="gray", marker="^", linestyle="none"), "not settled in the record"))
    if extra:
        axes[0].legend([h for h, _ in extra], [t for _, t in extra], loc="best", fontsize="x-small")


def torque_figure(study, series, settings, path) -> str:
    """(a) RMS error, (b) overshoot vs torque limit, applied (solid) and commanded (dashed) ESO input;
    (c) theta_1 and (d) the ESO's disturbance estimate of joint 1 at the middle limit."""
    plt = _plt()
    from matplotlib.lines import Line2D

    rows = study["rows"]
    fig, grid = plt.subplots(2, 2, figsize=FIGSIZE, layout="constrained")
    fr = [1.0] + list(settings.torque_fractions)
    for ax, key, letter in ((grid[0, 0], "rms_error", "a"), (grid[0, 1], "overshoot", "b")):
        any_div = any_uns = False
        for slot, c in enumerate(CONTROLLERS):
            for ei, ls in (("applied", "-"), ("commanded", "--")):
                rc = [r for r in rows if r["controller"] == c and r["eso_input"] == ei]
                if not rc:
                    continue
                if ei == "commanded":  # the unlimited run is the same for both inputs
                    rc = [r for r in rows if r["controller"] == c and r["fraction"] == 1.0] + rc
                rc.sort(key=lambda r: -r["fraction"])
                x = np.array([fr.index(r["fraction"]) for r in rc], dtype=float)
                y = np.array([_val(r[f"{key}_worst"]) if r["status"] == "ok" else math.nan for r in rc])
                div = np.array([r["status"] != "ok" for r in rc])
                uns = np.array([r["status"] == "ok" and not math.isfinite(_val(r["settling_time_worst"])) for r in rc])
                ax.plot(x, y, color=COLORS[c], linestyle=ls, marker="o" if ei == "applied" else "D", markersize=5,
                        label=f"{LBL[c]}" + (", ESO fed commanded" if ei == "commanded" else ""))
                _markers(ax, x, div, uns & (key == "overshoot"), COLORS[c], slot)
                any_div |= bool(div.any())
                any_uns |= bool(uns.any())
        ax.set_xticks(range(len(fr)))
        ax.set_xticklabels(["unlimited"] + [f"{f:g} x" for f in fr[1:]])
        ax.set_xlabel("torque limit (fraction of the controller's unlimited peak torque, per joint)")
        ax.set_ylabel(_MLAB[key] + " (worst joint)")
        if key == "rms_error":
            ax.set_yscale("log")
        ax.set_title(f"({letter}) {_MLAB[key].split(' [')[0]} vs torque limit", fontsize="medium")
        ax.grid(True, alpha=0.3)
        extra = [(Line2D([], [], color="gray", marker="^", linestyle="none"), "^: not settled in the record")] \
            if (any_uns and key == "overshoot") else []
        if key == "overshoot":
            # below the axes: inside, it hides the points of the small limits (and the ^ marks at the top)
            _legend_notes(ax, any_div, False, extra, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3)
        else:
            _legend_notes(ax, any_div, False, extra)
    f_series = settings.torque_fractions[len(settings.torque_fractions) // 2] if settings.torque_fractions else None
    axc, axd = grid[1, 0], grid[1, 1]
    if series:
        ref = None
        for (c, ei), o in series.items():
            sr = o["series"]
            ls = "-" if ei == "applied" else "--"
            lab = LBL[c] + (" (ESO fed commanded)" if ei == "commanded" else "")
            if o["status"] != "ok":
                lab += f" (diverged at t = {o['diverged_at']:.3g} s)"
            axc.plot(sr["t"], sr["theta"][:, 0], color=COLORS[c], linestyle=ls, label=lab)
            ref = sr
            if c != "pd" and np.asarray(sr["disturbance_estimate"]).shape[1]:
                axd.plot(sr["t"], sr["disturbance_estimate"][:, 0], color=COLORS[c], linestyle=ls, label=lab)
        if ref is not None:
            axc.plot(ref["t"], ref["theta_d"][:, 0], color="k", linestyle=":", label="desired")
            a = settings.final[0]
            lo, hi = axc.get_ylim()
            axc.set_ylim(max(lo, -1.0 * a), min(hi, 3.0 * a))
        axc.set_title(f"(c) theta_1 with the torque limit {f_series:g} x", fontsize="medium")
        axd.set_title(f"(d) ESO estimate of the total disturbance, joint 1, limit {f_series:g} x", fontsize="medium")
    for ax, yl in ((axc, r"$\theta_1$ [rad]"), (axd, r"ESO $\hat{x}_3$, joint 1 [rad/s$^2$]")):
        ax.set_xlabel("Time t [s]")
        ax.set_ylabel(yl)
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend(loc="best", fontsize="x-small")
    fig.suptitle("Robustness 2 - torque saturation; ESO fed the applied (solid) or the commanded (dashed) control")
    legends_to_figure(fig)  # one legend, below the panels: it covers no data
    return finish_figure(fig, path, settings.figure_dpi)


def modes_figure(study, series, settings, path) -> str:
    """Top: peak |q_ij| of every plant mode, per controller, for each plant; bottom: |tip deflection of link 1|
    (log) vs time (log), per plant — exponential growth is spillover."""
    plt = _plt()
    rows = study["rows"]
    extras = sorted({r["extra_modes"] for r in rows})
    fig, grid = plt.subplots(2, 3, figsize=FIGSIZE, layout="constrained")
    shades = {e: k for k, e in enumerate(extras)}
    for col, c in enumerate(CONTROLLERS):
        ax = grid[0, col]
        rc = {r["extra_modes"]: r for r in rows if r["controller"] == c}
        labels = max((r["mode_labels"] for r in rc.values()), key=len)
        width = 0.8 / max(1, len(extras))
        for e in extras:
            r = rc[e]
            vals = [r["mode_peak"][r["mode_labels"].index(lab)] if lab in r["mode_labels"] else np.nan
                    for lab in labels]
            x = np.arange(len(labels)) + (shades[e] - (len(extras) - 1) / 2) * width
            lab = f"plant {r['plant_modes'][0]} mode(s)/link" + (" = design" if e == 0 else "")
            if r["status"] != "ok":
                lab += f", diverged at {r['diverged_at']:.2g} s"
            ax.bar(x, np.where(np.asarray(vals, float) > 0, vals, np.nan), width=width, color=COLORS[c],
                   alpha=0.35 + 0.65 * (1 - shades[e] / max(1, len(extras))), label=lab,
                   hatch="//" if r["status"] != "ok" else None, edgecolor="k", linewidth=0.5)
        ax.set_xticks(range(len(labels)))
        ax.set_xticklabels(labels)
        ax.set_yscale("log")
        ax.set_ylabel("peak |q_ij| [m]")
        ax.set_title(f"({'abc'[col]}) {LBL[c]}: peak modal amplitudes", fontsize="medium")
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(loc="best", fontsize="x-small")
        ax = grid[1, col]
        m0 = study["design_modes"]
        for e in extras:
            o = series.get((c, e))
            if o is None:
                continue
            sr = o["series"]
            t = np.asarray(sr["t"])
            keep = t > 0
            labs = list(sr["mode_labels"])
            if e == 0:
                w = np.abs(np.asarray(sr["tip_deflection"])[:, 0])
                ax.plot(t[keep], np.maximum(w[keep], 1e-15), color="0.55", linewidth=1.2,
                        label=f"tip deflection of link 1, plant = design ({m0[0]} modes)")
                continue
            for link, ls in ((1, "-"), (2, "--")):
                lab = f"q{link}{m0[link - 1] + 1}"
                if lab not in labs:
                    continue
                w = np.abs(np.asarray(sr["q"])[:, labs.index(lab)])
                text = f"|{lab}| (unmodelled), plant {rc[e]['plant_modes'][0]} modes/link"
                if o["status"] != "ok":
                    text += f", diverged at {o['diverged_at']:.3g} s"
                ax.plot(t[keep], np.maximum(w[keep], 1e-15), color=COLORS[c], linestyle=ls,
                        alpha=0.45 + 0.55 * (1 - shades[e] / max(1, len(extras))), label=text)
                if o["status"] != "ok":
                    ax.plot([t[-1]], [max(w[-1], 1e-15)], marker="x", color=COLORS[c], markersize=8,
                            markeredgewidth=2)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(settings.dt, settings.duration)
        lo, hi = ax.get_ylim()
        ax.set_ylim(max(lo, 1e-12), hi)
        ax.set_xlabel("Time t [s] (log)")
        ax.set_ylabel("amplitude [m]")
        ax.set_title(f"({'def'[col]}) {LBL[c]}: first unmodelled modes", fontsize="medium")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="x-small")
    fig.suptitle(f"Robustness 3 - plant with more assumed modes per link than the {study['design_modes'][0]}-mode "
                 f"design model (spillover)")
    legends_to_figure(fig)  # one legend, below the panels: it covers no data
    return finish_figure(fig, path, settings.figure_dpi)


def montecarlo_figure(study, series, settings, path) -> str:
    """(a) overshoot, (b) settling time, (c) RMS error as box plots per controller (stable runs; the counts of
    diverged and unsettled runs under each box), (d) fraction of draws settled by time t."""
    plt = _plt()
    agg = study["aggregate"]
    rows = study["rows"]
    fig, grid = plt.subplots(2, 2, figsize=FIGSIZE, layout="constrained")

    def worst(r, key):
        v = [_val(r[f"{key}_1"]), _val(r[f"{key}_2"])]
        if key == "settling_time":
            return max(v) if all(math.isfinite(x) for x in v) else math.nan
        return max(v)

    for ax, key, letter in ((grid[0, 0], "overshoot", "a"), (grid[0, 1], "settling_time", "b"),
                            (grid[1, 0], "rms_error", "c")):
        data, ticks = [], []
        for c in CONTROLLERS:
            v = [worst(r, key) for r in rows if r["controller"] == c and r["status"] == "ok"]
            v = [x for x in v if math.isfinite(x)]
            data.append(v if v else [math.nan])
            a = agg[c]
            ticks.append(f"{LBL[c]}\n{len(v)} shown, {a['diverged']} diverged"
                         + (f",\n{a['not_settled']} not settled" if key == "settling_time" else ""))
        bp = ax.boxplot(data, whis=(5, 95), showfliers=True, patch_artist=True, widths=0.55,
                        flierprops={"markersize": 3, "alpha": 0.5}, medianprops={"color": "k", "linewidth": 1.5})
        for patch, c in zip(bp["boxes"], CONTROLLERS):
            patch.set_facecolor(COLORS[c])
            patch.set_alpha(0.45)
        ax.set_xticks(range(1, len(CONTROLLERS) + 1))
        ax.set_xticklabels(ticks, fontsize="small")
        if key == "rms_error":
            ax.set_yscale("log")
        ax.set_ylabel(_MLAB[key] + ", worst joint")
        ax.set_title(f"({letter}) {_MLAB[key].split(' [')[0]} over {settings.draws} draws (whiskers 5-95 %)",
                     fontsize="medium")
        ax.grid(True, axis="y", alpha=0.3)
    ax = grid[1, 1]
    t = np.asarray(study["t_grid"])
    for c in CONTROLLERS:
        y = np.asarray(agg[c]["curve"], dtype=float)
        ax.step(t, 100 * y, where="post", color=COLORS[c],
                label=f"{LBL[c]}: {100 * agg[c]['settled_by']['fraction']:.1f} % at {settings.settle_time:g} s")
    ax.axvline(settings.settle_time, color="k", linestyle=":", linewidth=1)
    ax.set_xlim(0, settings.duration)
    ax.set_ylim(-2, 102)
    ax.set_xlabel("Time t [s]")
    ax.set_ylabel(f"draws settled within {settings.band:.0%} by t [%]")
    ax.set_title("(d) fraction of draws settled (both joints; diverged = never)", fontsize="medium")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    s = settings.to_dict()
    pr = study.get("payload_range") or s.get("payload_range")
    fig.suptitle(f"Robustness 4 - Monte Carlo: EI x U({settings.ei_range[0]:g}, {settings.ei_range[1]:g}), rho x "
                 f"U({settings.rho_range[0]:g}, {settings.rho_range[1]:g}), payload + U({pr[0]:g}, {pr[1]:g}) kg")
    legends_to_figure(fig)  # one legend, below the panels: it covers no data
    return finish_figure(fig, path, settings.figure_dpi)


#: study key -> ``figure(study, series, settings, path)``; the file is ``ext_<key>.png``
STUDY_FIGURES = {"sensors": sensors_figure, "torque": torque_figure, "modes": modes_figure,
                 "montecarlo": montecarlo_figure}


def figure_tasks(studies: dict, series: dict, settings, out) -> list:
    """The ``(tag, fn, args)`` tasks drawing the figure of every study in ``studies`` that has one in
    :data:`STUDY_FIGURES` (``series[key]``: its figure inputs), for :func:`flexarm.experiments.common.parallel_map`."""
    import os

    return [(f"ext_{key}.png", fn, (studies[key], series.get(key) or {}, settings, os.path.join(str(out), f"ext_{key}.png")))
            for key, fn in STUDY_FIGURES.items() if key in studies]
