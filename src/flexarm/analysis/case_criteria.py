"""[analysis] Acceptance criteria of a case-study arm: judges a model with the paper's controllers.

A case on which the paper's design is meant to work (``flexarm.cases.DEFAULT_CASE``) is judged by
three checks, never by how close its overshoot or settling times come to the paper's
(docs/case_studies.md):

1. :func:`linear_stability` -- the three loops (PD, ADRC-PD, ADRC-NPD, each with the fast LQR),
   with the paper's settings (:func:`flexarm.controllers.from_paper`, designed on the nominal arm),
   linearised about rest at every ``theta_2`` of a grid, continuous and sampled at the control
   period, for the nominal arm and for the plant with the payload increase (section 4.2 of Liu, Liu
   & Meng 2018: +24.75 kg): spectral abscissa (largest real part of the closed-loop eigenvalues,
   1/s) and the loop-at-a-time margins of :func:`flexarm.analysis.linearization.joint_loop_margins`;
2. :func:`rk4_resolution` -- the highest natural frequency of the design model times the
   integration step (RK4 resolves a mode when ``omega dt < 0.5``; its stability limit is 2.83);
3. :func:`maneuver_envelope` -- the paper's maneuvers (section 4.1, ``omega = 2`` and 50 rad/s to
   ``a = (pi/3, pi/4)``) simulated, with the peak joint torque against the drives' torque limits,
   the peak joint rate against their speed limits and the peak tip deflection against the
   small-deflection range of the model (:data:`SMALL_DEFLECTION`).

``python scripts/case_criteria.py [CASE]`` prints all three as markdown tables.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from .._validation import (angles, boolean, describe, in_interval, integer_in, per_entry, physical, positive, ranged,
                           real_array, time_step)

__all__ = ["PAPER_PAYLOAD_INCREASE", "PAPER_FINAL", "PAPER_SPEEDS", "SMALL_DEFLECTION", "theta2_grid",
           "linear_stability", "stability_summary", "rk4_resolution", "maneuver_envelope"]

PAPER_PAYLOAD_INCREASE = 24.75  # kg, section 4.2
PAPER_FINAL = (math.pi / 3, math.pi / 4)  # rad, section 4.2
PAPER_SPEEDS = (2.0, 50.0)  # rad/s, sections 4.2 and 4.3

#: Largest tip deflection / link length treated as "small" by the linear (assumed-modes) kinematics:
#: at 5 % the tip slope is about 0.075 rad, so the neglected curvature term (~1.5 w'^2) is about 1 %
#: and the neglected axial shortening of the link (~0.6 (w/l)^2 l) 0.15 % of its length.
SMALL_DEFLECTION = 0.05


def theta2_grid(points: int) -> np.ndarray:
    """``points`` equally spaced values of ``theta_2`` over ``[0, 2 pi)`` (rad)."""
    points = integer_in("points", points, 1, 1_000_000)
    return np.linspace(0.0, 2.0 * math.pi, points, endpoint=False)


def _controllers(arm, names, build=True):
    from ..control.composite import PAPER_CONTROLLER_NAMES, from_paper

    if isinstance(names, str):
        names = (names,)
    elif names is not None and not isinstance(names, (list, tuple)):
        raise ValueError(f"controllers must be a sequence of controller names ({', '.join(PAPER_CONTROLLER_NAMES)}) or None, "
                         f"got {describe(names)} of type {type(names).__name__}")
    names = PAPER_CONTROLLER_NAMES if names is None else tuple(names)
    if not names:
        raise ValueError("controllers must name at least one controller, got an empty sequence")
    for name in names:
        if name not in PAPER_CONTROLLER_NAMES:
            raise ValueError(f"controllers: {describe(name)} is not allowed: must be one of {', '.join(PAPER_CONTROLLER_NAMES)} (the paper's schemes)")
    return {name: from_paper(name, arm) for name in names} if build else names


def _theta2(value, default):
    """A non-empty 1-D grid of theta_2 values (rad), each within the angle range."""
    if value is None:
        return default
    arr = real_array("theta2", value)
    arr = np.atleast_1d(arr)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"theta2 must be a non-empty 1-D sequence of angles (rad), got shape {arr.shape}")
    for i, v in enumerate(arr):
        physical(f"theta2[{i}]", v, "angle")
    return arr


def _check_arm(arm):
    from ..model.arm import FlexibleArm

    if not isinstance(arm, FlexibleArm):
        raise TypeError(f"arm must be a flexarm.FlexibleArm, got {type(arm).__name__}")
    if arm.n_joints < 2:
        raise ValueError(f"arm must have at least 2 joints (theta_2 is gridded), got {arm.n_joints}")


def linear_stability(arm, theta2=None, payload_increase: float = PAPER_PAYLOAD_INCREASE, controllers=None,
                     dt: float = 5e-4, margins: bool = True, points: int = 1000) -> pd.DataFrame:
    """Linearised closed loops of the paper's controllers over a grid of ``theta_2``.

    Parameters
    ----------
    arm : FlexibleArm
        The nominal arm; the controllers are designed on it (``from_paper(name, arm)``).
    theta2 : array_like, optional
        Values of ``theta_2`` (rad); default :func:`theta2_grid` (36).  ``M`` does not depend on
        ``theta_1``, which is held at 0 (other joints of a longer arm at 0 too).
    payload_increase : float
        kg added to every lumped mass of the second plant (>= 0; 0 skips it).
    controllers : sequence of str, optional
        Default the paper's three, ``flexarm.controllers.PAPER_CONTROLLER_NAMES``.
    dt : float
        Control period of the sampled loop (s), > 0 (controller every integration step).
    margins : bool
        Also compute the loop-at-a-time margins (slower, ~0.5 s per row).
    points : int
        Frequency-grid points of the margins, >= 100.

    Returns
    -------
    pandas.DataFrame
        One row per (controller, plant, loop, theta2): ``spectral_abscissa`` (1/s) and, with
        ``margins``, per joint ``j``: ``gm_lower_j``, ``gm_upper_j`` (the actuator-gain interval
        around 1 bounded by phase crossovers), ``pm_j`` (deg), ``sm_j`` (vector margin
        ``min |1 + L_j|``).  ``plant`` is ``"nominal"`` or ``"payload"``, ``loop`` is
        ``"continuous"`` or ``"sampled"``.
    """
    from .linearization import joint_loop_margins, linearize_closed_loop

    from .linearization import MAX_POINTS

    _check_arm(arm)
    theta2 = _theta2(theta2, None)
    payload_increase = physical("payload_increase", payload_increase)
    dt = time_step("dt", dt)
    margins = boolean("margins", margins)
    points = integer_in("points", points, 100, MAX_POINTS)
    _controllers(arm, controllers, build=False)
    theta2 = theta2_grid(36) if theta2 is None else theta2
    ctrls = _controllers(arm, controllers)
    plants = [("nominal", arm)]
    if payload_increase > 0.0:
        plants.append(("payload", arm.with_payload_increase(payload_increase)))
    n = arm.n_joints
    rows = []
    for name, ctrl in ctrls.items():
        for plant_name, plant in plants:
            for loop in ("continuous", "sampled"):
                sampled = loop == "sampled"
                for t2 in theta2:
                    theta0 = np.zeros(n)
                    theta0[1] = t2
                    row = dict(controller=name, plant=plant_name, loop=loop, theta2=float(t2))
                    if margins:
                        m = joint_loop_margins(ctrl, theta0, plant=plant, sampled=sampled, dt=dt, points=points)
                        row["spectral_abscissa"] = m.spectral_abscissa
                        for j in range(n):
                            row[f"gm_lower_{j + 1}"] = float(m.gm_lower[j])
                            row[f"gm_upper_{j + 1}"] = float(m.gm_upper[j])
                            row[f"pm_{j + 1}"] = float(m.pm[j])
                            row[f"sm_{j + 1}"] = float(m.sm[j])
                    else:
                        lin = linearize_closed_loop(ctrl, theta0, plant=plant, sampled=sampled, dt=dt)
                        row["spectral_abscissa"] = lin.spectral_abscissa
                    rows.append(row)
    return pd.DataFrame(rows)


def stability_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Worst case over ``theta_2`` of a :func:`linear_stability` table, per (controller, plant, loop).

    Columns: ``max_abscissa`` and ``theta2_at_max`` (least stable configuration), ``stable``
    (max_abscissa < 0) and, if the table has margins, per joint the largest ``gm_lower_j``, the
    smallest ``gm_upper_j``, ``pm_j`` and ``sm_j`` over the grid.
    """
    if not isinstance(table, pd.DataFrame) or "spectral_abscissa" not in table:
        raise ValueError("table must be a pandas.DataFrame from flexarm.analysis.case_criteria.linear_stability")
    out = []
    for key, group in table.groupby(["controller", "plant", "loop"], sort=False):
        k = int(np.argmax(group["spectral_abscissa"].to_numpy()))
        row = dict(zip(("controller", "plant", "loop"), key), max_abscissa=float(group["spectral_abscissa"].iloc[k]),
                   theta2_at_max=float(group["theta2"].iloc[k]))
        row["stable"] = row["max_abscissa"] < 0.0
        for col in group.columns:
            if col.startswith("gm_lower_"):
                row[col] = float(group[col].max())
            elif col.startswith(("gm_upper_", "pm_", "sm_")):
                row[col] = float(group[col].min())
        out.append(row)
    return pd.DataFrame(out)


