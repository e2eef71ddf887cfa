"""[control] Input shaping of the reference (ZV, ZVD, EI) designed from the arm's flexible modes, on the contract.

An input shaper replaces the reference by a sum of delayed, scaled copies of itself,

.. math:: r(t) = \\sum_{i=1}^{m} A_i\\, \\theta_d(t - t_i), \\qquad \\sum_i A_i = 1,

chosen so that the vibration a lightly damped mode of natural frequency ``omega`` and
damping ratio ``zeta`` keeps after the last impulse is zero (ZV, ZVD) or bounded (EI).
With ``omega_d = omega sqrt(1 - zeta^2)``, ``K = exp(-zeta pi / sqrt(1 - zeta^2))`` and the
damped half period ``T_h = pi / omega_d``:

* **ZV** (Singer & Seering 1990, "Preshaping command inputs to reduce system vibration",
  J. Dyn. Sys. Meas. Control 112(1):76-82): ``A = [1, K] / (1 + K)``, ``t = [0, T_h]``;
* **ZVD** (the same paper; zero vibration and zero derivative with respect to ``omega``):
  ``A = [1, 2K, K^2] / (1 + K)^2``, ``t = [0, T_h, 2 T_h]``;
* **EI**, extra-insensitive (Singhose, Seering & Singer 1994, "Residual vibration reduction
  using vector diagrams to generate shaping inputs", J. Mech. Des. 116:654-659): three
  impulses at ``0, t_2, T_d`` whose residual vibration at the modelling frequency equals the
  tolerable level ``V`` (default 5 %) and is zero at one frequency below and one above it.
  Undamped: ``A = [(1 + V)/4, (1 - V)/2, (1 + V)/4]``, ``t = [0, pi/omega, 2 pi/omega]``;
  damped: these conditions solved with :func:`scipy.optimize.least_squares` from the
  undamped solution (:func:`ei_shaper`; it agrees with the published curve fits of the
  damped EI to their accuracy, tested).

Residual vibration (the percentage vibration of Singer & Seering 1990), for a mode
``(omega, zeta)`` and the impulses ``(A_i, t_i)``:

.. math:: V(\\omega, \\zeta) = e^{-\\zeta\\omega t_m}\\sqrt{C^2 + S^2}, \\quad
          C = \\sum_i A_i e^{\\zeta\\omega t_i}\\cos(\\omega_d t_i), \\quad
          S = \\sum_i A_i e^{\\zeta\\omega t_i}\\sin(\\omega_d t_i)

(:meth:`Shaper.residual`): the vibration after the shaped command relative to that of a
single unit impulse at ``t_m``.  The amplitude of a mode with pole ``s`` after the shaped
command, relative to its amplitude without shaping *at the same time*, is ``|sum_i A_i
exp(-s t_i)| = e^{zeta omega t_m} V`` (:meth:`Shaper.attenuation`).

The mode is a flexible mode of the design model at a configuration
(:func:`flexible_mode`): with the joints ``"free"`` (zero joint torque; the default) or
``"locked"``.  Why free by default: the closed loops of the paper's schemes on the default
arm ``geared_two_link`` vibrate at their first flexible mode within 3 % of the first
free-joint frequency (91.7 rad/s straight; PD 91.8, ADRC-PD 93.9, ADRC-NPD 94.2 rad/s), 2.3
times the first locked-joint frequency (39.1 rad/s): the servo loops (bandwidths of a few rad/s) hold
the joints far less stiffly than a lock would at these frequencies (``docs/controllers.md``,
tested).  The configuration (``configuration``) is the run's initial or final reference
configuration, the mean of the two designs, or ``"scheduled"``: the impulses follow the
configuration the reference asks for at each instant (two-link arms: the modes depend on
``theta_2`` only; a table over ``theta_2`` interpolated periodically, as the LQR schedule).
Default ``"final"``: the residual vibration a shaper is for is the one after the maneuver,
at the final configuration.

The part (:class:`InputShaper`) keeps the reference's sampled history in its own ring
buffer and reads the delayed copies by linear interpolation between control instants
(the delays are not whole periods); before ``t = 0`` the reference is at rest at its
initial angle.  ``"zv+NAME"``, ``"zvd+NAME"``, ``"ei+NAME"`` put it in front of the
registered controller ``NAME``'s own prefilter (the ADRC's tracking differentiators then
track the shaped reference): :func:`flexarm.controllers.register_wrapper`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np

from .._validation import choice, describe, in_interval, integer_at_least, integer_in, is_number, physical, positive
from .contract import Controller, NoPrefilter, Prefilter

__all__ = ["Shaper", "zv_shaper", "zvd_shaper", "ei_shaper", "design_shaper", "SHAPER_KINDS", "flexible_mode",
           "InputShaper", "SHAPER_PARAMETERS", "shaper_fields", "check_shaper_parameters", "MAX_SCHEDULE_POINTS"]

#: The shaper families, by registry prefix.
SHAPER_KINDS = ("zv", "zvd", "ei")
_CONFIGURATIONS = ("initial", "final", "mean", "scheduled")
_BASES = ("free", "locked")


# --------------------------------------------------------------------------------------------- design
@dataclass(frozen=True)
class Shaper:
    """An impulse sequence ``(A_i, t_i)``: amplitudes summing to one, times from 0 (s), increasing."""

    amplitudes: np.ndarray
    times: np.ndarray

    def __post_init__(self):
        a = np.array(self.amplitudes, dtype=float).ravel()
        t = np.array(self.times, dtype=float).ravel()
        if a.shape != t.shape or a.size < 1 or not (np.all(np.isfinite(a)) and np.all(np.isfinite(t))):
            raise ValueError(f"amplitudes and times must be finite and of one length, got {a!r}, {t!r}")
        if abs(a.sum() - 1.0) > 1e-9:
            raise ValueError(f"amplitudes must sum to 1 (unit static gain), got {a.sum()!r}")
        if t[0] != 0.0 or np.any(np.diff(t) < 0.0):
            raise ValueError(f"times must start at 0 and not decrease, got {t!r}")
        a.flags.writeable = t.flags.writeable = False
        object.__setattr__(self, "amplitudes", a)
        object.__setattr__(self, "times", t)

    @property
    def duration(self) -> float:
        """Time of the last impulse ``t_m`` (s): how much longer the shaped command lasts."""
        return float(self.times[-1])

    def attenuation(self, s) -> np.ndarray:
        """``|sum_i A_i exp(-s t_i)|`` for complex poles ``s`` (1/s): residual relative to no shaping, same time."""
        s = np.asarray(s, dtype=complex)
        return np.abs(np.exp(-s[..., None] * self.times) @ self.amplitudes)

    def residual(self, omega, zeta=0.0) -> np.ndarray:
        """Singer & Seering's percentage residual vibration ``V(omega, zeta)`` of a mode (module docstring)."""
        omega = np.asarray(omega, dtype=float)
        zeta = float(zeta)
        s = -zeta * omega + 1j * omega * math.sqrt(1.0 - zeta * zeta)
        return np.exp(-zeta * omega * self.duration) * self.attenuation(s)

    def convolve(self, other: "Shaper") -> "Shaper":
        """The shaper of both in series (every pair of impulses): it cancels the modes of each."""
        a = np.multiply.outer(self.amplitudes, other.amplitudes).ravel()
        t = np.add.outer(self.times, other.times).ravel()
        order = np.argsort(t, kind="stable")
        return Shaper(a[order] / a.sum(), t[order])


