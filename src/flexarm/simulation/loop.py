"""[simulation] Closed-loop simulation: the one entry point :func:`simulate` (section 4.1 setup).

The plant is the full assumed-modes model (Eq. 1) integrated by fixed-step
classical RK4 (default 0.5 ms, the paper's sampling time); the controller -- any
:class:`flexarm.controllers.Controller`, a composition of parts on the contract of
:mod:`flexarm.control.contract` -- runs once per control period (``control_every``
integration steps) and its torque is held in between (zero-order hold).  The
whole loop is compiled: generated for the composition by
:mod:`flexarm.simulation._loopgen` around the controller-independent kernels of
:mod:`flexarm.simulation._kernels`, and cached on disk.
:mod:`flexarm.simulation._reference` runs the same composition through the parts'
plain-Python steps (the tests' reference, and the slow path for parts without a
compiled step).
"""

from __future__ import annotations

import collections
import dataclasses
import json
import warnings
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..model import _kernels as _dk
from . import _kernels as _sk
from ._metrics_kernels import deflection_rows_k
from .._validation import describe, integer_at_least, physical, positive, real_array
from .actuation import Actuators
from .sensing import Sensors
from .results import SimulationResult
from ..control.trajectories import Trajectory

__all__ = ["simulate", "SimulationDiverged", "measurement_matrix", "clear_setup_caches", "LoopSetup", "LOOP_ARGUMENTS", "OUTPUTS", "prepare",
           "run_compiled", "loop_arguments", "compiled_loop_for", "loop_is_cached", "status_message", "check_run_settings",
           "run_memory_bytes", "MEMORY_BUDGET", "saved_rows", "diverged_error", "output_metrics"]

#: Default memory budget of one run's arrays (bytes): 2 GiB.  ``simulate(..., memory_budget=...)`` overrides it.
MEMORY_BUDGET = 2 * 1024**3


class SimulationDiverged(FloatingPointError):
    """Raised when a closed-loop run diverges; ``.time``, ``.state`` and ``.partial`` (results so far)."""

    def __init__(self, message, time, state, partial):
        super().__init__(message)
        self.time = time
        self.state = state
        self.partial = partial


class _Unkeyable(Exception):
    """An input :func:`_value_key` cannot key by value (its result is then computed, not cached)."""


def _value_key(obj):
    """A hashable key equal for inputs of equal values: arrays by dtype, shape and bytes, floats bit-exact,
    dataclasses (the mode-shape sets) field by field; :class:`_Unkeyable` for anything else."""
    if isinstance(obj, np.ndarray):
        return ("a", obj.dtype.str, obj.shape, obj.tobytes())
    if isinstance(obj, float):  # before int/bool: float(-0.0) and 0.0 must differ, so by bits
        return ("f", float(obj).hex())
    if isinstance(obj, (bool, int, str, type(None))):
        return (type(obj).__name__, obj)
    if isinstance(obj, np.generic):
        return ("g", obj.dtype.str, obj.tobytes())
    if isinstance(obj, (tuple, list)):
        return (type(obj).__name__, tuple(_value_key(o) for o in obj))
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return (type(obj).__module__, type(obj).__qualname__,
                tuple((f.name, _value_key(getattr(obj, f.name))) for f in dataclasses.fields(obj)))
    raise _Unkeyable(type(obj).__name__)


#: Bound on the number of (design, plant) pairs whose measurement matrix is kept.
_CQ_CACHE_SIZE = 64
_CQ_CACHE: collections.OrderedDict = collections.OrderedDict()
_CQ_BY_ID: collections.OrderedDict = collections.OrderedDict()  # identity of the inputs -> their value key


def clear_setup_caches() -> None:
    """Empty the caches of the per-call set-up: measurement matrices (:func:`measurement_matrix`), the ZOH
    observer matrices of :class:`flexarm.control.LinearESO`, the Gauss-Legendre nodes of the mode shapes'
    quadrature and the memo of loop plans (:func:`flexarm.simulation._loopgen.loop_plan`) -- for benchmarks
    of a cold set-up, and tests.  The compiled loops stay loaded."""
    from ..control import eso
    from ..model import modes
    from . import _loopgen

    _CQ_CACHE.clear()
    _CQ_BY_ID.clear()
    eso.clear_cache()
    modes._gauss_legendre.cache_clear()
    _loopgen._PLANS.clear()


