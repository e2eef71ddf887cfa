"""[experiments] ``compute_comparison``: the runs of ``flexarm compare`` on the sweep engine, their metrics, ranks, margins.

Three sweeps (:func:`flexarm.experiments.sweep.run_sweep`, local processes or a Dask cluster), each into a
resumable store under ``DIR/store/``:

``responses``
    every controller at the slowest and the fastest speed, nominal and heaviest payload, with the full-rate
    time series (``decimation = 1``): the time responses and the ranking;
``speeds``
    every other speed of the grid at the nominal payload: metrics versus speed;
``payloads``
    every other payload at the slowest and the fastest speed: metrics versus payload.

Then the loop margins of every controller at the maneuver's target and its stability over theta_2
(:func:`.margins.controller_margins`), in joblib's process pool together with the renderer's figure tasks; the
ranking per condition (:mod:`.ranking`), the runs beyond the case's drive torque limits, and the data files
(``compare_runs.csv``, ``ranking.csv``, ``margins.csv``, ``stability_scan.csv``, ``summary.json``).  The report
stage's :class:`flexarm.report.compare.CompareRenderer` draws the figures and writes the report
(:func:`flexarm.compare`).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import re
import time
from pathlib import Path

from ..._version import __version__
from ..common import parallel_map, resolve_case
from .config import METRICS, CompareSettings, default_compare_settings
from .margins import controller_margins
from .ranking import overall_ranking, rank_table

__all__ = ["compute_comparison", "ComparisonRenderer", "ComparisonIncomplete", "SERIES_VARIABLES", "run_key",
           "diverged_at"]

#: variables kept in the responses store (full rate): enough to recompute every metric and draw the responses
SERIES_VARIABLES = ("theta", "theta_d", "tip_deflection", "tau_s", "tau_f")


class ComparisonIncomplete(RuntimeError):
    """Runs of a sweep were lost to worker failures (the stores keep the others: run the same command again)."""


_DIVERGED = re.compile(r"diverged at t = ([0-9.eE+-]+) s")


def run_key(controller: str, speed: float, payload: float) -> tuple:
    """The key of a run in the summary's maps: ``(controller, speed, payload)`` with the numbers rounded."""
    return (str(controller), round(float(speed), 10), round(float(payload), 10))


class ComparisonRenderer:
    """The report stage's part in :func:`compute_comparison` (every method a do-nothing default: data only).

    1. :meth:`prepare`, then :meth:`tasks` once every run is in: figure tasks ``(tag, fn, args)`` run in one pool
       of processes forked from this one, with the margins (a tag naming a file, ``"metrics_speed.png"``, counts
       as a figure);
    2. :meth:`collect` with each of their results;
    3. :meth:`finish` with the summary before ``summary.json`` is written: the figures that need the margins,
       the documents, and what the rendering adds to the summary.

    ``ctx`` holds ``out``, ``settings``, ``case``, ``arm``, ``controllers`` (names), ``rows`` (every run's result
    row, see ``compare_runs.csv``), ``stores`` (``{sweep: path}``) and ``series`` (``{run_key: case_id}`` of the
    runs whose time series are in ``stores["responses"]``, :func:`flexarm.experiments.sweep.load_timeseries`).
    """

    def prepare(self) -> None:
        """Import what the figure tasks need here, before the worker processes are forked from this one."""
        return None

    def tasks(self, ctx: dict) -> list:
        return []

    def collect(self, tag: str, result) -> None:
        return None

    def finish(self, out: Path, summary: dict, settings: CompareSettings) -> None:
        return None


def _none(v):
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _none(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_none(x) for x in v]
    return v


