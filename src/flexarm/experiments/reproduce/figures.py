"""[experiments] Figures 4-11 and the animation of the reproduction.

Every function writes one file and returns its path; inputs are run outcomes
(:class:`flexarm.experiments.reproduce.runner.RunOutcome`) and the settings, so the
functions can run in worker processes.  A run that diverged is drawn up to the
divergence (its partial result), its legend entry says "diverged at t = ... s"
and a dotted vertical line marks the time; axis limits are taken from the runs
that did not diverge (and from the reference), so a diverging line leaves the
axes instead of flattening the others.
"""

from __future__ import annotations

import math

import numpy as np

from .config import CONTROLLER_LABELS, CONTROLLERS
from . import paper

__all__ = ["comparison_figure", "speed_sweep_figure", "rms_sweep_figure", "error_figure", "payload_figure",
           "animation", "arm_shape", "FIGSIZE"]

FIGSIZE = (12.0, 8.0)
ADJUST = dict(left=0.07, right=0.98, bottom=0.08, top=0.91, wspace=0.2, hspace=0.25)
class _Colors(dict):
    """The paper's controllers C0-C2; other registered controllers by their registry position."""

    def __missing__(self, key):
        from ...control.composite import controller_names

        names = controller_names()
        return f"C{names.index(key) % 10}" if key in names else "C7"


COLORS = _Colors({c: f"C{i}" for i, c in enumerate(CONTROLLERS)})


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
    from ...report.plotting import plot_comparison

    fig, grid = plt.subplots(2, 2, sharex=True, figsize=FIGSIZE)
    fig.subplots_adjust(**ADJUST)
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
        ax.legend(loc="best", fontsize="small")
    for ax in axes[n:]:
        ax.set_xlabel("Time t [s]" + (f" (zoomed: every run diverged; the record is {settings.duration:g} s)"
                                      if xmax < settings.duration else ""))
    if any(o.diverged for o in outcomes.values()):
        fig.subplots_adjust(top=0.87)
    _title(fig, title, outcomes)
    fig.savefig(path, dpi=settings.figure_dpi)
    plt.close(fig)
    return path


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


def _legend_extras(ax, any_div, any_inf):
    from matplotlib.lines import Line2D

    handles, labels = ax.get_legend_handles_labels()
    if any_div:
        handles.append(Line2D([], [], linestyle="none", marker="x", color="0.3", markeredgewidth=1.8))
        labels.append("diverged (no value)")
    if any_inf:
        handles.append(Line2D([], [], linestyle="none", marker="^", color="0.3"))
        labels.append("not settled within the record")
    ax.legend(handles, labels, loc="best", fontsize="small")


def _sweep_panel(ax, rows, name, joint, settings, ylabel, paper_key=None):
    any_div = any_inf = False
    n_finite = 0
    for slot, c in enumerate(settings.controllers):
        x, y, div = _sweep_values(rows, c, name, joint)
        if x.size == 0:
            continue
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
        ax.set_ylim(0, 1)
        ax.set_yticks([])
        ax.text(0.5, 0.5, "no values: every run diverged" if any_div else "no values", transform=ax.transAxes,
                ha="center", va="center", color="0.4", fontsize=12)
    _legend_extras(ax, any_div, any_inf)


def speed_sweep_figure(rows, settings, path) -> str:
    """Fig. 8: settling time and overshoot of theta_1, theta_2 versus omega."""
    plt = _plt()
    fig, grid = plt.subplots(2, 2, figsize=FIGSIZE, layout="constrained")
    _sweep_panel(grid[0, 0], rows, "settling_time", 1, settings, r"Settling time of $\theta_1$ [s]", "settling_time")
    _sweep_panel(grid[0, 1], rows, "settling_time", 2, settings, r"Settling time of $\theta_2$ [s]", "settling_time")
    _sweep_panel(grid[1, 0], rows, "overshoot", 1, settings, r"Overshoot of $\theta_1$ [%]", "overshoot")
    _sweep_panel(grid[1, 1], rows, "overshoot", 2, settings, r"Overshoot of $\theta_2$ [%]", "overshoot")
    for ax, letter in zip(grid.ravel(), "abcd"):
        ax.set_title(f"({letter})")
    fig.suptitle(f"Fig. 8 - settling time ({settings.band:.0%} band) and overshoot vs maneuver speed "
                 f"(initial payload, {settings.duration:g} s runs)")
    fig.savefig(path, dpi=settings.figure_dpi)
    plt.close(fig)
    return path