def measurement_matrix(design, plant) -> np.ndarray:
    """Map the plant's modal coordinates to the design model's: ``q_d = C_q q_p``.

    The strain-gauge reconstruction is modelled as the least-squares fit of the
    design model's mode shapes to the plant's deflection along each link,
    ``C_q = (∫ Phi_d Phi_d^T ds)^-1 ∫ Phi_d Phi_p^T ds``; identity when the
    plant is the design model (same shapes), a projection when the plant has
    more modes or other parameters.

    The result depends only on the two arms' mode shapes: it is kept in a small
    cache keyed on their values (:func:`_value_key`; the last 64 pairs), so the
    cases of a sweep that share a design model and a plant compute it once.
    A new array is returned every call.
    """
    if design.n_joints != plant.n_joints:
        raise ValueError(f"plant must have the design model's {design.n_joints} joints, got {plant.n_joints}")
    # the mode-shape tuples are cached properties of the arms: the same objects give the same key without
    # walking them (the entry holds them, so their ids cannot be reused while it is kept)
    ident = (id(design.mode_shapes), id(design.arrays.off), id(plant.mode_shapes), id(plant.arrays.off))
    hit = _CQ_BY_ID.get(ident)
    if hit is not None and hit[0] is design.mode_shapes and hit[1] is design.arrays.off \
            and hit[2] is plant.mode_shapes and hit[3] is plant.arrays.off:
        key = hit[4]
    else:
        try:
            key = tuple(_value_key(arm.mode_shapes) + _value_key(arm.arrays.off) for arm in (design, plant))
        except _Unkeyable:
            return _measurement_matrix(design, plant)
        _CQ_BY_ID[ident] = (design.mode_shapes, design.arrays.off, plant.mode_shapes, plant.arrays.off, key)
        while len(_CQ_BY_ID) > _CQ_CACHE_SIZE:
            _CQ_BY_ID.popitem(last=False)
    C = _CQ_CACHE.get(key)
    if C is None:
        C = _measurement_matrix(design, plant)
        C.flags.writeable = False
        _CQ_CACHE[key] = C
        while len(_CQ_CACHE) > _CQ_CACHE_SIZE:
            _CQ_CACHE.popitem(last=False)
    else:
        _CQ_CACHE.move_to_end(key)
    return C.copy()


def _measurement_matrix(design, plant) -> np.ndarray:
    """:func:`measurement_matrix`, computed."""
    C = np.zeros((design.n_modes, plant.n_modes))
    ad, ap = design.arrays, plant.arrays
    n = design.n_joints
    for i in range(n):
        md, mp = design.mode_shapes[i], plant.mode_shapes[i]
        # fit on the design link's span; a plant link of another length is compared at the same s / l
        s, w = md.quadrature()
        phd = md.shape(s)
        php = mp.shape(s * mp.length / md.length)
        G = (phd * w) @ phd.T
        B = (phd * w) @ php.T
        od, op = ad.off[i] - n, ap.off[i] - n
        C[od:od + md.count, op:op + mp.count] = np.linalg.solve(G, B)
    return C


#: Names of the arguments of the generated loop (:mod:`flexarm.simulation._loopgen`), in order.
LOOP_ARGUMENTS = (
    "plant", "p_stiff", "design", "Cq", "ipar", "fpar", "ref", "x", "xd", "limits", "noise_theta", "noise_q", "tau_max",
    "tau_rate", "outs", "parts", "sig_src", "sig_out",
)
#: The output arrays (``outs``), in order.
OUTPUTS = ("out_t", "out_x", "out_xd", "out_r", "out_taus", "out_tauf", "out_tau", "out_thm", "out_qm")


@dataclass(frozen=True)
class LoopSetup:
    """Everything a closed-loop run needs, in arrays (built by :func:`prepare`).

    ``args`` is the argument tuple of the generated loop, in the order of
    :data:`LOOP_ARGUMENTS`; :meth:`arg` fetches one by name, :meth:`output` one
    output array.  ``part_arrays`` holds, per part in execution order, the dict of
    its arrays as built for the run (the loops work on copies, so a setup can be
    run again); ``signals`` the recorded part signals ``(name, slot, array name)``.
    """

    args: tuple
    n_steps: int
    n_saved: int
    control_period: float
    plant: object
    controller: object
    trajectory: object
    dt: float
    control_every: int
    save_every: int
    sensors: Sensors = Sensors()
    actuators: Actuators = Actuators()
    part_arrays: tuple = ()
    signals: tuple = ()
    context: object = None

    def arg(self, name: str):
        """The loop argument called ``name`` (see :data:`LOOP_ARGUMENTS`)."""
        return self.args[LOOP_ARGUMENTS.index(name)]

    def output(self, name: str):
        """The output array ``name`` (see :data:`OUTPUTS`)."""
        return self.arg("outs")[OUTPUTS.index(name)]

    def fresh_part_arrays(self) -> tuple:
        """Copies of every part's arrays (the initial state of a run), per part a tuple in step order."""
        return tuple(tuple(a.copy() for a in arrs.values()) for arrs in self.part_arrays)


def _format_bytes(b: float) -> str:
    for unit, size in (("TiB", 1024**4), ("GiB", 1024**3), ("MiB", 1024**2), ("KiB", 1024)):
        if b >= size:
            return f"{b / size:.3g} {unit}"
    return f"{int(b)} B"


