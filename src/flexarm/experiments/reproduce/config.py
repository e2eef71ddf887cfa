"""[experiments] Settings of the reproduction (the experiment set of section 4 of the paper).

Everything the report depends on is in :class:`ReproductionSettings`; the
report states every field.  :func:`default_settings` gives the full run
(``quick=False``) and the coarse test run (``quick=True``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from math import pi

import numpy as np

__all__ = ["ReproductionSettings", "default_settings", "CONTROLLERS", "CONTROLLER_LABELS"]

#: Controllers of the paper, in the order they are plotted (the default of ``ReproductionSettings.controllers``).
CONTROLLERS = ("pd", "adrc-pd", "adrc-npd")


class _Labels(dict):
    """Labels of the paper's controllers; any other registered name is shown upper-cased."""

    def __missing__(self, key):
        return str(key).upper()


#: Labels used in figures and tables.
CONTROLLER_LABELS = _Labels({"pd": "PD", "adrc-pd": "ADRC-PD", "adrc-npd": "ADRC-NPD"})


def _grid(values) -> tuple[float, ...]:
    return tuple(sorted({round(float(v), 10) for v in values}))


@dataclass(frozen=True)
class ReproductionSettings:
    """The experiment set.

    Attributes
    ----------
    quick : bool
        Coarse grids and shorter runs (for tests).
    duration : float
        Simulated time of every run (s); long enough for every stable run to settle.
    dt : float
        RK4 step = control period (s), 0.5 ms as in section 4.1.
    final : tuple of float
        Final joint angles a_i (rad), (pi/3, pi/4).
    slow_speed, fast_speed : float
        Maneuver speeds of Figs. 4/5 and 6/7 (rad/s).
    error_speed : float
        Maneuver speed of Fig. 10 (rad/s).
    payload_increase : float
        dM_p of Figs. 5 and 7 (kg).
    speed_grid : tuple of float
        Maneuver speeds of Figs. 8 and 9 (rad/s).
    payload_levels : tuple of float
        Payload increases of Fig. 11 (kg).
    payload_speed_grid : tuple of float
        Maneuver speeds of Fig. 11 (rad/s).
    band : float
        Settling band, fraction of the amplitude (the paper does not state its band).
    vibration_fraction : float
        Vibration decay time: last time |tip deflection| exceeds this fraction of its peak.
    deflection_limit : float or None
        A run also counts as diverged, from the first sample on, when the tip deflection of a link
        exceeds this multiple of its length (the assumed-modes model describes small deflections;
        ``flexarm.simulate`` itself stops when a single modal coordinate exceeds the link length).  ``None``: only ``SimulationDiverged``.
    animation_duration, animation_frame_step : float
        Simulated time shown in the GIF and time between frames (s).
    animation_fps : int
        Frames per second of the GIF.
    figure_dpi : int
        Resolution of the PNG figures (12 x 8 in figures: 1440 x 960 px at 120 dpi, 1200 x 800 px at 100 dpi).
    controllers : tuple of str
        Registered controller names to run (:func:`flexarm.controllers.controller_names`), in plotting
        order; default the paper's three.  The paper's claims name its three schemes: a claim whose
        scheme is not in the set is "not evaluated".
    """

    quick: bool = False
    duration: float = 8.0
    dt: float = 5e-4
    final: tuple = (pi / 3, pi / 4)
    slow_speed: float = 2.0
    fast_speed: float = 50.0
    error_speed: float = 10.0
    payload_increase: float = 24.75
    speed_grid: tuple = ()
    payload_levels: tuple = ()
    payload_speed_grid: tuple = ()
    band: float = 0.02
    vibration_fraction: float = 0.05
    deflection_limit: float | None = 1.0
    animation_duration: float = 3.0
    animation_frame_step: float = 0.05
    animation_fps: int = 20
    figure_dpi: int = 120
    controllers: tuple = CONTROLLERS

    def __post_init__(self):
        from ...control.composite import controller_names
        from ..._validation import (angles, boolean, describe, in_interval, integer_in, per_entry, physical,
                                    ranged)

        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("quick", boolean("quick", self.quick))
        known = controller_names()
        if isinstance(self.controllers, str):
            names = (self.controllers,)
        elif isinstance(self.controllers, (list, tuple)):
            names = tuple(self.controllers)
        else:
            raise ValueError(f"controllers must be a sequence of registered controller names ({', '.join(known)}), "
                             f"got {describe(self.controllers)} of type {type(self.controllers).__name__}")
        bad = [c for c in names if not isinstance(c, str) or c not in known]
        if not names or bad or len(set(names)) != len(names):
            raise ValueError(f"controllers = {describe(self.controllers)} must be distinct registered controller names "
                             f"({', '.join(known)})")
        set_("controllers", names)
        set_("duration", physical("duration", self.duration, "run_duration", low_open=True))
        set_("dt", physical("dt", self.dt, "dt"))
        check_duration_dt(self.duration, self.dt)
        set_("final", angles("final", self.final, 2))
        for name in ("slow_speed", "fast_speed", "error_speed"):
            set_(name, physical(name, getattr(self, name), "speed"))
        set_("payload_increase", physical("payload_increase", self.payload_increase))
        for name, check in (("speed_grid", ranged("speed")), ("payload_levels", ranged("payload_increase")),
                            ("payload_speed_grid", ranged("speed"))):
            value = getattr(self, name)
            if isinstance(value, (list, tuple, np.ndarray)) and len(value) == 0:
                raise ValueError(f"{name} must not be empty")
            set_(name, _grid(per_entry(name, value, check, scalar=False)))
        band = in_interval("band", self.band, 0.0, 1.0)
        if band == 0.0:
            raise ValueError("band = 0.0 is out of range: must be in (0, 1) (a fraction of the amplitude)")
        set_("band", band)
        fraction = in_interval("vibration_fraction", self.vibration_fraction, 0.0, 1.0)
        if fraction == 0.0:
            raise ValueError("vibration_fraction = 0.0 is out of range: must be in (0, 1) (a fraction of the peak)")
        set_("vibration_fraction", fraction)
        if self.deflection_limit is not None:
            set_("deflection_limit", physical("deflection_limit", self.deflection_limit, "deflection_multiple",
                                              low_open=True))
        set_("animation_duration", physical("animation_duration", self.animation_duration, "run_duration",
                                            low_open=True))
        if self.animation_duration > self.duration:
            raise ValueError(f"animation_duration = {self.animation_duration!r} s is out of range: must be at most "
                             f"duration = {self.duration!r} s (the animation shows the runs)")
        set_("animation_frame_step", physical("animation_frame_step", self.animation_frame_step, "run_duration",
                                              low_open=True))
        if not self.dt <= self.animation_frame_step <= self.animation_duration:
            raise ValueError(f"animation_frame_step = {self.animation_frame_step!r} s is out of range: must be in "
                             f"[dt, animation_duration] = [{self.dt!r}, {self.animation_duration!r}] s")
        set_("animation_fps", integer_in("animation_fps", self.animation_fps, 1, 240))
        set_("figure_dpi", integer_in("figure_dpi", self.figure_dpi, 10, 2400))

    def replace(self, **changes) -> "ReproductionSettings":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}


