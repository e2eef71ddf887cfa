"""[experiments] Per-run numbers of the reproduction, computed from a run's saved time series.

``run_measures(result, band, vibration_fraction)`` is what the report uses for
every run that finished; a run that diverged gets :func:`nan_measures`.  Tests
recompute these from the NetCDF files the report writes.

* ``metrics``: :meth:`flexarm.SimulationResult.metrics` (overshoot %, settling
  time s, RMS error rad of Eq. (16), deflection and torque metrics), one dict
  per joint.
* ``extras`` (lists, one entry per joint/link):

  ``vibration_decay_time``
      last time the tip deflection of link i exceeds ``vibration_fraction`` of
      its peak (s); NaN if it still does at the end of the record.
  ``reference_end_fraction``
      ``(theta_i - theta_0,i) / A_i`` at the end of the desired maneuver
      ``t = pi / omega`` (linear interpolation between samples).
  ``initial_stage_peak_error``
      ``max |theta_d,i - theta_i|`` for ``t <= 2 pi / omega`` (rad).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["run_measures", "nan_measures", "vibration_decay_time", "METRIC_KEYS", "EXTRA_KEYS"]

METRIC_KEYS = ("overshoot", "settling_time", "rms_error", "peak_deflection", "rms_deflection",
               "residual_vibration", "residual_peak", "peak_torque", "control_effort")
EXTRA_KEYS = ("vibration_decay_time", "reference_end_fraction", "initial_stage_peak_error")


def vibration_decay_time(t, w, fraction: float = 0.05) -> np.ndarray:
    """Per column of ``w`` (T, n): the first sample time after the last sample with ``|w| > fraction * max|w|``.

    ``t[0]`` if the deflection is never above the threshold after the first
    sample; NaN if the last sample is still above it, or if ``w`` is all zeros.
    """
    t = np.asarray(t, dtype=float)
    w = np.abs(np.asarray(w, dtype=float))
    if w.ndim == 1:
        w = w[:, None]
    out = np.full(w.shape[1], np.nan)
    for j in range(w.shape[1]):
        peak = float(np.max(w[:, j]))
        if not np.isfinite(peak) or peak == 0.0:
            continue
        above = np.flatnonzero(w[:, j] > fraction * peak)
        k = int(above[-1])
        if k + 1 < t.size:
            out[j] = t[k + 1]
    return out


def _speed(result) -> np.ndarray:
    speed = getattr(result.trajectory, "speed", None)
    if speed is None:
        raise ValueError("reproduction measures need a flexarm.trajectories.Maneuver trajectory")
    return np.asarray(speed, dtype=float)


def run_measures(result, band: float = 0.02, vibration_fraction: float = 0.05) -> tuple[list[dict], dict]:
    """``(metrics, extras)`` of a finished run; see the module docstring."""
    metrics = result.metrics(band=band)
    t = result.t
    traj = result.trajectory
    w = _speed(result)
    amp = np.asarray(traj.final, dtype=float) - np.asarray(traj.initial, dtype=float)
    n = result.n_joints
    frac = []
    peak_err = []
    for i in range(n):
        t_end = math.pi / w[i]
        if t_end <= t[-1]:
            th = float(np.interp(t_end, t, result.theta[:, i]))
            frac.append((th - float(traj.initial[i])) / float(amp[i]) if amp[i] != 0 else math.nan)
        else:
            frac.append(math.nan)
        mask = t <= 2.0 * t_end
        peak_err.append(float(np.max(np.abs(result.theta_d[mask, i] - result.theta[mask, i]))))
    extras = {
        "vibration_decay_time": [float(v) for v in vibration_decay_time(t, result.tip_deflection, vibration_fraction)],
        "reference_end_fraction": [float(v) for v in frac],
        "initial_stage_peak_error": peak_err,
    }
    return metrics, extras


def nan_measures(n_joints: int) -> tuple[list[dict], dict]:
    """All-NaN measures of a run that diverged."""
    metrics = [{"joint": i + 1, **{k: math.nan for k in METRIC_KEYS}} for i in range(n_joints)]
    extras = {k: [math.nan] * n_joints for k in EXTRA_KEYS}
    return metrics, extras