def _arm_table(case, case_name, arm, out: Path) -> dict:
    """The sweep spec's ``[arm]``: a built-in case by name, an arm file by path, an arm object written to ``arm.toml``."""
    from ...model.cases import CASES
    from ...model.io import save_arm

    if isinstance(case, (str, os.PathLike)) and os.fspath(case) in CASES:
        return {"case": os.fspath(case)}
    if case is None:
        return {"case": case_name}
    if isinstance(case, (str, os.PathLike)):
        return {"file": str(Path(case).resolve())}
    path = out / "arm.toml"
    save_arm(arm, path)
    return {"file": str(path.resolve())}


def _spec(arm_t, settings: CompareSettings, names, speeds, payloads, series: bool):
    from ..sweep import build_spec

    n = len(settings.final)
    data = {"arm": dict(arm_t),
            "trajectory": {"final": list(settings.final), "initial": [0.0] * n},
            "simulation": {"duration": settings.duration, "dt": settings.dt, "band": settings.band},
            "grid": {"controller": list(names), "speed": list(speeds), "payload": list(payloads)},
            "output": {"timeseries": bool(series), "decimation": 1, "variables": list(SERIES_VARIABLES)}}
    if not series:
        data["output"] = {"timeseries": False}
    return build_spec(data)


def _rows(store, names, speeds, payloads) -> list[dict]:
    """The requested runs of a store (a store resumed from an earlier, larger comparison may hold more)."""
    from ..sweep import load_results

    df = load_results(store)
    want = {run_key(c, w, p) for c in names for w in speeds for p in payloads}
    out = []
    for r in df.to_dict("records"):
        if run_key(r["controller"], r["speed"], r["payload"]) in want:
            row = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()}
            row["diverged_at"] = diverged_at(row.get("error")) if row.get("status") != "ok" else None
            out.append(row)
    return out


def diverged_at(error) -> float | None:
    """The time (s) at which a failed run diverged, read from its error text
    (:class:`flexarm.SimulationDiverged`: "simulation diverged at t = T s ..."); ``None`` if it did not diverge
    (it failed otherwise, e.g. could not be built)."""
    m = _DIVERGED.search(str(error or ""))
    return float(m.group(1)) if m else None


def _torque(rows, case_name, n) -> dict:
    """The runs whose peak joint torque exceeds the case's drive limit (:func:`flexarm.cases.torque_limits`)."""
    from ...model import cases

    limits = cases.torque_limits(case_name) if case_name in cases.CASES else None
    limits = None if limits is None else [float(v) for v in limits]
    exceeding, peak = [], {}
    for r in rows:
        if r["status"] != "ok":
            continue
        pk = [float(r[f"peak_torque_{j}"]) for j in range(1, n + 1)]
        cur = peak.setdefault(r["controller"], [0.0] * n)
        peak[r["controller"]] = [max(a, b) for a, b in zip(cur, pk)]
        if limits is not None:
            for j, (v, lim) in enumerate(zip(pk, limits)):
                if v > lim:
                    exceeding.append({"controller": r["controller"], "speed": r["speed"], "payload": r["payload"],
                                      "joint": j + 1, "peak_torque": v, "limit": lim, "case_id": r["case_id"]})
    return {"limits": limits, "exceeding": exceeding, "peak": peak}


