r"""[control] Joint-space reference trajectories.

Every trajectory is an immutable, keyword-only dataclass that is validated
when it is built (invalid input raises :class:`ValueError` naming the field,
the offending value and the allowed range).  All angles are in rad, times in
s, and every per-joint quantity is a sequence of length ``n`` (the number of
joints).

Common API (see :class:`Trajectory`):

``n_joints``
    Number of joints ``n``.
``initial``, ``final``, ``amplitude``
    ``(n,)`` arrays; ``amplitude = final - initial``.
``end_time``
    ``(n,)`` array, time at which each joint's reference reaches its final
    value.
``evaluate(t)``
    ``(pos, vel, acc)``, each a ``(T, n)`` float64 array.

Three trajectories are provided:

:class:`Maneuver`
    The rest-to-rest maneuver of Liu, Liu & Meng (2018), section 4.1,

    .. math::

        \theta_i(t) = \begin{cases}
            \theta_{0,i} + \dfrac{a_i - \theta_{0,i}}{2}
            \left[\sin\left(\omega_i t - \dfrac{\pi}{2}\right) + 1\right],
            & 0 \le \omega_i t \le \pi,\\[4pt]
            a_i, & \omega_i t > \pi,
        \end{cases}

    where :math:`a_i` is the final angle, :math:`\omega_i` the maneuver
    speed and :math:`\theta_{0,i}` the initial angle (zero in the paper).
:class:`Step`
    A step from ``initial`` to ``final`` at ``time``.
:class:`Sampled`
    User-supplied samples interpolated with a cubic spline.

Trajectories can be converted to plain JSON-compatible dictionaries with
:meth:`Trajectory.to_dict` and rebuilt with :func:`trajectory_from_dict`
(used when results are saved to disk).
"""

from __future__ import annotations

import abc
import dataclasses
import math
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Trajectory",
    "Maneuver",
    "Step",
    "Sampled",
    "trajectory_from_dict",
]

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------
def _fmt(value: Any) -> str:
    """Short, readable representation of an offending value."""
    try:
        arr = np.asarray(value)
        if arr.dtype.kind in "biuf" and arr.size <= 12:
            return repr(arr.tolist())
    except Exception:  # pragma: no cover - repr fallback
        pass
    text = repr(value)
    return text if len(text) <= 120 else text[:117] + "..."


#: Physical ranges of the trajectory fields: angles within simulate's divergence bound on
#: angles (1000 rad); speeds from a 36-day maneuver (1e-6 rad/s) to 1e4 rad/s; times up
#: to 1e9 s (32 years).
ANGLE_LIMIT = 1.0e3
SPEED_RANGE = (1.0e-6, 1.0e4)
TIME_LIMIT = 1.0e9


def _float_array(cls: str, name: str, value: Any) -> FloatArray:
    """Convert ``value`` to a float64 array of real numbers or raise a ValueError naming it.

    Strings (also numeric ones), booleans, ``None`` and other objects are refused.
    """
    from .._validation import real_array

    label = f"{cls}.{name}" if cls else name
    try:
        return real_array(label, value)
    except ValueError:
        raise ValueError(f"{label} must be a real number or a sequence of real numbers; got {_fmt(value)}") from None


