"""Fuzzing the public API with invalid inputs: every one is refused, quickly, by an error naming the field.

A seeded generator builds well over 500 invalid inputs: for every field of the arm
(``Link``, ``FlexibleArm`` and its methods), the mode shapes, the built-in cases, the
TOML reader, the sensor and actuator models, the trajectories, the sweep specs, the
run-size checks of the simulator and the result readers, the systematic bad values
(``None``, numeric strings, booleans, NaN, infinities, lists where a number is meant,
dicts, complex and byte strings, absurd magnitudes such as 1e-60 and 1e60, wrong
lengths and shapes) and a seeded random sample of multi-field mutations.  Each call
must raise ``ValueError`` or ``TypeError`` whose message names the field, within a
time limit (a hang or a silent acceptance is a failure).  The controllers, ``simulate``,
the analysis, the sweep runner and the reproduction are fuzzed in
``tests/test_fuzz_control.py``; ``check_run_settings`` is the simulator's set-up check this covers.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from contextlib import contextmanager

import numpy as np
import pytest

import flexarm
from flexarm import Actuators, FlexibleArm, Link, Sensors
from flexarm.control.trajectories import Maneuver, Sampled, Step, trajectory_from_dict

SEED = 20240613
LIMIT_S = 20.0  # a call that takes longer than this counts as a hang

# values that are never a real number
NOT_NUMBERS = [None, "1.0", "abc", "", True, False, np.bool_(True), [1.0], (2.0, 3.0), {"x": 1.0}, 1j, b"1",
               np.array([1.0, 2.0]), object()]
NON_FINITE = [math.nan, math.inf, -math.inf, np.float64("nan")]


def _bad_reals(low, high, low_ok=True):
    """Non-numbers, non-finite and out-of-range values for a field whose range is [low, high]."""
    out = NOT_NUMBERS + NON_FINITE + [1e60, -1e60, high * 10 if high else 1e60]
    if low > 0:
        out += [0.0, -1.0, 1e-60, low / 10]
    elif low == 0:
        out += [-1e-9, -1.0, -1e60]
    if not low_ok:
        out += [low]
    return out


def _bad_ints(low, high=None):
    out = NOT_NUMBERS + NON_FINITE + [low - 1, -(10**20), 2.5, float(low) + 0.5, "3"]
    if high is not None:
        out += [high + 1, 10**30]
    return [v for v in out if not (isinstance(v, float) and math.isfinite(v) and v.is_integer() and v >= low)]


def _arm():
    return flexarm.cases.liu2018()


LINK = dict(length=2.0, density=10.0, rigidity=5184.0, tip_mass=10.0, tip_inertia=0.0)
RANGES = flexarm._validation.RANGES


# ---------------------------------------------------------------------------
# the invalid inputs: (label, call, field named in the message)
# ---------------------------------------------------------------------------
def _cases():
    cases = []

    def add(label, fn, field):
        cases.append((label, fn, field))

    # Link: every field x every bad value
    for field in LINK:
        low, high = RANGES[field][:2]
        for bad in _bad_reals(low, high):
            add(f"Link({field}={bad!r})", lambda f=field, b=bad: Link(**{**LINK, f: b}), field)
    add("Link(lenght=1)", lambda: Link(lenght=1.0, density=1.0, rigidity=1.0), "lenght")

    links = [Link(**LINK), Link(length=1.6, density=8.0, rigidity=3110.0, tip_mass=5.0)]
    base = dict(links=links, modes=2)
    for bad in [v for v in _bad_ints(1, 50) if not isinstance(v, (tuple, np.ndarray))] + [
            [2], [2, 2, 2], [1, 0], [2, "2"], [2, 2.5], [2, True], 51, np.array([1.5, 2.0])]:
        add(f"FlexibleArm(modes={bad!r})", lambda b=bad: FlexibleArm(**{**base, "modes": b}), "modes")
    for bad in _bad_reals(0.0, 1.0) + [1.0, 1.5]:
        add(f"FlexibleArm(damping_ratio={bad!r})", lambda b=bad: FlexibleArm(**{**base, "damping_ratio": b}),
            "damping_ratio")
    for bad in [None, "Payload", "", "carried ", 1, True, ["payload"], {"payload": 1}]:
        add(f"FlexibleArm(mode_boundary={bad!r})", lambda b=bad: FlexibleArm(**{**base, "mode_boundary": b}),
            "mode_boundary")
    for bad in ([[0.1]], [0.1, 0.2, 0.3], ["0.1", 0.1], [-1.0, 0.0], [0.0, math.nan], [0.0, 1e60], "0.1", {"a": 1},
                [True, 0.0], [None, 0.0], -1.0, math.inf, np.zeros((2, 2))):
        add(f"FlexibleArm(hub_inertia={bad!r})", lambda b=bad: FlexibleArm(**{**base, "hub_inertia": b}),
            "hub_inertia")
    for bad in (9.81, -9.81, "down", [0.0], [0.0, -9.81, 0.0], [0.0, "-9.81"], [math.nan, 0.0], [0.0, -1e60],
                [True, 0.0], {"x": 0.0, "y": -9.81}, [[0.0], [1.0]], 0):
        add(f"FlexibleArm(gravity={bad!r})", lambda b=bad: FlexibleArm(**{**base, "gravity": b}), "gravity")
    for bad in (None, 5, "link", [], [5], [LINK], [links[0], "x"], links[0].__dict__):
        add(f"FlexibleArm(links={bad!r})", lambda b=bad: FlexibleArm(links=b), "links")
    # boundary loads the clamped-mass modes cannot represent
    heavy = Link(length=1e-3, density=1e-6, rigidity=1.0, tip_mass=1.0)
    add("FlexibleArm(tip mass 1e9 x beam)", lambda: FlexibleArm([heavy]), "tip_mass")
    spin = Link(length=1e-3, density=1e-6, rigidity=1.0, tip_inertia=1.0)
    add("FlexibleArm(tip inertia 1e15 x beam)", lambda: FlexibleArm([spin]), "tip_inertia")
    carried = [Link(length=1e-3, density=1e-3, rigidity=1.0), Link(length=1.0, density=1e3, rigidity=1.0)]
    add("FlexibleArm(carried load)", lambda: FlexibleArm(carried, mode_boundary="carried"), "tip_mass")

    # FlexibleArm methods
    arm = _arm()
    N, n = arm.n_coordinates, arm.n_joints
    good_x = np.zeros(N)
    bad_vectors = [None, "0", np.zeros(N - 1), np.zeros(N + 1), np.zeros((N, 1)), ["0"] * N, [True] * N,
                   np.full(N, math.nan), np.full(N, math.inf), {"x": 0}, [[0.0] * N], np.array(["a"] * N), 5.0]
    for bad in bad_vectors:
        add(f"arm.mass_matrix({bad!r:.30})", lambda b=bad: arm.mass_matrix(b), "x")
        add(f"arm.bias_forces(x, {bad!r:.30})", lambda b=bad: arm.bias_forces(good_x, b), "xd")
        add(f"arm.tip_positions({bad!r:.30})", lambda b=bad: arm.tip_positions(b), "x")
        add(f"arm.energy({bad!r:.30}, xd)", lambda b=bad: arm.energy(b, good_x), "x")
    for bad in [None, "0,0", np.zeros(n + 1), [0.0], [math.nan, 0.0], ["1", "2"], [True, False], np.zeros((n, n))]:
        add(f"arm.accelerations(tau={bad!r:.30})", lambda b=bad: arm.accelerations(good_x, good_x, b), "tau")
        add(f"arm.configuration({bad!r:.30})", lambda b=bad: arm.configuration(b), "theta")
        add(f"arm.natural_frequencies({bad!r:.30})", lambda b=bad: arm.natural_frequencies(b), "theta")
    for bad in (-1, 2, 1.0, "0", None, True):
        add(f"arm.deflection(link={bad!r})", lambda b=bad: arm.deflection(b, good_x, [0.5]), "link")
    for bad in ("x", [math.nan], None):
        add(f"arm.deflection(s={bad!r})", lambda b=bad: arm.deflection(0, good_x, b), "s")
    for bad in ("free ", "FREE", None, 1):
        add(f"arm.natural_frequencies(joints={bad!r})", lambda b=bad: arm.natural_frequencies([0.0, 0.0], b),
            "joints")
    for bad in _bad_reals(0.0, 1e6):
        add(f"arm.with_payload_increase({bad!r})", lambda b=bad: arm.with_payload_increase(b), "payload_increase")
    for bad in ({"modes": 0}, {"links": []}, {"gravity": 1.0}, {"damping_ratio": -0.1}, {"hub_inertia": [1.0]}):
        key = next(iter(bad))
        add(f"arm.replace({bad!r})", lambda b=bad: arm.replace(**b), key)
    add("arm.replace(bogus=1)", lambda: arm.replace(bogus=1), "bogus")

    # modes
    from flexarm.model.modes import clamped_mass_modes, clamped_mass_roots

    for bad in _bad_ints(1, 50):
        add(f"clamped_mass_roots(count={bad!r})", lambda b=bad: clamped_mass_roots(b), "count")
    for name in ("mass_ratio", "inertia_ratio"):
        for bad in _bad_reals(0.0, 1e6) + [1e7]:
            add(f"clamped_mass_roots({name}={bad!r})", lambda nm=name, b=bad: clamped_mass_roots(2, **{nm: b}), name)
    cm = dict(count=2, length=1.0, density=1.0, rigidity=1.0, boundary_mass=0.0, boundary_inertia=0.0)
    for name in ("length", "density", "rigidity"):
        low, high = RANGES[name][:2]
        for bad in _bad_reals(low, high):
            add(f"clamped_mass_modes({name}={bad!r})", lambda nm=name, b=bad: clamped_mass_modes(**{**cm, nm: b}), name)
    for name in ("boundary_mass", "boundary_inertia"):
        for bad in NOT_NUMBERS + NON_FINITE + [-1.0]:
            add(f"clamped_mass_modes({name}={bad!r})", lambda nm=name, b=bad: clamped_mass_modes(**{**cm, nm: b}), name)
    add("clamped_mass_modes(tip 1e9 x beam)", lambda: clamped_mass_modes(2, 1.0, 1.0, 1.0, 1e9), "boundary_mass")

    # built-in cases
    for bad in ("liu2019", "", None, 5, "LIU2018"):
        add(f"get_case({bad!r})", lambda b=bad: flexarm.cases.get_case(b), "case")
    for bad in _bad_reals(0.0, 1e6):
        add(f"liu2018(payload_increase={bad!r})", lambda b=bad: flexarm.cases.liu2018(payload_increase=b),
            "payload_increase")
    for bad in (0, -1, "2", 2.5, None, [2, 2, 2], True):
        add(f"geared_two_link(modes={bad!r})", lambda b=bad: flexarm.cases.geared_two_link(modes=b), "modes")
    for bad in ("pay", 1, None):
        add(f"deluca_siciliano1991(mode_boundary={bad!r})",
            lambda b=bad: flexarm.cases.deluca_siciliano1991(mode_boundary=b), "mode_boundary")

    # sensors and actuators
    sensor_fields = {"encoder_counts": _bad_ints(4, 2**32), "angle_noise": _bad_reals(0.0, math.pi),
                     "deflection_noise": _bad_reals(0.0, 10.0), "delay": _bad_ints(0, 10**6),
                     "seed": _bad_ints(0, 2**63 - 1)}
    for field, bads in sensor_fields.items():
        for bad in bads:
            if field == "encoder_counts" and bad is None:
                continue  # None means no quantisation
            add(f"Sensors({field}={bad!r:.30})", lambda f=field, b=bad: Sensors(**{f: b}), field)
    add("Sensors(delays=1)", lambda: Sensors(delays=1), "delays")
    for field in ("torque_limit", "torque_rate_limit"):
        low, high = RANGES[field][:2]
        # (a sequence of any length is a per-joint limit, checked against the arm by simulate)
        for bad in [v for v in _bad_reals(low, high) if v is not None and not isinstance(v, (list, tuple, np.ndarray))
                    ] + [[], [1.0, -1.0], [1.0, "2"], [[1.0]], {"a": 1.0}, [1.0, math.inf], [True, 1.0],
                         np.zeros((2, 2))]:
            add(f"Actuators({field}={bad!r:.30})", lambda f=field, b=bad: Actuators(**{f: b}), field)

    # trajectories
    for field, bads in {
        "final": [None, "1.0", [], [[1.0, 2.0]], ["a", 1.0], [True, 1.0], [math.nan, 0.0], [1e60, 0.0], {"a": 1}],
        "speed": [None, "2", -1.0, 0.0, 1e-60, 1e60, [2.0], [2.0, math.inf], [True, 2.0], [[2.0, 2.0]]],
        "initial": ["0", [0.0], [0.0, math.nan], [0.0, -1e60], [False, 0.0], {"a": 0}],
    }.items():
        for bad in bads:
            kw = {"final": [1.0, 0.5], "speed": 2.0, field: bad}
            add(f"Maneuver({field}={bad!r})", lambda k=kw: Maneuver(**k), f"Maneuver.{field}")
    for bad in [-0.1, math.nan, "1", [0.0, 1.0, 2.0], 1e60, True]:
        add(f"Step(time={bad!r})", lambda b=bad: Step(final=[1.0, 0.5], time=b), "Step.time")
    for kw, field in [({"t": [0.0, 1.0, 1.0], "theta": [0, 1, 2]}, "t"), ({"t": ["0", "1"], "theta": [0, 1]}, "t"),
                      ({"t": [0.0, 1e60], "theta": [0, 1]}, "t"), ({"t": [0.0, 1.0], "theta": [0, 1e60]}, "theta"),
                      ({"t": [0.0, 1.0], "theta": ["a", "b"]}, "theta"), ({"t": [0.0, 1.0], "theta": [0.0]}, "theta"),
                      ({"t": [[0.0, 1.0]], "theta": [0, 1]}, "t"), ({"t": None, "theta": [0, 1]}, "t")]:
        add(f"Sampled({kw!r})", lambda k=kw: Sampled(**k), f"Sampled.{field}")
    m = Maneuver(final=[1.0, 0.5], speed=2.0)
    for bad in ("1", [0.0, math.nan], np.zeros((2, 2)), None, [True], {"t": 1}):
        add(f"Maneuver.evaluate({bad!r})", lambda b=bad: m.evaluate(b), "t")
    for bad, field in [({}, "type"), ({"type": "spiral"}, "type"), ([], "type"), (None, "type"),
                       ({"type": "maneuver", "final": [1.0]}, "speed"), ({"type": "step", "final": "x"}, "final"),
                       ({"type": "maneuver", "final": [1.0], "speed": 1.0, "bogus": 1}, "bogus")]:
        add(f"trajectory_from_dict({bad!r})", lambda b=bad: trajectory_from_dict(b), field)

    # TOML arm descriptions
    from flexarm.model.io import arm_from_dict, arm_to_toml, read_toml

    good_link = {"length": 1.0, "density": 1.0, "rigidity": 1.0}
    for data, field in [(5, "arm description"), ([], "arm description"), ({"arm": 5, "link": [good_link]}, "arm"),
                        ({"arm": [1, 2], "link": [good_link]}, "arm"), ({"link": [1, 2]}, "link 1"),
                        ({"link": 5}, "link"), ({"link": []}, "link"), ({"link": [good_link, "x"]}, "link 2"),
                        ({"link": [{"length": 1.0}]}, "density"), ({"link": [{**good_link, "mass": 1.0}]}, "mass"),
                        ({"links": [good_link]}, "links"), ({"arm": {"modes": "2"}, "link": [good_link]}, "modes"),
                        ({"arm": {"gravity": 9.81}, "link": [good_link]}, "gravity"),
                        ({"arm": {"mode": 2}, "link": [good_link]}, "mode"),
                        ({"link": [{**good_link, "length": "1.0"}]}, "length"),
                        ({"link": [{**good_link, "rigidity": True}]}, "rigidity"),
                        ({"link": [{**good_link, "tip_mass": [1.0]}]}, "tip_mass"),
                        ({"arm": {"hub_inertia": {"a": 1}}, "link": [good_link]}, "hub_inertia")]:
        add(f"arm_from_dict({data!r:.40})", lambda d=data: arm_from_dict(d), field)
    for bad in (None, 5, "arm", {}):
        add(f"arm_to_toml({bad!r})", lambda b=bad: arm_to_toml(b), "arm")
    for bad in (None, 5, ["a.toml"]):
        add(f"read_toml({bad!r})", lambda b=bad: read_toml(b, "arm file"), "arm file")

    # sweep specs: every section with bad values
    from flexarm.experiments.sweep import SweepSpec, build_spec

    spec_cases = []
    for key, bads in {
        "payload": NOT_NUMBERS[:6] + NON_FINITE + [-1.0], "ei_scale": ["1", 0.0, -1.0, math.nan, True, None],
        "rho_scale": ["1", 0.0, math.inf], "modes": [0, 2.5, "2", True], "damping_ratio": [1.0, -0.1, "0"],
        "bogus": [1.0],
    }.items():
        spec_cases += [({"plant": {key: b}}, key) for b in bads]
    for key, bads in {"duration": [0.0, -1.0, "5", math.nan, True, 0.30001], "dt": [0.05, 0.0, "5e-4", None],
                      "control_every": [0, 1.5, "1"], "save_every": [0, -3], "band": [0.0, 1.0, "0.02"],
                      "divergence_limit": [0.0, "1"], "durations": [5.0]}.items():
        spec_cases += [({"simulation": {key: b}}, key) for b in bads]
    for key, bads in {"eso_omega0": [0.0, -1.0, "20", [20.0, "20"], True], "alpha_p": [0.0, 1.5],
                      "fast": ["no", 0, "false", None], "eso_extended_states": [0, "1", 1.5],
                      "lqr_Q": [[1.0], "x", [math.nan] * 8], "eso_discretization": ["ZOH", 1], "name": ["adrc", 5],
                      "pd": [5, {"kpp": 1.0}], "rate_source": ["fake"]}.items():
        spec_cases += [({"controller": {key: b}}, key) for b in bads]
    for key, bads in {"speed": ["1:50", "fast", [2.0, -1.0], [2.0, 2.0], "1:1:3", "a:2:3", [], {"a": 1}],
                      "controller": [["pd", "lqr"], "pd,,adrc-pd"], "lqr_Q": [[1.0]], "payload": ["-1,0"],
                      "duration": ["1:1000:1000000"], "delay": ["0:3:1000000"], "modes": [[0, 1]],
                      "torque_limit": [[0.0], "-1"], "nonsense": [[1]]}.items():
        spec_cases += [({"grid": {key: b}}, key) for b in bads]
    for key, bads in {"draws": [0, -1, "10", 2.5], "seed": [-1, "0"],
                      "payload": [{"dist": "gamma"}, {"dist": "uniform", "low": 1.0, "high": 0.0}, 5.0,
                                  {"dist": "normal", "mean": 0.0}, {"dist": "normal", "mean": 0.0, "std": -1.0},
                                  {"dist": "lognormal", "median": -1.0, "sigma": 0.1}],
                      "controller": [{"dist": "uniform", "low": 0.0, "high": 1.0}]}.items():
        for b in bads:
            mc = {key: b} if key not in ("draws", "seed") else {key: b, "payload": {"dist": "uniform", "low": 0.0,
                                                                                    "high": 1.0}}
            if key != "draws":
                mc.setdefault("draws", 3)
            spec_cases.append(({"montecarlo": mc}, key if key != "payload" or isinstance(b, float) else "payload"))
    for key, bads in {"encoder_counts": [2, 10.5, "4096"], "angle_noise": [-1.0, "0"], "delay": [-1, 1.5],
                      "seed": [-1], "noise": [1.0]}.items():
        spec_cases += [({"sensors": {key: b}}, key) for b in bads]
    for key, bads in {"torque_limit": [0.0, -1.0, "200", [1.0]], "torque_rate_limit": [math.nan, True],
                      "limit": [1.0]}.items():
        spec_cases += [({"actuators": {key: b}}, key) for b in bads]
    for key, bads in {"metrics": [[], ["nope"], "overshoot"], "timeseries": ["yes", 1], "decimation": [0, "10"],
                      "variables": [["nope"], []], "format": ["csv"]}.items():
        spec_cases += [({"output": {key: b}}, key) for b in bads]
    for key, bads in {"workers": [0, "2"], "chunk_size": [0, 1.5], "engine": ["gpu"], "scheduler": [5],
                      "threads": [2]}.items():
        spec_cases += [({"execution": {key: b}}, key) for b in bads]
    for key, bads in {"case": ["liu2019", 5], "file": ["nope.toml", 5], "modes": [0, "2"], "name": ["x"]}.items():
        spec_cases += [({"arm": {key: b}}, key) for b in bads]
    for key, bads in {"final": [[1.0], "x", [1.0, math.nan]], "speed": [0.0, [1.0, 2.0, 3.0]], "initial": [["0", 0]],
                      "type": ["step"], "duration": [1.0]}.items():
        spec_cases += [({"trajectory": {key: b}}, key) for b in bads]
    spec_cases += [({"grd": {}}, "grd"), ({"plant": 5}, "plant"), ({"grid": [1, 2]}, "grid")]
    for data, field in spec_cases:
        add(f"SweepSpec.from_dict({data!r:.50})", lambda d=data: SweepSpec.from_dict(d), field)
    add("SweepSpec.from_dict(5)", lambda: SweepSpec.from_dict(5), "spec")
    for kw, field in [({"speed": "0,-1"}, "speed"), ({"controller": "lqr"}, "controller"),
                      ({"duration": -1.0}, "duration"), ({"dt": 1.0}, "dt"), ({"draws": 5}, "draws"),
                      ({"decimation": 0}, "decimation"), ({"case": "nope"}, "case"),
                      ({"montecarlo": {"payload": {"dist": "x"}}, "draws": 2}, "payload"),
                      ({"delay": "-1"}, "delay"), ({"plant_modes": "0"}, "modes"),
                      ({"grid": {"eso_omega0": "0,10"}}, "eso_omega0"), ({"metrics": ["x"]}, "metrics")]:
        add(f"build_spec({kw!r})", lambda k=kw: build_spec(**k), field)

    # the simulator's set-up checks (flexarm.simulation.check_run_settings)
    from flexarm.simulation.loop import check_run_settings, run_memory_bytes

    small = run_memory_bytes(100, 1, 1, 2, 6, 4, 3)
    for kw, field in [(dict(control_every=101), "control_every"), (dict(save_every=101), "save_every"),
                      (dict(delay=100), "delay"), (dict(delay=50, control_every=2), "delay"),
                      (dict(memory_budget=0), "memory_budget"), (dict(memory_budget="1e9"), "memory_budget"),
                      (dict(memory_budget=math.nan), "memory_budget"), (dict(memory_budget=1000), "duration"),
                      (dict(memory_budget=True), "memory_budget")]:
        args = dict(duration=0.05, dt=5e-4, n_steps=100, control_every=1, save_every=1, delay=0, bytes_needed=small)
        args.update(kw)
        add(f"check_run_settings({kw})", lambda a=args: check_run_settings(**a), field)
    huge = run_memory_bytes(2 * 10**11, 1, 1, 2, 6, 4, 3)
    add("check_run_settings(duration=1e8)", lambda: check_run_settings(1e8, 5e-4, 2 * 10**11, 1, 1, 0, huge),
        "save_every")

    # result readers
    from flexarm.simulation.results import load_result
    from flexarm.experiments.sweep import load_results, load_timeseries

    for bad in (None, 5, "run.csv", "/nonexistent/run.nc", "x"):
        add(f"load_result({bad!r})", lambda b=bad: load_result(b), "path")
    for bad in ("/nonexistent/store", None):
        add(f"load_results({bad!r})", lambda b=bad: load_results(b), "DIR" if bad else "root")
    for bad in ("case_id", [1, 2]):
        add(f"load_results(columns={bad!r})", lambda b=bad: load_results(_STORE, columns=b), "columns")
    add("load_timeseries(no store)", lambda: load_timeseries("/nonexistent/store"), "DIR")

    # timescale
    for bad in (0, 1, "10", 2.5, True, None if False else -3):
        add(f"perturbation_parameter(resolution={bad!r})",
            lambda b=bad: flexarm.perturbation_parameter(arm, resolution=b), "resolution")

    # seeded random multi-field mutations of Link, Sensors and Maneuver
    rng = np.random.default_rng(SEED)
    pools = {field: _bad_reals(*RANGES[field][:2]) for field in LINK}
    for k in range(60):
        f1, f2 = rng.choice(list(LINK), size=2, replace=False)
        b1 = pools[f1][rng.integers(len(pools[f1]))]
        kw = {**LINK, f1: b1, f2: LINK[f2] * float(rng.uniform(0.5, 2.0))}
        add(f"random Link #{k} {f1}={b1!r:.20}", lambda k_=kw: Link(**k_), f1)
    for k in range(30):
        field = ["angle_noise", "deflection_noise", "delay", "seed"][k % 4]
        bads = sensor_fields[field]
        b = bads[rng.integers(len(bads))]
        kw = {"encoder_counts": int(rng.integers(4, 1 << 16)), field: b}
        add(f"random Sensors #{k} {field}={b!r:.20}", lambda k_=kw: Sensors(**k_), field)
    return cases


def _make_store():
    """A minimal (empty) result store to read."""
    import tempfile

    from flexarm.experiments.sweep import build_spec
    from flexarm.experiments.sweep.store import ResultStore

    import atexit
    import shutil

    root = tempfile.mkdtemp(prefix="flexarm-fuzz-")
    atexit.register(shutil.rmtree, root, True)
    ResultStore(root, build_spec(duration=0.01)).close()
    return root


_STORE = _make_store()
CASES = _cases()


class _Hang(Exception):
    pass


@contextmanager
def _time_limit(seconds):
    if not hasattr(signal, "setitimer") or sys.platform.startswith("win"):  # pragma: no cover
        yield
        return

    def on_alarm(signum, frame):
        raise _Hang()

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def test_there_are_at_least_500_invalid_inputs():
    assert len(CASES) >= 500, len(CASES)
    assert len({label for label, _, _ in CASES}) > 0.9 * len(CASES)  # (nearly) all distinct


def test_every_invalid_input_is_refused_with_an_error_naming_the_field():
    problems = []
    t_all = time.perf_counter()
    for label, fn, field in CASES:
        t0 = time.perf_counter()
        try:
            with _time_limit(LIMIT_S):
                fn()
        except _Hang:
            problems.append(f"{label}: hangs (> {LIMIT_S} s)")
            continue
        except (ValueError, TypeError) as exc:
            msg = str(exc)
            if field.lower() not in msg.lower():
                problems.append(f"{label}: {type(exc).__name__} does not name {field!r}: {msg[:200]}")
            elif "\n" in msg.strip():
                problems.append(f"{label}: message is not one line: {msg[:200]!r}")
            continue
        except Exception as exc:  # any other type is a bug
            problems.append(f"{label}: {type(exc).__name__} (not ValueError/TypeError): {str(exc)[:200]}")
            continue
        problems.append(f"{label}: accepted silently ({time.perf_counter() - t0:.2f} s)")
    clear = len(CASES) - len(problems)
    print(f"API fuzz: {len(CASES)} invalid inputs tried, {clear} refused clearly, "
          f"{time.perf_counter() - t_all:.1f} s")
    assert not problems, f"{len(problems)} of {len(CASES)}:\n" + "\n".join(problems[:80])


@pytest.mark.parametrize("value", [1e-60, 1e60])
def test_absurd_but_finite_parameters_are_refused_before_the_modes(value):
    # the crash: finite extremes reached modes.py (ZeroDivisionError / OverflowError)
    for field in ("length", "density", "rigidity"):
        with pytest.raises(ValueError, match=rf"{field} = .* is out of range: must be in \["):
            Link(**{**LINK, field: value})
