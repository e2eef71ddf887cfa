"""[simulation] Closed-loop simulation: the one entry point :func:`simulate` (section 4.1 setup).

The plant is the full assumed-modes model (Eq. 1) integrated by fixed-step
classical RK4 (default 0.5 ms, the paper's sampling time); the controller runs
once per control period (``control_every`` integration steps) and its torque
is held in between (zero-order hold).  The whole loop is compiled
(:mod:`flexarm.simulation._kernels`); :mod:`flexarm.simulation._reference`
keeps a plain-Python loop of the same maths for tests.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..model import _kernels as _dk
from . import _kernels as _sk
from .._validation import integer_at_least, positive
from .actuation import Actuators
from .sensing import Sensors
from ..control import LinearESO
from .results import SimulationResult
from ..control.trajectories import Trajectory

__all__ = ["simulate", "SimulationDiverged", "measurement_matrix", "LoopSetup", "LOOP_ARGUMENTS", "prepare", "run_compiled"]


class SimulationDiverged(FloatingPointError):
    """Raised when a closed-loop run diverges; ``.time``, ``.state`` and ``.partial`` (results so far)."""

    def __init__(self, message, time, state, partial):
        super().__init__(message)
        self.time = time
        self.state = state
        self.partial = partial


def measurement_matrix(design, plant) -> np.ndarray:
    """Map the plant's modal coordinates to the design model's: ``q_d = C_q q_p``.

    The strain-gauge reconstruction is modelled as the least-squares fit of the
    design model's mode shapes to the plant's deflection along each link,
    ``C_q = (∫ Phi_d Phi_d^T ds)^-1 ∫ Phi_d Phi_p^T ds``; identity when the
    plant is the design model (same shapes), a projection when the plant has
    more modes or other parameters.
    """
    if design.n_joints != plant.n_joints:
        raise ValueError(f"plant must have the design model's {design.n_joints} joints, got {plant.n_joints}")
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


#: Names of the arguments of the compiled loop :func:`flexarm.simulation._kernels.closed_loop_k`, in order.
LOOP_ARGUMENTS = (
    "plant", "p_stiff", "design", "d_stiff_inv", "Cq", "ipar", "fpar", "kp", "kd", "tkp", "tkd", "ap", "dp", "ad", "dd",
    "td_par", "eso_Phi", "eso_Gamma", "eso_gain", "eso_b0", "eso_x0", "Kf_table", "ref_pos", "ref_vel", "ref_acc", "x",
    "xd", "dt", "n_steps", "control_every", "save_every", "limits", "rate_limit", "noise_theta", "noise_q", "tau_max",
    "tau_rate", "out_t", "out_x", "out_xd", "out_td", "out_eso", "out_taus", "out_tauf", "out_tau", "out_thm", "out_qm",
)


@dataclass(frozen=True)
class LoopSetup:
    """Everything the compiled loop needs, in arrays (built by :func:`prepare`).

    ``args`` is the argument tuple of the compiled loop, in the order of
    :data:`LOOP_ARGUMENTS`; :meth:`arg` fetches one by name.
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

    def arg(self, name: str):
        """The loop argument called ``name`` (see :data:`LOOP_ARGUMENTS`)."""
        return self.args[LOOP_ARGUMENTS.index(name)]


def _design_tuple(arm):
    return tuple(arm.arrays.dynamics_args())