def _notes(summary, settings) -> list[str]:
    """Computed sentences for the report's notes (drive limits, failures, unsettled runs, skipped parts)."""
    notes = []
    tq = summary["torque"]
    rows = summary["runs"]
    lbl = lambda r: f"{r['controller']} at omega = {r['speed']:g} rad/s, +{r['payload']:g} kg"  # noqa: E731
    if tq["limits"] is None:
        notes.append(f"The case {summary['case']['name']!r} states no drive torque limits: the peak torques are not "
                     "checked against a drive.")
    elif tq["exceeding"]:
        runs = sorted({(e["controller"], e["speed"], e["payload"]) for e in tq["exceeding"]})
        total = {}
        for r in rows:
            if r["status"] == "ok":
                total[r["controller"]] = total.get(r["controller"], 0) + 1
        by = {}
        for c, w, p in runs:
            by.setdefault(c, []).append((w, p))
        per = []
        for c, v in by.items():
            nominal = [w for w, p in v if p == settings.nominal_payload]
            per.append(f"{c} in {len(v)} of {total[c]} " + (f"(at the nominal payload from omega = {min(nominal):g} "
                                                             "rad/s)" if nominal else "(only with a payload increase)"))
        notes.append(f"{len(runs)} of {sum(r['status'] == 'ok' for r in rows)} finished runs exceed the drive torque "
                     f"limits of {summary['case']['name']} (" + ", ".join(f"joint {j + 1}: {v:.4g} N m" for j, v in
                                                                           enumerate(tq["limits"]))
                     + "; flexarm.cases.torque_limits): " + "; ".join(per)
                     + "; every run beyond a limit is listed in summary.json (torque.exceeding). The runs are ideal "
                       "(no torque limit in the simulation): a real drive would saturate there.")
    else:
        notes.append(f"No run exceeds the drive torque limits of {summary['case']['name']} ("
                     + ", ".join(f"joint {j + 1}: {v:.4g} N m" for j, v in enumerate(tq["limits"])) + ").")
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        notes.append(f"{len(failed)} run(s) failed (diverged or could not be built), ranked last wherever they "
                     "count: " + "; ".join(f"{lbl(r)}: " + (f"diverged at t = {r['diverged_at']:.4g} s"
                                                             if r.get("diverged_at") is not None
                                                             else (r.get("error") or "")[:160]) for r in failed[:8])
                     + (f"; and {len(failed) - 8} more (compare_runs.csv)" if len(failed) > 8 else "") + ".")
    unsettled = [r for r in rows if r["status"] == "ok"
                 and any(r.get(f"settling_time_{j}") is None for j in range(1, len(settings.final) + 1))]
    if unsettled:
        notes.append(f"{len(unsettled)} finished run(s) did not settle within {settings.band:.0%} in the "
                     f"{settings.duration:g} s record (settling time 'not settled', ranked after every settled run): "
                     + "; ".join(lbl(r) for r in unsettled[:10]) + (" ..." if len(unsettled) > 10 else "") + ".")
    for c, err in summary["controllers"]["skipped"].items():
        notes.append(f"{c} is registered but could not be built on this arm and is not compared: {err}")
    for c, m in summary["margins"].items():
        if m.get("error"):
            notes.append(f"The margins of {c} could not be computed: {m['error']}")
        else:
            bad = [p["theta2"] for p in m["scan"] if p.get("stable") is False]
            if m.get("closed_loop_stable") is False:
                notes.append(f"The linearised sampled loop of {c} is unstable at the target (least stable eigenvalue "
                             f"{m['spectral_abscissa']:+.3g} 1/s): its margins are not stability margins.")
            if bad:
                notes.append(f"The linearised sampled loop of {c} is unstable at theta_2 = "
                             + ", ".join(f"{math.degrees(v):.0f}" for v in bad) + " deg (theta_1 = a_1).")
    return notes


