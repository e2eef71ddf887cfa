"""[experiments] Robustness studies of the three controllers (``flexarm reproduce --extended``, issue 6): the data.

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
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
import warnings
from dataclasses import dataclass
from math import pi
from pathlib import Path

import numpy as np

from ...simulation.actuation import Actuators
from ...model.arm import FlexibleArm, Link
from ...control.composite import from_paper
from ...simulation.sensing import Sensors
from ...simulation.loop import SimulationDiverged, simulate
from ...control.trajectories import Maneuver
from .config import CONTROLLER_LABELS as LBL
from .config import CONTROLLERS, check_duration_dt
from .measures import METRIC_KEYS
from .runner import deflection_runaway, truncate_result, write_csv


__all__ = ["ExtendedSettings", "default_extended_settings", "fallback_arm", "resolve_extended_case", "ExtRun",
           "run_case", "run_extended", "build_plant", "mc_draws", "settle_time_of", "settle_fraction",
           "PREFERRED_CASE", "FALLBACK_NAME", "EXTENDED_FIGURES", "ADRC", "STUDIES", "number_text"]

#: The built-in case the studies use when flexarm has it (a well-separated two-link arm).
PREFERRED_CASE = "geared_two_link"
#: Name of the arm of :func:`fallback_arm` (also accepted as ``case``).
FALLBACK_NAME = "stiff-geared-test-arm"
#: The controllers with an extended state observer.
ADRC = ("adrc-pd", "adrc-npd")
#: The studies, in the order of the report (keys of ``summary["studies"]``)
STUDIES = ("sensors", "torque", "modes", "montecarlo")
#: figure file -> title
EXTENDED_FIGURES = {
    "ext_sensors": "Robustness 1: sensor noise, encoder quantisation, measurement delay and control period",
    "ext_torque": "Robustness 2: torque limits and ESO wind-up",
    "ext_modes": "Robustness 3: unmodelled modes (spillover)",
    "ext_montecarlo": "Robustness 4: Monte Carlo over EI, rho and payload",
}
#: metrics of the study tables and figures (worst joint / link)
STUDY_METRICS = ("overshoot", "settling_time", "rms_error", "residual_vibration", "peak_torque")
METRIC_LABELS = {"overshoot": "overshoot [%]", "settling_time": "settling time [s]", "rms_error": "RMS error [rad]",
                 "residual_vibration": "residual vibration [m]", "peak_torque": "peak torque [N m]",
                 "peak_deflection": "peak tip deflection [m]"}


def number_text(v, digits=3) -> str:
    """``digits`` significant digits; "—" for None / NaN, "not settled" for an infinite settling time."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    if isinstance(v, float) and math.isinf(v):
        return "not settled"
    return f"{v:.{digits}g}"


_fmt = number_text


#: The paper's payload increase over its heaviest tip mass (24.75 kg / 10 kg).
PAPER_PAYLOAD_RATIO = 24.75 / 10.0


def default_payload_range(arm) -> tuple[float, float]:
    """``(0, 2.475 x the heaviest tip mass)``: the paper's 24.75 kg on liu2018-sized arms."""
    return (0.0, round(PAPER_PAYLOAD_RATIO * max(k.tip_mass for k in arm.links), 10))


def fallback_arm(modes: int = 1) -> FlexibleArm:
    """The stiff geared two-link test arm (the one flexarm's own tests use; ``tests/conftest.py``).

    Links (1.0 m, 2.0 kg/m, EI 2e4 N m^2, tip mass 1.0 kg) and (0.8 m, 1.5 kg/m, EI 1e4 N m^2, 0.5 kg), hub
    (reflected motor) inertias 1.0 and 0.5 kg m^2, no structural damping.  One assumed mode per link: the
    clamped-mass modes are at 202 / 273 rad/s, the locked-joint frequencies at about 84 / 438 rad/s, far above
    the slow-loop (6.2 rad/s) and ESO (20 rad/s) bandwidths.  With two modes per link the paper's fast LQR
    (Q, R of section 4.1) destabilises the second modes (~2000 rad/s) of the nominal loop, so the design model
    keeps one mode per link and the second and third modes appear only in the plant of the modes study (the
    report computes both facts).
    """
    return FlexibleArm(
        links=[Link(length=1.0, density=2.0, rigidity=2e4, tip_mass=1.0),
               Link(length=0.8, density=1.5, rigidity=1e4, tip_mass=0.5)],
        modes=modes, hub_inertia=[1.0, 0.5],
    )


def resolve_extended_case(case=None) -> tuple[FlexibleArm, str, str]:
    """``(arm, name, origin)`` of the studies' arm.

    ``case=None``: :data:`PREFERRED_CASE` if it is in ``flexarm.cases.CASES``, else :func:`fallback_arm`.
    A built-in case name, :data:`FALLBACK_NAME`, an ``ARM.toml`` path or a FlexibleArm otherwise.
    """
    from ...model.cases import CASES
    from ..common import resolve_case

    if case is None:
        if PREFERRED_CASE in CASES:
            arm, name = resolve_case(PREFERRED_CASE)
            return arm, name, f"built-in case '{PREFERRED_CASE}' (default)"
        return fallback_arm(), FALLBACK_NAME, (f"fallback arm of flexarm.experiments.reproduce.extended.fallback_arm() (the "
                                               f"built-in case '{PREFERRED_CASE}' is not in this flexarm)")
    if isinstance(case, str) and case == FALLBACK_NAME:
        return fallback_arm(), FALLBACK_NAME, "flexarm.experiments.reproduce.extended.fallback_arm()"
    arm, name = resolve_case(case)
    return arm, name, f"case '{name}' (--extended-case)"


# ------------------------------------------------------------------------------------------ settings
def _tuple(values, cast=float):
    return tuple(cast(v) for v in values)


