"""Command-line interface: ``flexarm analyze | simulate | reproduce | sweep | results``."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

__all__ = ["main"]


def _load_arm(spec: str | None, modes: int | None = None, payload: float | None = None):
    from .cases import CASES, DEFAULT_CASE, get_case
    from .io import load_arm

    spec = spec or DEFAULT_CASE
    if spec in CASES:
        arm = get_case(spec)
    elif Path(spec).suffix == ".toml":
        if not Path(spec).is_file():
            raise ValueError(f"arm file {spec!r} does not exist")
        arm = load_arm(spec)
    else:
        raise ValueError(f"CASE = {spec!r} is neither a built-in case ({', '.join(CASES)}) nor a .toml arm file")
    if modes is not None:
        arm = arm.replace(modes=modes)
    if payload:
        arm = arm.with_payload_increase(payload)
    return arm


def _cmd_analyze(args) -> int:
    from .analysis import analyze_arm, format_analysis

    arm = _load_arm(args.case, args.modes)
    report = analyze_arm(arm, resolution=args.resolution)
    text = format_analysis(report)
    if args.controller:
        from .analysis import analyze_controller, format_controller_analysis
        from .controllers import from_paper

        report["controller"] = analyze_controller(from_paper(args.controller, arm, mu_resolution=args.resolution))
        text += "\n" + format_controller_analysis(report["controller"])
    print(json.dumps(report, indent=2) if args.json else text)
    return 0


_EXPERIMENT_KEYS = {"case", "arm", "controller", "speed", "final", "payload", "duration", "dt", "control_every",
                    "plant_modes", "output", "controller_parameters", "sensors", "actuators"}
_SENSOR_KEYS = ("encoder_counts", "angle_noise", "deflection_noise", "delay", "seed")
_ACTUATOR_KEYS = ("torque_limit", "torque_rate_limit")


def _table(exp: dict, name: str, allowed) -> dict:
    """The ``[name]`` table of an experiment file, checked against ``allowed`` keys."""
    table = exp.get(name, {})
    if not isinstance(table, dict):
        raise ValueError(f"[{name}] in the experiment file must be a table, got {table!r}")
    unknown = set(table) - set(allowed)
    if unknown:
        raise ValueError(f"unknown key(s) {sorted(unknown)} in [{name}]: allowed are {list(allowed)}")
    return dict(table)


def _per_joint_option(name: str, text):
    """``"5"`` -> 5.0, ``"5,3"`` -> (5.0, 3.0) (per-joint limits on the command line)."""
    if text is None or not isinstance(text, str):
        return text
    try:
        parts = [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"--{name.replace('_', '-')} = {text!r} must be a number or comma-separated numbers "
                         "(one per joint), each > 0") from None
    return parts[0] if len(parts) == 1 else tuple(parts)


def _experiment_from_toml(path: str) -> dict:
    from .io import read_toml

    data = read_toml(path, "experiment file")
    unknown = set(data) - _EXPERIMENT_KEYS
    if unknown:
        raise ValueError(f"unknown key(s) {sorted(unknown)} in {path}: allowed are {sorted(_EXPERIMENT_KEYS)}")
    return data


def _cmd_simulate(args) -> int:
    from math import pi

    from . import controllers, trajectories
    from .actuation import Actuators
    from .sensing import Sensors
    from .simulation import SimulationDiverged, simulate

    exp = _experiment_from_toml(args.experiment) if args.experiment else {}
    get = lambda key, default: exp.get(key, default) if getattr(args, key, None) is None else getattr(args, key)  # noqa: E731
    from .cases import DEFAULT_CASE

    arm_spec = args.arm or exp.get("arm") or args.case or exp.get("case") or DEFAULT_CASE
    arm = _load_arm(arm_spec)
    payload = float(get("payload", 0.0))
    plant_modes = get("plant_modes", None)
    plant = arm.with_payload_increase(payload) if payload else arm
    if plant_modes is not None:
        plant = plant.replace(modes=int(plant_modes))
    name = get("controller", "adrc-npd")
    overrides = dict(exp.get("controller_parameters", {}))
    for item in args.set or []:
        if "=" not in item:
            raise ValueError(f"--set {item!r} must look like NAME=VALUE")
        key, value = item.split("=", 1)
        overrides[key] = json.loads(value)
    ctrl = controllers.from_paper(name, arm, **overrides)
    sens = _table(exp, "sensors", _SENSOR_KEYS)
    for key in _SENSOR_KEYS:
        if getattr(args, key, None) is not None:
            sens[key] = getattr(args, key)
    act = _table(exp, "actuators", _ACTUATOR_KEYS)
    for key in _ACTUATOR_KEYS:
        if getattr(args, key, None) is not None:
            act[key] = _per_joint_option(key, getattr(args, key))
    act = {k: (tuple(v) if isinstance(v, list) else v) for k, v in act.items()}
    sensors, actuators = Sensors(**sens), Actuators(**act)
    n = arm.n_joints
    speed = get("speed", 2.0)
    final = get("final", None)
    if final is None:
        final = [pi / 3, pi / 4] if n == 2 else [pi / 4] * n
    traj = trajectories.Maneuver(final=final, speed=speed if not np.isscalar(speed) else [speed] * n)
    duration = float(get("duration", 6.0))
    dt = float(get("dt", 5e-4))
    status = "ok"
    error = None
    # first run after installing: compile the simulator with a notice and progress on stderr (flexarm.compilation)
    from .compilation import compile_simulator

    compile_simulator(workers=min(2, os.cpu_count() or 1), progress=True)
    try:
        res = simulate(arm, ctrl, traj, duration=duration, dt=dt, plant=plant, control_every=int(get("control_every", 1)),
                       sensors=sensors, actuators=actuators)
    except SimulationDiverged as exc:
        res, status, error = exc.partial, "diverged", str(exc)
    metrics = res.metrics()
    output = get("output", None)
    if output:
        res.save(output)
    if args.json:
        clean = [{k: (v if not isinstance(v, float) or np.isfinite(v) else None) for k, v in m.items()} for m in metrics]
        print(json.dumps({"controller": name, "status": status, "error": error, "metrics": clean}, indent=2,
                         default=float, allow_nan=False))
    else:
        print(f"{name} on {arm_spec} (payload +{payload:g} kg), maneuver speed {speed} rad/s, {duration:g} s, dt {dt:g} s")
        if error:
            print(f"DIVERGED: {error}")
        keys = ["overshoot", "settling_time", "rms_error", "peak_deflection", "residual_vibration", "peak_torque"]
        units = ["%", "s", "rad", "m", "m", "N m"]
        print("joint " + "".join(f"{k + ' [' + u + ']':>26s}" for k, u in zip(keys, units)))
        for m in metrics:
            print(f"{m['joint']:>5d} " + "".join(f"{m[k]:>26.5g}" for k in keys))
        if output:
            print(f"time series written to {output}")
    return 0 if status == "ok" else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flexarm", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("analyze", help="modes, natural frequencies, perturbation parameter mu, fast subsystem")
    from .cases import DEFAULT_CASE

    p.add_argument("case", nargs="?", default=DEFAULT_CASE,
                   help=f"built-in case name or ARM.toml (default {DEFAULT_CASE}; liu2018: the paper's stated arm)")
    p.add_argument("--modes", type=int, default=None, help="assumed modes per link (overrides the case)")
    p.add_argument("--resolution", type=int, default=None, help="grid points per joint for mu (default 73)")
    p.add_argument("--controller", default=None, choices=["pd", "adrc-pd", "adrc-npd"],
                   help="also analyse this controller: gains, bandwidths, K_f, linearised closed-loop stability "
                        "and the gain/phase/vector margins of each joint loop (broken at its actuator)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=_cmd_analyze)

    p = sub.add_parser("simulate", help="closed-loop simulation of one controller; prints the metrics table",
                       description="Simulate the composite controller on an arm following the paper's maneuver "
                                   "(section 4.1) and print per-joint metrics. Exit status 1 if the run diverged.")
    p.add_argument("experiment", nargs="?", default=None,
                   help="optional TOML experiment file (keys: case, arm, controller, speed, final, payload, duration, "
                        "dt, control_every, plant_modes, output, [controller_parameters], [sensors], [actuators]); "
                        "options override it")
    p.add_argument("--case", default=None, help=f"built-in case (default {DEFAULT_CASE})")
    p.add_argument("--arm", default=None, help="ARM.toml instead of a built-in case")
    p.add_argument("--controller", default=None, choices=["pd", "adrc-pd", "adrc-npd"], help="default adrc-npd")
    p.add_argument("--speed", type=float, default=None, help="maneuver speed omega (rad/s), default 2")
    p.add_argument("--payload", type=float, default=None, help="payload increase dM_p of the plant (kg), default 0")
    p.add_argument("--plant-modes", dest="plant_modes", type=int, default=None,
                   help="modes per link of the plant (default: as the design model)")
    p.add_argument("--duration", type=float, default=None, help="simulated time (s), default 6")
    p.add_argument("--dt", type=float, default=None, help="RK4 step (s), default 0.0005")
    p.add_argument("--control-every", dest="control_every", type=int, default=None,
                   help="control period in RK4 steps (default 1)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="controller parameter override, JSON value (e.g. --set eso_omega0=10); repeatable")
    g = p.add_argument_group("sensors (flexarm.sensing; default ideal)")
    g.add_argument("--encoder-counts", dest="encoder_counts", type=int, default=None,
                   help="encoder counts per revolution on the joint angles (>= 4)")
    g.add_argument("--angle-noise", dest="angle_noise", type=float, default=None,
                   help="std of white noise on the measured joint angles (rad)")
    g.add_argument("--deflection-noise", dest="deflection_noise", type=float, default=None,
                   help="std of white noise on the measured modal deflections (m)")
    g.add_argument("--delay", type=int, default=None, help="measurement delay in control samples")
    g.add_argument("--seed", type=int, default=None, help="seed of the sensor noise (default 0)")
    g = p.add_argument_group("actuators (flexarm.actuation; default unlimited)")
    g.add_argument("--torque-limit", dest="torque_limit", default=None, metavar="TAU[,TAU...]",
                   help="torque saturation (N m), one value or one per joint")
    g.add_argument("--torque-rate-limit", dest="torque_rate_limit", default=None, metavar="R[,R...]",
                   help="torque rate limit (N m/s), one value or one per joint")
    p.add_argument("--output", default=None, help="write the time series to run.csv or run.nc")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_simulate)

    from .reproduce.cli import add_parser as add_reproduce
    from .sweep.cli import add_parsers as add_sweep

    add_reproduce(sub)
    add_sweep(sub)
    return parser


def run_parser(parser: argparse.ArgumentParser, argv=None, name: str | None = None) -> int:
    """Parse ``argv`` and run the chosen command; a ``ValueError`` becomes a one-line error and exit status 2."""
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:
        print(f"flexarm {name or args.command}: error: {exc}", file=sys.stderr)
        return 2


def main(argv=None) -> int:
    return run_parser(build_parser(), argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
