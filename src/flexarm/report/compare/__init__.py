"""[report] ``run_comparison`` (``flexarm.compare``, ``flexarm compare``): the comparison computed, drawn, written up.

:func:`run_comparison` is :func:`flexarm.experiments.compare.compute_comparison` with :class:`CompareRenderer`, the
report stage's part: the time-response figures (slow and fast maneuver, nominal and heaviest payload), the
metrics versus speed and versus payload, queued in the comparison's pool of processes together with the loop
margins; then ``report.html`` / ``report.md`` (:func:`.writer.write_report`).
"""

from __future__ import annotations

from pathlib import Path

from ...experiments.compare.pipeline import ComparisonRenderer, compute_comparison, run_key

__all__ = ["run_comparison", "CompareRenderer", "response_series"]


def response_series(store, rows_by_id: dict, case_ids: dict) -> dict:
    """``{controller: {"t", "theta", "theta_d", "tip_deflection", "tau", "status", "diverged_at"}}`` read from the
    responses store for ``case_ids`` (``{controller: case_id}``); a run without a record is left out."""
    import numpy as np

    from ...experiments.sweep import load_timeseries

    ids = [i for i in case_ids.values() if rows_by_id.get(i, {}).get("timeseries")]
    if not ids:
        return {}
    ds = load_timeseries(store, ids)
    out = {}
    for c, cid in case_ids.items():
        if cid not in ids:
            continue
        d = ds.sel(case=cid)
        k = int(d["n_samples"])
        row = rows_by_id[cid]
        out[c] = {"t": np.asarray(d["t"])[:k], "theta": np.asarray(d["theta"])[:k],
                  "theta_d": np.asarray(d["theta_d"])[:k], "tip_deflection": np.asarray(d["tip_deflection"])[:k],
                  "tau": np.asarray(d["tau_s"])[:k] + np.asarray(d["tau_f"])[:k], "status": row["status"],
                  "diverged_at": row.get("diverged_at")}
    return out


def _response_task(store, rows_by_id, case_ids, controllers, final, title, path, dpi):
    from .figures import response_figure

    return response_figure(response_series(store, rows_by_id, case_ids), controllers, final, title, path, dpi)


def response_figure_name(speed: float, payload: float) -> str:
    """``responses_w2_p0.png``: the file of the time responses at one condition."""
    return f"responses_w{speed:g}_p{payload:g}".replace(".", "_") + ".png"


class CompareRenderer(ComparisonRenderer):
    """The figures and documents of ``flexarm compare`` (:class:`~flexarm.experiments.compare.ComparisonRenderer`)."""

    def __init__(self):
        self.figures: dict = {}

    def prepare(self) -> None:
        from . import figures  # noqa: F401 - matplotlib, before the workers are forked

    def tasks(self, ctx: dict) -> list:
        from . import figures as F

        out, s, names = ctx["out"], ctx["settings"], ctx["controllers"]
        rows = ctx["rows"]
        n = len(s.final)
        by_id = {r["case_id"]: r for r in rows}
        tasks = []
        for w, p in s.conditions():
            ids = {c: ctx["series"][run_key(c, w, p)] for c in names if run_key(c, w, p) in ctx["series"]}
            name = response_figure_name(w, p)
            title = f"Time responses at omega = {w:g} rad/s, payload +{p:g} kg ({ctx['case']})"
            self.figures[name] = {"kind": "responses", "speed": w, "payload": p, "title": title}
            tasks.append((name, _response_task, (ctx["stores"]["responses"], by_id, ids, names, s.final, title,
                                                 str(out / name), s.figure_dpi)))
        self.figures["metrics_speed.png"] = {"kind": "speed", "payload": s.nominal_payload}
        tasks.append(("metrics_speed.png", F.speed_figure, (rows, names, n, s.nominal_payload,
                                                            str(out / "metrics_speed.png"), s.figure_dpi)))
        if len(s.payloads) > 1:
            ws = sorted({s.slow_speed, s.fast_speed})
            self.figures["metrics_payload.png"] = {"kind": "payload", "speeds": ws}
            tasks.append(("metrics_payload.png", F.payload_figure, (rows, names, n, ws,
                                                                    str(out / "metrics_payload.png"), s.figure_dpi)))
        return tasks

    def collect(self, tag: str, result) -> None:
        if tag in self.figures:
            self.figures[tag]["file"] = Path(result).name

    def finish(self, out: Path, summary: dict, settings) -> None:
        from .writer import write_report

        summary["figures"] = self.figures
        write_report(out, summary, settings)


def run_comparison(out_dir="flexarm-compare", controllers=None, case=None, speeds=None, payloads=None,
                   duration=None, quick: bool = False, settings=None, workers: int | None = None, scheduler=None,
                   progress: bool = True, command: str | None = None) -> dict:
    """Compare controllers on one arm and write the report into ``out_dir`` (``flexarm.compare``, ``flexarm compare``).

    The parameters are those of :func:`flexarm.experiments.compare.compute_comparison` (which computes the same
    runs, ranking, margins and data files without figures or documents); this adds ``report.html``, ``report.md``,
    ``responses_*.png``, ``metrics_speed.png`` and ``metrics_payload.png`` (``docs/compare.md``).

    Returns
    -------
    dict
        The content of ``summary.json``.
    """
    return compute_comparison(out_dir, controllers=controllers, case=case, speeds=speeds, payloads=payloads,
                              duration=duration, quick=quick, settings=settings, workers=workers,
                              scheduler=scheduler, progress=progress, command=command, renderer=CompareRenderer())
