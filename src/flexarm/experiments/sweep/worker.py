"""[experiments] Running cases: the code a local process, a thread or a Dask worker executes.

Everything here works from plain data (:meth:`SweepSpec.core` and the cases'
parameter dicts), so a Dask worker needs nothing but flexarm installed.  Each
worker keeps small caches: the design model, its perturbation parameter (the
costly part of building a controller, identical for every controller on one
design model), controllers by their settings and plants by their parameters.
A case's numbers depend only on its parameters, never on what ran before it
in the same worker, so results are identical for any number of workers and
any engine.
"""

from __future__ import annotations

import io
import math
import os
import time
import traceback
import warnings
from dataclasses import replace as _replace

import numpy as np

from ..memo import LRUCache

__all__ = ["run_case", "run_chunk", "ChunkResult", "warmup", "build_case_inputs", "case_realism", "run_case_batched",
           "run_cases_batched"]

_ARMS = LRUCache(8)
_MU = LRUCache(16)
_CONTROLLERS = LRUCache(64)
_PLANTS = LRUCache(256)


def _key(obj) -> str:
    import json

    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


#: ``(arm description, its key)`` last keyed: the cases of a chunk share one ``core`` (one object), so its arm is
#: serialised once per chunk instead of three times per case.  The description is held, so the identity test
#: cannot be fooled by a reused id; the pair is replaced as one tuple, so threads never see a key of another arm.
_LAST_ARM: tuple = (None, "")


def _arm_key(arm_dict) -> str:
    global _LAST_ARM
    last = _LAST_ARM
    if last[0] is arm_dict:
        return last[1]
    key = _key(arm_dict)
    _LAST_ARM = (arm_dict, key)
    return key


def _design_arm(arm_dict):
    from ...model.io import arm_from_dict

    return _ARMS.get(_arm_key(arm_dict), lambda: arm_from_dict(arm_dict))


def _controller(core, name, overrides):
    from ...control.composite import (PAPER_CONTROLLER_NAMES, build, check_resolution, controller_parameters,
                                      from_paper)
    from ...model.timescale import perturbation_parameter

    arm_key = _arm_key(core["arm"])
    key = (arm_key, name, _key(overrides))

    def make():
        arm = _design_arm(core["arm"])
        # the [controller] overrides the controller accepts (all if it declares none); grid axes and
        # [controller.<name>] keys are passed as they are: the builder checks them
        accepted = controller_parameters(name)
        own = core["controller"]["per_controller"].get(name, {})
        glob = core["controller"]["overrides"]
        o = {k: v for k, v in overrides.items() if accepted is None or k in accepted or k in own or k not in glob}
        if name not in PAPER_CONTROLLER_NAMES:
            return build(name, arm, **o)
        if "mu" not in o or "lqr_theta" not in o:
            # the perturbation parameter depends on the design model only: compute it once per worker
            res = o.get("mu_resolution")
            res = None if res is None else check_resolution("mu_resolution", res, arm.n_joints)
            pp = _MU.get((arm_key, _key(res)), lambda: perturbation_parameter(arm, resolution=res))
            o.setdefault("mu", pp.mu)
            o.setdefault("lqr_theta", tuple(float(v) for v in np.asarray(pp.theta, dtype=float).ravel()))
        return from_paper(name, arm, **o)

    return _CONTROLLERS.get(key, make)


def _plant(core, plant_params):
    arm_key = _arm_key(core["arm"])

    def make():
        from ...model.arm import FlexibleArm

        arm = _design_arm(core["arm"])
        n = arm.n_joints
        links = []
        for i, link in enumerate(arm.links, start=1):
            ei = plant_params.get("ei_scale", 1.0) * plant_params.get(f"ei_scale_{i}", 1.0)
            rho = plant_params.get("rho_scale", 1.0) * plant_params.get(f"rho_scale_{i}", 1.0)
            if ei != 1.0 or rho != 1.0:
                link = _replace(link, rigidity=link.rigidity * ei, density=link.density * rho)
            links.append(link)
        changes = {"links": links}
        if "modes" in plant_params:
            changes["modes"] = plant_params["modes"]
        if "damping_ratio" in plant_params:
            changes["damping_ratio"] = plant_params["damping_ratio"]
        plant = arm.replace(**changes) if len(changes) > 1 or links != list(arm.links) else arm
        if not isinstance(plant, FlexibleArm) or plant.n_joints != n:  # pragma: no cover - defensive
            raise ValueError("plant must keep the design model's joints")
        payload = plant_params.get("payload", 0.0)
        return plant.with_payload_increase(payload) if payload else plant

    return _PLANTS.get((arm_key, _key(plant_params)), make)