def rk4_resolution(arm, theta2=None, dt: float = 5e-4) -> dict:
    """Highest natural frequency of ``arm`` (joints free) over ``theta_2``, and ``omega dt``.

    The grid maximum (default :func:`theta2_grid` (72)) is refined by a bounded scalar search
    around the best grid point.  Returns ``dict(highest_frequency (rad/s), theta2 (rad),
    omega_dt, resolved = omega_dt < 0.5, lowest_frequency (rad/s), lowest_locked_frequency
    (rad/s))``; the last two over the grid only.
    """
    import scipy.optimize

    _check_arm(arm)
    dt = time_step("dt", dt)
    theta2 = _theta2(theta2, None)
    theta2 = theta2_grid(72) if theta2 is None else theta2
    n = arm.n_joints

    def freqs(t2, joints="free"):
        theta = np.zeros(n)
        theta[1] = t2
        return arm.natural_frequencies(theta, joints)

    free = np.array([freqs(t) for t in theta2])
    locked = np.array([freqs(t, "locked") for t in theta2])
    k = int(np.argmax(free[:, -1]))
    best_t, best_w = float(theta2[k]), float(free[k, -1])
    if theta2.size > 1:
        step = float(np.min(np.diff(np.sort(theta2))))
        res = scipy.optimize.minimize_scalar(lambda t: -freqs(t)[-1], bounds=(best_t - step, best_t + step),
                                             method="bounded", options=dict(xatol=1e-6))
        if -res.fun > best_w:
            best_t, best_w = float(res.x), float(-res.fun)
    return dict(highest_frequency=best_w, theta2=best_t, omega_dt=best_w * dt, resolved=best_w * dt < 0.5,
                lowest_frequency=float(free[:, 0].min()), lowest_locked_frequency=float(locked[:, 0].min()))


