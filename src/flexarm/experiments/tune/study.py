"""[experiments] Running a tuning: Optuna study in a resumable journal, batches of trials on the sweep engine.

:func:`run_tuning` searches the parameters of a :class:`~flexarm.experiments.tune.spec.TuneSpec` with Optuna
(multi-objective TPE, NSGA-II or random sampling; Akiba et al., "Optuna: a next-generation hyperparameter
optimization framework", KDD 2019).  Every trial is stored in an Optuna journal file
(``DIR/trials.journal``, :class:`optuna.storages.JournalStorage`), so an interrupted tuning resumes where it
stopped: finished trials are kept, the trials of the interrupted batch are evaluated again with the
parameters already drawn.

Reproducibility: trials are asked in **batches** of ``search.batch`` (fixed by the spec, not by the number of
workers), a batch is asked only when the previous one is told, and the sampler that draws trial ``k`` is seeded
with ``(seed, k)`` -- its draw depends on the finished trials, the trials of its batch asked before it
(Optuna's constant liar) and the seed only.  A run is therefore the same for any number of workers, any engine,
and with or without interruptions.  The candidates are evaluated by
:func:`flexarm.experiments.tune.evaluate.evaluate` on the sweep's engine
(:func:`flexarm.experiments.sweep.runner.open_engine`: local processes or a Dask cluster); a candidate that
fails a linear constraint is pruned before any simulation.

Outputs in ``DIR``: ``trials.csv`` (every trial), ``pareto.csv`` (the feasible non-dominated trials),
``design.toml`` (the chosen design, :mod:`flexarm.experiments.tune.design`), ``baseline.json`` (the comparison
design evaluated on the same scenarios), ``tuning.json`` (everything the report needs), and -- written by the
report stage (:func:`flexarm.report.tuning.write_tuning_report`) -- ``pareto.png`` and ``report.html``.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .evaluate import _CONSTRAINT_NAMES, evaluate
from .spec import TuneSpec

__all__ = ["run_tuning", "TuningResult", "TuningInterrupted", "pareto_front", "STUDY_NAME"]

STUDY_NAME = "flexarm-tune"


class TuningInterrupted(KeyboardInterrupt):
    """SIGINT / SIGTERM during :func:`run_tuning`; the journal is consistent and a rerun resumes."""

    def __init__(self, message, done, total, signal_name="SIGINT"):
        super().__init__(message)
        self.done = done
        self.total = total
        self.signal_name = signal_name


@dataclass
class TuningResult:
    """What :func:`run_tuning` returns (and writes to ``out``)."""

    out: Path
    summary: dict
    trials: object = field(repr=False)   # pandas.DataFrame
    pareto: object = field(repr=False)   # pandas.DataFrame

    @property
    def design_file(self) -> Path:
        return self.out / "design.toml"

    @property
    def chosen(self) -> dict:
        return self.summary["chosen"]


def _derived_seed(seed: int, number: int) -> int:
    digest = hashlib.blake2b(f"flexarm.tune {seed} {number}".encode(), digest_size=4).digest()
    return int.from_bytes(digest, "big")


def _sampler(spec: TuneSpec, number: int):
    import optuna

    s = spec.search
    seed = _derived_seed(s["seed"], number)
    if s["sampler"] == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    if s["sampler"] == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=max(4, s["batch"] * 2))
    # constraints: Trial.set_constraint (Optuna >= 5), read by the samplers from the trial
    return optuna.samplers.TPESampler(seed=seed, n_startup_trials=s["startup_trials"], multivariate=True,
                                      constant_liar=True)


class _Lock:
    """An exclusive lock on the tuning directory (a second tuning into it fails with StoreLocked)."""

    def __init__(self, folder: Path):
        self.path = folder / ".tune.lock"
        self.fh = None

    def __enter__(self):
        from ..sweep.store import StoreLocked

        self.fh = open(self.path, "a+")
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.fh.close()
            raise StoreLocked(f"the tuning directory {self.path.parent} is in use by another running tuning "
                              f"(lock {self.path})") from None
        return self

    def __exit__(self, *exc):
        try:
            fcntl.flock(self.fh, fcntl.LOCK_UN)
        finally:
            self.fh.close()
        return False


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.floating, float)):
        v = float(v)
        return v if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def _check_identity(out: Path, spec: TuneSpec):
    path = out / "tune_spec.json"
    ident = json.loads(json.dumps(_jsonable(spec.identity()), sort_keys=True))
    if path.exists():
        old = json.loads(path.read_text())
        if old != ident:
            diff = sorted(k for k in set(old) | set(ident) if old.get(k) != ident.get(k))
            raise ValueError(f"--out {out} holds a tuning of another problem (differs in: {', '.join(diff)}): "
                             "use a new directory, or the same spec to resume")
    else:
        path.write_text(json.dumps(ident, indent=1, sort_keys=True))


def pareto_front(values: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated rows of ``values`` (minimisation; ties kept)."""
    values = np.asarray(values, dtype=float)
    keep = []
    for i in range(values.shape[0]):
        dominated = np.any(np.all(values <= values[i], axis=1) & np.any(values < values[i], axis=1))
        if not dominated:
            keep.append(i)
    return np.array(keep, dtype=int)


