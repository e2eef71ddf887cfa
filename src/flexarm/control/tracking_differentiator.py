r"""[control] Discrete tracking differentiator (TD) of the slow-subsystem ADRC.

Liu, Liu & Meng (2018), section 3.1: the desired joint angle
``theta_d`` is pre-shaped and differentiated by Han's discrete TD

.. math::

    x_1(k+1) &= x_1(k) + h\, x_2(k) \\
    x_2(k+1) &= x_2(k) + h\, f_{fh}(x_1(k) - u(k),\, x_2(k),\, r,\, h_0)

where ``h`` is the sampling step, ``r`` the speed factor and ``h0`` the
filter factor.  In its linear zone (``|y| <= d0`` and ``|a| <= d``) the
continuous limit of the TD is the critically damped filter
``1 / (h0 s + 1)^2``; outside it the TD is a bang-bang tracker with
acceleration bound ``r``.

Two TDs in series per joint give the reference position, rate and
acceleration (:class:`CascadedTD`).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from . import _kernels
from .feedback import _float_array, _positive

__all__ = ["fhan", "TrackingDifferentiator", "CascadedTD",
           "PAPER_TD_PARAMETERS"]

#: TD parameters of the paper (section 4.1), keyed by joint:
#: ``r1 = r1j, h10 = h1j0`` (stage 1) and ``r2 = r2j, h20 = h2j0`` (stage 2).
PAPER_TD_PARAMETERS = MappingProxyType({
    1: MappingProxyType(dict(r1=3000.0, h10=0.04, r2=1500.0, h20=0.03)),
    2: MappingProxyType(dict(r1=3000.0, h10=0.04, r2=2000.0, h20=0.04)),
})


def fhan(x1_minus_u, x2, r, h0):
    r"""The TD's nonlinear function :math:`f_{fh}`, exactly as printed.

    .. math::

        d &= r h_0, \quad d_0 = h_0 d, \quad y = (x_1 - u) + h_0 x_2,
        \quad a_0 = \sqrt{d^2 + 8 r |y|} \\
        a &= \begin{cases}
              x_2 + \tfrac12 (a_0 - d)\,\mathrm{sign}(y), & |y| > d_0 \\
              x_2 + y / h_0, & |y| \le d_0
             \end{cases} \\
        f_{fh} &= -\begin{cases}
              r\,\mathrm{sign}(a), & |a| > d \\
              r a / d, & |a| \le d
             \end{cases}

    (Liu, Liu & Meng 2018, section 3.1; ``sign(0) = 0``.)  The function is
    continuous: at ``|y| = d0`` one has ``a0 = 3d`` so both ``a`` branches
    equal ``x2 + d sign(y)``, and both ``f_fh`` branches equal
    ``-r sign(a)`` at ``|a| = d``.

    Parameters
    ----------
    x1_minus_u : float or array_like
        Tracking error ``x1 - u`` of the TD (state minus input).
    x2 : float or array_like
        Rate state of the TD; broadcasts against ``x1_minus_u``.
    r : float
        Speed factor (acceleration bound), ``r > 0``.
    h0 : float
        Filter factor, ``h0 > 0``.

    Returns
    -------
    float or numpy.ndarray
        ``f_fh`` (a Python float when both arguments are scalars).

    Raises
    ------
    ValueError
        If ``r`` or ``h0`` is not finite and positive, or an argument is
        not finite.
    """
    r = _positive("r", r)
    h0 = _positive("h0", h0)
    e = _float_array("x1_minus_u", x1_minus_u)
    v = _float_array("x2", x2)
    if e.ndim == 0 and v.ndim == 0:
        return float(_kernels.fhan_k(float(e), float(v), r, h0))
    e, v = np.broadcast_arrays(e, v)
    shape = e.shape
    e = np.ascontiguousarray(e).ravel()
    v = np.ascontiguousarray(v).ravel()
    out = np.empty(e.shape[0])
    _kernels.fhan_array_k(e, v, r, h0, out)
    return out.reshape(shape)


def _signal(name: str, signal) -> np.ndarray:
    s = _float_array(name, signal)
    if s.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {s.shape}")
    return np.ascontiguousarray(s)


@dataclass(frozen=True, kw_only=True)
class TrackingDifferentiator:
    r"""Han's discrete tracking differentiator (section 3.1).

    .. math::

        x_1(k+1) &= x_1(k) + h\, x_2(k) \\
        x_2(k+1) &= x_2(k) + h\, f_{fh}(x_1(k) - u(k), x_2(k), r, h_0)

    with ``h = dt``; both updates use the old state.  ``x1`` tracks the
    input ``u`` and ``x2`` estimates its derivative.  See :func:`fhan`.

    Parameters
    ----------
    r : float
        Speed factor, ``r > 0`` (paper: ``r = 3000`` for stage 1).
    h0 : float
        Filter factor, ``h0 > 0`` (paper: ``h0 = 0.04`` for stage 1).
    dt : float
        Step size ``h`` [s], ``dt > 0``.

    Raises
    ------
    ValueError
        If a parameter is not finite and strictly positive.
    """

    r: float
    h0: float
    dt: float

    def __post_init__(self):
        for name in ("r", "h0", "dt"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))

    def run(self, signal, x0=None):
        """Filter a sampled signal.

        Parameters
        ----------
        signal : array_like, shape (T,)
            Input samples ``u(0), ..., u(T-1)`` spaced by ``dt``.
        x0 : array_like, shape (2,), optional
            Initial state ``(x1(0), x2(0))``; defaults to
            ``(signal[0], 0)`` (at rest on the first sample).

        Returns
        -------
        y1, y2 : numpy.ndarray, shape (T,)
            Output index ``k`` is the state **after** processing input
            ``k``, i.e. ``y1[k] = x1(k+1)`` and ``y2[k] = x2(k+1)``.

        Raises
        ------
        ValueError
            If ``signal`` is not a finite 1-D array or ``x0`` is not a
            finite length-2 vector.
        """
        u = _signal("signal", signal)
        state = self._initial_state(u, x0)
        y1 = np.empty(u.shape[0])
        y2 = np.empty(u.shape[0])
        _kernels.td_run_k(u, state, self.r, self.h0, self.dt, y1, y2)
        return y1, y2

    @staticmethod
    def _initial_state(u, x0):
        if x0 is None:
            return np.array([u[0] if u.size else 0.0, 0.0])
        state = _float_array("x0", x0).astype(np.float64).ravel()
        if state.shape != (2,):
            raise ValueError(f"x0 must have 2 entries (x1, x2), got {x0!r}")
        return state.copy()


@dataclass(frozen=True, kw_only=True)
class CascadedTD:
    r"""Two discrete TDs in series for one joint (section 3.1).

    Stage 1 (``r1``, ``h10``) is driven by ``theta_d`` and gives
    :math:`\hat\theta_d = x_{1}^{(1)}` and :math:`\hat{\dot\theta}_d =
    x_{2}^{(1)}`; stage 2 (``r2``, ``h20``) is driven by stage 1's rate
    estimate and its rate state is the acceleration estimate
    :math:`\hat{\ddot\theta}_d = x_{2}^{(2)}`.  At sample ``k`` stage 2
    receives stage 1's rate *after* processing ``theta_d(k)``.

    Paper values (:data:`PAPER_TD_PARAMETERS`, use :meth:`from_paper`):
    joint 1 ``r1=3000, h10=0.04, r2=1500, h20=0.03``; joint 2
    ``r1=3000, h10=0.04, r2=2000, h20=0.04``.

    Parameters
    ----------
    r1, h10 : float
        Speed and filter factors of stage 1 (``> 0``).
    r2, h20 : float
        Speed and filter factors of stage 2 (``> 0``).
    dt : float
        Step size [s] (``> 0``).

    Raises
    ------
    ValueError
        If a parameter is not finite and strictly positive.
    """

    r1: float
    h10: float
    r2: float
    h20: float
    dt: float

    def __post_init__(self):
        for name in ("r1", "h10", "r2", "h20", "dt"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))

    @classmethod
    def from_paper(cls, joint: int, dt: float) -> "CascadedTD":
        """The paper's TD pair for ``joint`` (1 or 2) at step ``dt``."""
        if isinstance(joint, bool) or not any(
                joint is j or (isinstance(joint, int) and joint == j)
                for j in PAPER_TD_PARAMETERS):
            raise ValueError(f"joint must be 1 or 2, got {joint!r}")
        return cls(**PAPER_TD_PARAMETERS[joint], dt=dt)

    @property
    def stage1(self) -> TrackingDifferentiator:
        """Stage-1 TD (position and rate)."""
        return TrackingDifferentiator(r=self.r1, h0=self.h10, dt=self.dt)

    @property
    def stage2(self) -> TrackingDifferentiator:
        """Stage-2 TD (fed the stage-1 rate; its ``x2`` is the acceleration)."""
        return TrackingDifferentiator(r=self.r2, h0=self.h20, dt=self.dt)

    def run(self, signal):
        """Estimate position, rate and acceleration of a sampled reference.

        Parameters
        ----------
        signal : array_like, shape (T,)
            Samples of ``theta_d`` spaced by ``dt``.  Stage 1 starts at
            ``(signal[0], 0)``, stage 2 at ``(dtheta_hat[0], 0)``.

        Returns
        -------
        theta_hat, dtheta_hat, ddtheta_hat : numpy.ndarray, shape (T,)
            Index ``k`` is the state after processing input ``k``.
        """
        theta_hat, dtheta_hat = self.stage1.run(signal)
        _, ddtheta_hat = self.stage2.run(dtheta_hat)
        return theta_hat, dtheta_hat, ddtheta_hat

