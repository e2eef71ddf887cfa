"""[cli, on top of every stage] Command-line interface: ``flexarm analyze | simulate | reproduce | compare | sweep | results | tune``.

Exit status (:data:`EXIT_CODES`, also in ``docs/reliability.md``): 0 success; 1 the work ran but
failed (``simulate``: the run diverged; ``sweep``: chunks lost to worker failures); 2
invalid input -- a bad option or value, a malformed or unreadable input file, an output
path that cannot be written (checked before any work); 3 an I/O error during the work
(e.g. disk full), with the file named; 4 the sweep store is locked by another running
sweep; 130 / 143 interrupted by SIGINT (Ctrl-C) / SIGTERM.  Every error is one line on
stderr, ``flexarm COMMAND: error: ...``, never a traceback.
"""

from __future__ import annotations

from ._startup import interrupted_exit
from ._startup import quiet_interrupt as _quiet_interrupt

with _quiet_interrupt():  # Ctrl-C while the command line loads: exit 130 (flexarm._startup)
    import argparse
    import functools
    import json
    import os
    import sys
    import tempfile
    import warnings
    from pathlib import Path

    import numpy as np

from .experiments._cli import (EXIT_CODES, ArgumentParser, CommandParser, check_output_dir,  # noqa: E402
                               check_output_file, run_parser)

__all__ = ["main", "run_parser", "ArgumentParser", "EXIT_CODES", "check_output_file", "check_output_dir"]

def _load_arm(spec: str | None, modes: int | None = None, payload: float | None = None):
    from .model.cases import CASES, DEFAULT_CASE, get_case
    from .model.io import load_arm

    spec = spec or DEFAULT_CASE
    if not isinstance(spec, str):
        raise ValueError(f"CASE = {spec!r} is not allowed: must be a built-in case name ({', '.join(CASES)}) or the "
                         "path of an ARM.toml file")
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
    from .analysis.summary import analyze_arm, format_analysis

    arm = _load_arm(args.case, args.modes)
    ctrl = None
    if args.controller is not None:  # the controller is built (its settings checked) before the analysis starts
        from .control.composite import build, check_resolution, controller_names, controller_parameters

        if args.controller not in controller_names():
            raise ValueError(f"--controller {args.controller!r} is not a registered controller: one of "
                             f"{', '.join(controller_names())}")
        if args.resolution is not None:  # checked before the build (not every controller takes mu_resolution)
            check_resolution("--resolution", args.resolution, arm.n_joints)
        accepted = controller_parameters(args.controller)
        extra = {"mu_resolution": args.resolution} if accepted is None or "mu_resolution" in accepted else {}
        extra = {k: v for k, v in extra.items() if v is not None}
        ctrl = build(args.controller, arm, **extra)
    report = analyze_arm(arm, resolution=args.resolution)
    text = format_analysis(report)
    if ctrl is not None:
        from .analysis.summary import analyze_controller, format_controller_analysis

        report["controller"] = analyze_controller(ctrl)
        text += "\n" + format_controller_analysis(report["controller"])
    print(json.dumps(report, indent=2) if args.json else text)
    return 0