def _warm(spec: TuneSpec, core):
    """Load (or compile) the tuned composition's loop in this process (forked workers inherit it)."""
    from ..sweep.worker import warmup
    from .evaluate import _controller

    warmup(core)
    centre = {}
    for p in spec.parameters:
        centre.update(p.midpoint())
    try:
        from ...control.trajectories import Maneuver
        from ...simulation.loop import simulate
        from ..sweep.worker import _design_arm

        ctrl, _ = _controller(core, spec.controller["name"], spec.controller_params(centre))
        arm = _design_arm(core["arm"])
        t = core["trajectory"]
        simulate(arm, ctrl, Maneuver(final=tuple(t["final"]), speed=tuple(t["speed"]), initial=tuple(t["initial"])),
                 duration=10 * core["simulation"]["dt"], dt=core["simulation"]["dt"])
    except Exception:  # pragma: no cover - the trials report their own errors
        pass


def _job(spec, cases, params, name, number, baseline_peaks, linear=True):
    return {"cases": cases, "name": name, "params": params, "constraints": spec.constraints,
            "objectives": [list(o) for o in spec.objectives], "baseline_peaks": baseline_peaks,
            "linear": linear, "number": number}


def _task(core, job):
    from .evaluate import evaluate_task

    return evaluate_task(core, {**job, "core": core})


def _baseline(spec, out, core, cases):
    path = out / "baseline.json"
    if path.exists():
        return json.loads(path.read_text())
    job = _job(spec, cases, spec.baseline["params"], spec.baseline["name"], None, None)
    job["prune"] = False  # the comparison is simulated whatever its margins, and all of them computed
    from ...control.composite import controller_parameters

    cp = spec.constraints.get("converged_parameter")
    accepted = controller_parameters(spec.baseline["name"])
    if cp and accepted is not None and cp not in accepted:
        cp = None  # the baseline has no payload estimate: its loop is the one as built
    job["constraints"] = dict(spec.constraints, stop_early=False, converged_parameter=cp)
    res = _jsonable(evaluate({**job, "core": core}))
    path.write_text(json.dumps(res, indent=1))
    return res