@dataclass(frozen=True)
class ExtendedSettings:
    """The robustness experiment set (every field is stated in the report).

    Attributes
    ----------
    quick : bool
        Coarse grids and fewer Monte Carlo draws (for tests).
    case : str or None
        The arm (:func:`resolve_extended_case`); None: the default.
    duration, dt : float
        Simulated time per run and RK4 step (s); dt is also the control period of every run but the
        ``control_periods`` rows.
    final : tuple of float
        Target angles a (rad), the maneuver of section 4.1 at ``speed`` rad/s on both joints.
    band : float
        Settling band, fraction of the amplitude.
    deflection_limit : float or None
        A run also counts as diverged when a tip deflection exceeds this multiple of the link length.
    noise_levels : tuple of float
        Standard deviations of the angle noise (rad); 0 is the ideal-sensor reference.
    deflection_noise_ratio : float
        Deflection-noise std (m) per angle-noise std (rad).
    encoder_counts : tuple of int
        Encoder resolutions of the quantisation rows (counts per revolution, no noise).
    delays : tuple of int
        Measurement delays (control samples, of ``dt`` each: these runs use the nominal control period).
    control_periods : tuple of int
        Control periods in RK4 steps of ``dt`` (``control_every`` of flexarm.simulate: the controller, its ESO
        discretised exactly at ``k * dt`` and its TDs run every k steps, the torque held in between; ideal
        sensors); 1 (the nominal run) is always included.
    noise_seed : int
        Seed of the sensor noise (the same sequence, scaled, at every level).
    torque_fractions : tuple of float
        Torque limits as fractions of each controller's unlimited peak torque, per joint (the unlimited run
        is always included).
    extra_modes : tuple of int
        Plant modes per link beyond the design model's (the design's own count is always included).
    fine_substeps : int
        The plants with extra modes are also simulated with this many RK4 steps per control period (same
        control period), to tell physics from integration error of the fast unmodelled modes.
    draws : int
        Monte Carlo draws (the same for the three controllers).
    seed : int
        Seed of the Monte Carlo draws.
    ei_range, rho_range : tuple of 2 floats
        Uniform bounds of the EI and rho scale factors (every link scaled alike).
    payload_range : tuple of 2 floats or None
        Uniform bounds of the payload increase (kg, added to every tip mass); None: 0 to the paper's payload
        increase relative to its heaviest tip mass (24.75 kg / 10 kg = 2.475) times the heaviest tip mass of
        the design arm (24.75 kg on liu2018 and geared_two_link).
    settle_time : float
        Time at which the Monte Carlo settle fraction is stated (s).
    liu2018_record : bool
        Also run one row of each study on liu2018.
    mc_chunk : int
        Monte Carlo runs per worker task.
    series_points : int
        Samples kept of the few runs drawn as time series.
    figure_dpi : int
        Resolution of the PNG figures.
    """

    quick: bool = False
    case: str | None = None
    duration: float = 6.0
    dt: float = 5e-4
    final: tuple = (pi / 3, pi / 4)
    speed: float = 2.0
    band: float = 0.02
    deflection_limit: float | None = 1.0
    noise_levels: tuple = (0.0, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2)
    deflection_noise_ratio: float = 0.01
    encoder_counts: tuple = (4096, 1024)
    delays: tuple = (0, 1, 2, 3, 4, 6, 8)
    control_periods: tuple = (1, 2, 4, 10)
    noise_seed: int = 1
    torque_fractions: tuple = (0.5, 0.25, 0.1)
    extra_modes: tuple = (1, 2)
    fine_substeps: int = 5
    draws: int = 500
    seed: int = 2018
    ei_range: tuple = (0.8, 1.2)
    rho_range: tuple = (0.9, 1.1)
    payload_range: tuple | None = None
    settle_time: float = 3.0
    liu2018_record: bool = True
    mc_chunk: int = 20
    series_points: int = 1500
    figure_dpi: int = 120

    def __post_init__(self):
        from ..._validation import (angles, boolean, describe, in_interval, integer_in, per_entry, physical,
                                    ranged)

        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731

        def ints(name, low, high, add=()):
            values = per_entry(name, getattr(self, name), lambda nm, v: integer_in(nm, v, low, high), scalar=False)
            return set(values) | set(add)

        def fraction(name, value):  # (0, 1)
            v = in_interval(name, value, 0.0, 1.0)
            if v == 0.0:
                raise ValueError(f"{name} = {describe(value)} is out of range: must be in (0, 1)")
            return v

        set_("quick", boolean("quick", self.quick))
        set_("liu2018_record", boolean("liu2018_record", self.liu2018_record))
        if self.case is not None and not isinstance(self.case, (str, os.PathLike, FlexibleArm)):
            raise ValueError(f"case must be a built-in case name, an ARM.toml path, a FlexibleArm or None, got "
                             f"{describe(self.case)} of type {type(self.case).__name__}")
        set_("duration", physical("duration", self.duration, "run_duration", low_open=True))
        set_("dt", physical("dt", self.dt, "dt"))
        check_duration_dt(self.duration, self.dt)
        set_("speed", physical("speed", self.speed, "speed"))
        set_("band", fraction("band", self.band))
        set_("final", angles("final", self.final, 2))
        levels = sorted(set(per_entry("noise_levels", self.noise_levels, ranged("angle_noise"), scalar=False)))
        set_("noise_levels", tuple(levels) if levels[0] == 0.0 else (0.0, *levels))
        set_("deflection_noise_ratio", physical("deflection_noise_ratio", self.deflection_noise_ratio,
                                                "deflection_noise"))
        set_("encoder_counts", tuple(sorted(ints("encoder_counts", 4, 2**32), reverse=True)))
        set_("delays", tuple(sorted(ints("delays", 0, 10**6, {0}))))
        periods = tuple(sorted(ints("control_periods", 1, 10**6, {1})))
        if periods[-1] * self.dt * 10 > self.duration * (1 + 1e-12):
            raise ValueError(f"control_periods = {describe(self.control_periods)}: the longest control period "
                             f"({periods[-1] * self.dt:g} s) must be at most duration / 10")
        set_("control_periods", periods)
        set_("noise_seed", integer_in("noise_seed", self.noise_seed, 0, 2**63 - 1))
        fr = per_entry("torque_fractions", self.torque_fractions,
                       lambda nm, v: in_interval(nm, v, 0.0, 1.0, closed_high=True), scalar=False)
        if any(f == 0.0 for f in fr):
            raise ValueError(f"torque_fractions = {describe(self.torque_fractions)} must be in (0, 1]")
        set_("torque_fractions", tuple(sorted({f for f in fr if f != 1.0}, reverse=True)))
        set_("extra_modes", tuple(sorted(ints("extra_modes", 0, 50) - {0})))
        set_("fine_substeps", integer_in("fine_substeps", self.fine_substeps, 1, 1000))
        set_("draws", integer_in("draws", self.draws, 1, 10**7))
        set_("seed", integer_in("seed", self.seed, 0, 2**63 - 1))
        for name in ("ei_range", "rho_range", "payload_range"):
            v = getattr(self, name)
            if v is None and name == "payload_range":
                continue
            field = "payload_increase" if name == "payload_range" else "scale_factor"
            v = per_entry(name, v, ranged(field, low_open=name != "payload_range"), 2, scalar=False,
                          what="bounds (low, high)")
            if not v[0] <= v[1]:
                raise ValueError(f"{name} = {describe(getattr(self, name))} must be (low, high) with low <= high")
            set_(name, v)
        set_("settle_time", physical("settle_time", self.settle_time, "run_duration", low_open=True))
        if self.settle_time > self.duration:
            raise ValueError(f"settle_time = {self.settle_time!r} is out of range: must be in (0, duration = "
                             f"{self.duration!r}] s")
        if self.deflection_limit is not None:
            set_("deflection_limit", physical("deflection_limit", self.deflection_limit, "deflection_multiple",
                                              low_open=True))
        set_("mc_chunk", integer_in("mc_chunk", self.mc_chunk, 1, 10**6))
        set_("series_points", integer_in("series_points", self.series_points, 2, 10**7))
        set_("figure_dpi", integer_in("figure_dpi", self.figure_dpi, 10, 2400))

    def replace(self, **changes) -> "ExtendedSettings":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}


