"""[experiments] Robustness studies, the shared run helpers: one run (:class:`ExtRun`, :func:`run_case`), the pool, the numbers.

:class:`ExtRun` is one closed-loop run as plain data (it travels to a worker); :func:`run_case` simulates it
(``flexarm.simulate`` with the run's plant, sensors and actuators, a run cut where a tip deflection exceeds
``deflection_limit`` link lengths) and returns a small dict of numbers; :func:`_execute` runs chunks of runs in
joblib's loky pool.  The numbers every study uses: :func:`worst` (worst joint), :func:`settle_time_of`,
:func:`settle_fraction`, the study table row :func:`_study_row`, the ranking :func:`_ranked` and the "ADRC loses to
PD" test :func:`_loses` (by more than :data:`WORSE_TOLERANCE`).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import warnings
from dataclasses import dataclass

import numpy as np

from ...control.trajectories import Maneuver
from ...model.arm import FlexibleArm
from ...simulation.actuation import Actuators
from ...simulation.loop import SimulationDiverged, simulate
from ...simulation.sensing import Sensors
from .config import CONTROLLER_LABELS as LBL
from .extended_settings import ADRC, STUDY_METRICS, ExtendedSettings, _fmt
from .measures import METRIC_KEYS
from .runner import deflection_runaway, truncate_result

__all__ = ["ExtRun", "run_case", "build_plant", "trajectory", "worst", "settle_time_of", "settle_fraction",
           "WORSE_TOLERANCE"]


# ------------------------------------------------------------------------------------------ one run
@dataclass(frozen=True)
class ExtRun:
    """One closed-loop run of a robustness study (plain data: it travels to a worker)."""

    controller: str
    eso_input: str = "applied"
    angle_noise: float = 0.0
    deflection_noise: float = 0.0
    encoder_counts: int | None = None
    delay: int = 0
    noise_seed: int = 0
    torque_limit: tuple | None = None
    plant_modes: int | None = None
    ei_scale: float = 1.0
    rho_scale: float = 1.0
    payload: float = 0.0
    draw: int | None = None
    substeps: int = 1          # RK4 steps per control period (dt = settings.dt / substeps)
    control_every: int = 1     # control period in steps of settings.dt (the RK4 step stays settings.dt / substeps)
    on: str = "study"          # "study" (the studies' arm) or "liu2018"
    keep_series: bool = False
    modal: bool = True

    @property
    def key(self) -> tuple:
        d = dataclasses.asdict(self)
        d.pop("keep_series")
        d.pop("modal")
        return tuple((k, tuple(v) if isinstance(v, list) else v) for k, v in d.items())

    @property
    def run_id(self) -> str:
        parts = ([] if self.on == "study" else [self.on]) + [self.controller]
        if self.eso_input != "applied":
            parts.append(f"eso-{self.eso_input}")
        if self.draw is not None:
            parts.append(f"mc{self.draw:04d}")
        else:
            if self.angle_noise or self.deflection_noise:
                parts.append(f"noise{self.angle_noise:.4g}")
            if self.encoder_counts:
                parts.append(f"enc{self.encoder_counts}")
            if self.delay:
                parts.append(f"delay{self.delay}")
            if self.control_every != 1:
                parts.append(f"ctrl-every{self.control_every}")
            if self.torque_limit is not None:
                parts.append("tau" + ",".join(f"{v:.4g}" for v in self.torque_limit))
            if self.plant_modes is not None:
                parts.append(f"modes{self.plant_modes}")
            if self.ei_scale != 1.0 or self.rho_scale != 1.0:
                parts.append(f"ei{self.ei_scale:.4g}_rho{self.rho_scale:.4g}")
            if self.payload:
                parts.append(f"dM{self.payload:.4g}")
            if self.substeps != 1:
                parts.append(f"dt-over-{self.substeps}")
        return "_".join(parts)

    def sensors(self) -> Sensors | None:
        if not (self.angle_noise or self.deflection_noise or self.encoder_counts or self.delay):
            return None
        return Sensors(encoder_counts=self.encoder_counts, angle_noise=self.angle_noise,
                       deflection_noise=self.deflection_noise, delay=self.delay, seed=self.noise_seed)

    def actuators(self) -> Actuators | None:
        return None if self.torque_limit is None else Actuators(torque_limit=tuple(self.torque_limit))

    def describe(self) -> dict:
        """The run's parameters (enough to redo it with flexarm.simulate)."""
        s, a = self.sensors(), self.actuators()
        return {"id": self.run_id, "controller": self.controller, "eso_input": self.eso_input, "on": self.on,
                "sensors": None if s is None else s.to_dict(),
                "actuators": None if a is None else {"torque_limit": list(a.torque_limit)},
                "plant": {"modes": self.plant_modes, "ei_scale": self.ei_scale, "rho_scale": self.rho_scale,
                          "payload": self.payload}, "draw": self.draw, "substeps": self.substeps,
                "control_every": self.control_every}


