"""[experiments] Tuning specifications: the search space, the scenarios, the objectives and the constraints.

Layout (``docs/tuning.md``; ``examples/specs/tune_default_arm.toml``)::

    [arm]                       # the design model, as in sweep specs
    case = "geared_two_link"

    [controller]                # the controller tuned: any registered name, its fixed parameters
    name = "adrc-npd"
    # eso_extended_states = 1

    [baseline]                  # what the tuned design is compared with (default: the paper's adrc-npd)
    name = "adrc-npd"           # plus any fixed parameters

    [parameters]                # the search space: one table per parameter
    poles = { low = 1.5, high = 6.0, log = true }            # a real number
    eso_omega0 = { low = 8.0, high = 60.0, log = true, per_joint = true }   # one value per joint
    eso_extended_states = { choices = [1, 2] }               # categorical
    lqr_Q = { low = 0.1, high = 10.0, log = true, scale_of = [100, 10, 10, 10, 10, 10, 10, 10] }
                                                             # a factor times a fixed vector

    [scenarios]                 # the runs every candidate is judged on: sweep-spec tables
    [scenarios.grid]
    speed = [2.0, 50.0]
    payload = [0.0, 24.75]
    [scenarios.simulation]
    duration = 6.0
    # [scenarios.montecarlo], [scenarios.plant], [scenarios.sensors], [scenarios.actuators], [scenarios.trajectory]

    [objectives]                # metric = aggregate over the scenarios ("max": worst case, "mean")
    settling_time = "max"       # per scenario the worst joint; not settled = the record length
    overshoot = "max"

    [constraints]
    theta2_points = 6           # linearised sampled loop stable at every theta_2 of this grid ...
    payloads = [0.0, 24.75]     # ... for every plant payload of this set (default: the scenarios' payloads)
    margin_every = 3            # vector margins at every 3rd grid point
    min_vector_margin = 0.25    # min over joints, theta_2 and payloads of |1 + L_i|
    # converged_parameter = "initial_payload"   # a payload-aware controller: also check its loop with the
                                # payload estimate converged to each payload of the set
    max_peak_torque_ratio = 1.25   # peak torque <= 1.25 x the baseline's, per scenario and joint
    # max_peak_torque = [3203.0, 1602.0]   # N m per joint
    max_tip_deflection = 0.05   # peak tip deflection / link length

    [search]
    trials = 48
    batch = 4                   # trials asked at once (fixed: results do not depend on --workers)
    seed = 2018
    sampler = "tpe"             # "tpe" (multi-objective TPE), "nsga2", "random"
    startup_trials = 12         # random trials before TPE models the results
    choose = "balanced"         # design from the Pareto front: "balanced" or the name of an objective

    [execution]
    workers = 2

Every check happens when the spec is built and raises ``ValueError`` naming the key and what is allowed.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from ...model.io import read_toml

__all__ = ["TuneSpec", "Parameter", "load_tune_spec", "OBJECTIVE_METRICS", "AGGREGATES", "SAMPLERS"]

#: Metrics an objective may name (worst joint / link of each scenario).
OBJECTIVE_METRICS = ("settling_time", "overshoot", "rms_error", "residual_vibration", "peak_torque",
                     "peak_deflection", "control_effort")
AGGREGATES = ("max", "mean")
SAMPLERS = ("tpe", "nsga2", "random")
_SECTIONS = ("arm", "controller", "baseline", "parameters", "scenarios", "objectives", "constraints", "search",
             "execution")
_SCENARIO_SECTIONS = ("plant", "trajectory", "simulation", "sensors", "actuators", "grid", "montecarlo")
_CONSTRAINT_DEFAULTS = {"theta2_points": 6, "payloads": None, "margin_every": 3, "min_vector_margin": 0.0,
                        "converged_parameter": None,
                        "max_peak_torque_ratio": None, "max_peak_torque": None, "max_tip_deflection": None,
                        "frequency_points": 400}
_SEARCH_DEFAULTS = {"trials": 48, "batch": 4, "seed": 0, "sampler": "tpe", "startup_trials": 12, "choose": "balanced"}


def _err(label, value, allowed) -> ValueError:
    text = repr(value)
    text = text if len(text) <= 100 else text[:97] + "..."
    return ValueError(f"{label} = {text} is not allowed: must be {allowed}")


def _real(label, value, allowed="a finite number"):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise _err(label, value, allowed)
    return float(value)


def _int(label, value, minimum):
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise _err(label, value, f"an integer >= {minimum}")
    return int(value)


def _table(label, value):
    if not isinstance(value, Mapping):
        raise _err(label, value, f"a table [{label}]")
    return dict(value)


def _unknown(label, table, allowed):
    for key in table:
        if key not in allowed:
            raise ValueError(f"unknown key {label}.{key}: allowed keys are {', '.join(allowed)}")


@dataclass(frozen=True)
class Parameter:
    """One searched parameter.

    ``kind`` ``"float"`` (``low``, ``high``, ``log``), ``"int"`` (``low``, ``high``, integers) or
    ``"categorical"`` (``choices``).  ``size`` > 1: one value per joint (``per_joint``) or a vector,
    searched as ``name_1 .. name_size`` and passed as a list.  ``scale_of``: the value passed is the
    searched factor times this vector.
    """

    name: str
    kind: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple = ()
    size: int = 1
    scale_of: tuple | None = None

    def search_names(self) -> list[str]:
        return [self.name] if self.size == 1 else [f"{self.name}_{i + 1}" for i in range(self.size)]

    def distributions(self) -> dict:
        """Optuna distributions of the searched names."""
        import optuna.distributions as D

        if self.kind == "categorical":
            d = D.CategoricalDistribution(list(self.choices))
        elif self.kind == "int":
            d = D.IntDistribution(int(self.low), int(self.high), log=self.log)
        else:
            d = D.FloatDistribution(self.low, self.high, log=self.log)
        return {k: d for k in self.search_names()}

    def value(self, searched: Mapping):
        """The controller parameter from the searched values."""
        vals = [searched[k] for k in self.search_names()]
        if self.scale_of is not None:
            return [float(vals[0]) * v for v in self.scale_of]
        return vals[0] if self.size == 1 else list(vals)

    def midpoint(self) -> dict:
        if self.kind == "categorical":
            v = self.choices[0]
        elif self.log:
            v = math.sqrt(self.low * self.high)
        else:
            v = 0.5 * (self.low + self.high)
        if self.kind == "int":
            v = int(round(v))
        return {k: v for k in self.search_names()}

    def to_dict(self) -> dict:
        d = {"kind": self.kind}
        if self.kind == "categorical":
            d["choices"] = list(self.choices)
        else:
            d.update(low=self.low, high=self.high, log=self.log)
        if self.size > 1:
            d["size"] = self.size
        if self.scale_of is not None:
            d["scale_of"] = list(self.scale_of)
        return d


def _parameter(name, table, n_joints) -> Parameter:
    label = f"parameters.{name}"
    t = _table(label, table)
    _unknown(label, t, ("low", "high", "log", "choices", "integer", "per_joint", "size", "scale_of"))
    if "choices" in t:
        ch = t["choices"]
        if not isinstance(ch, list) or not ch or any(isinstance(c, (list, dict)) for c in ch):
            raise _err(f"{label}.choices", ch, "a non-empty list of numbers, strings or booleans")
        if any(k in t for k in ("low", "high", "log", "integer", "scale_of")):
            raise ValueError(f"{label}: give either choices or low/high, not both")
        kind, low, high, log = "categorical", None, None, False
    else:
        for k in ("low", "high"):
            if k not in t:
                raise ValueError(f"{label}: missing key {k!r} (a range low..high, or choices = [...])")
        low, high = _real(f"{label}.low", t["low"]), _real(f"{label}.high", t["high"])
        if not high > low:
            raise _err(f"{label}.high", t["high"], f"> low = {low!r}")
        log = t.get("log", False)
        if not isinstance(log, bool):
            raise _err(f"{label}.log", log, "true or false")
        if log and low <= 0:
            raise _err(f"{label}.low", t["low"], "> 0 with log = true")
        integer = t.get("integer", False)
        if not isinstance(integer, bool):
            raise _err(f"{label}.integer", integer, "true or false")
        if integer and not (float(low).is_integer() and float(high).is_integer()):
            raise _err(f"{label}.low", t["low"], "whole numbers low and high with integer = true")
        kind = "int" if integer else "float"
    size = 1
    per_joint = t.get("per_joint", False)
    if not isinstance(per_joint, bool):
        raise _err(f"{label}.per_joint", per_joint, "true or false")
    if per_joint:
        size = n_joints
    if "size" in t:
        if per_joint:
            raise ValueError(f"{label}: give per_joint or size, not both")
        size = _int(f"{label}.size", t["size"], 1)
    scale = t.get("scale_of")
    if scale is not None:
        if kind != "float" or size != 1:
            raise ValueError(f"{label}.scale_of needs a real range (low, high) and neither per_joint nor size")
        if not isinstance(scale, list) or not scale:
            raise _err(f"{label}.scale_of", scale, "a non-empty list of numbers")
        scale = tuple(_real(f"{label}.scale_of[{i}]", v) for i, v in enumerate(scale))
    return Parameter(name=name, kind=kind, low=low, high=high, log=log,
                     choices=tuple(t["choices"]) if kind == "categorical" else (), size=size, scale_of=scale)


@dataclass(frozen=True, eq=False)
class TuneSpec:
    """A validated tuning problem (:func:`load_tune_spec`, :meth:`from_dict`).

    Attributes
    ----------
    scenarios : flexarm.experiments.sweep.SweepSpec
        The runs every candidate is judged on (the tuned controller with its fixed parameters).
    controller, baseline : dict
        ``{"name": ..., "params": {...}}``: the controller tuned (fixed parameters) and the comparison.
    parameters : tuple of Parameter
    objectives : tuple of (metric, aggregate)
    constraints, search, execution : dict
    """

    arm: dict
    controller: dict
    baseline: dict
    parameters: tuple
    scenarios: object
    objectives: tuple
    constraints: dict
    search: dict
    execution: dict
    source: dict = field(repr=False)
    path: str | None = None

    @classmethod
    def from_dict(cls, data: Mapping, base_dir=None) -> "TuneSpec":
        from ...control.composite import build, controller_names, controller_parameters
        from ..sweep.spec import SweepSpec

        if not isinstance(data, Mapping):
            raise ValueError(f"a tuning spec must be a table of sections, got {type(data).__name__}")
        data = copy.deepcopy(dict(data))
        _unknown("spec", data, _SECTIONS)
        for key in data:
            _table(key, data[key])
        names = controller_names()

        def controller_table(section, default):
            t = dict(data.get(section, {}))
            name = t.pop("name", default)
            if name not in names:
                raise _err(f"{section}.name", name, "a registered controller: one of " + ", ".join(names))
            accepted = controller_parameters(name)
            if accepted is not None:
                bad = sorted(set(t) - set(accepted))
                if bad:
                    raise ValueError(f"unknown parameter(s) {bad} of {section}.name = {name!r}: allowed are "
                                     f"{sorted(accepted)}")
            return {"name": name, "params": t}

        if "controller" not in data or "name" not in data["controller"]:
            raise ValueError("controller.name is required: the registered controller to tune (e.g. 'adrc-npd')")
        ctrl = controller_table("controller", None)
        base = controller_table("baseline", "adrc-npd")

        # scenarios: a sweep spec of the tuned controller (fixed parameters as [controller] overrides)
        sc = _table("scenarios", data.get("scenarios", {}))
        _unknown("scenarios", sc, _SCENARIO_SECTIONS)
        metrics = list(OBJECTIVE_METRICS)
        sweep = {"arm": dict(data.get("arm", {})), **copy.deepcopy(sc),
                 "controller": {"name": ctrl["name"]}, "output": {"metrics": metrics}}
        if "controller" in sweep.get("grid", {}):
            raise ValueError("scenarios.grid.controller is not allowed: the controller is the one tuned")
        scenarios = SweepSpec.from_dict(sweep, base_dir=base_dir)
        from ...model.io import arm_from_dict

        arm = arm_from_dict(scenarios.arm)
        n = arm.n_joints

        # parameters
        pt = _table("parameters", data.get("parameters", {}))
        if not pt:
            raise ValueError("[parameters] is empty: give at least one parameter to search, e.g. "
                             "poles = { low = 1.5, high = 6.0, log = true }")
        params = tuple(_parameter(k, v, n) for k, v in pt.items())
        accepted = controller_parameters(ctrl["name"])
        for p in params:
            if accepted is not None and p.name not in accepted:
                raise _err(f"parameters.{p.name}", pt[p.name], f"a parameter of {ctrl['name']!r}: one of "
                                                               f"{sorted(accepted)}")
            if p.name in ctrl["params"]:
                raise ValueError(f"{p.name} is both fixed in [controller] and searched in [parameters]")
        # the controller must build at the centre of the space (names and values its builder checks)
        centre = {}
        for p in params:
            centre[p.name] = p.value(p.midpoint())
        try:
            build(ctrl["name"], arm, **ctrl["params"], **centre)
            build(base["name"], arm, **base["params"])
        except (ValueError, TypeError) as exc:
            raise ValueError(f"the controller cannot be built at the centre of the search space: {exc}") from None

        # objectives
        ot = _table("objectives", data.get("objectives", {"settling_time": "max"}))
        if not ot:
            raise ValueError("[objectives] is empty: give at least one, e.g. settling_time = \"max\"")
        objectives = []
        for k, v in ot.items():
            if k not in OBJECTIVE_METRICS:
                raise _err(f"objectives.{k}", v, "keyed by a metric: one of " + ", ".join(OBJECTIVE_METRICS))
            if v not in AGGREGATES:
                raise _err(f"objectives.{k}", v, "'max' (worst case over the scenarios) or 'mean'")
            objectives.append((k, v))

        # constraints
        ct = _table("constraints", data.get("constraints", {}))
        _unknown("constraints", ct, tuple(_CONSTRAINT_DEFAULTS))
        cons = dict(_CONSTRAINT_DEFAULTS)
        cons.update(ct)
        cons["theta2_points"] = _int("constraints.theta2_points", cons["theta2_points"], 1)
        cons["margin_every"] = _int("constraints.margin_every", cons["margin_every"], 0)
        cons["frequency_points"] = _int("constraints.frequency_points", cons["frequency_points"], 100)
        cons["min_vector_margin"] = _real("constraints.min_vector_margin", cons["min_vector_margin"])
        if not 0.0 <= cons["min_vector_margin"] < 1.0:
            raise _err("constraints.min_vector_margin", ct.get("min_vector_margin"), "a number in [0, 1)")
        if cons["payloads"] is None:
            pl = set(scenarios.grid.get("payload", ())) | {scenarios.plant.get("payload", 0.0)}
            if "payload" in scenarios.distributions:
                d = scenarios.distributions["payload"]
                pl |= {d.a, d.b} if d.dist == "uniform" else {d.nominal}
            cons["payloads"] = sorted(float(v) for v in pl)
        else:
            if not isinstance(cons["payloads"], list) or not cons["payloads"]:
                raise _err("constraints.payloads", cons["payloads"], "a non-empty list of payloads (kg)")
            cons["payloads"] = [_real(f"constraints.payloads[{i}]", v) for i, v in enumerate(cons["payloads"])]
            if any(v < 0 for v in cons["payloads"]):
                raise _err("constraints.payloads", cons["payloads"], "payloads >= 0 kg")
        cp = cons["converged_parameter"]
        if cp is not None:
            acc = controller_parameters(ctrl["name"])
            if not isinstance(cp, str) or (acc is not None and cp not in acc):
                raise _err("constraints.converged_parameter", cp, f"a parameter of {ctrl['name']!r} that holds the "
                                                                  f"payload estimate (e.g. 'initial_payload')")
            if cp in {p.name for p in params}:
                raise ValueError(f"constraints.converged_parameter = {cp!r} is searched in [parameters]")
        if cons["max_peak_torque_ratio"] is not None:
            r = _real("constraints.max_peak_torque_ratio", cons["max_peak_torque_ratio"])
            if r <= 0:
                raise _err("constraints.max_peak_torque_ratio", r, "a number > 0")
            cons["max_peak_torque_ratio"] = r
        if cons["max_peak_torque"] is not None:
            v = cons["max_peak_torque"]
            v = v if isinstance(v, list) else [v] * n
            if len(v) != n:
                raise _err("constraints.max_peak_torque", v, f"a number or a list of {n} (N m, one per joint)")
            cons["max_peak_torque"] = [_real(f"constraints.max_peak_torque[{i}]", x) for i, x in enumerate(v)]
            if any(x <= 0 for x in cons["max_peak_torque"]):
                raise _err("constraints.max_peak_torque", v, "torques > 0 N m")
        if cons["max_tip_deflection"] is not None:
            d = _real("constraints.max_tip_deflection", cons["max_tip_deflection"])
            if not 0 < d <= 1:
                raise _err("constraints.max_tip_deflection", d, "a fraction of the link length in (0, 1]")
            cons["max_tip_deflection"] = d

        # search
        st = _table("search", data.get("search", {}))
        _unknown("search", st, tuple(_SEARCH_DEFAULTS))
        search = dict(_SEARCH_DEFAULTS)
        search.update(st)
        search["trials"] = _int("search.trials", search["trials"], 1)
        search["batch"] = _int("search.batch", search["batch"], 1)
        search["seed"] = _int("search.seed", search["seed"], 0)
        search["startup_trials"] = _int("search.startup_trials", search["startup_trials"], 0)
        if search["sampler"] not in SAMPLERS:
            raise _err("search.sampler", search["sampler"], "one of " + ", ".join(map(repr, SAMPLERS)))
        allowed_choose = ("balanced",) + tuple(m for m, _ in objectives)
        if search["choose"] not in allowed_choose:
            raise _err("search.choose", search["choose"], "one of " + ", ".join(map(repr, allowed_choose)))

        et = _table("execution", data.get("execution", {}))
        _unknown("execution", et, ("workers", "scheduler"))
        if "workers" in et:
            et["workers"] = _int("execution.workers", et["workers"], 1)
        if "scheduler" in et and not isinstance(et["scheduler"], str):
            raise _err("execution.scheduler", et["scheduler"], "an address such as 'tcp://127.0.0.1:8786'")
        return cls(arm=scenarios.arm, controller=ctrl, baseline=base, parameters=params, scenarios=scenarios,
                   objectives=tuple(objectives), constraints=cons, search=search, execution=et, source=data)

    # ------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return self.scenarios.n_joints

    def distributions(self) -> dict:
        out = {}
        for p in self.parameters:
            out.update(p.distributions())
        return out

    def controller_params(self, searched: Mapping) -> dict:
        """Fixed parameters plus the searched values turned into controller parameters."""
        return {**self.controller["params"], **{p.name: p.value(searched) for p in self.parameters}}

    def identity(self) -> dict:
        """What a trial store must agree on to be resumed (the whole problem but the trial count)."""
        return {"arm": self.arm, "controller": self.controller, "baseline": self.baseline,
                "parameters": {p.name: p.to_dict() for p in self.parameters},
                "scenarios": self.scenarios.store_identity(), "objectives": [list(o) for o in self.objectives],
                "constraints": self.constraints,
                "search": {k: v for k, v in self.search.items() if k not in ("trials", "choose")}}


def load_tune_spec(path) -> TuneSpec:
    """Read and validate a tuning spec TOML file (an arm file named in it is relative to the spec)."""
    import dataclasses

    path = Path(path)
    return dataclasses.replace(TuneSpec.from_dict(read_toml(path, "SPEC"), base_dir=path.parent), path=str(path))