def _per_joint(
    cls: str,
    name: str,
    value: Any,
    n: int | None,
    *,
    lower: float = -ANGLE_LIMIT,
    lower_open: bool = False,
    upper: float = ANGLE_LIMIT,
    unit: str = "rad",
    allow_scalar: bool = True,
) -> FloatArray:
    """Validate a per-joint vector.

    Parameters
    ----------
    cls, name
        Class and field name used in error messages.
    value
        Scalar (broadcast to ``n`` entries when ``allow_scalar``) or 1-D
        sequence.
    n
        Required length, or ``None`` to accept any non-empty length.
    lower, lower_open, upper
        Allowed range ``[lower, upper]`` (``(lower, upper]`` when ``lower_open``);
        default the angles' ``[-1000, 1000]`` rad.
    unit
        Unit shown in the message.
    allow_scalar
        Whether a scalar may be broadcast to all joints.
    """
    arr = _float_array(cls, name, value)
    if arr.ndim == 0:
        if not allow_scalar and n is not None:
            raise ValueError(
                f"{cls}.{name} must be a sequence of length {n}; got {_fmt(value)}"
            )
        arr = np.full(1 if n is None else n, float(arr))
    if arr.ndim != 1:
        raise ValueError(
            f"{cls}.{name} must be a scalar or a 1-D sequence (one entry per joint); "
            f"got an array of shape {arr.shape}"
        )
    if arr.size == 0:
        raise ValueError(f"{cls}.{name} must have at least one entry; got {_fmt(value)}")
    if n is not None and arr.size != n:
        raise ValueError(
            f"{cls}.{name} must have one entry per joint (length {n}); "
            f"got length {arr.size}: {_fmt(value)}"
        )
    low_ok = (arr > lower) if lower_open else (arr >= lower)
    bad = ~(np.isfinite(arr) & low_ok & (arr <= upper))
    rng = f"{'(' if lower_open else '['}{lower:g}, {upper:g}] {unit} (finite)"
    if np.any(bad):
        raise ValueError(
            f"{cls}.{name} must lie in {rng}; got {_fmt(value)} "
            f"(invalid entries at joint indices {np.flatnonzero(bad).tolist()})"
        )
    arr = np.ascontiguousarray(arr)
    arr.flags.writeable = False
    return arr


def _endpoints(cls: str, final: Any, initial: Any) -> tuple[FloatArray, FloatArray]:
    """Validated ``final`` (n,) and ``initial`` (n,; zeros when ``None``) of a trajectory."""
    final = _per_joint(cls, "final", final, None)
    if initial is None:
        initial = np.zeros(final.size)
        initial.flags.writeable = False
    else:
        initial = _per_joint(cls, "initial", initial, final.size)
    return final, initial


