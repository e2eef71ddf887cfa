"""[experiments] Settings of ``flexarm compare``: the controllers, the grids, the runs, the linear analysis.

:class:`CompareSettings` holds everything the comparison depends on (the report states every field);
:func:`default_compare_settings` gives the default set (``quick=False``) and the coarse test set
(``quick=True``).  :func:`default_controllers` is every built-in base controller
(:data:`flexarm.controllers.CONTROLLER_NAMES`) plus ``zvd+adrc-pd``; any other registered name (a shaper in
front of another controller, ``adrc-payload``, a controller registered by user code) is compared when named.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from math import pi

import numpy as np

from ..._validation import boolean, finite_vector, integer_at_least, physical, positive

__all__ = ["CompareSettings", "default_compare_settings", "default_controllers", "METRICS", "METRIC_LABELS",
           "METRIC_UNITS"]

#: The metrics ranked (worst joint or link of a run), in the order of the tables; lower is better for each.
METRICS = ("overshoot", "settling_time", "rms_error", "residual_vibration", "peak_torque")
METRIC_LABELS = {"overshoot": "overshoot", "settling_time": "settling time (2 %)", "rms_error": "RMS error",
                 "residual_vibration": "residual vibration", "peak_torque": "peak torque"}
METRIC_UNITS = {"overshoot": "%", "settling_time": "s", "rms_error": "rad", "residual_vibration": "m",
                "peak_torque": "N m"}


def default_controllers() -> tuple:
    """The default set: every built-in base controller (:data:`flexarm.controllers.CONTROLLER_NAMES`: the paper's
    ``pd``, ``adrc-pd``, ``adrc-npd`` and the baselines beyond it) plus the ZVD-shaped ADRC-PD ``zvd+adrc-pd``.
    """
    from ...control import composite

    return tuple(dict.fromkeys((*composite.CONTROLLER_NAMES, "zvd+adrc-pd")))


def _grid(name, values, check) -> tuple[float, ...]:
    if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
        raise ValueError(f"{name} = {values!r} must be a sequence of numbers")
    grid = tuple(sorted({round(check(f"{name}[{i}]", v), 10) for i, v in enumerate(values)}))
    if not grid:
        raise ValueError(f"{name} must not be empty")
    return grid


def _vector(name, value) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise ValueError(f"{name} = {value!r} must be a sequence of finite real numbers")
    return finite_vector(name, value, len(value))


@dataclass(frozen=True)
class CompareSettings:
    """The comparison's experiment set.

    Attributes
    ----------
    controllers : tuple of str
        Registered controller names (:func:`flexarm.controllers.controller_names`), in plotting order;
        default :func:`default_controllers`.
    speeds : tuple of float
        Maneuver speeds omega (rad/s) of the metrics-versus-speed sweep (at the smallest payload).  The time
        responses and the ranking are at the slowest and the fastest of them (default 2 and 50 rad/s, the
        paper's Figs. 4-7).
    payloads : tuple of float
        Payload increases dM_p (kg) of the plant in the metrics-versus-payload sweep, run at the slowest and
        the fastest speed; the ranking is at the smallest (nominal) and the largest (default 24.75 kg, the
        paper's) payload.
    duration : float
        Simulated time of every run (s), a whole number of steps ``dt``.
    dt : float
        RK4 step = control period (s).
    final : tuple of float
        Target joint angles a (rad) of the rest-to-rest maneuver of section 4.1; the runs start at rest at 0.
    band : float
        Settling band, fraction of the amplitude (0.02: the 2 % settling time).
    margin_points : int
        Frequency-grid points of the loop margins (:func:`flexarm.analysis.linearization.joint_loop_margins`;
        the crossovers are then polished, so a few hundred points give the margins to round-off).
    scan_theta2 : tuple of float
        theta_2 values (rad) at which the linearised sampled loop's least stable eigenvalue is computed
        (theta_1 = a_1); empty: no scan.
    figure_dpi : int
        Resolution of the PNG figures.
    quick : bool
        Coarse set (for tests).
    """

    controllers: tuple = ()
    speeds: tuple = (2.0, 3.0, 5.0, 7.5, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0)
    payloads: tuple = (0.0, 6.1875, 12.375, 18.5625, 24.75)
    duration: float = 8.0
    dt: float = 5e-4
    final: tuple = (pi / 3, pi / 4)
    band: float = 0.02
    margin_points: int = 400
    scan_theta2: tuple = tuple(float(v) for v in np.linspace(-pi, pi, 9)[:-1])
    figure_dpi: int = 110
    quick: bool = False

    def __post_init__(self):
        from ...control.composite import controller_names

        names = (self.controllers,) if isinstance(self.controllers, str) else tuple(self.controllers)
        if not names:
            names = default_controllers()
        known = controller_names()
        bad = [c for c in names if not isinstance(c, str) or c not in known]
        if bad or len(set(names)) != len(names):
            raise ValueError(f"controllers = {list(names)!r} must be distinct registered controller names; "
                             f"{'unknown: ' + ', '.join(map(repr, bad)) + '; ' if bad else ''}registered: "
                             f"{', '.join(known)}")
        object.__setattr__(self, "controllers", names)
        object.__setattr__(self, "speeds", _grid("speeds", self.speeds, positive))
        object.__setattr__(self, "payloads", _grid("payloads", self.payloads,
                                                   lambda n, v: physical(n, v, "payload_increase")))
        positive("duration", self.duration)
        positive("dt", self.dt)
        steps = round(self.duration / self.dt)
        if steps < 2 or abs(steps * self.dt - self.duration) > 1e-9 * self.duration:
            raise ValueError(f"duration = {self.duration!r} must be a whole number (>= 2) of steps dt = {self.dt!r}")
        object.__setattr__(self, "final", _vector("final", self.final))
        b = positive("band", self.band)
        if b >= 1:
            raise ValueError(f"band = {self.band!r} is out of range: must be in (0, 1)")
        integer_at_least("margin_points", self.margin_points, 100)
        object.__setattr__(self, "scan_theta2", _vector("scan_theta2", self.scan_theta2))
        integer_at_least("figure_dpi", self.figure_dpi, 30)
        boolean("quick", self.quick)

    @property
    def slow_speed(self) -> float:
        """The slowest speed: the slow maneuver of the time responses and the ranking (rad/s)."""
        return self.speeds[0]

    @property
    def fast_speed(self) -> float:
        """The fastest speed (rad/s)."""
        return self.speeds[-1]

    @property
    def nominal_payload(self) -> float:
        """The smallest payload increase (kg): the nominal plant of the ranking and the speed sweep."""
        return self.payloads[0]

    @property
    def heavy_payload(self) -> float:
        """The largest payload increase (kg)."""
        return self.payloads[-1]

    def conditions(self) -> list[tuple[float, float]]:
        """The ranking's ``(speed, payload)`` conditions: slow and fast, nominal and heavy (distinct ones)."""
        out = []
        for w in (self.slow_speed, self.fast_speed):
            for p in (self.nominal_payload, self.heavy_payload):
                if (w, p) not in out:
                    out.append((w, p))
        return out

    def replace(self, **changes) -> "CompareSettings":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}


def default_compare_settings(quick: bool = False, **changes) -> CompareSettings:
    """The default comparison (``quick=False``) or the coarse test set, with ``changes`` applied.

    Default: 8 s runs at 0.5 ms; speeds 2, 3, 5, 7.5, 10, 15, 20, 30, 40, 50 rad/s; payloads 0 to 24.75 kg in
    five steps; margins at the target, the stability scan at eight theta_2.  Quick: 4 s runs, speeds 2, 10,
    50 rad/s, payloads 0 and 24.75 kg, three theta_2, small figures.
    """
    if quick:
        base = dict(quick=True, duration=4.0, speeds=(2.0, 10.0, 50.0), payloads=(0.0, 24.75), margin_points=200,
                    scan_theta2=(-pi / 2, 0.0, pi / 2), figure_dpi=80)
    else:
        base = {}
    base.update({k: v for k, v in changes.items() if v is not None})
    return CompareSettings(**base)
