"""[report] The figures of ``flexarm compare``: time responses, metrics versus speed and versus payload.

Every function runs in a worker process forked from the comparison's (plain data in, a PNG out) and draws
with the reproduction's helpers (:func:`flexarm.report.reproduction.figures.finish_figure`: the layout is
checked and recorded in the PNG).  A diverged run is drawn up to its divergence, its legend entry says
when, and it is marked with a red cross; in the metric panels a diverged run is a cross at the top of the
panel and an unsettled one (no 2 % settling time) a triangle there: nothing is left out silently.
"""

from __future__ import annotations

import math

import numpy as np

from ...experiments.compare.config import METRIC_LABELS, METRIC_UNITS, METRICS
from ...experiments.compare.ranking import worst_joint
from ..reproduction.figures import _plt, finish_figure

__all__ = ["response_figure", "speed_figure", "payload_figure", "color"]


def color(names, name) -> str:
    """The colour of controller ``name`` in every figure (its place in the compared set)."""
    return f"C{list(names).index(name) % 10}"


def style(names, name) -> str:
    """The line style of controller ``name``: controllers whose curves coincide (``adrc-bw`` with its defaults is
    ``adrc-pd``) stay visible under one another."""
    return ("-", "--", "-.", ":")[list(names).index(name) % 4]


def response_figure(series: dict, controllers, final, title: str, path: str, dpi: int = 110) -> str:
    """Joint angles (with the reference), tip deflections and joint torques of every controller at one condition.

    Parameters
    ----------
    series : dict
        ``{controller: {"t", "theta", "theta_d", "tip_deflection", "tau", "diverged_at", "status"}}`` (arrays of
        shape (samples,) / (samples, n)); a controller without a record is named in the panel's note.
    controllers : sequence of str
        Plotting order (colours).
    final : sequence of float
        Target angles (rad), drawn as the reference's end.
    """
    plt = _plt()
    n = len(final)
    fig, axes = plt.subplots(3, n, sharex=True, figsize=(5.2 * n, 7.6), squeeze=False, layout="constrained")
    ref_drawn = False
    for c in controllers:
        s = series.get(c)
        if s is None:
            continue
        col = color(controllers, c)
        div = s.get("diverged_at")
        label = c + (f" (diverged at t = {div:.3g} s)" if div is not None else
                     (" (failed)" if s.get("status") != "ok" else ""))
        t = np.asarray(s["t"])
        keep = np.isfinite(t)
        for j in range(n):
            th = np.asarray(s["theta"])[keep, j]
            dfl = np.asarray(s["tip_deflection"])[keep, j]
            tau = np.asarray(s["tau"])[keep, j]
            ok = np.isfinite(th) & (np.abs(th) < 50)  # a diverging run is drawn while it is on the axes' scale
            ls = style(controllers, c)
            axes[0, j].plot(t[keep][ok], th[ok], color=col, ls=ls, lw=1.1, label=label if j == 0 else "_")
            axes[1, j].plot(t[keep][ok], 1e3 * dfl[ok], color=col, ls=ls, lw=0.9)
            axes[2, j].plot(t[keep][ok], tau[ok], color=col, ls=ls, lw=0.9)
            if div is not None and ok.any():
                k = np.flatnonzero(ok)[-1]
                axes[0, j].plot([t[keep][k]], [th[k]], "x", color="tab:red", ms=9, mew=2,
                                label="diverged (last finite sample)" if j == 0 else "_")
            if not ref_drawn:
                axes[0, j].plot(t[keep], np.asarray(s["theta_d"])[keep, j], "k--", lw=1.0,
                                label="reference" if j == 0 else "_")
        ref_drawn = True
    missing = [c for c in controllers if c not in series]
    for j in range(n):
        axes[0, j].set_ylabel(rf"$\theta_{{{j + 1}}}$ [rad]")
        axes[1, j].set_ylabel(f"tip deflection, link {j + 1} [mm]")
        axes[2, j].set_ylabel(rf"$\tau_{{{j + 1}}}$ [N m]")
        axes[2, j].set_xlabel("time [s]")
        for i in range(3):
            axes[i, j].grid(alpha=0.3)
    if missing:
        axes[0, 0].set_title("no record: " + ", ".join(missing), fontsize="small", color="0.35")
    fig.suptitle(title)
    _legend(fig)
    return finish_figure(fig, path, dpi)