def default_extended_settings(quick: bool = False, draws: int | None = None, case=None) -> ExtendedSettings:
    """Full set: 7 noise levels (0 to 3e-2 rad), 2 encoders, 7 delays (0 to 8 samples), control periods 0.5, 1,
    2 and 5 ms, 3 torque limits, plant +1 and +2 modes, 500 draws.  Quick: 3 noise levels, 1 encoder, delays 0
    and 4, control periods 0.5 and 5 ms, 2 torque limits, plant +1 mode, 40 draws."""
    if quick:
        s = ExtendedSettings(quick=True, noise_levels=(0.0, 3e-3, 3e-2), encoder_counts=(1024,), delays=(0, 4),
                             control_periods=(1, 10), torque_fractions=(0.5, 0.1), extra_modes=(1,), draws=40,
                             figure_dpi=100,
                             series_points=800)
    else:
        s = ExtendedSettings()
    changes = {}
    if draws is not None:
        changes["draws"] = int(draws)
    if case is not None:
        changes["case"] = case
    return s.replace(**changes) if changes else s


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


def mc_draws(settings: ExtendedSettings, payload_range) -> list[dict]:
    """The Monte Carlo draws: ``numpy.random.default_rng(seed)``, uniform EI scale, rho scale, payload (in that
    order per draw)."""
    rng = np.random.default_rng(settings.seed)
    u = rng.uniform(size=(settings.draws, 3))
    lo = np.array([settings.ei_range[0], settings.rho_range[0], payload_range[0]])
    hi = np.array([settings.ei_range[1], settings.rho_range[1], payload_range[1]])
    v = lo + u * (hi - lo)
    return [{"draw": k, "ei_scale": float(v[k, 0]), "rho_scale": float(v[k, 1]), "payload": float(v[k, 2])}
            for k in range(settings.draws)]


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


# ------------------------------------------------------------------------------------------ studies
def _sensor_study(s, outcomes, runs, period_linear=None):
    period_linear = period_linear or {}
    rows = []
    for c in CONTROLLERS:
        for lv in s.noise_levels:
            o = outcomes[runs["noise", c, lv].key]
            rows.append(_study_row(o, kind="noise", level=lv, angle_noise=lv, deflection_noise=lv * s.deflection_noise_ratio))
        for counts in s.encoder_counts:
            o = outcomes[runs["encoder", c, counts].key]
            rows.append(_study_row(o, kind="encoder", level=counts, encoder_counts=counts))
        for d in s.delays:
            o = outcomes[runs["delay", c, d].key]
            rows.append(_study_row(o, kind="delay", level=d, delay=d, delay_s=d * s.dt))
        for k in s.control_periods:
            o = outcomes[runs["period", c, k].key]
            rows.append(_study_row(o, kind="period", level=k, control_every=k, control_period_s=k * s.dt,
                                   linear=period_linear.get(c, {}).get(k)))
    verdict = []
    noise = {c: [r for r in rows if r["controller"] == c and r["kind"] == "noise"] for c in CONTROLLERS}
    top = s.noise_levels[-1]
    at_top = {c: next(r for r in noise[c] if r["level"] == top) for c in CONTROLLERS}
    at_zero = {c: next(r for r in noise[c] if r["level"] == 0.0) for c in CONTROLLERS}
    div = {c: [r for r in noise[c] if r["status"] != "ok"] for c in CONTROLLERS}
    unsettled = {c: [r for r in noise[c] if r["status"] == "ok" and math.isinf(r["settling_time_worst"])]
                 for c in CONTROLLERS}
    parts = []
    for c in CONTROLLERS:
        if div[c]:
            parts.append(f"{LBL[c]} diverges from {div[c][0]['level']:g} rad on")
        elif unsettled[c]:
            parts.append(f"{LBL[c]} stops settling from {unsettled[c][0]['level']:g} rad on")
    if parts:
        verdict.append("Angle noise up to " + f"{top:g} rad: " + "; ".join(parts) + ".")
    else:
        verdict.append(f"Every controller stays stable and settles at every angle-noise level up to {top:g} rad.")
    if top > 0:
        for key, text in (("rms_error", "RMS error"), ("overshoot", "overshoot"), ("peak_torque", "peak torque")):
            vals = {c: at_top[c][f"{key}_worst"] for c in CONTROLLERS}
            order = _ranked(vals)
            verdict.append(f"At {top:g} rad, {text} (worst joint): best {LBL[order[0]]} ({_fmt(vals[order[0]])}), "
                           f"worst {LBL[order[-1]]} ({_fmt(vals[order[-1]])}).")
        for key, what in (("peak_torque", "the peak torque"), ("residual_vibration", "the residual vibration")):
            grow = []
            for c in CONTROLLERS:
                a, b = at_zero[c][key], at_top[c][key]
                if at_top[c]["status"] == "ok" and all(math.isfinite(x) and x > 0 for x in a + b):
                    grow.append(f"{LBL[c]} x" + " / x".join(f"{bj / aj:.3g}" for aj, bj in zip(a, b)))
            if grow:
                verdict.append(f"From the noise-free run to {top:g} rad, {what} (joint / link 1 / 2) grows by "
                               + ", ".join(grow) + ".")
        rms_change = []
        for c in CONTROLLERS:
            a, b = at_zero[c]["rms_error_worst"], at_top[c]["rms_error_worst"]
            if math.isfinite(a) and math.isfinite(b) and a > 0:
                rms_change.append(f"{LBL[c]} {100 * (b / a - 1):+.2g} %")
        if rms_change:
            verdict.append("RMS tracking error change at that level: " + ", ".join(rms_change) + ".")
        lose = [f"{t}: " + "; ".join(v) for key, t in (("rms_error", "RMS error"), ("overshoot", "overshoot"),
                                                       ("peak_torque", "peak torque"),
                                                       ("residual_vibration", "residual vibration"))
                if (v := _loses(at_top, key))]
        verdict.append(("Where ADRC loses to PD at the highest noise level — " + " | ".join(lose) + ".") if lose else
                       "At the highest noise level no ADRC controller is worse than PD on RMS error, overshoot, "
                       "peak torque or residual vibration.")
    enc = []
    for counts in s.encoder_counts:
        for c in CONTROLLERS:
            r = next(r for r in rows if r["controller"] == c and r["kind"] == "encoder" and r["level"] == counts)
            base = at_zero[c]
            if r["status"] != "ok":
                enc.append(f"{LBL[c]} diverges with {counts} counts")
            elif math.isfinite(base["residual_vibration_worst"]) and base["residual_vibration_worst"] > 0:
                enc.append(f"{LBL[c]} {counts} counts: residual vibration x"
                           f"{r['residual_vibration_worst'] / base['residual_vibration_worst']:.3g}, RMS error "
                           f"{100 * (r['rms_error_worst'] / base['rms_error_worst'] - 1):+.2g} %")
    if enc:
        verdict.append("Encoder quantisation (no noise): " + "; ".join(enc) + ".")
    dl = []
    for c in CONTROLLERS:
        dr = sorted([r for r in rows if r["controller"] == c and r["kind"] == "delay"], key=lambda r: r["level"])
        bad = [r for r in dr if r["status"] != "ok"]
        uns = [r for r in dr if r["status"] == "ok" and math.isinf(r["settling_time_worst"])]
        settled = [r["level"] for r in dr if r["status"] == "ok" and math.isfinite(r["settling_time_worst"])]
        part = f"{LBL[c]} settles with up to {max(settled)} sample(s)" if settled else f"{LBL[c]} settles at no delay"
        if uns:
            part += f", stops settling from {uns[0]['level']}"
        if bad:
            part += (f", diverges from {bad[0]['level']} sample(s) ({bad[0]['level'] * s.dt * 1e3:g} ms; t = "
                     f"{bad[0]['diverged_at']:.3g} s)")
        elif not uns:
            part += f" (every delay tested, up to {dr[-1]['level']})"
        dl.append(part)
    verdict.append("Measurement delay: " + "; ".join(dl) + ".")
    verdict += _period_verdict(s, rows, period_linear)
    return {"rows": rows, "verdict": verdict,
            "linear_scan": {c: [{"control_every": k, "control_period_s": k * s.dt, **(v or {})}
                                for k, v in sorted(period_linear.get(c, {}).items())] for c in period_linear}}


