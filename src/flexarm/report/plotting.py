"""[report] Matplotlib figures of simulation results.

Functions return a :class:`matplotlib.figure.Figure` and never call
``plt.show()``.  ``matplotlib.pyplot`` is imported lazily inside the
functions and the backend is never changed here, so the library works on
headless machines (matplotlib falls back to Agg) and honours ``MPLBACKEND``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from flexarm.simulation.results import SimulationResult

__all__ = ["plot_result", "plot_comparison"]


def _is_axes(obj: Any) -> bool:
    from matplotlib.axes import Axes

    return isinstance(obj, Axes)


def _axes_list(ax: Any, count: int, name: str) -> list["Axes"]:
    """Normalise ``ax`` to a flat list of ``count`` Axes."""
    flat = list(np.ravel(np.asarray(ax, dtype=object)))
    if len(flat) != count or not all(_is_axes(a) for a in flat):
        raise ValueError(
            f"{name} must be None or a sequence of {count} matplotlib Axes; "
            f"got {len(flat)} object(s)"
        )
    return flat


def _plot_angles(ax: "Axes", result: "SimulationResult") -> None:
    colors = [f"C{i % 10}" for i in range(result.n_joints)]
    for i in range(result.n_joints):
        ax.plot(result.t, result.theta[:, i], color=colors[i], label=rf"$\theta_{{{i + 1}}}$")
        ax.plot(
            result.t,
            result.theta_d[:, i],
            color=colors[i],
            linestyle="--",
            label=rf"$\theta_{{d{i + 1}}}$",
        )
    ax.set_ylabel("Joint angle [rad]")
    ax.legend(loc="best", fontsize="small")


def plot_result(result: "SimulationResult", ax: Any = None) -> "Figure":
    """Overview figure of one simulation.

    Panels (top to bottom): joint angles (solid) with the desired
    trajectories (dashed), tip deflection of every link, and total joint
    torques ``tau_s + tau_f``.  With ``n`` joints the panels contain ``2n``,
    ``n`` and ``n`` lines.

    Parameters
    ----------
    result : SimulationResult
        Result to plot.
    ax : matplotlib Axes or sequence of 3 Axes, optional
        ``None`` creates a new figure with three vertically stacked panels
        sharing the time axis; a single Axes receives only the joint-angle
        panel; three Axes receive the three panels.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if ax is None:
        import matplotlib.pyplot as plt

        fig, axes_arr = plt.subplots(3, 1, sharex=True, figsize=(7.0, 8.0), layout="constrained")
        axes = list(axes_arr)
    elif _is_axes(ax):
        _plot_angles(ax, result)
        ax.set_xlabel("Time [s]")
        ax.set_title(result.controller)
        return ax.figure
    else:
        axes = _axes_list(ax, 3, "ax")
        fig = axes[0].figure

    _plot_angles(axes[0], result)
    axes[0].set_title(result.controller)
    for i in range(result.n_joints):
        axes[1].plot(result.t, result.tip_deflection[:, i], label=f"link {i + 1}")
    axes[1].set_ylabel("Tip deflection [m]")
    axes[1].legend(loc="best", fontsize="small")
    tau = result.tau
    for i in range(result.n_joints):
        axes[2].plot(result.t, tau[:, i], label=rf"$\tau_{{{i + 1}}}$")
    axes[2].set_ylabel("Torque [N m]")
    axes[2].set_xlabel("Time [s]")
    axes[2].legend(loc="best", fontsize="small")
    return fig


def plot_comparison(
    results: Mapping[str, "SimulationResult"],
    axes: Sequence["Axes"] | None = None,
    *,
    desired: bool = True,
) -> "Figure":
    """Compare controllers in the layout of Figs. 4-7 of the paper.

    For ``n`` joints the figure has two rows of ``n`` panels: row 1 shows
    ``theta_i`` of every controller with the desired trajectory, row 2 the
    tip deflection of link ``i``.  For the paper's two-link arm this is
    (a) theta_1, (b) theta_2, (c) tip deflection of link 1, (d) of link 2.
    Each angle panel holds one line per controller plus one dashed black
    "Desired" line (raw ``theta_d`` of the first result); each deflection
    panel holds one line per controller.

    Parameters
    ----------
    results : mapping of str to SimulationResult
        Controller name (used as line label) -> result.  All results must
        have the same number of joints.
    axes : sequence of 2n Axes, optional
        Target axes in the order (a), (b), ..., i.e. angles of joints
        1..n followed by deflections of links 1..n.  A new figure is created
        if omitted.
    desired : bool, default True
        Draw the desired trajectory in the angle panels.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        If ``results`` is empty or the results have different numbers of
        joints.
    """
    if not isinstance(results, Mapping) or len(results) == 0:
        raise ValueError("results must be a non-empty dict of name -> SimulationResult")
    items = list(results.items())
    n = items[0][1].n_joints
    for name, res in items:
        if res.n_joints != n:
            raise ValueError(
                f"results[{name!r}] has {res.n_joints} joints; all results must have {n}"
            )

    if axes is None:
        import matplotlib.pyplot as plt

        fig, grid = plt.subplots(
            2, n, sharex=True, figsize=(5.0 * n, 6.5), squeeze=False, layout="constrained"
        )
        ax_list = list(grid[0]) + list(grid[1])
    else:
        ax_list = _axes_list(axes, 2 * n, "axes")
        fig = ax_list[0].figure

    letters = "abcdefghijklmnopqrstuvwxyz"
    for i in range(n):
        ax_th, ax_w = ax_list[i], ax_list[n + i]
        for c, (name, res) in enumerate(items):
            color = f"C{c % 10}"
            ax_th.plot(res.t, res.theta[:, i], color=color, label=name)
            ax_w.plot(res.t, res.tip_deflection[:, i], color=color, label=name)
        if desired:
            ref = items[0][1]
            ax_th.plot(ref.t, ref.theta_d[:, i], color="k", linestyle="--", label="Desired")
        ax_th.set_ylabel(rf"$\theta_{{{i + 1}}}$ [rad]")
        ax_th.set_title(f"({letters[i % 26]}) " + rf"$\theta_{{{i + 1}}}$")
        ax_w.set_ylabel(f"Tip deflection of link {i + 1} [m]")
        ax_w.set_title(f"({letters[(n + i) % 26]}) link {i + 1}")
        ax_w.set_xlabel("Time [s]")
        ax_th.legend(loc="best", fontsize="small")
        ax_w.legend(loc="best", fontsize="small")
    return fig
