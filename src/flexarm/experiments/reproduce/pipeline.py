"""[experiments] ``compute_reproduction``: every simulation of section 4, the tables, verdicts and data files.

The computation of the reproduction; the report stage renders it.  :func:`compute_reproduction` runs the
experiment set, the linear analyses and the section on the paper's stated arm, judges the claims and writes the
data (``summary.json``, CSV tables, ``runs/*.nc``).  Given a :class:`Renderer` (the report stage's
:class:`flexarm.report.reproduction.ReproductionRenderer`, which :func:`flexarm.reproduce` passes), it also
runs the renderer's figure tasks in the same parallel maps as the runs -- the figures of the time responses
start as soon as their runs are in, mixed with the sweep runs, so that no worker idles while another renders
the animation -- and lets it write the documents before ``summary.json`` is written.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import threading
import time
from collections.abc import Mapping
from pathlib import Path

from ..._version import __version__
from ...model import cases as _cases
from ...simulation.compilation import compile_simulator
from ...control.composite import PAPER_CONTROLLER_NAMES, build, from_paper
from ..common import default_workers, parallel_map, resolve_case as _resolve_case
from . import paper
from .claims import evaluate_claims
from .config import CONTROLLERS, ReproductionSettings, default_settings
from .design import controller_settings, design_quantities, linear_stability
from .measures import EXTRA_KEYS, METRIC_KEYS
from .runner import (RunSpec, cpu_seconds, execute, nan_to_none, run_all, simulator_cache_is_warm, start_workers, warm_up,
                     write_csv)
from .stated_arm import STATED_CASE, growth_run, mechanism, mechanism_sentences

__all__ = ["compute_reproduction", "Renderer", "resolve_case", "normalise_overrides", "experiment_specs", "torque_check",
           "FIGURES"]

#: figure file -> what it shows
FIGURES = {
    "fig04": "Fig. 4: omega = 2 rad/s, initial payload",
    "fig05": "Fig. 5: omega = 2 rad/s, payload increase",
    "fig06": "Fig. 6: omega = 50 rad/s, initial payload",
    "fig07": "Fig. 7: omega = 50 rad/s, payload increase",
    "fig08": "Fig. 8: settling time and overshoot vs omega",
    "fig09": "Fig. 9: RMS error vs omega",
    "fig10": "Fig. 10: tracking error of theta_1 at omega = 10 rad/s",
    "fig11": "Fig. 11: RMS error vs omega for several payloads",
}


def resolve_case(case):
    """``(arm, description)`` of the case study's two-link arm (:func:`flexarm.experiments.common.resolve_case`)."""
    return _resolve_case(case, n_joints=2, purpose="the paper's case study")


def normalise_overrides(overrides, names=CONTROLLERS) -> dict:
    """``{controller: {parameter: value}}`` from ``{parameter: value}`` (all controllers) and/or
    ``{controller: {parameter: value}}`` (one controller; wins over the general ones), for the controllers ``names``."""
    from ..._validation import describe
    from ...control.composite import controller_names

    CONTROLLERS = tuple(names)
    known = controller_names()
    per = {c: {} for c in CONTROLLERS}
    if overrides is None:
        return per
    if not isinstance(overrides, Mapping):
        raise ValueError(f"controller_overrides must be a dict, got {describe(overrides)} of type "
                         f"{type(overrides).__name__}")
    for key, value in overrides.items():
        if not isinstance(key, str):
            raise ValueError(f"controller_overrides: keys must be parameter or controller names, got {describe(key)}")
        if key in ("all", "*") and not isinstance(value, Mapping):
            raise ValueError(f"controller_overrides[{key!r}] must be a dict of parameters, got {describe(value)}")
    for key, value in overrides.items():
        if key not in known and key not in ("all", "*"):
            for c in CONTROLLERS:
                per[c][key] = value
    for key in ("all", "*"):
        if key in overrides:
            for c in CONTROLLERS:
                per[c].update(dict(overrides[key]))
    for key, value in overrides.items():
        if key in known and key not in CONTROLLERS:
            raise ValueError(f"controller_overrides[{key!r}]: {key!r} is not among the controllers run ({', '.join(CONTROLLERS)})")
        if key in CONTROLLERS:
            if not isinstance(value, Mapping):
                raise ValueError(f"controller_overrides[{key!r}] must be a dict of parameters, got {describe(value)}")
            per[key].update(value)
    return per