_EXPERIMENT_KEYS = {"case", "arm", "controller", "speed", "final", "payload", "duration", "dt", "control_every", "save_every",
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


def _experiment_value(key: str, value):
    """Check one top-level value of an experiment file (the file's key names the field)."""
    from ._validation import integer_at_least, physical, positive, real

    label = f"{key} (experiment file)"
    if key in ("case", "arm", "controller", "output"):
        if not isinstance(value, str):
            raise ValueError(f"{label} = {value!r} is not allowed: must be a string")
        if key == "controller":
            from .control.composite import controller_names
            from ._validation import choice

            choice(label, value, controller_names())
    elif key in ("speed", "final"):
        items = value if isinstance(value, list) else [value]
        if key == "final" and not isinstance(value, list):
            raise ValueError(f"{label} = {value!r} is not allowed: must be a list of angles (rad), one per joint")
        for i, v in enumerate(items):
            (positive if key == "speed" else real)(f"{label}[{i}]" if isinstance(value, list) else label, v)
    elif key == "payload":
        physical(label, value, "payload_increase")
    elif key in ("duration", "dt"):
        positive(label, value)
    elif key in ("control_every", "save_every", "plant_modes"):
        integer_at_least(label, value, 1)
    elif key in ("controller_parameters", "sensors", "actuators"):
        if not isinstance(value, dict):
            raise ValueError(f"[{key}] in the experiment file must be a table, got {value!r}")
    return value


def _design_layout(data: dict, path) -> dict:
    """A design file (``[arm]`` case/file, ``[controller]`` name + parameters: ``flexarm tune``'s design.toml,
    also a sweep spec) in the experiment-file keys (``case``/``arm``, ``controller``, ``[controller_parameters]``)."""
    data = dict(data)
    arm = data.get("arm")
    if isinstance(arm, dict):
        unknown = set(arm) - {"case", "file"}
        if unknown or len(arm) != 1:
            raise ValueError(f"[arm] in {path} must give one of case = NAME or file = ARM.toml, got {sorted(arm)}")
        data.pop("arm")
        if "case" in arm:
            data["case"] = arm["case"]
        else:
            f = Path(arm["file"])
            data["arm"] = str(f if f.is_absolute() else Path(path).parent / f)
    ctrl = data.get("controller")
    if isinstance(ctrl, dict):
        ctrl = dict(ctrl)
        if "name" not in ctrl:
            raise ValueError(f"[controller] in {path} must give name = a registered controller")
        data["controller"] = ctrl.pop("name")
        data["controller_parameters"] = {**ctrl, **dict(data.get("controller_parameters", {}))}
    return data


def _experiment_from_toml(path: str) -> dict:
    from .model.io import read_toml

    data = _design_layout(read_toml(path, "experiment file"), path)
    unknown = set(data) - _EXPERIMENT_KEYS
    if unknown:
        raise ValueError(f"unknown key(s) {sorted(unknown)} in {path}: allowed are {sorted(_EXPERIMENT_KEYS)}")
    for key, value in data.items():
        try:
            _experiment_value(key, value)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
    return data


def _check_run(duration, dt, control_every, save_every, sensors, plant, arm, overrides) -> None:
    """The simulator's run-size checks (:func:`flexarm.simulation.check_run_settings`), before any work."""
    from ._validation import integer_at_least, positive
    from .simulation.loop import check_run_settings, run_memory_bytes

    duration, dt = positive("duration", duration), positive("dt", dt)
    if dt > 0.01:
        raise ValueError(f"dt = {dt!r} is out of range: must be in (0, 0.01] s for RK4 on a flexible arm")
    control_every = integer_at_least("control_every", control_every, 1)
    save_every = integer_at_least("save_every", save_every, 1)
    n_steps = int(round(duration / dt))
    if n_steps < 1 or abs(n_steps * dt - duration) > 1e-9 * max(duration, 1.0):
        raise ValueError(f"duration = {duration!r} must be a positive whole number of steps dt = {dt!r}")
    ext = overrides.get("eso_extended_states", 1)
    ne = 2 + (ext if isinstance(ext, int) and not isinstance(ext, bool) and ext > 0 else 1)
    check_run_settings(duration, dt, n_steps, control_every, save_every, sensors.delay, run_memory_bytes(
        n_steps, control_every, save_every, arm.n_joints, plant.n_coordinates, arm.n_modes, ne,
        noise=sensors.angle_noise > 0 or sensors.deflection_noise > 0))


def _set_overrides(items) -> dict:
    """``--set NAME=VALUE`` items as a dict; VALUE is JSON (``5``, ``[4, 4]``, ``"td"``, ``true``)."""
    out = {}
    for item in items or []:
        if "=" not in item or not item.split("=", 1)[0].strip():
            raise ValueError(f"--set {item!r} must look like NAME=VALUE, e.g. --set eso_omega0=10")
        key, value = item.split("=", 1)
        key = key.strip()
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--set {key}: VALUE {value!r} is not valid JSON ({exc.msg}); write numbers as 10 or "
                             f"[4, 4], strings in double quotes ('\"td\"'), booleans as true / false") from None
    return out