def compute_comparison(out_dir="flexarm-compare", controllers=None, case=None, speeds=None, payloads=None,
                       duration=None, quick: bool = False, settings: CompareSettings | None = None,
                       workers: int | None = None, scheduler=None, progress: bool = True, command: str | None = None,
                       renderer: ComparisonRenderer | None = None) -> dict:
    """Run the comparison of ``controllers`` and write its data into ``out_dir`` (the report: ``renderer``).

    :func:`flexarm.compare` (:func:`flexarm.report.compare.run_comparison`) is this with the report stage's
    renderer (figures, ``report.html``, ``report.md``).

    Parameters
    ----------
    out_dir : path
        Output directory (created): ``summary.json``, ``compare_runs.csv``, ``ranking.csv``, ``margins.csv``,
        ``stability_scan.csv``, the sweep stores ``store/{responses,speeds,payloads}`` (rerunning resumes them);
        and what ``renderer`` writes.
    controllers : sequence of str, optional
        Registered controller names (non-empty); default :func:`.config.default_controllers`.  One that cannot be
        built on the arm is not run and is reported with its error (``summary["controllers"]["skipped"]``, the
        notes, the report); if none can be built, ``ValueError``.  A controller registered at run time reaches the
        local sweep workers (forked), not a Dask cluster's.
    case : str, path, FlexibleArm or callable, optional
        The arm (default :data:`flexarm.cases.DEFAULT_CASE`); the plant of a payload increase dM is
        ``arm.with_payload_increase(dM)``, the controllers are designed on the nominal arm.
    speeds, payloads : sequence of float, optional
        The grids (:class:`CompareSettings`); the ranking is at the slowest and fastest speed, the smallest and
        the largest payload.
    duration : float, optional
        Simulated time of every run (s).
    quick : bool
        The coarse set (:func:`default_compare_settings`); ignored with ``settings``.
    settings : CompareSettings, optional
        The whole experiment set; ``controllers``, ``speeds``, ``payloads``, ``duration`` given as well replace its
        fields.
    workers : int, optional
        Local processes of the sweeps and of the analysis (default: the cores this process may use).
    scheduler : str or distributed.Client, optional
        Run the sweeps on this Dask cluster (``"tcp://HOST:PORT"``); the analysis stays local.
    progress : bool
        Progress bars on stderr.
    command : str, optional
        Command line recorded in the summary.
    renderer : ComparisonRenderer, optional
        The report stage's figures and documents; ``None``: data only.

    Returns
    -------
    dict
        The content of ``summary.json``.

    Raises
    ------
    ValueError
        Bad input (unknown or no controller, a speed <= 0, a negative payload, ...), before any work.
    ComparisonIncomplete
        Runs lost to worker failures (the stores keep the others; call again to run the missing ones).
    """
    from ...control.composite import build, controller_description
    from ...simulation.compilation import compile_simulator, simulator_cache_is_warm
    from ..reproduce.runner import write_csv
    from ..sweep import default_workers, run_sweep

    t_start = time.perf_counter()
    from tqdm import tqdm

    tqdm.monitor_interval = 0  # no monitor thread: worker processes are forked from this one
    auto = controllers is None and settings is None
    if controllers is not None and (isinstance(controllers, str) or len(tuple(controllers)) == 0):
        raise ValueError(f"controllers = {controllers!r} is not allowed: must be a non-empty sequence of registered "
                         "controller names (None: the default set)")
    changes = {"controllers": None if controllers is None else tuple(controllers),
               "speeds": speeds, "payloads": payloads, "duration": duration}
    if settings is None:
        settings = default_compare_settings(quick, **changes)
    else:
        if not isinstance(settings, CompareSettings):
            raise ValueError(f"settings must be a CompareSettings, got {type(settings).__name__}")
        settings = settings.replace(**{k: v for k, v in changes.items() if v is not None})
    workers = default_workers() if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r} is not allowed: must be an integer >= 1")
    arm, case_name = resolve_case(case, purpose="the comparison")
    if len(settings.final) != arm.n_joints:
        raise ValueError(f"final = {list(settings.final)} must have {arm.n_joints} entries (one per joint of "
                         f"{case_name!r})")
    render = renderer if renderer is not None else ComparisonRenderer()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    timings = {}

    # the controllers, built here: checks them (and they are linearised below)
    t0 = time.perf_counter()
    ctrls, skipped = {}, {}
    for c in settings.controllers:
        try:
            ctrls[c] = build(c, arm)
        except Exception as exc:  # reported in the summary and the report with its error, not compared
            skipped[c] = f"{type(exc).__name__}: {exc}"
    if not ctrls:
        raise ValueError(f"no controller of {list(settings.controllers)} can be built on {case_name!r}: {skipped}")
    names = tuple(ctrls)
    warm = simulator_cache_is_warm(arm, list(ctrls.values()))
    compiled = {} if warm else compile_simulator(arm, list(ctrls.values()), workers=min(workers, len(ctrls)),
                                                 progress=progress)
    timings["controllers_s"] = time.perf_counter() - t0

    # the sweeps
    arm_t = _arm_table(case, case_name, arm, out)
    s = settings
    slow_fast = sorted({s.slow_speed, s.fast_speed})
    nom_heavy = sorted({s.nominal_payload, s.heavy_payload})
    plan = {"responses": (slow_fast, nom_heavy, True),
            "speeds": ([w for w in s.speeds if w not in slow_fast], [s.nominal_payload], False),
            "payloads": (slow_fast, [p for p in s.payloads if p not in nom_heavy], False)}
    stores, sweeps, rows = {}, {}, []
    for name, (ws, ps, series) in plan.items():
        if not ws or not ps:
            continue
        t0 = time.perf_counter()
        stores[name] = out / "store" / name
        sm = run_sweep(_spec(arm_t, s, names, ws, ps, series), stores[name], workers=workers, scheduler=scheduler,
                       progress=progress)
        if sm.lost:
            raise ComparisonIncomplete(f"{sm.lost} runs of the {name} sweep were lost to worker failures "
                               f"({'; '.join(sm.extra.get('errors', []))}); run the same command again to retry them")
        sweeps[name] = {"store": str(stores[name].relative_to(out)), "cases": sm.total, "ran": sm.ran,
                        "failed": sm.failed, "resumed": sm.skipped, "engine": sm.engine, "workers": sm.workers,
                        "elapsed_s": sm.elapsed_s, "speeds": list(ws), "payloads": list(ps), "time_series": series}
        for r in _rows(stores[name], names, ws, ps):
            r["sweep"] = name
            rows.append(r)
        timings[f"sweep_{name}_s"] = time.perf_counter() - t0
    order = {c: i for i, c in enumerate(names)}
    rows.sort(key=lambda r: (order[r["controller"]], r["payload"], r["speed"]))
    by_key = {run_key(r["controller"], r["speed"], r["payload"]): r for r in rows}
    series = {k: r["case_id"] for k, r in by_key.items() if r["sweep"] == "responses"}

    # margins (and the renderer's figures of the runs) in one pool of processes forked from this one: they start
    # at once with python-control, matplotlib and the compiled loops loaded (a fresh loky worker would import all
    # of them again, seconds per worker on a loaded machine)
    t0 = time.perf_counter()
    import flexarm.analysis.linearization  # noqa: F401 - python-control, for the forked workers

    render.prepare()
    ctx = {"out": out, "settings": s, "case": case_name, "arm": arm, "controllers": names, "rows": rows,
           "stores": {k: str(v) for k, v in stores.items()}, "series": series}
    tasks = [(f"margins {c}", controller_margins, (ctrls[c], s.final, s.dt, s.scan_theta2, s.margin_points))
             for c in names]
    tasks = list(render.tasks(ctx)) + tasks
    margins = {}
    for tag, result in parallel_map(tasks, min(workers, max(1, len(tasks))), progress, "margins and figures",
                                    start="fork"):
        if tag.startswith("margins "):
            margins[tag.split(" ", 1)[1]] = result
        else:
            render.collect(tag, result)
    margins = {c: margins[c] for c in names}
    timings["margins_and_figures_s"] = time.perf_counter() - t0

    # ranking, torque, notes, files
    n = arm.n_joints
    ranking = []
    for w, p in s.conditions():
        table = rank_table({c: by_key.get(run_key(c, w, p)) for c in names}, METRICS, n)
        ranking.append({"speed": w, "payload": p, "table": table})
    overall = overall_ranking([r["table"] for r in ranking], METRICS)
    summary = {
        "title": f"Controller comparison on {case_name}",
        "flexarm_version": __version__,
        "generated": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": command,
        "platform": {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count()},
        "workers": workers,
        "scheduler": None if scheduler is None else str(scheduler),
        "numba_cache": "warm" if warm else f"cold (compiled in this run in {compiled.get('wall_s', 0.0):.0f} s)",
        "case": {"name": case_name, "parameters": arm.to_dict()},
        "settings": s.to_dict(),
        "controllers": {"compared": list(names), "skipped": skipped,
                        "default": bool(auto), "descriptions": {c: controller_description(c) for c in names}},
        "metrics": list(METRICS),
        "sweeps": sweeps,
        "ranking": ranking,
        "overall": overall,
        "runs": rows,
        "series": {f"{k[0]}|{k[1]:g}|{k[2]:g}": v for k, v in series.items()},
        "torque": _torque(rows, case_name, n),
        "margins": margins,
    }
    summary["counts"] = {"runs": len(rows), "failed": sum(r["status"] != "ok" for r in rows),
                         "controllers": len(names)}
    summary["notes"] = _notes(summary, s)

    write_csv(out / "compare_runs.csv", rows, ["controller", "speed", "payload", "status", "diverged_at", "error", "sweep", "case_id"]
              + [f"{m}_{j}" for m in ("overshoot", "settling_time", "rms_error", "peak_deflection", "rms_deflection",
                                      "residual_vibration", "residual_peak", "peak_torque", "control_effort")
                 for j in range(1, n + 1)] + ["elapsed_s", "timeseries"])
    rank_rows = []
    for cond in ranking:
        t = cond["table"]
        for r in t["rows"]:
            for m in t["columns"]:
                v = r["mean_rank"] if m == "mean_rank" else r["values"][m]
                rank_rows.append({"speed": cond["speed"], "payload": cond["payload"], "controller": r["controller"],
                                  "column": m, "value": v, "rank": r["ranks"][m],
                                  "winner": r["controller"] in t["winners"][m], "status": r["status"]})
    write_csv(out / "ranking.csv", rank_rows)
    mrows, srows = [], []
    for c, m in margins.items():
        for j in (m["joints"] or []):
            mrows.append({"controller": c, "theta": m["theta"], "closed_loop_stable": m["closed_loop_stable"],
                          "spectral_abscissa": m["spectral_abscissa"], **j})
        if m["error"]:
            mrows.append({"controller": c, "theta": m["theta"], "error": m["error"]})
        for p in m["scan"]:
            srows.append({"controller": c, **p})
    write_csv(out / "margins.csv", mrows, list(dict.fromkeys(k for r in mrows for k in r)) if mrows else ["controller"])
    write_csv(out / "stability_scan.csv", srows, ["controller", "theta2", "spectral_abscissa", "stable", "frequency",
                                                  "error"])
    summary["files"] = {"compare_runs.csv": "every run: controller, speed, payload, status, error, metrics per joint",
                        "ranking.csv": "the ranking tables: value (worst joint), rank, winner per column",
                        "margins.csv": "loop margins per controller and joint at the target configuration",
                        "stability_scan.csv": "least stable eigenvalue of the linearised loop over theta_2",
                        "summary.json": "every number of the report (NaN and infinities as null)",
                        "store/": "the sweep stores (flexarm results DIR; time series of the responses: "
                                  "flexarm.experiments.sweep.load_timeseries)"}
    t0 = time.perf_counter()
    summary["timings"] = timings
    summary["timings"]["total_s"] = time.perf_counter() - t_start
    if renderer is not None:
        renderer.finish(out, summary, s)
        summary["timings"]["report_s"] = time.perf_counter() - t0
    summary["timings"]["total_s"] = time.perf_counter() - t_start
    (out / "summary.json").write_text(json.dumps(_none(summary), indent=1, allow_nan=False, default=str))
    return summary
