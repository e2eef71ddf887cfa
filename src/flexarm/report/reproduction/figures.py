"""[report] Figures 4-11, the first screen's and the stated arm's figures and the animation of the reproduction.

Every function writes one file and returns its path; inputs are run outcomes
(:class:`flexarm.experiments.reproduce.runner.RunOutcome`) and the settings, so the
functions can run in worker processes.  A run that diverged is drawn up to the
divergence (its partial result), its legend entry says "diverged at t = ... s"
and a dotted vertical line marks the time; axis limits are taken from the runs
that did not diverge (and from the reference), so a diverging line leaves the
axes instead of flattening the others.

Layout rules (checked by :func:`layout_problems`, which the tests run on every
figure): legends sit outside every axes (one legend per figure, above or below
the panels), so they never cover data -- the paper's squares included; no text
is clipped by the figure's edge; a panel without any value says so in place of
empty axes.  The animation's frame holds every drawn arm (:func:`animation`).
"""

from __future__ import annotations

import math

import numpy as np

from ...experiments.reproduce import paper
from ...experiments.reproduce.config import CONTROLLER_LABELS, CONTROLLERS

__all__ = ["comparison_figure", "speed_sweep_figure", "rms_sweep_figure", "error_figure", "payload_figure",
           "headline_figure", "stated_arm_figure", "animation", "animation_frames", "arm_shape", "layout_problems",
           "legends_to_figure", "finish_figure", "LAYOUT_KEY", "FIGSIZE"]

FIGSIZE = (12.0, 8.0)
ADJUST = dict(left=0.07, right=0.98, bottom=0.08, top=0.91, wspace=0.2, hspace=0.25)
class _Colors(dict):
    """The paper's controllers C0-C2; other registered controllers by their registry position."""

    def __missing__(self, key):
        from ...control.composite import controller_names

        names = controller_names()
        return f"C{names.index(key) % 10}" if key in names else "C7"


COLORS = _Colors({c: f"C{i}" for i, c in enumerate(CONTROLLERS)})


#: PNG text key under which every figure records the result of :func:`layout_problems` ("ok" or the faults)
LAYOUT_KEY = "flexarm-layout"


def finish_figure(fig, path, dpi) -> str:
    """Check the layout (:func:`layout_problems`), write ``fig`` to ``path`` with the result in the PNG's text
    chunk :data:`LAYOUT_KEY`, and close it."""
    from PIL import Image, PngImagePlugin

    plt = _plt()
    fig.set_dpi(dpi)
    fig.canvas.draw()  # one rendering, checked and then written as it is (what savefig would draw again)
    problems = layout_problems(fig, drawn=True)
    w, h = fig.canvas.get_width_height()
    im = Image.frombuffer("RGBA", (w, h), bytes(fig.canvas.buffer_rgba()), "raw", "RGBA", 0, 1)
    info = PngImagePlugin.PngInfo()
    info.add_text(LAYOUT_KEY, "; ".join(problems) if problems else "ok")
    info.add_text("Software", "flexarm (matplotlib Agg)")
    im.save(path, format="png", pnginfo=info, dpi=(dpi, dpi))
    plt.close(fig)
    return path


def layout_problems(fig, drawn: bool = False) -> list[str]:
    """Layout faults of a figure: a legend overlapping an axes (it could hide data) or another text, text
    outside the figure (clipped).  Empty list when there are none.  ``drawn``: the canvas was just drawn."""
    if not drawn:
        fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    problems = []
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    for leg in legends:
        lb = leg.get_window_extent(renderer)
        for ax in fig.axes:
            if not ax.axison and not ax.lines and not ax.collections:
                continue
            ab = ax.get_window_extent(renderer)
            w = min(lb.x1, ab.x1) - max(lb.x0, ab.x0)
            h = min(lb.y1, ab.y1) - max(lb.y0, ab.y0)
            if w > 0.5 and h > 0.5:
                problems.append(f"legend overlaps the axes {ax.get_title() or ax.get_ylabel()!r}")
    # tick labels are drawn only for ticks inside the view interval; the others keep stale positions
    ticks, shown = set(), []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            log = axis.get_scale() == "log"
            eps = 1e-9 * (abs(np.log(hi / lo)) if log and lo > 0 else abs(hi - lo))
            for tick in list(axis.get_major_ticks()) + list(axis.get_minor_ticks()):
                labels = (tick.label1, tick.label2)
                ticks.update(labels)
                loc = tick.get_loc()
                if loc is None or not ax.axison:
                    continue
                inside = (np.log(lo) - eps <= np.log(loc) <= np.log(hi) + eps) if (log and lo > 0 and loc > 0) \
                    else (lo - eps <= loc <= hi + eps)
                if inside:
                    shown += [lab for lab in labels if lab.get_visible()]
    texts = [t for t in fig.findobj(lambda a: hasattr(a, "get_text") and hasattr(a, "get_window_extent"))
             if t not in ticks and t.get_text() and t.get_visible()] + [t for t in shown if t.get_text()]
    for leg in legends:
        lb = leg.get_window_extent(renderer)
        own = set(leg.findobj())
        for t in texts:
            if t in own:
                continue
            tb = t.get_window_extent(renderer)
            w = min(lb.x1, tb.x1) - max(lb.x0, tb.x0)
            h = min(lb.y1, tb.y1) - max(lb.y0, tb.y0)
            if w > 0.5 and h > 0.5:
                problems.append(f"legend overlaps the text {t.get_text()!r}")
    fb = fig.bbox
    tight = fig.get_tightbbox(renderer).transformed(fig.dpi_scale_trans)
    if tight.x0 < -0.5 or tight.y0 < -0.5 or tight.x1 > fb.width + 0.5 or tight.y1 > fb.height + 0.5:
        problems.append(f"content {tight.bounds} extends beyond the figure (0, 0, {fb.width}, {fb.height}): clipped")
    return problems