def _ms(k, dt):
    return f"{k * dt * 1e3:g} ms"


def _period_verdict(s, rows, linear) -> list[str]:
    """Sentences of the control-period rows: who keeps settling, who degrades against its own nominal run
    (by more than :data:`WORSE_TOLERANCE`, and 0.1 percentage point of overshoot), the linearised loops, and where
    ADRC loses to PD."""
    if len(s.control_periods) < 2:
        return []
    per = {c: sorted([r for r in rows if r["controller"] == c and r["kind"] == "period"], key=lambda r: r["level"])
           for c in CONTROLLERS}
    out = []
    parts = []
    for c in CONTROLLERS:
        pr = per[c]
        settled = [r["level"] for r in pr if r["status"] == "ok" and math.isfinite(r["settling_time_worst"])]
        uns = [r["level"] for r in pr if r["status"] == "ok" and math.isinf(r["settling_time_worst"])]
        bad = [r for r in pr if r["status"] != "ok"]

        def ms_list(ks):
            return ", ".join(f"{k * s.dt * 1e3:g}" for k in ks) + " ms"

        bits = []
        if settled:
            bits.append("settles at every period tested" if len(settled) == len(pr) else f"settles at {ms_list(settled)}")
        if uns:
            bits.append(f"stable but not settled within the record at {ms_list(uns)}")
        if bad:
            bits.append(f"diverges at {ms_list([r['level'] for r in bad])} (t = "
                        + ", ".join(f"{r['diverged_at']:.3g}" for r in bad) + " s)")
        parts.append(f"{LBL[c]} " + ", ".join(bits))
    out.append(f"Control period (controller and ESO every k RK4 steps of {s.dt * 1e3:g} ms, zero-order hold, ideal "
               f"sensors; periods " + ", ".join(_ms(k, s.dt) for k in s.control_periods) + "): "
               + "; ".join(parts) + ".")
    keys = (("rms_error", "RMS error"), ("overshoot", "overshoot"), ("settling_time", "settling time"),
            ("residual_vibration", "residual vibration"))
    change, degrade, steady = [], [], []
    for c in CONTROLLERS:
        base = per[c][0]
        ok = [r for r in per[c][1:] if r["status"] == "ok"]
        worse = []
        for r in per[c][1:]:
            if r["status"] != "ok":
                worse.append(f"diverges at {_ms(r['level'], s.dt)}")
                continue
            for key, text in keys:
                a, b = base[f"{key}_worst"], r[f"{key}_worst"]
                if (math.isinf(b) and not math.isinf(a)) or (
                        math.isfinite(a) and math.isfinite(b) and b > a * (1 + WORSE_TOLERANCE) + (
                            0.1 if key == "overshoot" else 0.0)):
                    worse.append(f"{text} {_fmt(a)} -> {_fmt(b)} at {_ms(r['level'], s.dt)}")
        (degrade if worse else steady).append((c, worse))
        if ok:
            r = ok[-1]
            bits = []
            for key, text in (("rms_error", "RMS error"), ("residual_vibration", "residual vibration"),
                              ("peak_torque", "peak torque")):
                a, b = base[f"{key}_worst"], r[f"{key}_worst"]
                if math.isfinite(a) and math.isfinite(b) and a > 0:
                    bits.append(f"{text} {100 * (b / a - 1):+.2g} %")
            bits.append(f"overshoot {_fmt(base['overshoot_worst'])} -> {_fmt(r['overshoot_worst'])} %")
            bits.append(f"settling time {_fmt(base['settling_time_worst'])} -> {_fmt(r['settling_time_worst'])} s")
            change.append(f"{LBL[c]} at {_ms(r['level'], s.dt)}: " + ", ".join(bits))
    if change:
        out.append(f"From {_ms(1, s.dt)} to the longest control period at which each loop stays stable (worst joint): "
                   + "; ".join(change) + ".")
    txt = []
    if steady:
        txt.append(", ".join(LBL[c] for c, _ in steady) + (" do" if len(steady) > 1 else " does")
                   + f" not degrade against {'their' if len(steady) > 1 else 'its'} own {_ms(1, s.dt)} run by more than {WORSE_TOLERANCE:.0%} on RMS error, overshoot, settling time or "
                   "residual vibration at any period tested")
    for c, worse in degrade:
        txt.append(f"{LBL[c]} degrades: " + ", ".join(worse))
    out.append("; ".join(txt) + ".")
    if linear:
        ks = sorted(next(iter(linear.values())))
        lp = []
        for c in CONTROLLERS:
            lc = linear.get(c, {})
            unstable = [k for k in ks if lc.get(k) and not lc[k]["stable"]]
            if not unstable:
                lp.append(f"{LBL[c]} stable at every k")
                continue
            k0 = unstable[0]
            stable_below = [k for k in ks if k < k0 and lc.get(k) and lc[k]["stable"]]
            worst_k = max(k for k in ks if lc.get(k))
            L0, Lw = lc[k0], lc[worst_k]
            tail = unstable == [k for k in ks if k >= k0]
            lp.append(f"{LBL[c]} " + (f"stable up to k = {max(stable_below)} ({_ms(max(stable_below), s.dt)}), "
                                       if stable_below else "") +
                      (f"unstable from k = {k0}" if tail else "unstable at k = " + ", ".join(map(str, unstable)))
                      + f" ({_ms(k0, s.dt)}: {L0['spectral_abscissa']:+.3g} 1/s at "
                      f"{L0['frequency']:.4g} rad/s" + (f"; {_ms(worst_k, s.dt)}: {Lw['spectral_abscissa']:+.3g} 1/s "
                                                        f"at {Lw['frequency']:.4g} rad/s" if worst_k != k0 else "")
                      + ")")
        disagree = []
        for c in CONTROLLERS:
            for r in per[c]:
                L = linear.get(c, {}).get(r["level"])
                if L is None:
                    continue
                if L["stable"] and r["status"] != "ok":
                    disagree.append(f"{LBL[c]} at {_ms(r['level'], s.dt)} diverges although the linearised loop is "
                                    "stable (a large-motion effect)")
                elif not L["stable"] and r["status"] == "ok":
                    disagree.append(f"{LBL[c]} at {_ms(r['level'], s.dt)} stays bounded for the {s.duration:g} s record "
                                    f"although the linearised loop is unstable (growth e^"
                                    f"{L['spectral_abscissa'] * s.duration:.3g} over the record from a tiny amplitude)")
        out.append(f"Linearised sampled loop at rest (the worse of theta = 0 and theta = a), control period k x "
                   f"{s.dt * 1e3:g} ms for k = {ks[0]} to {ks[-1]}: " + "; ".join(lp) + "; "
                   + ("the simulations agree at every period tested" if not disagree else "; ".join(disagree))
                   + ".")
    lose = []
    for k in s.control_periods[1:]:
        sel = {c: next(r for r in per[c] if r["level"] == k) for c in CONTROLLERS}
        ll = [f"{t}: " + "; ".join(v) for key, t in keys if (v := _loses(sel, key))]
        if ll:
            lose.append(f"at {_ms(k, s.dt)} — " + " | ".join(ll))
    out.append(("Where ADRC loses to PD with a longer control period: " + "; ".join(lose) + ".") if lose else
               "With a longer control period no ADRC controller is worse than PD on RMS error, overshoot, settling "
               "time or residual vibration at any period tested.")
    return out


