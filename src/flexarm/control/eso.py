r"""[control] Linear extended state observer (ESO) of the slow-subsystem ADRC.

Liu, Liu & Meng (2018), section 3.1.  Joint ``i`` of the slow subsystem,
Eq. (11), is extended with ``m`` states (total disturbance ``f_i`` and its
first ``m - 1`` derivatives, with ``f_i^(m) = 0`` assumed), giving the
``n = 2 + m`` dimensional chain

.. math::

    \dot x = A x + B u, \qquad y = C x, \qquad
    A = \text{ones on the superdiagonal}, \; B = b_0 e_2, \; C = e_1^T .

The linear ESO is ``xhat' = A xhat + B u + L (y - C xhat)`` with
``L = (beta_1, ..., beta_n)`` chosen so that all observer poles are at
``-omega0``: ``s^n + beta_1 s^(n-1) + ... + beta_n = (s + omega0)^n``
(bandwidth parametrisation).  The paper uses ``b0 = 1`` (``u`` is the
virtual control of Eq. 10), ``m = 1`` and ``omega0 = 20 rad/s``.

Note: the paper prints ``xhat_1' = xhat_2 - beta_1 ehat`` with
``ehat = x_1 - xhat_1``; with that sign the observer would be unstable, so
(as in Han's original ESO) the correction is implemented with the sign that
makes ``A - L C`` Hurwitz, i.e. ``+ beta (y - xhat_1)``.
"""

from __future__ import annotations

import functools
import math
import numbers
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import _kernels
from .feedback import _finite, _float_array, _positive

__all__ = ["eso_gains", "LinearESO", "ZOHObserverMatrices",
           "EulerObserverParameters"]