def rms_sweep_figure(rows, settings, path) -> str:
    """Fig. 9: RMS error (Eq. 16) of theta_1, theta_2 versus omega."""
    plt = _plt()
    fig, grid = plt.subplots(2, 1, figsize=FIGSIZE, layout="constrained", sharex=True)
    _sweep_panel(grid[0], rows, "rms_error", 1, settings, r"RMS error of $\theta_1$ [rad]")
    _sweep_panel(grid[1], rows, "rms_error", 2, settings, r"RMS error of $\theta_2$ [rad]")
    grid[0].set_title("(a)")
    grid[1].set_title("(b)")
    fig.suptitle(f"Fig. 9 - RMS tracking error (the paper's 'MSE', Eq. 16, over {settings.duration:g} s) vs maneuver speed")
    fig.savefig(path, dpi=settings.figure_dpi)
    plt.close(fig)
    return path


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
        ax.legend(loc="best", fontsize="small")
    grid[0].set_title("(a) whole record" if span >= settings.duration else
                      f"(a) up to the last divergence (every run diverged; the record is {settings.duration:g} s)")
    grid[1].set_title(f"(b) initial stage, t <= {spans[1]:.3g} s" + (" (4 pi/omega)" if spans[1] == zoom else ""))
    _title(fig, f"Fig. 10 - tracking error of theta_1 at omega = {w:g} rad/s (initial payload)", outcomes)
    fig.savefig(path, dpi=settings.figure_dpi)
    plt.close(fig)
    return path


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
    for col, c in enumerate(settings.controllers):
        for row, j in enumerate((1, 2)):
            ax = grid[row, col]
            any_div = False
            n_finite = 0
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
                ax.set_ylim(0, 1)
                ax.set_yticks([])
                ax.text(0.5, 0.5, "no values: every run diverged" if any_div else "no values", transform=ax.transAxes,
                        ha="center", va="center", color="0.4", fontsize=11)
            _legend_extras(ax, any_div, False)
    fig.suptitle(f"Fig. 11 - RMS tracking error vs maneuver speed for payload increases {', '.join(f'{p:g}' for p in levels)} kg")
    fig.savefig(path, dpi=settings.figure_dpi)
    plt.close(fig)
    return path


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


def animation(arm, outcomes: dict, settings, path) -> dict:
    """GIF of the omega = fast_speed maneuver, the controllers side by side (matplotlib PillowWriter).

    Returns ``{"path", "magnification", "frames", "frame_step", "fps"}``.
    """
    plt = _plt()
    from matplotlib.colors import to_rgb

    mag = animation_magnification(arm, outcomes)
    reach = sum(link.length for link in arm.links)
    times = np.arange(0.0, settings.animation_duration + 1e-9, settings.animation_frame_step)
    names = list(outcomes)
    fig, axes = plt.subplots(1, len(names), figsize=(4.0 * len(names), 4.4), dpi=90)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.02, top=0.84, wspace=0.05)
    axes = np.atleast_1d(axes)
    first = outcomes[names[0]].result
    final = np.asarray(first.trajectory.final, dtype=float)
    target = arm_shape(arm, arm.configuration(final), 0.0)
    panels = []
    animated = []
    for ax, c in zip(axes, names):
        o = outcomes[c]
        ax.set_xlim(-0.25 * reach, 1.1 * reach)
        ax.set_ylim(-0.25 * reach, 1.1 * reach)
        ax.set_aspect("equal")
        ax.set_axis_off()  # no tick labels: text rendering dominates the cost of a frame
        ax.set_title(_label(c, o), fontsize=10)
        x0, y0 = -0.2 * reach, -0.2 * reach  # 1 m scale bar
        ax.plot([x0, x0 + 1.0], [y0, y0], color="k", linewidth=2)
        ax.text(x0 + 0.5, y0 + 0.03 * reach, "1 m", ha="center", va="bottom", fontsize=9)
        ax.plot([-0.15 * reach, 0.15 * reach], [0, 0], color="0.3", linewidth=1)
        for pts in target:
            ax.plot(pts[:, 0], pts[:, 1], color="0.6", linestyle="--", linewidth=1)
        ax.plot([0], [0], marker="s", color="k", markersize=8)
        rigid = ax.plot([], [], color="0.75", linewidth=1)[0]
        links = [ax.plot([], [], color=COLORS.get(c, "C0"), linewidth=3)[0] for _ in range(arm.n_joints)]
        joints = ax.plot([], [], linestyle="none", marker="o", color="k", markersize=5)[0]
        status = ax.text(0.03, 0.93, "", transform=ax.transAxes, color="red", fontsize=10)
        panels.append((o, rigid, links, joints, status))
        animated += [rigid, *links, joints, status]
    clock = fig.text(0.5, 0.9, "", ha="center", va="bottom", fontsize=11)
    fig.suptitle(f"omega = {settings.fast_speed:g} rad/s maneuver; deflections magnified x{mag:g}; grey: rigid arm "
                 f"(q = 0), dashed: target", fontsize=11, y=0.99)
    animated.append(clock)

    def draw(t):
        clock.set_text(f"t = {t:5.2f} s")
        for o, rigid, links, joints, status in panels:
            r = o.result
            idx = int(np.searchsorted(r.t, t, side="right") - 1)
            idx = max(0, min(idx, r.n_samples - 1))
            x = np.concatenate([r.theta[idx], r.q[idx]])
            shapes = arm_shape(arm, x, mag)
            for line, pts in zip(links, shapes):
                line.set_data(pts[:, 0], pts[:, 1])
            rs = arm_shape(arm, x, 0.0, points=2)
            rigid.set_data(np.concatenate([p[:, 0] for p in rs]), np.concatenate([p[:, 1] for p in rs]))
            joints.set_data([p[0, 0] for p in shapes[1:]] + [shapes[-1][-1, 0]],
                            [p[0, 1] for p in shapes[1:]] + [shapes[-1][-1, 1]])
            status.set_text(f"diverged at t = {o.diverged_at:.3g} s" if o.diverged and t >= r.t[-1] else "")

    colors = ["white", "black", "red", "0.3", "0.6", "0.75"] + [COLORS.get(c, "C0") for c in names]
    writer = _blit_writer(settings.animation_fps, animated, [to_rgb(c) for c in colors])
    with writer.saving(fig, path, dpi=fig.dpi):
        for t in times:
            draw(t)
            writer.grab_frame()
    plt.close(fig)
    return {"path": path, "magnification": mag, "frames": int(len(times)),
            "frame_step": settings.animation_frame_step, "fps": settings.animation_fps}