def _check_mode(omega, zeta):
    omega = positive("omega", omega)
    zeta = in_interval("zeta", zeta, 0.0, 1.0)
    return omega, zeta, omega * math.sqrt(1.0 - zeta * zeta), math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta * zeta))


def zv_shaper(omega, zeta=0.0) -> Shaper:
    """Zero-vibration shaper of Singer & Seering (1990): ``A = [1, K]/(1 + K)``, ``t = [0, pi/omega_d]``."""
    omega, zeta, wd, K = _check_mode(omega, zeta)
    return Shaper(np.array([1.0, K]) / (1.0 + K), [0.0, math.pi / wd])


def zvd_shaper(omega, zeta=0.0) -> Shaper:
    """ZV-and-derivative shaper (Singer & Seering 1990): ``A = [1, 2K, K^2]/(1 + K)^2``, ``t = [0, 1, 2] pi/omega_d``."""
    omega, zeta, wd, K = _check_mode(omega, zeta)
    return Shaper(np.array([1.0, 2.0 * K, K * K]) / (1.0 + K) ** 2, np.array([0.0, 1.0, 2.0]) * math.pi / wd)


def ei_shaper(omega, zeta=0.0, tolerance=0.05) -> Shaper:
    """Extra-insensitive shaper (Singhose, Seering & Singer 1994), three impulses at ``0, t_2, T_d``.

    Conditions, with ``V(w)`` the residual vibration (:meth:`Shaper.residual`) at the design
    damping ``zeta`` and ``T_d = 2 pi / omega_d``: ``sum A_i = 1``; ``V(omega) = tolerance``
    (the vibration at the modelling frequency is limited, not zeroed); ``C = S = 0`` at two
    frequencies ``w_lo < omega < w_hi`` (zero vibration there); ``t_3 = T_d``.  Six equations
    in ``A_1..3``, ``t_2``, ``w_lo``, ``w_hi``.  Undamped their solution is the closed form
    ``A = [(1 + V)/4, (1 - V)/2, (1 + V)/4]``, ``t = [0, pi, 2 pi]/omega`` (the hump of ``V``
    then sits exactly at ``omega``); with damping they are solved by
    :func:`scipy.optimize.least_squares` (normalised time ``omega t``, ``w_lo = 1 - a^2``,
    ``w_hi = 1 + b^2``) from that solution, to a residual below 1e-12.
    """
    omega, zeta, wd, K = _check_mode(omega, zeta)
    V = in_interval("tolerance", tolerance, 0.0, 0.25, closed_high=True)
    if V == 0.0:
        raise ValueError("tolerance = 0 is out of range: must be in (0, 0.25] (0 is the ZVD shaper)")
    A, tn = _ei_normalised(zeta, V)
    return Shaper(A, np.asarray(tn) / omega)