def legends_to_figure(fig, where="lower", ncol=None):
    """Move every axes legend of ``fig`` into one figure legend outside the panels (entries merged by label)."""
    handles, labels = [], []
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is None:
            continue
        handles += list(leg.legend_handles)
        labels += [t.get_text() for t in leg.get_texts()]
        leg.remove()
    return _figure_legend(fig, handles, labels, where=where, ncol=ncol)


def _no_values(ax, text):
    """A panel without values: its axes and markers removed, ``text`` in their place."""
    for artist in list(ax.lines) + list(ax.collections) + list(ax.texts):
        artist.remove()
    ax.set_axis_off()
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.35", fontsize=11, wrap=True,
            bbox=dict(boxstyle="round", facecolor="0.96", edgecolor="0.7"))


def _figure_legend(fig, handles, labels, where="lower", ncol=None):
    """One legend for the whole figure, below the panels (constrained layout makes room for it); the
    controllers' entries first."""
    seen = {}
    for h, lab in zip(handles, labels):
        if lab and not lab.startswith("_") and lab not in seen:
            seen[lab] = h
    if not seen:
        return None
    first = tuple(CONTROLLER_LABELS.values())
    seen = dict(sorted(seen.items(), key=lambda kv: 0 if kv[0].startswith(first) else 1))
    if ncol is None:  # as many columns as fit the figure's width (about 15 characters per inch, small font)
        width = fig.get_figwidth() * 15
        ncol = max(1, min(len(seen), 5, int(width // (max(len(k) for k in seen) + 8))))
    return fig.legend(list(seen.values()), list(seen), loc=f"outside {where} center", fontsize="small",
                      ncol=ncol, frameon=False)


def _plt():
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        try:
            matplotlib.use("Agg", force=True)
        except Exception:  # pragma: no cover
            pass
    import matplotlib.pyplot as plt

    return plt


def _label(ctrl, outcome):
    lab = CONTROLLER_LABELS[ctrl]
    if outcome.diverged:
        lab += f" (diverged at t = {outcome.diverged_at:.3g} s)"
    return lab


def _trusted_mask(outcome, all_diverged=False) -> np.ndarray:
    """Samples of a run used for axis limits: all of a finished run; of a diverged one its first quarter
    when other runs finished (so a blow-up does not flatten them), all of it when every run diverged."""
    t = outcome.result.t
    if not outcome.diverged or all_diverged:
        return np.ones(t.size, dtype=bool)
    return t <= 0.25 * outcome.diverged_at


def _trusted(outcome, values, all_diverged=False):
    return np.asarray(values)[_trusted_mask(outcome, all_diverged)]


def _clamp(lim, lo, hi):
    return (max(lim[0], lo), min(lim[1], hi)) if lim else lim


def _limits(chunks, floor=None, pad=0.08):
    vals = [np.asarray(c, float).ravel() for c in chunks if np.size(c)]
    vals = [v[np.isfinite(v)] for v in vals]
    vals = [v for v in vals if v.size]
    if not vals:
        return None
    lo = min(float(v.min()) for v in vals)
    hi = max(float(v.max()) for v in vals)
    if floor is not None:
        lo, hi = min(lo, floor[0]), max(hi, floor[1])
    if hi - lo <= 0:
        hi, lo = hi + 1e-6, lo - 1e-6
    span = hi - lo
    return lo - pad * span, hi + pad * span


def _mark_divergence(ax, outcome, y, color):
    """Dotted line at the divergence time and an x at the last sample (clipped into the axes)."""
    t = outcome.diverged_at
    ax.axvline(t, color=color, linestyle=":", linewidth=1.2)
    lo, hi = ax.get_ylim()
    yy = float(y) if np.isfinite(y) else hi
    yy = min(max(yy, lo + 0.02 * (hi - lo)), hi - 0.02 * (hi - lo))
    ax.plot([t], [yy], marker="x", color=color, markersize=9, markeredgewidth=2, clip_on=False, zorder=5)


NOTE = "diverged runs are drawn up to the divergence (dotted line, x); lines leaving the axes grow without bound"


def _title(fig, title, outcomes):
    if any(o.diverged for o in outcomes.values()):
        title += "\n(" + NOTE + ")"
    fig.suptitle(title)


def _speed_axis(ax):
    """Log speed axis with plain tick labels at 1, 2, 5, 10, 20, 50 ..."""
    from matplotlib.ticker import NullFormatter

    ax.set_xscale("log")
    lo, hi = ax.get_xlim()
    ticks = [v for v in (0.5, 1, 2, 5, 10, 20, 50, 100, 200) if lo <= v <= hi]
    if ticks:
        ax.set_xticks(ticks)
        ax.set_xticklabels([f"{v:g}" for v in ticks])
    ax.xaxis.set_minor_formatter(NullFormatter())


def comparison_figure(outcomes: dict, settings, title: str, path: str, lengths=None) -> str:
    """Figs. 4-7: (a) theta_1, (b) theta_2 with the desired trajectory, (c), (d) tip deflection of links 1, 2.

    ``lengths`` (link lengths, m) bound the deflection axes to +-1.1 link lengths."""
    plt = _plt()
    from ..plotting import plot_comparison

    fig, grid = plt.subplots(2, 2, sharex=True, figsize=FIGSIZE, layout="constrained")
    axes = [grid[0, 0], grid[0, 1], grid[1, 0], grid[1, 1]]
    results = {_label(c, o): o.result for c, o in outcomes.items()}
    plot_comparison(results, axes=axes, desired=False)
    t = np.linspace(0.0, settings.duration, 4001)
    first = next(iter(outcomes.values())).result
    theta_d = first.trajectory.evaluate(t)[0]
    n = theta_d.shape[1]
    every = all(o.diverged for o in outcomes.values())
    a = float(np.max(np.abs(first.trajectory.final)))
    for i in range(n):
        axes[i].plot(t, theta_d[:, i], color="k", linestyle="--", linewidth=1.2, label="Desired")
        lim = _limits([theta_d[:, i]] + [_trusted(o, o.result.theta[:, i], every) for o in outcomes.values()])
        axes[i].set_ylim(*_clamp(lim, -a, 2.0 * a))
        wlim = _limits([_trusted(o, o.result.tip_deflection[:, i], every) for o in outcomes.values()])
        if wlim is None or wlim[1] - wlim[0] < 1e-9:
            wlim = (-1e-3, 1e-3)
        L = lengths[i] if lengths is not None else math.inf
        axes[n + i].set_ylim(*_clamp(wlim, -1.1 * L, 1.1 * L))
    for c, o in outcomes.items():
        if o.diverged:
            for i in range(n):
                _mark_divergence(axes[i], o, o.result.theta[-1, i], COLORS[c])
                _mark_divergence(axes[n + i], o, o.result.tip_deflection[-1, i], COLORS[c])
    xmax = _time_span(outcomes, settings.duration)
    for ax in axes:
        ax.set_xlim(0.0, xmax)
        ax.grid(True, alpha=0.3)
        if ax.get_legend() is not None:
            ax.get_legend().remove()
    for ax in axes[n:]:
        ax.set_xlabel("Time t [s]" + (f" (zoomed: every run diverged; the record is {settings.duration:g} s)"
                                      if xmax < settings.duration else ""))
    _title(fig, title, outcomes)
    _figure_legend(fig, *axes[0].get_legend_handles_labels())
    return finish_figure(fig, path, settings.figure_dpi)


def headline_figure(slow: dict, fast: dict, settings, path: str) -> str:
    """The report's first figure: theta_1, theta_2 of the three controllers at the slow and the fast speed.

    ``slow``, ``fast``: ``{controller: RunOutcome}`` of Figs. 4 and 6 (initial payload).  Small (6.4 x 4.3 in),
    for the top of the report next to the headline table.
    """
    plt = _plt()
    fig, grid = plt.subplots(2, 2, figsize=(6.4, 4.3), layout="constrained", sharey="col")
    for row, (outcomes, speed) in enumerate(((slow, settings.slow_speed), (fast, settings.fast_speed))):
        every = all(o.diverged for o in outcomes.values())
        first = next(iter(outcomes.values())).result
        xmax = _time_span(outcomes, settings.duration)
        t = np.linspace(0.0, xmax, 2001)
        theta_d = first.trajectory.evaluate(t)[0]
        a = float(np.max(np.abs(first.trajectory.final)))
        for j in range(2):
            ax = grid[row, j]
            for c, o in outcomes.items():
                r = o.result
                ax.plot(r.t, r.theta[:, j], color=COLORS[c], linewidth=1.3, label=_label(c, o) if row == 0 else
                        CONTROLLER_LABELS[c])
            ax.plot(t, theta_d[:, j], color="k", linestyle="--", linewidth=1.0, label="desired")
            lim = _limits([theta_d[:, j]] + [_trusted(o, o.result.theta[:, j], every) for o in outcomes.values()])
            ax.set_ylim(*_clamp(lim, -a, 2.0 * a))
            for c, o in outcomes.items():
                if o.diverged:
                    _mark_divergence(ax, o, o.result.theta[-1, j], COLORS[c])
            ax.set_xlim(0.0, xmax)
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=8)
            ax.set_title(rf"$\theta_{j + 1}$, $\omega$ = {speed:g} rad/s", fontsize=9)
            if row == 1:
                ax.set_xlabel("t [s]", fontsize=8)
            if j == 0:
                ax.set_ylabel("rad", fontsize=8)
    _figure_legend(fig, *grid[0, 0].get_legend_handles_labels(), where="upper", ncol=4)
    return finish_figure(fig, path, settings.figure_dpi)


def stated_arm_figure(growth: dict, outcomes: dict, settings, path: str, case: str = "liu2018") -> str:
    """The section on the paper's stated arm: (top) the growing mode of each loop, (bottom) its maneuver run.

    ``growth``: ``{controller: growth_run(...) dict}`` -- the envelope of the largest tip deflection of the
    loop at rest from a 1e-9 m seed on a log scale, with the predicted ``seed exp(sigma t)`` of the linearised
    sampled loop and the fit window.  ``outcomes``: ``{controller: RunOutcome}`` of the omega = slow_speed
    maneuver, joint angles up to the divergence.
    """
    plt = _plt()
    from matplotlib.ticker import MaxNLocator

    names = [c for c in CONTROLLERS if c in growth or c in outcomes]
    fig, grid = plt.subplots(2, len(names), figsize=FIGSIZE, layout="constrained", squeeze=False)
    for k, c in enumerate(names):
        ax = grid[0, k]
        g = growth.get(c)
        if g is None or not g["t"]:
            _no_values(ax, f"{CONTROLLER_LABELS[c]}: no growth run")
        else:
            t = np.asarray(g["t"])
            env = np.asarray(g["envelope"], dtype=float)
            ok = np.isfinite(env) & (env > 0)
            ax.semilogy(t[ok], env[ok], color="C0", linewidth=1.3, label="simulation: largest |tip deflection|")
            sigma = g["predicted_rate"]
            if g["fit_window"]:
                t0, t1 = g["fit_window"]
                ax.axvspan(t0, t1, color="0.85", zorder=0, label="fit window")
                e0 = float(np.interp(t0, t, env))
            else:
                t0, e0 = 0.0, g["seed"]
            tt = np.linspace(0.0, float(t[-1]), 400)
            pred = e0 * np.exp(np.clip(sigma * (tt - t0), -700, 700))
            keep = (pred <= 10.0) & (pred >= 0.1 * g["seed"])
            ax.semilogy(tt[keep], pred[keep], color="k", linestyle="--", linewidth=1.0,
                        label="linear prediction: slope sigma of the linearised sampled loop")
            fit = g["fitted_rate"]
            fit_txt = "—" if fit is None or not np.isfinite(fit) else f"{fit:.4g}"
            ax.set_title(f"({'abc'[k]}) {CONTROLLER_LABELS[c]}: growth rate sigma\n{sigma:.4g} 1/s predicted, "
                         f"{fit_txt} 1/s fitted\n(mode at {g['predicted_frequency']:.4g} rad/s)", fontsize=10)
            ax.set_xlabel("Time t [s], at rest at the target")
            ax.xaxis.set_major_locator(MaxNLocator(5))
            if g["diverged_at"] is not None:
                ax.set_xlim(0.0, 1.05 * g["diverged_at"])
            ax.grid(True, which="both", alpha=0.3)
        if k == 0:
            ax.set_ylabel("Largest tip deflection [m]")
        ax = grid[1, k]
        o = outcomes.get(c)
        if o is None:
            _no_values(ax, f"{CONTROLLER_LABELS[c]}: no maneuver run")
            continue
        r = o.result
        xmax = float(min(settings.duration, 1.25 * o.diverged_at)) if o.diverged else settings.duration
        t = np.linspace(0.0, xmax, 2001)
        theta_d = r.trajectory.evaluate(t)[0]
        a = float(np.max(np.abs(r.trajectory.final)))
        for j in range(r.n_joints):
            ax.plot(r.t, r.theta[:, j], color=f"C{j}", linewidth=1.3, label=rf"$\theta_{j + 1}$")
            ax.plot(t, theta_d[:, j], color=f"C{j}", linestyle="--", linewidth=1.0, label=rf"$\theta_{{d{j + 1}}}$")
        lim = _limits([theta_d] + [_trusted(o, r.theta, True)])
        ax.set_ylim(*_clamp(lim, -a, 2.0 * a))
        if o.diverged:
            ax.axvline(o.diverged_at, color="C3", linestyle=":", linewidth=1.2, label="divergence")
        ax.set_xlim(0.0, xmax)
        ax.grid(True, alpha=0.3)
        ax.set_title(f"({'def'[k]}) {CONTROLLER_LABELS[c]}, omega = {r.trajectory.speed[0]:g} rad/s:\n"
                     + (f"diverged at t = {o.diverged_at:.3g} s" if o.diverged else "finished"), fontsize=10)
        ax.set_xlabel("Time t [s]")
        ax.xaxis.set_major_locator(MaxNLocator(5))
        if k == 0:
            ax.set_ylabel("Joint angle [rad]")
    handles, labels = [], []
    for ax in grid.ravel():
        h, lab = ax.get_legend_handles_labels()
        handles += h
        labels += lab
    fig.suptitle(f"The paper's stated arm ({case}) with the paper's settings: the growing mode (top), the "
                 f"maneuver up to the divergence (bottom)")
    _figure_legend(fig, handles, labels, where="lower", ncol=4)
    return finish_figure(fig, path, settings.figure_dpi)


def _time_span(outcomes, duration):
    """The whole record, or (when every run diverged) up to just after the last divergence."""
    if all(o.diverged for o in outcomes.values()):
        last = max(o.diverged_at for o in outcomes.values())
        return float(min(duration, max(1.25 * last, 0.02)))
    return float(duration)


def _grid_markers(ax, x, y, diverged, color, slot):
    """Diverged points as x at the bottom of the axes, unsettled (inf) as ^ at the top."""
    import matplotlib.transforms as mtransforms

    trans = mtransforms.blended_transform_factory(ax.transData, ax.transAxes)
    x = np.asarray(x)
    if np.any(diverged):
        ax.plot(x[diverged], np.full(int(np.sum(diverged)), 0.03 + 0.035 * slot), linestyle="none", marker="x",
                color=color, markersize=7, markeredgewidth=1.8, transform=trans, clip_on=False)
    inf = np.isinf(y) & ~diverged
    if np.any(inf):
        ax.plot(x[inf], np.full(int(np.sum(inf)), 0.97 - 0.035 * slot), linestyle="none", marker="^", color=color,
                markersize=7, transform=trans, clip_on=False)


def _sweep_values(rows, ctrl, name, joint, payload=0.0):
    sel = [r for r in rows if r["controller"] == ctrl and abs(r["payload"] - payload) < 1e-9]
    sel.sort(key=lambda r: r["speed"])
    x = np.array([r["speed"] for r in sel])
    div = np.array([r["status"] == "diverged" for r in sel], dtype=bool)
    y = np.array([np.nan if r[f"{name}_{joint}"] is None else r[f"{name}_{joint}"] for r in sel], dtype=float)
    if name in ("settling_time", "vibration_decay_time"):
        y = np.where(np.isnan(y) & ~div, np.inf, y)
    return x, y, div


def _legend_extras(axes, any_div, any_inf):
    """Legend entries of every panel in ``axes`` plus the marker keys (diverged, not settled)."""
    from matplotlib.lines import Line2D

    handles, labels = [], []
    for ax in axes:
        h, lab = ax.get_legend_handles_labels()
        handles += h
        labels += lab
    if any_div:
        handles.append(Line2D([], [], linestyle="none", marker="x", color="0.3", markeredgewidth=1.8))
        labels.append("diverged (no value)")
    if any_inf:
        handles.append(Line2D([], [], linestyle="none", marker="^", color="0.3"))
        labels.append("not settled within the record")
    return handles, labels


def _sweep_panel(ax, rows, name, joint, settings, ylabel, paper_key=None):
    """One panel of Figs. 8-9; returns ``(any diverged, any not settled)`` for the figure's legend."""
    any_div = any_inf = False
    n_finite = 0
    n_runs = 0
    t_div = []
    for slot, c in enumerate(settings.controllers):
        x, y, div = _sweep_values(rows, c, name, joint)
        if x.size == 0:
            continue
        n_runs += x.size
        t_div += [r["diverged_at"] for r in rows if r["controller"] == c and r["status"] == "diverged"
                  and abs(r["payload"]) < 1e-9]
        yy = np.where(np.isfinite(y), y, np.nan)
        n_finite += int(np.sum(np.isfinite(yy)))
        ax.plot(x, yy, marker="o", markersize=3.5, color=COLORS[c], label=CONTROLLER_LABELS[c])
        _grid_markers(ax, x, y, div, COLORS[c], slot)
        any_div |= bool(np.any(div))
        any_inf |= bool(np.any(np.isinf(y) & ~div))
        if paper_key:
            for w in (settings.slow_speed, settings.fast_speed):
                v = paper.PERFORMANCE.get((w, c), {}).get(paper_key, (None, None))[joint - 1]
                if v is not None:
                    ax.plot([w], [v], marker="s", markersize=9, markerfacecolor="none", markeredgecolor=COLORS[c],
                            markeredgewidth=1.5, linestyle="none",
                            label="paper (sections 4.2-4.3)" if c == "pd" and w == settings.slow_speed else None)
    _speed_axis(ax)
    ax.set_xlabel(r"Maneuver speed $\omega$ [rad/s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    if n_finite == 0:
        _no_values(ax, f"{ylabel}: no values.\n" + (
            f"All {n_runs} runs of this panel diverged\n(t = {min(t_div):.3g} to {max(t_div):.3g} s)."
            if any_div and t_div else "No run of this panel finished."))
        any_div = False
    return any_div, any_inf


def speed_sweep_figure(rows, settings, path) -> str:
    """Fig. 8: settling time and overshoot of theta_1, theta_2 versus omega."""
    plt = _plt()
    fig, grid = plt.subplots(2, 2, figsize=FIGSIZE, layout="constrained")
    flags = [_sweep_panel(grid[0, 0], rows, "settling_time", 1, settings, r"Settling time of $\theta_1$ [s]",
                          "settling_time"),
             _sweep_panel(grid[0, 1], rows, "settling_time", 2, settings, r"Settling time of $\theta_2$ [s]",
                          "settling_time"),
             _sweep_panel(grid[1, 0], rows, "overshoot", 1, settings, r"Overshoot of $\theta_1$ [%]", "overshoot"),
             _sweep_panel(grid[1, 1], rows, "overshoot", 2, settings, r"Overshoot of $\theta_2$ [%]", "overshoot")]
    for ax, letter in zip(grid.ravel(), "abcd"):
        ax.set_title(f"({letter})")
    fig.suptitle(f"Fig. 8 - settling time ({settings.band:.0%} band) and overshoot vs maneuver speed "
                 f"(initial payload, {settings.duration:g} s runs)")
    _figure_legend(fig, *_legend_extras(grid.ravel(), any(f[0] for f in flags), any(f[1] for f in flags)),
                   where="lower")
    return finish_figure(fig, path, settings.figure_dpi)


def rms_sweep_figure(rows, settings, path) -> str:
    """Fig. 9: RMS error (Eq. 16) of theta_1, theta_2 versus omega."""
    plt = _plt()
    fig, grid = plt.subplots(2, 1, figsize=FIGSIZE, layout="constrained", sharex=True)
    flags = [_sweep_panel(grid[0], rows, "rms_error", 1, settings, r"RMS error of $\theta_1$ [rad]"),
             _sweep_panel(grid[1], rows, "rms_error", 2, settings, r"RMS error of $\theta_2$ [rad]")]
    grid[0].set_title("(a)")
    grid[1].set_title("(b)")
    fig.suptitle(f"Fig. 9 - RMS tracking error (the paper's 'MSE', Eq. 16, over {settings.duration:g} s) vs maneuver speed")
    _figure_legend(fig, *_legend_extras(grid.ravel(), any(f[0] for f in flags), any(f[1] for f in flags)),
                   where="lower")
    return finish_figure(fig, path, settings.figure_dpi)


def error_figure(outcomes: dict, settings, path) -> str:
    """Fig. 10: tracking error of theta_1 at omega = error_speed; (a) whole record, (b) initial stage."""
    plt = _plt()
    fig, grid = plt.subplots(2, 1, figsize=FIGSIZE, layout="constrained")
    w = settings.error_speed
    zoom = 4.0 * math.pi / w
    span = _time_span(outcomes, settings.duration)
    every = all(o.diverged for o in outcomes.values())
    a = float(np.max(np.abs(next(iter(outcomes.values())).result.trajectory.final)))
    spans = (span, min(zoom, span) if span < settings.duration else zoom)
    for ax, xmax in zip(grid, spans):
        chunks = []
        for c, o in outcomes.items():
            r = o.result
            e = r.theta_d[:, 0] - r.theta[:, 0]
            ax.plot(r.t, e, color=COLORS[c], label=_label(c, o))
            chunks.append(e[(r.t <= xmax) & _trusted_mask(o, every)])
        lim = _clamp(_limits(chunks), -2.0 * a, 2.0 * a)
        if lim:
            ax.set_ylim(*lim)
        for c, o in outcomes.items():
            if o.diverged and o.diverged_at <= xmax:
                r = o.result
                _mark_divergence(ax, o, r.theta_d[-1, 0] - r.theta[-1, 0], COLORS[c])
        ax.axvline(math.pi / w, color="k", linestyle="--", linewidth=1, label=r"end of desired maneuver ($\pi/\omega$)")
        ax.set_xlim(0, xmax)
        ax.set_xlabel("Time t [s]")
        ax.set_ylabel(r"$\theta_{d1} - \theta_1$ [rad]")
        ax.grid(True, alpha=0.3)
    grid[0].set_title("(a) whole record" if span >= settings.duration else
                      f"(a) up to the last divergence (every run diverged; the record is {settings.duration:g} s)")
    grid[1].set_title(f"(b) initial stage, t <= {spans[1]:.3g} s" + (" (4 pi/omega)" if spans[1] == zoom else ""))
    _title(fig, f"Fig. 10 - tracking error of theta_1 at omega = {w:g} rad/s (initial payload)", outcomes)
    _figure_legend(fig, *grid[0].get_legend_handles_labels())
    return finish_figure(fig, path, settings.figure_dpi)


def payload_figure(rows, settings, path) -> str:
    """Fig. 11: RMS error of theta_1 (top) and theta_2 (bottom) versus omega, one line per payload level."""
    plt = _plt()
    import matplotlib as mpl

    ncols = max(1, len(settings.controllers))  # one column per controller (the paper's three, or any set)
    fig, grid = plt.subplots(2, ncols, figsize=(FIGSIZE[0] * max(3, ncols) / 3, FIGSIZE[1]), layout="constrained",
                             sharex=True, squeeze=False)
    levels = settings.payload_levels
    cmap = mpl.colormaps["viridis"]
    colors = {p: cmap(0.9 * k / max(1, len(levels) - 1)) for k, p in enumerate(levels)}
    any_div_fig = False
    for col, c in enumerate(settings.controllers):
        for row, j in enumerate((1, 2)):
            ax = grid[row, col]
            any_div = False
            n_finite = 0
            t_div = [r["diverged_at"] for r in rows if r["controller"] == c and r["status"] == "diverged"]
            for slot, p in enumerate(levels):
                x, y, div = _sweep_values(rows, c, "rms_error", j, payload=p)
                if x.size == 0:
                    continue
                n_finite += int(np.sum(np.isfinite(y)))
                ax.plot(x, np.where(np.isfinite(y), y, np.nan), marker="o", markersize=3.5, color=colors[p],
                        label=f"ΔM = {p:g} kg")
                _grid_markers(ax, x, y, div, colors[p], slot)
                any_div |= bool(np.any(div))
            _speed_axis(ax)
            ax.grid(True, which="both", alpha=0.3)
            ax.set_title(f"({'abcdefghijklmnopqrstuvwxyz'[(row * ncols + col) % 26]}) {CONTROLLER_LABELS[c]}, " + (r"$\theta_1$" if j == 1 else r"$\theta_2$"))
            if row == 1:
                ax.set_xlabel(r"Maneuver speed $\omega$ [rad/s]")
            if col == 0:
                ax.set_ylabel(f"RMS error of theta_{j} [rad]")
            if n_finite == 0:
                _no_values(ax, f"{CONTROLLER_LABELS[c]}, RMS error of theta_{j}: no values.\n"
                           + (f"All its runs diverged\n(t = {min(t_div):.3g} to {max(t_div):.3g} s)."
                              if any_div and t_div else "No run finished."))
            else:
                any_div_fig = any_div_fig or any_div
    fig.suptitle(f"Fig. 11 - RMS tracking error vs maneuver speed for payload increases {', '.join(f'{p:g}' for p in levels)} kg")
    _figure_legend(fig, *_legend_extras(grid.ravel(), any_div_fig, False), where="lower", ncol=len(levels) + 1)
    return finish_figure(fig, path, settings.figure_dpi)


# --------------------------------------------------------------------------- animation
def arm_shape(arm, x, magnification: float = 1.0, points: int = 25) -> list[np.ndarray]:
    """Centre lines of the links, one ``(points, 2)`` array per link, in the base frame (m).

    Drawn from the state with its modal coordinates multiplied by
    ``magnification``: link i starts at the tip of link i-1
    (:meth:`FlexibleArm.tip_positions`), its frame is rotated by
    ``alpha_i = theta_1 + ... + theta_i + sum_{k<i} w_k'(l_k)`` and a point at
    ``s`` sits at ``o_i + R(alpha_i) [s, w_i(s)]`` with ``w_i`` from the mode
    shapes (:meth:`FlexibleArm.deflection`).  The last point of link i is
    ``arm.tip_positions(x_magnified)[i]``.
    """
    x = np.array(x, dtype=float)
    n = arm.n_joints
    x[n:] *= magnification
    a = arm.arrays
    tips = arm.tip_positions(x)
    shapes = []
    alpha = 0.0
    origin = np.zeros(2)
    for i in range(n):
        alpha += x[i]
        length = arm.links[i].length
        s = np.linspace(0.0, length, points)
        w = arm.deflection(i, x, s)
        c, sn = math.cos(alpha), math.sin(alpha)
        pts = np.column_stack([origin[0] + c * s - sn * w, origin[1] + sn * s + c * w])
        shapes.append(pts)
        o, m = a.off[i], a.nmodes[i]
        alpha += float(a.slope[i, :m] @ x[o:o + m])
        origin = tips[i]
    return shapes


def _nice(v):
    """Largest of 1, 2, 5 x 10^k not above v (>= 1)."""
    if not np.isfinite(v) or v <= 1:
        return 1.0
    k = math.floor(math.log10(v))
    for m in (5, 2, 1):
        if m * 10**k <= v:
            return float(m * 10**k)
    return float(10**k)


def animation_magnification(arm, outcomes: dict, target_fraction: float = 0.12) -> float:
    """Factor that makes the largest tip deflection (of finished runs, else of the first quarter of diverged ones)
    about ``target_fraction`` of the arm's reach, rounded down to 1, 2, 5 x 10^k."""
    reach = sum(link.length for link in arm.links)
    peaks = [float(np.max(np.abs(_trusted(o, o.result.tip_deflection)))) if o.result.n_samples else 0.0
             for o in outcomes.values()]
    ok = [float(np.max(np.abs(o.result.tip_deflection))) for o in outcomes.values() if not o.diverged]
    peak = max(ok) if ok else max(peaks + [0.0])
    if peak <= 0:
        return 1.0
    return _nice(target_fraction * reach / peak)


def _blit_writer(fps, animated, palette_colors):
    """A matplotlib PillowWriter that redraws only the ``animated`` artists over a cached background
    and maps every frame onto one palette (the GIF then needs no per-frame quantisation)."""
    from matplotlib.animation import PillowWriter
    from PIL import Image

    class BlitPillowWriter(PillowWriter):
        def setup(self, fig, outfile, dpi=None):
            super().setup(fig, outfile, dpi=fig.dpi)
            self._background = None
            self._palette = None

        def grab_frame(self, **savefig_kwargs):
            canvas = self.fig.canvas
            if self._background is None:
                for a in animated:
                    a.set_visible(False)
                canvas.draw()
                self._background = canvas.copy_from_bbox(self.fig.bbox)
                for a in animated:
                    a.set_visible(True)
            canvas.restore_region(self._background)
            for a in animated:
                (a.axes or self.fig).draw_artist(a)
            w, h = canvas.get_width_height()
            im = Image.frombuffer("RGBA", (w, h), bytes(canvas.buffer_rgba()), "raw", "RGBA", 0, 1).convert("RGB")
            if self._palette is None:
                # palette from the first frame plus swatches of every colour that can appear later
                swatch = Image.new("RGB", (len(palette_colors) * 8, 8))
                for k, c in enumerate(palette_colors):
                    swatch.paste(tuple(int(255 * v) for v in c[:3]), (8 * k, 0, 8 * k + 8, 8))
                sample = Image.new("RGB", (w, h + 8), "white")
                sample.paste(im, (0, 0))
                sample.paste(swatch, (0, h))
                self._palette = sample.quantize(colors=96, method=Image.Quantize.MEDIANCUT)
            self._frames.append(im.quantize(palette=self._palette, dither=Image.Dither.NONE))

    return BlitPillowWriter(fps=fps)


def animation_frames(arm, outcomes: dict, settings, magnification: float) -> dict:
    """Every frame of the animation, computed before drawing, and the frame (axes limits) that holds them.

    Returns ``{"times", "shapes": {controller: [per frame: list of (points, 2) link centre lines]},
    "rigid": {...: [per frame: (2 n + ..., 2)]}, "frozen": {controller: time or None}, "limits": (lo, hi)}``.
    The limits (the same for x and y, and for every panel) hold the target configuration and every drawn
    arm, with a margin.  A diverged run is drawn up to its last sample, and frozen earlier -- at its last frame
    within ``1.6 x`` the reach of the base -- if its magnified deflection leaves that disc; ``frozen`` says when.
    """
    reach = sum(link.length for link in arm.links)
    times = np.arange(0.0, settings.animation_duration + 1e-9, settings.animation_frame_step)
    bound = 1.6 * reach
    shapes, rigid, frozen = {}, {}, {}
    for c, o in outcomes.items():
        r = o.result
        sh, rg = [], []
        stop = None
        for t in times:
            idx = int(np.searchsorted(r.t, t, side="right") - 1)
            idx = max(0, min(idx, r.n_samples - 1))
            x = np.concatenate([r.theta[idx], r.q[idx]])
            frame = arm_shape(arm, x, magnification)
            inside = all(np.all(np.isfinite(p)) and float(np.max(np.hypot(p[:, 0], p[:, 1]))) <= bound for p in frame)
            if stop is None and not inside and sh:
                stop = float(r.t[idx])
            if stop is not None:
                sh.append(sh[-1])
                rg.append(rg[-1])
                continue
            sh.append(frame)
            rs = arm_shape(arm, x, 0.0, points=2)
            rg.append(np.concatenate(rs))
        shapes[c], rigid[c], frozen[c] = sh, rg, stop
    final = np.asarray(next(iter(outcomes.values())).result.trajectory.final, dtype=float)
    target = arm_shape(arm, arm.configuration(final), 0.0)
    pts = [np.concatenate(target), np.zeros((1, 2))]
    for c in outcomes:
        pts += [np.concatenate(f) for f in shapes[c]]
    allp = np.concatenate(pts)
    lo = float(min(allp[:, 0].min(), allp[:, 1].min(), -0.25 * reach))
    hi = float(max(allp[:, 0].max(), allp[:, 1].max(), 1.1 * reach))
    pad = 0.06 * (hi - lo)
    return {"times": times, "shapes": shapes, "rigid": rigid, "frozen": frozen, "target": target,
            "limits": (lo - pad, hi + pad)}


def animation(arm, outcomes: dict, settings, path) -> dict:
    """GIF of the omega = fast_speed maneuver, the controllers side by side (matplotlib PillowWriter).

    Returns ``{"path", "magnification", "frames", "frame_step", "fps", "limits", "frozen"}``: the axes
    limits (m, the same for x and y) hold every drawn arm (:func:`animation_frames`).
    """
    plt = _plt()
    from matplotlib.colors import to_rgb
    from matplotlib.patches import Rectangle

    mag = animation_magnification(arm, outcomes)
    frames = animation_frames(arm, outcomes, settings, mag)
    lo, hi = frames["limits"]
    span = hi - lo
    times = frames["times"]
    names = list(outcomes)
    fig, axes = plt.subplots(1, len(names), figsize=(4.0 * len(names), 4.4), dpi=90)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.02, top=0.84, wspace=0.05)
    axes = np.atleast_1d(axes)
    panels = []
    animated = []
    for ax, c in zip(axes, names):
        o = outcomes[c]
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        ax.set_aspect("equal")
        ax.set_axis_off()  # no tick labels: text rendering dominates the cost of a frame
        ax.add_patch(Rectangle((lo, lo), span, span, fill=False, edgecolor="0.8", linewidth=1))
        ax.set_title(_label(c, o), fontsize=10)
        x0, y0 = lo + 0.05 * span, lo + 0.05 * span  # 1 m scale bar
        ax.plot([x0, x0 + 1.0], [y0, y0], color="k", linewidth=2)
        ax.text(x0 + 0.5, y0 + 0.02 * span, "1 m", ha="center", va="bottom", fontsize=9)
        ax.plot([-0.08 * span, 0.08 * span], [0, 0], color="0.3", linewidth=1)
        for pts in frames["target"]:
            ax.plot(pts[:, 0], pts[:, 1], color="0.6", linestyle="--", linewidth=1)
        ax.plot([0], [0], marker="s", color="k", markersize=8)
        rigid = ax.plot([], [], color="0.75", linewidth=1)[0]
        links = [ax.plot([], [], color=COLORS.get(c, "C0"), linewidth=3)[0] for _ in range(arm.n_joints)]
        joints = ax.plot([], [], linestyle="none", marker="o", color="k", markersize=5)[0]
        status = ax.text(0.03, 0.93, "", transform=ax.transAxes, color="red", fontsize=10)
        panels.append((c, o, rigid, links, joints, status))
        animated += [rigid, *links, joints, status]
    clock = fig.text(0.5, 0.9, "", ha="center", va="bottom", fontsize=11)
    fig.suptitle(f"omega = {settings.fast_speed:g} rad/s maneuver; deflections magnified x{mag:g}; grey: rigid arm "
                 f"(q = 0), dashed: target", fontsize=11, y=0.99)
    animated.append(clock)

    def draw(k, t):
        clock.set_text(f"t = {t:5.2f} s")
        for c, o, rigid, links, joints, status in panels:
            shapes = frames["shapes"][c][k]
            for line, pts in zip(links, shapes):
                line.set_data(pts[:, 0], pts[:, 1])
            rs = frames["rigid"][c][k]
            rigid.set_data(rs[:, 0], rs[:, 1])
            joints.set_data([p[0, 0] for p in shapes[1:]] + [shapes[-1][-1, 0]],
                            [p[0, 1] for p in shapes[1:]] + [shapes[-1][-1, 1]])
            stop = frames["frozen"][c]
            if stop is not None and t >= stop:
                status.set_text(f"diverged at t = {o.diverged_at:.3g} s (frozen: out of frame)")
            elif o.diverged and t >= o.result.t[-1]:
                status.set_text(f"diverged at t = {o.diverged_at:.3g} s")
            else:
                status.set_text("")

    colors = ["white", "black", "red", "0.3", "0.6", "0.75", "0.8"] + [COLORS.get(c, "C0") for c in names]
    writer = _blit_writer(settings.animation_fps, animated, [to_rgb(c) for c in colors])
    with writer.saving(fig, path, dpi=fig.dpi):
        for k, t in enumerate(times):
            draw(k, t)
            writer.grab_frame()
    plt.close(fig)
    return {"path": path, "magnification": mag, "frames": int(len(times)),
            "frame_step": settings.animation_frame_step, "fps": settings.animation_fps,
            "limits": [float(lo), float(hi)], "frozen": frames["frozen"]}
