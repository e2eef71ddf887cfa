"""[experiments] Experiment specifications: TOML layout, validation, grid x Monte Carlo expansion, case ids.

Layout (every table optional; see ``docs/sweeps.md``)::

    [arm]                      # the design model (the controller is designed on it)
    case = "geared_two_link"   # a built-in case (default flexarm.cases.DEFAULT_CASE) ...
    # file = "my_arm.toml"     # ... or an arm file (relative to the spec file)
    # modes = 2                # assumed modes of the design model

    [plant]                    # fixed plant variations (the design model never sees them)
    payload = 0.0              # kg added to every tip mass (section 4.2: dM_p)
    ei_scale = 1.0             # EI of every link x factor (ei_scale_1, ei_scale_2, ... per link)
    rho_scale = 1.0            # rho of every link x factor (rho_scale_1, ... per link)
    # modes = 3                # assumed modes of the plant
    # damping_ratio = 0.0

    [controller]
    name = "adrc-npd"          # or a list: a grid axis "controller"
    eso_omega0 = 20.0          # any from_paper override, for every controller
    [controller.pd]            # overrides for one controller only
    fast = false

    [trajectory]               # the maneuver of section 4.1
    final = [1.0471975511965976, 0.7853981633974483]
    speed = 2.0                # rad/s, scalar or one per joint
    initial = [0.0, 0.0]

    [simulation]
    duration = 5.0             # s
    dt = 5e-4                  # s
    control_every = 1
    save_every = 1             # metrics use every saved sample
    band = 0.02                # settling band
    # divergence_limit = 100.0 # bound on every coordinate (default: simulate's)

    [sensors]                  # non-ideal measurements (flexarm.simulation.sensing.Sensors); all off by default
    encoder_counts = 4096      # counts per revolution (0: no quantisation)
    angle_noise = 1e-4         # rad, std of white noise on the joint angles
    deflection_noise = 1e-4    # m, std of white noise on the measured modal coordinates
    delay = 1                  # control samples
    # seed = 0                 # noise seed of every case (default: derived per case, see noise_seed)

    [actuators]                # torque limits (flexarm.simulation.actuation.Actuators); off by default
    torque_limit = 200.0       # N m: one value for every joint or a list (inf: no limit)
    torque_rate_limit = 5e3    # N m/s

    [grid]                     # the cross product of every axis
    controller = ["pd", "adrc-pd", "adrc-npd"]
    speed = "1:50:50"          # start:stop:count (inclusive, numpy.linspace)
    payload = [0, 8.25, 16.5, 24.75]

    [montecarlo]               # draws x grid points
    draws = 100
    seed = 1
    ei_scale = { dist = "normal", mean = 1.0, std = 0.05 }
    rho_scale = { dist = "lognormal", median = 1.0, sigma = 0.05 }
    payload = { dist = "uniform", low = 0.0, high = 30.0 }

    [output]
    metrics = ["overshoot", "settling_time", "rms_error"]   # default: all
    timeseries = false         # keep time series (one NetCDF file per chunk)
    decimation = 10            # keep every 10th sample
    variables = ["theta", "theta_d", "tip_deflection", "tau_s", "tau_f"]

    [execution]                # defaults for the runner; the command line wins
    workers = 2
    chunk_size = 20
    # scheduler = "tcp://127.0.0.1:8786"

Every check happens when the spec is built and raises :class:`ValueError` naming
the key, the value and what is allowed.

Cases are expanded lazily (:meth:`SweepSpec.iter_cases`): the grid is the
cross product of the axes in ``itertools.product`` order, without materialising
the axes (a ``start:stop:count`` axis of more than 100,000 values stays a lazy
:class:`LinearRange`), controller settings outermost so that a chunk reuses one
controller, and Monte Carlo draw ``k`` is drawn from
``numpy.random.default_rng(SeedSequence(seed, spawn_key=(k,)))``, so draws do
not depend on the grid, on the number of draws or on the order of execution.
A case id is a 64-bit BLAKE2 hash (16 hex digits) of the spec's fixed settings
and the case's parameters: the same case has the same id in every run, which is
how an interrupted sweep resumes.  Sensor and actuator settings enter the hash
only when they are on, so specs without ``[sensors]`` / ``[actuators]`` keep the
ids they had before those tables existed.

The measurement-noise seed of a case (:func:`noise_seed`) is ``[sensors] seed``
or a ``noise_seed`` grid value when given, and otherwise a 63-bit BLAKE2 hash of
the case's parameters *other than the controller settings* (its grid point
without the controller axis and controller overrides, plus the Monte Carlo seed
and draw index): it differs between grid points and between draws, is the same
in every run, and the controllers compared at one point see the same noise.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import math
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..._validation import integer_in, physical
from ...model.io import read_toml

__all__ = [
    "SweepSpec",
    "Case",
    "Distribution",
    "load_spec",
    "build_spec",
    "parse_values",
    "LinearRange",
    "noise_seed",
    "METRIC_NAMES",
    "TIMESERIES_VARIABLES",
    "DEFAULT_VARIABLES",
]

#: Per-joint metrics of :func:`flexarm.simulation.metrics.joint_metrics` (column ``<name>_<joint>``).
METRIC_NAMES = (
    "overshoot", "settling_time", "rms_error", "peak_deflection", "rms_deflection",
    "residual_vibration", "residual_peak", "peak_torque", "control_effort",
)
#: Variables that can be kept as time series: name -> trailing dimension.
TIMESERIES_VARIABLES = {
    "theta": "joint", "dtheta": "joint", "theta_d": "joint", "theta_d_hat": "joint", "dtheta_d_hat": "joint",
    "ddtheta_d_hat": "joint", "tau_s": "joint", "tau_f": "joint", "tip_deflection": "joint",
    "end_effector": "axis",
}
DEFAULT_VARIABLES = ("theta", "theta_d", "tip_deflection", "tau_s", "tau_f")

_SECTIONS = ("arm", "plant", "controller", "trajectory", "simulation", "sensors", "actuators", "grid", "montecarlo",
             "output", "execution")
_ARM_KEYS = ("case", "file", "modes")
_SIM_DEFAULTS = {"duration": 5.0, "dt": 5e-4, "control_every": 1, "save_every": 1, "band": 0.02}
_OUTPUT_DEFAULTS = {"metrics": list(METRIC_NAMES), "timeseries": False, "decimation": 10,
                    "variables": list(DEFAULT_VARIABLES)}
_EXECUTION_KEYS = ("workers", "scheduler", "chunk_size", "engine")
ENGINES = ("auto", "serial", "processes", "threads", "dask")
_DISTRIBUTIONS = {"uniform": ("low", "high"), "normal": ("mean", "std"), "lognormal": ("median", "sigma")}
_RESERVED_COLUMNS = ("case_id", "status", "error", "seed", "draw", "elapsed_s", "timeseries")
#: [sensors] table key -> parameter name (the noise seed is a grid axis ``noise_seed``: ``seed`` is Monte Carlo's)
_SENSOR_KEYS = {"encoder_counts": "encoder_counts", "angle_noise": "angle_noise", "deflection_noise": "deflection_noise",
                "delay": "delay", "seed": "noise_seed"}
_ACTUATOR_KEYS = ("torque_limit", "torque_rate_limit")
#: value of each setting that means "off" (the paper's ideal sensors and actuators)
_OFF = {"encoder_counts": 0, "angle_noise": 0.0, "deflection_noise": 0.0, "delay": 0, "torque_limit": math.inf,
        "torque_rate_limit": math.inf}
#: order of the sensor / actuator columns of the result table
_REALISM_ORDER = ("encoder_counts", "angle_noise", "deflection_noise", "delay", "noise_seed", "torque_limit",
                  "torque_rate_limit")


def _fmt(value) -> str:
    text = repr(value)
    return text if len(text) <= 100 else text[:97] + "..."


def _err(label: str, value, allowed: str) -> ValueError:
    return ValueError(f"{label} = {_fmt(value)} is not allowed: must be {allowed}")


# ---------------------------------------------------------------------------
# value checks: (label, value) -> normalised value, or ValueError naming all three
# ---------------------------------------------------------------------------
def _real(label, value, allowed="a real number"):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise _err(label, value, allowed)
    v = float(value)
    if not math.isfinite(v):
        raise _err(label, value, allowed)
    return v


def _positive(label, value):
    v = _real(label, value, "a finite number > 0")
    if v <= 0.0:
        raise _err(label, value, "a finite number > 0")
    return v


def _nonnegative(label, value):
    v = _real(label, value, "a finite number >= 0")
    if v < 0.0:
        raise _err(label, value, "a finite number >= 0")
    return v


def _finite(label, value):
    return _real(label, value, "a finite number")


def _unit_open(label, value):  # (0, 1]
    v = _real(label, value, "a number in (0, 1]")
    if not 0.0 < v <= 1.0:
        raise _err(label, value, "a number in (0, 1]")
    return v


def _damping(label, value):  # [0, 1)
    v = _real(label, value, "a number in [0, 1)")
    if not 0.0 <= v < 1.0:
        raise _err(label, value, "a number in [0, 1)")
    return v


def _band(label, value):  # (0, 1)
    v = _real(label, value, "a number in (0, 1)")
    if not 0.0 < v < 1.0:
        raise _err(label, value, "a number in (0, 1)")
    return v


def _dt(label, value):
    v = _real(label, value, "a time step in (0, 0.01] s")
    if not 0.0 < v <= 0.01:
        raise _err(label, value, "a time step in (0, 0.01] s")
    return v


def _int_at_least(minimum):
    allowed = f"an integer >= {minimum}"

    def check(label, value):
        if isinstance(value, bool):
            raise _err(label, value, allowed)
        if isinstance(value, (float, np.floating)) and float(value).is_integer():
            value = int(value)
        if not isinstance(value, (int, np.integer)) or value < minimum:
            raise _err(label, value, allowed)
        return int(value)

    return check


def _boolean(label, value):
    if not isinstance(value, (bool, np.bool_)):
        raise _err(label, value, "true or false")
    return bool(value)


def _choice(options):
    allowed = "one of " + ", ".join(repr(o) for o in options)

    def check(label, value):
        if value not in options:
            raise _err(label, value, allowed)
        return value

    return check


def _per_joint_or_scalar(scalar_check):
    def check(label, value):
        if isinstance(value, (list, tuple)):
            if not value:
                raise _err(label, value, "a number or a non-empty list of numbers (one per joint)")
            return [scalar_check(f"{label}[{i}]", v) for i, v in enumerate(value)]
        return scalar_check(label, value)

    return check


def _encoder_counts(label, value):
    allowed = "an integer >= 4 (counts per revolution), or 0 for no quantisation"
    if isinstance(value, bool):
        raise _err(label, value, allowed)
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        value = int(value)
    if not isinstance(value, (int, np.integer)) or not (value == 0 or value >= 4):
        raise _err(label, value, allowed)
    return int(value)


def _limit(label, value):
    """A torque (rate) limit: a number > 0, or inf for no limit."""
    allowed = "a number > 0, or inf for no limit"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise _err(label, value, allowed)
    v = float(value)
    if math.isnan(v) or v <= 0.0:
        raise _err(label, value, allowed)
    return v


def _float_list(label, value):
    if not isinstance(value, (list, tuple)) or not value:
        raise _err(label, value, "a non-empty list of numbers")
    return [_finite(f"{label}[{i}]", v) for i, v in enumerate(value)]


# ---------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Param:
    """A parameter that can be fixed, swept on the grid or drawn by Monte Carlo."""

    name: str
    section: str  # "controller" (the name), "override", "plant", "trajectory", "simulation"
    kind: str  # "float", "int", "str", "bool", "list"
    check: Callable[[str, Any], Any]
    help: str = ""

    @property
    def sweepable(self) -> bool:
        return self.kind != "list"

    @property
    def drawable(self) -> bool:
        return self.kind == "float" and self.section in ("override", "plant", "trajectory", "actuators")


def _ranged(field, low_open=False):
    """The controller builder's own range check (``flexarm._validation.RANGES[field]``), so that a spec value
    the builder would refuse is refused with the spec, before any case runs."""

    def check(label, value):
        return physical(label, value, field, low_open=low_open)

    return check


def _int_in(minimum, maximum):
    def check(label, value):
        return integer_in(label, value, minimum, maximum)

    return check


def _angle_list(label, value):
    if not isinstance(value, (list, tuple)) or not value:
        raise _err(label, value, "a non-empty list of angles (rad)")
    return [physical(f"{label}[{i}]", v, "angle") for i, v in enumerate(value)]


def _weight_list(field):
    def check(label, value):
        if not isinstance(value, (list, tuple)) or not value:
            raise _err(label, value, "a non-empty list of numbers")
        return [physical(f"{label}[{i}]", v, field) for i, v in enumerate(value)]

    return check


_OVERRIDE_PARAMS = {
    **{k: ("float", _per_joint_or_scalar(_ranged(rng))) for k, rng in (
        ("kp", "virtual_kp"), ("kd", "virtual_kd"), ("poles", "bandwidth"), ("torque_kp", "torque_kp"),
        ("torque_kd", "torque_kd"), ("delta_p", "fal_delta"), ("delta_d", "fal_delta"), ("td_r1", "td_speed"),
        ("td_h10", "td_filter"), ("td_r2", "td_speed"), ("td_h20", "td_filter"), ("eso_omega0", "bandwidth"))},
    "alpha_p": ("float", _per_joint_or_scalar(_unit_open)),
    "alpha_d": ("float", _per_joint_or_scalar(_unit_open)),
    "mu": ("float", _ranged("perturbation")),
    "rate_td_r": ("float", _ranged("td_speed")),
    "rate_td_h0": ("float", _ranged("td_filter")),
    "eso_extended_states": ("int", _int_in(1, 10)),
    "mu_resolution": ("int", _int_at_least(2)),
    "eso_discretization": ("str", _choice(("zoh", "euler"))),
    "rate_source": ("str", _choice(("td", "true"))),
    "eso_input": ("str", _choice(("applied", "commanded"))),
    "lqr_schedule": ("int", _int_in(2, 3600)),
    "fast": ("bool", _boolean),
    "boundary_layer_correction": ("bool", _boolean),
    "lqr_Q": ("list", _weight_list("lqr_Q")),
    "lqr_R": ("list", _weight_list("lqr_R")),
    "lqr_theta": ("list", _angle_list),
    "initial_theta": ("list", _angle_list),
    # the built-ins ct-lqr, adrc-bw, lqr-full (flexarm.control.computed_torque, bandwidth_adrc, full_lqr):
    # typed, so that they can be grid axes and Monte Carlo draws; the builders check them again
    **{k: ("float", _per_joint_or_scalar(_positive)) for k in ("omega_c", "omega_o", "max_torque")},
    **{k: ("float", _positive) for k in (
        "observer_ratio", "b0_scale", "observer_omega", "lqr_Q_scale", "lqr_R_scale", "max_angle_error",
        "max_rate_error", "max_deflection", "max_deflection_rate", "max_integral_error", "max_acceleration",
        "design_period")},
    "extended_states": ("int", _int_at_least(1)),
    "feedback": ("str", _choice(("pd", "npd"))),
    "joint_rates": ("str", _choice(("measured", "observer"))),
    "feedforward": ("str", _choice(("rigid", "none"))),
    "integral": ("bool", _boolean),
    # pd-strain and the input shapers "zv+NAME", "zvd+NAME", "ei+NAME" (docs/controllers.md)
    "zeta": ("float", _band),
    "strain_gain": ("float", _positive),
    "strain_mode": ("int", _int_at_least(1)),
    "shaper_frequency": ("float", _positive),
    "shaper_damping": ("float", _damping),
    "shaper_tolerance": ("float", _band),
    "shaper_mode": ("int", _int_at_least(1)),
    "shaper_configuration": ("str", _choice(("initial", "final", "mean", "scheduled"))),
    "shaper_joints": ("str", _choice(("free", "locked"))),
    "shaper_schedule_points": ("int", _int_at_least(4)),
}


def _override_names():
    from ...control.composite import _OVERRIDABLE, controller_names, controller_parameters

    declared = set(_OVERRIDABLE)
    for name in controller_names():  # every registered controller's parameters (flexarm.controllers.register)
        declared |= set(controller_parameters(name) or ())
    missing = declared - set(_OVERRIDE_PARAMS)
    # controller parameters added later are accepted and checked by the controller builder itself
    return {**_OVERRIDE_PARAMS, **{k: ("any", lambda label, v: v) for k in missing}}


def parameter_table(n_joints: int) -> dict[str, Param]:
    """Every parameter name known for an arm of ``n_joints`` joints (do not modify the returned dict)."""
    from ...control.composite import controller_names

    return _parameter_table(n_joints, controller_names())


@functools.lru_cache(maxsize=16)
def _parameter_table(n_joints: int, names: tuple) -> dict[str, Param]:
    # cached per set of registered controllers (flexarm.controllers.register adds names)
    controller_names = lambda: names  # noqa: E731
    P = Param
    table = {"controller": P("controller", "controller", "str", _choice(controller_names()), "controller scheme")}
    for name, (kind, check) in _override_names().items():
        table[name] = P(name, "override", kind if kind != "any" else "list", check, "controller parameter")
    table.update({
        "payload": P("payload", "plant", "float", _nonnegative, "kg added to every tip mass of the plant"),
        "ei_scale": P("ei_scale", "plant", "float", _positive, "factor on EI of every plant link"),
        "rho_scale": P("rho_scale", "plant", "float", _positive, "factor on rho of every plant link"),
        "modes": P("modes", "plant", "int", _int_at_least(1), "assumed modes per plant link"),
        "damping_ratio": P("damping_ratio", "plant", "float", _damping, "plant modal damping ratio"),
        "speed": P("speed", "trajectory", "float", _positive, "maneuver speed of every joint (rad/s)"),
        "duration": P("duration", "simulation", "float", _positive, "simulated time (s)"),
        "dt": P("dt", "simulation", "float", _dt, "RK4 step (s)"),
        "control_every": P("control_every", "simulation", "int", _int_at_least(1), "control period in steps"),
        "save_every": P("save_every", "simulation", "int", _int_at_least(1), "saved sample every k steps"),
        "band": P("band", "simulation", "float", _band, "settling band (fraction of the amplitude)"),
        "divergence_limit": P("divergence_limit", "simulation", "float", _positive,
                              "bound on every coordinate (default: simulate's)"),
        "encoder_counts": P("encoder_counts", "sensors", "int", _encoder_counts,
                            "encoder counts per revolution on every joint (0: no quantisation)"),
        "angle_noise": P("angle_noise", "sensors", "float", _nonnegative, "std of white noise on joint angles (rad)"),
        "deflection_noise": P("deflection_noise", "sensors", "float", _nonnegative,
                              "std of white noise on measured modal coordinates (m)"),
        "delay": P("delay", "sensors", "int", _int_at_least(0), "measurement delay (control samples)"),
        "noise_seed": P("noise_seed", "sensors", "int", _int_at_least(0), "seed of the measurement noise"),
        "torque_limit": P("torque_limit", "actuators", "float", _limit,
                          "torque saturation of every joint (N m; inf: none)"),
        "torque_rate_limit": P("torque_rate_limit", "actuators", "float", _limit,
                               "torque rate limit of every joint (N m/s; inf: none)"),
    })
    for i in range(1, n_joints + 1):
        table[f"ei_scale_{i}"] = P(f"ei_scale_{i}", "plant", "float", _positive, f"factor on EI of plant link {i}")
        table[f"rho_scale_{i}"] = P(f"rho_scale_{i}", "plant", "float", _positive, f"factor on rho of plant link {i}")
        table[f"speed_{i}"] = P(f"speed_{i}", "trajectory", "float", _positive, f"maneuver speed of joint {i}")
        table[f"final_{i}"] = P(f"final_{i}", "trajectory", "float", _finite, f"final angle of joint {i} (rad)")
        table[f"initial_{i}"] = P(f"initial_{i}", "trajectory", "float", _finite, f"initial angle of joint {i}")
    return table


def _unknown(label: str, key: str, value, allowed) -> ValueError:
    allowed = sorted(allowed)
    shown = ", ".join(allowed) if len(allowed) <= 100 else ", ".join(allowed[:100]) + ", ..."
    return ValueError(f"unknown key {label}{key} = {_fmt(value)}: allowed keys are {shown}")


# ---------------------------------------------------------------------------
# value lists: "start:stop:count", "a,b,c", lists
# ---------------------------------------------------------------------------
_RANGE = re.compile(r"^\s*([^:,]+):([^:,]+):([^:,]+)\s*$")
#: A ``start:stop:count`` axis longer than this stays lazy (:class:`LinearRange`): never built in memory.
MATERIALIZE_LIMIT = 100_000


class LinearRange(Sequence):
    """The values of ``numpy.linspace(start, stop, count)``, computed on demand (a lazy grid axis).

    Element ``i`` is ``i * step + start`` with ``step = (stop - start) / (count - 1)`` and the
    last element ``stop`` -- the same float operations as ``numpy.linspace``, so the values
    (and the case ids made of them) equal those of a materialised axis bit for bit.
    """

    def __init__(self, start: float, stop: float, count: int):
        self.start, self.stop, self.count = float(start), float(stop), int(count)
        self.step = (self.stop - self.start) / (self.count - 1) if self.count > 1 else 0.0

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(self.count))]
        if i < 0:
            i += self.count
        if not 0 <= i < self.count:
            raise IndexError(i)
        if i == self.count - 1 and self.count > 1:
            return self.stop
        return float(i * self.step + self.start)

    def __iter__(self):
        for i in range(self.count):
            yield self[i]

    def __repr__(self) -> str:
        return f"LinearRange({self.start!r}, {self.stop!r}, {self.count})"

    def to_spec(self) -> str:
        """``"start:stop:count"``, which :func:`parse_values` reads back to the same values."""
        return f"{self.start!r}:{self.stop!r}:{self.count}"


def _number(text: str):
    text = text.strip()
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        pass
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    return text


def parse_values(label: str, value) -> list:
    """Values of a grid axis: a list, a scalar, ``"start:stop:count"`` or ``"a,b,c"``.

    ``"1:50:50"`` is ``numpy.linspace(1, 50, 50)`` (both ends included); numbers
    in strings are parsed, anything else is kept as a string (controller names).
    A range of more than :data:`MATERIALIZE_LIMIT` values is returned as a lazy
    :class:`LinearRange` (same values), so counting the cases of a huge grid
    (``--dry-run``) never builds it.
    """
    if isinstance(value, str):
        m = _RANGE.match(value)
        if m:
            allowed = "'start:stop:count' with numbers start, stop and an integer count >= 1 (e.g. '1:50:50')"
            start, stop, count = (_number(g) for g in m.groups())
            if (isinstance(start, (str, bool)) or isinstance(stop, (str, bool)) or not isinstance(count, int)
                    or count < 1 or not (math.isfinite(start) and math.isfinite(stop))):
                raise _err(label, value, allowed)
            if count > 1 and start == stop:
                raise _err(label, value, allowed + " and start != stop when count > 1")
            if count > MATERIALIZE_LIMIT:
                axis = LinearRange(start, stop, count)
                if abs(axis.step) < 4 * math.ulp(max(abs(axis.start), abs(axis.stop))):
                    raise _err(label, value, allowed + f" whose {count} points are distinct floating-point numbers")
                return axis
            return [float(v) for v in np.linspace(float(start), float(stop), count)]
        if ":" in value:
            raise _err(label, value, "'start:stop:count' with numbers start, stop and an integer count >= 1 "
                                     "(e.g. '1:50:50'), or a comma-separated list")
        items = [s for s in value.split(",")]
        if any(not s.strip() for s in items):
            raise _err(label, value, "a comma-separated list of values without empty entries, or 'start:stop:count'")
        return [_number(s) for s in items]
    if isinstance(value, (list, tuple)):
        if not value:
            raise _err(label, value, "a non-empty list of values, or 'start:stop:count'")
        out = []
        for v in value:
            if isinstance(v, (list, tuple, dict)):
                raise _err(label, value, "a list of single values (numbers, strings or booleans)")
            out.append(v)
        return out
    if isinstance(value, dict):
        raise _err(label, value, "a list of values or 'start:stop:count' (distributions belong in [montecarlo])")
    return [value]


# ---------------------------------------------------------------------------
# Monte Carlo
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Distribution:
    """A Monte Carlo distribution: ``uniform(low, high)``, ``normal(mean, std)``, ``lognormal(median, sigma)``.

    ``lognormal`` draws ``median * exp(sigma * N(0, 1))`` (``sigma`` is the
    standard deviation of the logarithm).
    """

    dist: str
    a: float
    b: float

    @classmethod
    def from_dict(cls, label: str, table) -> "Distribution":
        if not isinstance(table, Mapping):
            raise _err(label, table, "a table such as { dist = \"normal\", mean = 1.0, std = 0.1 } "
                                     "(dist: uniform(low, high), normal(mean, std), lognormal(median, sigma))")
        dist = table.get("dist")
        if dist not in _DISTRIBUTIONS:
            raise _err(f"{label}.dist", dist, "one of " + ", ".join(repr(d) for d in _DISTRIBUTIONS))
        keys = _DISTRIBUTIONS[dist]
        for k in table:
            if k != "dist" and k not in keys:
                raise _unknown(f"{label}.", k, table[k], ("dist",) + keys)
        for k in keys:
            if k not in table:
                raise ValueError(f"{label}: missing key {k!r} of the {dist} distribution (needs {', '.join(keys)})")
        a = _finite(f"{label}.{keys[0]}", table[keys[0]])
        b = _finite(f"{label}.{keys[1]}", table[keys[1]])
        if dist == "uniform" and not b > a:
            raise _err(f"{label}.high", table["high"], f"> low = {a!r}")
        if dist == "normal" and b < 0:
            raise _err(f"{label}.std", table["std"], "a number >= 0")
        if dist == "lognormal":
            if a <= 0:
                raise _err(f"{label}.median", table["median"], "a number > 0")
            if b < 0:
                raise _err(f"{label}.sigma", table["sigma"], "a number >= 0")
        return cls(dist, a, b)

    @property
    def nominal(self) -> float:
        """Centre of the distribution: midpoint, mean or median."""
        return 0.5 * (self.a + self.b) if self.dist == "uniform" else self.a

    def to_dict(self) -> dict:
        k = _DISTRIBUTIONS[self.dist]
        return {"dist": self.dist, k[0]: self.a, k[1]: self.b}

    def draw(self, rng: np.random.Generator) -> float:
        if self.dist == "uniform":
            return float(rng.uniform(self.a, self.b))
        if self.dist == "normal":
            return float(self.a + self.b * rng.standard_normal())
        return float(self.a * math.exp(self.b * rng.standard_normal()))


def draw_values(seed: int, draw: int, distributions: Mapping[str, Distribution]) -> dict[str, float]:
    """The Monte Carlo values of draw ``draw`` (names drawn in sorted order)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(draw,)))
    return {name: distributions[name].draw(rng) for name in sorted(distributions)}


