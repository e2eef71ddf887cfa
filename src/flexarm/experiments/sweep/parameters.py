"""[experiments] Sweep specs, the typed parameter table: every parameter a spec can fix, sweep or draw, and its check.

A check is ``check(label, value) -> normalised value`` and raises :class:`ValueError` naming the key (``label``),
the value and what is allowed.  :func:`parameter_table` maps every parameter name known for an arm of ``n`` joints
(controller settings of every registered controller, plant variations, trajectory, simulation, sensors and
actuators) to its :class:`Param`: section, kind (which decides whether it can be a grid axis or a Monte Carlo draw)
and check.  The spec object (:mod:`.sweepspec`) validates every table with these checks.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..._validation import integer_in, physical
from ...control.composite import MAX_SCHEDULE_POINTS as LQR_SCHEDULE_POINTS
from ...control.input_shaping import MAX_SCHEDULE_POINTS as SHAPER_SCHEDULE_POINTS
from ...control.parts import MAX_EXTENDED_STATES

__all__ = ["Param", "parameter_table"]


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
    "eso_extended_states": ("int", _int_in(1, MAX_EXTENDED_STATES)),
    "mu_resolution": ("int", _int_at_least(2)),
    "eso_discretization": ("str", _choice(("zoh", "euler"))),
    "rate_source": ("str", _choice(("td", "true"))),
    "eso_input": ("str", _choice(("applied", "commanded"))),
    "lqr_schedule": ("int", _int_in(2, LQR_SCHEDULE_POINTS)),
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
    "extended_states": ("int", _int_in(1, MAX_EXTENDED_STATES)),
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
    "shaper_schedule_points": ("int", _int_in(4, SHAPER_SCHEDULE_POINTS)),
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