def _torque_study(s, outcomes, runs, nominal_peak):
    rows = []
    for c in CONTROLLERS:
        inputs = ("applied", "commanded") if c in ADRC else ("applied",)
        for ei in inputs:
            for f in (1.0,) + s.torque_fractions:
                o = outcomes[runs["torque", c, ei, f].key]
                limit = None if f == 1.0 else [f * p for p in nominal_peak[c]]
                rows.append({**_study_row(o, fraction=f, eso_input=ei, torque_limit=limit),
                             "saturation_fraction": o.get("saturation_fraction"),
                             "peak_disturbance_estimate": o.get("peak_disturbance_estimate")})
    verdict = []

    def row(c, f, ei="applied"):
        return next(r for r in rows if r["controller"] == c and r["fraction"] == f and r["eso_input"] == ei)

    for f in s.torque_fractions:
        sel = {c: row(c, f) for c in CONTROLLERS}
        vals = {c: sel[c]["rms_error_worst"] for c in CONTROLLERS}
        order = _ranked(vals)
        ovs = {c: sel[c]["overshoot_worst"] for c in CONTROLLERS}
        oo = _ranked(ovs)
        lose = [f"{t}: " + "; ".join(v) for key, t in (("rms_error", "RMS error"), ("overshoot", "overshoot"),
                                                       ("settling_time", "settling time")) if (v := _loses(sel, key))]
        verdict.append(f"Limit {f:g} x peak: RMS error best {LBL[order[0]]} ({_fmt(vals[order[0]])}), worst "
                       f"{LBL[order[-1]]} ({_fmt(vals[order[-1]])}); overshoot best {LBL[oo[0]]} ({_fmt(ovs[oo[0]])}), "
                       f"worst {LBL[oo[-1]]} ({_fmt(ovs[oo[-1]])})"
                       + (("; ADRC loses to PD on " + " | ".join(lose)) if lose else "; no ADRC controller is worse "
                          "than PD on RMS error, overshoot or settling time") + ".")
    settles = []
    for c in CONTROLLERS:
        ok = [f for f in (1.0,) + s.torque_fractions if math.isfinite(row(c, f)["settling_time_worst"])]
        settles.append(f"{LBL[c]} down to {min(ok):g} x" if ok else f"{LBL[c]} at no limit")
    verdict.append("Settles within the record (applied-torque ESO input): " + "; ".join(settles) + ".")
    wind = []
    for c in ADRC:
        for f in s.torque_fractions:
            a, b = row(c, f, "applied"), row(c, f, "commanded")
            ra, rb = a["rms_error_worst"], b["rms_error_worst"]
            da = max(a["peak_disturbance_estimate"] or [math.nan])
            db = max(b["peak_disturbance_estimate"] or [math.nan])
            if b["status"] != "ok":
                wind.append(f"{LBL[c]} at {f:g} x: commanded input diverges (t = {b['diverged_at']:.3g} s)")
            elif math.isfinite(ra) and ra > 0:
                wind.append(f"{LBL[c]} at {f:g} x: RMS error x{rb / ra:.3g}, peak disturbance estimate x"
                            f"{db / da:.3g}" + (", never settles" if math.isinf(b["settling_time_worst"]) else ""))
    if wind:
        verdict.append("ESO wind-up (commanded instead of applied virtual control fed to the observer): "
                       + "; ".join(wind) + ".")
    return {"rows": rows, "nominal_peak_torque": {c: list(v) for c, v in nominal_peak.items()}, "verdict": verdict}


