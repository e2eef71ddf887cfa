"""[control] Feedback laws of the slow-subsystem ADRC (PD and nonlinear PD).

Implements, for one joint ``i`` of the slow subsystem (Liu, Liu & Meng 2018,
section 3.1):

* the ESO-compensated virtual control, Eq. (12) ``u_i = -xhat_i3 + ubar_i``;
* the PD-with-feedforward law, Eq. (13)
  ``ubar_i = ddtheta_di + kp e_pi + kd e_di`` with
  ``e_pi = theta_di - xhat_i1`` and ``e_di = dtheta_di - xhat_i2``;
* the nonlinear PD (NPD) law in which ``e_pi`` and ``e_di`` are replaced by
  ``f_fal(e, alpha, delta)``;
* gain design from the error dynamics, Eq. (14)
  ``e'' + kd e' + kp e = 0``.

The per-sample compiled version used by the closed-loop simulator is
:func:`flexarm.control._kernels.virtual_control_k`.
"""

from __future__ import annotations

import math
import numbers
from types import MappingProxyType

import numpy as np

from . import _kernels

__all__ = [
    "fal",
    "pd_gains_from_poles",
    "virtual_control_pd",
    "virtual_control_npd",
    "PAPER_NPD_PARAMETERS",
]

#: NPD parameters of the paper's simulations (section 4.1), keyed by joint.
PAPER_NPD_PARAMETERS = MappingProxyType({
    1: MappingProxyType(dict(alpha_p=0.3, delta_p=0.2, alpha_d=0.5,
                             delta_d=0.7)),
    2: MappingProxyType(dict(alpha_p=0.2, delta_p=0.2, alpha_d=0.4,
                             delta_d=0.9)),
})


# --------------------------------------------------------------------------
# validation helpers (shared by the other control modules)
# --------------------------------------------------------------------------


def _finite(name: str, value, what: str = "a finite real number") -> float:
    """Return ``value`` as float or raise ValueError naming ``name``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(
            value, numbers.Real):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return out


def _positive(name: str, value) -> float:
    """Finite and strictly positive."""
    what = "a finite real number > 0"
    out = _finite(name, value, what)
    if not out > 0.0:
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return out


def _closed_range(name: str, value, lo: float, hi: float) -> float:
    what = f"a finite real number in [{lo:g}, {hi:g}]"
    out = _finite(name, value, what)
    if not lo <= out <= hi:
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return out


def _float_array(name: str, value) -> np.ndarray:
    """Finite float64 array (any shape) or ValueError naming ``name``."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be a finite real number or array of them, "
            f"got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must contain only finite values")
    return arr


def _as_output(arr: np.ndarray):
    """0-d arrays become Python floats, everything else stays an array."""
    return float(arr) if arr.ndim == 0 else arr


# --------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------


def fal(x, alpha, delta):
    r"""Han's nonlinear gain function :math:`f_{fal}` (section 3.1).

    .. math::

        f_{fal}(x, \alpha, \delta) =
        \begin{cases}
            |x|^\alpha \,\mathrm{sign}(x), & |x| > \delta \\
            x / \delta^{1-\alpha},          & |x| \le \delta
        \end{cases}

    The function is odd and continuous (both branches equal
    :math:`\pm\delta^\alpha` at :math:`|x| = \delta`); for ``alpha = 1`` it
    is the identity.  Used in the NPD law that replaces Eq. (13).

    Parameters
    ----------
    x : float or array_like
        Argument (e.g. a tracking error); vectorised element-wise.
    alpha : float
        Exponent, ``0 <= alpha <= 1`` (the paper uses ``0 < alpha < 1``;
        ``alpha = 1`` gives the linear law).
    delta : float
        Half-width of the linear zone, ``delta > 0``.

    Returns
    -------
    float or numpy.ndarray
        ``f_fal`` with the shape of ``x`` (a Python float for scalar ``x``).

    Raises
    ------
    ValueError
        If ``alpha`` or ``delta`` is out of range or ``x`` is not finite.
    """
    alpha = _closed_range("alpha", alpha, 0.0, 1.0)
    delta = _positive("delta", delta)
    xa = _float_array("x", x)
    if xa.ndim == 0:
        return float(_kernels.fal_k(float(xa), alpha, delta))
    flat = np.ascontiguousarray(xa).ravel()
    out = np.empty_like(flat)
    _kernels.fal_array_k(flat, alpha, delta, out)
    return out.reshape(xa.shape)


def pd_gains_from_poles(p1, p2=None) -> tuple[float, float]:
    r"""PD gains placing the poles of the error dynamics, Eq. (14).

    Matching :math:`s^2 + k_d s + k_p = (s + p_1)(s + p_2)` gives

    .. math:: k_p = p_1 p_2, \qquad k_d = p_1 + p_2 .

    The paper places both poles at ``-2.5`` (``p1 = 2.5``), giving
    ``kp = 6.25`` and ``kd = 5`` (section 4.1).

    Parameters
    ----------
    p1 : float
        Magnitude of the first real pole, which is placed at ``-p1``
        (``p1 > 0``).
    p2 : float, optional
        Magnitude of the second real pole (at ``-p2``); defaults to ``p1``.

    Returns
    -------
    kp, kd : float
        Proportional and derivative gains.

    Raises
    ------
    ValueError
        If a pole magnitude is not finite and strictly positive.
    """
    p1 = _positive("p1", p1)
    p2 = p1 if p2 is None else _positive("p2", p2)
    return p1 * p2, p1 + p2