def build_case_inputs(core, params):
    """``(arm, controller, trajectory, plant, simulation settings)`` of one case."""
    from ...control.trajectories import Maneuver
    from .parameters import parameter_table

    n = len(core["trajectory"]["final"])
    table = parameter_table(n)
    name = params.get("controller", "adrc-npd")
    ctrl = core["controller"]
    overrides = {**ctrl["overrides"], **ctrl["per_controller"].get(name, {})}
    plant_params = dict(core["plant"])
    traj = {k: list(v) for k, v in core["trajectory"].items()}
    sim = dict(core["simulation"])
    for key, value in params.items():
        if key in ("controller", "seed", "draw"):
            continue
        section = table[key].section
        if section in ("sensors", "actuators"):
            continue  # case_realism
        if section == "override":
            overrides[key] = value
        elif section == "plant":
            plant_params[key] = value
        elif section == "simulation":
            sim[key] = value
        elif section == "trajectory":
            if key == "speed":
                traj["speed"] = [value] * n
            else:
                base, i = key.rsplit("_", 1)
                traj[base][int(i) - 1] = value
    arm = _design_arm(core["arm"])
    controller = _controller(core, name, overrides)
    plant = _plant(core, plant_params)
    trajectory = Maneuver(final=tuple(traj["final"]), speed=tuple(traj["speed"]), initial=tuple(traj["initial"]))
    return arm, controller, trajectory, plant, sim


def case_realism(core, params):
    """``(sensors, actuators, columns)`` of one case.

    ``sensors`` / ``actuators`` are the :class:`flexarm.simulation.sensing.Sensors` /
    :class:`flexarm.simulation.actuation.Actuators` of the case (``None``: ideal, as without
    the tables), from the spec's fixed ``[sensors]`` / ``[actuators]`` settings
    with the case's grid / Monte Carlo values on top; ``columns`` are the values
    of the fixed settings and the noise seed for the result table
    (:meth:`SweepSpec.realism_columns`).
    """
    from ...simulation.actuation import Actuators
    from ...simulation.sensing import Sensors
    from .case_ids import noise_seed

    fixed_s = core.get("sensors") or {}
    fixed_a = core.get("actuators") or {}
    wanted = core.get("realism") or ()
    sens = dict(fixed_s)
    act = dict(fixed_a)
    for key in ("encoder_counts", "angle_noise", "deflection_noise", "delay", "noise_seed"):
        if key in params:
            sens[key] = params[key]
    for key in ("torque_limit", "torque_rate_limit"):
        if key in params:
            act[key] = params[key]
    columns = {}
    for key in wanted:
        if key == "noise_seed":
            continue
        base, _, j = key.rpartition("_")
        if j.isdigit() and base in fixed_a and isinstance(fixed_a[base], list):
            columns[key] = float(fixed_a[base][int(j) - 1])
        else:
            columns[key] = fixed_s.get(key, fixed_a.get(key))
    sensors = actuators = None
    if sens:
        seed = noise_seed(params, fixed_s)
        if "noise_seed" in wanted:
            columns["noise_seed"] = seed
        counts = sens.get("encoder_counts", 0)
        sensors = Sensors(encoder_counts=counts if counts else None, angle_noise=sens.get("angle_noise", 0.0),
                          deflection_noise=sens.get("deflection_noise", 0.0), delay=sens.get("delay", 0), seed=seed)
        if sensors.ideal:
            sensors = None

    def limit(v):
        if v is None or (not isinstance(v, list) and math.isinf(v)):
            return None
        return tuple(v) if isinstance(v, list) else v

    if act:
        actuators = Actuators(torque_limit=limit(act.get("torque_limit")),
                              torque_rate_limit=limit(act.get("torque_rate_limit")))
        if actuators.ideal:
            actuators = None
    return sensors, actuators, columns