def _higher(md, m0):
    """Indices of the plant modes beyond the design model's, from labels ``q<link><mode>``."""
    out = []
    for k, lab in enumerate(md["labels"]):
        try:
            link, mode = int(lab[1]), int(lab[2:])
        except (ValueError, IndexError):
            continue
        if mode > m0[link - 1]:
            out.append(k)
    return out


def _modes_study(s, arm, outcomes, runs, linear):
    m0 = list(arm.modes)
    rows = []
    for c in CONTROLLERS:
        for e in (0,) + s.extra_modes:
            o = outcomes[runs["modes", c, e].key]
            md = o["modal"]
            labels = md["labels"]
            high = _higher(md, m0)
            total = sum(md["peak_energy"]) or math.nan
            fine = outcomes.get(runs["modes-fine", c, e].key) if ("modes-fine", c, e) in runs else None
            fine_high = _higher(fine["modal"], m0) if fine else []
            rows.append({**_study_row(o, extra_modes=e, plant_modes=[m + e for m in m0]),
                         "mode_labels": labels, "mode_peak": md["peak"], "mode_peak_energy": md["peak_energy"],
                         "higher_modes": [labels[k] for k in high],
                         "higher_peak": max((md["peak"][k] for k in high), default=0.0),
                         "higher_energy_fraction": (sum(md["peak_energy"][k] for k in high) / total) if high else 0.0,
                         "partial": md["partial"], "plant_frequencies": md["frequencies"],
                         "linear": linear.get((c, e)),
                         "fine": None if fine is None else {
                             "substeps": s.fine_substeps, "dt": s.dt / s.fine_substeps, "run_id": fine["id"],
                             "status": fine["status"], "diverged_at": fine["diverged_at"],
                             "higher_peak": max((fine["modal"]["peak"][k] for k in fine_high), default=0.0),
                             "rms_error": [m["rms_error"] for m in fine["metrics"]]}})
    verdict = []
    for e in s.extra_modes:
        sel = {c: next(r for r in rows if r["controller"] == c and r["extra_modes"] == e) for c in CONTROLLERS}
        pm = sel[CONTROLLERS[0]]["plant_modes"]
        div = [c for c in CONTROLLERS if sel[c]["status"] != "ok"]
        txt = f"Plant with {pm[0]} modes per link (design {m0[0]}): "
        if len(div) == len(CONTROLLERS):
            txt += ("every controller diverges (t = " + ", ".join(f"{LBL[c]} {sel[c]['diverged_at']:.3g} s"
                                                                  for c in CONTROLLERS) + ")")
        elif div:
            txt += "; ".join(f"{LBL[c]} diverges at t = {sel[c]['diverged_at']:.3g} s" for c in div)
            txt += "; " + ", ".join(LBL[c] for c in CONTROLLERS if c not in div) + " stay(s) stable"
        else:
            txt += "every controller stays stable and settles as before" if all(
                math.isfinite(sel[c]["settling_time_worst"]) for c in CONTROLLERS) else "every controller stays stable"
        fine_ok = [c for c in CONTROLLERS if sel[c]["fine"] and sel[c]["fine"]["status"] == "ok"]
        fine_div = [c for c in CONTROLLERS if sel[c]["fine"] and sel[c]["fine"]["status"] != "ok"]
        if sel[CONTROLLERS[0]]["fine"]:
            f = sel[CONTROLLERS[0]]["fine"]
            same = (set(fine_div) == set(div))
            txt += (f"; with a {s.fine_substeps} x finer integration step (dt = {f['dt'] * 1e3:.3g} ms, the same "
                    f"{s.dt * 1e3:g} ms control period) " + ("the outcome is the same" if same else
                    "the outcome differs (" + ", ".join(f"{LBL[c]} {'diverges' if c in fine_div else 'stays stable'}"
                                                         for c in CONTROLLERS) + ")"))
        unstable = [c for c in CONTROLLERS if sel[c]["linear"] and not sel[c]["linear"]["stable"]]
        if unstable:
            c = max(unstable, key=lambda c: sel[c]["linear"]["spectral_abscissa"])
            L = sel[c]["linear"]
            txt += (f"; the linearised sampled loop at rest (flexarm.analysis.linearization, {L['configuration']}) of "
                    + ", ".join(LBL[u] for u in unstable) + f" has eigenvalues in the right half plane (up to "
                    f"{L['spectral_abscissa']:+.4g} 1/s at {L['frequency']:.4g} rad/s, {LBL[c]}, next to the plant's "
                    f"mode {L['nearest_mode']} at {L['nearest_frequency']:.4g} rad/s)")
            confirmed = [u for u in unstable if sel[u]["status"] != "ok"]
            contradicted = [u for u in unstable if sel[u]["status"] == "ok" and u in fine_ok]
            if confirmed:
                txt += (": spillover — the fast loop's deflection feedback, reconstructed from the plant's strain, "
                        "drives the unmodelled mode unstable, and the simulation diverges (" +
                        ", ".join(LBL[u] for u in confirmed) + ")")
            if contradicted:
                txt += (". **The linear analysis and the simulation disagree** for " + ", ".join(LBL[u] for u in
                        contradicted) + ": the simulated loop stays bounded for the whole record at both integration "
                        "steps, with the unmodelled modes' amplitude at " + ", ".join(
                            f"{LBL[u]} {sel[u]['higher_peak']:.3g} m" for u in contradicted) + "; this study reports "
                        "the simulation and leaves the discrepancy open (an unstable mode at that rate would grow by "
                        f"e^{sel[c]['linear']['spectral_abscissa'] * s.duration:.3g} over the record)")
        elif any(sel[c]["linear"] for c in CONTROLLERS):
            txt += "; the linearised sampled loops at rest are stable"
            lin_ok_div = [c for c in div if sel[c]["linear"] and sel[c]["linear"]["stable"]]
            if lin_ok_div:
                txt += (" (yet " + ", ".join(LBL[c] for c in lin_ok_div) + " diverge(s) in the simulation: a "
                        "nonlinear or large-motion effect)")
        hp = {c: sel[c]["higher_peak"] for c in CONTROLLERS}
        txt += ("; peak amplitude of the unmodelled modes " + ", ".join(
            f"{LBL[c]} {hp[c]:.3g} m" + (" (up to the divergence)" if sel[c]["partial"] else "") for c in CONTROLLERS))
        txt += (" (share of the peak strain energy " + ", ".join(
            f"{LBL[c]} {100 * sel[c]['higher_energy_fraction']:.3g} %" for c in CONTROLLERS) + ")")
        if not div:
            for key, tt in (("rms_error", "RMS error"), ("residual_vibration", "residual vibration")):
                ch = []
                for c in CONTROLLERS:
                    base = next(r for r in rows if r["controller"] == c and r["extra_modes"] == 0)[f"{key}_worst"]
                    v = sel[c][f"{key}_worst"]
                    if math.isfinite(base) and base > 0 and math.isfinite(v):
                        ch.append(f"{LBL[c]} {100 * (v / base - 1):+.2g} %")
                if ch:
                    txt += f"; {tt} vs the design-mode plant: " + ", ".join(ch)
            lose = [f"{tt}: " + "; ".join(v) for key, tt in (("rms_error", "RMS error"),
                                                             ("residual_vibration", "residual vibration"))
                    if (v := _loses(sel, key))]
            if lose:
                txt += "; ADRC loses to PD on " + " | ".join(lose)
            hl = [c for c in ADRC if hp[c] > hp["pd"] * (1 + WORSE_TOLERANCE)]
            if hl:
                txt += ("; the unmodelled modes ring more under " + ", ".join(LBL[c] for c in hl)
                        + " than under PD (ADRC loses here)")
        verdict.append(txt + ".")
    return {"rows": rows, "design_modes": m0, "verdict": verdict}


