"""[experiments] Robustness studies (``flexarm reproduce --extended``), the settings: :class:`ExtendedSettings` and the arm.

The experiment set every study reads (noise levels, encoders, delays, control periods, torque fractions, extra plant
modes, Monte Carlo draws and bounds; every field stated in the report), validated when it is built; the studies' arm
(:func:`resolve_extended_case`: :data:`PREFERRED_CASE` or the stiff :func:`fallback_arm`), the default payload range
(the paper's 24.75 kg over its 10 kg tip mass, scaled to the arm), and the names shared by the studies and the report
stage (:data:`STUDIES`, :data:`EXTENDED_FIGURES`, :data:`STUDY_METRICS`, :func:`number_text`).
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from math import pi

from ...model.arm import FlexibleArm, Link
from .config import check_duration_dt

__all__ = ["ExtendedSettings", "default_extended_settings", "fallback_arm", "resolve_extended_case",
           "default_payload_range", "number_text", "PREFERRED_CASE", "FALLBACK_NAME", "ADRC", "STUDIES",
           "EXTENDED_FIGURES", "STUDY_METRICS", "METRIC_LABELS", "PAPER_PAYLOAD_RATIO"]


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