def experiment_specs(settings: ReproductionSettings) -> dict:
    """Every run of the experiment set, deduplicated; ``{"specs": [...], "figures": {fig: {ctrl: key}}, ...}``."""
    s = settings
    specs: dict = {}

    def add(ctrl, speed, payload, keep):
        spec = RunSpec(ctrl, float(speed), float(payload), keep)
        old = specs.get(spec.key)
        if old is None or (keep and not old.keep_series):
            specs[spec.key] = spec
        return spec.key

    figs = {}
    for fig, (speed, payload) in {
        "fig04": (s.slow_speed, 0.0), "fig05": (s.slow_speed, s.payload_increase),
        "fig06": (s.fast_speed, 0.0), "fig07": (s.fast_speed, s.payload_increase),
        "fig10": (s.error_speed, 0.0),
    }.items():
        figs[fig] = {c: add(c, speed, payload, True) for c in s.controllers}
    speed_sweep = [add(c, w, 0.0, False) for c in s.controllers for w in s.speed_grid]
    payload_sweep = [add(c, w, p, False) for c in s.controllers for p in s.payload_levels for w in s.payload_speed_grid]
    # figure runs first (they return their series), then the rest
    ordered = sorted(specs.values(), key=lambda sp: (not sp.keep_series, sp.payload, sp.speed, sp.controller))
    return {"specs": ordered, "figures": figs, "speed_sweep": speed_sweep, "payload_sweep": payload_sweep}


def _row(outcome) -> dict:
    sp = outcome.spec
    row = {"run_id": sp.run_id, "controller": sp.controller, "speed": sp.speed, "payload": sp.payload,
           "status": outcome.status, "diverged_at": outcome.diverged_at}
    for m in outcome.metrics:
        for k in METRIC_KEYS:
            row[f"{k}_{m['joint']}"] = nan_to_none(m[k])
    for k in EXTRA_KEYS:
        for j, v in enumerate(outcome.extras[k]):
            row[f"{k}_{j + 1}"] = nan_to_none(v)
    return row


def torque_check(outcomes: dict, case_name: str) -> dict:
    """Peak joint torques of every run against the drive limits of the case (:func:`flexarm.cases.torque_limits`).

    Returns ``{"limits": [N m per joint] or None, "exceeding": [{"run_id", "controller", "speed", "payload",
    "joint", "peak_torque", "limit"}, ...], "peak": {controller: [largest peak |tau| per joint over its finished
    runs]}, "runs_checked": int, "runs_diverged": [run ids whose peak torque is unknown]}``.  Cases that are not
    built in (an ARM.toml, an arm object) have no stated limits.
    """
    limits = _cases.torque_limits(case_name) if case_name in _cases.CASES else None
    limits = None if limits is None else [float(v) for v in limits]
    exceeding, peak, diverged, checked = [], {}, [], 0
    for key in sorted(outcomes, key=lambda k: (k[0], k[2], k[1])):
        o = outcomes[key]
        if o.diverged:
            diverged.append(o.spec.run_id)
            continue
        checked += 1
        pk = [float(m["peak_torque"]) for m in o.metrics]
        cur = peak.setdefault(o.spec.controller, [0.0] * len(pk))
        peak[o.spec.controller] = [max(a, b) for a, b in zip(cur, pk)]
        if limits is not None:
            for j, (v, lim) in enumerate(zip(pk, limits)):
                if v > lim:
                    exceeding.append({"run_id": o.spec.run_id, "controller": o.spec.controller, "speed": o.spec.speed,
                                      "payload": o.spec.payload, "joint": j + 1, "peak_torque": v, "limit": lim})
    return {"limits": limits, "exceeding": exceeding, "peak": peak, "runs_checked": checked,
            "runs_diverged": diverged}