def _mc_study(s, draws, outcomes, runs, payload_range):
    rows = []
    per = {c: [] for c in CONTROLLERS}
    for d in draws:
        for c in CONTROLLERS:
            o = outcomes[runs["mc", c, d["draw"]].key]
            per[c].append(o)
            rows.append({**d, "controller": c, "run_id": o["id"], "status": o["status"], "diverged_at": o["diverged_at"],
                         **{f"{k}_{j + 1}": o["metrics"][j][k] for k in ("overshoot", "settling_time", "rms_error",
                                                                          "peak_torque", "residual_vibration")
                            for j in range(len(o["metrics"]))},
                         "settle_time": settle_time_of(o)})
    grid = np.round(np.linspace(0.0, s.duration, int(round(s.duration / 0.05)) + 1), 10)
    agg = {}
    for c in CONTROLLERS:
        os_ = [worst(o, "overshoot") for o in per[c] if o["status"] == "ok"]
        ts = [settle_time_of(o) for o in per[c] if o["status"] == "ok"]
        rms = [worst(o, "rms_error") for o in per[c] if o["status"] == "ok"]
        fin = [v for v in ts if math.isfinite(v)]

        def q(v, p):
            return float(np.percentile(v, p)) if v else math.nan

        agg[c] = {
            "runs": len(per[c]), "diverged": sum(o["status"] != "ok" for o in per[c]),
            "not_settled": sum(math.isinf(v) for v in ts),
            "settled_by": {"t": s.settle_time, "fraction": settle_fraction(per[c], s.settle_time)},
            "settled_in_record": settle_fraction(per[c], s.duration),
            "overshoot": {"median": q(os_, 50), "p90": q(os_, 90), "max": max(os_) if os_ else math.nan},
            "settling_time": {"median": q(fin, 50), "p90": q(fin, 90), "max": max(fin) if fin else math.nan},
            "rms_error": {"median": q(rms, 50), "p90": q(rms, 90), "max": max(rms) if rms else math.nan},
            "curve": [settle_fraction(per[c], float(t)) for t in grid],
        }
    verdict = []
    fr = {c: agg[c]["settled_by"]["fraction"] for c in CONTROLLERS}
    order = _ranked(fr, lower_better=False)
    verdict.append(f"Settled within {s.band:.0%} by t = {s.settle_time:g} s: " + ", ".join(
        f"{LBL[c]} {100 * fr[c]:.1f} %" for c in order) + f" of {s.draws} draws (best {LBL[order[0]]}, worst "
        f"{LBL[order[-1]]}); within the {s.duration:g} s record: " + ", ".join(
        f"{LBL[c]} {100 * agg[c]['settled_in_record']:.1f} %" for c in CONTROLLERS) + ".")
    verdict.append("Diverged: " + ", ".join(f"{LBL[c]} {agg[c]['diverged']}" for c in CONTROLLERS)
                   + "; stable but not settled within the record: "
                   + ", ".join(f"{LBL[c]} {agg[c]['not_settled']}" for c in CONTROLLERS) + ".")
    for key, t in (("overshoot", "overshoot"), ("rms_error", "RMS error"), ("settling_time", "settling time")):
        med = {c: agg[c][key]["median"] for c in CONTROLLERS}
        p90 = {c: agg[c][key]["p90"] for c in CONTROLLERS}
        o1, o2 = _ranked(med), _ranked(p90)
        verdict.append(f"{t[0].upper() + t[1:]} (worst joint, stable runs): median best {LBL[o1[0]]} ({_fmt(med[o1[0]])}), "
                       f"worst {LBL[o1[-1]]} ({_fmt(med[o1[-1]])}); 90th percentile best {LBL[o2[0]]} "
                       f"({_fmt(p90[o2[0]])}), worst {LBL[o2[-1]]} ({_fmt(p90[o2[-1]])}).")
    lose = []
    for c in ADRC:
        if fr[c] < fr["pd"] - 1e-12:
            lose.append(f"{LBL[c]} settles by {s.settle_time:g} s in fewer draws than PD")
        if agg[c]["diverged"] > agg["pd"]["diverged"]:
            lose.append(f"{LBL[c]} diverges in more draws than PD")
        for key, t in (("overshoot", "overshoot"), ("rms_error", "RMS error")):
            for stat in ("median", "p90", "max"):
                if agg[c][key][stat] > agg["pd"][key][stat] * (1 + WORSE_TOLERANCE):
                    lose.append(f"{LBL[c]} {stat} {t} {_fmt(agg[c][key][stat])} > PD {_fmt(agg['pd'][key][stat])}")
    # the worst draws of the ADRC controllers: where in the parameter box they are
    for c in ADRC:
        bad = [r for r in rows if r["controller"] == c and not math.isfinite(r["settle_time"])]
        if bad:
            verdict.append(f"{LBL[c]} does not settle in {len(bad)} draws, with payload {min(r['payload'] for r in bad):.3g}"
                           f" to {max(r['payload'] for r in bad):.3g} kg and EI scale {min(r['ei_scale'] for r in bad):.3g}"
                           f" to {max(r['ei_scale'] for r in bad):.3g} (the box: payload {payload_range[0]:g} to "
                           f"{payload_range[1]:g} kg, EI scale {s.ei_range[0]:g} to {s.ei_range[1]:g}).")
    a, b = agg["adrc-npd"], agg["adrc-pd"]
    cmp_ = []
    for label, va, vb, lower in (
            (f"settled by {s.settle_time:g} s", a["settled_by"]["fraction"], b["settled_by"]["fraction"], False),
            ("settled within the record", a["settled_in_record"], b["settled_in_record"], False),
            ("median overshoot", a["overshoot"]["median"], b["overshoot"]["median"], True),
            ("median RMS error", a["rms_error"]["median"], b["rms_error"]["median"], True),
            ("90th-percentile settling time", a["settling_time"]["p90"], b["settling_time"]["p90"], True)):
        if not (math.isfinite(va) and math.isfinite(vb)):
            continue
        better = (va < vb) if lower else (va > vb)
        fmt = (lambda v: f"{100 * v:.1f} %") if not lower else _fmt
        cmp_.append(f"{label} {fmt(va)} vs {fmt(vb)} ({'NPD better' if better else 'NPD worse' if va != vb else 'equal'})")
    if cmp_:
        verdict.append("ADRC-NPD against ADRC-PD (the nonlinear against the linear PD law, same observer): "
                       + "; ".join(cmp_) + ".")
    verdict.append(("Where ADRC loses to PD: " + "; ".join(lose) + ".") if lose else
                   "No ADRC controller is worse than PD on the settle fraction, divergences, or the median, 90th "
                   "percentile and maximum of overshoot and RMS error.")
    return {"rows": rows, "aggregate": agg, "t_grid": grid.tolist(), "draws": draws,
            "payload_range": list(payload_range), "verdict": verdict}


