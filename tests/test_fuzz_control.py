"""Fuzzing the controllers, the simulator, the analysis, the sweep and the reproduction with invalid inputs.

The second half of the API fuzz (``tests/test_fuzz_api.py`` has the model, sensors,
actuators, trajectories and sweep specs).  A seeded generator builds invalid inputs for

* :func:`flexarm.controllers.from_paper` -- every override, with the bad values of its
  kind (numbers, per-joint tuples, LQR weights, angles, booleans, choices, integers);
* :func:`flexarm.controllers.build` -- every *registered* controller
  (:func:`~flexarm.controllers.controller_names`) and every parameter it declares
  (:func:`~flexarm.controllers.controller_parameters`), so that controllers registered by
  other modules are fuzzed as soon as they are imported;
* every built-in part's constructor and :class:`~flexarm.controllers.Controller` itself
  (fields, roles, per-joint lengths against the design arm);
* :func:`flexarm.simulate` / :func:`flexarm.simulation.loop.prepare` (every argument),
  :func:`flexarm.load_result` (damaged and foreign files);
* the analysis entry points (``linearize_closed_loop``, ``joint_loop_margins``,
  ``sampled_loop_numerically``, ``linearize_sampled``, ``analyze_arm``,
  ``analyze_controller``) and ``case_criteria``;
* :func:`flexarm.experiments.sweep.run_sweep` (every argument) and
  :func:`flexarm.report.reproduction.run_reproduction` with its
  :class:`ReproductionSettings`.

Each must raise ``ValueError`` or ``TypeError`` with a one-line message naming the field,
within a time limit (a hang, another exception type or a silent acceptance is a
failure), and, where the call has expensive steps (the perturbation parameter and the
LQR design, the compiled loop, the linearisation, the result store, the reproduction's
design and workers), *before* any of them: they are replaced during the call by traps
(``tests/_fuzzing.py``), so reaching one is reported as "not refused before the work
started".  The valid baseline of every group is checked to be accepted (so that a
refusal is due to the bad field), and that every registered controller parameter is
fuzzed.
"""

from __future__ import annotations

import atexit
import functools
import math
import os
import shutil
import tempfile

import numpy as np
import pytest

import flexarm
from flexarm import Actuators, FlexibleArm, Sensors
from flexarm import controllers as C
from flexarm.control.trajectories import Maneuver

from _fuzzing import Case, fuzzed_controller_names, outcome, run_cases

SEED = 20240614
ARM = flexarm.cases.liu2018()  # two links, two modes each: 6 coordinates, lqr_Q of 8 entries
N, NQ, NP = ARM.n_joints, ARM.n_modes, ARM.n_coordinates
THREE = FlexibleArm(links=list(ARM.links) + [ARM.links[-1]], modes=1)  # a 3-link arm, for length mismatches
ONE = FlexibleArm(links=[ARM.links[0]], modes=1)
TRAJ = Maneuver(final=[1.0, 0.5], speed=2.0)
#: a directory for the file-path cases, made when the module is imported (the cases are built then, in every process
#: that collects this module) and removed when that process exits
SCRATCH = tempfile.mkdtemp(prefix="flexarm-fuzz-control-")
atexit.register(shutil.rmtree, SCRATCH, ignore_errors=True)

# --------------------------------------------------------------------------- value pools
NAN, INF = math.nan, math.inf
#: never a real number
NOT_NUMBERS = [None, "1.0", "abc", "", True, False, np.bool_(True), {"x": 1.0}, 1j, b"1", object(), [1.0], (2.0,),
               np.array([1.0, 2.0])]
NON_FINITE = [NAN, INF, -INF, np.float64("nan")]
#: never a sequence of N real numbers
BAD_VECTORS = [None, "1.0, 2.0", 5.0, True, {"x": 1.0}, object(), [], [1.0], [1.0] * (N + 1), [1.0, "2"], [1.0, NAN],
               [1.0, INF], [True, 1.0], [None, 1.0], [[1.0, 2.0]], np.zeros((N, N)), np.array(["a", "b"]), [1.0, 1j]]
#: never N joint angles
BAD_ANGLES = BAD_VECTORS + [[1e60, 0.0], [0.0, -1001.0], np.array([2e3, 0.0])]
BAD_BOOLEANS = ["no", "false", "False", "yes", "true", "", 0, 1, 1.0, None, [True], np.array([True]), "0"]
BAD_DT = [None, "5e-4", 0.0, -5e-4, NAN, INF, 1e60, 0.05, 1e-300, True, [5e-4], 1j]
BAD_CONTROL_EVERY = [0, -1, 2.5, "1", True, None, NAN, INF, 1e60, [1], 1j]


def _bad_reals(field):
    """Non-numbers, non-finite values and values outside ``RANGES[field]`` (and absurd magnitudes)."""
    low, high = flexarm._validation.RANGES[field][:2]
    out = NOT_NUMBERS + NON_FINITE + [1e60, -1e60, high * 10]
    out += [0.0, -1.0, 1e-300, low / 10] if low > 0 else ([-1e-9, -1.0] if low == 0 else [])
    return out


def _bad_per_joint(field):
    """A scalar or a per-joint sequence that is wrong: as :func:`_bad_reals`, plus wrong sequences."""
    low, high = flexarm._validation.RANGES[field][:2]
    out = [v for v in _bad_reals(field) if not isinstance(v, (list, tuple, np.ndarray))]
    out += [[], [1.0] * (N + 1), [high, "1"], [high, NAN], [high, True], [[high, high]], np.zeros((N, N)),
            [high, high * 10], (low / 10 if low > 0 else -1.0, high), [None, high], np.array(["a", "b"])]
    return out


def _bad_ints(low, high=None):
    out = [None, "3", "abc", True, False, 2.5, float(low) + 0.5, low - 1, -(10**20), NAN, INF, 1j, [low], {"x": low}]
    if high is not None:
        out += [high + 1, 10**30, 1e60]
    return out


#: The valid parameters of a registered controller (and of every ``PREFIX+NAME`` wrapping it) on ``ARM`` that the
#: build fuzz perturbs.  pd-strain's default ``zeta = 0.3`` is a property of the default arm ``geared_two_link``,
#: not reachable on liu2018: there the paper's joint PD (kd M_ii against the hub-less joints) leaves the lightly
#: damped closed-loop mode at 88.4 rad/s (damping 0.029, near the locked-joint 88.7 rad/s, not the free-joint 62 rad/s
#: the design assumes) and modal rate feedback of free-joint mode 1 only lowers its damping; mode 2's direction
#: raises it to at most 0.044 (tests/test_strain_feedback.py, docs/controllers.md), hence 0.04 on mode 2.
BASELINE_PARAMETERS = {"pd-strain": {"strain_mode": 2, "zeta": 0.04}}
#: (parameter, value) pairs of the universal bad values that are legitimate for that parameter, documented:
#: adrc-payload's ``forgetting_time = inf`` is no forgetting (docs/reliability.md).
LEGITIMATE = (("forgetting_time", INF),)
FUZZED_NAMES = fuzzed_controller_names()


