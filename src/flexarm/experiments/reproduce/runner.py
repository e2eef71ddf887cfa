"""[experiments] Closed-loop runs of the reproduction, in parallel (joblib, loky processes).

A run is one controller on one maneuver speed and payload increase
(:class:`RunSpec`).  Every run is simulated at full rate (``save_every=1``,
0.5 ms) so that its metrics are computed on the full series; a run that keeps
its series (figure runs) returns it, the others (sweep runs) return only their
numbers, which keeps the memory of a run small.  A run that diverges is
recorded with its time and message; its metrics are NaN and, if it keeps its
series, the partial result up to the divergence is kept for plotting.
"""

from __future__ import annotations

import math
import sys
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ...simulation.loop import SimulationDiverged, simulate
from ...control.trajectories import Maneuver
from ..common import cpu_seconds
from ..memo import payload_plant
from .measures import nan_measures, run_measures

__all__ = ["RunSpec", "RunOutcome", "execute", "run_all", "warm_up", "prewarm", "start_workers", "simulator_cache_is_warm",
           "format_number", "cpu_seconds"]


def format_number(v: float) -> str:
    """Compact, file-name safe text of a number (2 -> "2", 24.75 -> "24.75", 1.1772 -> "1.177")."""
    return f"{float(v):.4g}"


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run: ``controller`` on the maneuver of speed ``speed`` (rad/s), plant payload ``+payload`` kg."""

    controller: str
    speed: float
    payload: float
    keep_series: bool = False

    @property
    def key(self) -> tuple:
        return (self.controller, round(float(self.speed), 10), round(float(self.payload), 10))

    @property
    def run_id(self) -> str:
        return f"{self.controller}_w{format_number(self.speed)}_dM{format_number(self.payload)}"


@dataclass
class RunOutcome:
    """What a run produced.  ``status`` is ``"ok"`` or ``"diverged"``."""

    spec: RunSpec
    status: str
    diverged_at: float | None
    message: str | None
    metrics: list
    extras: dict
    wall_time: float
    n_samples: int
    result: object = field(default=None, repr=False)
    #: "simulate" (SimulationDiverged), "deflection" (tip deflection beyond the limit) or None
    divergence_kind: str | None = None
    #: NetCDF file of the series, relative to the output directory (series runs only)
    file: str | None = None
    #: CPU time (user + system) of the process that ran it, during the run (s)
    cpu_time: float = 0.0

    @property
    def diverged(self) -> bool:
        return self.status == "diverged"


def _trajectory(settings, speed, n):
    return Maneuver(final=settings.final, speed=(float(speed),) * n)


def execute(spec: RunSpec, arm, controller, settings, out_dir=None) -> RunOutcome:
    """Simulate one run (in a worker process or here); a series run is saved to ``out_dir/runs/<run_id>.nc``."""
    n = arm.n_joints
    traj = _trajectory(settings, spec.speed, n)
    plant = payload_plant(arm, spec.payload)  # memoised in the worker: the plant's modes are found once per payload
    t0, c0 = time.perf_counter(), cpu_seconds()
    try:
        with warnings.catch_warnings():
            # flexarm.simulate's divergence message takes nanmax of an all-NaN state; the message says it already
            warnings.filterwarnings("ignore", message="All-NaN slice encountered", category=RuntimeWarning)
            res = simulate(arm, controller, traj, duration=settings.duration, dt=settings.dt, plant=plant,
                           save_every=1)
        status, t_div, message = "ok", None, None
    except SimulationDiverged as exc:
        res, status, t_div, message = exc.partial, "diverged", float(exc.time), str(exc)
    kind = "simulate" if status == "diverged" else None
    runaway = deflection_runaway(res, arm, settings.deflection_limit)
    if runaway is not None:
        k, link, value = runaway
        later = f" (flexarm.simulate later stopped: {message})" if message else ""
        status, t_div, kind = "diverged", float(res.t[k]), "deflection"
        message = (f"tip deflection of link {link + 1} reached {value:.3g} m at t = {t_div:.6g} s, beyond "
                   f"{settings.deflection_limit:g} x its length {arm.links[link].length:g} m: the small-deflection "
                   f"model no longer describes the arm; run cut there{later}")
        res = truncate_result(res, k + 1)
    if status == "ok":
        metrics, extras = run_measures(res, settings.band, settings.vibration_fraction)
    else:
        metrics, extras = nan_measures(n)
    file = None
    if spec.keep_series and out_dir is not None:
        import os

        file = f"runs/{spec.run_id}.nc"
        res.save(os.path.join(out_dir, file))
    return RunOutcome(spec=spec, status=status, diverged_at=t_div, message=message, metrics=metrics, extras=extras,
                      wall_time=time.perf_counter() - t0, n_samples=int(res.n_samples),
                      result=res if spec.keep_series else None, divergence_kind=kind, file=file,
                      cpu_time=cpu_seconds() - c0)


def deflection_runaway(result, arm, limit):
    """``(sample, link, value)`` of the first sample whose tip deflection exceeds ``limit`` x the link length, or None."""
    if limit is None:
        return None
    lengths = np.array([link.length for link in arm.links])
    over = np.abs(result.tip_deflection) > limit * lengths[None, :]
    rows = np.flatnonzero(np.any(over, axis=1))
    if rows.size == 0:
        return None
    k = int(rows[0])
    link = int(np.argmax(np.abs(result.tip_deflection[k]) / lengths))
    return k, link, float(result.tip_deflection[k, link])


def truncate_result(result, rows: int):
    """The first ``rows`` samples of a SimulationResult, as a new SimulationResult."""
    from ...simulation.results import SimulationResult

    sl = slice(0, max(1, int(rows)))
    r = result
    return SimulationResult(
        t=r.t[sl], theta=r.theta[sl], dtheta=r.dtheta[sl], q=r.q[sl], dq=r.dq[sl], theta_d=r.theta_d[sl],
        theta_d_hat=r.theta_d_hat[sl], dtheta_d_hat=r.dtheta_d_hat[sl], ddtheta_d_hat=r.ddtheta_d_hat[sl],
        eso=r.eso[sl], tau_s=r.tau_s[sl], tau_f=r.tau_f[sl], tip_deflection=r.tip_deflection[sl],
        end_effector=r.end_effector[sl], controller=r.controller, trajectory=r.trajectory, dt=r.dt,
        control_period=r.control_period, mode_labels=r.mode_labels, attrs=r.attrs,
    )


def warm_up(arm, controller, settings) -> float:
    """Compile (or load from numba's cache) the simulator in this process before workers start; returns seconds.

    ``controller``: one controller or several (each distinct composition has its own compiled loop).
    """
    t0 = time.perf_counter()
    traj = _trajectory(settings, settings.slow_speed, arm.n_joints)
    for ctrl in _as_list(controller):
        try:
            simulate(arm, ctrl, traj, duration=4 * settings.dt, dt=settings.dt)
        except SimulationDiverged:
            pass
    return time.perf_counter() - t0


def _as_list(controller):
    return list(controller) if isinstance(controller, (list, tuple)) else [controller]


def simulator_cache_is_warm(arm=None, controllers=None) -> bool:
    """Whether numba's on-disk cache holds the simulator of every controller (:func:`flexarm.simulation.compilation.simulator_cache_is_warm`)."""
    from ...simulation.compilation import simulator_cache_is_warm as warm

    return warm(arm, controllers)


def prewarm(arm, controller, settings) -> float:
    """Worker start-up: load (or compile) the simulator and import matplotlib; returns seconds."""
    t = warm_up(arm, controller, settings)
    t0 = time.perf_counter()
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot  # noqa: F401

    return t + time.perf_counter() - t0


def start_workers(arm, controller, settings, workers: int, count: int | None = None):
    """Start the loky pool of ``workers`` processes and send ``count`` (default ``workers``) warm-up tasks,
    without waiting: returns a generator of their times."""
    from joblib import Parallel, delayed

    count = workers if count is None else count
    return Parallel(n_jobs=workers, backend="loky", return_as="generator_unordered", batch_size=1)(
        delayed(prewarm)(arm, controller, settings) for _ in range(count))


def _progress(iterable, total, desc, progress):
    from tqdm.auto import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="run", file=sys.stderr, disable=not progress,
                dynamic_ncols=True, leave=True)