@functools.lru_cache(maxsize=1024)
def _ei_normalised(zeta, V):
    """EI amplitudes and times ``omega t`` (they depend on zeta and V only): cached, immutable."""
    import scipy.optimize

    c = math.sqrt(1.0 - zeta * zeta)
    r = math.acos(-(1.0 - V) / (1.0 + V)) / math.pi  # undamped zero-vibration frequencies r and 2 - r
    if zeta == 0.0:
        A, t2 = np.array([(1.0 + V) / 4.0, (1.0 - V) / 2.0, (1.0 + V) / 4.0]), math.pi
    else:
        t3 = 2.0 * math.pi / c

        def cs(A, tn, w):  # C, S at frequency ratio w (normalised times tn = omega t)
            e = np.exp(zeta * w * tn)
            return A @ (e * np.cos(w * c * tn)), A @ (e * np.sin(w * c * tn))

        def eqs(x):
            A = x[:3]
            tn = np.array([0.0, x[3], t3])
            C, S = cs(A, tn, 1.0)
            out = [A.sum() - 1.0, math.exp(-zeta * t3) * math.hypot(C, S) - V]
            for w in (1.0 - x[4] ** 2, 1.0 + x[5] ** 2):
                out.extend(cs(A, tn, w))
            return np.array(out)

        x0 = np.array([(1.0 + V) / 4.0, (1.0 - V) / 2.0, (1.0 + V) / 4.0, math.pi / c, math.sqrt(1.0 - r),
                       math.sqrt(1.0 - r)])
        sol = scipy.optimize.least_squares(eqs, x0, xtol=1e-15, ftol=1e-15, gtol=1e-15)
        x = sol.x
        if np.max(np.abs(eqs(x))) > 1e-12 or np.any(x[:3] <= 0) or not 0 < x[3] < t3 or min(abs(x[4]), abs(x[5])) < 1e-3:
            raise ValueError(f"no EI shaper for zeta = {zeta!r}, tolerance = {V!r}: its design equations have no "
                             f"solution with positive impulses (residual {np.max(np.abs(eqs(x))):.2g})")
        A, t2 = x[:3], x[3]
    return tuple(A / A.sum()), (0.0, float(t2), 2.0 * math.pi / c)


