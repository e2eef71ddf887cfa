"""[analysis] Linearisation of the composite closed loop about a resting configuration.

The plant (Eq. 1) is linearised about ``x = (theta0, q = 0)``, ``xd = 0``,
``tau = 0`` (an equilibrium of a horizontal arm), the regulator holds
``theta_d = theta0`` with the tracking differentiators bypassed (their
outputs are then ``theta0, 0, 0``) and the NPD law is replaced by its slope at
zero error, ``fal'(0) = delta^(alpha - 1)``.  The deflection rate is the one the
controller uses: with ``rate_source="true"`` the true rate; with the default
``"td"`` the TD on the measured ``q`` in its linear zone
(``|x1 - u + h0 x2| <= r h0^2``, 0.25 m for the defaults), where
``f_fh = -(x1 - u)/h0^2 - 2 x2/h0``: a critically damped filter of time constant
``h0`` (continuous loop), or the TD's own difference equation (sampled loop).
Everything else is the loop of :mod:`flexarm.controllers`:

* ADRC: linear ESO per joint, ``u = -xhat_3 + kp (theta0 - xhat_1) - kd xhat_2``,
  ``tau_s = M_thetatheta(theta0) u``;
* PD: ``tau_s = -K_P (theta - theta0) - K_D dtheta``;
* fast: ``tau_f = -K_f [(q - q_s)/mu^2; dq/mu]`` with the boundary-layer
  correction ``q_s = -K^-1 M_qtheta M_thetatheta^-1 tau_s``.

Two forms: the continuous-time loop (controller in continuous time, the
paper's analysis setting) and the sampled-data loop exactly as simulated
(zero-order hold at the control period, exact discretisation of the plant,
the ZOH "current" ESO).  The boundary-layer correction's map ``q_s = Q_s tau_s``
is the code of :func:`flexarm.model.timescale.quasi_static_deflection` (the
simulator's too).

Any other controller on the contract (:mod:`flexarm.control.contract`):
:func:`sampled_loop_numerically` linearises its sampled-data loop over one
control period from the parts' steps (central differences of the loop's own
sequence with the plant's exact ZOH discretisation); :func:`linearize_sampled`
and :func:`joint_loop_margins` (``method="numerical"``) use it.  On the
paper's schemes it gives the analytic sampled loop's spectrum and margins
(tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import angles, boolean, choice, describe, in_interval, integer_at_least, integer_in, physical, \
    positive, time_step
from ..control import LinearESO, eso_gains
from ..model.timescale import quasi_static_deflection_gain

__all__ = ["ClosedLoopLinearization", "linearize_closed_loop", "plant_linearization", "JointLoopMargins",
           "joint_loop_margins", "broken_loop", "loop_margins", "SampledLoopParts", "sampled_loop_numerically",
           "linearize_sampled"]


def plant_linearization(arm, theta0):
    """``(A, B)`` of the plant about rest at ``theta0``: ``d/dt [x; xd] = A [x; xd] + B tau``.

    ``A = [[0, I], [-M^-1 K, 0]]``, ``B = [0; M^-1 [I; 0]]`` (Coriolis and
    damping forces are quadratic or zero at rest; damping adds ``-M^-1 D``).
    """
    if any(g != 0.0 for g in arm.gravity):
        raise ValueError("gravity must be zero: the linearisation is about a resting configuration of a horizontal arm")
    return arm.rest_linearization(theta0)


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
    from ..simulation.loop import measurement_matrix

    Cq = measurement_matrix(design, plant)
    Md = design.mass_matrix(design.configuration(theta0))
    Mtt = Md[:n, :n]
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
            # q_s = Qs tau_s: Eq. (7) at rest, the code of timescale.quasi_static_deflection (and of the simulator)
            Qs = quasi_static_deflection_gain(design, theta0)
            qs_p, qs_e = Qs @ Gp_s, Qs @ Ge_s
        else:
            qs_p, qs_e = np.zeros((nqd, nxp)), np.zeros((nqd, nxe))
        Gp = Gp - Kz @ (Sq - qs_p) - Kv @ Sv
        Ge = Ge + Kz @ qs_e
        rate = (Kv, Sq, Sv)
    else:
        rate = None
    return Gp, Ge, Up, Ue, ne, rate


def _rate_td_parameters(controller, period):
    """``(h, h0)`` of the TD on the measured deflections (its step is the control period)."""
    h0 = controller.rate_td_h0 if controller.rate_td_h0 is not None else period
    return period, h0


def _closed_loop_parts(controller, theta0, plant, sampled, dt, control_every):
    """Closed-loop matrix split at the actuators: ``A_cl = F + B_tau G_tau``.

    Returns ``(A_cl, B_tau, G_tau, period, labels)`` where ``G_tau`` (``n x ns``)
    is the linear map from the closed-loop state to the joint torques and
    ``B_tau`` (``ns x n``) the way the torques enter the state (plant, and for
    the sampled loop also the ESO correction with the next sample); ``period``
    is ``None`` for the continuous loop.
    """
    import scipy.linalg

    plant = controller.design_arm if plant is None else plant
    n = plant.n_joints
    Np = plant.n_coordinates
    A, B, _ = plant_linearization(plant, theta0)
    Gp, Ge, Up, Ue, ne, rate = _controller_maps(controller, plant, theta0)
    nxp, nxe = 2 * Np, n * ne
    labels = [f"{c}" for c in plant.coordinate_labels()] + [f"d{c}" for c in plant.coordinate_labels()]
    labels += [f"eso{i + 1}_{j + 1}" for i in range(n) for j in range(ne)]
    # the TD on the measured deflections (rate_source="td"), in its linear zone
    # (|x1 - u + h0 x2| <= r h0^2): f_fh = -(x1 - u)/h0^2 - 2 x2/h0
    with_td = rate is not None and controller.rate_source == "td"
    nqd = controller.design_arm.n_modes
    nxt = 2 * nqd if with_td else 0
    if with_td:
        Kv, Sq, Sv = rate
        Gp = Gp + Kv @ Sv  # the rate fed back is the TD's, not the true one
        labels += [f"td_q{j + 1}" for j in range(nqd)] + [f"td_dq{j + 1}" for j in range(nqd)]
    ns = nxp + nxe + nxt
    G_tau = np.hstack([Gp, Ge] + ([np.zeros((n, nqd)), -Kv] if with_td else []))
    B_tau = np.zeros((ns, n))
    if not sampled:
        B_tau[:nxp] = B
        Acl = np.zeros((ns, ns))
        Acl[:nxp, :] = B @ G_tau
        Acl[:nxp, :nxp] += A
        if with_td:
            _, h0 = _rate_td_parameters(controller, dt * control_every)
            o = nxp + nxe
            Acl[o:o + nqd, o + nqd:] = np.eye(nqd)
            Acl[o + nqd:, o:o + nqd] = -np.eye(nqd) / h0**2
            Acl[o + nqd:, o + nqd:] = -2.0 * np.eye(nqd) / h0
            Acl[o + nqd:, :nxp] = Sq / h0**2
        for i in range(n if ne else 0):
            o = nxp + i * ne
            Ae = np.diag(np.ones(ne - 1), 1)
            L = eso_gains(controller.eso_omega0[i], ne)
            Acl[o:o + ne, o:o + ne] += Ae - np.outer(L, np.eye(ne)[0])
            Acl[o:o + ne, i] += L
            Acl[o + 1, :nxp] += Up[i]
            Acl[o + 1, nxp:nxp + nxe] += Ue[i]
        return Acl, B_tau, G_tau, None, labels
    T = dt * control_every
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((n, nxp + n))]]) * T)
    Ad, Bd = E[:nxp, :nxp], E[:nxp, nxp:]
    B_tau[:nxp] = Bd
    # state s_k = [xp_k; xe_k; xt_k] with xe_k (xt_k) the ESO estimate (TD state) after the update with y_k
    Phi = np.zeros((ns, ns))
    Phi[:nxp, :] = Bd @ G_tau
    Phi[:nxp, :nxp] += Ad
    if with_td:
        h, h0 = _rate_td_parameters(controller, T)
        o = nxp + nxe
        # x1' = x1 + h x2;  x2' = (1 - 2 h/h0) x2 - h/h0^2 (x1 - q_m(k+1)),  q_m(k+1) = Sq xp_{k+1}
        Phi[o:o + nqd, o:o + nqd] = np.eye(nqd)
        Phi[o:o + nqd, o + nqd:] = h * np.eye(nqd)
        Phi[o + nqd:, o:o + nqd] = -h / h0**2 * np.eye(nqd)
        Phi[o + nqd:, o + nqd:] = (1.0 - 2.0 * h / h0) * np.eye(nqd)
        Phi[o + nqd:, :] += h / h0**2 * Sq @ Phi[:nxp, :]
        B_tau[o + nqd:] = h / h0**2 * Sq @ Bd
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
        Phi[rows, nxp:nxp + nxe] += np.outer(IL @ Ge_i, Ue[i])
        Phi[rows, nxp:] += np.outer(Lc, Cth[i] @ Phi[:nxp, nxp:])
        B_tau[rows] = np.outer(Lc, Cth[i] @ Bd)  # the torque reaches the ESO through theta_i(k+1)
    return Phi, B_tau, G_tau, T, labels


#: Most frequency-grid points of the margins (:func:`joint_loop_margins`).
MAX_POINTS = 1_000_000


def _check_loop(controller, theta0, plant, sampled, dt, control_every, paper_only=False):
    """The checked inputs of the linearisations, before any work: ``(controller, theta0, plant, sampled, dt,
    control_every)``; a ``ValueError``/``TypeError`` names the first bad one."""
    from ..control.composite import PaperController
    from ..control.contract import Controller
    from ..model.arm import FlexibleArm

    cls, what = (PaperController, "one of the paper's schemes (flexarm.controllers.from_paper)") if paper_only else (
        Controller, "a flexarm.controllers.Controller")
    if not isinstance(controller, cls):
        hint = "; other controllers: linearize_sampled or method='numerical'" if isinstance(controller, Controller) else ""
        raise TypeError(f"controller must be {what}, got {describe(controller)} of type "
                        f"{type(controller).__name__}{hint}")
    if plant is not None and not isinstance(plant, FlexibleArm):
        raise TypeError(f"plant must be a flexarm.FlexibleArm or None (the design model), got {describe(plant)} of "
                        f"type {type(plant).__name__}")
    n = controller.design_arm.n_joints
    if plant is not None and plant.n_joints != n:
        raise ValueError(f"plant must have the controller's {n} joints, got {plant.n_joints}")
    theta0 = angles("theta0", theta0, n)
    sampled = boolean("sampled", sampled)
    control_every = integer_at_least("control_every", control_every, 1)
    dt = time_step("dt", dt, control_every)
    return controller, theta0, plant, sampled, dt, control_every


def _method(controller, method, sampled):
    from ..control.composite import PaperController

    choice("method", method, ("auto", "analytic", "numerical"))
    if method == "auto":
        method = "analytic" if isinstance(controller, PaperController) else "numerical"
    if method == "analytic" and not isinstance(controller, PaperController):
        raise ValueError(f"method='analytic' linearises the paper's schemes only (flexarm.controllers.from_paper); "
                         f"controller {describe(getattr(controller, 'name', controller))} needs method='numerical'")
    if method == "numerical" and not sampled:
        raise ValueError("method='numerical' linearises the sampled-data loop (the parts are discrete-time): "
                         "pass sampled=True")
    return method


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
    controller, theta0, plant, sampled, dt, control_every = _check_loop(controller, theta0, plant, sampled, dt,
                                                                        control_every, paper_only=True)
    _method(controller, "analytic", sampled)
    M, _, _, T, labels = _closed_loop_parts(controller, theta0, plant, sampled, dt, control_every)
    if not sampled:
        return ClosedLoopLinearization(M, np.linalg.eigvals(M), False, None, labels)
    z = np.linalg.eigvals(M)
    with np.errstate(divide="ignore"):
        lam = np.log(z.astype(complex)) / T
    return ClosedLoopLinearization(M, lam, True, T, labels)


# --------------------------------------------------------------------------------------------
# Loop-at-a-time stability margins
# --------------------------------------------------------------------------------------------

def broken_loop(matrix, B_tau, G_tau, joint, period=None):
    """Loop transfer of a closed loop broken at the actuator of one joint.

    The closed loop is ``x' = A_cl x`` (continuous, ``period=None``) or
    ``x_{k+1} = A_cl x_k`` (sampled) with ``A_cl = F + B_tau G_tau``: the joint
    torques are ``tau = G_tau x`` and enter the state through ``B_tau``.
    Cutting the torque of joint ``i`` (all other loops closed) and injecting
    ``v`` in its place gives

    .. math::

        x' = (A_{cl} - b_i g_i) x + b_i v, \\qquad \\tau_i = g_i x,

    with ``b_i`` column ``i`` of ``B_tau`` and ``g_i`` row ``i`` of ``G_tau``.
    The loop transfer, with the convention of :func:`control.stability_margins`
    (negative unity feedback closes the loop), is the return ratio

    .. math::

        L_i(s) = -g_i \\left(sI - A_{cl} + b_i g_i\\right)^{-1} b_i

    (``s -> z`` for the sampled loop), so that ``1 + L_i = 0`` is the
    characteristic equation of the intact loop and ``1 + k L_i = 0`` that of the
    loop with the gain of actuator ``i`` scaled by ``k``.

    Parameters
    ----------
    matrix : (ns, ns) array_like
        ``A_cl``: closed-loop state matrix or one-period transition matrix.
    B_tau : (ns, n) array_like
    G_tau : (n, ns) array_like
    joint : int
        Index ``i`` of the broken loop, ``0 <= joint < n``.
    period : float, optional
        Sample period (s) for the sampled loop; ``None`` for continuous time.

    Returns
    -------
    control.StateSpace
        SISO ``L_i`` (``dt = period`` for the sampled loop, ``dt = 0`` otherwise).
    """
    A = np.asarray(matrix, float)
    B = np.asarray(B_tau, float)
    G = np.asarray(G_tau, float)
    ns = A.shape[0]
    if A.shape != (ns, ns) or B.ndim != 2 or B.shape[0] != ns or G.shape != (B.shape[1], ns):
        raise ValueError(f"shapes must be matrix (ns, ns), B_tau (ns, n), G_tau (n, ns); got {A.shape}, {B.shape}, {G.shape}")
    n = B.shape[1]
    if isinstance(joint, bool) or not isinstance(joint, (int, np.integer)) or not 0 <= joint < n:
        raise ValueError(f"joint = {joint!r} is out of range: must be an integer in [0, {n - 1}]")
    if period is not None:
        period = positive("period", period)
    import control

    b, g = B[:, [joint]], G[[joint], :]
    return control.ss(A - b @ g, b, -g, np.zeros((1, 1)), period if period is not None else 0)


#: Frequencies per batch of :func:`_response` (bounds its ``(batch, ns, ns)`` complex work array: 14 MiB at 30 states)
_RESPONSE_BATCH = 1024


def _response(L, w):
    """``L(s) = C (s I - A)^-1 B + D`` of a SISO state-space ``L`` at ``s = j w`` (``z = exp(j w T)`` if sampled).

    The same exact evaluation as ``L(s)`` of python-control without Slycot (an LU solve of ``s I - A`` per
    frequency; equal to 4e-16 relative), with the solves batched in LAPACK instead of a Python loop per frequency:
    1.4 times as fast on the grids of the 18 sampled loops of ``benchmarks/bench_margins.py`` (2 times on the
    26-state ADRC-NPD loop alone, and at a single frequency, as the root solving calls it: 52 against 131 us).
    At an exact pole (a singular ``s I - A``) the value is ``inf``, which callers drop.
    """
    w = np.asarray(w, float)
    flat = w.ravel()
    s = np.exp(1j * flat * L.dt) if L.isdtime(strict=True) else 1j * flat
    A = np.asarray(L.A, float)
    b = np.asarray(L.B, float)[:, 0]
    c = np.asarray(L.C, float)[0]
    d = complex(np.asarray(L.D, float)[0, 0])
    n = A.shape[0]
    if n == 0:
        return np.full(w.shape, d, complex)
    out = np.empty(flat.size, complex)
    eye = np.eye(n)
    for lo in range(0, flat.size, _RESPONSE_BATCH):
        sk = s[lo:lo + _RESPONSE_BATCH]
        M = sk[:, None, None] * eye - A
        try:
            x = np.linalg.solve(M, np.broadcast_to(b[:, None], (sk.size, n, 1)))[..., 0]
            out[lo:lo + sk.size] = x @ c + d
        except np.linalg.LinAlgError:  # a frequency exactly at a pole: one at a time, inf there
            for j in range(sk.size):
                try:
                    out[lo + j] = np.linalg.solve(M[j], b) @ c + d
                except np.linalg.LinAlgError:
                    out[lo + j] = complex(np.inf, np.nan)
    return out.reshape(w.shape)


def _continuous_eigenvalues(A, period):
    lam = np.linalg.eigvals(A).astype(complex)
    if period is None:
        return lam
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log(lam) / period


def _frequency_grid(L, w_min, w_max, points):
    """Logarithmic grid refined around the lightly damped poles and zeros of ``L``."""
    import scipy.linalg

    T = L.dt if L.isdtime(strict=True) else None
    n = L.A.shape[0]
    pencil = np.block([[L.A, L.B], [L.C, L.D]])
    E = np.zeros_like(pencil)
    E[:n, :n] = np.eye(n)
    with np.errstate(all="ignore"):
        zeros = scipy.linalg.eigvals(pencil, E)
    zeros = zeros[np.isfinite(zeros)]
    roots = np.concatenate([_continuous_eigenvalues(L.A, T), _continuous_eigenvalues(np.diag(zeros), T)])
    grids = [np.geomspace(w_min, w_max, points)]
    for r in roots[np.isfinite(roots)]:
        wn = abs(r.imag)
        if w_min < wn < w_max and abs(r.real) < 0.2 * abs(r):
            half = max(abs(r.real), 1e-7 * wn)
            grids.append(wn + half * np.linspace(-12.0, 12.0, 48))  # even count: never exactly at wn
    w = np.unique(np.concatenate(grids))
    w = w[(w >= w_min) & (w <= w_max)]
    return w[np.concatenate([[True], np.diff(w) > 1e-12 * w[1:]])]


def _bracketed_root(f, a, b):
    """The root of ``f`` in the grid interval ``[a, b]`` (a sign change of ``f`` there) by Brent's method; the end
    nearer to zero if ``f`` evaluated alone lost the sign change (a grid value within rounding of zero)."""
    import scipy.optimize

    fa, fb = f(a), f(b)
    if not (np.isfinite(fa) and np.isfinite(fb) and fa * fb <= 0.0):
        return float(a if abs(fa) <= abs(fb) else b)
    return float(scipy.optimize.brentq(f, a, b, xtol=1e-14 * b, rtol=1e-13))


def _sign_changes(values):
    """Indices ``i`` with a sign change (or a zero) of ``values`` between grid points ``i`` and ``i + 1``."""
    return np.flatnonzero(np.diff(np.sign(values)))


_NEGLIGIBLE_LOOP_GAIN = 1e-12


def loop_margins(L, w_min, w_max=None, points=2000):
    """Gain, phase and vector margins of a SISO loop transfer, with their frequencies.

    The crossings are located on the *exact* state-space frequency response
    of ``L`` (``C (j w I - A)^-1 B + D``, or ``z = exp(j w T)``) at the points
    of a logarithmic grid over ``[w_min, w_max]``, refined around every lightly
    damped pole and zero, by the rules of the interpolating
    (:class:`control.FrequencyResponseData`) method of
    :func:`control.stability_margins`: a sign change of ``arg(-L)`` between two
    grid points where ``Re L <= 0`` (phase crossover), of ``|L| - 1`` (gain
    crossover), a local minimum of ``|1 + L|`` over the grid points (vector
    margin); each is then solved on the exact response, by Brent's method in
    its grid interval (:func:`scipy.optimize.brentq`) or by a bounded scalar
    minimisation between the neighbouring grid points.  python-control's
    method finds the same grid intervals (its spline interpolates the grid
    values) and then solves on the spline, which it evaluates frequency by
    frequency in Python: 70 % of this function's time when it was called here.
    Solved on the exact response directly, the crossover frequencies and
    margins are the ones its spline route gave after polishing (bitwise for
    the gain and phase margins and crossovers of 96 loops: the paper's three
    schemes, ``ct-lqr`` and ``adrc-bw`` on four arms, continuous and sampled;
    vector margins within 7e-12, their frequencies within 6e-7 relative); the
    spline route alone took 3.2 times as long as this whole function now
    (``benchmarks/bench_margins.py``).  (The polynomial method of
    python-control, through a transfer function, is ill-conditioned for the
    10-30-state sampled loops of the arm: it gave ``|L(j w_gc)| = 0.85`` at
    its "gain crossover" on a 14-state sampled loop.)  Definitions, as in python-control:

    * gain margin ``gm = 1 / |L(j w_pc)|`` at a phase crossover ``w_pc``
      (``L(j w_pc)`` real and negative); of several, the one closest to 1 in
      ``|log gm|``.  ``gm < 1`` is a *lower* margin (the loop goes unstable when
      the gain drops by that factor, e.g. with an integrator), ``inf`` if the
      phase never crosses -180 deg above ``w_min`` (flips through an undamped
      zero, where ``|L| < 1e-12``, are not crossings);
    * ``gm_lower`` / ``gm_upper``: the crossover gains nearest to 1 from below
      (0 if none) and from above (``inf`` if none); ``gm`` is one of them;
    * phase margin ``pm = 180 deg + arg L(j w_gc)`` in ``[-180, 180)`` deg at a
      gain crossover ``|L(j w_gc)| = 1``; of several, the smallest ``|pm|``
      (a negative value means that a phase *lead* of ``|pm|`` reaches -1);
    * vector (stability) margin ``sm = inf_w |1 + L(j w)| = 1 / ||S||_inf``
      at ``w_ms``; for a continuous loop the limit ``|1 + D|`` at infinite
      frequency counts (``w_ms = inf``), so that ``sm <= 1`` for a strictly
      proper ``L``.

    For the sampled loop the Nyquist frequency ``pi / T`` is included (``L``
    is real there), ``w_max`` defaults to it and must not exceed it.

    Parameters
    ----------
    L : control.StateSpace
        SISO loop transfer (continuous or discrete time).
    w_min : float
        Lowest frequency (rad/s), > 0; crossings below it (the static gain of
        the integrators) are not margins.
    w_max : float, optional
        Highest frequency (rad/s); required for a continuous ``L``.
    points : int
        Points of the logarithmic grid, >= 100.

    Returns
    -------
    dict
        ``gm, pm, sm, wpc, wgc, wms, gm_lower, gm_upper`` (frequencies in
        rad/s; ``nan`` when there is no crossing, ``wms = inf`` for the limit at
        infinite frequency).
    """
    import scipy.optimize
    import control

    if not isinstance(L, control.StateSpace) or L.ninputs != 1 or L.noutputs != 1:
        raise ValueError(f"L must be a SISO control.StateSpace, got {L!r}")
    w_min = positive("w_min", w_min)
    points = integer_in("points", points, 100, MAX_POINTS)
    T = L.dt if L.isdtime(strict=True) else None
    if T is not None:
        nyquist = np.pi / T
        w_max = nyquist if w_max is None else in_interval("w_max", w_max, w_min, nyquist, closed_high=True)
    elif w_max is None:
        raise ValueError("w_max must be given for a continuous-time loop")
    else:
        w_max = in_interval("w_max", w_max, w_min, np.inf)
    if T is not None and w_max == nyquist:
        w_max_grid = nyquist * (1.0 - 1e-9)
    else:
        w_max_grid = w_max
    grid = _frequency_grid(L, w_min, w_max_grid, points)
    resp = _response(L, grid)
    ok = np.isfinite(resp)
    grid, resp = grid[ok], resp[ok]

    def one(w):
        return _response(L, np.array([w]))[0]

    # phase crossovers: arg(-L) = 0 with L on the negative real axis (a sign change through +-pi is L crossing the
    # positive real axis, dropped by the Re L test at the interval's start or at the root)
    idx = _sign_changes(np.angle(-resp))
    idx = idx[resp[idx].real <= 0.0]
    wpc = [_bracketed_root(lambda w: float(np.angle(-one(w))), grid[i], grid[i + 1]) for i in idx]
    wpc = [w for w in wpc if np.isfinite(one(w)) and one(w).real < 0.0]
    if T is not None and w_max == nyquist:
        end = one(nyquist)
        if np.isfinite(end) and end.real < 0.0:
            wpc.append(nyquist)
    mag = np.abs(resp)
    wgc = [_bracketed_root(lambda w: float(np.log(abs(one(w)))), grid[i], grid[i + 1])
           for i in _sign_changes(mag - 1.0)]
    dist = np.abs(1.0 + resp)
    wms = []
    for j in np.flatnonzero(np.diff(np.sign(np.diff(dist))) > 0) + 1:  # grid points below both neighbours
        r = scipy.optimize.minimize_scalar(lambda x: abs(1.0 + one(x)), bounds=(grid[j - 1], grid[j + 1]),
                                           method="bounded", options={"xatol": 1e-12 * grid[j + 1]})
        wms.append(float(r.x) if abs(1.0 + one(r.x)) <= dist[j] else float(grid[j]))
    # and the grid's own minimum (at an end of the grid, which the neighbours' test leaves out)
    wms.append(float(grid[int(np.argmin(dist))]))

    out = {"gm": np.inf, "pm": np.inf, "sm": np.inf, "wpc": np.nan, "wgc": np.nan, "wms": np.nan,
           "gm_lower": 0.0, "gm_upper": np.inf}
    # a phase flip through an undamped zero (|L| = 0) is no finite-gain crossing
    wpc = [w for w in wpc if abs(one(w)) > _NEGLIGIBLE_LOOP_GAIN]
    if wpc:
        g = np.array([1.0 / abs(one(w)) for w in wpc])
        k = int(np.argmin(np.abs(np.log(g))))
        out["gm"], out["wpc"] = float(g[k]), float(wpc[k])
        out["gm_lower"] = float(g[g < 1.0].max()) if np.any(g < 1.0) else 0.0
        out["gm_upper"] = float(g[g >= 1.0].min()) if np.any(g >= 1.0) else np.inf
    if wgc:
        p = np.array([np.remainder(np.angle(one(w), deg=True), 360.0) - 180.0 for w in wgc])
        k = int(np.argmin(np.abs(p)))
        out["pm"], out["wgc"] = float(p[k]), float(wgc[k])
    d = np.array([abs(1.0 + one(w)) for w in wms])
    k = int(np.argmin(d))
    out["sm"], out["wms"] = float(d[k]), float(wms[k])
    d_inf = abs(1.0 + complex(np.asarray(L.D).ravel()[0]))
    if T is None and d_inf < out["sm"]:  # |1 + L(j w)| -> |1 + D| as w -> inf
        out["sm"], out["wms"] = float(d_inf), np.inf
    return out


@dataclass(frozen=True, eq=False)
class JointLoopMargins:
    """Loop-at-a-time stability margins of the composite closed loop, one entry per joint.

    Joint ``i``'s loop is broken at its actuator (the total torque
    ``tau_i = tau_s,i + tau_f,i``), all other loops closed; ``loops[i]`` is the
    return ratio ``L_i`` of :func:`broken_loop` and the margins are those of
    :func:`loop_margins`.  Scaling actuator ``i``'s gain by ``gm[i]`` puts a
    closed-loop eigenvalue at ``j wpc[i]`` (``exp(j wpc[i] T)`` sampled); a
    phase lag ``pm[i]`` at ``wgc[i]`` does the same.

    Attributes
    ----------
    theta0 : tuple of float
        Configuration (rad).
    sampled : bool
    period : float or None
        Control period (s) of the sampled loop.
    closed_loop_stable : bool
        Whether the intact loop is asymptotically stable.  If not, the margins
        are computed all the same but do not measure a distance to instability.
    spectral_abscissa : float
        Largest real part of the (equivalent continuous) closed-loop eigenvalues (1/s).
    gm, pm, sm : tuple of float
        Gain margin (ratio), phase margin (deg), vector margin, per joint.
    gm_lower, gm_upper : tuple of float
        Nearest crossover gains below and above 1 (0 / ``inf`` if none): the
        actuator-gain interval around the nominal one bounded by phase crossovers.
    wpc, wgc, wms : tuple of float
        Phase-crossover (of ``gm``), gain-crossover (of ``pm``) and
        vector-margin frequencies (rad/s), per joint; ``nan`` if none, ``wms``
        is ``inf`` when the margin is the limit ``|1 + L| -> 1`` at infinite frequency.
    open_loop_unstable_poles : tuple of int
        Poles of ``L_i`` with ``Re > 0`` (``|z| > 1``) away from the origin, for the
        Nyquist criterion (undamped poles, on the axis within ``1e-8`` of the
        largest pole magnitude, are not counted).
    open_loop_integrators : tuple of int
        Poles of ``L_i`` at the origin (``z = 1``): those closer to it than the
        lowest analysed frequency ``w_min`` (the free joint's double integrator,
        the ESO's disturbance integrator).
    loops : tuple of control.StateSpace
        ``L_i`` per joint.
    """

    theta0: tuple
    sampled: bool
    period: float | None
    closed_loop_stable: bool
    spectral_abscissa: float
    gm: tuple
    pm: tuple
    sm: tuple
    wpc: tuple
    wgc: tuple
    wms: tuple
    gm_lower: tuple
    gm_upper: tuple
    open_loop_unstable_poles: tuple
    open_loop_integrators: tuple
    loops: tuple

    @property
    def n_joints(self) -> int:
        return len(self.gm)

    def table(self) -> list[dict]:
        """Per-joint margins as plain data (JSON-safe).

        Non-finite values become ``None``: an infinite gain margin (no phase
        crossover; ``gain_margin_upper`` none above 1), a missing crossover
        frequency, or a vector margin attained at infinite frequency
        (``vector_margin_rad_s``).
        """
        def clean(v):
            return float(v) if np.isfinite(v) else None

        return [{"joint": i + 1, "gain_margin": clean(self.gm[i]),
                 "gain_margin_db": clean(20.0 * np.log10(self.gm[i])) if self.gm[i] > 0 else None,
                 "phase_crossover_rad_s": clean(self.wpc[i]), "gain_margin_lower": float(self.gm_lower[i]),
                 "gain_margin_upper": clean(self.gm_upper[i]), "phase_margin_deg": clean(self.pm[i]),
                 "gain_crossover_rad_s": clean(self.wgc[i]), "vector_margin": clean(self.sm[i]),
                 "vector_margin_rad_s": clean(self.wms[i]), "open_loop_unstable_poles": int(self.open_loop_unstable_poles[i]),
                 "open_loop_integrators": int(self.open_loop_integrators[i])}
                for i in range(self.n_joints)]


def joint_loop_margins(controller, theta0, plant=None, sampled=False, dt=5e-4, control_every=1,
                       points=2000, method="auto") -> JointLoopMargins:
    """Loop-at-a-time gain, phase and vector margins of each joint loop about rest at ``theta0``.

    The composite closed loop of :func:`linearize_closed_loop` is split at the
    actuators, ``A_cl = F + B_tau G_tau`` with ``tau = G_tau x`` (plant, ESO,
    TDs bypassed, feedback, LQR with boundary-layer correction).  For each joint
    ``i`` the loop is broken at the plant input ``tau_i`` with all other loops
    closed, giving the return ratio (:func:`broken_loop`)

    .. math::

        L_i(s) = -g_i \\left(sI - A_{cl} + b_i g_i\\right)^{-1} b_i ,

    the transfer from a torque injected at actuator ``i`` to minus the torque
    the controller commands there; the controller keeps its own internal
    signals (the ESO is fed the virtual control it computed).  Margins per
    :func:`loop_margins` (python-control's definitions).  The sampled loop is the
    one of :func:`flexarm.simulate`: ``L_i(z)`` is a discrete-time
    :class:`control.StateSpace` with ``dt`` = the control period, evaluated up
    to the Nyquist frequency.

    The frequency range is ``[w_min, w_max]`` with ``w_min`` one hundredth of
    the smallest closed-loop eigenvalue magnitude (below it the loop is its
    integrators: the free joint's double integrator, the ADRC disturbance
    integrator) and ``w_max`` ten times the largest pole magnitude
    (continuous) or ``pi / T`` (sampled).

    Parameters
    ----------
    controller : CompositeController
    theta0 : sequence of float
        Configuration (rad).
    plant : FlexibleArm, optional
        Plant (default the controller's design model).
    sampled : bool
        ``False``: continuous-time controller.  ``True``: sampled-data loop.
    dt : float
        Integration step (s), > 0; the control period is ``dt * control_every``.
    control_every : int
        Integration steps per control update, >= 1.
    points : int
        Logarithmic frequency-grid points, >= 100.
    method : {"auto", "analytic", "numerical"}
        ``"analytic"``: the closed-form linearisation of the paper's schemes
        (:func:`linearize_closed_loop`, continuous or sampled); ``"numerical"``: any
        controller on the contract, sampled loop only (:func:`sampled_loop_numerically`);
        ``"auto"``: analytic for the paper's schemes, numerical otherwise.

    Returns
    -------
    JointLoopMargins
        ``closed_loop_stable`` is ``False`` if the intact loop is unstable: the
        margins are then still reported but are not stability margins.
    """
    controller, theta0, plant, sampled, dt, control_every = _check_loop(controller, theta0, plant, sampled, dt,
                                                                        control_every)
    points = integer_in("points", points, 100, MAX_POINTS)
    n = controller.design_arm.n_joints
    method = _method(controller, method, sampled)
    if method == "analytic":
        Acl, B_tau, G_tau, T, _ = _closed_loop_parts(controller, theta0, plant, sampled, dt, control_every)
    else:
        num = sampled_loop_numerically(controller, theta0, plant, dt, control_every)
        Acl, B_tau, G_tau, T = num.matrix, num.B_tau, num.G_tau, num.period
    lam_cl = _continuous_eigenvalues(Acl, T)
    lam_cl = lam_cl[np.isfinite(lam_cl)]
    abscissa = float(np.max(lam_cl.real))
    mags = np.abs(lam_cl[np.isfinite(lam_cl)])
    w_min = 1e-2 * max(mags[mags > 0].min(), 1e-3) if np.any(mags > 0) else 1e-4
    loops, rows, unstable, integrators = [], [], [], []
    for i in range(n):
        L = broken_loop(Acl, B_tau, G_tau, i, T)
        lam_L = _continuous_eigenvalues(L.A, T)
        # poles within w_min of the origin are integrators (a free joint, the ESO's disturbance
        # state); numerically a multiple root there splits by ~(eps |A|)^(1/k)
        integrators.append(int(np.sum(np.abs(lam_L) < w_min)))
        # undamped modes (the plant has no structural damping unless asked) sit on the axis up to rounding
        axis_tol = 1e-8 * np.abs(lam_L[np.isfinite(lam_L)]).max()
        unstable.append(int(np.sum((lam_L.real > axis_tol) & (np.abs(lam_L) >= w_min))))
        w_max = 10.0 * max(mags.max(), np.abs(lam_L[np.isfinite(lam_L)]).max()) if T is None else None
        rows.append(loop_margins(L, w_min, w_max, points))
        loops.append(L)
    get = lambda key: tuple(r[key] for r in rows)  # noqa: E731
    return JointLoopMargins(theta0=theta0, sampled=bool(sampled), period=T, closed_loop_stable=abscissa < 0.0,
                            spectral_abscissa=abscissa, gm=get("gm"), pm=get("pm"), sm=get("sm"), wpc=get("wpc"),
                            wgc=get("wgc"), wms=get("wms"), gm_lower=get("gm_lower"), gm_upper=get("gm_upper"),
                            open_loop_unstable_poles=tuple(unstable),
                            open_loop_integrators=tuple(integrators), loops=tuple(loops))


# --------------------------------------------------------------------------------------------
# Any controller on the contract: the sampled-data loop linearised numerically over one period
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class SampledLoopParts:
    """One control period of a sampled-data closed loop, linearised: ``s_{k+1} = A s_k``, ``A = F + B_tau G_tau``.

    Attributes
    ----------
    matrix : numpy.ndarray
        ``A`` (ns, ns), the one-period transition matrix.
    B_tau : numpy.ndarray
        (ns, n): how the torques held over the period enter the state.
    G_tau : numpy.ndarray
        (n, ns): the torques computed at an instant from the state.
    period : float
        Control period ``T`` (s).
    states : list of str
        State labels: plant coordinates and rates, then every part's state arrays
        (``role.Part.array[index]``), then ``u_prev``.
    """

    matrix: np.ndarray
    B_tau: np.ndarray
    G_tau: np.ndarray
    period: float
    states: list


def sampled_loop_numerically(controller, theta0, plant=None, dt=5e-4, control_every=1, step=1e-5) -> SampledLoopParts:
    """Linearise the sampled-data loop of any contract controller about rest at ``theta0``, from its parts' steps.

    The state at control instant ``k`` is ``s_k = [x_k; xd_k; c_k; u_prev,k]``: the plant,
    the state arrays of every part except the prefilter (:attr:`Part.state_arrays`; the
    prefilter is driven by the reference only, held at ``theta0``: its modes are not loop
    modes) *before* the update at ``k``, and the virtual control of the previous period.
    One period maps it through the parts' Python steps
    (:func:`flexarm.simulation._reference.controller_update`, exactly the loop's
    sequence), with the measurements of ideal sensors, to the torque ``tau_k = G_tau s_k``
    held over ``T``, and the plant by the exact zero-order-hold discretisation of its
    linearisation (:func:`plant_linearization`): ``x_{k+1} = A_d x_k + B_d tau_k``.
    ``A`` and ``G_tau`` are central differences of that map (step ``step`` scaled by
    ``max(1, |s_i|)``); the controller's nonlinearities (``fal``, ``f_fh``) are linear near
    rest (zones of 0.2 rad and ``r h0^2``), so the differences are exact up to round-off.
    The controller's state at rest is the one its parts build for a run that starts at rest
    at ``theta0`` on the constant reference ``theta0``; a ``ValueError`` is raised if one
    period moves it.

    For the paper's schemes this is the loop of :func:`linearize_closed_loop` with
    ``sampled=True`` in other state coordinates (tested: same nonzero eigenvalues, same
    loop-at-a-time margins); it works for any controller, compiled or plain Python.
    """
    import scipy.linalg
    from ..control.contract import Controller
    from ..control.trajectories import Step
    from ..simulation import _reference as ref_loop
    from ..simulation.loop import prepare

    controller, theta0, plant, _, dt, control_every = _check_loop(controller, theta0, plant, True, dt, control_every)
    step = physical("step", step, "difference_step")
    plant = controller.design_arm if plant is None else plant
    n, Np = plant.n_joints, plant.n_coordinates
    theta0 = np.array(theta0, dtype=float)
    T = dt * control_every
    setup = prepare(controller.design_arm if plant is None else plant, controller, Step(final=theta0, initial=theta0),
                    duration=T, dt=dt, plant=plant, control_every=control_every)
    A, B, _ = plant_linearization(plant, theta0)
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((n, 2 * Np + n))]]) * T)
    Ad, Bd = E[:2 * Np, :2 * Np], E[:2 * Np, 2 * Np:]
    Cq = setup.arg("Cq")
    base = setup.fresh_part_arrays()
    names = [list(p) for p in setup.part_arrays]
    # state layout: (part index, array index, size, shape)
    layout, labels = [], [f"{c}" for c in plant.coordinate_labels()] + [f"d{c}" for c in plant.coordinate_labels()]
    for j, (role, part) in enumerate(controller.parts):
        if role == "prefilter":
            continue
        for key in part.state_arrays:
            a = names[j].index(key)
            arr = base[j][a]
            if arr.dtype != np.float64:
                continue
            layout.append((j, a, arr.size, arr.shape))
            labels += [f"{role}.{part.label}.{key}[{i}]" for i in range(arr.size)]
    labels += [f"u_prev[{i}]" for i in range(n)]
    nc = sum(size for _, _, size, _ in layout)
    ns = 2 * Np + nc + n
    x_rest = plant.configuration(theta0)
    s0 = np.concatenate([x_rest, np.zeros(Np)] + [base[j][a].ravel() for j, a, _, _ in layout] + [np.zeros(n)])
    nqd = controller.design_arm.n_modes

    def one_period(s):
        parts = [list(tuple(arr.copy() for arr in p)) for p in base]
        o = 2 * Np
        for j, a, size, shape in layout:
            parts[j][a] = s[o:o + size].reshape(shape).copy()
            o += size
        bus = ref_loop.new_bus(n, nqd)
        x, xd = s[:Np], s[Np:2 * Np]
        bus.theta_m[:], bus.dtheta_m[:] = x[:n], xd[:n]
        bus.q_m[:], bus.dq_m[:] = Cq @ x[n:], Cq @ xd[n:]
        bus.u_prev[:] = s[o:o + n]
        bus.ref[:, 0] = theta0
        status = ref_loop.controller_update(setup, bus, parts, 0, 0.0)
        if status:
            raise ValueError(f"the controller failed at rest (status {status})")
        tau = bus.tau.copy()
        xx = np.concatenate([x - x_rest, xd])
        nxt = Ad @ xx + Bd @ tau
        nxt[:Np] += x_rest
        out = [nxt] + [parts[j][a].ravel() for j, a, _, _ in layout] + [bus.u_prev.copy()]
        return np.concatenate(out), tau

    s1, tau0 = one_period(s0)
    drift = np.abs(s1 - s0)
    if drift.max() > 1e-9 * max(1.0, np.abs(s0).max()) or np.abs(tau0).max() > 1e-9:
        i = int(np.argmax(drift))
        raise ValueError(f"the loop is not at rest at theta0 = {theta0.tolist()}: {labels[i]} moves by {drift[i]:.3g} "
                         f"in one period (torque {np.abs(tau0).max():.3g} N m); start the parts at their rest state")
    Phi = np.zeros((ns, ns))
    G = np.zeros((n, ns))
    for i in range(ns):
        h = step * max(1.0, abs(s0[i]))
        sp, sm = s0.copy(), s0.copy()
        sp[i] += h
        sm[i] -= h
        (fp, tp), (fm, tm) = one_period(sp), one_period(sm)
        Phi[:, i] = (fp - fm) / (2 * h)
        G[:, i] = (tp - tm) / (2 * h)
    B_tau = np.zeros((ns, n))
    B_tau[:2 * Np] = Bd
    return SampledLoopParts(matrix=Phi, B_tau=B_tau, G_tau=G, period=T, states=labels)


def linearize_sampled(controller, theta0, plant=None, dt=5e-4, control_every=1) -> ClosedLoopLinearization:
    """The sampled-data loop of any contract controller linearised (:func:`sampled_loop_numerically`).

    Eigenvalues ``log(z) / T``; zero eigenvalues of the transition matrix (states that the
    next update overwrites, e.g. ``u_prev``) give ``-inf`` real parts and are dropped.
    """
    parts = sampled_loop_numerically(controller, theta0, plant, dt, control_every)
    z = np.linalg.eigvals(parts.matrix)
    z = z[np.abs(z) > 1e-12 * max(1.0, np.abs(z).max())]
    return ClosedLoopLinearization(parts.matrix, np.log(z.astype(complex)) / parts.period, True, parts.period,
                                   parts.states)
