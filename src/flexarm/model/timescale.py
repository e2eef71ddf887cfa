"""[model] Two-time-scale (singular perturbation) structure of the arm, section 2.2.

Reference: Liu, Liu & Meng (2018), Eqs. (2)-(8) and section 3.2; the approach
follows Siciliano & Book, "A singular perturbation approach to control of
lightweight flexible manipulators", Int. J. Robotics Research 7(4), 1988.

With ``N = M^-1`` partitioned into ``N_thetatheta``, ``N_thetaq``, ``N_qq``, the
perturbation parameter ``mu`` (Eq. 2), ``K~ = mu^2 K`` and ``z = q / mu^2``,
setting ``mu = 0`` gives the slow subsystem (Eq. 8) on the slow manifold
(Eq. 7), and the fast subsystem (section 2.2, end) in the fast time
``sigma = t / mu``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from .._validation import integer_at_least

__all__ = [
    "InverseMassBlocks",
    "inverse_mass_blocks",
    "PerturbationParameter",
    "perturbation_parameter",
    "SlowSubsystem",
    "slow_subsystem",
    "slow_manifold",
    "quasi_static_deflection",
    "quasi_static_deflection_gain",
    "FastSubsystem",
    "fast_subsystem",
    "boundary_layer_correction",
]


@dataclass(frozen=True)
class InverseMassBlocks:
    """Blocks of ``M`` and of ``N = M^-1`` at a configuration (section 2.1).

    ``M_thetatheta^-1 = N_thetatheta - N_thetaq N_qq^-1 N_thetaq^T`` holds.
    """

    M_tt: np.ndarray
    M_tq: np.ndarray
    M_qq: np.ndarray
    N_tt: np.ndarray
    N_tq: np.ndarray
    N_qq: np.ndarray


def inverse_mass_blocks(arm, theta, q=None) -> InverseMassBlocks:
    """Partition ``M(theta, q)`` and ``N = M^-1`` (default ``q = 0``, the ",0" quantities)."""
    import scipy.linalg

    x = arm.configuration(theta)
    if q is not None:
        x[arm.n_joints:] = np.asarray(q, dtype=float)
    M = arm.mass_matrix(x)
    n = arm.n_joints
    Ninv = scipy.linalg.cho_solve(scipy.linalg.cho_factor(M), np.eye(M.shape[0]))
    Ninv = 0.5 * (Ninv + Ninv.T)
    return InverseMassBlocks(M[:n, :n], M[:n, n:], M[n:, n:], Ninv[:n, :n], Ninv[:n, n:], Ninv[n:, n:])


@dataclass(frozen=True)
class PerturbationParameter:
    """Result of :func:`perturbation_parameter`.

    Attributes
    ----------
    mu : float
        Perturbation parameter (s), ``1 / omega_min`` (Eq. 2).
    omega_min : float
        Smallest free-joint natural frequency over the operating range (rad/s).
    theta : numpy.ndarray
        Joint angles where it occurs.
    grid_theta : numpy.ndarray
        ``(G, n)`` configurations evaluated on the grid.
    grid_omega : numpy.ndarray
        ``(G,)`` smallest free frequency at each grid configuration.
    """

    mu: float
    omega_min: float
    theta: np.ndarray
    grid_theta: np.ndarray
    grid_omega: np.ndarray


def _lowest_free_frequency(arm, theta) -> float:
    return float(arm.natural_frequencies(theta, joints="free")[0])


#: Largest grid of :func:`perturbation_parameter` (``resolution ** (n - 1)`` points, ~0.5 ms each: under a minute).
MAX_GRID_POINTS = 100_000


def perturbation_parameter(arm, ranges=None, resolution: int | None = None, refine: bool = True) -> PerturbationParameter:
    """Perturbation parameter ``mu`` of Eq. (2) over an operating range.

    ``mu^-1 = sqrt( min_theta lambda_min( N_qq,0(theta) K ) )``, with
    ``N_qq,0 = N_qq |_{q=0}``: the smallest free-joint natural frequency of
    the arm over the operating range.

    Parameters
    ----------
    arm : FlexibleArm
    ranges : sequence of (low, high), optional
        Operating range of every joint (rad); default ``[0, 2 pi]`` each (section 4.1).
    resolution : int, optional
        Grid points per joint (>= 2).  Default: 73 (5 degree steps) for up to
        three joints, fewer for larger arms so the grid stays under ~20,000 points;
        at most :data:`MAX_GRID_POINTS` grid points in all.
    refine : bool
        Refine the grid minimum with a bounded local search (L-BFGS-B); the
        result is then never above the grid minimum.

    Notes
    -----
    ``M`` does not depend on ``theta_1`` (rotating the whole arm leaves its
    kinetic energy unchanged, and gravity does not enter ``M``), so only
    ``theta_2 .. theta_n`` are gridded; ``theta_1`` is reported at the low end
    of its range.
    """
    import scipy.optimize

    n = arm.n_joints
    if ranges is None:
        ranges = [(0.0, 2.0 * np.pi)] * n
    ranges = [tuple(map(float, r)) for r in ranges]
    if len(ranges) != n:
        raise ValueError(f"ranges must have {n} entries (one (low, high) per joint), got {len(ranges)}")
    for i, (lo, hi) in enumerate(ranges):
        if not (np.isfinite(lo) and np.isfinite(hi) and hi >= lo):
            raise ValueError(f"ranges[{i}] = {(lo, hi)!r} is out of range: need finite low <= high")
    if resolution is None:
        resolution = 73 if n <= 3 else max(2, int(20000 ** (1.0 / (n - 1))))
    resolution = integer_at_least("resolution", resolution, 2)
    if resolution ** max(n - 1, 1) > MAX_GRID_POINTS:
        raise ValueError(f"resolution = {resolution} is out of range: it gives {resolution ** max(n - 1, 1):.3g} grid "
                         f"points on a {n}-joint arm, more than {MAX_GRID_POINTS:,} (about 0.5 ms each)")
    axes = [np.array([ranges[0][0]])] + [np.linspace(lo, hi, resolution) for lo, hi in ranges[1:]]
    grid = np.array(list(itertools.product(*axes)), dtype=float)
    omega = np.array([_lowest_free_frequency(arm, th) for th in grid])
    k = int(np.argmin(omega))
    theta_best, omega_best = grid[k].copy(), float(omega[k])
    if refine and n > 1:
        bounds = ranges[1:]
        res = scipy.optimize.minimize(
            lambda t: _lowest_free_frequency(arm, np.concatenate([theta_best[:1], t])),
            theta_best[1:], method="L-BFGS-B", bounds=bounds,
        )
        if res.fun < omega_best:
            omega_best = float(res.fun)
            theta_best = np.concatenate([theta_best[:1], res.x])
    return PerturbationParameter(mu=1.0 / omega_best, omega_min=omega_best, theta=theta_best, grid_theta=grid, grid_omega=omega)


@dataclass(frozen=True)
class SlowSubsystem:
    """Slow (rigid) subsystem at ``(theta_s, dtheta_s)``, Eq. (8).

    ``theta_s'' = -M_thetatheta,s^-1 H_theta,s + M_thetatheta,s^-1 tau_s``, with
    ``M_thetatheta,s = M_thetatheta(theta_s, 0)`` and
    ``H_theta,s = H_theta(theta_s, dtheta_s, 0, 0)``.
    """

    theta: np.ndarray
    dtheta: np.ndarray
    M_tt: np.ndarray
    H_theta: np.ndarray
    H_q: np.ndarray

    def total_disturbance(self) -> np.ndarray:
        """``f = -M_thetatheta,s^-1 H_theta,s`` (Eq. 9): what the ESO estimates."""
        return -np.linalg.solve(self.M_tt, self.H_theta)

    def accelerations(self, tau_s) -> np.ndarray:
        """``theta_s''`` of Eq. (8) for slow torque ``tau_s``."""
        return np.linalg.solve(self.M_tt, np.asarray(tau_s, dtype=float) - self.H_theta)


def slow_subsystem(arm, theta, dtheta) -> SlowSubsystem:
    """The slow subsystem, Eq. (8), at joint angles and rates ``theta``, ``dtheta``."""
    x = arm.configuration(theta)
    xd = arm.configuration(dtheta)
    M = arm.mass_matrix(x)
    H = arm.bias_forces(x, xd)
    n = arm.n_joints
    return SlowSubsystem(np.asarray(theta, float), np.asarray(dtheta, float), M[:n, :n], H[:n], H[n:])


def quasi_static_deflection(arm, theta, dtheta, tau_s) -> np.ndarray:
    """Deflection on the slow manifold in metres of modal coordinate, ``q_s = mu^2 z_s``.

    ``q_s = K^-1 [ N_qq,s^-1 N_thetaq,s^T (tau_s - H_theta,s) - H_q,s ]`` (Eq. 7
    multiplied by ``mu^2``); independent of ``mu``.  Evaluated in the equivalent form
    ``q_s = -K^-1 [M_qtheta M_thetatheta^-1 (tau_s - H_theta,s) + H_q,s]`` (block-inverse
    identity ``N_qq^-1 N_thetaq^T = -M_qtheta M_thetatheta^-1``) by the compiled kernel
    :func:`flexarm.model._kernels.quasi_static_deflection_k`: the same code as the
    simulator's boundary-layer correction (:class:`flexarm.controllers.LQRFastLaw`).
    """
    from . import _kernels as dk

    n = arm.n_joints
    theta = np.asarray(theta, dtype=float)
    tau_s = np.ascontiguousarray(np.asarray(tau_s, dtype=float))
    if theta.shape != (n,) or tau_s.shape != (n,) or np.shape(dtheta) != (n,):
        raise ValueError(f"theta, dtheta and tau_s must each have {n} entries (one per joint)")
    x = arm.configuration(theta)
    M = arm.mass_matrix(x)
    H = arm.bias_forces(x, arm.configuration(dtheta))
    return _quasi_static(M, H, tau_s, arm, dk)


def _quasi_static(M, H, tau_s, arm, dk):
    n, nq = arm.n_joints, arm.n_modes
    K_inv = np.linalg.inv(arm.stiffness_matrix()[n:, n:])
    qs = np.zeros(nq)
    ok = dk.quasi_static_deflection_k(np.ascontiguousarray(M), np.ascontiguousarray(H), tau_s, K_inv,
                                      np.zeros((n, n)), np.zeros(n), np.zeros(nq), qs)
    if not ok:
        raise ValueError("M_thetatheta,s is not positive definite at this configuration")
    return qs


def quasi_static_deflection_gain(arm, theta) -> np.ndarray:
    """``d q_s / d tau_s`` at rest at ``theta``: the linear map ``q_s = Q_s tau_s`` (nq, n) of Eq. (7).

    ``Q_s = -K^-1 M_qtheta M_thetatheta^-1`` (at rest ``H`` vanishes without gravity),
    computed column by column with the code of :func:`quasi_static_deflection`; the
    linearised closed loop uses it for the boundary-layer correction.
    """
    from . import _kernels as dk

    n = arm.n_joints
    x = arm.configuration(theta)
    M = arm.mass_matrix(x)
    H = np.zeros(arm.n_coordinates)
    return np.column_stack([_quasi_static(M, H, np.eye(n)[c].copy(), arm, dk) for c in range(n)])


def slow_manifold(arm, theta, dtheta, tau_s, mu: float) -> np.ndarray:
    """Slow manifold ``z_s`` of Eq. (7).

    ``z_s = K~^-1 [ N_qq,s^-1 N_thetaq,s^T (tau_s - H_theta,s) - H_q,s ]`` with
    ``K~ = mu^2 K``.  The paper prints ``H_thetaq,s^T`` in the first term; that
    is a typo for ``N_thetaq,s^T``: Eq. (6) reads ``0 = N_thetaq,s^T (tau_s -
    H_theta,s) - N_qq,s (K~ z_s + H_q,s)``, and solving it for ``z_s`` gives the
    expression above (there is no ``H_thetaq`` in the model).
    """
    return quasi_static_deflection(arm, theta, dtheta, tau_s) / mu**2


@dataclass(frozen=True)
class FastSubsystem:
    """Fast subsystem in the fast time ``sigma = t / mu`` (sections 2.2 and 3.2).

    ``d x_f / d sigma = A_f x_f + B_f tau_f`` with ``x_f = [z_f; dz_f/dsigma]``,
    ``A_f = [[0, I], [-N_qq K~, 0]]``, ``B_f = [0; N_thetaq^T]``, ``K~ = mu^2 K``.
    """

    A: np.ndarray
    B: np.ndarray
    mu: float
    theta: np.ndarray

    def state_space(self):
        """The subsystem as a :class:`control.StateSpace` (all states as outputs)."""
        import control

        nx = self.A.shape[0]
        return control.ss(self.A, self.B, np.eye(nx), np.zeros((nx, self.B.shape[1])))

    def controllability_matrix(self) -> np.ndarray:
        """``[B, AB, ..., A^(2m-1) B]`` (python-control ``ctrb``)."""
        import control

        return np.asarray(control.ctrb(self.A, self.B))

    def is_controllable(self, tol: float = 1e-9) -> bool:
        """Popov-Belevitch-Hautus test: ``rank [A - lambda I, B] = 2 m`` at every eigenvalue.

        Better conditioned than the rank of the controllability matrix for the
        widely spread frequencies of a flexible arm; ``tol`` is relative to the
        largest singular value.
        """
        nx = self.A.shape[0]
        for lam in np.linalg.eigvals(self.A):
            sv = np.linalg.svd(np.hstack([self.A - lam * np.eye(nx), self.B]), compute_uv=False)
            if sv[-1] <= tol * sv[0]:
                return False
        return True

    def natural_frequencies(self) -> np.ndarray:
        """Frequencies of ``A_f`` in the fast time (rad per unit sigma), ``mu`` times the free ones."""
        w = np.abs(np.linalg.eigvals(self.A).imag)
        return np.sort(w[w > 0])[::2] if len(w) else w


def fast_subsystem(arm, theta, mu: float) -> FastSubsystem:
    """``(A_f, B_f)`` of the fast subsystem at joint angles ``theta`` (section 3.2)."""
    blocks = inverse_mass_blocks(arm, theta)
    n = arm.n_joints
    nq = arm.n_modes
    Kt = mu**2 * arm.stiffness_matrix()[n:, n:]
    A = np.zeros((2 * nq, 2 * nq))
    A[:nq, nq:] = np.eye(nq)
    A[nq:, :nq] = -blocks.N_qq @ Kt
    B = np.zeros((2 * nq, n))
    B[nq:, :] = blocks.N_tq.T
    return FastSubsystem(A=A, B=B, mu=float(mu), theta=np.asarray(theta, float))


def boundary_layer_correction(K_f, z_s) -> np.ndarray:
    """The boundary-layer correction of Eq. (15): ``K_f [z_s; 0]`` (Remark 3.3)."""
    K_f = np.asarray(K_f, dtype=float)
    z_s = np.asarray(z_s, dtype=float)
    return K_f @ np.concatenate([z_s, np.zeros_like(z_s)])