def _split_xhat(xhat):
    xh = _float_array("xhat", xhat)
    if xh.ndim == 0 or xh.shape[-1] < 3:
        raise ValueError(
            "xhat must have at least 3 entries along its last axis "
            f"(xhat_1, xhat_2, xhat_3), got shape {xh.shape}")
    return xh[..., 0], xh[..., 1], xh[..., 2]


def _gains(kp, kd):
    return _positive("kp", kp), _positive("kd", kd)


def virtual_control_pd(theta_d, dtheta_d, ddtheta_d, xhat, kp, kd):
    r"""ESO-compensated PD virtual control, Eqs. (12)-(13).

    .. math::

        u_i = (\hat{\ddot\theta}_{di} - \hat x_{i3})
              + k_{di} (\hat{\dot\theta}_{di} - \hat x_{i2})
              + k_{pi} (\hat\theta_{di} - \hat x_{i1})

    Parameters
    ----------
    theta_d, dtheta_d, ddtheta_d : float or array_like
        Reference position, rate and acceleration (TD estimates).
    xhat : array_like, shape (..., n >= 3)
        ESO estimates; ``xhat[..., 0:3]`` are position, rate and total
        disturbance.  Leading axes broadcast against the references.
    kp, kd : float
        Proportional and derivative gains (``> 0``, so that Eq. (14) is
        Hurwitz); see :func:`pd_gains_from_poles`.

    Returns
    -------
    float or numpy.ndarray
        Virtual control ``u_i`` (Eq. 10 relates it to the torque).

    Raises
    ------
    ValueError
        On non-finite inputs, a too short ``xhat`` or non-positive gains.
    """
    kp, kd = _gains(kp, kd)
    x1, x2, x3 = _split_xhat(xhat)
    th = _float_array("theta_d", theta_d)
    dth = _float_array("dtheta_d", dtheta_d)
    ddth = _float_array("ddtheta_d", ddtheta_d)
    u = (ddth - x3) + kd * (dth - x2) + kp * (th - x1)
    return _as_output(np.asarray(u))


def virtual_control_npd(theta_d, dtheta_d, ddtheta_d, xhat, kp, kd,
                        alpha_p, delta_p, alpha_d, delta_d):
    r"""ESO-compensated nonlinear-PD (NPD) virtual control (section 3.1).

    .. math::

        u_i = \hat{\ddot\theta}_{di} - \hat x_{i3}
              + k_{pi} f_{fal}(e_{pi}, \alpha_{pi}, \delta_{pi})
              + k_{di} f_{fal}(e_{di}, \alpha_{di}, \delta_{di}),

    with :math:`e_{pi} = \hat\theta_{di} - \hat x_{i1}` and
    :math:`e_{di} = \hat{\dot\theta}_{di} - \hat x_{i2}` (Eq. 13 with the
    errors passed through :func:`fal`, combined with Eq. 12).  With
    ``alpha_p = alpha_d = 1`` it reduces to :func:`virtual_control_pd`.
    Paper values: :data:`PAPER_NPD_PARAMETERS`.

    Parameters
    ----------
    theta_d, dtheta_d, ddtheta_d : float or array_like
        Reference position, rate and acceleration (TD estimates).
    xhat : array_like, shape (..., n >= 3)
        ESO estimates (position, rate, total disturbance, ...).
    kp, kd : float
        Gains (``> 0``).
    alpha_p, delta_p, alpha_d, delta_d : float
        ``fal`` parameters of the position and rate errors
        (``0 <= alpha <= 1``, ``delta > 0``).

    Returns
    -------
    float or numpy.ndarray
        Virtual control ``u_i``.

    Raises
    ------
    ValueError
        On non-finite inputs or out-of-range parameters.
    """
    kp, kd = _gains(kp, kd)
    alpha_p = _closed_range("alpha_p", alpha_p, 0.0, 1.0)
    alpha_d = _closed_range("alpha_d", alpha_d, 0.0, 1.0)
    delta_p = _positive("delta_p", delta_p)
    delta_d = _positive("delta_d", delta_d)
    x1, x2, x3 = _split_xhat(xhat)
    th = _float_array("theta_d", theta_d)
    dth = _float_array("dtheta_d", dtheta_d)
    ddth = _float_array("ddtheta_d", ddtheta_d)
    ep = np.asarray(th - x1)
    ed = np.asarray(dth - x2)
    u = (ddth - x3) + kp * np.asarray(fal(ep, alpha_p, delta_p)) \
        + kd * np.asarray(fal(ed, alpha_d, delta_d))
    return _as_output(np.asarray(u))