def baseline_parameters(name):
    """``BASELINE_PARAMETERS`` of ``name`` or of the controller a ``PREFIX+NAME`` wraps."""
    from flexarm.control.composite import _wrapped

    w = _wrapped(name)
    return dict(BASELINE_PARAMETERS.get(w[1] if w else name, {}))


# --------------------------------------------------------------------------- guards: the expensive steps
DESIGN = (("flexarm.control.composite", "perturbation_parameter"), ("flexarm.control.composite", "fast_subsystem"))
#: The design steps of the registered builders: refusing a bad parameter after one of them is too late.
BUILD_DESIGN = DESIGN + (("flexarm.control.strain_feedback", "design_strain_rate_feedback"),
                         ("flexarm.control.full_lqr", "full_lqr_design"))
RUN = (("flexarm.simulation.loop", "_part_arrays"), ("flexarm.simulation.loop", "run_compiled"),
       ("flexarm.simulation._reference", "run_reference"))
LINEARISE = (("flexarm.analysis.linearization", "plant_linearization"),
             ("flexarm.analysis.linearization", "_closed_loop_parts"),
             ("flexarm.simulation.loop", "_part_arrays"))
SWEEP = (("flexarm.experiments.sweep.runner", "ResultStore"), ("flexarm.experiments.sweep.runner", "_run_locked"),
         ("flexarm.experiments.sweep.runner", "check_runnable"))
REPRODUCE = (("flexarm.experiments.reproduce.pipeline", "design_quantities"),
             ("flexarm.experiments.reproduce.pipeline", "start_workers"),
             ("flexarm.experiments.reproduce.pipeline", "warm_up"),
             ("flexarm.experiments.reproduce.pipeline", "simulator_cache_is_warm"),
             ("flexarm.experiments.reproduce.pipeline", "run_all"))