def design_shaper(kind, omega, zeta=0.0, tolerance=0.05) -> Shaper:
    """The ``"zv"``, ``"zvd"`` or ``"ei"`` shaper of a mode ``(omega rad/s, zeta)`` (``tolerance``: EI only)."""
    choice("kind", kind, SHAPER_KINDS)
    if kind == "zv":
        return zv_shaper(omega, zeta)
    if kind == "zvd":
        return zvd_shaper(omega, zeta)
    return ei_shaper(omega, zeta, tolerance)


def flexible_mode(arm, theta, mode=1, joints="free") -> tuple[float, float]:
    """Natural frequency (rad/s) and damping ratio of flexible mode ``mode`` (1 = lowest) of the arm at ``theta``.

    The linearised flexible motion ``S q'' + D_qq q' + K_qq q = 0`` about rest at ``theta``
    (``q = 0``), with ``S = M_qq - M_qtheta M_thetatheta^-1 M_thetaq`` (``joints="free"``:
    zero joint torque, the joints move) or ``S = M_qq`` (``"locked"``), ``D`` the modal
    damping of the links; from its eigenvalues ``lambda``: ``omega = |lambda|``,
    ``zeta = -Re(lambda) / |lambda|``, sorted by ``omega``.  Without damping ``omega`` is
    :meth:`flexarm.FlexibleArm.natural_frequencies`.
    """
    import scipy.linalg

    choice("joints", joints, _BASES)
    mode = integer_at_least("mode", mode, 1)
    nq = arm.n_modes
    if mode > nq:
        raise ValueError(f"mode = {mode!r} is out of range: the design model has {nq} flexible modes (1..{nq})")
    M = arm.mass_matrix(arm.configuration(theta))
    n = arm.n_joints
    Mtt, Mtq, Mqq = M[:n, :n], M[:n, n:], M[n:, n:]
    S = Mqq - Mtq.T @ np.linalg.solve(Mtt, Mtq) if joints == "free" else Mqq
    K = arm.arrays.stiff[n:, n:]
    D = np.diag(arm.arrays.damping[n:])
    A = np.block([[np.zeros((nq, nq)), np.eye(nq)], [-np.linalg.solve(S, K), -np.linalg.solve(S, D)]])
    lam = scipy.linalg.eigvals(A)
    lam = lam[lam.imag > 0] if np.count_nonzero(lam.imag > 0) == nq else lam[np.argsort(-lam.imag)[:nq]]
    lam = lam[np.argsort(np.abs(lam))]
    w = float(np.abs(lam[mode - 1]))
    return w, float(-lam[mode - 1].real / w)