def maneuver_envelope(arm, speeds=PAPER_SPEEDS, final=PAPER_FINAL, payload_increase: float = PAPER_PAYLOAD_INCREASE,
                      controllers=None, duration: float = 6.0, dt: float = 5e-4, torque_limits=None,
                      speed_limits=None, deflection_limit: float = SMALL_DEFLECTION) -> pd.DataFrame:
    """Simulate the paper's maneuvers and compare their peaks with the drives' and the model's limits.

    Every controller (designed on ``arm``) runs ``Maneuver(final, speed=(w, ..., w))`` from rest at
    zero for each ``w`` in ``speeds``, on the nominal arm and on the plant with
    ``payload_increase`` kg (0 skips it), without actuator limits (the commanded torque is the
    applied one).

    Parameters
    ----------
    torque_limits, speed_limits : sequence of float, optional
        Per joint: peak joint torque (N m) and joint speed limit (rad/s), e.g.
        :func:`flexarm.cases.torque_limits` and ``[d.max_joint_speed for d in
        flexarm.cases.joint_drives(name)]``.  Omitted: not checked (NaN ratios).
    deflection_limit : float
        Largest tip deflection / link length counted as small, in (0, 1).

    Returns
    -------
    pandas.DataFrame
        One row per (speed, plant, controller): ``status`` ("finished" or "diverged at t s"),
        per joint ``j``: ``peak_torque_j`` (N m), ``torque_ratio_j`` (peak / limit),
        ``peak_rate_j`` (rad/s), ``speed_ratio_j``, ``deflection_ratio_j`` (largest |tip
        deflection| of link j / l_j), ``overshoot_j`` (%), ``settling_time_j`` (s, NaN if not
        settled); and ``within_torque``, ``within_speed``, ``small_deflection`` (all joints/links).
        A diverged run keeps the peaks up to its divergence.
    """
    from ..simulation.loop import SimulationDiverged, simulate
    from ..control.trajectories import Maneuver

    _check_arm(arm)
    n = arm.n_joints
    speeds = per_entry("speeds", speeds, ranged("speed"))
    final = angles("final", final, n)
    payload_increase = physical("payload_increase", payload_increase)
    duration = positive("duration", duration)
    dt = time_step("dt", dt)
    deflection_limit = in_interval("deflection_limit", deflection_limit, 0.0, 1.0)
    if deflection_limit == 0.0:
        raise ValueError("deflection_limit = 0.0 is out of range: must be in (0, 1) (a fraction of the link length)")

    def limits(name, values, field):
        if values is None:
            return np.full(n, np.nan)
        return np.array(per_entry(name, values, ranged(field), n, scalar=False, what="entries (one per joint)"))

    tmax = limits("torque_limits", torque_limits, "torque_limit")
    wmax = limits("speed_limits", speed_limits, "joint_speed")
    _controllers(arm, controllers, build=False)
    ctrls = _controllers(arm, controllers)
    plants = [("nominal", arm)]
    if payload_increase > 0.0:
        plants.append(("payload", arm.with_payload_increase(payload_increase)))
    lengths = np.array([k.length for k in arm.links])
    rows = []
    for w in speeds:
        traj = Maneuver(final=final, speed=(w,) * n)
        for plant_name, plant in plants:
            for name, ctrl in ctrls.items():
                try:
                    res = simulate(arm, ctrl, traj, duration=duration, dt=dt, plant=plant)
                    status = "finished"
                except SimulationDiverged as exc:
                    res = exc.partial
                    status = f"diverged at {exc.time:.3f} s"
                tau = np.nanmax(np.abs(res.tau_applied), axis=0)
                rate = np.nanmax(np.abs(res.dtheta), axis=0)
                defl = np.nanmax(np.abs(res.tip_deflection), axis=0) / lengths
                row = dict(speed=w, plant=plant_name, controller=name, status=status)
                metrics = res.metrics() if status == "finished" else [{} for _ in range(n)]
                for j in range(n):
                    row[f"peak_torque_{j + 1}"] = float(tau[j])
                    row[f"torque_ratio_{j + 1}"] = float(tau[j] / tmax[j])
                    row[f"peak_rate_{j + 1}"] = float(rate[j])
                    row[f"speed_ratio_{j + 1}"] = float(rate[j] / wmax[j])
                    row[f"deflection_ratio_{j + 1}"] = float(defl[j])
                    row[f"overshoot_{j + 1}"] = float(metrics[j].get("overshoot", np.nan))
                    row[f"settling_time_{j + 1}"] = float(metrics[j].get("settling_time", np.nan))
                row["within_torque"] = bool(np.all(tau <= tmax)) if torque_limits is not None else None
                row["within_speed"] = bool(np.all(rate <= wmax)) if speed_limits is not None else None
                row["small_deflection"] = bool(np.all(defl <= deflection_limit))
                rows.append(row)
    return pd.DataFrame(rows)
