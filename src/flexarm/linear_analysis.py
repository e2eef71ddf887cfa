"""Linearisation of the composite closed loop about a resting configuration.

The plant (Eq. 1) is linearised about ``x = (theta0, q = 0)``, ``xd = 0``,
``tau = 0`` (an equilibrium of a horizontal arm), the regulator holds
``theta_d = theta0`` with the tracking differentiators bypassed (their
outputs are then ``theta0, 0, 0``), the deflection rate is the true one (the
TD on ``q`` is bypassed) and the NPD law is replaced by its slope at zero error,
``fal'(0) = delta^(alpha - 1)``.  Everything else is the loop of
:mod:`flexarm.controllers`:

* ADRC: linear ESO per joint, ``u = -xhat_3 + kp (theta0 - xhat_1) - kd xhat_2``,
  ``tau_s = M_thetatheta(theta0) u``;
* PD: ``tau_s = -K_P (theta - theta0) - K_D dtheta``;
* fast: ``tau_f = -K_f [(q - q_s)/mu^2; dq/mu]`` with the boundary-layer
  correction ``q_s = -K^-1 M_qtheta M_thetatheta^-1 tau_s``.

Two forms: the continuous-time loop (controller in continuous time, the
paper's analysis setting) and the sampled-data loop exactly as simulated
(zero-order hold at the control period, exact discretisation of the plant,
the ZOH "current" ESO).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .control import LinearESO, eso_gains

__all__ = ["ClosedLoopLinearization", "linearize_closed_loop", "plant_linearization"]


def plant_linearization(arm, theta0):
    """``(A, B)`` of the plant about rest at ``theta0``: ``d/dt [x; xd] = A [x; xd] + B tau``.

    ``A = [[0, I], [-M^-1 K, 0]]``, ``B = [0; M^-1 [I; 0]]`` (Coriolis and
    damping forces are quadratic or zero at rest; damping adds ``-M^-1 D``).
    """
    if any(g != 0.0 for g in arm.gravity):
        raise ValueError("gravity must be zero: the linearisation is about a resting configuration of a horizontal arm")
    N, n = arm.n_coordinates, arm.n_joints
    M = arm.mass_matrix(arm.configuration(theta0))
    Minv = np.linalg.inv(M)
    A = np.zeros((2 * N, 2 * N))
    A[:N, N:] = np.eye(N)
    A[N:, :N] = -Minv @ arm.stiffness_matrix()
    A[N:, N:] = -Minv @ arm.damping_matrix()
    B = np.zeros((2 * N, n))
    B[N:] = Minv[:, :n]
    return A, B, M


@dataclass(frozen=True)
class ClosedLoopLinearization:
    """Closed-loop matrix and its spectrum.

    Attributes
    ----------
    matrix : numpy.ndarray
        ``A_cl`` (continuous) or the one-period transition matrix (sampled).
    eigenvalues : numpy.ndarray
        Continuous-time eigenvalues (1/s); for the sampled loop ``log(z) / T``.
    sampled : bool
    period : float or None
    states : list of str
    """

    matrix: np.ndarray
    eigenvalues: np.ndarray
    sampled: bool
    period: float | None
    states: list

    @property
    def spectral_abscissa(self) -> float:
        """Largest real part of the (equivalent continuous) eigenvalues; < 0 means stable."""
        return float(np.max(self.eigenvalues.real))

    @property
    def is_stable(self) -> bool:
        return self.spectral_abscissa < 0.0

    def damping_ratios(self) -> np.ndarray:
        """``-Re(lambda) / |lambda|`` of every eigenvalue."""
        lam = self.eigenvalues
        mag = np.abs(lam)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(mag > 0, -lam.real / mag, 1.0)

    def table(self) -> list[dict]:
        """Eigenvalues with frequency (rad/s) and damping ratio, least stable first."""
        order = np.argsort(-self.eigenvalues.real)
        z = self.damping_ratios()
        return [{"real": float(self.eigenvalues[i].real), "imag": float(self.eigenvalues[i].imag),
                 "frequency": float(abs(self.eigenvalues[i])), "damping_ratio": float(z[i])} for i in order]


def _controller_maps(controller, plant, theta0):
    """Matrices of the linear control law: ``tau = Gp xp + Ge xe`` and ESO input ``u = Up xp + Ue xe``."""
    design = controller.design_arm
    n = design.n_joints
    Np = plant.n_coordinates
    nqd = design.n_modes
    from .simulation import measurement_matrix

    Cq = measurement_matrix(design, plant)
    Md = design.mass_matrix(design.configuration(theta0))
    Mtt, Mqt = Md[:n, :n], Md[n:, :n]
    Kd = design.stiffness_matrix()[n:, n:]
    ne = 2 + controller.eso_extended_states if controller.uses_adrc else 0
    nxp, nxe = 2 * Np, n * ne
    Up = np.zeros((n, nxp))
    Ue = np.zeros((n, nxe))
    if controller.uses_adrc:
        kp = np.array(controller.kp, float)
        kd = np.array(controller.kd, float)
        if controller.feedback == "npd":
            kp = kp * np.array(controller.delta_p) ** (np.array(controller.alpha_p) - 1.0)
            kd = kd * np.array(controller.delta_d) ** (np.array(controller.alpha_d) - 1.0)
        for i in range(n):
            o = i * ne
            Ue[i, o] = -kp[i]
            Ue[i, o + 1] = -kd[i]
            Ue[i, o + 2] = -1.0
        Gp_s = Mtt @ Up
        Ge_s = Mtt @ Ue
    else:
        Gp_s = np.zeros((n, nxp))
        Gp_s[:, :n] = -np.diag(controller.torque_kp)
        Gp_s[:, Np:Np + n] = -np.diag(controller.torque_kd)
        Ge_s = np.zeros((n, nxe))
    Gp, Ge = Gp_s.copy(), Ge_s.copy()
    if controller.fast:
        mu = controller.mu
        Kz = controller.K_f[:, :nqd] / mu**2
        Kv = controller.K_f[:, nqd:] / mu
        Sq = np.zeros((nqd, nxp))
        Sq[:, n:Np] = Cq
        Sv = np.zeros((nqd, nxp))
        Sv[:, Np + n:] = Cq
        if controller.boundary_layer_correction:
            Qs = -np.linalg.solve(Kd, Mqt @ np.linalg.inv(Mtt))  # q_s = Qs tau_s
            qs_p, qs_e = Qs @ Gp_s, Qs @ Ge_s
        else:
            qs_p, qs_e = np.zeros((nqd, nxp)), np.zeros((nqd, nxe))
        Gp = Gp - Kz @ (Sq - qs_p) - Kv @ Sv
        Ge = Ge + Kz @ qs_e
    return Gp, Ge, Up, Ue, ne


def linearize_closed_loop(controller, theta0, plant=None, sampled=False, dt=5e-4, control_every=1) -> ClosedLoopLinearization:
    """Linearise the composite closed loop of ``controller`` about rest at ``theta0``.

    Parameters
    ----------
    controller : CompositeController
    theta0 : sequence of float
        Configuration (rad).
    plant : FlexibleArm, optional
        Plant (default the controller's design model).
    sampled : bool
        ``False``: continuous-time controller.  ``True``: the sampled-data loop
        of :func:`flexarm.simulate` (ZOH at ``dt * control_every``).
    """
    plant = controller.design_arm if plant is None else plant
    n = plant.n_joints
    Np = plant.n_coordinates
    A, B, _ = plant_linearization(plant, theta0)
    Gp, Ge, Up, Ue, ne = _controller_maps(controller, plant, theta0)
    nxp, nxe = 2 * Np, n * ne
    labels = [f"{c}" for c in plant.coordinate_labels()] + [f"d{c}" for c in plant.coordinate_labels()]
    labels += [f"eso{i + 1}_{j + 1}" for i in range(n) for j in range(ne)]
    if not sampled:
        Acl = np.zeros((nxp + nxe, nxp + nxe))
        Acl[:nxp, :nxp] = A + B @ Gp
        Acl[:nxp, nxp:] = B @ Ge
        for i in range(n if ne else 0):
            o = nxp + i * ne
            Ae = np.diag(np.ones(ne - 1), 1)
            L = eso_gains(controller.eso_omega0[i], ne)
            Acl[o:o + ne, o:o + ne] += Ae - np.outer(L, np.eye(ne)[0])
            Acl[o:o + ne, i] += L
            Acl[o + 1, :nxp] += Up[i]
            Acl[o + 1, nxp:] += Ue[i]
        lam = np.linalg.eigvals(Acl)
        return ClosedLoopLinearization(Acl, lam, False, None, labels)
    T = dt * control_every
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((n, nxp + n))]]) * T)
    Ad, Bd = E[:nxp, :nxp], E[:nxp, nxp:]
    # state s_k = [xp_k; xe_k] with xe_k the ESO estimate after the correction with y_k
    Phi = np.zeros((nxp + nxe, nxp + nxe))
    Phi[:nxp, :nxp] = Ad + Bd @ Gp
    Phi[:nxp, nxp:] = Bd @ Ge
    Cth = np.zeros((n, nxp))
    Cth[:, :n] = np.eye(n)
    for i in range(n if ne else 0):
        o = i * ne
        obs = LinearESO(omega0=controller.eso_omega0[i], dt=T, extended_states=ne - 2)
        Pe, Ge_i, Lc = obs.discrete()
        IL = np.eye(ne) - np.outer(Lc, np.eye(ne)[0])
        rows = slice(nxp + o, nxp + o + ne)
        # xe_{k+1} = IL (Pe xe_k + Ge u_k) + Lc theta_i(k+1)
        Phi[rows, nxp + o:nxp + o + ne] += IL @ Pe
        Phi[rows, :nxp] += np.outer(IL @ Ge_i, Up[i]) + np.outer(Lc, Cth[i] @ Phi[:nxp, :nxp])
        Phi[rows, nxp:] += np.outer(IL @ Ge_i, Ue[i]) + np.outer(Lc, Cth[i] @ Phi[:nxp, nxp:])
    z = np.linalg.eigvals(Phi)
    with np.errstate(divide="ignore"):
        lam = np.log(z.astype(complex)) / T
    return ClosedLoopLinearization(Phi, lam, True, T, labels)