def run_tuning(spec: TuneSpec, out, *, workers: int | None = None, scheduler=None, engine: str | None = None,
               trials: int | None = None, progress: bool = True) -> TuningResult:
    """Run (or resume) the tuning of ``spec`` into the directory ``out``; see the module docstring.

    Parameters
    ----------
    spec : TuneSpec
    out : path
        Tuning directory (created; resumed when it holds a tuning of the same problem).
    workers : int, optional
        Local worker processes (default ``[execution] workers`` or the cores this process may use).
    scheduler : str or distributed.Client, optional
        Dask scheduler: evaluate the trials on that cluster.
    engine : {"auto", "serial", "processes", "threads", "dask"}, optional
    trials : int, optional
        Total number of trials (default ``[search] trials``); a larger number extends a finished tuning.
    progress : bool
        Progress bar on stderr.

    Raises
    ------
    TuningInterrupted
        On SIGINT / SIGTERM: finished trials are stored, a rerun resumes.
    """
    try:
        import optuna
    except ImportError:  # pragma: no cover - the extra is documented
        raise ImportError("flexarm tune needs Optuna: pip install 'flexarm[tune]' (or pip install optuna)") from None
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend
    from optuna.trial import TrialState

    from ..sweep.runner import _Deferred, _Terminate, default_workers, open_engine

    if not isinstance(spec, TuneSpec):
        raise ValueError(f"spec must be a flexarm.experiments.tune.TuneSpec, got {type(spec).__name__}")
    total = spec.search["trials"] if trials is None else trials
    if isinstance(total, bool) or not isinstance(total, int) or total < 1:
        raise ValueError(f"trials = {total!r} is not allowed: must be an integer >= 1")
    workers = workers or spec.execution.get("workers") or default_workers()
    scheduler = scheduler if scheduler is not None else spec.execution.get("scheduler")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with _Lock(out):
        _check_identity(out, spec)
        core = spec.scenarios.core()
        cases = [(c.case_id, c.params) for c in spec.scenarios.iter_cases()]
        _warm(spec, core)
        baseline = _baseline(spec, out, core, cases)  # an infeasible baseline is reported, not required
        peaks = {c["case_id"]: c["peak_torque_joints"] for c in baseline.get("cases", [])}
        storage = JournalStorage(JournalFileBackend(str(out / "trials.journal")))
        study = optuna.create_study(study_name=STUDY_NAME, storage=storage, load_if_exists=True,
                                    directions=["minimize"] * len(spec.objectives), sampler=_sampler(spec, 0))
        dists = spec.distributions()
        B = spec.search["batch"]
        eng = None
        bar = None
        n_run = 0
        old_term = None
        if threading.current_thread() is threading.main_thread():
            def _on_term(signum, frame):
                raise _Terminate()

            old_term = signal.signal(signal.SIGTERM, _on_term)
        try:
            from tqdm import tqdm

            done0 = sum(t.state.is_finished() for t in study.get_trials(deepcopy=False))
            bar = tqdm(total=max(total, done0), initial=min(done0, total), unit="trial", file=sys.stderr,
                       disable=not progress, desc="tune", dynamic_ncols=True)
            while True:
                all_trials = study.get_trials(deepcopy=False)
                pending = []
                for t in all_trials:
                    if t.state == TrialState.RUNNING:
                        if set(t.params) != set(dists):  # the ask was killed (SIGKILL) half-way: drop the trial
                            study.tell(t.number, state=TrialState.FAIL)
                            continue
                        pending.append(t.number)
                n_asked = len(all_trials)
                if pending:
                    end = min((min(pending) // B + 1) * B, total)
                elif n_asked >= total:
                    break
                else:
                    end = min((n_asked // B + 1) * B, total)
                with _Deferred():  # a batch is asked whole (Ctrl-C is raised after): the draws stay reproducible
                    for number in range(n_asked, end):
                        study.sampler = _sampler(spec, number)
                        trial = study.ask(fixed_distributions=dists)
                        pending.append(trial.number)
                if not pending:  # pragma: no cover - only failed asks at the end
                    break
                frozen = {t.number: t for t in study.get_trials(deepcopy=False)}
                if eng is None:
                    eng = open_engine(core, workers=workers, scheduler=scheduler, engine=engine or "auto",
                                      task=_task)
                for number in pending:
                    params = spec.controller_params(frozen[number].params)
                    eng.submit(_job(spec, cases, params, spec.controller["name"], number, peaks))
                for _ in pending:
                    job, res = eng.next_done()
                    if isinstance(res, Exception):
                        res = {"number": job["number"], "status": "failed", "error": f"{type(res).__name__}: {res}",
                               "objectives": None, "constraints": None, "violations": [], "cases": [],
                               "linear": None, "params": job["params"]}
                    with _Deferred():  # a finished evaluation is stored whole
                        _tell(study, frozen[res["number"]], res)
                    n_run += 1
                    bar.update(1)
        except KeyboardInterrupt as exc:
            if eng is not None:
                eng.close(cancel=True)
                eng = None
            done = sum(t.state.is_finished() for t in study.get_trials(deepcopy=False))
            name = "SIGTERM" if isinstance(exc, _Terminate) else "SIGINT"
            raise TuningInterrupted(f"tuning interrupted ({name}) after {done} of {total} trials; run the same "
                                    f"command again to resume ({out})", done, total, name) from None
        finally:
            if old_term is not None:
                signal.signal(signal.SIGTERM, old_term)
            if bar is not None:
                bar.close()
            if eng is not None:
                eng.close()
        summary, table, front = _results(spec, study, baseline, out, total)
        summary["timings"] = {"this_run_s": time.perf_counter() - t_start, "trials_this_run": n_run,
                              "workers": workers if scheduler is None else None}
        (out / "tuning.json").write_text(json.dumps(_jsonable(summary), indent=1, allow_nan=False))
    return TuningResult(out=out, summary=summary, trials=table, pareto=front)


def _tell(study, frozen, res):
    """Store the evaluation in the trial's user attributes and tell Optuna its state."""
    import optuna
    from optuna.trial import TrialState

    trial = optuna.Trial(study, frozen._trial_id)
    slim = {k: res.get(k) for k in ("status", "error", "violations", "objectives", "constraints", "elapsed_s")}
    lin = res.get("linear")
    if lin is not None:
        slim["linear"] = {k: lin[k] for k in ("stable", "spectral_abscissa", "at", "vector_margin",
                                              "vector_margin_at")}
    slim["cases"] = res.get("cases", [])
    for key, value in _jsonable(slim).items():
        trial.set_user_attr(key, value)
    cons = res.get("constraints")
    if cons is None and res["status"] in ("ok", "pruned"):
        cons = [1.0] * len(_CONSTRAINT_NAMES)
    if cons is not None:
        trial.set_user_attr("constraints", [float(c) for c in cons])
        for name, c in zip(_CONSTRAINT_NAMES, cons):  # c <= 0: satisfied (the samplers read these)
            trial.set_constraint(name, float(c))
    values = res.get("objectives")
    if res["status"] == "ok" and values is not None and all(math.isfinite(v) for v in values):
        study.tell(trial, values=list(values))
    elif res["status"] in ("ok", "pruned"):
        study.tell(trial, state=TrialState.PRUNED)
    else:
        study.tell(trial, state=TrialState.FAIL)


def _row(spec, t):
    u = t.user_attrs
    row = {"trial": t.number, "state": t.state.name.lower(), "status": u.get("status")}
    row.update({f"param.{k}": v for k, v in sorted(t.params.items())})
    objs = u.get("objectives") or [None] * len(spec.objectives)
    for (m, how), v in zip(spec.objectives, objs):
        row[f"{how}_{m}"] = v
    cons = u.get("constraints") or [None] * len(_CONSTRAINT_NAMES)
    for name, v in zip(_CONSTRAINT_NAMES, cons):
        row[f"constraint.{name}"] = v
    lin = u.get("linear") or {}
    row["spectral_abscissa"] = lin.get("spectral_abscissa")
    vm = lin.get("vector_margin")
    row["min_vector_margin"] = min(v for v in vm if v is not None) if vm and any(v is not None for v in vm) else None
    row["feasible"] = bool(t.state.name == "COMPLETE" and cons and all(c is not None and c <= 0 for c in cons))
    row["violations"] = "; ".join(u.get("violations") or [])
    row["error"] = u.get("error")
    row["elapsed_s"] = u.get("elapsed_s")
    return row


def _results(spec, study, baseline, out, total):
    import pandas as pd

    from .design import write_design

    trials = [t for t in study.get_trials(deepcopy=False) if t.state.is_finished()]
    table = pd.DataFrame([_row(spec, t) for t in trials])
    table.to_csv(out / "trials.csv", index=False)
    obj_cols = [f"{how}_{m}" for m, how in spec.objectives]
    feasible = table[table["feasible"]] if len(table) else table
    base_obj = baseline.get("objectives") or [None] * len(spec.objectives)
    chosen = None
    front = feasible.iloc[0:0]
    if len(feasible):
        vals = feasible[obj_cols].to_numpy(dtype=float)
        idx = pareto_front(vals)
        front = feasible.iloc[idx].copy()
        # balanced score: the objectives relative to the baseline's (or to the front's range)
        fv = front[obj_cols].to_numpy(dtype=float)
        scale = np.array([b if b is not None and math.isfinite(b) and b > 0 else np.nan for b in base_obj])
        span = np.where(np.isfinite(scale), scale, np.maximum(np.ptp(fv, axis=0), 1e-12))
        front["balanced_score"] = (fv / span).sum(axis=1)
        choose = spec.search["choose"]
        if choose == "balanced":
            order = np.lexsort((front["trial"].to_numpy(), front["balanced_score"].to_numpy()))
        else:
            col = obj_cols[[m for m, _ in spec.objectives].index(choose)]
            order = np.lexsort((front["trial"].to_numpy(), front["balanced_score"].to_numpy(), front[col].to_numpy()))
        front = front.iloc[order]
        best = int(front["trial"].iloc[0])
        t = next(x for x in trials if x.number == best)
        params = spec.controller_params(t.params)
        chosen = {"trial": best, "params": _jsonable(params), "searched": dict(t.params),
                  "objectives": t.user_attrs.get("objectives"), "constraints": t.user_attrs.get("constraints"),
                  "linear": t.user_attrs.get("linear"), "cases": t.user_attrs.get("cases"),
                  "balanced_score": float(front["balanced_score"].iloc[0]), "rule": choose}
        arm = dict(spec.source.get("arm", {})) or {"case": spec.scenarios.arm_source}
        if "file" in arm and not Path(arm["file"]).is_absolute():  # the design file lives elsewhere than the spec
            base = Path(spec.path).parent if spec.path else Path.cwd()
            arm["file"] = str((base / arm["file"]).resolve())
        write_design(out / "design.toml", arm, spec.controller["name"], params,
                     comment=f"flexarm tune: trial {best} of {out} (rule '{choose}' on the Pareto front of "
                             f"{len(front)} feasible non-dominated trials)\nobjectives: " + ", ".join(
                                 f"{how} {m} = {v:.6g}" for (m, how), v in zip(spec.objectives, chosen["objectives"])))
    front.to_csv(out / "pareto.csv", index=False)
    counts = table["state"].value_counts().to_dict() if len(table) else {}
    summary = {
        "spec": spec.source, "controller": spec.controller, "baseline_controller": spec.baseline,
        "objectives": [list(o) for o in spec.objectives], "objective_columns": obj_cols,
        "constraints": spec.constraints, "constraint_names": list(_CONSTRAINT_NAMES), "search": spec.search,
        "parameters": {p.name: p.to_dict() for p in spec.parameters}, "trials_requested": total,
        "counts": {"finished": int(len(table)), "feasible": int(len(feasible)), "pareto": int(len(front)),
                   **{k: int(v) for k, v in counts.items()}},
        "baseline": baseline, "chosen": chosen,
        "pareto": front.to_dict(orient="records"),
        "scenarios": [c.params for c in spec.scenarios.iter_cases()],
        "arm_source": spec.scenarios.arm_source, "out": str(out), "spec_path": spec.path,
    }
    return summary, table, front