def _integer(name: str, value, minimum: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(
            value, numbers.Integral):
        raise ValueError(
            f"{name} must be an integer >= {minimum}, got {value!r}")
    out = int(value)
    if out < minimum:
        raise ValueError(
            f"{name} must be an integer >= {minimum}, got {value!r}")
    return out


def _ackermann(A, b, poles) -> np.ndarray:
    """Ackermann's formula: ``k`` with ``eig(A - b k) = poles`` for a single-input pair.

    ``k = e_n^T W_c^-1 p(A)``, ``W_c = [b, A b, ..., A^(n-1) b]``, ``p`` the
    desired characteristic polynomial (evaluated by Horner's scheme).  Written
    out here (instead of python-control's ``acker``) so that building an
    observer does not import python-control.
    """
    n = A.shape[0]
    cols = [np.asarray(b, dtype=float).ravel()]
    for _ in range(n - 1):
        cols.append(A @ cols[-1])
    Wc = np.column_stack(cols)
    coeffs = np.real(np.poly(poles))
    pA = np.zeros_like(A)
    for c in coeffs:
        pA = pA @ A + c * np.eye(n)
    en = np.zeros(n)
    en[-1] = 1.0
    return np.linalg.solve(Wc.T, en) @ pA


def eso_gains(omega0, n_states) -> np.ndarray:
    r"""Bandwidth-parametrised ESO gains (section 3.1).

    Matching :math:`\lambda(s) = s^n + \beta_1 s^{n-1} + \dots + \beta_n`
    to :math:`G(s) = (s + \omega_0)^n` gives

    .. math:: \beta_k = \binom{n}{k} \omega_0^k, \qquad k = 1, \dots, n,

    e.g. ``(3 w0, 3 w0^2, w0^3)`` for ``n = 3`` (one extended state, as in
    the paper).

    Parameters
    ----------
    omega0 : float
        Observer bandwidth [rad/s], ``omega0 > 0``.
    n_states : int
        Observer order ``n = 2 + m_ext`` (``>= 1``).

    Returns
    -------
    numpy.ndarray, shape (n_states,)
        ``beta_1, ..., beta_n``.

    Raises
    ------
    ValueError
        If ``omega0`` is not finite and positive or ``n_states`` is not an
        integer ``>= 1``.
    """
    w0 = _positive("omega0", omega0)
    n = _integer("n_states", n_states, 1)
    return np.array([math.comb(n, k) * w0**k for k in range(1, n + 1)],
                    dtype=np.float64)


class ZOHObserverMatrices(NamedTuple):
    """Matrices of the ZOH current observer (arguments of
    :func:`~flexarm.control._kernels.eso_step_zoh_k` after ``u_prev``)."""

    Phi: np.ndarray
    Gamma: np.ndarray
    Lc: np.ndarray


class EulerObserverParameters(NamedTuple):
    """Parameters of the forward-Euler observer (arguments of
    :func:`~flexarm.control._kernels.eso_step_euler_k` after ``u_prev``)."""

    beta: np.ndarray
    b0: float
    h: float


_SCHEMES = ("zoh", "euler")


@dataclass(frozen=True, kw_only=True)
class LinearESO:
    r"""Linear extended state observer for one joint (section 3.1).

    Continuous observer (the paper's ESO equations, correction sign as in
    the module note):

    .. math::

        \dot{\hat x} = A \hat x + B u + L (y - C \hat x), \qquad
        L = \beta = \texttt{eso\_gains}(\omega_0, n),

    with ``xhat_1``, ``xhat_2`` the position/rate estimates and
    ``xhat_3, ..., xhat_n`` the total disturbance ``f_i`` (Eq. 9) and its
    derivatives.

    Discrete implementations (sample ``k`` at ``t_k = k dt``; ``u_{k-1}``
    is the input held on ``[t_{k-1}, t_k)``):

    ``"zoh"`` (default) -- exact zero-order-hold *current* observer.
        Predict ``xbar_k = Phi xhat_{k-1} + Gamma u_{k-1}`` with
        ``Phi = exp(A dt)`` and ``Gamma = int_0^dt exp(A s) ds B``, then
        correct with the measurement of the **same** sample,
        ``xhat_k = xbar_k + Lc (y_k - C xbar_k)``.  ``Lc`` is placed (Ackermann
        on the dual pair) so that all eigenvalues of the error matrix
        ``Phi - Lc C Phi`` are ``exp(-omega0 dt)``, the exact image of the
        continuous poles.  (The placement is posed in delta-operator form,
        ``Phi - Lc C Phi = I + dt (Ad - (Lc/dt) C Phi)``, in coordinates
        normalised by ``min(omega0, 1/dt)``, because the plain z-domain
        problem is ill-conditioned for ``omega0 dt << 1``; the resulting
        characteristic polynomial is checked.)  ``xhat_k`` may be used for
        ``u_k`` without delay.
    ``"euler"`` -- forward Euler of the continuous observer, using the
        **previous** measurement:
        ``xhat_k = xhat_{k-1} + dt (A xhat_{k-1} + B u_{k-1}
        + L (y_{k-1} - C xhat_{k-1}))``.  Error eigenvalues ``1 - omega0 dt``;
        requires ``omega0 dt < 2``.

    Parameters
    ----------
    omega0 : float
        Observer bandwidth [rad/s] (``> 0``; paper: 20).
    dt : float
        Sampling period [s] (``> 0``).
    extended_states : int, optional
        Number ``m >= 1`` of extended states (default 1, as in the paper).
    b0 : float, optional
        Input gain in ``x2' = x3 + b0 u`` (finite, non-zero; default 1, the
        paper's virtual-control form Eq. 9).
    discretization : {"zoh", "euler"}, optional
        Discrete scheme used by :meth:`discrete` and :meth:`run`.

    Raises
    ------
    ValueError
        On any invalid parameter (the message names the field).
    """

    omega0: float
    dt: float
    extended_states: int = 1
    b0: float = 1.0
    discretization: str = "zoh"

    def __post_init__(self):
        object.__setattr__(self, "omega0", _positive("omega0", self.omega0))
        object.__setattr__(self, "dt", _positive("dt", self.dt))
        object.__setattr__(self, "extended_states",
                           _integer("extended_states", self.extended_states, 1))
        b0 = _finite("b0", self.b0, "a finite, non-zero real number")
        if b0 == 0.0:
            raise ValueError(
                f"b0 must be a finite, non-zero real number, got {self.b0!r}")
        object.__setattr__(self, "b0", b0)
        if self.discretization not in _SCHEMES:
            raise ValueError(
                f"discretization must be one of {_SCHEMES}, "
                f"got {self.discretization!r}")
        if self.discretization == "euler" and not self.omega0 * self.dt < 2.0:
            raise ValueError(
                "omega0 * dt must be < 2 for the 'euler' discretization "
                f"(stability of 1 - omega0 dt), got omega0={self.omega0!r}, "
                f"dt={self.dt!r}")

    # ------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        """Observer order ``n = 2 + extended_states``."""
        return 2 + self.extended_states

    @property
    def step_kernel(self):
        """The compiled per-sample kernel for :attr:`discretization`.

        Call as ``kernel(xhat, y, u_prev, *eso.discrete(), work)`` where
        ``y`` is ``y_k`` for ``"zoh"`` and ``y_{k-1}`` for ``"euler"``.
        """
        if self.discretization == "zoh":
            return _kernels.eso_step_zoh_k
        return _kernels.eso_step_euler_k

    def continuous(self):
        """Continuous-time matrices of the extended plant and the gain.

        Returns
        -------
        A : numpy.ndarray, shape (n, n)
            Integrator chain (ones on the superdiagonal).
        B : numpy.ndarray, shape (n,)
            ``b0 e_2``.
        C : numpy.ndarray, shape (n,)
            ``e_1`` (row vector).
        L : numpy.ndarray, shape (n,)
            Observer gain ``beta`` from :func:`eso_gains`.
        """
        n = self.n_states
        A = np.eye(n, k=1)
        B = np.zeros(n)
        B[1] = self.b0
        C = np.zeros(n)
        C[0] = 1.0
        return A, B, C, eso_gains(self.omega0, n)

    def state_space(self) -> "control.StateSpace":  # noqa: F821
        """The continuous observer as a :class:`control.StateSpace`.

        ``xhat' = (A - L C) xhat + [L, B] [y, u]^T``, outputs ``xhat``
        (all ``n`` estimates); inputs are named ``["y", "u"]``.
        """
        A, B, C, L = self.continuous()
        n = self.n_states
        import control  # python-control is slow to import: only when asked

        return control.ss(
            A - np.outer(L, C), np.column_stack([L, B]), np.eye(n),
            np.zeros((n, 2)), inputs=["y", "u"],
            outputs=[f"xhat{i + 1}" for i in range(n)],
            states=[f"xhat{i + 1}" for i in range(n)])

    def discrete(self):
        """Matrices used by the per-sample kernel.

        Returns
        -------
        ZOHObserverMatrices or EulerObserverParameters
            ``(Phi, Gamma, Lc)`` for ``"zoh"``; ``(beta, b0, h)`` for
            ``"euler"``.  In both cases the tuple is exactly the argument
            list of :attr:`step_kernel` after ``u_prev``.

        Raises
        ------
        RuntimeError
            If the placed ZOH observer's (normalised, delta-form)
            characteristic polynomial does not match the one of
            ``(z - exp(-omega0 dt))^n`` (numerical failure).
        """
        if self.discretization == "euler":
            A, B, C, L = self.continuous()
            return EulerObserverParameters(L, self.b0, self.dt)
        # the matrix exponential and the pole placement cost ~1 ms per observer: computed once
        # per set of parameters (``_zoh_matrices``, keyed on the observer's values) and copied out
        return ZOHObserverMatrices(*(a.copy() for a in _zoh_matrices(self)))

    def _zoh_uncached(self):
        """``(Phi, Gamma, Lc)`` of the ZOH current observer, computed (see :meth:`discrete`)."""
        A, B, C, L = self.continuous()
        Phi, Gamma = self._zoh(A, B)
        return Phi, Gamma, self._current_gain(Phi)

    def discrete_error_matrix(self) -> np.ndarray:
        """Transition matrix of the estimation error ``x_k - xhat_k``.

        ``(I - Lc C) Phi`` for ``"zoh"`` and ``I + dt (A - L C)`` for
        ``"euler"`` (plant exactly of the extended-chain form).
        """
        A, B, C, L = self.continuous()
        n = self.n_states
        if self.discretization == "euler":
            return np.eye(n) + self.dt * (A - np.outer(L, C))
        Phi, _, Lc = self.discrete()
        return Phi - np.outer(Lc, C @ Phi)

    def _zoh(self, A, B):
        import scipy.linalg

        n = self.n_states
        M = np.zeros((n + 1, n + 1))
        M[:n, :n] = A
        M[:n, n] = B
        E = scipy.linalg.expm(M * self.dt)
        return np.ascontiguousarray(E[:n, :n]), np.ascontiguousarray(E[:n, n])

    def _current_gain(self, Phi):
        # Pole placement for the current observer, Ackermann's formula on the
        # dual pair.  Written naively in z (eigenvalues of Phi - Lc C Phi at
        # z0 = exp(-omega0 dt) ~ 1) the problem is hopelessly ill-conditioned
        # for omega0 dt << 1, so it is posed in delta-operator form and in
        # frequency-normalised coordinates xt_j = x_j / nu^j with
        # nu = min(omega0, 1/dt):
        #   Phi - Lc C Phi = I + dt (Ad - K c),  Ad = (Phi - I)/dt,
        #   c = C Phi,  K = Lc / dt,
        # and with T = diag(nu^-j), An = T Ad T^-1 / nu, cn = c T^-1,
        # Kn = T K / nu, the eigenvalues of An - Kn cn are placed at
        # mu = (z0 - 1) / (nu dt), which lies in [-1, 0) like all the data.
        n = self.n_states
        w0, dt = self.omega0, self.dt
        nu = min(w0, 1.0 / dt)
        z0 = math.exp(-w0 * dt)
        mu = math.expm1(-w0 * dt) / (nu * dt)
        tinv = nu ** np.arange(n, dtype=float)          # diag of T^-1
        Ad = (Phi - np.eye(n)) / dt
        An = Ad * tinv[None, :] / tinv[:, None] / nu
        cn = Phi[0, :] * tinv
        Kn = _ackermann(An.T, cn, np.full(n, mu))
        got = np.poly(An - np.outer(Kn, cn))
        want = np.poly(np.full(n, mu))
        if not np.allclose(got, want, rtol=0.0, atol=1e-8):
            raise RuntimeError(
                "ZOH ESO pole placement failed: normalised characteristic "
                f"polynomial {got} differs from (s - {mu})^{n} = {want} "
                f"(z0 = {z0})")
        return np.ascontiguousarray(dt * nu * tinv * Kn)

    # ------------------------------------------------------------------
    def run(self, y, u, x0=None) -> np.ndarray:
        """Run the discrete observer over sampled records.

        Parameters
        ----------
        y : array_like, shape (T,)
            Measured position samples ``y_k = y(k dt)``.
        u : array_like, shape (T,)
            Inputs; ``u[k]`` is held on ``[t_k, t_{k+1})`` (``u[T-1]`` is not
            used).
        x0 : array_like, shape (n,), optional
            Estimate at ``t_0``; defaults to ``(y[0], 0, ..., 0)``.

        Returns
        -------
        numpy.ndarray, shape (T, n)
            Row ``k`` is the estimate at ``t_k``: row 0 is ``x0``; for
            ``k >= 1`` row ``k`` is obtained from row ``k-1``, ``u[k-1]`` and
            ``y[k]`` (``"zoh"``) or ``y[k-1]`` (``"euler"``).

        Raises
        ------
        ValueError
            If ``y``/``u`` are not finite 1-D arrays of equal length or
            ``x0`` has the wrong size.
        """
        ya = _float_array("y", y)
        ua = _float_array("u", u)
        if ya.ndim != 1:
            raise ValueError(f"y must be one-dimensional, got shape {ya.shape}")
        if ua.shape != ya.shape:
            raise ValueError(
                f"u must have the same shape as y {ya.shape}, got {ua.shape}")
        if ya.size == 0:
            raise ValueError("y must contain at least one sample")
        n = self.n_states
        if x0 is None:
            xhat = np.zeros(n)
            xhat[0] = ya[0]
        else:
            xhat = _float_array("x0", x0).ravel().copy()
            if xhat.shape != (n,):
                raise ValueError(
                    f"x0 must have n_states={n} entries, got shape "
                    f"{np.shape(x0)}")
        ya = np.ascontiguousarray(ya)
        ua = np.ascontiguousarray(ua)
        out = np.empty((ya.shape[0], n))
        work = np.empty(n)
        params = self.discrete()
        if self.discretization == "zoh":
            _kernels.eso_run_zoh_k(ya, ua, xhat, *params, work, out)
        else:
            _kernels.eso_run_euler_k(ya, ua, xhat, params.beta,
                                     float(params.b0), float(params.h),
                                     work, out)
        return out


@functools.lru_cache(maxsize=256)
def _zoh_matrices(eso: LinearESO) -> tuple:
    """``(Phi, Gamma, Lc)`` of :meth:`LinearESO.discrete` (``"zoh"``), cached on the observer's values.

    A :class:`LinearESO` is a frozen dataclass: equal fields, equal key.  The cached arrays are
    read-only; :meth:`LinearESO.discrete` hands out copies.  Bounded (256 observers), so a sweep
    over many bandwidths does not grow it without limit; :func:`clear_cache` empties it.
    """
    out = eso._zoh_uncached()
    for a in out:
        a.flags.writeable = False
    return out


def clear_cache() -> None:
    """Empty the cache of the ZOH observer matrices (:func:`_zoh_matrices`)."""
    _zoh_matrices.cache_clear()