def prepare(arm, controller, trajectory, duration, dt=5e-4, plant=None, control_every=1, save_every=1, x0=None, xd0=None,
            divergence_limit=None, sensors=None, actuators=None) -> LoopSetup:
    """Validate inputs and build the arrays of a closed-loop run (no simulation)."""
    from ..control.composite import CompositeController

    sensors = Sensors() if sensors is None else sensors
    actuators = Actuators() if actuators is None else actuators
    if not isinstance(sensors, Sensors):
        raise ValueError(f"sensors must be a flexarm.simulation.sensing.Sensors, got {type(sensors).__name__}")
    if not isinstance(actuators, Actuators):
        raise ValueError(f"actuators must be a flexarm.simulation.actuation.Actuators, got {type(actuators).__name__}")
    if not isinstance(controller, CompositeController):
        raise ValueError(f"controller must be built by flexarm.controllers.from_paper, got {type(controller).__name__}")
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
    if x0 is None:
        x = plant.configuration(trajectory.initial)
    else:
        x = np.array(x0, dtype=float)
        if x.shape != (Np,):
            raise ValueError(f"x0 must have shape ({Np},), got {x.shape}")
    xd = np.zeros(Np) if xd0 is None else np.array(xd0, dtype=float)
    if xd.shape != (Np,):
        raise ValueError(f"xd0 must have shape ({Np},), got {xd.shape}")
    # reference at the control instants
    n_ctrl = n_steps // control_every + 1
    ref_pos, ref_vel, ref_acc = (np.ascontiguousarray(a) for a in trajectory.evaluate(np.arange(n_ctrl) * Tc))
    # ESO matrices per joint
    ne = 2 + controller.eso_extended_states
    eso_Phi = np.zeros((n, ne, ne))
    eso_Gamma = np.zeros((n, ne))
    eso_gain = np.zeros((n, ne))
    eso_b0 = np.ones(n)
    for i in range(n):
        obs = LinearESO(omega0=controller.eso_omega0[i], dt=Tc, extended_states=controller.eso_extended_states,
                        discretization=controller.eso_discretization)
        disc = obs.discrete()
        if controller.eso_discretization == "zoh":
            eso_Phi[i], eso_Gamma[i], eso_gain[i] = disc
        else:
            eso_gain[i], eso_b0[i] = disc[0], disc[1]
    eso_x0 = np.zeros((n, ne))
    eso_x0[:, 0] = x[:n]
    td_par = np.array([controller.td_r1, controller.td_h10, controller.td_r2, controller.td_h20]).T.copy()
    ipar = np.array([
        0 if controller.slow_law == "adrc" else 1,
        0 if controller.feedback == "pd" else 1,
        0 if controller.eso_discretization == "zoh" else 1,
        int(controller.fast), int(controller.boundary_layer_correction),
        0 if controller.rate_source == "td" else 1,
        0 if controller.eso_input == "applied" else 1,
        0 if actuators.ideal else 1,
        sensors.delay,
    ], dtype=np.int64)
    h0 = controller.rate_td_h0 if controller.rate_td_h0 is not None else Tc
    fpar = np.array([Tc, controller.mu, controller.rate_td_r, h0, sensors.angle_quantum])
    noise_theta, noise_q = sensors.noise(n_ctrl, n, design.n_modes)
    tau_max, tau_rate = actuators.arrays(n)
    K_table = controller.K_f_schedule if controller.K_f_schedule is not None else controller.K_f[None]
    nd = design.n_joints
    Kd = design.arrays.stiff[nd:, nd:]
    d_stiff_inv = np.linalg.inv(Kd)
    Cq = measurement_matrix(design, plant)
    if divergence_limit is None:
        lengths = np.array([link.length for link in plant.links])
        limits = np.concatenate([np.full(n, 1.0e3), np.repeat(lengths, plant.modes)])
        rate_limit = 1.0e7
    else:
        limits = np.full(Np, positive("divergence_limit", divergence_limit))
        rate_limit = 1.0e7
    n_saved = n_steps // save_every + 1
    T = lambda *shape: np.zeros(shape)  # noqa: E731
    nqd = design.n_modes
    outs = (T(n_saved), T(n_saved, Np), T(n_saved, Np), T(n_saved, n, 3), T(n_saved, n, ne), T(n_saved, n), T(n_saved, n),
            T(n_saved, n), T(n_saved, n), T(n_saved, nqd))
    f = lambda v: np.asarray(v, dtype=float)  # noqa: E731
    args = (
        _design_tuple(plant), plant.arrays.stiff, _design_tuple(design), d_stiff_inv, Cq, ipar, fpar,
        f(controller.kp), f(controller.kd), f(controller.torque_kp), f(controller.torque_kd), f(controller.alpha_p),
        f(controller.delta_p), f(controller.alpha_d), f(controller.delta_d), td_par, eso_Phi, eso_Gamma, eso_gain,
        eso_b0, eso_x0, np.ascontiguousarray(K_table), ref_pos, ref_vel, ref_acc, x, xd, dt, n_steps,
        control_every, save_every, limits, rate_limit, noise_theta, noise_q, tau_max, tau_rate, *outs,
    )
    return LoopSetup(args=args, n_steps=n_steps, n_saved=n_saved, control_period=Tc, plant=plant, controller=controller,
                     trajectory=trajectory, dt=dt, control_every=control_every, save_every=save_every,
                     sensors=sensors, actuators=actuators)


@njit(cache=True)
def _kinematics_rows(X, nmodes, off, length, tip, slope, fore2, tips_out, defl_out):
    tmp = np.empty((nmodes.shape[0], 2))
    for r in range(X.shape[0]):
        _dk.tip_positions_k(X[r], nmodes, off, length, tip, slope, fore2, tmp)
        for i in range(nmodes.shape[0]):
            tips_out[r, i, 0] = tmp[i, 0]
            tips_out[r, i, 1] = tmp[i, 1]
            d = 0.0
            for j in range(nmodes[i]):
                d += tip[i, j] * X[r, off[i] + j]
            defl_out[r, i] = d


