"""[simulation] Compiled per-joint metrics of a run's outputs, bit-identical to the NumPy ones (sweeps, issue 14).

:func:`joint_metrics_k` computes the nine metrics of
:func:`flexarm.simulation.metrics.joint_metrics` -- its plain NumPy reference, which the
tests compare it with bit for bit -- straight from the compiled loop's output arrays (views,
no copies): overshoot, settling time (band crossing interpolated), RMS error (Eq. 16),
peak and RMS deflection, residual RMS and peak after the maneuver, peak torque and
control effort (trapezoidal rule).  Sums run in NumPy's order for a ``(T, n)`` float64
array reduced along axis 0 with ``n >= 2`` (one accumulator per column, rows in order:
the same additions in the same order), ``x**2`` is ``x * x`` as NumPy's square, means
divide by the count, and no fused multiply-add is used (numba without ``fastmath``).

Where NumPy's result depends on something this code does not reproduce -- the signs of
zeros in a maximum, NaN payloads, a single joint (NumPy then sums pairwise), times that
are not finite and non-decreasing (NumPy raises) -- it returns ``False`` and the caller
uses the NumPy reference (:func:`flexarm.simulation.loop.output_metrics`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["METRIC_ORDER", "joint_metrics_k", "deflection_rows_k"]

#: Columns of ``out`` in :func:`joint_metrics_k`, the keys of :func:`flexarm.simulation.metrics.joint_metrics`.
METRIC_ORDER = ("overshoot", "settling_time", "rms_error", "peak_deflection", "rms_deflection", "residual_vibration",
                "residual_peak", "peak_torque", "control_effort")


@njit(cache=True)
def deflection_rows_k(X, nmodes, off, tip, defl_out):
    """Tip deflection of every link at every row, ``w_i = sum_j tip[i, j] X[off_i + j]`` (also the deflections of
    a :class:`~flexarm.simulation.results.SimulationResult`: ``flexarm.simulation.loop._kinematics_rows``)."""
    for r in range(X.shape[0]):
        for i in range(nmodes.shape[0]):
            d = 0.0
            for j in range(nmodes[i]):
                d += tip[i, j] * X[r, off[i] + j]
            defl_out[r, i] = d


@njit(cache=True)
def _max_abs(a, j, t, after):
    """``max |a[k, j]|`` over the rows with ``t[k] > after``; NaN flag."""
    m = -np.inf
    for k in range(a.shape[0]):
        if t[k] > after:
            v = abs(a[k, j])
            if v != v:
                return m, True
            if v > m:
                m = v
    return m, False


@njit(cache=True)
def joint_metrics_k(t, th, thd, th0, thf, t_after, w, u, band, out):
    """The metrics of :func:`flexarm.simulation.metrics.joint_metrics` into ``out`` (n, 9) (:data:`METRIC_ORDER`).

    ``t`` (T,), ``th``, ``thd``, ``w``, ``u`` (T, n): times, angles, desired angles (Eq. 16), tip deflections,
    applied torques; ``th0``, ``thf`` (n,) initial and final angles; ``t_after`` the start of the residual
    window; ``band`` the settling band (fraction of the amplitude).  Returns ``False`` when the result would
    not be NumPy's bit for bit (see the module docstring): the caller then computes it with NumPy.
    """
    T = t.shape[0]
    n = th.shape[1]
    if n < 2 or T < 1:
        return False
    for k in range(T):
        if not math.isfinite(t[k]) or (k > 0 and t[k] < t[k - 1]):
            return False
    n_after = 0
    for k in range(T):
        if t[k] > t_after:
            n_after += 1
    for j in range(n):
        # overshoot: 100 max(0, max_k s (theta - theta_f)) / |theta_f - theta_0|
        amp = thf[j] - th0[j]
        if amp != amp:
            return False
        if amp == 0.0:
            out[j, 0] = np.nan
        else:
            sgn = 1.0 if amp > 0.0 else -1.0
            exc = -np.inf
            for k in range(T):
                v = sgn * (th[k, j] - thf[j])
                if v != v:
                    return False
                if v > exc:
                    exc = v
            if exc == 0.0:
                return False  # the sign of a zero maximum is NumPy's business
            out[j, 0] = 100.0 * max(exc, 0.0) / abs(amp)
        # settling time: last sample outside the band, crossing interpolated
        tol = band * abs(thf[j] - th0[j])
        last = -1
        for k in range(T):
            e = th[k, j] - thf[j]
            if not (abs(e) <= tol):
                last = k
        if tol == 0.0 or last == T - 1:
            out[j, 1] = np.nan
        elif last < 0:
            out[j, 1] = t[0]
        else:
            e0 = th[last, j] - thf[j]
            e1 = th[last + 1, j] - thf[j]
            if not math.isfinite(e0):
                out[j, 1] = t[last + 1]
            else:
                edge = tol if e0 > 0.0 else -tol
                frac = (e0 - edge) / (e0 - e1)
                out[j, 1] = t[last] + frac * (t[last + 1] - t[last])
        # RMS error (Eq. 16), RMS deflection: sequential sums of squares, / T
        s_err = 0.0
        s_w = 0.0
        for k in range(T):
            d = thd[k, j] - th[k, j]
            s_err += d * d
            s_w += w[k, j] * w[k, j]
        if s_err != s_err or s_w != s_w:
            return False
        out[j, 2] = math.sqrt(s_err / T)
        out[j, 4] = math.sqrt(s_w / T)
        # peaks (of absolute values: no signed zeros)
        pk, bad = _max_abs(w, j, t, -np.inf)
        if bad:
            return False
        out[j, 3] = pk
        ptq, bad = _max_abs(u, j, t, -np.inf)
        if bad:
            return False
        out[j, 7] = ptq
        # residual vibration after the maneuver
        if n_after == 0:
            out[j, 5] = np.nan
            out[j, 6] = np.nan
        else:
            s_r = 0.0
            for k in range(T):
                if t[k] > t_after:
                    s_r += w[k, j] * w[k, j]
            out[j, 5] = math.sqrt(s_r / n_after)
            rp, bad = _max_abs(w, j, t, t_after)
            if bad:
                return False
            out[j, 6] = rp
        # control effort: trapezoidal rule of tau^2, (dt_k (y_k+1 + y_k)) / 2 summed in order
        s_e = 0.0
        for k in range(T - 1):
            y1 = u[k + 1, j] * u[k + 1, j]
            y0 = u[k, j] * u[k, j]
            s_e += (t[k + 1] - t[k]) * (y1 + y0) / 2.0
        if s_e != s_e:
            return False
        out[j, 8] = s_e
    return True