# ---------------------------------------------------------------------------
# BLAS threads: one per worker.  A case solves only tiny systems (a 3x3 expm for
# the ESO, small solves in the loop); with OpenBLAS's default of one thread per
# core each call pays a thread hand-off (a 3x3 ``scipy.linalg.expm`` takes
# ~16 ms with 2 threads and ~0.08 ms with 1 on the 2-core machine), and parallel
# workers would oversubscribe the cores.
# ---------------------------------------------------------------------------
_BLAS = None


def _blas_controls():
    """``[(get, set), ...]`` for every OpenBLAS loaded in this process (Linux; empty elsewhere)."""
    global _BLAS
    if _BLAS is not None:
        return _BLAS
    import ctypes

    import scipy.linalg  # noqa: F401 - make sure both numpy's and scipy's BLAS are loaded

    controls = []
    try:
        with open("/proc/self/maps") as fh:
            paths = sorted({line.split()[-1] for line in fh if "openblas" in line.lower() and ".so" in line})
    except OSError:  # pragma: no cover - not Linux
        paths = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:  # pragma: no cover
            continue
        for suffix in ("", "64_", "_64_"):
            for prefix in ("scipy_openblas", "openblas"):
                try:
                    getter = getattr(lib, f"{prefix}_get_num_threads{suffix}")
                    setter = getattr(lib, f"{prefix}_set_num_threads{suffix}")
                except AttributeError:
                    continue
                getter.restype = ctypes.c_int
                setter.argtypes = [ctypes.c_int]
                controls.append((getter, setter))
                break
            else:
                continue
            break
    _BLAS = controls
    return controls


class blas_threads:
    """Context manager: OpenBLAS limited to ``n`` threads inside, restored after."""

    def __init__(self, n=1):
        self.n = n
        self.saved = []

    def __enter__(self):
        try:
            controls = _blas_controls()
            self.saved = [(setter, getter()) for getter, setter in controls]
            for setter, _ in self.saved:
                setter(self.n)
        except Exception:  # pragma: no cover - best effort
            self.saved = []
        return self

    def __exit__(self, *exc):
        for setter, old in self.saved:
            try:
                setter(old)
            except Exception:  # pragma: no cover
                pass
        return False


def _error_text(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}"
    return text if len(text) <= 2000 else text[:1997] + "..."


def run_case(core, case_id, params):
    """Run one case; never raises.  Returns ``(row, series)``: the result-table row and, if kept, the series."""
    from ...simulation.loop import SimulationDiverged, simulate

    out = core["output"]
    metrics = out["metrics"]
    t0 = time.perf_counter()
    row = {"case_id": case_id, **params, "status": "ok", "error": None}
    series = None
    res = None
    n = len(core["trajectory"]["final"])
    try:
        sensors, actuators, columns = case_realism(core, params)
        row.update(columns)
        arm, controller, trajectory, plant, sim = build_case_inputs(core, params)
        try:
            res = simulate(arm, controller, trajectory, duration=sim["duration"], dt=sim["dt"], plant=plant,
                           control_every=sim["control_every"], save_every=sim["save_every"],
                           divergence_limit=sim.get("divergence_limit"), sensors=sensors, actuators=actuators)
        except SimulationDiverged as exc:
            res = exc.partial
            raise
        per_joint = res.metrics(band=sim["band"])
        for j, d in enumerate(per_joint, start=1):
            for m in metrics:
                row[f"{m}_{j}"] = float(d[m])
    except Exception as exc:  # a failed case is recorded, the sweep goes on
        _record_failure(row, exc, n, metrics)
    if out["timeseries"] and res is not None:
        k = out["decimation"]
        series = {"t": np.asarray(res.t[::k], dtype=float)}
        for v in out["variables"]:
            series[v] = np.asarray(getattr(res, v)[::k], dtype=float)
    row["elapsed_s"] = time.perf_counter() - t0
    return row, series


def _record_failure(row, exc, n, metrics):
    """Mark ``row`` failed with ``exc``'s one-line text and NaN for every metric of the ``n`` joints."""
    row["status"] = "failed"
    row["error"] = _error_text(exc)
    for j in range(1, n + 1):
        for m in metrics:
            row[f"{m}_{j}"] = math.nan