# --------------------------------------------------------------------------------------------- the part
@numba.njit(cache=True)
def input_shaper_step_k(k, t, bus, amp, delay, hist, head, out):
    """``r = sum_i A_i ref(t - t_i)`` from the ring buffer ``hist`` (L, n, 3), linear interpolation between instants.

    ``amp``, ``delay`` (G, m): the impulses (delays in control periods) on a schedule of G
    points over ``theta_2`` in [0, 2 pi) (G = 1: fixed), interpolated periodically at the
    reference's ``theta_2``.  ``head[0]``: the row of the newest sample.
    """
    ref = bus.ref
    n = ref.shape[0]
    L = hist.shape[0]
    h = (head[0] + 1) % L
    head[0] = h
    for i in range(n):
        for c in range(3):
            hist[h, i, c] = ref[i, c]
            out[i, c] = 0.0
    G = amp.shape[0]
    g0 = 0
    g1 = 0
    w = 0.0
    if G > 1:
        two_pi = 2.0 * math.pi
        pos = (ref[1, 0] % two_pi) / two_pi * G
        g0 = int(math.floor(pos)) % G
        g1 = (g0 + 1) % G
        w = pos - math.floor(pos)
    for j in range(amp.shape[1]):
        a = (1.0 - w) * amp[g0, j] + w * amp[g1, j]
        d = (1.0 - w) * delay[g0, j] + w * delay[g1, j]
        m = int(math.floor(d))
        f = d - m
        i0 = (h - m) % L
        i1 = (h - m - 1) % L
        for i in range(n):
            for c in range(3):
                out[i, c] += a * ((1.0 - f) * hist[i0, i, c] + f * hist[i1, i, c])
    r = bus.r
    for i in range(n):
        for c in range(3):
            r[i, c] = out[i, c]
    return True


def _input_shaper_py(k, t, bus, amp, delay, hist, head, out):
    L = hist.shape[0]
    head[0] = (head[0] + 1) % L
    h = int(head[0])
    hist[h] = bus.ref
    G = amp.shape[0]
    if G > 1:
        pos = (bus.ref[1, 0] % (2 * np.pi)) / (2 * np.pi) * G
        g0 = int(np.floor(pos)) % G
        w = pos - np.floor(pos)
        a_row = (1 - w) * amp[g0] + w * amp[(g0 + 1) % G]
        d_row = (1 - w) * delay[g0] + w * delay[(g0 + 1) % G]
    else:
        a_row, d_row = amp[0], delay[0]
    m = np.floor(d_row).astype(int)
    f = d_row - m
    out[:] = np.einsum("j,jic->ic", a_row * (1 - f), hist[(h - m) % L]) + np.einsum("j,jic->ic", a_row * f,
                                                                                     hist[(h - m - 1) % L])
    bus.r[:] = out
    return True


#: Most control periods in a shaper's delay line (its memory: 24 n bytes a period).
MAX_DELAY_PERIODS = 1.0e7
#: Most points of a ``"scheduled"`` shaper's table over ``theta_2`` (as ``lqr_schedule``: 0.1 degree).
MAX_SCHEDULE_POINTS = 3600


def _scalar(value) -> bool:
    return is_number(value) or isinstance(value, (bool, np.bool_, str, bytes))


def _sequence(name, value, what):
    """The items of a list, tuple or 1-D array; anything else (``None``, a dict, an object) refused naming ``name``."""
    if isinstance(value, np.ndarray) and value.ndim == 1:
        return list(value)
    if isinstance(value, (list, tuple)):
        return list(value)
    raise ValueError(f"{name} must be {what}, got {describe(value)} of type {type(value).__name__}")


def _modes(name, value):
    """Shaped mode numbers: one integer >= 1 or a non-empty sequence of different ones."""
    what = "a mode number (an integer >= 1, 1 = the lowest) or a sequence of different ones"
    items = [value] if _scalar(value) else _sequence(name, value, what)
    if not items:
        raise ValueError(f"{name} must be {what}, got an empty sequence")
    label = (lambda i: name) if _scalar(value) else (lambda i: f"{name}[{i}]")
    modes = tuple(integer_at_least(label(i), m, 1) for i, m in enumerate(items))
    if len(set(modes)) != len(modes):
        raise ValueError(f"{name} = {describe(value)} is not allowed: the mode numbers must be different")
    return modes


def _optional_per_mode(name, value, count, check):
    """``None``, one value for every shaped mode, or one per shaped mode (``count``), each checked."""
    if value is None:
        return None
    if _scalar(value):
        return (check(name, value),) * count
    items = _sequence(name, value, f"a number or a sequence of {count} numbers (one per shaped mode)")
    if len(items) != count:
        raise ValueError(f"{name} must be one number or one per shaped mode ({count}), got {len(items)}")
    return tuple(check(f"{name}[{i}]", v) for i, v in enumerate(items))