# ------------------------------------------------------------------------------------------ linear analysis
#: the control-period scan of the linear analysis covers every k up to this (and the tested periods beyond)
PERIOD_SCAN_MAX = 20


def _period_linear(controllers, arm, settings) -> dict:
    """``{controller: {k: {...}}}``: least stable eigenvalue of the linearised sampled loop at rest (the worse of
    theta = 0 and theta = a) with the control period ``k * dt``, for every k from 1 to the longest control period
    (at most :data:`PERIOD_SCAN_MAX`) and the tested periods; ``{}`` without control-period rows."""
    s = settings
    if len(s.control_periods) < 2:
        return {}
    try:
        from ...analysis.linearization import linearize_closed_loop
    except Exception:  # pragma: no cover
        return {}
    ks = sorted(set(range(1, min(max(s.control_periods), PERIOD_SCAN_MAX) + 1)) | set(s.control_periods))
    out = {}
    for c in CONTROLLERS:
        out[c] = {}
        for k in ks:
            try:
                best = None
                for label, theta in (("theta = 0", (0.0,) * arm.n_joints), ("theta = a", tuple(s.final))):
                    lin = linearize_closed_loop(controllers[c], theta, sampled=True, dt=s.dt, control_every=k)
                    if best is None or lin.spectral_abscissa > best[1].spectral_abscissa:
                        best = (label, lin)
                label, lin = best
                out[c][k] = {"spectral_abscissa": float(lin.spectral_abscissa), "stable": bool(lin.is_stable),
                             "frequency": float(lin.table()[0]["frequency"]), "configuration": label}
            except Exception as exc:  # pragma: no cover - report, do not fail
                out[c][k] = None
                warnings.warn(f"linearisation of {c} with control_every = {k} failed: {exc}")
    return out


def _linear_rows(controllers, arm, plants: dict, dt, final) -> dict:
    """``{(controller, extra): {...}}``: least stable eigenvalue of the sampled loop at rest, the worse of
    theta = 0 and theta = a, with the plant mode nearest to its frequency."""
    try:
        from ...analysis.linearization import linearize_closed_loop
    except Exception:  # pragma: no cover
        return {}
    out = {}
    for (c, e), plant in plants.items():
        try:
            best = None
            for label, theta in (("theta = 0", (0.0,) * arm.n_joints), ("theta = a", tuple(final))):
                lin = linearize_closed_loop(controllers[c], theta, plant=plant, sampled=True, dt=dt)
                if best is None or lin.spectral_abscissa > best[1].spectral_abscissa:
                    best = (label, lin)
            label, lin = best
            top = lin.table()[0]
            freqs = [(f"q{i + 1}{j + 1}", float(w)) for i, f in enumerate(plant.mode_frequencies())
                     for j, w in enumerate(f)]
            lab, w = min(freqs, key=lambda x: abs(x[1] - top["frequency"]))
            out[(c, e)] = {"spectral_abscissa": float(lin.spectral_abscissa), "stable": bool(lin.is_stable),
                           "frequency": float(top["frequency"]), "configuration": label, "nearest_mode": lab,
                           "nearest_frequency": w}
        except Exception as exc:  # pragma: no cover - report, do not fail
            out[(c, e)] = None
            warnings.warn(f"linearisation of {c} with {e} extra modes failed: {exc}")
    return out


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


# ------------------------------------------------------------------------------------------ the whole thing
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


def _mc_runs(draws, controllers=CONTROLLERS):
    return {("mc", c, d["draw"]): ExtRun(c, ei_scale=d["ei_scale"], rho_scale=d["rho_scale"], payload=d["payload"],
                                         draw=d["draw"], modal=False)
            for d in draws for c in controllers}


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