def _check_run_size(arm, settings) -> None:
    """Refuse, before any work, runs whose arrays would exceed flexarm.simulate's memory budget (as simulate
    would, at the first run)."""
    from ...simulation.loop import check_run_settings, run_memory_bytes

    n_steps = int(round(settings.duration / settings.dt))
    plant = arm.with_payload_increase(max(settings.payload_levels + (settings.payload_increase,)))
    check_run_settings(settings.duration, settings.dt, n_steps, 1, 1, 0, run_memory_bytes(
        n_steps, 1, 1, arm.n_joints, plant.n_coordinates, arm.n_modes, 3))


class Renderer:
    """The report stage's part in :func:`compute_reproduction`: figure tasks in its parallel maps, and the documents.

    Every method has a do-nothing default (the data-only computation); the report stage's
    :class:`flexarm.report.reproduction.ReproductionRenderer` fills them in.  Tasks are ``(tag, fn, args)`` for
    :func:`flexarm.experiments.common.parallel_map`; a tag naming a file (``"fig04.png"``) counts as a figure
    in the profile.  ``compute_reproduction`` calls, in order:

    1. :meth:`series_tasks` once the runs that keep their series are in; these tasks run in one map with the
       sweep runs and the linear analyses (put the longest first);
    2. :meth:`collect` with the result of each of those tasks;
    3. :meth:`sweep_tasks` once every run is in (the figures over the sweeps);
    4. :meth:`extended_tasks` as :func:`flexarm.experiments.reproduce.extended.run_extended`'s ``figures``;
    5. :meth:`finish` with the summary before ``summary.json`` is written: write the documents, and add what
       the rendering produced to the summary (figure files, the animation's facts).

    The ``ctx`` dict holds ``out`` (Path), ``arm``, ``case``, ``settings``, ``lengths`` (link lengths),
    ``figure_outcomes`` ``{fig: {controller: RunOutcome}}`` (stage 1); stage 3 adds ``speed_rows``,
    ``payload_rows`` (the rows of ``sweep_speed.csv`` / ``sweep_payload.csv``), ``growth``
    (:func:`.stated_arm.growth_run` per controller), ``stated_outcomes`` (the stated arm's maneuver runs) and
    ``stated_case``.
    """

    #: progress-bar label of the map of stage 2
    desc = "sweep runs and analysis"

    def series_tasks(self, ctx: dict) -> list:
        return []

    def collect(self, tag: str, result) -> None:
        return None

    def sweep_tasks(self, ctx: dict) -> list:
        return []

    def extended_tasks(self, studies: dict, figure_inputs: dict, settings, out) -> list:
        return []

    def tuning_figure(self, path, mc, designs, settings, rows) -> None:
        """Draw the figure of the study "Tuned and payload-aware designs" (:mod:`.study_tuning`) into ``path``."""
        return None

    def finish(self, out: Path, summary: dict, settings: ReproductionSettings) -> None:
        return None