def _legend(fig):
    handles, labels = [], []
    for ax in fig.axes:
        h, lab = ax.get_legend_handles_labels()
        for a, b in zip(h, lab):
            if b and not b.startswith("_") and b not in labels:
                handles.append(a)
                labels.append(b)
    if handles:
        width = fig.get_figwidth() * 15
        ncol = max(1, min(len(labels), 4, int(width // (max(len(k) for k in labels) + 8))))
        fig.legend(handles, labels, loc="outside lower center", fontsize="small", ncol=ncol, frameon=False)


def _metric_panel(ax, rows, controllers, metric, n, x_key, log_x):
    """One metric (worst joint) against ``x_key`` for every controller; failed / unsettled runs marked on top."""
    finite = []
    marks = []
    for c in controllers:
        rs = sorted((r for r in rows if r["controller"] == c), key=lambda r: r[x_key])
        x = np.array([r[x_key] for r in rs], dtype=float)
        y = np.array([worst_joint(r, metric, n) for r in rs], dtype=float)
        good = np.isfinite(y)
        ax.plot(x[good], y[good], marker="o", ls=style(controllers, c), ms=3.5, lw=1.1, color=color(controllers, c),
                label=c)
        finite += list(y[good])
        for xi, yi, r in zip(x, y, rs):
            if not math.isfinite(yi):
                marks.append((xi, "x" if r["status"] != "ok" else "^", color(controllers, c)))
    if finite:
        lo, hi = min(finite), max(finite)
        if metric != "overshoot" and lo > 0 and hi / lo > 30:
            ax.set_yscale("log")
    top = ax.get_ylim()[1]
    for xi, m, col in marks:
        ax.plot([xi], [top], m, color=col, ms=8, mew=2, clip_on=False,
                label="diverged / failed" if m == "x" else "not settled")
    ax.set_ylim(top=top)
    if log_x:
        from matplotlib.ticker import NullFormatter

        xs = sorted({r[x_key] for r in rows})
        ax.set_xscale("log")
        ticks = [v for v in xs if v in (1, 2, 5, 10, 20, 50, 100, 200, 500)] or [xs[0], xs[-1]]
        ax.set_xticks(ticks, [f"{v:g}" for v in ticks])
        ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_ylabel(f"{METRIC_LABELS[metric]} [{METRIC_UNITS[metric]}]")
    ax.grid(alpha=0.3, which="both")


def speed_figure(rows, controllers, n, payload, path, dpi: int = 110) -> str:
    """The five metrics (worst joint) versus the maneuver speed omega at payload increase ``payload``."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(METRICS), figsize=(3.3 * len(METRICS), 3.9), layout="constrained")
    sel = [r for r in rows if abs(r["payload"] - payload) < 1e-9]
    for ax, m in zip(axes, METRICS):
        _metric_panel(ax, sel, controllers, m, n, "speed", log_x=True)
        ax.set_xlabel(r"$\omega$ [rad/s]")
    fig.suptitle(f"Metrics versus maneuver speed (worst joint), payload +{payload:g} kg")
    _legend(fig)
    return finish_figure(fig, path, dpi)


def payload_figure(rows, controllers, n, speeds, path, dpi: int = 110) -> str:
    """The five metrics (worst joint) versus the payload increase, one row per speed of ``speeds``."""
    plt = _plt()
    fig, axes = plt.subplots(len(speeds), len(METRICS), figsize=(3.3 * len(METRICS), 3.3 * len(speeds) + 0.6),
                             squeeze=False, layout="constrained")
    for i, w in enumerate(speeds):
        sel = [r for r in rows if abs(r["speed"] - w) < 1e-9]
        for ax, m in zip(axes[i], METRICS):
            _metric_panel(ax, sel, controllers, m, n, "payload", log_x=False)
            ax.set_xlabel(r"payload increase $\Delta M_p$ [kg]")
            ax.set_title(rf"$\omega$ = {w:g} rad/s", fontsize="small")
    fig.suptitle("Metrics versus payload (worst joint)")
    _legend(fig)
    return finish_figure(fig, path, dpi)
