"""[experiments] Sweep specs, the spec object: :class:`SweepSpec` (TOML layout, validation) and its cases.

One concept of the sweep spec per module: the typed parameter table and value checks (:mod:`.parameters`), grid
axes and Monte Carlo draws (:mod:`.axes`), case ids and noise seeds (:mod:`.case_ids`), loading from TOML and the
command line (:mod:`.loading`); :mod:`.spec` re-exports the public names of all of them.  Here: the
validated spec, its identity (hashed into case ids), its result-table columns and the lazy enumeration of its
cases.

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
    # batch = true             # cases of a chunk run batched (same rows; false: one simulate() each)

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
import math
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from .axes import MATERIALIZE_LIMIT, Distribution, LinearRange, _product, draw_values, parse_values
from .case_ids import _canonical, _hash
from .parameters import (_boolean, _choice, _err, _finite, _int_at_least, _limit, _positive, _unknown,
                         parameter_table)

__all__ = [
    "SweepSpec",
    "Case",
    "METRIC_NAMES",
    "TIMESERIES_VARIABLES",
    "DEFAULT_VARIABLES",
    "ENGINES",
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
_EXECUTION_KEYS = ("workers", "scheduler", "chunk_size", "engine", "batch")
ENGINES = ("auto", "serial", "processes", "threads", "dask")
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


# ---------------------------------------------------------------------------
# the spec
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One closed-loop run: ``params`` are the swept values (plus ``seed``/``draw`` for Monte Carlo)."""

    index: int
    case_id: str
    params: dict



_SECTION_ORDER = {"controller": 0, "override": 1, "plant": 2, "trajectory": 3, "simulation": 4, "sensors": 5,
                  "actuators": 6}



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
        if "batch" in execution:
            execution["batch"] = _boolean("execution.batch", execution["batch"])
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

