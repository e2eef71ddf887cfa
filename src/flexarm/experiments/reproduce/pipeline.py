"""[experiments] ``run_reproduction``: every simulation of section 4, the figures, tables, verdicts and the report."""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import sys
import time
from collections.abc import Mapping
from pathlib import Path

from ..._version import __version__
from ...model.arm import FlexibleArm
from ...control.composite import PAPER_CONTROLLER_NAMES, build, from_paper
from . import figures as F
from . import paper
from .claims import evaluate_claims
from .config import CONTROLLERS, ReproductionSettings, default_settings
from .design import controller_settings, design_quantities, linear_stability
from .measures import EXTRA_KEYS, METRIC_KEYS
from .report import write_report
from .runner import RunSpec, execute, nan_to_none, run_all, simulator_cache_is_warm, start_workers, warm_up, write_csv

__all__ = ["run_reproduction", "resolve_case", "normalise_overrides", "experiment_specs", "FIGURES"]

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


def resolve_case(case) -> tuple[FlexibleArm, str]:
    """``(arm, description)`` from a built-in case name, an ``ARM.toml`` path, a FlexibleArm or a callable."""
    from ...model.cases import CASES, get_case
    from ...model.io import load_arm

    if isinstance(case, FlexibleArm):
        arm, name = case, "custom FlexibleArm"
    elif isinstance(case, (str, os.PathLike)):
        spec = os.fspath(case)
        if spec in CASES:
            arm, name = get_case(spec), spec
        elif spec.endswith(".toml"):
            if not Path(spec).is_file():
                raise ValueError(f"case = {spec!r}: arm file does not exist")
            arm, name = load_arm(spec), spec
        else:
            raise ValueError(f"case = {spec!r} is neither a built-in case ({', '.join(CASES)}) nor an ARM.toml file")
    elif callable(case):
        arm, name = case(), getattr(case, "__name__", repr(case))
        if not isinstance(arm, FlexibleArm):
            raise ValueError(f"case() must return a FlexibleArm, got {type(arm).__name__}")
    else:
        raise ValueError(f"case must be a case name, an ARM.toml path, a FlexibleArm or a callable; got {case!r}")
    if arm.n_joints != 2:
        raise ValueError(f"the paper's case study has 2 links; case {name!r} has {arm.n_joints}")
    return arm, name


def normalise_overrides(overrides, names=CONTROLLERS) -> dict:
    """``{controller: {parameter: value}}`` from ``{parameter: value}`` (all controllers) and/or
    ``{controller: {parameter: value}}`` (one controller; wins over the general ones), for the controllers ``names``."""
    from ...control.composite import controller_names

    CONTROLLERS = tuple(names)
    known = controller_names()
    per = {c: {} for c in CONTROLLERS}
    if not overrides:
        return per
    if not isinstance(overrides, Mapping):
        raise ValueError(f"controller_overrides must be a dict, got {type(overrides).__name__}")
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
                raise ValueError(f"controller_overrides[{key!r}] must be a dict of parameters, got {value!r}")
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


def _call(tag, fn, args):
    return tag, fn(*args)


def _parallel_map(tasks, workers, progress, desc):
    """Run ``(tag, fn, args)`` tasks (in the loky pool if ``workers > 1``); ``[(tag, result)]`` in completion order."""
    from tqdm.auto import tqdm

    if workers <= 1:
        gen = (_call(*task) for task in tasks)
    else:
        from joblib import Parallel, delayed

        gen = Parallel(n_jobs=workers, backend="loky", return_as="generator_unordered", batch_size=1)(
            delayed(_call)(*task) for task in tasks)
    out = []
    bar = tqdm(gen, total=len(tasks), desc=desc, unit="task", file=sys.stderr, disable=not progress,
               dynamic_ncols=True)
    for tag, result in bar:
        out.append((tag, result))
        if tag == "run":
            status = "ok" if not result.diverged else f"diverged at {result.diverged_at:.3g} s"
            bar.set_postfix_str(f"{result.spec.run_id}: {status}", refresh=False)
        else:
            bar.set_postfix_str(f"{tag} written", refresh=False)
    return out


