"""[report] ``run_reproduction`` (``flexarm.reproduce``): the case study computed, drawn and written up.

:func:`run_reproduction` is :func:`flexarm.experiments.reproduce.compute_reproduction` with
:class:`ReproductionRenderer`, the report stage's part: the figures of the time responses (Figs. 4-7 and
10, the first screen's figure, the animation), queued in the same parallel map as the sweep runs; the sweep
figures (Figs. 8, 9, 11) and the stated arm's figure once every run is in; the robustness studies' figures;
and ``report.md`` / ``report.html`` (:func:`.writer.write_report`).
"""

from __future__ import annotations

from pathlib import Path

from ...experiments.reproduce.pipeline import Renderer, compute_reproduction
from . import figures as F

__all__ = ["run_reproduction", "ReproductionRenderer"]


class ReproductionRenderer(Renderer):
    """The figures, the animation and the documents of the reproduction (:class:`~flexarm.experiments.reproduce.pipeline.Renderer`)."""

    desc = "sweep runs and figures"

    def __init__(self):
        self.animation: dict = {}

    def series_tasks(self, ctx: dict) -> list:
        out, s, fo = ctx["out"], ctx["settings"], ctx["figure_outcomes"]
        titles = {
            "fig04": f"Fig. 4 - tracking at omega = {s.slow_speed:g} rad/s, initial payload",
            "fig05": f"Fig. 5 - tracking at omega = {s.slow_speed:g} rad/s, payload increase {s.payload_increase:g} kg",
            "fig06": f"Fig. 6 - tracking at omega = {s.fast_speed:g} rad/s, initial payload",
            "fig07": f"Fig. 7 - tracking at omega = {s.fast_speed:g} rad/s, payload increase {s.payload_increase:g} kg",
        }
        # the animation first: it is the longest task of the map
        tasks = [("animation.gif", F.animation, (ctx["arm"], fo["fig06"], s, str(out / "animation.gif"))),
                 ("headline.png", F.headline_figure, (fo["fig04"], fo["fig06"], s, str(out / "headline.png")))]
        for fig in ("fig04", "fig05", "fig06", "fig07"):
            tasks.append((f"{fig}.png", F.comparison_figure, (fo[fig], s, titles[fig], str(out / f"{fig}.png"),
                                                              ctx["lengths"])))
        tasks.append(("fig10.png", F.error_figure, (fo["fig10"], s, str(out / "fig10.png"))))
        return tasks

    def collect(self, tag: str, result) -> None:
        if tag == "animation.gif":
            self.animation = dict(result, path="animation.gif")

    def sweep_tasks(self, ctx: dict) -> list:
        out, s = ctx["out"], ctx["settings"]
        return [("fig08.png", F.speed_sweep_figure, (ctx["speed_rows"], s, str(out / "fig08.png"))),
                ("fig09.png", F.rms_sweep_figure, (ctx["speed_rows"], s, str(out / "fig09.png"))),
                ("fig11.png", F.payload_figure, (ctx["payload_rows"], s, str(out / "fig11.png"))),
                ("stated_arm.png", F.stated_arm_figure, (ctx["growth"], ctx["stated_outcomes"], s,
                                                         str(out / "stated_arm.png"), ctx["stated_case"]))]

    def extended_tasks(self, studies: dict, figure_inputs: dict, settings, out) -> list:
        from .extended_figures import figure_tasks

        return figure_tasks(studies, figure_inputs, settings, out)

    def tuning_figure(self, path, mc, designs, settings, rows) -> None:
        from .tuning_section import figure

        figure(path, mc, designs, settings, rows)

    def finish(self, out: Path, summary: dict, settings) -> None:
        from .writer import write_report

        for fig, entry in summary["figures"].items():
            entry["file"] = f"{fig}.png"
        summary["animation"] = {**self.animation, **summary["animation"]}
        summary["stated_arm"]["figure"] = "stated_arm.png"
        write_report(out, summary, settings)


def run_reproduction(out_dir="flexarm-report", quick: bool = False, workers: int | None = None, case=None,
                     controller_overrides=None, settings=None, progress: bool = True, command: str | None = None,
                     extended: bool = False, extended_settings=None, controllers=None) -> dict:
    """Run the whole reproduction of section 4 and write the report into ``out_dir`` (``flexarm.reproduce``).

    The parameters are those of :func:`flexarm.experiments.reproduce.compute_reproduction` (which computes the
    same runs, tables and data files without figures or documents); this adds ``report.html``, ``report.md``,
    ``fig04.png`` ... ``fig11.png``, ``headline.png``, ``stated_arm.png``, ``animation.gif`` and, with
    ``extended``, ``ext_*.png`` (docs/report.md).

    Parameters
    ----------
    out_dir : path
        Output directory (created).
    quick : bool
        Coarse grids and 4 s runs (:func:`flexarm.experiments.reproduce.default_settings`); ignored if
        ``settings`` is given.
    workers : int, optional
        Worker processes (joblib, loky); default: the cores this process may use.  1 runs everything in this
        process.
    case : str, path, FlexibleArm or callable
        The arm (default :data:`flexarm.cases.DEFAULT_CASE`).
    controller_overrides : dict, optional
        ``{"eso_omega0": 30.0}`` for every controller, ``{"adrc-npd": {"eso_omega0": 30.0}}`` for one.
    settings : flexarm.experiments.reproduce.ReproductionSettings, optional
        The experiment set; default ``default_settings(quick)``.
    progress : bool
        Progress bars on stderr.
    command : str, optional
        Command line recorded in the report.
    extended : bool
        Also run the robustness studies (docs/robustness.md).
    extended_settings : flexarm.experiments.reproduce.ExtendedSettings, optional
        Their experiment set (implies ``extended``).
    controllers : sequence of str, optional
        Registered controller names to run (default the paper's three).

    Returns
    -------
    dict
        The content of ``summary.json``.
    """
    return compute_reproduction(out_dir, quick=quick, workers=workers, case=case,
                                controller_overrides=controller_overrides, settings=settings, progress=progress,
                                command=command, extended=extended, extended_settings=extended_settings,
                                controllers=controllers, renderer=ReproductionRenderer())