# =========================================================================== the cases
def _controller_cases(add):
    # ---- from_paper: every override with the bad values of its kind
    per_joint = {"poles": "bandwidth", "kp": "virtual_kp", "kd": "virtual_kd", "torque_kp": "torque_kp",
                 "torque_kd": "torque_kd", "alpha_p": "fal_alpha", "delta_p": "fal_delta", "alpha_d": "fal_alpha",
                 "delta_d": "fal_delta", "td_r1": "td_speed", "td_h10": "td_filter", "td_r2": "td_speed",
                 "td_h20": "td_filter", "eso_omega0": "bandwidth"}
    bads = {key: _bad_per_joint(rng) for key, rng in per_joint.items()}
    for key in ("torque_kp", "torque_kd"):  # None: kp M_ii, the default
        bads[key] = [v for v in bads[key] if v is not None]
    bads["alpha_p"] += [1.5, [0.5, 1.01]]
    bads["alpha_d"] += [1.0001, [0.0, 0.5]]
    bads.update({
        "mu": [v for v in _bad_reals("perturbation") if v is not None], "rate_td_r": _bad_reals("td_speed"),
        "rate_td_h0": [v for v in _bad_reals("td_filter") if v is not None],
        "eso_extended_states": _bad_ints(1, 10), "lqr_schedule": [v for v in _bad_ints(2, 3600) if v is not None],
        "mu_resolution": [v for v in _bad_ints(2) if v is not None] + [10**6, 10**9, 1e60],
        "fast": BAD_BOOLEANS, "boundary_layer_correction": BAD_BOOLEANS,
        "eso_discretization": ["ZOH", "tustin", "", None, 1, ["zoh"], True],
        "rate_source": ["TD", "measured", "", None, 1, ["td"]], "eso_input": ["Applied", "", None, 0, True],
        "lqr_Q": [v for v in BAD_VECTORS if not (isinstance(v, list) and len(v) == 2 * NQ)]
        + [[1.0] * (2 * NQ - 1), [-1.0] + [1.0] * (2 * NQ - 1), [1e60] * (2 * NQ), ["1"] * (2 * NQ), 10.0],
        "lqr_R": BAD_VECTORS + [[0.0, 1.0], [-1.0, 1.0], [1e60, 1.0], [1e-300, 1.0], 10.0],
        "lqr_theta": [v for v in BAD_ANGLES if v is not None], "initial_theta": BAD_ANGLES,
    })
    for key, values in bads.items():
        for bad in values:
            add(f"from_paper(adrc-npd, {key}={bad!r:.30})", lambda k=key, b=bad: C.from_paper("adrc-npd", ARM, **{k: b}),
                key, DESIGN)
    for name in ("pd", "adrc-pd"):  # the other schemes run the same checks: a sample
        for key in ("kp", "fast", "lqr_Q", "mu", "eso_extended_states", "lqr_theta"):
            for bad in bads[key][:6]:
                add(f"from_paper({name}, {key}={bad!r:.30})", lambda n=name, k=key, b=bad: C.from_paper(n, ARM, **{k: b}),
                    key, DESIGN)
    for bad in ("ADRC-PD", "lqr", "", None, 5, "pd "):
        add(f"from_paper(name={bad!r})", lambda b=bad: C.from_paper(b, ARM), "name", DESIGN)
    for bad in (None, "liu2018", 5, flexarm.cases.liu2018, [ARM]):
        add(f"from_paper(arm={bad!r:.30})", lambda b=bad: C.from_paper("adrc-pd", b), "arm", DESIGN)
    add("from_paper(bogus=1)", lambda: C.from_paper("adrc-pd", ARM, bogus=1), "bogus", DESIGN)
    add("from_paper(lqr_schedule=8) on 3 links", lambda: C.from_paper("adrc-pd", THREE, lqr_schedule=8), "lqr_schedule",
        DESIGN)
    add("from_paper(kp on 3 links, 2 entries)", lambda: C.from_paper("adrc-pd", THREE, kp=[6.25, 6.25]), "kp", DESIGN)
    # a Riccati equation without an accurate stabilising solution: refused naming mu and the weights (after the
    # perturbation parameter, which is given here; never scipy's message)
    th = (0.0, 1.57)
    for kw, field in [({"mu": 1e-7}, "mu"), ({"mu": 1e-8}, "mu"), ({"lqr_Q": [0.0] * (2 * NQ)}, "lqr_Q"),
                      ({"lqr_R": [1e-12, 1e12]}, "lqr_R")]:
        add(f"from_paper(Riccati {kw})", lambda k=kw: C.from_paper("adrc-pd", ARM, lqr_theta=th, **{"mu": 0.0167, **k}),
            field, (("flexarm.control.composite", "perturbation_parameter"),))

    # ---- build: every registered controller and every parameter it declares (a sample of the wrapper
    # names, _fuzzing.fuzzed_controller_names), on its valid baseline (BASELINE_PARAMETERS), the design traps on
    universal = [object(), 1j, b"\x00", NAN, INF, -INF, {"__bogus__": 1.0}, "no", "1.0", [[["x"]]]]
    for name in FUZZED_NAMES:
        for bad in (None, "liu2018", 5, flexarm.cases.liu2018, ARM.links):
            add(f"build({name}, arm={bad!r:.30})", lambda n=name, b=bad: C.build(n, b), "arm", BUILD_DESIGN)
        declared = C.controller_parameters(name)
        if declared is None:
            continue
        base = baseline_parameters(name)
        add(f"build({name}, __bogus__=1)", lambda n=name, k=base: C.build(n, ARM, **k, __bogus__=1.0), "__bogus__",
            BUILD_DESIGN)
        for param in sorted(declared):
            for bad in universal:
                if any(param == p and bad is v for p, v in LEGITIMATE):
                    continue
                add(f"build({name}, {param}={bad!r:.20})",
                    lambda n=name, p=param, b=bad, k=base: C.build(n, ARM, **{**k, p: b}), param, BUILD_DESIGN)
    for bad in ("nonsense", "", None, 5, "PD"):
        add(f"build({bad!r})", lambda b=bad: C.build(b, ARM), "controller")
        add(f"controller_parameters({bad!r})", lambda b=bad: C.controller_parameters(b), "controller")
    for kw, field in [({"name": ""}, "name"), ({"name": 5}, "name"), ({"name": " pd"}, "name"),
                      ({"builder": 5}, "builder"), ({"name": "pd"}, "already registered")]:
        args = {"name": "fuzz-never-registered", "builder": lambda arm: None, **kw}
        add(f"register({kw})", lambda a=args: C.register(a["name"], a["builder"]), field)

    # ---- the built-in parts' constructors
    good = {
        C.TDPrefilter: dict(r1=3000.0, h10=0.04, r2=1500.0, h20=0.03),
        C.ExtendedStateObserver: dict(omega0=20.0),
        C.DeflectionRateTD: dict(),
        C.ADRCFeedback: dict(),
        C.JointPD: dict(kp=100.0, kd=10.0),
        C.LQRFastLaw: dict(gains=np.zeros((N, 2 * NQ)), mu=0.0167),
    }
    fields = {
        C.TDPrefilter: {"r1": "td_speed", "h10": "td_filter", "r2": "td_speed", "h20": "td_filter"},
        C.ExtendedStateObserver: {"omega0": "bandwidth"},
        C.DeflectionRateTD: {"r": "td_speed", "h0": "td_filter"},
        C.ADRCFeedback: {"kp": "virtual_kp", "kd": "virtual_kd", "alpha_p": "fal_alpha", "delta_p": "fal_delta",
                         "alpha_d": "fal_alpha", "delta_d": "fal_delta"},
        C.JointPD: {"kp": "torque_kp", "kd": "torque_kd"},
        C.LQRFastLaw: {"mu": "perturbation"},
    }
    scalar_only = {"r", "h0", "mu"}
    for cls, flds in fields.items():
        for fld, rng in flds.items():
            values = _bad_reals(rng) if fld in scalar_only else [
                v for v in _bad_per_joint(rng) if not (isinstance(v, list) and len(v) == N + 1)]
            for bad in values:
                if fld == "h0" and bad is None:
                    continue  # None: the control period
                add(f"{cls.__name__}({fld}={bad!r:.30})", lambda c=cls, f=fld, b=bad: c(**{**good[c], f: b}), fld)
    for bad in [0.0, -0.0, 1e-300, 1e60, -1e60, NAN, "1", True, np.bool_(True), b"1", None, 1j, [1.0, 0.0], [], object()]:
        add(f"ExtendedStateObserver(b0={bad!r:.30})", lambda b=bad: C.ExtendedStateObserver(omega0=20.0, b0=b), "b0")
    for bad in _bad_ints(1, 10):
        add(f"ExtendedStateObserver(extended_states={bad!r})",
            lambda b=bad: C.ExtendedStateObserver(omega0=20.0, extended_states=b), "extended_states")
    for bad in ["ZOH", "tustin", "", None, 1]:
        add(f"ExtendedStateObserver(discretization={bad!r})",
            lambda b=bad: C.ExtendedStateObserver(omega0=20.0, discretization=b), "discretization")
    for bad in ["PD", "fal", "", None, 1, True]:
        add(f"ADRCFeedback(law={bad!r})", lambda b=bad: C.ADRCFeedback(law=b), "law")
    for bad in ["K", None, {"a": 1}, object(), 1j, 5.0, [["a"] * 8] * 2, np.full((N, 2 * NQ), NAN), np.zeros(0),
                np.zeros((2, 2, 2, 2)), [[1.0, True]], np.array([["1", "2"]])]:
        add(f"LQRFastLaw(gains={bad!r:.30})", lambda b=bad: C.LQRFastLaw(gains=b, mu=0.0167), "gains")
    for bad in BAD_BOOLEANS:
        add(f"LQRFastLaw(boundary_layer_correction={bad!r})",
            lambda b=bad: C.LQRFastLaw(gains=np.zeros((N, 2 * NQ)), mu=0.0167, boundary_layer_correction=b),
            "boundary_layer_correction")
    for cls in (C.TDPrefilter, C.ExtendedStateObserver, C.DeflectionRateTD, C.ADRCFeedback, C.JointPD,
                C.MassDecoupling, C.LQRFastLaw, C.NoPrefilter, C.NoDecoupling, C.NoFastLaw):
        add(f"{cls.__name__}(bogus=1)", lambda c=cls: c(**good.get(c, {}), bogus=1), "bogus")

    # ---- Controller: its fields, the roles, the parts' sizes against the design arm
    pd_law = C.JointPD(kp=100.0, kd=10.0)
    base = dict(design_arm=ARM, slow_law=pd_law)
    for fld, values in {
        "name": [None, "", 5, b"x", ["pd"]],
        "design_arm": [None, "liu2018", 5, flexarm.cases.liu2018, pd_law],
        "prefilter": [None, "td", 5, pd_law, C.MassDecoupling()],
        "estimator": ["eso", 5, [5], (pd_law,), {"a": 1}, [None], (C.TDPrefilter(**good[C.TDPrefilter]),)],
        "slow_law": [None, "pd", C.TDPrefilter(**good[C.TDPrefilter]), 5],
        "decoupling": [None, "mass", 5, C.NoFastLaw()],
        "fast_law": [None, "lqr", 5, C.MassDecoupling()],
        "eso_input": ["Applied", "", None, 5, True],
    }.items():
        for bad in values:
            add(f"Controller({fld}={bad!r:.30})", lambda f=fld, b=bad: C.Controller(**{**base, f: b}), fld)
    add("Controller(bogus=1)", lambda: C.Controller(**base, bogus=1), "bogus")
    add("Controller() without a slow law", lambda: C.Controller(design_arm=ARM), "slow_law")
    three = [1.0, 2.0, 3.0]
    for label, kw, fld in [
        ("TDPrefilter r1 x3", {"prefilter": C.TDPrefilter(**{**good[C.TDPrefilter], "r1": [3000.0] * 3})}, "r1"),
        ("ESO omega0 x3", {"estimator": C.ExtendedStateObserver(omega0=three)}, "omega0"),
        ("ESO b0 x3", {"estimator": C.ExtendedStateObserver(omega0=20.0, b0=three)}, "b0"),
        ("ADRCFeedback kd x3", {"slow_law": C.ADRCFeedback(kd=three)}, "kd"),
        ("JointPD kp x3", {"slow_law": C.JointPD(kp=three, kd=1.0)}, "kp"),
        ("LQRFastLaw (3, 2 nq)", {"fast_law": C.LQRFastLaw(gains=np.zeros((3, 2 * NQ)), mu=0.0167)}, "gains"),
        ("LQRFastLaw (n, 2 nq - 1)", {"fast_law": C.LQRFastLaw(gains=np.zeros((N, 2 * NQ - 1)), mu=0.0167)}, "gains"),
    ]:
        add(f"Controller({label})", lambda k=kw: C.Controller(**{**base, **k}), fld)
    add("Controller(gain schedule on 3 links)", lambda: C.Controller(
        design_arm=THREE, slow_law=pd_law, fast_law=C.LQRFastLaw(gains=np.zeros((4, 3, 2 * THREE.n_modes)), mu=0.01)),
        "gain schedule")


