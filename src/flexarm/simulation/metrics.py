r"""[simulation] Performance metrics of a simulated maneuver (plain NumPy).

Conventions
-----------
* ``t`` is a 1-D array of ``T`` sample times (s), non-decreasing.
* Per-joint signals are ``(T, n)`` arrays; a 1-D ``(T,)`` array is treated as
  a single joint and the metric is then returned as a Python ``float``
  instead of an ``(n,)`` array.
* ``initial`` / ``final`` are scalars or ``(n,)`` arrays; the amplitude of
  joint ``i`` is :math:`A_i = \theta_{f,i} - \theta_{0,i}`.
* NaNs in a signal (e.g. a diverged simulation) propagate to the metric.

Definitions (section 4 of Liu, Liu & Meng 2018)
-----------------------------------------------
Overshoot (%)
    .. math:: OS_i = 100\,\frac{\max\left(0,\ \max_k s_i\,(\theta_i(t_k)
              - \theta_{f,i})\right)}{|A_i|},\qquad s_i = \operatorname{sign}A_i,

    i.e. the largest excursion beyond the target in the direction of
    motion.  It is 0 if the response never passes the target and NaN if
    :math:`A_i = 0`.
Settling time (s)
    The first time after which :math:`|\theta_i - \theta_{f,i}| \le
    b\,|A_i|` holds for every later sample (``b = band``, 2 % by default).
    See :func:`settling_time` for the interpolation rule.
RMS tracking error (rad), Eq. (16)
    .. math:: M(x) = \sqrt{\frac{1}{t_f}\int_0^{t_f}(x_d - x)^2\,dt}
              \approx \sqrt{\frac{1}{N}\sum_{k=1}^{N}(x_{d,k} - x_k)^2}.

    The paper calls this index "mean square error (MSE)", but with the
    square root it is a *root*-mean-square error; :func:`rms_error`
    computes exactly Eq. (16).
Deflection metrics (m)
    Peak :math:`\max_k |w_i(t_k)|`, RMS :math:`\sqrt{\mathrm{mean}_k
    w_i^2}` and residual vibration (RMS and peak restricted to samples with
    :math:`t_k > t_{end}`, the end of the reference maneuver).
Torque metrics
    Peak torque :math:`\max_k|\tau_i(t_k)|` (N m) and control effort
    :math:`E_i = \int \tau_i^2\,dt` (N^2 m^2 s) by the trapezoidal rule.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "overshoot",
    "settling_time",
    "rms_error",
    "peak_deflection",
    "rms_deflection",
    "residual_vibration",
    "peak_torque",
    "control_effort",
    "joint_metrics",
    "METRIC_UNITS",
]

FloatArray = NDArray[np.float64]

#: Units of the entries of the dictionaries returned by :func:`joint_metrics`.
METRIC_UNITS: dict[str, str] = {
    "joint": "1",
    "overshoot": "%",
    "settling_time": "s",
    "rms_error": "rad",
    "peak_deflection": "m",
    "rms_deflection": "m",
    "residual_vibration": "m",
    "residual_peak": "m",
    "peak_torque": "N m",
    "control_effort": "N^2 m^2 s",
}


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
def _signal(x: ArrayLike, name: str, n_samples: int | None = None) -> tuple[FloatArray, bool]:
    """Return ``x`` as a ``(T, n)`` float array and whether it was 1-D."""
    arr = np.asarray(x, dtype=np.float64)
    one_d = arr.ndim == 1
    if one_d:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a (T,) or (T, n) array; got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} must contain at least one sample; got shape {arr.shape}")
    if n_samples is not None and arr.shape[0] != n_samples:
        raise ValueError(
            f"{name} must have {n_samples} samples (one per entry of t); "
            f"got shape {np.shape(x)}"
        )
    return arr, one_d


def _time(t: ArrayLike, name: str = "t") -> FloatArray:
    arr = np.asarray(t, dtype=np.float64)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D array of times; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must contain only finite times")
    if np.any(np.diff(arr) < 0.0):
        raise ValueError(f"{name} must be non-decreasing")
    return arr


def _vector(v: ArrayLike, n: int, name: str) -> FloatArray:
    arr = np.asarray(v, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(
            f"{name} must be a scalar or have shape ({n},) (one entry per joint); "
            f"got shape {arr.shape}"
        )
    return arr


def _out(values: FloatArray, one_d: bool) -> FloatArray | float:
    return float(values[0]) if one_d else values


def _check_band(band: float) -> float:
    b = float(band)
    if not (np.isfinite(b) and b > 0.0):
        raise ValueError(f"band must be a finite fraction in (0, inf), e.g. 0.02; got {band!r}")
    return b


# --------------------------------------------------------------------------
# tracking metrics
# --------------------------------------------------------------------------
def overshoot(
    t: ArrayLike, theta: ArrayLike, initial: ArrayLike, final: ArrayLike
) -> FloatArray | float:
    r"""Percentage overshoot per joint.

    .. math:: OS_i = 100\,\frac{\max\left(0,\ \max_k s_i\,(\theta_i(t_k)
              - \theta_{f,i})\right)}{|\theta_{f,i} - \theta_{0,i}|},
              \qquad s_i = \operatorname{sign}(\theta_{f,i} - \theta_{0,i}).

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times (s); used only to check the number of samples.
    theta : array_like, shape (T, n) or (T,)
        Joint angles (rad).
    initial, final : float or array_like, shape (n,)
        Initial and target angles (rad).

    Returns
    -------
    ndarray, shape (n,), or float
        Overshoot in % of the amplitude; 0 if the response never passes the
        target in the direction of motion, NaN if the amplitude is zero.
    """
    tt = _time(t)
    th, one_d = _signal(theta, "theta", tt.size)
    n = th.shape[1]
    th0 = _vector(initial, n, "initial")
    thf = _vector(final, n, "final")
    amp = thf - th0
    sgn = np.sign(amp)
    excursion = np.max(sgn[None, :] * (th - thf[None, :]), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        os_ = 100.0 * np.maximum(excursion, 0.0) / np.abs(amp)
    os_ = np.where(np.isnan(excursion), np.nan, os_)
    os_ = np.where(amp == 0.0, np.nan, os_)
    return _out(os_, one_d)


def settling_time(
    t: ArrayLike,
    theta: ArrayLike,
    initial: ArrayLike,
    final: ArrayLike,
    band: float = 0.02,
    *,
    interpolate: bool = True,
) -> FloatArray | float:
    r"""Settling time per joint.

    The settling time is the first time :math:`t_s` such that
    :math:`|\theta_i(t) - \theta_{f,i}| \le b\,|\theta_{f,i} - \theta_{0,i}|`
    for all samples with :math:`t \ge t_s` up to the end of the record
    (``b = band``).

    Let ``k`` be the last sample outside the band.  With
    ``interpolate=True`` (default) the signal is taken as linear between
    samples ``k`` and ``k+1`` and :math:`t_s` is the time at which that line
    crosses the band edge, which makes the result nearly independent of the
    sampling step; with ``interpolate=False``, :math:`t_s = t_{k+1}`.

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times (s), non-decreasing.
    theta : array_like, shape (T, n) or (T,)
        Joint angles (rad).
    initial, final : float or array_like, shape (n,)
        Initial and target angles (rad).
    band : float, default 0.02
        Half-width of the band as a fraction of the amplitude.
    interpolate : bool, default True
        Interpolate the band-crossing time linearly between samples.

    Returns
    -------
    ndarray, shape (n,), or float
        Settling time (s).  ``t[0]`` if the response is inside the band from
        the start; NaN if the last sample is outside the band (not settled
        within the record) or the amplitude is zero.
    """
    tt = _time(t)
    th, one_d = _signal(theta, "theta", tt.size)
    n = th.shape[1]
    th0 = _vector(initial, n, "initial")
    thf = _vector(final, n, "final")
    b = _check_band(band)
    tol = b * np.abs(thf - th0)
    err = th - thf[None, :]
    inside = np.abs(err) <= tol[None, :]
    out = np.full(n, np.nan)
    for j in range(n):
        if tol[j] == 0.0 or not inside[-1, j]:
            continue
        outside = np.flatnonzero(~inside[:, j])
        if outside.size == 0:
            out[j] = tt[0]
            continue
        k = int(outside[-1])
        if not interpolate:
            out[j] = tt[k + 1]
            continue
        e0, e1 = err[k, j], err[k + 1, j]
        if not np.isfinite(e0):
            out[j] = tt[k + 1]
            continue
        edge = tol[j] if e0 > 0.0 else -tol[j]
        frac = (e0 - edge) / (e0 - e1)
        out[j] = tt[k] + frac * (tt[k + 1] - tt[k])
    return _out(out, one_d)


def rms_error(
    theta_d: ArrayLike, theta: ArrayLike, t: ArrayLike | None = None
) -> FloatArray | float:
    r"""Root-mean-square tracking error, Eq. (16) of the paper.

    .. math:: M(x) = \sqrt{\frac{1}{N}\sum_{k=1}^{N} (x_{d,k} - x_k)^2}

    The paper labels this index "MSE", but because of the square root it is
    an RMS error (same units as the angle).

    Parameters
    ----------
    theta_d : array_like, shape (T, n) or (T,)
        Desired angles (rad).
    theta : array_like, same shape as ``theta_d``
        Actual angles (rad).
    t : array_like, shape (T,), optional
        If given, the integral form
        :math:`\sqrt{\frac{1}{t_f - t_0}\int (x_d - x)^2 dt}` is evaluated
        with the trapezoidal rule (useful for non-uniform sampling; equal to
        the sample mean up to end-point weights for uniform sampling).

    Returns
    -------
    ndarray, shape (n,), or float
        RMS error (rad).
    """
    xd, one_d = _signal(theta_d, "theta_d")
    x, one_d_x = _signal(theta, "theta")
    if x.shape != xd.shape:
        raise ValueError(
            f"theta must have the same shape as theta_d {np.shape(theta_d)}; "
            f"got {np.shape(theta)}"
        )
    sq = (xd - x) ** 2
    if t is None:
        val = np.sqrt(np.mean(sq, axis=0))
    else:
        tt = _time(t)
        if tt.size != sq.shape[0]:
            raise ValueError(f"t must have {sq.shape[0]} samples; got {tt.size}")
        span = tt[-1] - tt[0]
        if span <= 0.0:
            raise ValueError("t must span a positive duration for the integral form")
        val = np.sqrt(np.trapezoid(sq, tt, axis=0) / span)
    return _out(val, one_d and one_d_x)


# --------------------------------------------------------------------------
# deflection metrics
# --------------------------------------------------------------------------
def peak_deflection(deflection: ArrayLike) -> FloatArray | float:
    r"""Peak absolute deflection per link, :math:`\max_k |w_i(t_k)|`.

    Parameters
    ----------
    deflection : array_like, shape (T, n) or (T,)
        Link (tip) deflections (m).

    Returns
    -------
    ndarray, shape (n,), or float
        Peak deflection (m).
    """
    w, one_d = _signal(deflection, "deflection")
    return _out(np.max(np.abs(w), axis=0), one_d)


def rms_deflection(deflection: ArrayLike) -> FloatArray | float:
    r"""RMS deflection per link, :math:`\sqrt{\frac{1}{N}\sum_k w_i(t_k)^2}`.

    Parameters
    ----------
    deflection : array_like, shape (T, n) or (T,)
        Link (tip) deflections (m).

    Returns
    -------
    ndarray, shape (n,), or float
        RMS deflection (m).
    """
    w, one_d = _signal(deflection, "deflection")
    return _out(np.sqrt(np.mean(w**2, axis=0)), one_d)


def residual_vibration(
    t: ArrayLike, deflection: ArrayLike, after: float
) -> tuple[FloatArray | float, FloatArray | float]:
    r"""Residual vibration: RMS and peak deflection for :math:`t > t_{after}`.

    .. math:: R_i = \sqrt{\frac{1}{N'}\sum_{t_k > t_a} w_i(t_k)^2},\qquad
              P_i = \max_{t_k > t_a} |w_i(t_k)|

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times (s).
    deflection : array_like, shape (T, n) or (T,)
        Link (tip) deflections (m).
    after : float
        Start of the residual window (s), typically the end of the maneuver;
        only samples strictly after it are used.

    Returns
    -------
    rms, peak : ndarray, shape (n,), or float
        Residual RMS and peak deflection (m); NaN if no sample lies after
        ``after``.
    """
    tt = _time(t)
    w, one_d = _signal(deflection, "deflection", tt.size)
    a = float(after)
    if np.isnan(a):
        raise ValueError(f"after must be a time in s (not NaN); got {after!r}")
    mask = tt > a
    if not np.any(mask):
        nan = np.full(w.shape[1], np.nan)
        return _out(nan, one_d), _out(nan.copy(), one_d)
    tail = w[mask]
    rms = np.sqrt(np.mean(tail**2, axis=0))
    peak = np.max(np.abs(tail), axis=0)
    return _out(rms, one_d), _out(peak, one_d)


# --------------------------------------------------------------------------
# torque metrics
# --------------------------------------------------------------------------
def peak_torque(tau: ArrayLike) -> FloatArray | float:
    r"""Peak absolute torque per joint, :math:`\max_k |\tau_i(t_k)|` (N m).

    Parameters
    ----------
    tau : array_like, shape (T, n) or (T,)
        Joint torques (N m).

    Returns
    -------
    ndarray, shape (n,), or float
    """
    u, one_d = _signal(tau, "tau")
    return _out(np.max(np.abs(u), axis=0), one_d)


def control_effort(t: ArrayLike, tau: ArrayLike) -> FloatArray | float:
    r"""Control effort per joint, :math:`E_i = \int_{t_0}^{t_f} \tau_i^2\,dt`.

    The integral is evaluated with the trapezoidal rule on the sample grid,
    :math:`E_i \approx \sum_k \tfrac{1}{2}(\tau_{i,k}^2 + \tau_{i,k+1}^2)
    (t_{k+1} - t_k)`.

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times (s).
    tau : array_like, shape (T, n) or (T,)
        Joint torques (N m).

    Returns
    -------
    ndarray, shape (n,), or float
        Control effort (N^2 m^2 s); 0 for a single sample.
    """
    tt = _time(t)
    u, one_d = _signal(tau, "tau", tt.size)
    return _out(np.asarray(np.trapezoid(u**2, tt, axis=0), dtype=np.float64), one_d)


# --------------------------------------------------------------------------
# summary
# --------------------------------------------------------------------------
def joint_metrics(
    t: ArrayLike,
    theta: ArrayLike,
    theta_d: ArrayLike,
    initial: ArrayLike,
    final: ArrayLike,
    end_time: ArrayLike,
    tip_deflection: ArrayLike,
    tau: ArrayLike,
    band: float = 0.02,
) -> list[dict[str, Any]]:
    """All per-joint metrics of one simulation.

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times (s).
    theta, theta_d : array_like, shape (T, n)
        Actual and desired joint angles (rad); ``theta_d`` is the raw
        reference used for :func:`rms_error`.
    initial, final : float or array_like, shape (n,)
        Initial and target angles (rad).
    end_time : float or array_like, shape (n,)
        Time at which each reference reaches its final value (s); residual
        vibration is evaluated for ``t > max(end_time)``.
    tip_deflection : array_like, shape (T, n)
        Tip deflection of each link (m); link ``i`` is paired with joint ``i``.
    tau : array_like, shape (T, n)
        Total joint torques (N m).
    band : float, default 0.02
        Settling band as a fraction of the amplitude.

    Returns
    -------
    list of dict
        One dict per joint with keys ``"joint"`` (1-based int),
        ``"overshoot"`` (%), ``"settling_time"`` (s), ``"rms_error"`` (rad),
        ``"peak_deflection"`` (m), ``"rms_deflection"`` (m),
        ``"residual_vibration"`` (m, RMS for ``t > max(end_time)``),
        ``"residual_peak"`` (m), ``"peak_torque"`` (N m) and
        ``"control_effort"`` (N^2 m^2 s); values are Python floats.  Units
        are listed in :data:`METRIC_UNITS`.
    """
    tt = _time(t)
    T = tt.size
    th, _ = _signal(theta, "theta", T)
    n = th.shape[1]

    def _joint_signal(x: ArrayLike, name: str) -> FloatArray:
        arr, _ = _signal(x, name, T)
        if arr.shape[1] != n:
            raise ValueError(
                f"{name} must have shape ({T}, {n}) like theta; got {np.shape(x)}"
            )
        return arr

    thd = _joint_signal(theta_d, "theta_d")
    w = _joint_signal(tip_deflection, "tip_deflection")
    u = _joint_signal(tau, "tau")
    te = _vector(end_time, n, "end_time")
    t_after = float(np.max(te))

    os_ = np.atleast_1d(overshoot(tt, th, initial, final))
    ts = np.atleast_1d(settling_time(tt, th, initial, final, band))
    rms = np.atleast_1d(rms_error(thd, th))
    pk = np.atleast_1d(peak_deflection(w))
    rmsw = np.atleast_1d(rms_deflection(w))
    res_rms, res_pk = residual_vibration(tt, w, t_after)
    res_rms, res_pk = np.atleast_1d(res_rms), np.atleast_1d(res_pk)
    ptq = np.atleast_1d(peak_torque(u))
    eff = np.atleast_1d(control_effort(tt, u))

    rows: list[dict[str, Any]] = []
    for i in range(n):
        rows.append(
            {
                "joint": i + 1,
                "overshoot": float(os_[i]),
                "settling_time": float(ts[i]),
                "rms_error": float(rms[i]),
                "peak_deflection": float(pk[i]),
                "rms_deflection": float(rmsw[i]),
                "residual_vibration": float(res_rms[i]),
                "residual_peak": float(res_pk[i]),
                "peak_torque": float(ptq[i]),
                "control_effort": float(eff[i]),
            }
        )
    return rows