def run_reproduction(out_dir="flexarm-report", quick: bool = False, workers: int | None = None, case="liu2018",
                     controller_overrides=None, settings: ReproductionSettings | None = None, progress: bool = True,
                     command: str | None = None, extended: bool = False, extended_settings=None,
                     controllers=None) -> dict:
    """Run the whole reproduction of section 4 and write the report into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Output directory (created): ``report.html``, ``report.md``, ``fig04.png`` ... ``fig11.png``,
        ``animation.gif``, ``summary.json``, CSV tables and ``runs/*.nc`` (time series of the figure runs).
    quick : bool
        Coarse grids and 4 s runs (:func:`flexarm.experiments.reproduce.default_settings`); ignored if ``settings`` is given.
    workers : int, optional
        Worker processes (joblib, loky); default: all cores.  1 runs everything in this process.
    case : str, path, FlexibleArm or callable
        The arm: a built-in case name (default ``"liu2018"``), an ``ARM.toml`` file, an arm, or a callable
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

    Returns
    -------
    dict
        The content of ``summary.json``.
    """
    t_start = time.perf_counter()
    settings = settings if settings is not None else default_settings(quick)
    if not isinstance(settings, ReproductionSettings):
        raise ValueError(f"settings must be a ReproductionSettings, got {type(settings).__name__}")
    workers = int(workers) if workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise ValueError(f"workers = {workers!r} must be >= 1")
    if controllers is not None:
        settings = settings.replace(controllers=tuple(controllers))
    arm, case_name = resolve_case(case)
    names = settings.controllers
    overrides = normalise_overrides(controller_overrides, names)
    timings = {}

    t0 = time.perf_counter()
    controllers = {c: build(c, arm, **overrides[c]) for c in names}  # validates the overrides
    # the design quantities are the paper's (K_f, gains, time scales): its schemes, with the overrides given for them
    paper_ctrls = {c: controllers[c] if c in controllers else from_paper(c, arm) for c in PAPER_CONTROLLER_NAMES}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    # The workers load the simulator from numba's cache while this process does the design analysis.  From a
    # cold cache one worker compiles it (and writes the cache) first, and the others then load it, rather than
    # every worker compiling the same code.
    warm = simulator_cache_is_warm(arm, list(controllers.values()))
    pool = None
    if workers > 1:
        pool = start_workers(arm, list(controllers.values()), settings, workers, count=workers if warm else 1)
    design = design_quantities(arm, paper_ctrls)
    timings["design_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    if pool is None:
        warm_up(arm, list(controllers.values()), settings)
    else:
        list(pool)
        if not warm:
            list(start_workers(arm, list(controllers.values()), settings, workers))
    timings["workers_ready_s"] = time.perf_counter() - t0

    plan = experiment_specs(settings)
    lengths = [link.length for link in arm.links]
    # stage 1: the figure runs (they keep their series)
    t0 = time.perf_counter()
    series_specs = [sp for sp in plan["specs"] if sp.keep_series]
    sweep_specs = [sp for sp in plan["specs"] if not sp.keep_series]
    outcomes = run_all(series_specs, arm, controllers, settings, workers=workers, progress=progress, out_dir=out,
                       desc="figure runs")
    timings["figure_runs_s"] = time.perf_counter() - t0

    # stage 2: the figures of those runs, the animation and the linear analysis, mixed with the sweep runs
    # (so that no worker idles while another renders the animation)
    t0 = time.perf_counter()
    fig_outcomes = {fig: {c: outcomes[k] for c, k in keys.items()} for fig, keys in plan["figures"].items()}
    titles = {
        "fig04": f"Fig. 4 - tracking at omega = {settings.slow_speed:g} rad/s, initial payload",
        "fig05": f"Fig. 5 - tracking at omega = {settings.slow_speed:g} rad/s, payload increase "
                 f"{settings.payload_increase:g} kg",
        "fig06": f"Fig. 6 - tracking at omega = {settings.fast_speed:g} rad/s, initial payload",
        "fig07": f"Fig. 7 - tracking at omega = {settings.fast_speed:g} rad/s, payload increase "
                 f"{settings.payload_increase:g} kg",
    }
    configs = {"initial (theta = 0)": (0.0,) * arm.n_joints, "target (theta = a)": settings.final}
    tasks = [("animation.gif", F.animation, (arm, fig_outcomes["fig06"], settings, str(out / "animation.gif"))),
             # the linear analysis runs in a worker, where python-control is imported already
             ("linear analysis", linear_stability, (controllers, configs, settings.dt))]
    for fig in ("fig04", "fig05", "fig06", "fig07"):
        tasks.append((f"{fig}.png", F.comparison_figure,
                      (fig_outcomes[fig], settings, titles[fig], str(out / f"{fig}.png"), lengths)))
    tasks.append(("fig10.png", F.error_figure, (fig_outcomes["fig10"], settings, str(out / "fig10.png"))))
    tasks += [("run", execute, (sp, arm, controllers[sp.controller], settings, str(out))) for sp in sweep_specs]
    for tag, result in _parallel_map(tasks, workers, progress, "sweep runs and figures"):
        if tag == "run":
            outcomes[result.spec.key] = result
        elif tag == "animation.gif":
            anim = result
        elif tag == "linear analysis":
            design["linear_stability"] = result
    anim["path"] = "animation.gif"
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

    # stage 3: the sweep figures (they need every run)
    t0 = time.perf_counter()
    tasks = [("fig08.png", F.speed_sweep_figure, (speed_rows, settings, str(out / "fig08.png"))),
             ("fig09.png", F.rms_sweep_figure, (speed_rows, settings, str(out / "fig09.png"))),
             ("fig11.png", F.payload_figure, (payload_rows, settings, str(out / "fig11.png")))]
    _parallel_map(tasks, workers, progress, "sweep figures")
    timings["sweep_figures_s"] = time.perf_counter() - t0

    # ------------------------------------------------------------------ claims
    claims = evaluate_claims(outcomes, settings, design)
    write_csv(out / "claims.csv", claims, ["id", "source", "claim", "criterion", "verdict", "evidence", "figure",
                                            "runs_used", "runs_diverged"])

    # ------------------------------------------------------------------ robustness studies (--extended)
    ext = None
    if extended or extended_settings is not None:
        from .extended import ExtendedSettings, default_extended_settings, run_extended

        t0 = time.perf_counter()
        es = extended_settings if extended_settings is not None else default_extended_settings(quick)
        if not isinstance(es, ExtendedSettings):
            raise ValueError(f"extended_settings must be an ExtendedSettings, got {type(es).__name__}")
        ext = run_extended(out, es, workers=workers, progress=progress)
        from .study_tuning import run_tuning_study  # "Tuned and payload-aware designs" (issue 12)

        ext["tuning"] = run_tuning_study(out, es, workers=workers, progress=progress)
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
        "numba_cache": "warm" if warm else "cold (compiled in this run)",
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
        "figures": {fig: {"file": f"{fig}.png", "title": FIGURES[fig], "data": fig_data[fig]} for fig in FIGURES},
        "animation": {**anim, "data": fig_data["fig06"]},
        "runs": runs,
        "timings": timings,
    }
    if ext is not None:
        summary["extended"] = ext
    t0 = time.perf_counter()
    summary["timings"]["total_s"] = time.perf_counter() - t_start
    write_report(out, summary, settings)
    summary["timings"]["report_s"] = time.perf_counter() - t0
    summary["timings"]["total_s"] = time.perf_counter() - t_start
    (out / "summary.json").write_text(json.dumps(nan_to_none(summary), indent=1, allow_nan=False))
    return summary