def _simulate_cases(add):
    ctrl = C.from_paper("pd", ARM)
    base = dict(arm=ARM, controller=ctrl, trajectory=TRAJ, duration=0.01)  # 20 steps
    x_far = np.zeros(NP)
    x_far[0] = 2.0e3
    q_far = np.zeros(NP)
    q_far[N] = 5.0  # a modal coordinate beyond the link's length (2 m)
    values = {
        "arm": [None, "liu2018", 5, flexarm.cases.liu2018, ctrl, THREE],
        "controller": [None, "adrc-pd", 5, ARM, C.JointPD(kp=1.0, kd=1.0)],
        "trajectory": [None, "maneuver", {"type": "maneuver"}, 5, Maneuver(final=[1.0, 1.0, 1.0], speed=1.0)],
        "duration": _bad_reals("run_duration") + [0.30001, 1e8, 1.0001e-3],
        "dt": BAD_DT,
        "plant": ["liu2018", 5, {"links": []}, flexarm.cases.liu2018, THREE, ONE, ctrl],
        "control_every": BAD_CONTROL_EVERY + [21],
        "save_every": BAD_CONTROL_EVERY + [21, 10**9],
        "x0": ["0", 0.0, [0.0] * (NP - 1), [0.0] * (NP + 1), np.zeros((NP, 1)), ["0"] * NP, [True] * NP, [NAN] * NP,
               {"x": 0}, object(), np.array(["a"] * NP), [INF] + [0.0] * (NP - 1), x_far, q_far],
        "xd0": ["0", 0.0, [0.0] * (NP - 1), np.zeros((NP, 2)), ["0"] * NP, [False] * NP, [NAN] * NP, {"x": 0},
                np.array(["a"] * NP)],
        "divergence_limit": [v for v in _bad_reals("divergence_limit") if v is not None] + [0.0, 1e7],
        "sensors": ["ideal", 5, {"delay": 1}, Actuators(), [Sensors()]],
        "actuators": ["none", 5, {"torque_limit": 1.0}, Sensors(), [Actuators()]],
        "memory_budget": ["1e9", 0, -1.0, NAN, INF, True, [1e9], np.zeros((2, 2)), 1j, 1000],
    }
    fields = {"memory_budget": "memory_budget"}
    for arg, bads in values.items():
        for bad in bads:
            add(f"simulate({arg}={bad!r:.30})", lambda a=arg, b=bad: flexarm.simulate(**{**base, a: b}),
                fields.get(arg, arg), RUN)
    # settings that only make sense together
    add("simulate(duration=0.01, dt=3e-4)", lambda: flexarm.simulate(**{**base, "dt": 3e-4}), "duration", RUN)
    add("simulate(sensors delay of the whole run)", lambda: flexarm.simulate(**base, sensors=Sensors(delay=20)),
        "delay", RUN)
    add("simulate(3 torque limits on 2 joints)",
        lambda: flexarm.simulate(**base, actuators=Actuators(torque_limit=[1.0, 2.0, 3.0])), "torque_limit", RUN)
    add("simulate(bogus=1)", lambda: flexarm.simulate(**base, bogus=1), "bogus", RUN)
    from flexarm.simulation.loop import prepare

    for arg in ("arm", "controller", "trajectory", "duration", "dt", "x0", "divergence_limit", "memory_budget"):
        for bad in values[arg][:4]:
            add(f"prepare({arg}={bad!r:.30})", lambda a=arg, b=bad: prepare(**{**base, a: b}), arg, RUN)