def _as_time(t: ArrayLike) -> FloatArray:
    """Validate evaluation times: scalar or 1-D, finite."""
    arr = _float_array("", "t", t)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(
            f"t must be a scalar or a 1-D array of times; got an array of shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"t must contain only finite times; got {_fmt(t)}")
    return arr


# --------------------------------------------------------------------------
# base class
# --------------------------------------------------------------------------
class Trajectory(abc.ABC):
    """Common interface of joint-space reference trajectories.

    Subclasses are frozen dataclasses exposing ``initial`` and ``final``
    (``(n,)`` float arrays, rad), ``end_time`` (``(n,)``, s) and
    :meth:`evaluate`.  Equality compares the type and all fields
    element-wise; instances are hashable.
    """

    kind: ClassVar[str] = "trajectory"

    # ``initial`` and ``final`` are dataclass fields or properties of the
    # subclasses; they are deliberately not declared here as properties so
    # that dataclass fields of the same name can be assigned.
    initial: FloatArray
    final: FloatArray

    @property
    def n_joints(self) -> int:
        """Number of joints ``n``."""
        return int(np.shape(self.final)[0])

    @property
    def amplitude(self) -> FloatArray:
        """``final - initial``, shape ``(n,)``, rad."""
        return np.asarray(self.final) - np.asarray(self.initial)

    @property
    @abc.abstractmethod
    def end_time(self) -> FloatArray:
        """Time (s) at which each joint's reference reaches its final value, ``(n,)``."""

    @abc.abstractmethod
    def evaluate(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Reference position, velocity and acceleration.

        Parameters
        ----------
        t : array_like, shape (T,) or scalar
            Times in s (a scalar is treated as ``T = 1``).

        Returns
        -------
        pos, vel, acc : ndarray, shape (T, n)
            Angles (rad), angular velocities (rad/s) and accelerations
            (rad/s^2), float64.
        """

    def position(self, t: ArrayLike) -> FloatArray:
        """Reference position only, shape ``(T, n)``, rad."""
        return self.evaluate(t)[0]

    def reference_array(self, t: ArrayLike) -> FloatArray:
        """Position, velocity and acceleration stacked on a last axis: shape ``(T, n, 3)``, C-contiguous.

        The layout the compiled closed loop reads its reference from
        (:func:`flexarm.simulation.loop.prepare`); the same numbers as :meth:`evaluate`.
        Subclasses may write it directly (:class:`Maneuver` does, saving the stacking copy).
        """
        pos, vel, acc = self.evaluate(t)
        out = np.empty(np.shape(pos) + (3,))
        out[..., 0] = pos
        out[..., 1] = vel
        out[..., 2] = acc
        return out

    @abc.abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible description; inverse of :func:`trajectory_from_dict`."""

    # element-wise equality / hashing for array-valued dataclass fields
    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            a, b = getattr(self, f.name), getattr(other, f.name)
            if np.shape(a) != np.shape(b) or not np.array_equal(a, b):
                return False
        return True

    def __hash__(self) -> int:
        parts: list[Any] = [type(self).__name__]
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            a = np.asarray(getattr(self, f.name), dtype=np.float64)
            parts.append((a.shape, a.tobytes()))
        return hash(tuple(parts))


# --------------------------------------------------------------------------
# Maneuver
# --------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class Maneuver(Trajectory):
    r"""Rest-to-rest sinusoidal maneuver of Liu, Liu & Meng (2018), section 4.1.

    For joint ``i`` with amplitude :math:`A_i = a_i - \theta_{0,i}`:

    .. math::

        \theta_i &= \theta_{0,i} + \tfrac{A_i}{2}\,[1 - \cos(\omega_i t)], \\
        \dot\theta_i &= \tfrac{A_i}{2}\,\omega_i \sin(\omega_i t), \\
        \ddot\theta_i &= \tfrac{A_i}{2}\,\omega_i^2 \cos(\omega_i t)

    for :math:`0 \le \omega_i t \le \pi` (note
    :math:`\sin(\omega t - \pi/2) + 1 = 1 - \cos\omega t`); the reference is
    held at :math:`\theta_{0,i}` for :math:`t < 0` and at :math:`a_i` for
    :math:`\omega_i t > \pi`, with zero velocity and acceleration.  Position
    and velocity are continuous; the acceleration jumps by
    :math:`\pm A_i\omega_i^2/2` at :math:`t = 0` and :math:`t = \pi/\omega_i`
    (the closed interval uses the sinusoidal formula).

    Parameters
    ----------
    final : sequence of float, shape (n,)
        Final angles :math:`a_i` (rad), in [-1000, 1000].  A scalar means one joint.
    speed : float or sequence of float, shape (n,)
        Maneuver speeds :math:`\omega_i` (rad/s), in [1e-6, 1e4].  A scalar
        is broadcast to all joints.
    initial : sequence of float, shape (n,), optional
        Initial angles (rad, in [-1000, 1000]); defaults to zeros as in the paper.
        A scalar is broadcast.

    Examples
    --------
    >>> import math
    >>> m = Maneuver(final=(math.pi / 3, math.pi / 4), speed=(2.0, 2.0))
    >>> m.end_time
    array([1.57079633, 1.57079633])
    """

    kind: ClassVar[str] = "maneuver"

    final: FloatArray
    speed: FloatArray
    initial: FloatArray | None = None

    def __post_init__(self) -> None:
        cls = type(self).__name__
        final, initial = _endpoints(cls, self.final, self.initial)
        speed = _per_joint(cls, "speed", self.speed, final.size, lower=SPEED_RANGE[0], upper=SPEED_RANGE[1],
                           unit="rad/s")
        object.__setattr__(self, "final", final)
        object.__setattr__(self, "speed", speed)
        object.__setattr__(self, "initial", initial)

    @property
    def end_time(self) -> FloatArray:
        """``pi / speed``, shape ``(n,)``, s."""
        return np.pi / self.speed

    def evaluate(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Analytic position, velocity and acceleration; see the class docstring.

        Parameters
        ----------
        t : array_like, shape (T,) or scalar
            Times (s).

        Returns
        -------
        pos, vel, acc : ndarray, shape (T, n)
        """
        tt = _as_time(t)
        shape = (tt.shape[0], self.speed.shape[0])
        pos, vel, acc = np.empty(shape), np.empty(shape), np.empty(shape)
        self._fill(tt, pos, vel, acc)
        return pos, vel, acc

    def reference_array(self, t: ArrayLike) -> FloatArray:
        """:meth:`Trajectory.reference_array`, written in place: ``(T, n, 3)``."""
        tt = _as_time(t)
        out = np.empty((tt.shape[0], self.speed.shape[0], 3))
        self._fill(tt, out[..., 0], out[..., 1], out[..., 2])
        return out

    def _fill(self, tt: FloatArray, pos: FloatArray, vel: FloatArray, acc: FloatArray) -> None:
        """Write the maneuver at the times ``tt`` (validated, 1-D) into ``pos, vel, acc`` ``(T, n)`` (views allowed).

        The sines and cosines are evaluated on the active samples (``0 <= omega t <= pi``) only -- a short
        maneuver in a long run is mostly held -- and once for all joints of the same speed (the paper's
        maneuvers move both joints at one omega), with the same expressions, element by element, as the formulas
        of the class docstring evaluated on every sample (tests/test_trajectories.py checks it bit for bit;
        ``w * w`` is what NumPy computes for ``w**2`` of an array).
        """
        amplitude = self.amplitude
        speeds, group = np.unique(self.speed, return_inverse=True)
        for g, w in enumerate(speeds):
            phase = w * tt
            after = phase > np.pi
            idx = np.flatnonzero((phase >= 0.0) & (phase <= np.pi))
            ph = phase[idx]
            cos = np.cos(ph)  # once for the position and the acceleration, and for every joint of this speed
            sin = np.sin(ph)
            for j in np.flatnonzero(group == g):
                half = 0.5 * amplitude[j]
                pos[:, j] = np.where(after, self.final[j], self.initial[j])
                vel[:, j] = 0.0
                acc[:, j] = 0.0
                pos[idx, j] = self.initial[j] + half * (1.0 - cos)
                vel[idx, j] = half * w * sin
                acc[idx, j] = half * (w * w) * cos

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible description of this maneuver."""
        return {
            "type": self.kind,
            "final": self.final.tolist(),
            "speed": self.speed.tolist(),
            "initial": self.initial.tolist(),
        }


# --------------------------------------------------------------------------
# Step
# --------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class Step(Trajectory):
    r"""Step reference from ``initial`` to ``final`` at ``time``.

    .. math::

        \theta_i(t) = \begin{cases} \theta_{0,i}, & t < t_{s,i} \\
        a_i, & t \ge t_{s,i}\end{cases},\qquad
        \dot\theta_i = \ddot\theta_i = 0 .

    Parameters
    ----------
    final : sequence of float, shape (n,)
        Final angles (rad, in [-1000, 1000]).  A scalar means one joint.
    time : float or sequence of float, shape (n,), default 0.0
        Step times :math:`t_{s,i}` (s), in [0, 1e9]; a scalar is
        broadcast.
    initial : sequence of float, shape (n,), optional
        Initial angles (rad, in [-1000, 1000]), default zeros.  A scalar is broadcast.

    Notes
    -----
    The derivatives of a step are Dirac impulses; they are reported as zero
    (the impulse is not representable on a sampled grid).
    """

    kind: ClassVar[str] = "step"

    final: FloatArray
    time: FloatArray | float = 0.0
    initial: FloatArray | None = None

    def __post_init__(self) -> None:
        cls = type(self).__name__
        final, initial = _endpoints(cls, self.final, self.initial)
        time = _per_joint(cls, "time", self.time, final.size, lower=0.0, upper=TIME_LIMIT, unit="s")
        object.__setattr__(self, "final", final)
        object.__setattr__(self, "time", time)
        object.__setattr__(self, "initial", initial)

    @property
    def end_time(self) -> FloatArray:
        """Step times, shape ``(n,)``, s."""
        return np.array(self.time, dtype=np.float64)

    def evaluate(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Piecewise-constant position; zero velocity and acceleration.

        Parameters
        ----------
        t : array_like, shape (T,) or scalar
            Times (s).

        Returns
        -------
        pos, vel, acc : ndarray, shape (T, n)
        """
        tt = _as_time(t)[:, None]
        pos = np.where(tt >= np.asarray(self.time)[None, :], self.final, self.initial)
        zeros = np.zeros_like(pos, dtype=np.float64)
        return np.asarray(pos, dtype=np.float64), zeros, zeros.copy()

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible description of this step."""
        return {
            "type": self.kind,
            "final": self.final.tolist(),
            "time": np.asarray(self.time).tolist(),
            "initial": self.initial.tolist(),
        }


# --------------------------------------------------------------------------
# Sampled
# --------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class Sampled(Trajectory):
    r"""Reference given by samples, interpolated with a cubic spline.

    Position, velocity and acceleration inside ``[t[0], t[-1]]`` are those of
    a :class:`scipy.interpolate.CubicSpline` (``bc_type="not-a-knot"``, which
    reproduces cubic polynomials exactly; with 2 or 3 samples the spline is
    the interpolating line or parabola).  Outside that range the reference is
    held at the first/last sample with zero velocity and acceleration.

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times (s), in [-1e9, 1e9] and strictly increasing, ``T >= 2``.
    theta : array_like, shape (T, n) or (T,)
        Sampled angles (rad), in [-1000, 1000].  A 1-D array means one joint.

    Notes
    -----
    ``initial`` and ``final`` are the first and last samples.  ``end_time``
    of joint ``i`` is the time of the first sample from which all later
    samples of that joint equal its final value exactly (``t[-1]`` if the
    last two samples differ).  Because a cubic spline is globally coupled,
    the interpolant may ripple slightly between equal trailing samples; use
    a long constant tail or a dense grid if that matters.
    """

    kind: ClassVar[str] = "sampled"

    t: FloatArray
    theta: FloatArray

    def __post_init__(self) -> None:
        from scipy.interpolate import CubicSpline

        cls = type(self).__name__
        t = _float_array(cls, "t", self.t)
        if t.ndim != 1 or t.size < 2:
            raise ValueError(
                f"{cls}.t must be a 1-D array with at least 2 samples; "
                f"got shape {t.shape}"
            )
        if not np.all(np.isfinite(t) & (np.abs(t) <= TIME_LIMIT)):
            raise ValueError(f"{cls}.t must contain only finite times in [-1e9, 1e9] s; got {_fmt(self.t)}")
        dt = np.diff(t)
        if np.any(dt <= 0.0):
            k = int(np.flatnonzero(dt <= 0.0)[0])
            raise ValueError(
                f"{cls}.t must be strictly increasing (t[k+1] - t[k] in (0, inf)); "
                f"got t[{k}]={t[k]!r}, t[{k + 1}]={t[k + 1]!r}"
            )
        theta = _float_array(cls, "theta", self.theta)
        if theta.ndim == 1:
            theta = theta[:, None]
        if theta.ndim != 2 or theta.shape[0] != t.size or theta.shape[1] < 1:
            raise ValueError(
                f"{cls}.theta must have shape (T, n) with T = len(t) = {t.size} and n >= 1; "
                f"got shape {np.shape(self.theta)}"
            )
        if not np.all(np.isfinite(theta) & (np.abs(theta) <= ANGLE_LIMIT)):
            raise ValueError(
                f"{cls}.theta must contain only finite angles in [-1000, 1000] rad; "
                "got entries outside"
            )
        t = np.ascontiguousarray(t)
        theta = np.ascontiguousarray(theta)
        t.flags.writeable = False
        theta.flags.writeable = False
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "theta", theta)
        spline = CubicSpline(t, theta, axis=0, bc_type="not-a-knot", extrapolate=False)
        object.__setattr__(self, "_spline", spline)
        object.__setattr__(self, "_dspline", spline.derivative(1))
        object.__setattr__(self, "_ddspline", spline.derivative(2))

    @property
    def initial(self) -> FloatArray:  # type: ignore[override]
        """First sample, shape ``(n,)``, rad."""
        return np.array(self.theta[0], dtype=np.float64)

    @property
    def final(self) -> FloatArray:  # type: ignore[override]
        """Last sample, shape ``(n,)``, rad."""
        return np.array(self.theta[-1], dtype=np.float64)

    @property
    def end_time(self) -> FloatArray:
        """First time from which all samples equal the final value, ``(n,)``, s."""
        differs = self.theta != self.theta[-1][None, :]
        out = np.empty(self.n_joints)
        for j in range(self.n_joints):
            idx = np.flatnonzero(differs[:, j])
            out[j] = self.t[0] if idx.size == 0 else self.t[idx[-1] + 1]
        return out

    def evaluate(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Spline position, velocity and acceleration; held constant outside the samples.

        Parameters
        ----------
        t : array_like, shape (T,) or scalar
            Times (s).

        Returns
        -------
        pos, vel, acc : ndarray, shape (T, n)
        """
        tt = _as_time(t)
        n = self.n_joints
        pos = np.empty((tt.size, n))
        vel = np.zeros((tt.size, n))
        acc = np.zeros((tt.size, n))
        before = tt < self.t[0]
        after = tt > self.t[-1]
        inside = ~(before | after)
        pos[before] = self.theta[0]
        pos[after] = self.theta[-1]
        if np.any(inside):
            ti = tt[inside]
            pos[inside] = self._spline(ti)  # type: ignore[attr-defined]
            vel[inside] = self._dspline(ti)  # type: ignore[attr-defined]
            acc[inside] = self._ddspline(ti)  # type: ignore[attr-defined]
        return pos, vel, acc

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible description (includes all samples)."""
        return {"type": self.kind, "t": self.t.tolist(), "theta": self.theta.tolist()}


_KINDS: dict[str, type[Trajectory]] = {
    Maneuver.kind: Maneuver,
    Step.kind: Step,
    Sampled.kind: Sampled,
}


def trajectory_from_dict(data: dict[str, Any]) -> Trajectory:
    """Rebuild a trajectory from :meth:`Trajectory.to_dict` output.

    Parameters
    ----------
    data : dict
        Mapping with a ``"type"`` key (``"maneuver"``, ``"step"`` or
        ``"sampled"``) and the constructor fields.

    Returns
    -------
    Trajectory

    Raises
    ------
    ValueError
        If ``type`` is unknown or the fields are invalid.
    """
    if not isinstance(data, dict) or "type" not in data:
        raise ValueError(f"data must be a dict with a 'type' key; got {_fmt(data)}")
    kind = data["type"]
    if kind not in _KINDS:
        raise ValueError(
            f"data['type'] must be one of {sorted(_KINDS)}; got {kind!r}"
        )
    kwargs = {k: v for k, v in data.items() if k != "type"}
    try:
        return _KINDS[kind](**kwargs)
    except TypeError as exc:
        raise ValueError(f"invalid fields for trajectory type {kind!r}: {exc}") from exc