def _build_result(setup: LoopSetup, rows: int) -> SimulationResult:
    (out_t, out_x, out_xd, out_td, out_eso, out_taus, out_tauf, out_tau, out_thm,
     out_qm) = (setup.arg(k) for k in LOOP_ARGUMENTS[-10:])
    sl = slice(0, rows)
    plant = setup.plant
    n = plant.n_joints
    X = np.ascontiguousarray(out_x[sl])
    a = plant.arrays
    tips = np.empty((rows, n, 2))
    defl = np.empty((rows, n))
    _kinematics_rows(X, a.nmodes, a.off, a.length, a.tip, a.slope, a.fore2, tips, defl)
    t = out_t[sl].copy()
    theta_d = setup.trajectory.evaluate(t)[0]
    ctrl = setup.controller
    adrc = ctrl.uses_adrc
    return SimulationResult(
        t=t, theta=X[:, :n], dtheta=out_xd[sl, :n], q=X[:, n:], dq=out_xd[sl, n:], theta_d=theta_d,
        theta_d_hat=out_td[sl, :, 0] if adrc else None, dtheta_d_hat=out_td[sl, :, 1] if adrc else None,
        ddtheta_d_hat=out_td[sl, :, 2] if adrc else None, eso=out_eso[sl] if adrc else None,
        tau_s=out_taus[sl], tau_f=out_tauf[sl], tau_applied=out_tau[sl], theta_measured=out_thm[sl],
        q_measured=out_qm[sl], design_mode_labels=ctrl.design_arm.coordinate_labels()[n:],
        tip_deflection=defl, end_effector=tips[:, -1, :],
        controller=ctrl.name, trajectory=setup.trajectory, dt=setup.dt, control_period=setup.control_period,
        mode_labels=plant.coordinate_labels()[n:],
        attrs=_run_attrs(setup),
    )


def _run_attrs(setup: LoopSetup) -> dict:
    """Metadata of a run kept with its result (sensor and actuator settings included)."""
    plant, ctrl = setup.plant, setup.controller
    attrs = {"plant_payload_kg": float(plant.links[-1].tip_mass), "mu_s": float(ctrl.mu)}
    for key, val in setup.sensors.to_dict().items():
        attrs[f"sensors_{key}"] = "none" if val is None else val
    for key, val in setup.actuators.to_dict().items():
        attrs[f"actuators_{key}"] = "none" if val is None else (json.dumps(list(val)) if isinstance(val, tuple) else val)
    attrs["eso_input"] = ctrl.eso_input
    return attrs


def run_compiled(setup: LoopSetup):
    """Run the compiled loop of ``setup``; returns ``(status, step, x, xd)`` (final plant state).

    The initial state in ``setup`` is not modified, so a setup can be run again.
    """
    args = list(setup.args)
    ix, ixd = LOOP_ARGUMENTS.index("x"), LOOP_ARGUMENTS.index("xd")
    x, xd = args[ix].copy(), args[ixd].copy()
    args[ix], args[ixd] = x, xd
    status, step = _sk.closed_loop_k(*args)
    return int(status), int(step), x, xd


def simulate(arm, controller, trajectory, duration, dt=5e-4, plant=None, control_every=1, save_every=1, x0=None, xd0=None,
             divergence_limit=None, sensors=None, actuators=None) -> SimulationResult:
    """Simulate the closed loop of ``controller`` on an arm following ``trajectory``.

    Parameters
    ----------
    arm : FlexibleArm
        The arm (also the plant unless ``plant`` is given).
    controller : CompositeController
        From :func:`flexarm.controllers.from_paper`; it carries its own design model.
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

    Returns
    -------
    SimulationResult

    Raises
    ------
    ValueError
        Bad input, before any work.
    SimulationDiverged
        If the state becomes non-finite or runaway; the message names the time
        and the coordinates, ``.partial`` holds the results up to then.
    """
    setup = prepare(arm, controller, trajectory, duration, dt, plant, control_every, save_every, x0, xd0, divergence_limit,
                    sensors, actuators)
    status, step, x, xd = run_compiled(setup)
    if status != 0:
        # rows saved before the step that failed: instants 0 .. step - 1
        rows = (step - 1) // setup.save_every + 1 if step > 0 else 1
        partial = _build_result(setup, rows)
        labels = setup.plant.coordinate_labels()
        worst = int(np.argmax(np.where(np.isfinite(x), np.abs(x), np.inf)))
        state = {lab: float(v) for lab, v in zip(labels, x)}
        raise SimulationDiverged(
            f"simulation diverged at t = {step * setup.dt:.6g} s (step {step}): {_sk.STATUS_MESSAGES[int(status)]}; "
            f"largest coordinate {labels[worst]} = {x[worst]:.6g}, largest rate {np.max(np.where(np.isfinite(xd), np.abs(xd), np.inf)):.6g}",
            time=step * setup.dt, state=state, partial=partial,
        )
    return _build_result(setup, setup.n_saved)
