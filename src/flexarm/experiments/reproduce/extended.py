"""[experiments] Robustness studies of the three controllers (``flexarm reproduce --extended``, issue 6): plan and run them.

Four studies on one arm (:class:`ExtendedSettings`, :func:`run_extended`), each with a setup, a table, a
figure (drawn by the report stage) and a verdict computed from the numbers:

1. **sensors** — white noise on the joint angles (and, proportionally, on the measured modal coordinates),
   encoder quantisation, measurement delay, and a control period longer than the RK4 step (the controller run
   every k steps with zero-order hold, ``flexarm.simulate(..., control_every=k)``);
2. **torque** — torque saturation at fractions of each controller's own unlimited peak torque, with the ESO
   fed the applied virtual control (``eso_input="applied"``, flexarm's default) and the commanded one
   (``"commanded"``, the naive implementation that winds up);
3. **modes** — a plant with more assumed modes per link than the controller's design model (spillover),
   with the peak amplitude and strain energy of every plant mode and the linearised loop's least stable
   eigenvalue;
4. **montecarlo** — ``draws`` plants with EI, rho and payload drawn uniformly within stated bounds, the same
   draws for the three controllers; only metrics are kept (no time series).

The arm is a parameter (``case``).  The paper's liu2018 substitute is not used: every one of its closed
loops with the paper's settings diverges (docs/control.md, docs/table1_reconstruction.md), so robustness
studies on it would compare divergence times only.  By default the studies use the built-in case
:data:`PREFERRED_CASE` when flexarm has it, else :func:`fallback_arm` (a stiff two-link arm with reflected
motor inertia on which the three nominal loops are stable).  Optionally one row of each study is also run on
liu2018 for the record.

Runs go through joblib's loky pool (the one the reproduction already started); a worker returns a small dict
of numbers per run (time series only for the few runs drawn as time responses, decimated).

A study has two halves, one per pipeline stage:

* here (experiments), its runs (:func:`plan_runs`: ``{study-key: ExtRun}``) and a function computing its data
  from the outcomes, ``_<study>_study(settings, outcomes, runs, ...) -> dict`` with at least ``"rows"`` (one
  plain-data row per run or condition) and ``"verdict"`` (sentences computed from the numbers); it becomes
  ``summary["studies"][key]`` (:data:`STUDIES` gives the order) and, if its figure needs time series,
  ``figure_inputs[key]`` in :func:`run_extended`;
* at the report stage, ``figure(study, series, settings, path)`` in
  :data:`flexarm.report.reproduction.extended_figures.STUDY_FIGURES` and ``section(doc, ext, number)`` in
  :data:`flexarm.report.reproduction.extended_writer.STUDY_SECTIONS`, under the same key.

A new study (in a module of its own, called from :func:`run_extended`) adds its key to :data:`STUDIES`, its
data to ``studies`` and its two renderers to those tables (docs/robustness.md, "Adding a study").

The modules, one concept each (this one plans the runs, runs them and writes the data; it re-exports every name of
the others, so ``from flexarm.experiments.reproduce.extended import ...`` works as before the split):

* :mod:`.extended_settings` -- :class:`ExtendedSettings`, the studies' arm (:func:`resolve_extended_case`,
  :func:`fallback_arm`), the default payload range and the names shared with the report stage;
* :mod:`.extended_runs` -- one run (:class:`ExtRun`, :func:`run_case`), the loky pool (``_execute``) and the numbers
  every study uses (:func:`worst`, :func:`settle_fraction`, the table rows, "ADRC loses to PD");
* :mod:`.study_sensors`, :mod:`.study_torque`, :mod:`.study_modes`, :mod:`.study_montecarlo` -- the four studies
  (rows and verdict from the outcomes; the linearised loops of the sensors and modes studies; the Monte Carlo
  draws);
* here -- :func:`plan_runs`, the liu2018 record rows, the case facts, :func:`run_extended` and its data files.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ...control.composite import from_paper
from .config import CONTROLLERS
# the parts, one concept per module; every name the former single-module ``extended`` had is re-exported from here
# (its importers, e.g. study_tuning's ``from .extended import ExtRun, _execute, ...``, keep working)
from .extended_runs import (WORSE_TOLERANCE, ExtRun, _chunks, _decimated, _execute, _loses,  # noqa: F401
                            _ranked, _run_chunk, _status_text, _study_row, _unique, build_plant, run_case,
                            settle_fraction, settle_time_of, trajectory, worst)
from .extended_settings import (ADRC, EXTENDED_FIGURES, FALLBACK_NAME, METRIC_LABELS,  # noqa: F401
                                PAPER_PAYLOAD_RATIO, PREFERRED_CASE, STUDIES, STUDY_METRICS, ExtendedSettings,
                                _fmt, _tuple, default_extended_settings, default_payload_range, fallback_arm,
                                number_text, resolve_extended_case)
from .runner import write_csv
from .study_modes import _higher, _linear_rows, _modes_study  # noqa: F401
from .study_montecarlo import _mc_runs, _mc_study, mc_draws  # noqa: F401
from .study_sensors import PERIOD_SCAN_MAX, _ms, _period_linear, _period_verdict, _sensor_study  # noqa: F401
from .study_torque import _torque_study  # noqa: F401


__all__ = ["ExtendedSettings", "default_extended_settings", "fallback_arm", "resolve_extended_case", "ExtRun",
           "run_case", "run_extended", "build_plant", "mc_draws", "settle_time_of", "settle_fraction",
           "PREFERRED_CASE", "FALLBACK_NAME", "EXTENDED_FIGURES", "ADRC", "STUDIES", "number_text"]


def _case_facts(arm, name, controllers, settings) -> dict:
    """Why this arm: its frequencies, its nominal linear stability, and (fallback) the 2-mode design's."""
    from ...analysis.linearization import linearize_closed_loop

    facts = {"locked_frequencies": arm.natural_frequencies(np.zeros(arm.n_joints), "locked").tolist(),
             "free_frequencies": arm.natural_frequencies(np.zeros(arm.n_joints), "free").tolist(),
             "mode_frequencies": [f.tolist() for f in arm.mode_frequencies()],
             "eso_omega0": float(controllers["adrc-pd"].eso_omega0[0]), "nominal": {}, "two_mode_design": None}
    for c in CONTROLLERS:
        lin = linearize_closed_loop(controllers[c], (0.0,) * arm.n_joints, sampled=True, dt=settings.dt)
        facts["nominal"][c] = {"spectral_abscissa": float(lin.spectral_abscissa), "stable": bool(lin.is_stable)}
    if name == FALLBACK_NAME and max(arm.modes) == 1:
        a2 = arm.replace(modes=2)
        two = {}
        for c in CONTROLLERS:
            lin = linearize_closed_loop(from_paper(c, a2), (0.0,) * arm.n_joints, sampled=True, dt=settings.dt)
            top = lin.table()[0]
            two[c] = {"spectral_abscissa": float(lin.spectral_abscissa), "stable": bool(lin.is_stable),
                      "frequency": float(top["frequency"])}
        facts["two_mode_design"] = two
    return facts