def run_all(specs, arm, controllers, settings, workers: int = 1, progress: bool = True, out_dir=None,
            desc: str = "simulations") -> dict:
    """Run every spec; ``{spec.key: RunOutcome}``.  ``workers > 1`` uses joblib's loky process pool.
    Series runs are saved under ``out_dir`` (if given) by the process that ran them.  The progress bar
    (stderr) names the last run that finished and its status."""
    out_dir = None if out_dir is None else str(out_dir)
    specs = list(specs)
    out = {}
    if workers <= 1 or len(specs) <= 1:
        gen = (execute(spec, arm, controllers[spec.controller], settings, out_dir) for spec in specs)
    else:
        from joblib import Parallel, delayed

        parallel = Parallel(n_jobs=workers, backend="loky", return_as="generator_unordered", batch_size=1)
        gen = parallel(delayed(execute)(spec, arm, controllers[spec.controller], settings, out_dir) for spec in specs)
    bar = _progress(gen, len(specs), desc, progress)
    n_div = 0
    for outcome in bar:
        out[outcome.spec.key] = outcome
        n_div += outcome.diverged
        status = "ok" if not outcome.diverged else f"diverged at {outcome.diverged_at:.3g} s"
        bar.set_postfix_str(f"{outcome.spec.run_id}: {status}; {n_div} diverged", refresh=False)
    return out


def nan_to_none(value):
    """JSON-safe: NaN/inf -> None, recursively through lists and dicts."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: nan_to_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [nan_to_none(v) for v in value]
    return value


def write_csv(path, rows: list, columns=None):
    """Write ``rows`` (dicts) to ``path`` as CSV: ``None``/NaN as empty cells, infinities as ``inf``/``-inf``,
    lists and dicts as JSON."""
    import csv
    import json
    import math

    columns = columns or (list(rows[0]) if rows else [])
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            out = {}
            for k in columns:
                v = r.get(k)
                if isinstance(v, float) and not math.isfinite(v):
                    v = ("inf" if v > 0 else "-inf") if math.isinf(v) else ""
                elif isinstance(v, (list, tuple, dict)):
                    v = json.dumps(nan_to_none(v))
                out[k] = "" if v is None else v
            w.writerow(out)