def run_memory_bytes(n_steps: int, control_every: int, save_every: int, n_joints: int, n_plant: int, n_design_modes: int,
                     n_eso: int, noise: bool = False) -> tuple[int, int]:
    """Bytes of a run's arrays: ``(saved outputs, per-control-instant inputs)``.

    Saved, per kept sample (``n_steps // save_every + 1`` of them): time, plant state and
    rates (``2 N_p``), TD outputs (``3 n``), ESO states (``n n_eso``), four torques and the
    measured angles (``5 n``), measured modal coordinates, and the tip positions and
    deflections the result derives (``3 n``).  Per control instant (``n_steps //
    control_every + 1``): the reference (``3 n``) and, with noise, its samples (``n + m_d``).
    """
    per_saved = 1 + 2 * n_plant + 3 * n_joints + n_joints * n_eso + 5 * n_joints + n_design_modes + 3 * n_joints
    per_ctrl = 3 * n_joints + (n_joints + n_design_modes if noise else 0)
    return 8 * (n_steps // save_every + 1) * per_saved, 8 * (n_steps // control_every + 1) * per_ctrl


def check_run_settings(duration: float, dt: float, n_steps: int, control_every: int, save_every: int, delay: int,
                       bytes_needed: tuple[int, int], memory_budget=None) -> int:
    """Refuse settings that make a run meaningless or too big, before any array is built; returns the budget.

    ``save_every`` and ``control_every`` must not exceed the run's ``n_steps`` (a run
    that saves or controls nothing after the start), a measurement delay of ``delay``
    control samples must be shorter than the run, and the run's arrays
    (:func:`run_memory_bytes`) must fit ``memory_budget`` bytes (default
    :data:`MEMORY_BUDGET`, 2 GiB): a longer run needs ``save_every`` (decimation) or a
    larger budget.  Every refusal is a ``ValueError`` naming the settings.
    """
    from .._validation import is_number

    if memory_budget is None:
        budget = MEMORY_BUDGET
    elif not is_number(memory_budget) or not (float(memory_budget) > 0 and np.isfinite(float(memory_budget))):
        raise ValueError(f"memory_budget = {describe(memory_budget)} is out of range: must be a finite number of bytes > 0")
    else:
        budget = float(memory_budget)
    if control_every > n_steps:
        raise ValueError(f"control_every = {control_every} is out of range: must be at most the run's {n_steps} steps "
                         f"(duration = {duration!r} s / dt = {dt!r} s), or the controller never runs after t = 0")
    if save_every > n_steps:
        raise ValueError(f"save_every = {save_every} is out of range: must be at most the run's {n_steps} steps "
                         f"(duration = {duration!r} s / dt = {dt!r} s), or nothing after t = 0 is kept")
    if delay * control_every >= n_steps:
        raise ValueError(f"delay = {delay} control samples ({delay * control_every * dt:.6g} s) is out of range: must be "
                         f"shorter than the run (duration = {duration!r} s), or no measurement reaches the controller")
    saved, inputs = bytes_needed
    if saved + inputs > budget:
        raise ValueError(
            f"duration = {duration!r} s at dt = {dt!r} s with save_every = {save_every} needs "
            f"{_format_bytes(saved + inputs)} of arrays (saved outputs {_format_bytes(saved)}, reference and noise at "
            f"the control instants {_format_bytes(inputs)}), over the memory budget of {_format_bytes(budget)}: "
            "raise save_every (keep every k-th step), shorten duration, or pass a larger memory_budget (bytes)")
    return int(budget)


def _design_tuple(arm):
    return tuple(arm.arrays.dynamics_args())


def _part_arrays(role, part, ctx):
    """A part's arrays for a run, checked: a dict of str -> float64/int64 arrays, copied C-contiguous."""
    arrs = part.arrays(ctx)
    if not isinstance(arrs, dict):
        raise TypeError(f"{role} part {part.label}: arrays(ctx) must return a dict {{name: array}}, got "
                        f"{type(arrs).__name__}")
    out = {}
    for name, a in arrs.items():
        if not isinstance(name, str) or not name.isidentifier():
            raise TypeError(f"{role} part {part.label}: array names must be identifiers, got {name!r}")
        arr = np.asarray(a)
        if arr.dtype not in (np.float64, np.int64):
            raise TypeError(f"{role} part {part.label}: array {name!r} must be float64 or int64, got {arr.dtype}")
        out[name] = np.array(arr, order="C", copy=True)
    for key in part.state_arrays:
        if key not in out:
            raise TypeError(f"{role} part {part.label}: state array {key!r} is not among its arrays {list(out)}")
    for sig, key in part.signals.items():
        if key not in out or out[key].dtype != np.float64:
            raise TypeError(f"{role} part {part.label}: signal {sig!r} must name one of its float64 arrays, got {key!r}")
    return out


def prepare(arm, controller, trajectory, duration, dt=5e-4, plant=None, control_every=1, save_every=1, x0=None, xd0=None,
            divergence_limit=None, sensors=None, actuators=None, memory_budget=None, *, zero_outputs=True) -> LoopSetup:
    """Validate inputs and build the arrays of a closed-loop run (no simulation).

    ``zero_outputs=False`` allocates the saved outputs and recorded signals uninitialised (``np.empty``) instead
    of zero-filled: the loop writes every column of every row it saves, and only those rows are read. For a
    caller that replaces them with buffers of its own before the run (the batched sweep worker,
    :class:`flexarm.experiments.sweep.batch.OutputBuffers`), which then pays no zero-filling (~2 MB for a
    five-second run).
    """
    from ..control.contract import Controller, RunContext
    from ..model.arm import FlexibleArm

    if not isinstance(arm, FlexibleArm):
        raise TypeError(f"arm must be a flexarm.FlexibleArm, got {describe(arm)} of type {type(arm).__name__}"
                        + (": build it, e.g. flexarm.cases.liu2018()" if isinstance(arm, str) else ""))
    if plant is not None and not isinstance(plant, FlexibleArm):
        raise TypeError(f"plant must be a flexarm.FlexibleArm or None (the arm itself), got {type(plant).__name__} "
                        f"{describe(plant)}" + (": build it, e.g. flexarm.cases.liu2018()" if isinstance(plant, str) else ""))
    sensors = Sensors() if sensors is None else sensors
    actuators = Actuators() if actuators is None else actuators
    if not isinstance(sensors, Sensors):
        raise ValueError(f"sensors must be a flexarm.simulation.sensing.Sensors, got {type(sensors).__name__}")
    if not isinstance(actuators, Actuators):
        raise ValueError(f"actuators must be a flexarm.simulation.actuation.Actuators, got {type(actuators).__name__}")
    if not isinstance(controller, Controller):
        raise ValueError(f"controller must be a flexarm.controllers.Controller (from_paper, build or composed from "
                         f"parts), got {describe(controller)} of type {type(controller).__name__}"
                         + (": build it, e.g. flexarm.controllers.build(name, arm)" if isinstance(controller, str) else ""))
    if not isinstance(trajectory, Trajectory):
        raise ValueError(f"trajectory must be a flexarm.trajectories.Trajectory, got {type(trajectory).__name__}")
    plant = arm if plant is None else plant
    design = controller.design_arm
    n = design.n_joints
    if arm.n_joints != n or plant.n_joints != n:
        raise ValueError(f"arm/plant must have the controller's {n} joints, got {arm.n_joints}/{plant.n_joints}")
    if trajectory.n_joints != n:
        raise ValueError(f"trajectory must have {n} joints, got {trajectory.n_joints}")
    duration = positive("duration", duration)
    dt = positive("dt", dt)
    if dt > 0.01:
        raise ValueError(f"dt = {dt!r} is out of range: must be in (0, 0.01] s for RK4 on a flexible arm")
    control_every = integer_at_least("control_every", control_every, 1)
    save_every = integer_at_least("save_every", save_every, 1)
    n_steps = int(round(duration / dt))
    if n_steps < 1 or abs(n_steps * dt - duration) > 1e-9 * max(duration, 1.0):
        raise ValueError(f"duration = {duration!r} must be a positive whole number of steps dt = {dt!r}")
    Tc = control_every * dt
    Np = plant.n_coordinates
    noisy = sensors.angle_noise > 0 or sensors.deflection_noise > 0
    # the run's size, before anything large is built (the parts' recorded signals are counted below)
    check_run_settings(duration, dt, n_steps, control_every, save_every, sensors.delay, run_memory_bytes(
        n_steps, control_every, save_every, n, Np, design.n_modes, 0, noise=noisy), memory_budget)
    tau_max, tau_rate = actuators.arrays(n)  # per-joint limits: one per joint
    if divergence_limit is None:
        lengths = np.array([link.length for link in plant.links])
        limits = np.concatenate([np.full(n, 1.0e3), np.repeat(lengths, plant.modes)])
    else:
        limits = np.full(Np, physical("divergence_limit", divergence_limit, "divergence_limit", low_open=True))
    if x0 is None:
        x = plant.configuration(trajectory.initial)
    else:
        x = real_array("x0", x0)
        if x.shape != (Np,) or not np.all(np.isfinite(x)):
            raise ValueError(f"x0 must be {Np} finite numbers (shape ({Np},): the plant's angles and modal "
                             f"coordinates), got shape {x.shape}" + ("" if x.shape != (Np,) else " with non-finite entries"))
    xd = np.zeros(Np) if xd0 is None else real_array("xd0", xd0)
    if xd.shape != (Np,) or not np.all(np.isfinite(xd)):
        raise ValueError(f"xd0 must be {Np} finite numbers (shape ({Np},)), got shape {xd.shape}"
                         + ("" if xd.shape != (Np,) else " with non-finite entries"))
    outside = np.flatnonzero(np.abs(x) > limits)
    if outside.size:
        i = int(outside[0])
        label = plant.coordinate_labels()[i]
        raise ValueError(f"x0[{i}] ({label}) = {x[i]:.6g} is beyond the divergence bound {limits[i]:.6g} "
                         f"(divergence_limit; default 1000 rad on angles, one link length on modal coordinates): "
                         f"the run would stop at its first step")
    # reference at the control instants: (instants, n, [angle, rate, acceleration])
    n_ctrl = n_steps // control_every + 1
    ref = np.ascontiguousarray(trajectory.reference_array(np.arange(n_ctrl) * Tc), dtype=np.float64)
    Cq = measurement_matrix(design, plant)
    nqd = design.n_modes
    ref_view = ref.view()
    ref_view.flags.writeable = False
    ctx = RunContext(design_arm=design, control_period=Tc, dt=dt, n_joints=n, n_modes=nqd, theta0=x[:n].copy(),
                     q0=Cq @ x[n:], reference0=ref[0].copy(), reference=ref_view)
    part_arrays = tuple(_part_arrays(role, part, ctx) for role, part in controller.parts)
    signal_size = sum(arrs[key].size for (role, part), arrs in zip(controller.parts, part_arrays)
                      for key in part.signals.values())
    check_run_settings(duration, dt, n_steps, control_every, save_every, sensors.delay, run_memory_bytes(
        n_steps, control_every, save_every, n, Np, nqd, -(-signal_size // n), noise=noisy), memory_budget)
    act_on = not actuators.ideal
    aware = act_on and controller.eso_input == "applied"
    ipar = np.array([n_steps, control_every, save_every, int(act_on), int(aware), sensors.delay,
                     int(controller.needs_design_model)], dtype=np.int64)
    noise_theta, noise_q = sensors.noise(n_ctrl, n, nqd)
    rate_limit = 1.0e7
    fpar = np.array([dt, Tc, sensors.angle_quantum, rate_limit])
    n_saved = n_steps // save_every + 1
    alloc = np.zeros if zero_outputs else np.empty
    T = lambda *shape: alloc(shape)  # noqa: E731
    outs = (T(n_saved), T(n_saved, Np), T(n_saved, Np), T(n_saved, n, 3), T(n_saved, n), T(n_saved, n),
            T(n_saved, n), T(n_saved, n), T(n_saved, nqd))
    signals, sig_out = [], []
    for j, ((role, part), arrs) in enumerate(zip(controller.parts, part_arrays)):
        for sig_name, key in part.signals.items():
            signals.append((sig_name, j, key))
            sig_out.append(T(n_saved, arrs[key].size))
    args = (
        _design_tuple(plant), plant.arrays.stiff, _design_tuple(design), Cq, ipar, fpar, ref, x, xd, limits,
        noise_theta, noise_q, tau_max, tau_rate, outs, None, None, tuple(sig_out),
    )
    return LoopSetup(args=args, n_steps=n_steps, n_saved=n_saved, control_period=Tc, plant=plant, controller=controller,
                     trajectory=trajectory, dt=dt, control_every=control_every, save_every=save_every,
                     sensors=sensors, actuators=actuators, part_arrays=part_arrays, signals=tuple(signals), context=ctx)


@njit(cache=True)
def _kinematics_rows(X, nmodes, off, length, tip, slope, fore2, tips_out, defl_out):
    """Tip positions (``tips_out``) and tip deflections (``defl_out``, :func:`deflection_rows_k`) of every row."""
    tmp = np.empty((nmodes.shape[0], 2))
    for r in range(X.shape[0]):
        _dk.tip_positions_k(X[r], nmodes, off, length, tip, slope, fore2, tmp)
        for i in range(nmodes.shape[0]):
            tips_out[r, i, 0] = tmp[i, 0]
            tips_out[r, i, 1] = tmp[i, 1]
    deflection_rows_k(X, nmodes, off, tip, defl_out)


def _saved_reference(setup: LoopSetup, t: np.ndarray) -> np.ndarray:
    """Desired angles at the saved times ``t``: the run's reference when it was evaluated at exactly these
    times (controller and saving every step, whole run: the same array of times, bit for bit), else evaluated."""
    ref = setup.arg("ref")
    if setup.control_every == 1 and setup.save_every == 1 and t.shape[0] == ref.shape[0]:
        if np.array_equal(t, np.arange(ref.shape[0]) * setup.control_period):
            return ref[:, :, 0].copy()
    return setup.trajectory.evaluate(t)[0]


def _build_result(setup: LoopSetup, rows: int, outputs=None) -> SimulationResult:
    """The :class:`SimulationResult` of the first ``rows`` saved rows (outputs of ``setup``, or ``outputs``:
    a dict from the reference loop)."""
    if outputs is None:
        out = dict(zip(OUTPUTS, setup.arg("outs")))
        sigs = {name: arr for (name, _, _), arr in zip(setup.signals, setup.arg("sig_out"))}
    else:
        out = {"out_t": outputs["t"], "out_x": outputs["x"], "out_xd": outputs["xd"], "out_r": outputs["td"],
               "out_taus": outputs["tau_s"], "out_tauf": outputs["tau_f"], "out_tau": outputs["tau"],
               "out_thm": outputs["theta_m"], "out_qm": outputs["q_m"]}
        sigs = {name: outputs["signals"][name].reshape(outputs["signals"][name].shape[0], -1)
                for name, _, _ in setup.signals}
    sl = slice(0, rows)
    plant = setup.plant
    n = plant.n_joints
    X = np.ascontiguousarray(out["out_x"][sl])
    a = plant.arrays
    tips = np.empty((rows, n, 2))
    defl = np.empty((rows, n))
    _kinematics_rows(X, a.nmodes, a.off, a.length, a.tip, a.slope, a.fore2, tips, defl)
    t = out["out_t"][sl].copy()
    theta_d = _saved_reference(setup, t)
    ctrl = setup.controller
    from ..control.contract import NoPrefilter

    shaped = not isinstance(ctrl.prefilter, NoPrefilter)
    r = out["out_r"]
    signals = {}
    for (name, j, key), arr in zip(setup.signals, sigs.values()):
        shape = setup.part_arrays[j][key].shape
        signals[name] = arr[sl].reshape((rows, *shape))
    eso = signals.pop("eso", None) if ctrl.uses_adrc else None
    return SimulationResult(
        t=t, theta=X[:, :n], dtheta=out["out_xd"][sl, :n], q=X[:, n:], dq=out["out_xd"][sl, n:], theta_d=theta_d,
        theta_d_hat=r[sl, :, 0] if shaped else None, dtheta_d_hat=r[sl, :, 1] if shaped else None,
        ddtheta_d_hat=r[sl, :, 2] if shaped else None, eso=eso,
        tau_s=out["out_taus"][sl], tau_f=out["out_tauf"][sl], tau_applied=out["out_tau"][sl],
        theta_measured=out["out_thm"][sl], q_measured=out["out_qm"][sl],
        design_mode_labels=ctrl.design_arm.coordinate_labels()[n:],
        tip_deflection=defl, end_effector=tips[:, -1, :],
        controller=ctrl.name, trajectory=setup.trajectory, dt=setup.dt, control_period=setup.control_period,
        mode_labels=plant.coordinate_labels()[n:], signals=signals or None,
        attrs=_run_attrs(setup),
    )


def output_metrics(setup: LoopSetup, rows: int, band: float = 0.02) -> list:
    """:meth:`SimulationResult.metrics` of the first ``rows`` saved rows of ``setup``'s outputs, without building the
    result -- for sweeps, where the result object itself is not kept.

    The metrics are computed by the compiled :func:`flexarm.simulation._metrics_kernels.joint_metrics_k` on views of
    the outputs, which gives :func:`flexarm.simulation.metrics.joint_metrics`'s numbers bit for bit, or, where it
    cannot promise that (one joint, a NaN, a zero maximum), by ``joint_metrics`` itself on arrays of the values and
    layout a :class:`SimulationResult` holds (C-ordered float64 copies).  Tested against ``_build_result(...).metrics()``.

    Parameters
    ----------
    setup : LoopSetup
        A setup whose compiled loop has run (:func:`run_compiled`).
    rows : int
        Saved rows it filled (:func:`saved_rows`).
    band : float
        Settling band, a fraction of the amplitude.

    Returns
    -------
    list of dict
        One dict per joint, as :func:`flexarm.simulation.metrics.joint_metrics`.
    """
    from . import metrics as _metrics
    from ._metrics_kernels import METRIC_ORDER, joint_metrics_k

    out = setup.arg("outs")
    n = setup.plant.n_joints
    X = np.ascontiguousarray(out[OUTPUTS.index("out_x")][:rows])
    a = setup.plant.arrays
    defl = np.empty((rows, n))
    deflection_rows_k(X, a.nmodes, a.off, a.tip, defl)
    t = out[OUTPUTS.index("out_t")][:rows]
    tau = out[OUTPUTS.index("out_tau")][:rows]
    theta_d = _saved_reference(setup, t)
    traj = setup.trajectory
    th0 = _metrics._vector(traj.initial, n, "initial")
    thf = _metrics._vector(traj.final, n, "final")
    t_after = float(np.max(_metrics._vector(traj.end_time, n, "end_time")))
    values = np.empty((n, len(METRIC_ORDER)))
    if joint_metrics_k(t, X[:, :n], theta_d, th0, thf, t_after, defl, tau, _metrics._check_band(band), values):
        return [{"joint": j + 1, **{m: float(values[j, c]) for c, m in enumerate(METRIC_ORDER)}} for j in range(n)]
    return _metrics.joint_metrics(np.array(t, dtype=np.float64), np.array(X[:, :n], dtype=np.float64),
                                  np.array(theta_d, dtype=np.float64), traj.initial, traj.final, traj.end_time,
                                  np.array(defl, dtype=np.float64), np.array(tau, dtype=np.float64), band=band)


def _run_attrs(setup: LoopSetup) -> dict:
    """Metadata of a run kept with its result (sensor and actuator settings included)."""
    plant, ctrl = setup.plant, setup.controller
    mu = getattr(ctrl, "mu", getattr(ctrl.fast_law, "mu", float("nan")))
    attrs = {"plant_payload_kg": float(plant.links[-1].tip_mass), "mu_s": float(mu)}
    for key, val in setup.sensors.to_dict().items():
        attrs[f"sensors_{key}"] = "none" if val is None else val
    for key, val in setup.actuators.to_dict().items():
        attrs[f"actuators_{key}"] = "none" if val is None else (json.dumps(list(val)) if isinstance(val, tuple) else val)
    attrs["eso_input"] = ctrl.eso_input
    return attrs


def compiled_loop_for(setup: LoopSetup):
    """The generated, compiled loop of ``setup``'s controller (:mod:`flexarm.simulation._loopgen`)."""
    from . import _loopgen

    loop = _loopgen.compiled_loop(_loop_plan_of(setup))
    _loopgen.register_callees(setup)
    return loop


def _loop_plan_of(setup: LoopSetup):
    """The :class:`~flexarm.simulation._loopgen.LoopPlan` of ``setup``'s controller and part arrays."""
    from . import _loopgen

    return _loopgen.loop_plan(setup.controller, [tuple(a) for a in setup.part_arrays])


def loop_is_cached(setup: LoopSetup) -> bool:
    """Whether numba's on-disk cache holds the compiled loop of ``setup``'s controller (heuristic).  Loads and
    compiles nothing (not the loop's callees either, which :func:`compiled_loop_for` enters)."""
    from . import _loopgen

    try:
        return bool(_loopgen.compiled_loop(_loop_plan_of(setup))._cache._cache_file._load_index())
    except Exception:  # pragma: no cover - numba internals changed, or an uncacheable loop
        return False


def run_compiled(setup: LoopSetup):
    """Run the compiled loop of ``setup``; returns ``(status, step, x, xd)`` (final plant state).

    The initial state in ``setup`` (plant and every part's arrays) is not modified, so
    a setup can be run again.  Raises TypeError if a part has no compiled step.
    """
    if not setup.controller.compiled:
        missing = [f"{role} {p.label}" for role, p in setup.controller.parts if not p.has_compiled_step]
        raise TypeError(f"part(s) {', '.join(missing) or 'decoupling inverse'} have no compiled step: use "
                        "flexarm.simulate (which takes the slow path) or flexarm.simulation._reference")
    loop = compiled_loop_for(setup)
    args = loop_arguments(setup)
    status, step = loop(*args)
    return int(status), int(step), args[LOOP_ARGUMENTS.index("x")], args[LOOP_ARGUMENTS.index("xd")]


def loop_arguments(setup: LoopSetup) -> list:
    """The compiled loop's arguments for one run of ``setup`` (:data:`LOOP_ARGUMENTS` order), as
    :func:`run_compiled` passes them: fresh copies of the initial plant state (``x``, ``xd``; the loop advances
    them in place) and of every part's arrays, the recorded signals as flat views of those; the rest is
    ``setup``'s own.  ``compiled_loop_for(setup)(*loop_arguments(setup))`` runs the loop once."""
    args = list(setup.args)
    ix, ixd = LOOP_ARGUMENTS.index("x"), LOOP_ARGUMENTS.index("xd")
    args[ix], args[ixd] = args[ix].copy(), args[ixd].copy()
    parts = setup.fresh_part_arrays()
    args[LOOP_ARGUMENTS.index("parts")] = parts
    # recorded signals: flat views of the run's part arrays
    args[LOOP_ARGUMENTS.index("sig_src")] = tuple(parts[j][list(setup.part_arrays[j]).index(key)].reshape(-1)
                                                  for _, j, key in setup.signals)
    return args


def status_message(setup: LoopSetup, status: int) -> str:
    """What a non-zero loop status means."""
    if status in _sk.STATUS_MESSAGES:
        return _sk.STATUS_MESSAGES[status]
    parts = setup.controller.parts
    if status == _sk.INVERSE_STATUS:
        return f"the decoupling's inverse ({setup.controller.decoupling.label}) failed: {setup.controller.decoupling.failure}"
    j = status - _sk.PART_STATUS
    if 0 <= j < len(parts):
        role, part = parts[j]
        return f"the {role.replace('_', ' ')} ({part.label}) failed: {part.failure}"
    return f"unknown status {status}"


def simulate(arm, controller, trajectory, duration, dt=5e-4, plant=None, control_every=1, save_every=1, x0=None, xd0=None,
             divergence_limit=None, sensors=None, actuators=None, memory_budget=None) -> SimulationResult:
    """Simulate the closed loop of ``controller`` on an arm following ``trajectory``.

    Parameters
    ----------
    arm : FlexibleArm
        The arm (also the plant unless ``plant`` is given).
    controller : flexarm.controllers.Controller
        Any controller on the contract (:mod:`flexarm.control.contract`):
        :func:`flexarm.controllers.from_paper`, :func:`flexarm.controllers.build` or
        composed from parts; it carries its own design model.  If a part has no
        compiled step the run goes through the plain-Python reference loop (a
        :class:`flexarm.controllers.SlowPathWarning` says so; hundreds of times slower).
    trajectory : Trajectory
        Desired joint trajectory, e.g. :class:`flexarm.trajectories.Maneuver`.
    duration : float
        Simulated time (s), a whole number of steps.
    dt : float
        RK4 step (s), default 0.5 ms (section 4.1).
    plant : FlexibleArm, optional
        A plant that differs from the design model (payload increase, more modes,
        other parameters).  The controller never sees its parameters: it measures
        joint angles and the design model's modal coordinates, reconstructed
        from the plant's deflection (:func:`measurement_matrix`).
    control_every : int
        Control period in integration steps (zero-order hold in between).
    save_every : int
        Keep every k-th step in the result.
    x0, xd0 : array, optional
        Initial plant state; default at rest at the trajectory's initial angles, undeformed.
    divergence_limit : float, optional
        Bound on every coordinate; default 1000 rad on angles and one link length on every modal
        coordinate (a deflection of the order of the link's length is outside the small-deflection model).
    sensors : flexarm.simulation.sensing.Sensors, optional
        Encoder quantisation, measurement noise (seeded) and delay; default ideal sensors.
    actuators : flexarm.simulation.actuation.Actuators, optional
        Torque saturation and rate limits; default unlimited torque.
    memory_budget : float, optional
        Bytes the run's arrays may take (default :data:`MEMORY_BUDGET`, 2 GiB); a run
        that needs more is refused before it starts (:func:`check_run_settings`).

    Returns
    -------
    SimulationResult

    Raises
    ------
    ValueError, TypeError
        Bad input, before any work.
    SimulationDiverged
        If the state becomes non-finite or runaway; the message names the time
        and the coordinates, ``.partial`` holds the results up to then.
    """
    setup = prepare(arm, controller, trajectory, duration, dt, plant, control_every, save_every, x0, xd0, divergence_limit,
                    sensors, actuators, memory_budget)
    if setup.controller.compiled:
        status, step, x, xd = run_compiled(setup)
        outputs = None
    else:
        from ..control.contract import SlowPathWarning
        from ._reference import run_reference

        slow = [f"{role} {p.label}" for role, p in setup.controller.parts if not p.has_compiled_step]
        warnings.warn(f"controller {setup.controller.name!r}: part(s) {', '.join(slow) or 'decoupling inverse'} have no "
                      f"compiled step, so the whole loop runs in plain Python (flexarm.simulation._reference): the slow "
                      f"path, some hundreds of times slower than the compiled loop; give every part a numba "
                      f"compiled_step to run it compiled (docs/controllers.md)", SlowPathWarning, stacklevel=2)
        status, step, x, xd, outputs = run_reference(setup)
    if status != 0:
        raise diverged_error(setup, status, step, x, xd, _build_result(setup, saved_rows(setup, status, step), outputs))
    return _build_result(setup, setup.n_saved, outputs)


def saved_rows(setup: LoopSetup, status: int, step: int) -> int:
    """Rows of the outputs a run filled: all ``n_saved`` when it finished (``status == 0``), else the instants
    saved before the step that failed (``0 .. step - 1``, at least the first)."""
    if status == 0:
        return setup.n_saved
    return (step - 1) // setup.save_every + 1 if step > 0 else 1


def diverged_error(setup: LoopSetup, status: int, step: int, x, xd, partial) -> SimulationDiverged:
    """The :class:`SimulationDiverged` of a run that stopped with ``status`` at ``step`` in the final state
    ``x``, ``xd`` (``partial``: its results so far, or ``None``)."""
    labels = setup.plant.coordinate_labels()
    worst = int(np.argmax(np.where(np.isfinite(x), np.abs(x), np.inf)))
    state = {lab: float(v) for lab, v in zip(labels, x)}
    return SimulationDiverged(
        f"simulation diverged at t = {step * setup.dt:.6g} s (step {step}): {status_message(setup, status)}; "
        f"largest coordinate {labels[worst]} = {x[worst]:.6g}, largest rate {np.max(np.where(np.isfinite(xd), np.abs(xd), np.inf)):.6g}",
        time=step * setup.dt, state=state, partial=partial,
    )