def build_plant(arm: FlexibleArm, ei_scale=1.0, rho_scale=1.0, payload=0.0, modes=None) -> FlexibleArm:
    """The plant: every link's EI x ``ei_scale``, rho x ``rho_scale``, tip mass + ``payload`` kg, ``modes``
    assumed modes per link (None: the arm's).  Returns ``arm`` itself when nothing changes."""
    if ei_scale == 1.0 and rho_scale == 1.0 and payload == 0.0 and modes is None:
        return arm
    links = [dataclasses.replace(k, rigidity=k.rigidity * ei_scale, density=k.density * rho_scale,
                                 tip_mass=k.tip_mass + payload) for k in arm.links]
    return arm.replace(links=links, **({} if modes is None else {"modes": int(modes)}))


def trajectory(settings: ExtendedSettings, n: int = 2) -> Maneuver:
    return Maneuver(final=settings.final, speed=(float(settings.speed),) * n)


def _decimated(res, points):
    n = int(res.n_samples)
    step = max(1, n // max(1, points))
    # every sample of the first 200 (log-time plots of a fast growth), then every step-th, and the last one
    idx = np.unique(np.concatenate([np.arange(min(n, 200)), np.arange(0, n, step), [n - 1]]))
    eso = np.asarray(res.eso)
    return {
        "t": res.t[idx], "theta": res.theta[idx], "theta_d": res.theta_d[idx], "tau_applied": res.tau_applied[idx],
        "tau_commanded": (res.tau_s + res.tau_f)[idx], "q": res.q[idx], "tip_deflection": res.tip_deflection[idx],
        "disturbance_estimate": eso[idx, :, -1] if eso.ndim == 3 and eso.shape[2] else np.zeros((idx.size, 0)),
        "mode_labels": list(res.mode_labels),
    }


def run_case(run: ExtRun, arm: FlexibleArm, controller, settings: ExtendedSettings) -> dict:
    """Simulate one run; a dict of numbers (and a decimated series if ``run.keep_series``)."""
    n = arm.n_joints
    traj = trajectory(settings, n)
    plant = build_plant(arm, run.ei_scale, run.rho_scale, run.payload, run.plant_modes)
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="All-NaN slice encountered", category=RuntimeWarning)
            res = simulate(arm, controller, traj, duration=settings.duration, dt=settings.dt / run.substeps,
                           control_every=run.substeps * run.control_every, plant=plant, sensors=run.sensors(),
                           actuators=run.actuators())
        status, t_div, message, kind = "ok", None, None, None
    except SimulationDiverged as exc:
        res, status, t_div, message, kind = exc.partial, "diverged", float(exc.time), str(exc), "simulate"
    runaway = deflection_runaway(res, plant, settings.deflection_limit)
    if runaway is not None:
        k, link, value = runaway
        status, t_div, kind = "diverged", float(res.t[k]), "deflection"
        message = (f"tip deflection of link {link + 1} reached {value:.3g} m at t = {t_div:.6g} s, beyond "
                   f"{settings.deflection_limit:g} x its length: run cut there")
        res = truncate_result(res, k + 1)
    if status == "ok":
        metrics = [{k: float(m[k]) for k in ("joint", *METRIC_KEYS)} for m in res.metrics(band=settings.band)]
    else:
        metrics = [{"joint": j + 1, **{k: math.nan for k in METRIC_KEYS}} for j in range(n)]
    out = {**run.describe(), "status": status, "diverged_at": t_div, "divergence_kind": kind,
           "message": message, "metrics": metrics, "n_samples": int(res.n_samples)}
    if run.modal:
        q = np.asarray(res.q)
        kq = np.diag(plant.stiffness_matrix())[n:]
        peak = np.max(np.abs(q), axis=0) if q.size else np.zeros(q.shape[1])
        energy = 0.5 * kq * peak ** 2
        eso = np.asarray(res.eso)
        lim = run.torque_limit
        sat = ([float(np.mean(np.abs(res.tau_applied[:, j]) >= 0.999 * lim[j])) for j in range(n)]
               if lim is not None else [0.0] * n)
        out["modal"] = {"labels": list(res.mode_labels), "peak": peak.tolist(), "peak_energy": energy.tolist(),
                        "design_modes": list(arm.modes), "plant_modes": list(plant.modes),
                        "frequencies": [f.tolist() for f in plant.mode_frequencies()],
                        "partial": status != "ok"}
        out["saturation_fraction"] = sat
        out["peak_disturbance_estimate"] = (np.max(np.abs(eso[:, :, -1]), axis=0).tolist()
                                            if eso.ndim == 3 and eso.shape[2] else [math.nan] * n)
    out["series"] = _decimated(res, settings.series_points) if run.keep_series else None
    out["wall_time_s"] = time.perf_counter() - t0
    return out