def _columns(rows) -> list:
    """Every key of ``rows`` in first-seen order (rows of different kinds have different columns)."""
    return list(dict.fromkeys(k for r in rows for k in r))


def _flat(rows, keys):
    out = []
    for r in rows:
        f = {k: v for k, v in r.items() if not isinstance(v, list)}
        for k in keys:
            for j, v in enumerate(r[k]):
                f[f"{k}_{j + 1}"] = v
        out.append(f)
    return out


def series_fraction(settings: ExtendedSettings):
    """The torque fraction whose runs are drawn as time series (the middle one), None without limits."""
    fr = settings.torque_fractions
    return fr[len(fr) // 2] if fr else None


def plan_runs(settings: ExtendedSettings, arm, nominal_peak=None, payload_range=(0.0, 0.0)):
    """``{study-key: ExtRun}`` of every study (``nominal_peak`` None: only the nominal runs)."""
    s = settings
    runs = {}
    for c in CONTROLLERS:
        runs["nominal", c] = ExtRun(c, keep_series=True)
    if nominal_peak is None:
        return runs
    for c in CONTROLLERS:
        for lv in s.noise_levels:
            runs["noise", c, lv] = ExtRun(c, angle_noise=lv, deflection_noise=lv * s.deflection_noise_ratio,
                                          noise_seed=s.noise_seed if lv else 0)
        for counts in s.encoder_counts:
            runs["encoder", c, counts] = ExtRun(c, encoder_counts=counts)
        for d in s.delays:
            runs["delay", c, d] = ExtRun(c, delay=d)
        for k in s.control_periods:
            runs["period", c, k] = ExtRun(c, control_every=k)
        for ei in (("applied", "commanded") if c in ADRC else ("applied",)):
            for f in (1.0,) + s.torque_fractions:
                lim = None if f == 1.0 else tuple(float(f * p) for p in nominal_peak[c])
                keep = f == series_fraction(s)
                runs["torque", c, ei, f] = ExtRun(c, eso_input=ei if lim is not None else "applied", torque_limit=lim,
                                                  keep_series=keep)
        for e in (0,) + s.extra_modes:
            runs["modes", c, e] = ExtRun(c, plant_modes=None if e == 0 else max(arm.modes) + e, keep_series=True)
            if e and s.fine_substeps > 1:
                runs["modes-fine", c, e] = ExtRun(c, plant_modes=max(arm.modes) + e, substeps=s.fine_substeps)
    return runs


def _record_runs(settings, payload_range, draws):
    """One row of each study on liu2018 (nominal, middle noise level, +1 plant mode, first MC draw, the smallest
    torque fraction of the liu2018 peak is not defined: its runs diverge, so no torque row)."""
    s = settings
    lv = s.noise_levels[len(s.noise_levels) // 2] if len(s.noise_levels) > 1 else 0.0
    runs = {}
    d = draws[0]
    for c in CONTROLLERS:
        runs["liu", "nominal", c] = ExtRun(c, on="liu2018")
        if lv:
            runs["liu", "noise", c] = ExtRun(c, angle_noise=lv, deflection_noise=lv * s.deflection_noise_ratio,
                                             noise_seed=s.noise_seed, on="liu2018")
        runs["liu", "modes", c] = ExtRun(c, plant_modes=3, on="liu2018")
        runs["liu", "mc", c] = ExtRun(c, ei_scale=d["ei_scale"], rho_scale=d["rho_scale"], payload=d["payload"],
                                      on="liu2018", modal=False)
    return runs


def run_extended(out_dir, settings: ExtendedSettings | None = None, workers: int = 1, progress: bool = True,
                 quick: bool = False, figures=None) -> dict:
    """Run the robustness studies, write their data (``ext_*.csv``, ``ext_series.npz``) into ``out_dir`` and
    return their summary (plain data, for ``summary.json``).

    Parameters
    ----------
    out_dir : path
        Output directory (created).
    settings : ExtendedSettings, optional
        Default :func:`default_extended_settings(quick) <default_extended_settings>`.
    workers : int
        Processes of joblib's loky pool (1: here).
    progress : bool
        Progress bars on stderr.
    quick : bool
        The quick settings (when ``settings`` is not given).
    figures : callable, optional
        ``figures(studies, figure_inputs, settings, out_dir) -> [(tag, fn, args), ...]``: the tasks drawing the
        studies' figures, run in the same pool once the studies are computed.  The report stage passes
        :func:`flexarm.report.reproduction.extended_figures.figure_tasks` (which writes ``ext_<study>.png``);
        ``None``: data only.  ``studies`` is ``summary["studies"]`` (one entry per study, :data:`STUDIES`),
        ``figure_inputs[study]`` what that study's figure needs beyond it (here the time series of the runs drawn
        as time responses, for the torque and modes studies).
    """
    t_start = time.perf_counter()
    s = settings if settings is not None else default_extended_settings(quick)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    arm, name, origin = resolve_extended_case(s.case)
    if arm.n_joints != 2:
        raise ValueError(f"the robustness studies need a two-link arm; {name!r} has {arm.n_joints}")
    payload_range = s.payload_range if s.payload_range is not None else default_payload_range(arm)
    timings = {}
    controllers = {("study", c, ei): from_paper(c, arm, **({} if ei == "applied" else {"eso_input": ei}))
                   for c in CONTROLLERS for ei in (("applied", "commanded") if c in ADRC else ("applied",))}
    arms = {"study": arm}
    record = s.liu2018_record and name != "liu2018"
    if record:
        from ...model.cases import get_case

        arms["liu2018"] = get_case("liu2018")
        controllers.update({("liu2018", c, "applied"): from_paper(c, arms["liu2018"]) for c in CONTROLLERS})
    ctrl = {c: controllers[("study", c, "applied")] for c in CONTROLLERS}

    # stage 1: the nominal runs (the torque limits are fractions of their peak torques)
    t0 = time.perf_counter()
    nominal_runs = plan_runs(s, arm)
    outcomes = _execute(_chunks(_unique(nominal_runs).values(), 1), arms, controllers, s, workers, progress,
                        "extended: nominal runs")
    nominal = {c: outcomes[nominal_runs["nominal", c].key] for c in CONTROLLERS}
    bad = [c for c in CONTROLLERS if nominal[c]["status"] != "ok"]
    if bad:
        raise RuntimeError(f"the nominal loop of {', '.join(bad)} diverges on the arm {name!r}: robustness studies "
                           f"need a stable nominal loop; choose another --extended-case")
    nominal_peak = {c: [m["peak_torque"] for m in nominal[c]["metrics"]] for c in CONTROLLERS}
    timings["nominal_s"] = time.perf_counter() - t0

    # stage 2: every study at once, Monte Carlo in chunks (metrics only)
    t0 = time.perf_counter()
    draws = mc_draws(s, payload_range)
    runs = plan_runs(s, arm, nominal_peak, payload_range)
    mc = _mc_runs(draws)
    rec = _record_runs(s, payload_range, draws) if record else {}
    study_unique = [r for k, r in _unique({**runs, **rec}).items() if k not in outcomes]
    chunks = _chunks(study_unique, 1) + _chunks(_unique(mc).values(), s.mc_chunk)
    outcomes.update(_execute(chunks, arms, controllers, s, workers, progress, "extended: robustness runs"))
    timings["runs_s"] = time.perf_counter() - t0
    all_runs = {**runs, **mc, **rec}

    # linear analysis of the modes study and of the case
    t0 = time.perf_counter()
    plants = {(c, e): build_plant(arm, modes=max(arm.modes) + e) if e else arm
              for c in CONTROLLERS for e in (0,) + s.extra_modes}
    linear = _linear_rows(ctrl, arm, plants, s.dt, s.final)
    facts = _case_facts(arm, name, ctrl, s)
    period_linear = _period_linear(ctrl, arm, s)
    timings["linear_s"] = time.perf_counter() - t0

    studies = {
        "sensors": _sensor_study(s, outcomes, all_runs, period_linear),
        "torque": _torque_study(s, outcomes, all_runs, nominal_peak),
        "modes": _modes_study(s, arm, outcomes, all_runs, linear),
        "montecarlo": _mc_study(s, draws, outcomes, all_runs, payload_range),
    }
    liu_rows = []
    for (_, study, c), r in rec.items():
        o = outcomes[r.key]
        liu_rows.append({"study": study, "controller": c, "run_id": o["id"], "status": o["status"],
                         "diverged_at": o["diverged_at"], "message": o["message"], **r.describe()})

    # data files
    t0 = time.perf_counter()
    mk = ("overshoot", "settling_time", "rms_error", "residual_vibration", "peak_torque", "peak_deflection")
    sensor_rows = _flat(studies["sensors"]["rows"], mk)
    write_csv(out / "ext_sensors.csv", sensor_rows, _columns(sensor_rows))
    write_csv(out / "ext_torque.csv", _flat(studies["torque"]["rows"], mk + ("saturation_fraction",
                                                                             "peak_disturbance_estimate")))
    write_csv(out / "ext_modes.csv", _flat(studies["modes"]["rows"], mk))
    write_csv(out / "ext_montecarlo.csv", studies["montecarlo"]["rows"])
    write_csv(out / "ext_settle_fraction.csv",
               [{"t": t, **{c: studies["montecarlo"]["aggregate"][c]["curve"][k] for c in CONTROLLERS}}
                for k, t in enumerate(studies["montecarlo"]["t_grid"])])
    series = {}
    for key, o in outcomes.items():
        if o.get("series"):
            for var, v in o["series"].items():
                if var != "mode_labels":
                    series[f"{o['id']}/{var}"] = np.asarray(v)
    np.savez_compressed(out / "ext_series.npz", **series)
    timings["data_s"] = time.perf_counter() - t0

    # the figure inputs: the series of the runs drawn as time responses
    series_runs = {k: o for k, o in outcomes.items() if o.get("series")}
    f_series = series_fraction(s)
    figure_inputs = {
        "torque": {(c, ei): series_runs[all_runs["torque", c, ei, f_series].key] for c in CONTROLLERS
                   for ei in (("applied", "commanded") if c in ADRC else ("applied",))} if f_series else {},
        "modes": {(c, e): series_runs[all_runs["modes", c, e].key] for c in CONTROLLERS for e in (0,) + s.extra_modes}}
    if figures is not None:
        # the report stage's figures (flexarm.report.reproduction.extended_figures.figure_tasks)
        from ..common import parallel_map

        t0 = time.perf_counter()
        parallel_map(figures(studies, figure_inputs, s, out), workers, progress, "extended: figures")
        timings["figures_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - t_start

    n_runs = len({k for k in outcomes})
    n_div = sum(o["status"] != "ok" for o in outcomes.values())
    for st in studies.values():
        for r in st["rows"]:
            r.pop("series", None)
    summary = {
        "case": {"name": name, "origin": origin, "parameters": arm.to_dict(), "facts": facts},
        "settings": {**s.to_dict(), "payload_range": list(payload_range)},
        "payload_range": list(payload_range),
        "payload_rule": (f"the default, the paper's payload increase scaled to this arm: {PAPER_PAYLOAD_RATIO:g} x its "
                         f"heaviest tip mass ({max(k.tip_mass for k in arm.links):g} kg), as the paper's 24.75 kg is "
                         f"{PAPER_PAYLOAD_RATIO:g} x liu2018's 10 kg" if s.payload_range is None else
                         "set in the settings"),
        "nominal": {c: {"run_id": nominal[c]["id"], "metrics": nominal[c]["metrics"]} for c in CONTROLLERS},
        "studies": studies,
        "liu2018_record": liu_rows,
        # every run but the Monte Carlo ones (ext_montecarlo.csv): its parameters, enough to redo it
        "runs": {o["id"]: {k: o[k] for k in ("controller", "eso_input", "on", "sensors", "actuators", "plant",
                                             "substeps", "control_every", "status", "diverged_at", "divergence_kind", "message",
                                             "n_samples", "wall_time_s")}
                 for o in outcomes.values() if o.get("draw") is None},
        # the figure files exist when the report stage drew them (``figures``)
        "figures": {f: {"title": t, **({"file": f"{f}.png"} if figures is not None else {})}
                    for f, t in EXTENDED_FIGURES.items()},
        "data": {"sensors": "ext_sensors.csv", "torque": "ext_torque.csv", "modes": "ext_modes.csv",
                 "montecarlo": ["ext_montecarlo.csv", "ext_settle_fraction.csv"], "series": "ext_series.npz"},
        "counts": {"runs": n_runs, "diverged": n_div, "montecarlo_runs": len(mc)},
        "timings": timings,
    }
    return _clean(summary)


def _clean(v):
    """JSON-ready: numpy to Python, tuples to lists, dict keys to strings; inf settling times stay inf here
    (the caller's nan_to_none turns NaN/inf into null)."""
    if isinstance(v, dict):
        return {(k if isinstance(k, str) else str(k)): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, np.ndarray):
        return [_clean(x) for x in v.tolist()]
    if isinstance(v, (np.floating,)):
        return float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    return v