def _frequency(name, value):
    return physical(name, value, "bandwidth")


def _damping(name, value):
    return in_interval(name, value, 0.0, 1.0)


def shaper_fields(kind, modes=(1,), configuration="final", joints="free", frequency=None, damping=None,
                  tolerance=0.05, schedule_points=72, *, names=None) -> dict:
    """The checked fields of an :class:`InputShaper` (before any design), errors naming ``names[field]``.

    ``names`` maps a field to the name the user gave it (the registry's ``shaper_*``
    parameters, :data:`SHAPER_PARAMETERS`); default the field's own name.  Ranges:
    ``modes`` integers >= 1 (different), ``frequency`` in ``RANGES["bandwidth"]`` (1e-6 ..
    1e6 rad/s), ``damping`` in [0, 1), ``tolerance`` in (0, 0.25], ``schedule_points`` in
    4 .. :data:`MAX_SCHEDULE_POINTS`.
    """
    nm = (lambda f: (names or {}).get(f, f))
    choice(nm("kind"), kind, SHAPER_KINDS)
    modes = _modes(nm("modes"), modes)
    choice(nm("configuration"), configuration, _CONFIGURATIONS)
    choice(nm("joints"), joints, _BASES)
    frequency = _optional_per_mode(nm("frequency"), frequency, len(modes), _frequency)
    damping = _optional_per_mode(nm("damping"), damping, len(modes), _damping)
    tol = in_interval(nm("tolerance"), tolerance, 0.0, 0.25, closed_high=True)
    if tol == 0.0:
        raise ValueError(f"{nm('tolerance')} = 0 is out of range: must be in (0, 0.25] (0 is the ZVD shaper)")
    points = integer_in(nm("schedule_points"), schedule_points, 4, MAX_SCHEDULE_POINTS,
                        "points of the theta_2 schedule")
    if configuration == "scheduled" and frequency is not None:
        raise ValueError(f"{nm('frequency')} cannot be given with {nm('configuration')}='scheduled' (the schedule is "
                         "the model's frequency along the maneuver): give one or the other")
    return {"kind": kind, "modes": modes, "configuration": configuration, "joints": joints, "frequency": frequency,
            "damping": damping, "tolerance": tol, "schedule_points": points}