def _run_chunk(runs, arms, controllers, settings):
    """Worker task: a list of runs; ``controllers[(on, name, eso_input)]``, ``arms[on]``."""
    return [run_case(r, arms[r.on], controllers[(r.on, r.controller, r.eso_input)], settings) for r in runs]


def _execute(chunks, arms, controllers, settings, workers, progress, desc):
    """Run chunks of runs (loky pool when ``workers > 1``); ``{run.key: outcome}``."""
    from tqdm.auto import tqdm

    total = sum(len(c) for c in chunks)
    if workers <= 1 or len(chunks) <= 1:
        gen = (_run_chunk(c, arms, controllers, settings) for c in chunks)
    else:
        from joblib import Parallel, delayed

        gen = Parallel(n_jobs=workers, backend="loky", return_as="generator_unordered", batch_size=1)(
            delayed(_run_chunk)(c, arms, controllers, settings) for c in chunks)
    out = {}
    n_div = 0
    bar = tqdm(total=total, desc=desc, unit="run", file=sys.stderr, disable=not progress, dynamic_ncols=True)
    by_id = {r.run_id: r for c in chunks for r in c}
    for results in gen:
        for o in results:
            out[by_id[o["id"]].key] = o
            n_div += o["status"] == "diverged"
        bar.update(len(results))
        bar.set_postfix_str(f"{results[-1]['id']}: {results[-1]['status']}; {n_div} diverged", refresh=False)
    bar.close()
    return out


# ------------------------------------------------------------------------------------------ numbers
def worst(outcome: dict, key: str) -> float:
    """Worst joint (link) value of ``key``; NaN if diverged; ``inf`` for a settling time not reached."""
    if outcome["status"] != "ok":
        return math.nan
    vals = [m[key] for m in outcome["metrics"]]
    if key == "settling_time":
        return math.inf if any(not math.isfinite(v) for v in vals) else max(vals)
    return max(vals)


def settle_time_of(outcome: dict) -> float:
    """Time after which every joint stays in the band; ``inf`` if not within the record or diverged."""
    v = worst(outcome, "settling_time")
    return math.inf if not math.isfinite(v) else v


def settle_fraction(outcomes, t: float) -> float:
    """Fraction of ``outcomes`` (diverged and unsettled ones included in the count) settled by time ``t``."""
    outcomes = list(outcomes)
    return sum(settle_time_of(o) <= t for o in outcomes) / len(outcomes) if outcomes else math.nan


def _ranked(values: dict, lower_better=True):
    """Controllers sorted best first; NaN (diverged) last."""
    def k(c):
        v = values[c]
        return (math.isnan(v), v if lower_better else -v)
    return sorted(values, key=k)


def _status_text(o):
    return "ok" if o["status"] == "ok" else f"diverged at t = {o['diverged_at']:.3g} s"


def _study_row(o, **extra):
    row = {**extra, "controller": o["controller"], "run_id": o["id"], "status": o["status"],
           "diverged_at": o["diverged_at"]}
    for k in STUDY_METRICS + ("peak_deflection",):
        row[k] = [m[k] for m in o["metrics"]]
        row[f"{k}_worst"] = worst(o, k)
    return row


#: "worse than PD" means worse by more than this fraction (differences below it are numerical noise)
WORSE_TOLERANCE = 0.02


def _loses(rows_by_ctrl: dict, key: str) -> list[str]:
    """'ADRC-PD (x) vs PD (y)' where an ADRC controller is worse than PD on ``key`` by more than
    :data:`WORSE_TOLERANCE` (diverged = worse; not settled = worse than settled)."""
    if "pd" not in rows_by_ctrl:
        return []
    pdv = rows_by_ctrl["pd"][f"{key}_worst"]
    out = []
    for c in ADRC:
        if c not in rows_by_ctrl:
            continue
        v = rows_by_ctrl[c][f"{key}_worst"]
        worse = (math.isnan(v) and not math.isnan(pdv)) or (
            not math.isnan(v) and not math.isnan(pdv) and (v > pdv * (1 + WORSE_TOLERANCE) if math.isfinite(pdv)
                                                            else False))
        if worse:
            out.append(f"{LBL[c]} {_fmt(v)} vs PD {_fmt(pdv)}")
    return out


def _chunks(runs, size):
    runs = list(runs)
    return [runs[i:i + size] for i in range(0, len(runs), size)]


def _unique(runs: dict) -> dict:
    """``{key: ExtRun}``, the series kept if any entry of the key wants it."""
    out = {}
    for r in runs.values():
        old = out.get(r.key)
        if old is None:
            out[r.key] = r
        elif (r.keep_series and not old.keep_series) or (r.modal and not old.modal):
            out[r.key] = dataclasses.replace(old, keep_series=old.keep_series or r.keep_series,
                                             modal=old.modal or r.modal)
    return out