def default_settings(quick: bool = False) -> ReproductionSettings:
    """The full experiment set, or the coarse ``quick`` one.

    Full: 8 s per run; Figs. 8/9 on 25 log-spaced speeds from 1 to 50 rad/s plus
    2, 5, 10 and 20 rad/s (29 values); Fig. 11 on 5 payload levels 0..24.75 kg
    at 1, 2, 5, 10, 20 and 50 rad/s.  Quick: 4 s per run, 5 speeds, 3 payload levels.
    """
    if quick:
        return ReproductionSettings(
            quick=True, duration=4.0, speed_grid=(1.0, 2.0, 5.0, 10.0, 50.0),
            payload_levels=(0.0, 12.375, 24.75), payload_speed_grid=(2.0, 10.0, 50.0),
            animation_duration=1.0, animation_frame_step=0.1, animation_fps=10, figure_dpi=100,
        )
    speeds = np.concatenate([np.logspace(0.0, np.log10(50.0), 25), [2.0, 5.0, 10.0, 20.0]])
    return ReproductionSettings(
        quick=False, duration=8.0, speed_grid=tuple(speeds),
        payload_levels=tuple(np.linspace(0.0, 24.75, 5)), payload_speed_grid=(1.0, 2.0, 5.0, 10.0, 20.0, 50.0),
    )


def check_duration_dt(duration, dt):
    """``duration`` and ``dt`` > 0, ``duration`` a whole number of steps ``dt``; ValueError naming them otherwise."""
    from ..._validation import positive

    positive("duration", duration)
    positive("dt", dt)
    n_steps = round(duration / dt)
    if abs(n_steps * dt - duration) > 1e-9 * duration:
        raise ValueError(f"duration = {duration!r} must be a whole number of steps dt = {dt!r}")