def _result_files():
    """A valid result file and damaged / foreign ones: ``[(label, path, field)]``."""
    import xarray as xr

    from flexarm.simulation.results import SimulationResult

    T = 4
    t = np.arange(T) * 5e-4
    z2, zq = np.zeros((T, N)), np.zeros((T, NQ))
    res = SimulationResult(t=t, theta=z2, dtheta=z2, q=zq, dq=zq, theta_d=z2, tau_s=z2, tip_deflection=z2,
                           end_effector=np.zeros((T, 2)), controller="pd", trajectory=TRAJ, dt=5e-4,
                           control_period=5e-4, eso=np.zeros((T, N, 3)))
    good = os.path.join(SCRATCH, "good.nc")
    res.save(good)
    files = []

    def variant(label, field, edit):
        path = os.path.join(SCRATCH, f"bad{len(files)}.nc")
        with xr.open_dataset(good, engine="scipy", decode_times=False) as ds:
            ds = edit(ds.load())
        ds.to_netcdf(path, engine="scipy")
        files.append((label, path, field))

    for var in ("theta", "dtheta", "theta_d", "tau_s", "tip_deflection", "end_effector", "q", "dq", "time"):
        variant(f"without {var}", var, lambda ds, v=var: ds.drop_vars(v))
    for attr in ("controller", "dt", "control_period", "trajectory"):
        variant(f"without attribute {attr}", attr, lambda ds, a=attr: _drop_attr(ds, a))
    for attr, value in [("trajectory", "not json"), ("trajectory", '{"type": "spiral"}'), ("trajectory", "[1, 2]"),
                        ("trajectory", '{"type": "maneuver", "final": [1.0, 2.0, 3.0], "speed": 1.0}'),
                        ("dt", "abc"), ("dt", -1.0), ("dt", np.nan), ("control_period", "fast"), ("controller", ""),
                        ("n_eso_states", "three"), ("n_eso_states", -2)]:
        variant(f"attribute {attr} = {value!r}", attr, lambda ds, a=attr, v=value: _set_attr(ds, a, v))
    variant("theta with NaN time", "t", lambda ds: ds.assign_coords(time=[0.0, np.nan, 1e-3, 1.5e-3]))
    variant("time not increasing", "t", lambda ds: ds.assign_coords(time=[0.0, 2e-3, 1e-3, 3e-3]))
    variant("theta over the wrong dimensions", "theta", lambda ds: ds.assign(theta=(("time", "axis"), np.zeros((T, 2)))))
    variant("tau_s of another length", "tau_s",
            lambda ds: ds.drop_vars("tau_s").assign(tau_s=(("t2", "joint"), np.zeros((T + 1, N)))))
    raw = open(good, "rb").read()
    for label, data in [("truncated", raw[: len(raw) // 2]), ("empty", b""), ("garbage", bytes(range(256)) * 8),
                        ("a text file", b"time,theta\n0,1\n")]:
        path = os.path.join(SCRATCH, f"raw{len(files)}.nc")
        with open(path, "wb") as fh:
            fh.write(data)
        files.append((label, path, "path"))
    foreign = os.path.join(SCRATCH, "foreign.nc")
    xr.Dataset({"temperature": ("x", np.arange(3.0))}).to_netcdf(foreign, engine="scipy")
    files.append(("a NetCDF file of another program", foreign, "time"))
    folder = os.path.join(SCRATCH, "folder.nc")
    os.makedirs(folder, exist_ok=True)
    files.append(("a directory", folder, "path"))
    return good, files


def _drop_attr(ds, name):
    ds.attrs.pop(name, None)
    return ds


def _set_attr(ds, name, value):
    ds.attrs[name] = value
    return ds


def _result_cases(add):
    good, files = _result_files()
    flexarm.load_result(good)  # the valid file loads (checked again in test_valid_baselines_are_accepted)
    for label, path, field in files:
        add(f"load_result({label})", lambda p=path: flexarm.load_result(p), field)
    for bad in (None, 5, b"run.nc", ["run.nc"], os.path.join(SCRATCH, "missing.nc"), os.path.join(SCRATCH, "r.csv"),
                "", "\x00.nc"):
        add(f"load_result({bad!r:.40})", lambda b=bad: flexarm.load_result(b), "path")
    from flexarm.simulation.results import SimulationResult

    for bad in (None, 5, "ds", {"time": [0.0]}):
        add(f"SimulationResult.from_xarray({bad!r})", lambda b=bad: SimulationResult.from_xarray(b), "ds")


def _analysis_cases(add):
    from flexarm.analysis import case_criteria as cc
    from flexarm.analysis.linearization import (joint_loop_margins, linearize_closed_loop, linearize_sampled,
                                                sampled_loop_numerically)
    from flexarm.analysis.summary import analyze_arm, analyze_controller

    ctrl = C.from_paper("adrc-pd", ARM)
    custom = C.Controller(name="custom-pd", design_arm=ARM, slow_law=C.JointPD(kp=100.0, kd=10.0))
    th = (0.0, 0.5)
    common = {
        "controller": [None, "adrc-pd", 5, ARM, C.JointPD(kp=1.0, kd=1.0)],
        "theta0": BAD_ANGLES,
        "plant": ["liu2018", 5, 1.0, [ARM], THREE, ONE, ctrl],
        "dt": BAD_DT,
        "control_every": BAD_CONTROL_EVERY + [10**6],
    }
    for fn, extra in [(linearize_closed_loop, {"sampled": BAD_BOOLEANS}),
                      (joint_loop_margins, {"sampled": BAD_BOOLEANS, "points": _bad_ints(100, 10**6),
                                            "method": ["Analytic", "exact", "", None, 1]}),
                      (sampled_loop_numerically, {"step": [v for v in _bad_reals("difference_step") if v is not None]}),
                      (linearize_sampled, {})]:
        for arg, bads in {**common, **extra}.items():
            for bad in bads:
                if arg == "points" and bad is None:
                    continue
                kw = {"controller": ctrl, "theta0": th, arg: bad}
                if fn is joint_loop_margins and arg != "sampled":
                    kw.setdefault("sampled", True)
                add(f"{fn.__name__}({arg}={bad!r:.30})", lambda f=fn, k=kw: f(**k), arg, LINEARISE)
    add("linearize_closed_loop(custom controller)", lambda: linearize_closed_loop(custom, th), "controller", LINEARISE)
    add("joint_loop_margins(custom, method=analytic)",
        lambda: joint_loop_margins(custom, th, sampled=True, method="analytic"), "method", LINEARISE)
    add("joint_loop_margins(custom, continuous)", lambda: joint_loop_margins(custom, th), "sampled", LINEARISE)
    for bad in (None, "liu2018", 5, ctrl):
        add(f"analyze_arm(arm={bad!r:.30})", lambda b=bad: analyze_arm(b), "arm",
            (("flexarm.model.timescale", "_lowest_free_frequency"),))
    for bad in _bad_ints(2) + [10**6, 10**9]:
        if bad is None:
            continue
        add(f"analyze_arm(resolution={bad!r})", lambda b=bad: analyze_arm(ARM, resolution=b), "resolution",
            (("flexarm.model.timescale", "_lowest_free_frequency"),))
    for arg, bads in {"controller": [None, "adrc-pd", 5, ARM], "theta": BAD_ANGLES, "dt": BAD_DT}.items():
        for bad in bads:
            if arg == "theta" and bad is None:
                continue
            kw = {"controller": ctrl, arg: bad}
            add(f"analyze_controller({arg}={bad!r:.30})", lambda k=kw: analyze_controller(**k), arg, LINEARISE)

    # case criteria
    bad_theta2 = ["abc", "1.0", True, {"x": 1.0}, 1j, object(), NAN, INF, [], [NAN], [1e60], ["0"], [True], [[0.0]],
                  np.zeros((2, 2)), [0.0, None]]
    no_design = (("flexarm.control.composite", "from_paper"), ("flexarm.simulation.loop", "simulate"))
    bad_ctrls = [["lqr"], 5, [None], [], "lqr", {"pd": 1}, ("pd", 5)]
    for arg, bads in {"arm": [None, "liu2018", ONE, 5], "theta2": bad_theta2,
                      "payload_increase": _bad_reals("payload_increase"), "controllers": bad_ctrls, "dt": BAD_DT,
                      "margins": BAD_BOOLEANS, "points": [v for v in _bad_ints(100, 10**6) if v is not None]}.items():
        for bad in bads:
            kw = {"arm": ARM, "theta2": [0.0], "margins": False, arg: bad}
            add(f"linear_stability({arg}={bad!r:.30})", lambda k=kw: cc.linear_stability(**k), arg, no_design)
    for arg, bads in {"arm": [None, ONE], "theta2": bad_theta2, "dt": BAD_DT}.items():
        for bad in bads:
            kw = {"arm": ARM, "theta2": [0.0], arg: bad}
            add(f"rk4_resolution({arg}={bad!r:.30})", lambda k=kw: cc.rk4_resolution(**k), arg,
                (("flexarm.model.arm", "FlexibleArm.natural_frequencies"),))
    bad_limits = ["abc", [1.0], [1.0, -1.0], [1.0, "2"], [1.0, NAN], 5.0, {"x": 1.0}, [0.0, 1.0], [True, 1.0],
                  np.zeros((2, 2)), [1e60, 1.0]]
    for arg, bads in {"arm": [None, ONE], "speeds": ["2", [], [0.0], [-1.0], [1e60], [NAN], None, {"x": 1.0}, [True],
                                                     np.zeros((2, 2)), 1e5],
                      "final": BAD_ANGLES, "payload_increase": _bad_reals("payload_increase"), "controllers": bad_ctrls,
                      "duration": [0.0, -1.0, "6", NAN, None, True, INF], "dt": BAD_DT, "torque_limits": bad_limits,
                      "speed_limits": bad_limits,
                      "deflection_limit": [0.0, 1.0, -0.1, "0.05", None, NAN, True, [0.05]]}.items():
        for bad in bads:
            kw = {"arm": ARM, "speeds": [2.0], "duration": 0.01, "controllers": ["pd"], arg: bad}
            add(f"maneuver_envelope({arg}={bad!r:.30})", lambda k=kw: cc.maneuver_envelope(**k), arg, no_design)
    for bad in [v for v in _bad_ints(1, 10**6) if v is not None] + [0]:
        add(f"theta2_grid({bad!r})", lambda b=bad: cc.theta2_grid(b), "points")


def _experiment_cases(add):
    from flexarm.experiments.reproduce import default_settings
    from flexarm.report.reproduction import run_reproduction
    from flexarm.experiments.reproduce.config import ReproductionSettings
    from flexarm.experiments.sweep import build_spec, run_sweep

    spec = build_spec(duration=0.01)
    a_file = os.path.join(SCRATCH, "a_file.txt")
    with open(a_file, "w") as fh:
        fh.write("not a directory\n")
    unwritable = "/proc/flexarm-fuzz/out"
    out = os.path.join(SCRATCH, "never-created")
    for arg, bads in {
        "spec": [None, {}, "spec.toml", 5, spec.to_dict() if hasattr(spec, "to_dict") else {"grid": {}}],
        "out": [None, 5, "", b"store", a_file, unwritable, ["store"]],
        "workers": [0, -1, 2.5, "2", True, NAN, [2]],
        "scheduler": ["localhost", "tcp://", "abc", "tcp://host:port", 5, 1.5, True, ["tcp://h:1"], object()],
        "engine": ["gpu", "", 0, 0.0, [], "Serial", True],
        "chunk_size": [0, -1, 1.5, "10", True, NAN],
        "progress": BAD_BOOLEANS[:8], "compact": BAD_BOOLEANS[:8], "batch": BAD_BOOLEANS[:8],
        "max_in_flight": [0, -1, 1.5, "4", True, NAN, INF],
    }.items():
        for bad in bads:
            kw = {"spec": spec, "out": out, "workers": 1, "progress": False, arg: bad}
            add(f"run_sweep({arg}={bad!r:.30})", lambda k=kw: run_sweep(**k), arg, SWEEP)
    add("run_sweep(engine=dask, no scheduler)", lambda: run_sweep(spec, out, engine="dask"), "scheduler", SWEEP)
    add("run_sweep(engine=serial, scheduler)", lambda: run_sweep(spec, out, engine="serial", scheduler="tcp://h:8786"),
        "engine", SWEEP)
    add("run_sweep(bogus=1)", lambda: run_sweep(spec, out, bogus=1), "bogus", SWEEP)

    # the reproduction's settings, field by field
    q = default_settings(quick=True)
    speeds = _bad_reals("speed")
    settings_bad = {
        "quick": BAD_BOOLEANS, "duration": _bad_reals("run_duration") + [1.00001],
        "dt": BAD_DT, "final": BAD_ANGLES + [[1.0, 0.5, 0.2]],
        "slow_speed": speeds, "fast_speed": speeds, "error_speed": speeds,
        "payload_increase": _bad_reals("payload_increase"),
        "speed_grid": [(), [], None, 5.0, "1,2", [0.0], [2.0, -1.0], [2.0, "5"], [NAN], [1e60], {"x": 1.0}, [[2.0]]],
        "payload_levels": [(), None, [-1.0], [0.0, NAN], ["0"], [1e60], 3.0],
        "payload_speed_grid": [(), None, [0.0], [True], [INF]],
        "band": [0.0, 1.0, -0.1, "0.02", None, NAN, True],
        "vibration_fraction": [0.0, 1.0, 1.5, "0.05", None, NAN],
        "deflection_limit": [0.0, -1.0, 1e60, "1", NAN, True, [1.0]],
        "animation_duration": [0.0, -1.0, "1", None, NAN, INF, True, 100.0],
        "animation_frame_step": [0.0, -1.0, "0.1", None, NAN, True, 1e-9, 50.0],
        "animation_fps": _bad_ints(1, 240) + [0],
        "figure_dpi": _bad_ints(10, 2400) + [0, 5],
        "controllers": [None, "", (), ("lqr",), ("pd", "pd"), 5, (None,), ("pd", 5), True],
    }
    for fld, bads in settings_bad.items():
        for bad in bads:
            add(f"ReproductionSettings({fld}={bad!r:.30})", lambda f=fld, b=bad: q.replace(**{f: b}), fld)

    # the robustness studies' settings (run_reproduction(extended_settings=...)), field by field
    from flexarm.experiments.reproduce.extended import default_extended_settings

    e = default_extended_settings(quick=True)
    bad_int_lists = lambda low: [None, 5, "1,2", [], [low - 1], [1.5], ["2"], [True], [NAN], [[1]]]  # noqa: E731
    extended_bad = {
        "quick": BAD_BOOLEANS[:6], "liu2018_record": BAD_BOOLEANS[:6], "case": [5, 1.5, ["liu2018"], {"a": 1}],
        "duration": _bad_reals("run_duration"), "dt": BAD_DT, "speed": _bad_reals("speed"),
        "band": [0.0, 1.0, "0.02", None, NAN], "final": BAD_ANGLES,
        "noise_levels": [None, 0.01, [], [-1e-3], [10.0], ["0"], [NAN], [True]],
        "deflection_noise_ratio": _bad_reals("deflection_noise"),
        "encoder_counts": bad_int_lists(4) + [[2**40]], "delays": bad_int_lists(0),
        "control_periods": bad_int_lists(1) + [[100000]], "extra_modes": bad_int_lists(0) + [[51]],
        "noise_seed": _bad_ints(0, 2**63 - 1), "seed": _bad_ints(0, 2**63 - 1),
        "torque_fractions": [None, 0.5, [], [0.0], [1.5], [-0.5], ["0.5"], [NAN]],
        "fine_substeps": _bad_ints(1, 1000), "draws": _bad_ints(1, 10**7), "mc_chunk": _bad_ints(1, 10**6),
        "series_points": _bad_ints(2, 10**7), "figure_dpi": _bad_ints(10, 2400),
        "ei_range": [None, 1.0, [1.0], [1.2, 0.8], [0.0, 1.0], [-1.0, 1.0], ["0.8", 1.2], [0.8, NAN], [0.8, 1e60]],
        "rho_range": [None, [0.9], [1.1, 0.9], [0.0, 1.0], [0.9, INF]],
        "payload_range": [5.0, [1.0], [2.0, 1.0], [-1.0, 1.0], ["0", 1.0], [0.0, 1e60]],
        "settle_time": [0.0, -1.0, 1e3, "3", None, NAN, True],
        "deflection_limit": [0.0, -1.0, 1e60, "1", NAN, True],
    }
    for fld, bads in extended_bad.items():
        for bad in bads:
            add(f"ExtendedSettings({fld}={bad!r:.30})", lambda f=fld, b=bad: e.replace(**{f: b}), fld)

    rdir = os.path.join(SCRATCH, "report-never-written")
    for arg, bads in {
        "out_dir": [None, 5, "", b"out", a_file, unwritable, ["out"]],
        "quick": BAD_BOOLEANS[:8], "progress": BAD_BOOLEANS[:8], "extended": BAD_BOOLEANS[:8],
        "workers": [0, -1, 2.5, "2", True, NAN, INF, 1e60, [2]],
        # (case=None is the documented default, flexarm.cases.DEFAULT_CASE: valid, not fuzzed)
        "case": [5, "liu2019", "nope.toml", os.path.join(SCRATCH, "missing.toml"), THREE, ONE, lambda: 5,
                 {"links": []}],
        "controller_overrides": [5, "eso_omega0=30", [("kp", 1.0)], 0, [], {"kp": "x"}, {"bogus": 1},
                                 {"adrc-pd": 5}, {"lqr": {}}, {"all": 5}, {1: 2.0}, {"eso_omega0": 1e60},
                                 {"adrc-npd": {"fast": "no"}}],
        "settings": [5, "quick", {"duration": 1.0}, default_settings],
        "command": [5, ["flexarm", "reproduce"], b"flexarm"],
        "extended_settings": [5, "quick", {"draws": 3}, q, e.replace(case="liu2019"),
                              e.replace(case=os.path.join(SCRATCH, "missing.toml"))],
        "controllers": [5, "pd", ("lqr",), ("pd", "pd"), (), [None], True, {"pd": 1}],
    }.items():
        for bad in bads:
            kw = {"out_dir": rdir, "quick": True, "workers": 1, "progress": False, arg: bad}
            field = {"controller_overrides": _override_field(bad)}.get(arg, arg)
            add(f"run_reproduction({arg}={bad!r:.30})", lambda k=kw: run_reproduction(**k), field, REPRODUCE)


def _override_field(bad):
    if isinstance(bad, dict) and bad:
        key, value = next(iter(bad.items()))
        if key == "adrc-npd":
            return next(iter(value))
        if key in ("kp", "bogus", "eso_omega0"):
            return key
        if key == "lqr":
            return "lqr"
    return "controller_overrides"


def _random_cases(add):
    """Seeded random mutations: several valid overrides of from_paper with one bad one among them."""
    rng = np.random.default_rng(SEED)
    valid = {"kp": [4.0, 9.0], "kd": 6.0, "eso_omega0": [15.0, 25.0], "td_r1": 2500.0, "alpha_p": 0.5, "delta_d": 0.8,
             "fast": True, "rate_td_r": 1e5, "eso_extended_states": 2, "lqr_R": [50.0, 5.0]}
    pools = {"kp": _bad_per_joint("virtual_kp"), "eso_omega0": _bad_per_joint("bandwidth"),
             "alpha_p": _bad_per_joint("fal_alpha") + [1.5], "fast": BAD_BOOLEANS,
             "eso_extended_states": _bad_ints(1, 10), "lqr_R": BAD_VECTORS, "mu": [v for v in _bad_reals("perturbation") if v is not None]}
    for k in range(80):
        key = list(pools)[k % len(pools)]
        bad = pools[key][int(rng.integers(len(pools[key])))]
        others = rng.choice(sorted(valid), size=3, replace=False)
        kw = {o: valid[o] for o in others if o != key}
        kw[key] = bad
        add(f"random from_paper #{k} {key}={bad!r:.20}", lambda k_=kw: C.from_paper("adrc-npd", ARM, **k_), key, DESIGN)


def _cases():
    cases = []

    def add(label, call, field, guards=()):
        cases.append(Case(label, call, field, tuple(guards)))

    _controller_cases(add)
    _simulate_cases(add)
    _result_cases(add)
    _analysis_cases(add)
    _experiment_cases(add)
    _random_cases(add)
    return cases


@functools.cache
def all_cases():
    """The cases, built once in the process that runs these tests (not at collection: building them writes the
    damaged result files, ~2 s, in every xdist worker)."""
    return _cases()


# =========================================================================== the tests
def test_there_are_several_hundred_invalid_inputs():
    cases = all_cases()
    assert len(cases) >= 1000, len(cases)
    assert len({c.label for c in cases}) > 0.9 * len(cases)  # (nearly) all distinct


def test_every_registered_controller_parameter_is_fuzzed():
    from flexarm.control.composite import _WRAPPERS, _wrapped

    labels = {c.label for c in all_cases()}
    for name in FUZZED_NAMES:
        assert f"build({name}, arm=None)" in labels
        for param in C.controller_parameters(name) or ():
            assert any(lab.startswith(f"build({name}, {param}=") for lab in labels), (name, param)
    # the sample: every registered controller, every wrapper prefix, every controller behind a wrapper
    names = C.controller_names()
    base = {n for n in names if _wrapped(n) is None}
    assert base <= set(FUZZED_NAMES)
    assert {_wrapped(n)[0].name for n in FUZZED_NAMES if _wrapped(n)} == set(_WRAPPERS)
    assert {_wrapped(n)[1] for n in FUZZED_NAMES if _wrapped(n)} == base
    assert len(FUZZED_NAMES) < len(names)  # sampled (docstring of _fuzzing.fuzzed_controller_names)


def test_valid_baselines_are_accepted():
    # the calls the cases perturb succeed with valid values (so each refusal is the bad field's)
    from flexarm.analysis.linearization import joint_loop_margins, linearize_closed_loop
    from flexarm.experiments.reproduce import default_settings
    from flexarm.simulation.loop import prepare

    ctrl = C.from_paper("adrc-npd", ARM, kp=[4.0, 9.0], eso_omega0=25.0, fast=True, lqr_R=[50.0, 5.0],
                        eso_extended_states=2, alpha_p=0.5)
    assert ctrl.kp == (4.0, 9.0) and ctrl.eso_extended_states == 2
    assert C.from_paper("adrc-pd", ARM, lqr_theta=(0.0, 1.57), mu=0.0167).mu == 0.0167
    setup = prepare(ARM, C.from_paper("pd", ARM), TRAJ, 0.01)
    assert setup.n_steps == 20
    assert linearize_closed_loop(ctrl, (0.0, 0.5)).matrix.shape[0] > 0
    assert joint_loop_margins(ctrl, (0.0, 0.5), sampled=True, points=200).n_joints == N
    q = default_settings(quick=True)
    assert q.replace(figure_dpi=150).figure_dpi == 150
    good, _ = _result_files()
    assert flexarm.load_result(good).n_joints == N
    for name in C.controller_names():  # every name, not only the fuzzed sample
        assert isinstance(C.build(name, ARM, **baseline_parameters(name)), C.Controller), name
    assert C.build("adrc-payload", ARM, forgetting_time=INF).decoupling.forgetting_time == INF  # LEGITIMATE


def test_every_invalid_input_is_refused_before_any_work_with_an_error_naming_the_field():
    cases = all_cases()
    problems, seconds = run_cases(cases, "Controller/simulate/analysis/experiments fuzz")
    assert not problems, f"{len(problems)} of {len(cases)}:\n" + "\n".join(problems[:100])
    assert seconds < 60.0  # the refusals are cheap (about 10 s on the shared 2-core machine)


def test_the_trap_detects_work_started_too_early():
    # a value only the design can refuse is reported as such, so the guards do guard
    problem = outcome(Case("mu=1e-7 with the design trapped", lambda: C.from_paper("adrc-pd", ARM, mu=1e-7), "mu",
                           DESIGN))
    assert problem is not None and "before the work started" in problem
    # the builders' design traps too: pd-strain's default zeta = 0.3 on liu2018 is refused by its design only
    problem = outcome(Case("pd-strain, design trapped", lambda: C.build("pd-strain", ARM), "zeta", BUILD_DESIGN))
    assert problem is not None and "design_strain_rate_feedback" in problem
    problem = outcome(Case("zvd+lqr-full, design trapped", lambda: C.build("zvd+lqr-full", ARM, lqr_theta=(0.0, 0.5)),
                           "lqr_theta", BUILD_DESIGN))
    assert problem is not None and "full_lqr_design" in problem


@pytest.mark.parametrize("kw, pattern", [
    ({"fast": "no"}, r"fast must be True or False, got 'no'"),
    ({"boundary_layer_correction": "false"}, r"boundary_layer_correction must be True or False"),
    ({"kp": "5"}, r"kp must be a real number, got '5' of type str \(a string is not a number\)"),
    ({"lqr_theta": [math.nan, 0.0]}, r"lqr_theta\[0\] = nan is out of range: must be in \[-1000, 1000\] rad"),
    ({"eso_omega0": 1e60}, r"eso_omega0 = 1e\+60 is out of range: must be in \[1e-06, 1e\+06\] rad/s"),
    ({"mu": 1e-7, "lqr_theta": (0.0, 1.57)}, r"fast-subsystem LQR .* no accurate stabilising solution for mu = 1e-07"),
])
def test_the_issue_examples_are_refused_with_the_range(kw, pattern):
    with pytest.raises((ValueError, TypeError), match=pattern):
        C.from_paper("adrc-npd", ARM, **kw)


@pytest.mark.parametrize("kw, pattern", [
    ({"arm": None}, r"arm must be a flexarm\.FlexibleArm, got None"),
    ({"plant": "liu2018"}, r"plant must be a flexarm\.FlexibleArm .*: build it"),
])
def test_simulate_with_the_wrong_objects_names_them(kw, pattern):
    base = dict(arm=ARM, controller=C.from_paper("pd", ARM), trajectory=TRAJ, duration=0.01)
    with pytest.raises(TypeError, match=pattern):
        flexarm.simulate(**{**base, **kw})