def _cmd_simulate(args) -> int:
    from math import pi

    from .control import composite as controllers
    from .control import trajectories
    from .simulation.actuation import Actuators
    from .simulation.sensing import Sensors
    from .simulation.loop import SimulationDiverged, simulate

    exp = _experiment_from_toml(args.experiment) if args.experiment else {}
    get = lambda key, default: exp.get(key, default) if getattr(args, key, None) is None else getattr(args, key)  # noqa: E731
    from .model.cases import DEFAULT_CASE

    output = get("output", None)
    if output:
        check_output_file("--output", output, (".nc", ".csv"))
    arm_spec = args.arm or exp.get("arm") or args.case or exp.get("case") or DEFAULT_CASE
    arm = _load_arm(arm_spec)
    payload = get("payload", 0.0)
    from ._validation import physical

    payload = physical("--payload", payload, "payload_increase")
    plant_modes = get("plant_modes", None)
    plant = arm.with_payload_increase(payload) if payload else arm
    if plant_modes is not None:
        plant = plant.replace(modes=plant_modes)
    name = get("controller", "adrc-npd")
    overrides = dict(exp.get("controller_parameters", {}))
    overrides.update(_set_overrides(args.set))
    if name not in controllers.controller_names():
        raise ValueError(f"--controller = {name!r} is not a registered controller: must be one of "
                         f"{', '.join(controllers.controller_names())}")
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
    actuators.arrays(n)  # per-joint limits of the right length
    speed = get("speed", 2.0)
    final = get("final", None)
    if final is None:
        final = [pi / 3, pi / 4] if n == 2 else [pi / 4] * n
    traj = trajectories.Maneuver(final=final, speed=speed if isinstance(speed, list) else [speed] * n)
    duration = get("duration", 6.0)
    dt = get("dt", 5e-4)
    save_every = get("save_every", 1)
    _check_run(duration, dt, get("control_every", 1), save_every, sensors, plant, arm, overrides)  # before the work
    ctrl = controllers.build(name, arm, **overrides)
    status = "ok"
    error = None
    # first run after installing: compile the simulator with a notice and progress on stderr
    from .simulation.compilation import compile_simulator

    compile_simulator(arm, [ctrl], workers=1, progress=True)
    try:
        res = simulate(arm, ctrl, traj, duration=duration, dt=dt, plant=plant, control_every=get("control_every", 1),
                       save_every=save_every, sensors=sensors, actuators=actuators)
    except SimulationDiverged as exc:
        res, status, error = exc.partial, "diverged", str(exc)
    metrics = res.metrics()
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


def _controller_names():
    from .control.composite import controller_names

    return controller_names()


class _CommandOnly:
    """The sub-parser collection of :func:`build_parser` when one command is asked for: that command's parser is
    built with its options; every other one only registered (name and help: ``flexarm --help`` and argparse's
    invalid-choice message are unchanged), its options dropped (:class:`_Dropped`)."""

    def __init__(self, sub, command):
        self._sub, self._command = sub, command

    def add_parser(self, name, **kwargs):
        if name == self._command:
            return self._sub.add_parser(name, **kwargs)
        self._sub.add_parser(name, help=kwargs.get("help"), add_help=False)
        return _Dropped()


class _Dropped:
    """Stands for the parser of a command that will not run: accepts and ignores every call (``add_argument``,
    ``add_argument_group``, ``set_defaults``, ...)."""

    def __getattr__(self, name):
        return self._ignore

    def _ignore(self, *args, **kwargs):
        return self


#: The commands of :func:`build_parser` (a name not here makes :func:`main` build every command's parser).
COMMANDS = ("analyze", "simulate", "reproduce", "compare", "sweep", "results", "tune")


