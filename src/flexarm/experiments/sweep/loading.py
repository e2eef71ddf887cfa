"""[experiments] Sweep specs, loading: a TOML spec file (:func:`load_spec`) and the command line's spec (:func:`build_spec`).

Both end in :meth:`flexarm.experiments.sweep.sweepspec.SweepSpec.from_dict`, which checks everything; here only
the command-line options are merged into the tables (an option given on the command line replaces the value of
the file).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from pathlib import Path

from ...model.io import read_toml
from .parameters import _err
from .sweepspec import SweepSpec

__all__ = ["load_spec", "build_spec"]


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