def run_case_batched(core, case_id, params, buffers):
    """One case of a batch (:mod:`flexarm.experiments.sweep.batch`): the row :func:`run_case` gives, computed
    without a :class:`~flexarm.simulation.results.SimulationResult`; never raises.

    Parameters
    ----------
    core : dict
        The spec's plain data (:meth:`SweepSpec.core`).
    case_id : str
        The case's id.
    params : dict
        The case's parameters (grid values and draws).
    buffers : flexarm.experiments.sweep.batch.OutputBuffers
        The output arrays kept across the chunk.

    Returns
    -------
    dict
        The result-table row: bit-identical to ``run_case(core, case_id, params)[0]`` but for ``elapsed_s``.
    """
    from ...simulation.loop import diverged_error, output_metrics, prepare, run_compiled

    metrics = core["output"]["metrics"]
    t0 = time.perf_counter()
    row = {"case_id": case_id, **params, "status": "ok", "error": None}
    n = len(core["trajectory"]["final"])
    try:
        sensors, actuators, columns = case_realism(core, params)
        row.update(columns)
        arm, controller, trajectory, plant, sim = build_case_inputs(core, params)
        if not controller.compiled:  # the slow path (with its warning): the per-case code
            return run_case(core, case_id, params)[0]
        setup = prepare(arm, controller, trajectory, sim["duration"], sim["dt"], plant, sim["control_every"],
                        sim["save_every"], divergence_limit=sim.get("divergence_limit"), sensors=sensors,
                        actuators=actuators, zero_outputs=False)
        setup = buffers.attach(setup)  # the chunk's kept outputs (the setup's own, unfilled, for a new shape)
        status, step, x, xd = run_compiled(setup)
        if status != 0:
            raise diverged_error(setup, status, step, x, xd, None)
        for j, d in enumerate(output_metrics(setup, setup.n_saved, sim["band"]), start=1):
            for m in metrics:
                row[f"{m}_{j}"] = float(d[m])
    except Exception as exc:  # a failed case is recorded, the sweep goes on
        _record_failure(row, exc, n, metrics)
    row["elapsed_s"] = time.perf_counter() - t0
    return row


def run_cases_batched(core, cases) -> list[dict]:
    """The rows of ``cases``, run back to back on one set of output buffers (issue 14's batched runs).

    Parameters
    ----------
    core : dict
        The spec's plain data (:meth:`SweepSpec.core`).
    cases : list of (str, dict)
        ``(case_id, params)`` of each case, typically one chunk (one controller structure).

    Returns
    -------
    list of dict
        One row per case, in order (:func:`run_case_batched`).
    """
    from .batch import OutputBuffers

    buffers = OutputBuffers()
    return [run_case_batched(core, case_id, params, buffers) for case_id, params in cases]


class ChunkResult:
    """What a worker sends back for a chunk: rows, optional NetCDF bytes, worker time."""

    __slots__ = ("rows", "timeseries", "worker_s", "pid")

    def __init__(self, rows, timeseries, worker_s, pid):
        self.rows = rows
        self.timeseries = timeseries
        self.worker_s = worker_s
        self.pid = pid

    def __reduce__(self):
        return (ChunkResult, (self.rows, self.timeseries, self.worker_s, self.pid))