def _command_of(argv):
    """The command word of ``argv`` (the first argument that is not an option) if it is one of :data:`COMMANDS`."""
    for token in sys.argv[1:] if argv is None else argv:
        if not str(token).startswith("-"):
            return token if token in COMMANDS else None
    return None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``flexarm`` parser; ``command``: build only that command's options (the others are listed, without
    theirs), which is what :func:`main` runs: building every command's ~120 options took ~6 ms per call."""
    parser = CommandParser(prog="flexarm", description=__doc__.split("\n\n")[0],
                            epilog="Exit status: 0 ok, 1 run diverged / chunks lost, 2 invalid input, 3 I/O error, "
                                   "4 sweep store locked, 130 Ctrl-C, 143 SIGTERM (docs/reliability.md).")
    # not required=True: argparse would then report a missing command before an unknown option ("flexarm --nonsense"
    # said "the following arguments are required: command"); run_parser asks for the command itself
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)
    if command is not None:
        sub = _CommandOnly(sub, command)
    p = sub.add_parser("analyze", help="modes, natural frequencies, perturbation parameter mu, fast subsystem")
    from .model.cases import DEFAULT_CASE

    p.add_argument("case", nargs="?", default=DEFAULT_CASE,
                   help=f"built-in case name or ARM.toml (default {DEFAULT_CASE}; liu2018: the paper's stated arm)")
    p.add_argument("--modes", type=int, default=None, help="assumed modes per link (overrides the case)")
    p.add_argument("--resolution", type=int, default=None, help="grid points per joint for mu (default 73)")
    p.add_argument("--controller", default=None, metavar="NAME",
                   help="also analyse this registered controller (" + ", ".join(_controller_names()) + "): "
                        "gains, bandwidths, K_f, linearised closed-loop stability and the gain/phase/vector margins "
                        "of each joint loop (broken at its actuator); for controllers other than the paper's, the "
                        "sampled-data loop linearised from its parts")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=_cmd_analyze)

    p = sub.add_parser("simulate", help="closed-loop simulation of one controller; prints the metrics table",
                       description="Simulate the composite controller on an arm following the paper's maneuver "
                                   "(section 4.1) and print per-joint metrics. Exit status 1 if the run diverged.")
    p.add_argument("experiment", nargs="?", default=None,
                   help="optional TOML experiment file (keys: case, arm, controller, speed, final, payload, duration, "
                        "dt, control_every, save_every, plant_modes, output, [controller_parameters], [sensors], "
                        "[actuators]); "
                        "options override it")
    p.add_argument("--case", default=None, help=f"built-in case (default {DEFAULT_CASE})")
    p.add_argument("--arm", default=None, help="ARM.toml instead of a built-in case")
    p.add_argument("--controller", default=None, metavar="NAME",
                   help="registered controller (" + ", ".join(_controller_names()) + "), default adrc-npd")
    p.add_argument("--speed", type=float, default=None, help="maneuver speed omega (rad/s), default 2")
    p.add_argument("--payload", type=float, default=None, help="payload increase dM_p of the plant (kg), default 0")
    p.add_argument("--plant-modes", dest="plant_modes", type=int, default=None,
                   help="modes per link of the plant (default: as the design model)")
    p.add_argument("--duration", type=float, default=None, help="simulated time (s), default 6")
    p.add_argument("--dt", type=float, default=None, help="RK4 step (s), default 0.0005")
    p.add_argument("--control-every", dest="control_every", type=int, default=None,
                   help="control period in RK4 steps (default 1)")
    p.add_argument("--save-every", dest="save_every", type=int, default=None, metavar="K",
                   help="keep every K-th step in the output and the metrics (default 1; for long runs)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="controller parameter override, JSON value (e.g. --set eso_omega0=10); repeatable")
    g = p.add_argument_group("sensors (flexarm.simulation.sensing; default ideal)")
    g.add_argument("--encoder-counts", dest="encoder_counts", type=int, default=None,
                   help="encoder counts per revolution on the joint angles (>= 4)")
    g.add_argument("--angle-noise", dest="angle_noise", type=float, default=None,
                   help="std of white noise on the measured joint angles (rad)")
    g.add_argument("--deflection-noise", dest="deflection_noise", type=float, default=None,
                   help="std of white noise on the measured modal deflections (m)")
    g.add_argument("--delay", type=int, default=None, help="measurement delay in control samples")
    g.add_argument("--seed", type=int, default=None, help="seed of the sensor noise (default 0)")
    g = p.add_argument_group("actuators (flexarm.simulation.actuation; default unlimited)")
    g.add_argument("--torque-limit", dest="torque_limit", default=None, metavar="TAU[,TAU...]",
                   help="torque saturation (N m), one value or one per joint")
    g.add_argument("--torque-rate-limit", dest="torque_rate_limit", default=None, metavar="R[,R...]",
                   help="torque rate limit (N m/s), one value or one per joint")
    p.add_argument("--output", default=None, help="write the time series to run.csv or run.nc")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_simulate)

    from .report.compare.cli import add_parser as add_compare
    from .report.reproduction.cli import add_parser as add_reproduce
    from .experiments.sweep.cli import add_parsers as add_sweep
    from .experiments.tune.cli import add_parser as add_tune
    from .report.tuning import write_tuning_report

    add_reproduce(sub)
    add_compare(sub)
    add_sweep(sub)
    add_tune(sub, report_writer=write_tuning_report)
    return parser


def _parser(command):
    """:func:`build_parser` of ``command``, built once per process for the controllers registered now (an
    ``argparse`` parser keeps no state between ``parse_args`` calls)."""
    return _parser_for(command, tuple(_controller_names()))


@functools.lru_cache(maxsize=16)
def _parser_for(command, controller_names):
    """The parser of ``command`` while ``controller_names`` are registered (its help lists them)."""
    return build_parser(command)


def main(argv=None) -> int:
    """The ``flexarm`` command; returns its exit status (:data:`EXIT_CODES`)."""
    return interrupted_exit(run_parser(lambda: _parser(_command_of(argv)), argv))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