# ---------------------------------------------------------------------------
# the spec
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One closed-loop run: ``params`` are the swept values (plus ``seed``/``draw`` for Monte Carlo)."""

    index: int
    case_id: str
    params: dict


def _jsonable(obj):
    """``obj`` with infinite floats as the strings ``"inf"`` / ``"-inf"`` (JSON has no infinity)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else ("inf" if obj > 0 else ("-inf" if obj < 0 else obj))
    if isinstance(obj, Mapping):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


def _canonical(obj) -> str:
    # finite data (every spec without torque limits of inf) serialises exactly as it always has
    return json.dumps(_jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)


def _hash(text: str, size: int = 8) -> str:
    return hashlib.blake2b(text.encode(), digest_size=size).hexdigest()


_SECTION_ORDER = {"controller": 0, "override": 1, "plant": 2, "trajectory": 3, "simulation": 4, "sensors": 5,
                  "actuators": 6}


def noise_seed(params: Mapping, sensors: Mapping | None = None) -> int:
    """The measurement-noise seed of a case with parameters ``params``.

    ``params["noise_seed"]`` (a grid axis) or ``sensors["noise_seed"]`` (``[sensors] seed``)
    when given; otherwise the first 63 bits of a BLAKE2 hash of the case's parameters
    except the controller settings (the controller axis and controller overrides), the
    Monte Carlo ``seed`` and ``draw`` included.  So the seed differs between grid points
    and Monte Carlo draws, is the same in every run and for any number of workers, and
    the controllers compared at one grid point / draw face the same noise sequence.
    """
    if "noise_seed" in params:
        return int(params["noise_seed"])
    if sensors and "noise_seed" in sensors:
        return int(sensors["noise_seed"])
    from ...control.composite import _OVERRIDABLE

    point = {k: v for k, v in params.items() if k != "controller" and k not in _OVERRIDABLE}
    digest = hashlib.blake2b(("flexarm.sweep noise " + _canonical(point)).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big") >> 1


@dataclass(frozen=True, eq=False)
class SweepSpec:
    """A validated experiment.  Build with :func:`load_spec`, :func:`build_spec` or :meth:`from_dict`.

    Attributes
    ----------
    arm : dict
        The design model as :meth:`flexarm.FlexibleArm.to_dict` data.
    arm_source : str
        Case name or arm file it came from.
    plant, simulation, output, execution : dict
        Fixed settings (defaults filled in).
    controller : dict
        ``{"overrides": {...}, "per_controller": {name: {...}}}``.
    trajectory : dict
        ``{"final": [...], "speed": [...], "initial": [...]}``.
    grid : dict
        Axis name -> tuple of values, in iteration order (outermost first).
    draws, seed : int
        Monte Carlo draws per grid point (0: no Monte Carlo) and seed.
    distributions : dict
        Name -> :class:`Distribution`.
    sensors, actuators : dict
        Fixed ``[sensors]`` / ``[actuators]`` settings under their parameter names
        (``[sensors] seed`` is ``noise_seed``); empty when the tables are absent.
    """

    arm: dict
    arm_source: str
    n_joints: int
    plant: dict
    controller: dict
    trajectory: dict
    simulation: dict
    grid: dict
    draws: int
    seed: int
    distributions: dict
    output: dict
    execution: dict
    source: dict = field(repr=False)
    base_key: str = field(repr=False, default="")
    sensors: dict = field(default_factory=dict)
    actuators: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ building
    @classmethod
    def from_dict(cls, data: Mapping, base_dir: str | os.PathLike | None = None) -> "SweepSpec":
        """Validate a spec given as the TOML layout (module docstring) and build it."""
        from ...model.cases import CASES, DEFAULT_CASE, get_case
        from ...model.io import load_arm

        if not isinstance(data, Mapping):
            raise ValueError(f"spec must be a table of sections, got {type(data).__name__}")
        data = copy.deepcopy(dict(data))
        for key in data:
            if key not in _SECTIONS:
                raise _unknown("", key, data[key], _SECTIONS)
            if not isinstance(data[key], Mapping):
                raise _err(key, data[key], f"a table [{key}]")
        base_dir = Path(base_dir) if base_dir is not None else Path.cwd()

        # ---- arm (design model)
        arm_t = dict(data.get("arm", {}))
        for key in arm_t:
            if key not in _ARM_KEYS:
                raise _unknown("arm.", key, arm_t[key], _ARM_KEYS)
        if "case" in arm_t and "file" in arm_t:
            raise ValueError(f"arm.case = {arm_t['case']!r} and arm.file = {arm_t['file']!r}: give only one of them")
        if "file" in arm_t:
            f = arm_t["file"]
            if not isinstance(f, str):
                raise _err("arm.file", f, "the path of an arm TOML file")
            path = Path(f) if Path(f).is_absolute() else base_dir / f
            if not path.is_file():
                raise _err("arm.file", f, f"an existing arm TOML file ({path} does not exist)")
            try:
                arm = load_arm(path)
            except ValueError as exc:
                raise ValueError(f"arm.file = {f!r}: {exc}") from None
            source = str(f)
        else:
            name = arm_t.get("case", DEFAULT_CASE)
            if name not in CASES:
                raise _err("arm.case", name, "one of " + ", ".join(repr(c) for c in CASES)
                           + " (or give arm.file = an arm TOML file)")
            arm = get_case(name)
            source = name
        if "modes" in arm_t:
            arm = arm.replace(modes=_int_at_least(1)("arm.modes", arm_t["modes"]))
        n = arm.n_joints
        params = parameter_table(n)

        # ---- plant (fixed)
        plant = {}
        for key, value in dict(data.get("plant", {})).items():
            p = params.get(key)
            if p is None or p.section != "plant":
                raise _unknown("plant.", key, value, [k for k, v in params.items() if v.section == "plant"])
            plant[key] = p.check(f"plant.{key}", value)

        # ---- controller (names + fixed overrides)
        from ...control.composite import controller_names

        CONTROLLER_NAMES = controller_names()
        ctrl_t = dict(data.get("controller", {}))
        names = ctrl_t.pop("name", None)
        overrides, per_controller = {}, {}
        for key, value in ctrl_t.items():
            if key in CONTROLLER_NAMES:
                if not isinstance(value, Mapping):
                    raise _err(f"controller.{key}", value, f"a table [controller.{key}] of overrides for {key!r}")
                sub = {}
                for k2, v2 in value.items():
                    p = params.get(k2)
                    if p is None or p.section != "override":
                        raise _unknown(f"controller.{key}.", k2, v2,
                                       [k for k, v in params.items() if v.section == "override"])
                    sub[k2] = p.check(f"controller.{key}.{k2}", v2)
                per_controller[key] = sub
                continue
            p = params.get(key)
            if p is None or p.section != "override":
                raise _unknown("controller.", key, value,
                               ["name", *CONTROLLER_NAMES, *[k for k, v in params.items() if v.section == "override"]])
            overrides[key] = p.check(f"controller.{key}", value)

        # ---- trajectory
        traj_t = dict(data.get("trajectory", {}))
        kind = traj_t.pop("type", "maneuver")
        if kind != "maneuver":
            raise _err("trajectory.type", kind, "'maneuver' (the rest-to-rest maneuver of section 4.1)")
        traj = {}
        for key in traj_t:
            if key not in ("final", "speed", "initial"):
                raise _unknown("trajectory.", key, traj_t[key], ("type", "final", "speed", "initial"))
        if "final" in traj_t:
            traj["final"] = _joint_list("trajectory.final", traj_t["final"], n, _finite, scalar=False)
        elif n == 2:
            traj["final"] = [math.pi / 3, math.pi / 4]
        else:
            raise ValueError(f"trajectory.final is required for an arm of {n} joints (the default is the "
                             f"paper's two-joint [pi/3, pi/4])")
        traj["speed"] = _joint_list("trajectory.speed", traj_t.get("speed", 2.0), n, _positive, scalar=True)
        traj["initial"] = _joint_list("trajectory.initial", traj_t.get("initial", 0.0), n, _finite, scalar=True)

        # ---- simulation
        sim = dict(_SIM_DEFAULTS)
        for key, value in dict(data.get("simulation", {})).items():
            p = params.get(key)
            if p is None or p.section != "simulation":
                raise _unknown("simulation.", key, value, [*_SIM_DEFAULTS, "divergence_limit"])
            sim[key] = p.check(f"simulation.{key}", value)

        # ---- sensors and actuators (fixed; off unless given)
        sensors = {}
        for key, value in dict(data.get("sensors", {})).items():
            if key not in _SENSOR_KEYS:
                raise _unknown("sensors.", key, value, _SENSOR_KEYS)
            sensors[_SENSOR_KEYS[key]] = params[_SENSOR_KEYS[key]].check(f"sensors.{key}", value)
        actuators = {}
        for key, value in dict(data.get("actuators", {})).items():
            if key not in _ACTUATOR_KEYS:
                raise _unknown("actuators.", key, value, _ACTUATOR_KEYS)
            if isinstance(value, (list, tuple)):
                if len(value) != n:
                    raise _err(f"actuators.{key}", value, f"a number or a list of {n} numbers > 0 (one per joint)")
                actuators[key] = [_positive(f"actuators.{key}[{i}]", v) for i, v in enumerate(value)]
            else:
                actuators[key] = _limit(f"actuators.{key}", value)

        # ---- grid
        grid_t = dict(data.get("grid", {}))
        if names is not None:
            for i, nm in enumerate(parse_values("controller.name", names)):
                params["controller"].check(f"controller.name[{i}]" if not isinstance(names, str) or "," in names
                                           else "controller.name", nm)
            if "controller" in grid_t:
                raise ValueError("controller.name and grid.controller both give the controllers: use one of them")
            if isinstance(names, list) or (isinstance(names, str) and "," in names):
                grid_t = {"controller": names, **grid_t}
        else:
            names = "adrc-npd"
        if "controller" not in grid_t:
            grid_t = {"controller": [names], **grid_t}
        grid = {}
        for key, value in grid_t.items():
            p = params.get(key)
            if p is None or not p.sweepable:
                raise _unknown("grid.", key, value, [k for k, v in params.items() if v.sweepable])
            values = parse_values(f"grid.{key}", value)
            if isinstance(values, LinearRange):
                if p.kind != "float" or p.section not in ("override", "plant", "trajectory", "sensors", "actuators"):
                    raise _err(f"grid.{key}", value, f"at most {MATERIALIZE_LIMIT} values (a longer axis is only "
                                                     "possible for real-valued controller, plant, trajectory, sensor "
                                                     "or actuator parameters)")
                # a linear axis lies between its ends: checking them checks every value
                p.check(f"grid.{key}[0]", values[0])
                p.check(f"grid.{key}[{len(values) - 1}]", values[-1])
                grid[key] = values
                continue
            checked = [p.check(f"grid.{key}[{i}]", v) for i, v in enumerate(values)]
            seen = set()
            for i, v in enumerate(checked):
                if _canonical(v) in seen:
                    raise _err(f"grid.{key}[{i}]", v, "a value not already on the axis (duplicates would repeat cases)")
                seen.add(_canonical(v))
            grid[key] = tuple(checked)

        # ---- Monte Carlo
        mc_t = dict(data.get("montecarlo", {}))
        draws = mc_t.pop("draws", None)
        seed = mc_t.pop("seed", 0)
        distributions = {}
        for key, value in mc_t.items():
            p = params.get(key)
            if p is None or not p.drawable:
                raise _unknown("montecarlo.", key, value,
                               ["draws", "seed", *[k for k, v in params.items() if v.drawable]])
            distributions[key] = Distribution.from_dict(f"montecarlo.{key}", value)
        if distributions and draws is None:
            raise ValueError("montecarlo.draws is required with Monte Carlo distributions (an integer >= 1)")
        draws = 0 if draws is None else _int_at_least(1)("montecarlo.draws", draws)
        if draws and not distributions:
            raise ValueError(f"montecarlo.draws = {draws} needs at least one distribution, e.g. "
                             "montecarlo.payload = { dist = \"uniform\", low = 0.0, high = 30.0 }")
        seed = _int_at_least(0)("montecarlo.seed", seed)

        # ---- no parameter in two places
        fixed_names = {**{k: "plant" for k in plant}, **{k: "controller" for k in overrides},
                       **{k: "simulation" for k in dict(data.get("simulation", {}))},
                       **{k: "sensors" for k in sensors}, **{k: "actuators" for k in actuators}}
        for key, where in (("speed", "trajectory"),):
            if key in traj_t:
                fixed_names[key] = where
        for key in grid:
            if key in distributions:
                raise ValueError(f"{key} is both swept in [grid] and drawn in [montecarlo]: give it in one place")
        for key in list(grid) + list(distributions):
            if key in fixed_names:
                where = "grid" if key in grid else "montecarlo"
                fixed = f"[{fixed_names[key]}]" + (" (as seed)" if key == "noise_seed" else "")
                raise ValueError(f"{key} is fixed in {fixed} and varied in [{where}]: give it in one place")
            if key != "controller" and params[key].section == "override":
                for cname, sub in per_controller.items():
                    if key in sub:
                        raise ValueError(f"{key} is fixed in [controller.{cname}] and varied: give it in one place")
        # per-joint and all-joint forms of one quantity must not both vary
        for base in ("speed", "ei_scale", "rho_scale"):
            varied = set(grid) | set(distributions)
            per = [f"{base}_{i}" for i in range(1, n + 1) if f"{base}_{i}" in varied or f"{base}_{i}" in plant]
            if per and (base in varied or base in plant):
                raise ValueError(f"{base} and {', '.join(per)} both set: use either the all-joint or the per-joint form")

        # ---- output
        out = dict(_OUTPUT_DEFAULTS)
        for key, value in dict(data.get("output", {})).items():
            if key not in _OUTPUT_DEFAULTS:
                raise _unknown("output.", key, value, _OUTPUT_DEFAULTS)
            out[key] = value
        if not isinstance(out["metrics"], list) or not out["metrics"]:
            raise _err("output.metrics", out["metrics"], "a non-empty list of metric names: " + ", ".join(METRIC_NAMES))
        for i, m in enumerate(out["metrics"]):
            if m not in METRIC_NAMES:
                raise _err(f"output.metrics[{i}]", m, "one of " + ", ".join(METRIC_NAMES))
        out["metrics"] = [m for m in METRIC_NAMES if m in out["metrics"]]
        out["timeseries"] = _boolean("output.timeseries", out["timeseries"])
        out["decimation"] = _int_at_least(1)("output.decimation", out["decimation"])
        if not isinstance(out["variables"], list) or not out["variables"]:
            raise _err("output.variables", out["variables"],
                       "a non-empty list of: " + ", ".join(TIMESERIES_VARIABLES))
        for i, v in enumerate(out["variables"]):
            if v not in TIMESERIES_VARIABLES:
                raise _err(f"output.variables[{i}]", v, "one of " + ", ".join(TIMESERIES_VARIABLES))

        # ---- execution defaults
        execution = {}
        for key, value in dict(data.get("execution", {})).items():
            if key not in _EXECUTION_KEYS:
                raise _unknown("execution.", key, value, _EXECUTION_KEYS)
            execution[key] = value
        if "workers" in execution:
            execution["workers"] = _int_at_least(1)("execution.workers", execution["workers"])
        if "chunk_size" in execution:
            execution["chunk_size"] = _int_at_least(1)("execution.chunk_size", execution["chunk_size"])
        if "engine" in execution:
            _choice(ENGINES)("execution.engine", execution["engine"])
        if "scheduler" in execution and not isinstance(execution["scheduler"], str):
            raise _err("execution.scheduler", execution["scheduler"], "an address such as 'tcp://127.0.0.1:8786'")

        # grid order: controller settings outermost so chunks share controllers
        order = sorted(grid, key=lambda k: _SECTION_ORDER[params[k].section])
        grid = {k: grid[k] for k in order}
        names_in_mc_or_grid = set(grid) | set(distributions)
        for key in names_in_mc_or_grid:
            if key in _RESERVED_COLUMNS:  # pragma: no cover - no parameter has these names
                raise ValueError(f"{key} is a reserved column name")

        spec = cls(
            arm=arm.to_dict(), arm_source=source, n_joints=n, plant=plant,
            controller={"overrides": overrides, "per_controller": per_controller}, trajectory=traj,
            simulation=sim, grid=grid, draws=draws, seed=seed, distributions=distributions, output=out,
            execution=execution, source=data, sensors=sensors, actuators=actuators,
        )
        object.__setattr__(spec, "base_key", _hash(_canonical(spec.identity()), 16))
        spec._check_combinations(params)
        return spec

    def _check_combinations(self, params) -> None:
        """Checks across parameters that the per-value checks cannot make (before any run)."""
        durations = self.grid.get("duration", (self.simulation["duration"],))
        dts = self.grid.get("dt", (self.simulation["dt"],))
        for d in durations:
            for h in dts:
                steps = round(d / h)
                if steps < 1 or abs(steps * h - d) > 1e-9 * max(d, 1.0):
                    key = "grid.duration" if "duration" in self.grid else "simulation.duration"
                    raise _err(key, d, f"a positive whole number of steps dt = {h!r} s")
        for key in ("kp", "kd", "poles", "torque_kp", "torque_kd", "alpha_p", "delta_p", "alpha_d", "delta_d",
                    "td_r1", "td_h10", "td_r2", "td_h20", "eso_omega0"):
            places = [("controller." + key, self.controller["overrides"].get(key))]
            places += [(f"controller.{c}.{key}", sub.get(key)) for c, sub in self.controller["per_controller"].items()]
            for label, v in places:
                if isinstance(v, list) and len(v) != self.n_joints:
                    raise _err(label, v, f"a number or a list of {self.n_joints} numbers (one per joint)")
        from ...model.io import arm_from_dict

        arm = arm_from_dict(self.arm)
        nq = 2 * arm.n_modes
        for label, v in [("controller.lqr_Q", self.controller["overrides"].get("lqr_Q"))] + [
                (f"controller.{c}.lqr_Q", s.get("lqr_Q")) for c, s in self.controller["per_controller"].items()]:
            if v is not None and len(v) != nq:
                raise _err(label, v, f"a list of {nq} weights (2 x the design model's modal coordinates)")
        for name in ("lqr_R", "lqr_theta", "initial_theta"):
            for label, v in [(f"controller.{name}", self.controller["overrides"].get(name))] + [
                    (f"controller.{c}.{name}", s.get(name)) for c, s in self.controller["per_controller"].items()]:
                if v is not None and len(v) != self.n_joints:
                    raise _err(label, v, f"a list of {self.n_joints} numbers (one per joint)")

    # ------------------------------------------------------------------ identity
    def identity(self) -> dict:
        """The fixed settings that, with a case's parameters, determine its numbers (hashed into case ids).

        Sensor and actuator settings are included only when they are on (a setting at its "off" value,
        e.g. ``delay = 0``, is left out; ``[sensors] seed`` whenever given), so a spec without
        ``[sensors]`` / ``[actuators]`` has the identity -- and the case ids -- it had before they existed.
        """
        ident = {
            "arm": self.arm, "plant": self.plant, "controller": self.controller, "trajectory": self.trajectory,
            "simulation": self.simulation,
        }
        for name, table in (("sensors", self.sensors), ("actuators", self.actuators)):
            on = {k: v for k, v in table.items() if k not in _OFF or v != _OFF[k]}
            if on:
                ident[name] = on
        return ident

    def store_identity(self) -> dict:
        """What a result store must agree on to be resumed or extended (grid axes and draws may grow)."""
        return {
            **self.identity(), "swept": self.swept,
            "seed": self.seed if self.draws else None,
            "distributions": {k: d.to_dict() for k, d in sorted(self.distributions.items())},
            "metrics": self.output["metrics"],
            "timeseries": [self.output["variables"], self.output["decimation"]] if self.output["timeseries"] else None,
        }

    def to_dict(self) -> dict:
        """The normalised spec in the TOML layout (reloadable with :meth:`from_dict`)."""
        ctrl = dict(self.controller["overrides"])
        ctrl.update({k: dict(v) for k, v in self.controller["per_controller"].items()})
        arm = {"case": self.arm_source} if self.arm_source in _case_names() else {"file": self.arm_source}
        if "modes" in self.source.get("arm", {}):
            arm["modes"] = self.source["arm"]["modes"]
        d = {
            "arm": arm,
            "plant": dict(self.plant),
            "controller": ctrl,
            "trajectory": {k: v for k, v in self.trajectory.items()
                           if not (k == "speed" and ("speed" in self.grid or "speed" in self.distributions))},
            "simulation": {k: v for k, v in self.simulation.items() if k not in self.grid},
            "grid": {k: (v.to_spec() if isinstance(v, LinearRange) else list(v)) for k, v in self.grid.items()},
            "output": dict(self.output),
        }
        if self.sensors:
            inverse = {v: k for k, v in _SENSOR_KEYS.items()}
            d["sensors"] = {inverse[k]: v for k, v in self.sensors.items()}
        if self.actuators:
            d["actuators"] = {k: (list(v) if isinstance(v, list) else v) for k, v in self.actuators.items()}
        if self.draws:
            d["montecarlo"] = {"draws": self.draws, "seed": self.seed,
                               **{k: v.to_dict() for k, v in self.distributions.items()}}
        if self.execution:
            d["execution"] = dict(self.execution)
        return d

    def core(self) -> dict:
        """Plain data a worker needs to run cases (shipped with every chunk)."""
        return {
            "arm": self.arm, "plant": self.plant, "controller": self.controller, "trajectory": self.trajectory,
            "simulation": self.simulation, "output": self.output, "base_key": self.base_key,
            "sensors": self.sensors, "actuators": self.actuators, "realism": list(self.realism_columns()),
        }

    # ------------------------------------------------------------------ columns
    @property
    def swept(self) -> list[str]:
        """Parameter columns of the result table, in order."""
        return list(self.grid) + sorted(self.distributions)

    def realism_columns(self) -> dict[str, str]:
        """Columns of the fixed sensor / actuator settings and of the noise seed -> type (empty when all are off).

        A fixed setting appears under its name (a per-joint ``torque_limit`` list as
        ``torque_limit_1``, ``torque_limit_2``, ...); ``noise_seed`` (the seed each case
        used, :func:`noise_seed`) appears whenever measurement noise is set anywhere.
        Swept settings are parameter columns already.
        """
        params = parameter_table(self.n_joints)
        kinds = {"float": "float64", "int": "int64"}
        varied = set(self.swept)
        used = set(self.sensors) | set(self.actuators) | varied
        cols = {}
        for k in _REALISM_ORDER:
            if k in varied:
                continue
            if k == "noise_seed":
                if used & {"angle_noise", "deflection_noise", "noise_seed"}:
                    cols[k] = "int64"
                continue
            value = self.sensors.get(k, self.actuators.get(k))
            if isinstance(value, list):
                cols.update({f"{k}_{j}": "float64" for j in range(1, self.n_joints + 1)})
            elif value is not None:
                cols[k] = kinds[params[k].kind]
        return cols

    def column_types(self) -> dict[str, str]:
        """Result-table column -> ``"string"``, ``"float64"``, ``"int64"`` or ``"bool"``."""
        params = parameter_table(self.n_joints)
        kinds = {"float": "float64", "int": "int64", "str": "string", "bool": "bool"}
        cols = {"case_id": "string"}
        for k in self.swept:
            cols[k] = kinds[params[k].kind]
        cols.update(self.realism_columns())
        if self.draws:
            cols["seed"] = "int64"
            cols["draw"] = "int64"
        cols["status"] = "string"
        cols["error"] = "string"
        for m in self.output["metrics"]:
            for j in range(1, self.n_joints + 1):
                cols[f"{m}_{j}"] = "float64"
        cols["elapsed_s"] = "float64"
        if self.output["timeseries"]:
            cols["timeseries"] = "string"
        return cols

    # ------------------------------------------------------------------ expansion
    @property
    def n_grid(self) -> int:
        return math.prod(len(v) for v in self.grid.values())

    @property
    def n_cases(self) -> int:
        """Number of cases: grid points x Monte Carlo draws (computed, nothing expanded)."""
        return self.n_grid * max(self.draws, 1)

    def case_id(self, params: Mapping) -> str:
        """Stable id of a case: hash of the fixed settings and its parameters."""
        return _hash(self.base_key + _canonical(dict(params)))

    def iter_cases(self, start: int = 0) -> Iterator[Case]:
        """Yield the cases one at a time, in order (nothing is materialised)."""
        axes = list(self.grid)
        draws = range(self.draws) if self.draws else [None]
        index = 0
        for point in _product(list(self.grid.values())):
            for k in draws:
                if index >= start:
                    params = dict(zip(axes, point))
                    if k is not None:
                        params.update(draw_values(self.seed, k, self.distributions))
                        params["seed"] = self.seed
                        params["draw"] = k
                    yield Case(index, self.case_id(params), params)
                index += 1

    def __len__(self) -> int:
        return self.n_cases


def _product(axes):
    """``itertools.product(*axes)`` without materialising the axes (lazy :class:`LinearRange` axes stay lazy)."""
    if not axes:
        yield ()
        return
    if len(axes) == 1:
        for v in axes[0]:
            yield (v,)
        return
    for head in axes[0]:
        for rest in _product(axes[1:]):
            yield (head, *rest)


def _case_names():
    from ...model.cases import CASES

    return CASES


def _joint_list(label, value, n, check, scalar):
    if isinstance(value, (list, tuple)):
        if len(value) != n:
            raise _err(label, value, f"a list of {n} numbers (one per joint)")
        return [check(f"{label}[{i}]", v) for i, v in enumerate(value)]
    if not scalar:
        raise _err(label, value, f"a list of {n} numbers (one per joint)")
    return [check(label, value)] * n


# ---------------------------------------------------------------------------
# entry points
# ---------------------------------------------------------------------------
def load_spec(path) -> SweepSpec:
    """Read and validate a TOML spec (an arm file named in it is relative to the spec)."""
    path = Path(path)
    return SweepSpec.from_dict(read_toml(path, "SPEC"), base_dir=path.parent)


def build_spec(spec=None, *, case=None, controller=None, speed=None, payload=None, duration=None, dt=None,
               grid=None, draws=None, seed=None, montecarlo=None, timeseries=None, decimation=None,
               metrics=None, angle_noise=None, deflection_noise=None, encoder_counts=None, delay=None,
               torque_limit=None, torque_rate_limit=None, plant_modes=None) -> SweepSpec:
    """The command line's spec: an optional TOML file (path or dict) with the options applied on top.

    ``controller``, ``speed``, ``payload``, the sensor and actuator options
    (``angle_noise``, ``deflection_noise``, ``encoder_counts``, ``delay``,
    ``torque_limit``, ``torque_rate_limit``: one value for every joint per case),
    ``plant_modes`` (the grid axis ``modes``) and every ``grid`` entry become grid
    axes (a value list: ``"pd,adrc-npd"``, ``"1:50:50"``, ``[0, 8.25]``);
    ``duration``/``dt`` are fixed simulation settings; ``case`` is a built-in
    case name or an arm TOML file; ``montecarlo`` maps names to distribution tables.
    """
    base_dir = None
    if spec is None:
        data = {}
    elif isinstance(spec, Mapping):
        data = copy.deepcopy(dict(spec))
    else:
        path = Path(spec)
        data = read_toml(path, "SPEC")
        base_dir = path.parent

    def table(name):
        t = data.setdefault(name, {})
        if not isinstance(t, dict):
            raise _err(name, t, f"a table [{name}]")
        return t

    if case is not None:
        arm = table("arm")
        arm.pop("case", None)
        arm.pop("file", None)
        if str(case).endswith(".toml"):
            arm["file"] = str(Path(case).resolve())
        else:
            arm["case"] = case
    axes = dict(grid or {})
    if controller is not None:
        axes["controller"] = controller
        table("controller").pop("name", None)
    if speed is not None:
        axes["speed"] = speed
    if payload is not None:
        axes["payload"] = payload
    for key, value in (("angle_noise", angle_noise), ("deflection_noise", deflection_noise),
                       ("encoder_counts", encoder_counts), ("delay", delay), ("torque_limit", torque_limit),
                       ("torque_rate_limit", torque_rate_limit), ("modes", plant_modes)):
        if value is not None:
            axes[key] = value
    if axes:
        g = table("grid")
        for key, value in axes.items():
            g[key] = value
            # an axis given on the command line replaces a fixed value of the file
            for section in ("plant", "simulation", "montecarlo", "actuators"):
                if isinstance(data.get(section), dict):
                    data[section].pop(key, None)
            if isinstance(data.get("sensors"), dict):
                data["sensors"].pop("seed" if key == "noise_seed" else key, None)
            if key == "speed" and isinstance(data.get("trajectory"), dict):
                data["trajectory"].pop("speed", None)
            if isinstance(data.get("controller"), dict) and key != "controller":
                data["controller"].pop(key, None)
    for key, value in (("duration", duration), ("dt", dt)):
        if value is not None:
            table("simulation")[key] = value
            if isinstance(data.get("grid"), dict):
                data["grid"].pop(key, None)
    if montecarlo:
        mc = table("montecarlo")
        for key, value in montecarlo.items():
            mc[key] = value
            if isinstance(data.get("grid"), dict):
                data["grid"].pop(key, None)
            if isinstance(data.get("plant"), dict):
                data["plant"].pop(key, None)
    if draws is not None:
        table("montecarlo")["draws"] = draws
    if seed is not None:
        table("montecarlo")["seed"] = seed
    if timeseries is not None:
        table("output")["timeseries"] = timeseries
    if decimation is not None:
        table("output")["decimation"] = decimation
    if metrics is not None:
        table("output")["metrics"] = metrics
    return SweepSpec.from_dict(data, base_dir=base_dir)