def _series_dataset(core, ids, series):
    """A chunk's series as one xarray Dataset indexed by ``case`` (NaN padded to the longest case)."""
    import xarray as xr

    from .sweepspec import TIMESERIES_VARIABLES

    out = core["output"]
    n = len(core["trajectory"]["final"])
    T = max((len(s["t"]) for s in series if s is not None), default=1)
    k = len(ids)
    data = {"t": np.full((k, T), np.nan)}
    for v in out["variables"]:
        width = n if TIMESERIES_VARIABLES[v] == "joint" else 2
        data[v] = np.full((k, T, width), np.nan)
    n_samples = np.zeros(k, dtype=np.int32)
    for c, s in enumerate(series):
        if s is None:
            continue
        m = len(s["t"])
        n_samples[c] = m
        data["t"][c, :m] = s["t"]
        for v in out["variables"]:
            data[v][c, :m] = s[v]
    from ...simulation.results import VARIABLES

    dvars = {"t": (("case", "sample"), data["t"], {"units": "s", "long_name": "time"}),
             "n_samples": (("case",), n_samples, {"units": "1", "long_name": "valid samples of the case"})}
    for v in out["variables"]:
        dims = ("case", "sample", TIMESERIES_VARIABLES[v])
        _, units, long_name = VARIABLES[v]
        dvars[v] = (dims, data[v], {"units": units, "long_name": long_name})
    coords = {"case": ("case", np.array(ids, dtype=str)), "sample": ("sample", np.arange(T, dtype=np.int32)),
              "joint": ("joint", np.arange(1, n + 1, dtype=np.int32)), "axis": ("axis", np.array(["x", "y"]))}
    ds = xr.Dataset(dvars, coords=coords, attrs={"decimation": int(out["decimation"])})
    needed = {"case", "sample"} | {TIMESERIES_VARIABLES[v] for v in out["variables"]}
    return ds.drop_vars([c for c in ("joint", "axis") if c not in needed])


def run_chunk(core, cases):
    """Run a list of ``(case_id, params)``; returns a :class:`ChunkResult` (never raises for a case).

    Without time series the cases run batched (:func:`run_cases_batched`, :mod:`flexarm.experiments.sweep.batch`:
    bit-identical rows, less work per case) unless ``core["batch"]`` is false (``run_sweep(..., batch=False)``);
    with time series, one :func:`run_case` each.
    """
    t0 = time.perf_counter()
    rows, series = [], []
    with blas_threads(1), warnings.catch_warnings():
        # numerical warnings of diverging cases would flood the terminal of a long sweep: the case's
        # status and error (or its NaN metrics) record what happened
        warnings.simplefilter("ignore", RuntimeWarning)
        if core.get("batch", True) and not core["output"]["timeseries"]:
            rows = run_cases_batched(core, cases)
            series = [None] * len(rows)
        else:
            for case_id, params in cases:
                row, s = run_case(core, case_id, params)
                rows.append(row)
                series.append(s)
    blob = None
    if core["output"]["timeseries"]:
        try:
            ds = _series_dataset(core, [r["case_id"] for r in rows], series)
            blob = ds.to_netcdf(engine="scipy")
            blob = bytes(blob) if not isinstance(blob, bytes) else blob
        except Exception:  # pragma: no cover - the metrics must survive a series problem
            blob = None
            tb = traceback.format_exc(limit=2)
            for r in rows:
                r["error"] = (r["error"] + "; " if r["error"] else "") + "time series not written: " + tb[-300:]
    return ChunkResult(rows, blob, time.perf_counter() - t0, os.getpid())


def warmup(core=None):
    """Load the compiled kernels (and, given a spec core, its controllers' shared pieces) in this process."""
    from math import pi

    from ...control.composite import from_paper
    from ...control.trajectories import Maneuver
    from ...model.cases import liu2018
    from ...simulation.loop import simulate

    if core is not None:
        try:
            _design_arm(core["arm"])
        except Exception:  # pragma: no cover - errors surface in the cases
            pass
    arm = liu2018()
    traj = Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))
    # the paper's schemes use two compiled loops (docs/controllers.md): load (or compile) both
    for name in ("adrc-pd", "pd"):
        ctrl = from_paper(name, arm, mu=0.0167, lqr_theta=(0.0, 0.0))
        try:
            simulate(arm, ctrl, traj, duration=0.002, dt=5e-4).metrics()
        except Exception:  # pragma: no cover
            pass
    return os.getpid()


def _worker_init():
    """Initializer of local worker processes: the parent handles Ctrl-C; die with the parent."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the parent's handler raises in the parent only
    try:  # Linux: SIGKILL this worker when the parent dies (kill -9 of the sweep leaves no orphans)
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        if os.getppid() == 1:  # parent already gone
            os._exit(1)
    except Exception:  # pragma: no cover - other platforms
        pass


def timeseries_bytes_to_dataset(blob):
    import xarray as xr

    return xr.open_dataset(io.BytesIO(blob), engine="scipy").load()