@dataclass(frozen=True, kw_only=True)
class InputShaper(Prefilter):
    """Input shaper (ZV, ZVD, EI) on the reference, designed from the design model's flexible mode(s).

    ``r(t) = sum_i A_i ref(t - t_i)`` on every joint and column (angle, rate, acceleration);
    the module docstring gives the shapers and the mode they are designed on.

    Attributes
    ----------
    kind : {"zv", "zvd", "ei"}
    modes : int or tuple of int
        Flexible mode(s) shaped, 1 = the lowest (several: the shapers convolved).  Default 1.
    configuration : {"final", "initial", "mean", "scheduled"}
        Where the mode is taken: the run's final or initial reference configuration, the mean
        of the two designs (frequency and damping averaged), or scheduled over ``theta_2``
        (two-link arms) at the reference's configuration at each instant.  Default "final".
    joints : {"free", "locked"}
        The joints' condition of the mode (:func:`flexible_mode`).  Default "free".
    frequency : float or tuple of float or None
        Natural frequency (rad/s) per shaped mode instead of the model's (not with "scheduled").
    damping : float or tuple of float or None
        Damping ratio per shaped mode instead of the model's, in [0, 1).
    tolerance : float
        EI's tolerable residual vibration ``V``, in (0, 0.25]; default 0.05.  Unused by ZV, ZVD.
    schedule_points : int
        Points of the ``theta_2`` schedule (``"scheduled"``), default 72 (5 degrees).

    The output is recorded as the signal ``"shaped_reference"`` (n, 3).
    """

    kind: str = "zvd"
    modes: tuple = (1,)
    configuration: str = "final"
    joints: str = "free"
    frequency: tuple | None = None
    damping: tuple | None = None
    tolerance: float = 0.05
    schedule_points: int = 72
    compiled_step = staticmethod(input_shaper_step_k)
    python_step = staticmethod(_input_shaper_py)
    state_arrays = ("hist", "head")
    signals = {"shaped_reference": "out"}

    def __post_init__(self):
        fields = shaper_fields(self.kind, self.modes, self.configuration, self.joints, self.frequency, self.damping,
                               self.tolerance, self.schedule_points)
        for key, value in fields.items():
            object.__setattr__(self, key, value)

    def check(self, arm):
        if max(self.modes) > arm.n_modes:
            raise ValueError(f"modes = {self.modes!r} is out of range: the design model has {arm.n_modes} flexible "
                             f"modes (1..{arm.n_modes})")
        if self.configuration == "scheduled" and arm.n_joints > 2:
            raise ValueError("configuration='scheduled' is available for arms of one or two joints (the modes then "
                             f"depend on theta_2 only), got {arm.n_joints} joints")

    def shaper_at(self, arm, theta) -> Shaper:
        """The shaper designed at configuration ``theta`` (the model's modes, or the overrides)."""
        out = None
        for i, m in enumerate(self.modes):
            w, z = self.frequency[i] if self.frequency else None, self.damping[i] if self.damping else None
            if w is None or z is None:
                w0, z0 = flexible_mode(arm, theta, m, self.joints)
                w = w0 if w is None else w
                z = z0 if z is None else z
            sh = design_shaper(self.kind, w, z, self.tolerance)
            out = sh if out is None else out.convolve(sh)
        return out

    def shapers(self, arm, theta_initial, theta_final) -> list[tuple[float, Shaper]]:
        """``[(theta_2, shaper), ...]``: one entry (fixed) or the schedule over ``theta_2`` (``"scheduled"``)."""
        ti = np.asarray(theta_initial, dtype=float)
        tf = np.asarray(theta_final, dtype=float)
        if self.configuration == "initial":
            return [(float("nan"), self.shaper_at(arm, ti))]
        if self.configuration == "final":
            return [(float("nan"), self.shaper_at(arm, tf))]
        if self.configuration == "mean":
            out = None
            for i, m in enumerate(self.modes):
                w, z = [], []
                for th in (ti, tf):
                    wm, zm = flexible_mode(arm, th, m, self.joints)
                    w.append(wm if not self.frequency else self.frequency[i])
                    z.append(zm if not self.damping else self.damping[i])
                sh = design_shaper(self.kind, 0.5 * (w[0] + w[1]), 0.5 * (z[0] + z[1]), self.tolerance)
                out = sh if out is None else out.convolve(sh)
            return [(float("nan"), out)]
        if arm.n_joints == 1:
            return [(float("nan"), self.shaper_at(arm, ti))]
        grid = 2.0 * np.pi * np.arange(self.schedule_points) / self.schedule_points
        return [(float(g), self.shaper_at(arm, np.array([0.0, g]))) for g in grid]

    def arrays(self, ctx):
        if self.configuration in ("final", "mean") and ctx.reference is None:
            raise ValueError(f"configuration={self.configuration!r} needs the run's reference (RunContext.reference)")
        final = ctx.reference[-1, :, 0] if ctx.reference is not None else ctx.reference0[:, 0]
        table = self.shapers(ctx.design_arm, ctx.reference0[:, 0], final)
        m = max(sh.times.size for _, sh in table)
        G = len(table)
        amp, delay = np.zeros((G, m)), np.zeros((G, m))
        T = ctx.control_period
        for g, (_, sh) in enumerate(table):
            if sh.times.size > 1 and sh.times[1] < 2.0 * T:
                raise ValueError(f"the {self.kind} shaper's first delay ({sh.times[1]:.4g} s) is shorter than two "
                                 f"control periods ({2 * T:.4g} s): the mode is too fast for the control rate")
            amp[g, :sh.times.size] = sh.amplitudes
            delay[g, :sh.times.size] = sh.times / T
        if delay.max() > MAX_DELAY_PERIODS:
            raise ValueError(f"the {self.kind} shaper lasts {delay.max() * T:.4g} s, {delay.max():.4g} control periods "
                             f"(more than {MAX_DELAY_PERIODS:.0e} in its delay line): frequency (shaper_frequency) "
                             "is too low for the control rate")
        L = int(math.ceil(delay.max())) + 2
        hist = np.zeros((L, ctx.n_joints, 3))
        hist[:, :, 0] = ctx.reference0[:, 0]  # at rest at the initial angle before t = 0
        return {"amp": amp, "delay": delay, "hist": hist, "head": np.array([L - 1], dtype=np.int64),
                "out": np.zeros((ctx.n_joints, 3))}


