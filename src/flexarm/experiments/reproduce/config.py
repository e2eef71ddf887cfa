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

        names = (self.controllers,) if isinstance(self.controllers, str) else tuple(self.controllers)
        known = controller_names()
        bad = [c for c in names if c not in known]
        if not names or bad or len(set(names)) != len(names):
            raise ValueError(f"controllers = {self.controllers!r} must be distinct registered controller names "
                             f"({', '.join(known)})")
        object.__setattr__(self, "controllers", names)
        check_duration_dt(self.duration, self.dt)
        for name in ("speed_grid", "payload_levels", "payload_speed_grid"):
            grid = _grid(getattr(self, name))
            if not grid:
                raise ValueError(f"{name} must not be empty")
            object.__setattr__(self, name, grid)
        if min(self.speed_grid) <= 0 or min(self.payload_speed_grid) <= 0:
            raise ValueError("maneuver speeds must be > 0")
        if min(self.payload_levels) < 0:
            raise ValueError("payload levels must be >= 0")
        if not 0 < self.band < 1:
            raise ValueError(f"band = {self.band!r} must be in (0, 1)")
        if self.deflection_limit is not None and not self.deflection_limit > 0:
            raise ValueError(f"deflection_limit = {self.deflection_limit!r} must be > 0 or None")
        if self.animation_frame_step <= 0 or self.animation_duration <= 0:
            raise ValueError("animation_duration and animation_frame_step must be > 0")
        object.__setattr__(self, "final", tuple(float(v) for v in self.final))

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
    if not (duration > 0 and dt > 0):
        raise ValueError(f"duration and dt must be > 0, got {duration!r}, {dt!r}")
    n_steps = round(duration / dt)
    if abs(n_steps * dt - duration) > 1e-9 * duration:
        raise ValueError(f"duration = {duration!r} must be a whole number of steps dt = {dt!r}")