def compute_reproduction(out_dir="flexarm-report", quick: bool = False, workers: int | None = None, case=None,
                         controller_overrides=None, settings: ReproductionSettings | None = None, progress: bool = True,
                         command: str | None = None, extended: bool = False, extended_settings=None,
                         controllers=None, renderer: Renderer | None = None) -> dict:
    """Run the whole reproduction of section 4 and write its data into ``out_dir`` (the report: ``renderer``).

    :func:`flexarm.reproduce` (:func:`flexarm.report.reproduction.run_reproduction`) is this with the report
    stage's renderer: figures, animation, ``report.html`` and ``report.md``.

    Parameters
    ----------
    out_dir : path
        Output directory (created): ``summary.json``, the CSV tables (``runs.csv``, ``sweep_speed.csv``,
        ``sweep_payload.csv``, ``table_*.csv``, ``claims.csv``), ``runs/*.nc`` (time series of the figure runs),
        ``stated_arm/runs/*.nc`` and, with ``extended``, the ``ext_*`` data files; and what ``renderer`` writes.
    quick : bool
        Coarse grids and 4 s runs (:func:`flexarm.experiments.reproduce.default_settings`); ignored if ``settings`` is given.
    workers : int, optional
        Worker processes (joblib, loky); default: the cores this process may use
        (:func:`flexarm.experiments.common.default_workers`).  1 runs everything in this process.
    case : str, path, FlexibleArm or callable
        The arm: a built-in case name (default :data:`flexarm.cases.DEFAULT_CASE`), an ``ARM.toml`` file, an arm, or a callable
        returning one.  The plant of a payload increase dM is ``arm.with_payload_increase(dM)``.
    controller_overrides : dict, optional
        Parameters passed to :func:`flexarm.controllers.from_paper`: ``{"eso_omega0": 30.0}`` for all three
        controllers, ``{"adrc-npd": {"eso_omega0": 30.0}}`` for one.
    settings : ReproductionSettings, optional
        The experiment set (grids, durations, band, ...); default :func:`default_settings(quick)`.
    progress : bool
        Progress bars on stderr.
    command : str, optional
        Command line recorded in the report.
    extended : bool
        Also run the robustness studies (:mod:`flexarm.experiments.reproduce.extended`: sensors, torque limits, unmodelled
        modes, Monte Carlo) and add them to the report and to ``summary["extended"]``.
    extended_settings : flexarm.experiments.reproduce.extended.ExtendedSettings, optional
        Their experiment set (implies ``extended``); default ``default_extended_settings(quick)``.
    controllers : sequence of str, optional
        Registered controller names to run (``flexarm.controllers.build``; default ``settings.controllers``,
        the paper's three).  The design table is always the paper's schemes' (section 2 of the report).
    renderer : Renderer, optional
        The report stage's figure tasks and documents (:class:`Renderer`); ``None``: data only.

    Returns
    -------
    dict
        The content of ``summary.json``.
    """
    t_start = time.perf_counter()
    # every argument is checked here, before the design, the workers and the first simulation
    from ..._validation import boolean, describe, integer_in, path_like
    from .._cli import check_output_dir

    quick = boolean("quick", quick)
    progress = boolean("progress", progress)
    extended = boolean("extended", extended)
    if command is not None and not isinstance(command, str):
        raise TypeError(f"command must be a string (the command line recorded in the report) or None, got "
                        f"{describe(command)} of type {type(command).__name__}")
    out_dir = check_output_dir("out_dir", path_like("out_dir", out_dir))
    settings = settings if settings is not None else default_settings(quick)
    if not isinstance(settings, ReproductionSettings):
        raise ValueError(f"settings must be a ReproductionSettings, got {describe(settings)} of type "
                         f"{type(settings).__name__}")
    workers = default_workers() if workers is None else integer_in("workers", workers, 1, 4096)
    if controllers is not None:
        if isinstance(controllers, str) or not isinstance(controllers, (list, tuple)):
            raise ValueError(f"controllers must be a sequence of registered controller names, got "
                             f"{describe(controllers)} of type {type(controllers).__name__}")
        settings = settings.replace(controllers=tuple(controllers))
    if extended or extended_settings is not None:
        from .extended import ExtendedSettings, default_extended_settings, resolve_extended_case

        if extended_settings is None:
            extended_settings = default_extended_settings(quick)
        if not isinstance(extended_settings, ExtendedSettings):
            raise ValueError(f"extended_settings must be an ExtendedSettings, got {describe(extended_settings)} of "
                             f"type {type(extended_settings).__name__}")
        try:  # the studies' arm, before the reproduction's work (it runs after the whole reproduction)
            resolve_extended_case(extended_settings.case)
        except ValueError as exc:
            raise ValueError(f"extended_settings.case: {exc}") from None
    arm, case_name = resolve_case(case)
    _check_run_size(arm, settings)
    names = settings.controllers
    overrides = normalise_overrides(controller_overrides, names)
    timings = {}
    render = renderer if renderer is not None else Renderer()

    t0 = time.perf_counter()
    controllers = {c: build(c, arm, **overrides[c]) for c in names}  # validates the overrides
    # the design quantities are the paper's (K_f, gains, time scales): its schemes, with the overrides given for them
    paper_ctrls = {c: controllers[c] if c in controllers else from_paper(c, arm) for c in PAPER_CONTROLLER_NAMES}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    # From a cold numba cache the simulator is compiled first (its compositions in parallel processes,
    # flexarm.simulation.compilation), while this process does the design analysis; then every worker loads it.
    ctrl_list = list(controllers.values())
    warm = simulator_cache_is_warm(arm, ctrl_list)
    compiled: dict = {}
    compiler = None
    if not warm:
        def _compile():
            try:
                compiled.update(compile_simulator(arm, ctrl_list, workers=workers, progress=progress))
            except BaseException as exc:  # re-raised in the main thread below
                compiled["error"] = exc

        compiler = threading.Thread(target=_compile, daemon=True)
        compiler.start()
    # warm cache: the worker processes start (import flexarm, load the loops) while this one does the design
    ready = start_workers(arm, ctrl_list, settings, workers) if warm and workers > 1 else None
    design = design_quantities(arm, paper_ctrls)
    # the paper's stated arm (its own section): the paper's schemes with the same settings, designed on liu2018
    stated_is_main = case_name == STATED_CASE
    s_arm = arm if stated_is_main else _cases.get_case(STATED_CASE)
    s_controllers = (paper_ctrls if stated_is_main else
                     {c: from_paper(c, s_arm, **overrides.get(c, {})) for c in PAPER_CONTROLLER_NAMES})
    s_mech = mechanism(s_arm, s_controllers, settings.final, settings.dt)
    if not stated_is_main:
        from ...model.timescale import perturbation_parameter

        pp = perturbation_parameter(s_arm)
        s_perturbation = {"mu_s": float(pp.mu), "omega_min_rad_s": float(pp.omega_min),
                          "theta_rad": [float(v) for v in pp.theta]}
    timings["design_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    if compiler is not None:
        compiler.join()
        if "error" in compiled:
            raise compiled["error"]
        timings["compile_s"] = compiled.get("wall_s", time.perf_counter() - t0)
    t1 = time.perf_counter()
    if workers > 1:
        list(ready if ready is not None else start_workers(arm, ctrl_list, settings, workers))
    else:
        warm_up(arm, ctrl_list, settings)
    timings["workers_ready_s"] = time.perf_counter() - t1

    plan = experiment_specs(settings)
    lengths = [link.length for link in arm.links]
    # stage 1: the figure runs (they keep their series)
    t0 = time.perf_counter()
    series_specs = [sp for sp in plan["specs"] if sp.keep_series]
    sweep_specs = [sp for sp in plan["specs"] if not sp.keep_series]
    outcomes = run_all(series_specs, arm, controllers, settings, workers=workers, progress=progress, out_dir=out,
                       desc="figure runs")
    timings["figure_runs_s"] = time.perf_counter() - t0
    # CPU time of the tasks in the processes that ran them (benchmarks/bench_first_run.py prints the split)
    profile = {"runs": {"tasks": len(outcomes), "wall_s": sum(o.wall_time for o in outcomes.values()),
                        "cpu_s": sum(o.cpu_time for o in outcomes.values())}}

    # stage 2: the linear analysis, the stated arm's runs and the sweep runs, mixed with the renderer's figures of
    # the series runs (so that no worker idles while another renders the animation)
    t0 = time.perf_counter()
    fig_outcomes = {fig: {c: outcomes[k] for c, k in keys.items()} for fig, keys in plan["figures"].items()}
    ctx = {"out": out, "arm": arm, "case": case_name, "settings": settings, "lengths": lengths,
           "figure_outcomes": fig_outcomes}
    configs = {"initial (theta = 0)": (0.0,) * arm.n_joints, "target (theta = a)": settings.final}
    # the figure tasks first (the animation is the longest task); the linear analysis runs in a worker, where
    # python-control is imported already
    tasks = list(render.series_tasks(ctx))
    own = {"linear analysis"}
    tasks.append(("linear analysis", linear_stability, (controllers, configs, settings.dt)))
    # the paper's stated arm: linear analysis, the growing mode, one maneuver run per controller
    s_dir = out / "stated_arm"
    (s_dir / "runs").mkdir(parents=True, exist_ok=True)
    growth_duration = float(max(settings.duration, 6.0))
    for c in CONTROLLERS:
        tasks.append((f"growth {c}", growth_run, (s_arm, s_controllers[c], settings.final, growth_duration, settings.dt)))
        own.add(f"growth {c}")
    s_outcomes = {}
    if stated_is_main:
        s_outcomes = dict(fig_outcomes["fig04"])
    else:
        tasks.append(("stated linear", linear_stability, (s_controllers, configs, settings.dt)))
        own.add("stated linear")
        for c in CONTROLLERS:
            tasks.append((f"stated run {c}", execute, (RunSpec(c, settings.slow_speed, 0.0, True), s_arm,
                                                       s_controllers[c], settings, str(s_dir))))
            own.add(f"stated run {c}")
    tasks += [("run", execute, (sp, arm, controllers[sp.controller], settings, str(out))) for sp in sweep_specs]
    growth = {}
    s_linear = None
    for tag, result in parallel_map(tasks, workers, progress, render.desc, profile):
        if tag == "run":
            outcomes[result.spec.key] = result
        elif tag not in own:
            render.collect(tag, result)
        elif tag == "linear analysis":
            design["linear_stability"] = result
        elif tag.startswith("growth "):
            growth[tag.split(" ", 1)[1]] = result
        elif tag == "stated linear":
            s_linear = result
        elif tag.startswith("stated run "):
            s_outcomes[tag.rsplit(" ", 1)[1]] = result
    if stated_is_main:
        s_linear = design["linear_stability"]
    timings["sweeps_and_figures_s"] = time.perf_counter() - t0

    # ------------------------------------------------------------------ data files
    t0 = time.perf_counter()
    files = {key: o.file for key, o in outcomes.items() if o.file}
    speed_rows = [_row(outcomes[k]) for k in plan["speed_sweep"]]
    payload_rows = [_row(outcomes[k]) for k in plan["payload_sweep"]]
    all_rows = [_row(o) for o in sorted(outcomes.values(), key=lambda o: (o.spec.controller, o.spec.payload, o.spec.speed))]
    write_csv(out / "sweep_speed.csv", speed_rows)
    write_csv(out / "sweep_payload.csv", payload_rows)
    for r in all_rows:
        r["message"] = outcomes[(r["controller"], round(r["speed"], 10), round(r["payload"], 10))].message
        r["file"] = files.get((r["controller"], round(r["speed"], 10), round(r["payload"], 10)))
    write_csv(out / "runs.csv", all_rows)

    perf_rows = []
    for speed in (settings.slow_speed, settings.fast_speed):
        for c in names:
            o = outcomes[(c, round(speed, 10), 0.0)]
            pp = paper.PERFORMANCE.get((speed, c), {"overshoot": (None, None), "settling_time": (None, None)})
            for j in (1, 2):
                m = o.metrics[j - 1]
                perf_rows.append({
                    "speed": speed, "controller": c, "joint": j, "status": o.status, "diverged_at": o.diverged_at,
                    "overshoot": nan_to_none(m["overshoot"]), "overshoot_paper": pp["overshoot"][j - 1],
                    "settling_time": nan_to_none(m["settling_time"]), "settling_time_paper": pp["settling_time"][j - 1],
                    "rms_error": nan_to_none(m["rms_error"]), "run_id": o.spec.run_id,
                })
    write_csv(out / "table_performance.csv", perf_rows)
    write_csv(out / "table_design.csv", [{k: (json.dumps(v) if isinstance(v, (list, dict)) else v)
                                           for k, v in r.items()} for r in design["rows"]],
               ["quantity", "unit", "ours", "paper", "note", "value", "paper_value"])
    kf = design["K_f"]
    kf_rows = []
    for i in range(len(kf["ours"])):
        for k, col in enumerate(kf["columns"]):
            kf_rows.append({"row": i + 1, "column": col, "ours": kf["ours"][i][k],
                            "paper": kf["paper"][i][k] if i < len(kf["paper"]) and k < len(kf["paper"][i]) else None})
    write_csv(out / "table_kf.csv", kf_rows)
    timings["data_files_s"] = time.perf_counter() - t0

    # stage 3: the renderer's figures over the sweeps (they need every run)
    t0 = time.perf_counter()
    ctx.update(speed_rows=speed_rows, payload_rows=payload_rows, growth=growth,
               stated_outcomes={c: s_outcomes[c] for c in CONTROLLERS if c in s_outcomes}, stated_case=STATED_CASE)
    # the claims need the runs only: they are evaluated here while the workers draw the sweep figures
    evaluated = {}

    def _claims():
        evaluated["claims"] = evaluate_claims(outcomes, settings, design)

    tasks = list(render.sweep_tasks(ctx))
    if tasks:
        for tag, result in parallel_map(tasks, workers, progress, "sweep figures", profile, meanwhile=_claims):
            render.collect(tag, result)
        timings["sweep_figures_s"] = time.perf_counter() - t0  # the claims' evaluation included
    else:
        _claims()

    # ------------------------------------------------------------------ claims
    claims = evaluated["claims"]
    write_csv(out / "claims.csv", claims, ["id", "source", "claim", "criterion", "verdict", "evidence_line", "evidence",
                                            "figure", "runs_used", "runs_diverged", "diverged_runs", "used_runs"])

    # ------------------------------------------------------------------ drive torque limits
    torque = torque_check(outcomes, case_name)

    # ------------------------------------------------------------------ the paper's stated arm
    s_files = {c: (f"stated_arm/{o.file}" if o.file and not stated_is_main else o.file) for c, o in s_outcomes.items()}
    stated = {
        "case": STATED_CASE, "is_main_case": stated_is_main, "parameters": s_arm.to_dict(),
        "perturbation": design["perturbation"] if stated_is_main else s_perturbation,
        "linear_stability": s_linear, "mechanism": s_mech,
        "sentences": mechanism_sentences(s_mech, (s_linear or {}).get("rows", [])),
        "growth": nan_to_none(growth),
        "runs": {c: {"id": o.spec.run_id, "status": o.status, "diverged_at": o.diverged_at, "message": o.message,
                     "divergence_kind": o.divergence_kind, "file": s_files[c], "n_samples": o.n_samples}
                 for c, o in s_outcomes.items()},
    }

    # ------------------------------------------------------------------ robustness studies (--extended)
    ext = None
    if extended or extended_settings is not None:
        from .extended import ExtendedSettings, default_extended_settings, run_extended

        t0 = time.perf_counter()
        es = extended_settings if extended_settings is not None else default_extended_settings(quick)
        if not isinstance(es, ExtendedSettings):
            raise ValueError(f"extended_settings must be an ExtendedSettings, got {type(es).__name__}")
        ext = run_extended(out, es, workers=workers, progress=progress,
                           figures=render.extended_tasks if renderer is not None else None)
        from .study_tuning import run_tuning_study  # "Tuned and payload-aware designs" (issue 12)

        ext["tuning"] = run_tuning_study(out, es, workers=workers, progress=progress,
                                         figure=render.tuning_figure if renderer is not None else None)
        timings["extended_s"] = time.perf_counter() - t0

    # ------------------------------------------------------------------ summary
    fig_data = {fig: [files[k] for k in keys.values()] for fig, keys in plan["figures"].items()}
    fig_data.update({"fig08": ["sweep_speed.csv"], "fig09": ["sweep_speed.csv"], "fig11": ["sweep_payload.csv"]})
    run_figs: dict = {}
    for fig, keys in plan["figures"].items():
        for k in keys.values():
            run_figs.setdefault(k, []).append(fig)
    for k in plan["speed_sweep"]:
        run_figs.setdefault(k, []).extend(["fig08", "fig09"])
    for k in plan["payload_sweep"]:
        run_figs.setdefault(k, []).append("fig11")
    runs = []
    for key, o in sorted(outcomes.items(), key=lambda kv: (kv[0][0], kv[0][2], kv[0][1])):
        runs.append({
            "id": o.spec.run_id, "controller": o.spec.controller, "speed": o.spec.speed, "payload": o.spec.payload,
            "status": o.status, "diverged_at": o.diverged_at, "divergence_kind": o.divergence_kind,
            "message": o.message, "metrics": nan_to_none(o.metrics), "extras": nan_to_none(o.extras), "file": files.get(key),
            "n_samples": o.n_samples, "wall_time_s": o.wall_time, "figures": sorted(set(run_figs.get(key, []))),
        })
    n_div = sum(o.diverged for o in outcomes.values())
    verdict_counts = {}
    for c in claims:
        verdict_counts[c["verdict"]] = verdict_counts.get(c["verdict"], 0) + 1
    summary = {
        "title": "Reproduction of Liu, Liu & Meng (2018), section 4",
        "flexarm_version": __version__,
        "generated": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": command,
        "platform": {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count()},
        "workers": workers,
        "numba_cache": "warm" if warm else f"cold (compiled in this run in {compiled.get('wall_s', 0.0):.0f} s)",
        "case": {"name": case_name, "parameters": arm.to_dict()},
        "settings": settings.to_dict(),
        "controller_overrides": {c: v for c, v in overrides.items() if v},
        "controllers": nan_to_none(controller_settings(controllers)),
        "design": nan_to_none({"rows": design["rows"], "K_f": design["K_f"], "separation": design["separation"],
                               "perturbation": design["perturbation"],
                               "linear_stability": design["linear_stability"]}),
        "counts": {"runs": len(outcomes), "diverged": n_div,
                   "diverged_by_controller": {c: sum(o.diverged for o in outcomes.values() if o.spec.controller == c)
                                              for c in names},
                   "runs_by_controller": {c: sum(1 for o in outcomes.values() if o.spec.controller == c)
                                          for c in names},
                   "verdicts": verdict_counts},
        "tables": {"performance": perf_rows},
        "claims": claims,
        "torque": torque,
        "stated_arm": stated,
        "compile": nan_to_none(compiled) if compiled else {"cold": False},
        # what each figure shows and the data behind it; the renderer adds the files it drew
        "figures": {fig: {"title": FIGURES[fig], "data": fig_data[fig]} for fig in FIGURES},
        "animation": {"data": fig_data["fig06"]},
        "runs": runs,
        "timings": timings,
        "profile": profile,
    }
    if ext is not None:
        summary["extended"] = ext
    t0 = time.perf_counter()
    summary["timings"]["total_s"] = time.perf_counter() - t_start
    profile["main_cpu_s"] = cpu_seconds()  # this process (its threads included) since it started
    if renderer is not None:
        renderer.finish(out, summary, settings)
        summary["timings"]["report_s"] = time.perf_counter() - t0
    summary["timings"]["total_s"] = time.perf_counter() - t_start
    (out / "summary.json").write_text(json.dumps(nan_to_none(summary), indent=1, allow_nan=False))
    return summary