# --------------------------------------------------------------------------------------------- registry
#: The parameters of the ``"zv+NAME"``, ``"zvd+NAME"``, ``"ei+NAME"`` controllers (CLI ``--set``, sweep specs).
SHAPER_PARAMETERS = {
    "shaper_mode": "modes",
    "shaper_configuration": "configuration",
    "shaper_joints": "joints",
    "shaper_frequency": "frequency",
    "shaper_damping": "damping",
    "shaper_tolerance": "tolerance",
    "shaper_schedule_points": "schedule_points",
}


def check_shaper_parameters(kind: str, **params) -> dict:
    """Check the ``shaper_*`` parameters of a ``"KIND+NAME"`` controller (:data:`SHAPER_PARAMETERS`), naming them.

    Called by :func:`flexarm.controllers.build` before the inner controller is designed, so
    a bad shaper parameter is refused before any design work; returns the checked
    :class:`InputShaper` fields.
    """
    unknown = set(params) - set(SHAPER_PARAMETERS)
    if unknown:
        raise ValueError(f"unknown shaper parameter(s) {sorted(unknown)}: allowed are {sorted(SHAPER_PARAMETERS)}")
    return shaper_fields(kind, **{SHAPER_PARAMETERS[k]: v for k, v in params.items()},
                         names={v: k for k, v in SHAPER_PARAMETERS.items()})


def shaped(inner: Controller, kind: str, name: str | None = None, **params) -> Controller:
    """``inner`` with an :class:`InputShaper` of ``kind`` in front of its own prefilter.

    ``params`` are the ``shaper_*`` parameters of :data:`SHAPER_PARAMETERS`.  The inner
    controller's other parts are kept; the result is a plain :class:`Controller` named
    ``name`` (default ``"KIND+inner.name"``).
    """
    if not isinstance(inner, Controller):
        raise TypeError(f"inner must be a flexarm.controllers.Controller, got {type(inner).__name__}")
    unknown = set(params) - set(SHAPER_PARAMETERS)
    if unknown:
        raise ValueError(f"unknown shaper parameter(s) {sorted(unknown)}: allowed are {sorted(SHAPER_PARAMETERS)}")
    check_shaper_parameters(kind, **params)  # names the shaper_* parameters as given
    shaper = InputShaper(kind=kind, **{SHAPER_PARAMETERS[k]: v for k, v in params.items()})
    pre = (shaper,) + tuple(p for p in inner.prefilters if not isinstance(p, NoPrefilter))
    return Controller(name=name or f"{kind}+{inner.name}", design_arm=inner.design_arm, prefilter=pre,
                      estimator=inner.estimator, slow_law=inner.slow_law, decoupling=inner.decoupling,
                      fast_law=inner.fast_law, eso_input=inner.eso_input)


def _register():
    from .composite import register_wrapper

    texts = {"zv": "ZV input shaper (Singer & Seering 1990)", "zvd": "ZVD input shaper (Singer & Seering 1990)",
             "ei": "EI input shaper (Singhose, Seering & Singer 1994)"}
    for kind in SHAPER_KINDS:
        register_wrapper(kind, (lambda kd: lambda inner, name=None, **p: shaped(inner, kd, name, **p))(kind),
                         parameters=SHAPER_PARAMETERS, description=texts[kind] + " on the reference",
                         check=(lambda kd: lambda **p: check_shaper_parameters(kd, **p))(kind))


_register()
