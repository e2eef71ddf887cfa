r"""[control] Joint PD plus deflection-rate (strain-rate) feedback, with the gain designed for a stated first-mode damping.

The controller ``"pd-strain"`` is the paper's PD baseline (independent joint PD on the
raw reference with its torque gains ``K_P,i = kp M_ii``, ``K_D,i = kd M_ii``,
:func:`flexarm.controllers.from_paper`) whose fast LQR is replaced by feedback of the
deflection rates the strain gauges give,

.. math:: \tau = K_P (\theta_d - \theta_m) + K_D (\dot\theta_d - \dot\theta_m) - K_s \hat{\dot q},

``dq_hat`` from the tracking differentiator on the measured modal coordinates
(:class:`flexarm.controllers.DeflectionRateTD`, the paper's source of ``dq``).

**Structure of** ``K_s`` **(modal rate feedback of one mode).**  With the joints free the
flexible motion about rest at ``theta`` is ``S q'' + D q' + K q = B_q tau`` with
``S = M_qq - M_qtheta M_thetatheta^-1 M_thetaq`` and ``B_q = -M_qtheta M_thetatheta^-1``
(the torque reaches the links through the joints' acceleration).  Let ``psi`` be the
target mode (``K psi = omega^2 S psi``, ``psi^T S psi = 1``), ``eta = psi^T S q`` its
coordinate and ``b = B_q^T psi`` the torque direction that drives it; then

.. math:: K_s = g\, b\, (S\psi)^T, \qquad \tau_f = -g\, b\, \dot\eta,

puts the modal force ``-g |b|^2 eta'`` on the target mode (a damper, ``Delta(2 zeta omega)
= g |b|^2`` to first order) and only ``-g (b_j . b) eta'`` on another mode ``j``: the gain
acts where it is aimed, whatever the number of joints and modes.  It targets **one** mode
(``strain_mode``, default 1, the lowest).

**Gain.**  ``g`` is found on the linearised closed loop at the design configuration
(``initial_theta``, default the straight arm): the plant ``M x'' + D x' + K x = [tau; 0]``
about rest, the joint PD, the TD in its linear zone (``1 / (h0 s + 1)^2`` on ``q``, ``h0``
the TD's filter factor, default the paper's 0.5 ms control period) and ``tau_f``, a state
matrix ``A(g) = A_0 + g A_1``.  The target mode's closed-loop eigenvalue is followed from
``g = 0`` (the one nearest the free-joint pole of the mode) along a grid of gains and
:func:`scipy.optimize.brentq` solves ``zeta(g) = zeta_target`` (``zeta = -Re(lambda) /
|lambda|``) in the first bracket.  Default ``zeta = 0.3``: on ``geared_two_link`` the PD
alone gives the first mode (91.5 rad/s) 0.098 and the paper's fast LQR 0.13; modal rate
feedback raises it monotonically to critical damping (at ``g |b|^2 / (2 omega) = 0.8``, the
loop staying stable up to 28 times the design gain) while the second mode keeps its 0.04,
so 0.3 (``g |b|^2 / (2 omega) = 0.19``) is well inside what the structure supports with a
moderate gain (``docs/controllers.md``).

Reference for deflection-rate (strain-rate) feedback of flexible arms: Z.-H. Luo,
"Direct strain feedback control of flexible robot arms: new theoretical and experimental
results", IEEE Trans. Automat. Control 38(11):1610-1622, 1993 (strain feedback at the joint
with a PD servo); modal rate feedback through a collocated-in-mode direction: Balas,
"Direct velocity feedback control of large space structures", J. Guid. Control 2(3), 1979.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from .._validation import choice, finite_vector, in_interval, integer_at_least, integer_in, positive
from .contract import Controller, FastLaw, NoDecoupling, NoPrefilter

__all__ = ["StrainRateFeedback", "StrainRateDesign", "design_strain_rate_feedback", "modal_rate_direction",
           "pd_strain", "PD_STRAIN_PARAMETERS", "PDStrainController"]

#: The design's assumed TD filter factor when none is given: the paper's control period (s).
DEFAULT_DESIGN_PERIOD = 5.0e-4


@numba.njit(cache=True)
def strain_rate_step_k(k, t, bus, K):
    """``tau_f = -K_s dq_hat``; ``K`` (n, nq)."""
    dq = bus.dq_hat
    tf = bus.tau_f
    for i in range(tf.shape[0]):
        s = 0.0
        for j in range(dq.shape[0]):
            s += K[i, j] * dq[j]
        tf[i] = -s
    return True


def _strain_rate_py(k, t, bus, K):
    bus.tau_f[:] = -K @ bus.dq_hat
    return True


@dataclass(frozen=True, kw_only=True, eq=False)
class StrainRateFeedback(FastLaw):
    """Deflection-rate feedback ``tau_f = -K_s dq_hat`` (N m), ``gains`` ``K_s`` of shape ``(n, nq)`` (N m s/m).

    ``dq_hat`` is the deflection-rate estimate of the bus (:class:`flexarm.controllers.DeflectionRateTD`
    on the strain gauges' modal coordinates, or the true rates without an estimator).
    """

    gains: np.ndarray = field(repr=False)
    compiled_step = staticmethod(strain_rate_step_k)
    python_step = staticmethod(_strain_rate_py)

    def __post_init__(self):
        K = np.array(self.gains, dtype=float)
        if K.ndim != 2 or K.size == 0 or not np.all(np.isfinite(K)):
            raise ValueError(f"gains must be a finite (n, nq) array, got shape {np.shape(self.gains)}")
        K.flags.writeable = False
        object.__setattr__(self, "gains", K)

    def check(self, arm):
        if self.gains.shape != (arm.n_joints, arm.n_modes):
            raise ValueError(f"gains must have shape ({arm.n_joints}, {arm.n_modes}) for the design arm, got "
                             f"{self.gains.shape}")

    def describe(self):
        return {"part": self.label, "K_s": self.gains.tolist()}

    def arrays(self, ctx):
        return {"K": np.ascontiguousarray(self.gains)}


# --------------------------------------------------------------------------------------------- design
def modal_rate_direction(arm, theta, mode=1):
    """``(b, c, omega)``: ``K_s = g b c^T`` is rate feedback of free-joint mode ``mode`` (module docstring).

    ``c = S psi`` (``eta' = c^T q'``), ``b = B_q^T psi``, ``omega`` the mode's undamped
    free-joint frequency (rad/s); ``psi`` normalised ``psi^T S psi = 1``, signed so that
    its largest entry is positive.
    """
    import scipy.linalg

    mode = integer_at_least("strain_mode", mode, 1)
    n, nq = arm.n_joints, arm.n_modes
    if mode > nq:
        raise ValueError(f"strain_mode = {mode!r} is out of range: the design model has {nq} flexible modes (1..{nq})")
    M = arm.mass_matrix(arm.configuration(theta))
    Mtt, Mtq, Mqq = M[:n, :n], M[:n, n:], M[n:, n:]
    S = Mqq - Mtq.T @ np.linalg.solve(Mtt, Mtq)
    Bq = -np.linalg.solve(Mtt, Mtq).T
    lam, psi = scipy.linalg.eigh(arm.arrays.stiff[n:, n:], S)
    p = psi[:, mode - 1]
    p = p / math.sqrt(p @ S @ p)
    if p[np.argmax(np.abs(p))] < 0:
        p = -p
    return Bq.T @ p, S @ p, float(math.sqrt(max(lam[mode - 1], 0.0)))


def _loop_matrices(arm, theta, kp, kd, direction, h0):
    """``A_0, A_1`` of the linearised loop ``A(g) = A_0 + g A_1`` (states: x, x', TD (z1, z2) if ``h0``)."""
    n, nq = arm.n_joints, arm.n_modes
    N = n + nq
    M = arm.mass_matrix(arm.configuration(theta))
    Minv = np.linalg.inv(M)
    Bt = Minv[:, :n]
    td = h0 is not None
    ns = 2 * N + (2 * nq if td else 0)
    A0 = np.zeros((ns, ns))
    A0[:N, N:2 * N] = np.eye(N)
    A0[N:2 * N, :N] = -Minv @ arm.arrays.stiff
    A0[N:2 * N, N:2 * N] = -Minv @ np.diag(arm.arrays.damping)
    A0[N:2 * N, :n] -= Bt * kp
    A0[N:2 * N, N:N + n] -= Bt * kd
    A1 = np.zeros((ns, ns))
    if td:
        o = 2 * N
        # the TD's linear zone: z1' = z2, z2' = -(z1 - q)/h0^2 - 2 z2/h0; dq_hat = z2
        A0[o:o + nq, o + nq:] = np.eye(nq)
        A0[o + nq:, n:N] = np.eye(nq) / h0**2
        A0[o + nq:, o:o + nq] = -np.eye(nq) / h0**2
        A0[o + nq:, o + nq:] = -2.0 * np.eye(nq) / h0
        A1[N:2 * N, o + nq:] = -Bt @ direction
    else:
        A1[N:2 * N, N + n:2 * N] = -Bt @ direction
    return A0, A1


@dataclass(frozen=True)
class StrainRateDesign:
    """Result of :func:`design_strain_rate_feedback`.

    Attributes
    ----------
    gain : numpy.ndarray
        ``K_s`` (n, nq), N m s per m of modal coordinate.
    scale : float
        ``g`` in ``K_s = g b c^T``.
    direction : numpy.ndarray
        ``b c^T`` (n, nq).
    mode : int
        Targeted free-joint mode (1 = lowest).
    zeta_target, zeta : float
        Requested and obtained damping ratio of the target mode in the design loop.
    zeta_open : float
        The target mode's damping with ``g = 0`` (joint PD only).
    eigenvalue : complex
        Target mode's closed-loop eigenvalue at ``g`` (1/s).
    eigenvalues : numpy.ndarray
        Every eigenvalue of the design loop at ``g``.
    theta : numpy.ndarray
        Design configuration.
    h0 : float or None
        TD filter factor in the design loop (``None``: true rates).
    A0, A1 : numpy.ndarray
        The design loop ``A(g) = A0 + g A1``.
    """

    gain: np.ndarray
    scale: float
    direction: np.ndarray
    mode: int
    zeta_target: float
    zeta: float
    zeta_open: float
    eigenvalue: complex
    eigenvalues: np.ndarray
    theta: np.ndarray
    h0: float | None
    A0: np.ndarray = field(repr=False)
    A1: np.ndarray = field(repr=False)

    def mode_eigenvalue(self, g: float) -> complex:
        """The target mode's eigenvalue of the design loop at scale ``g`` (followed from the design point)."""
        lam = np.linalg.eigvals(self.A0 + float(g) * self.A1)
        return complex(lam[np.argmin(np.abs(lam - self.eigenvalue))])


def _damping(lam):
    return float(-lam.real / abs(lam)) if abs(lam) > 0 else 1.0


#: Range of ``strain_gain`` (``g`` of ``K_s = g b c^T``): positive, finite, no product in the loop overflowing.
STRAIN_GAIN_RANGE = (1e-12, 1e20)


def _check_zeta(zeta) -> float:
    z = in_interval("zeta", zeta, 0.0, 1.0)
    if z == 0.0:
        raise ValueError("zeta = 0 is out of range: must be in (0, 1)")
    return z


def _check_strain_gain(value) -> float:
    low, high = STRAIN_GAIN_RANGE
    g = in_interval("strain_gain", value, low, high, closed_high=True)
    return g


def design_strain_rate_feedback(arm, torque_kp, torque_kd, theta, zeta=0.3, mode=1, h0=DEFAULT_DESIGN_PERIOD,
                                scale=None) -> StrainRateDesign:
    """Design ``K_s = g b c^T`` so that free-joint mode ``mode`` of the linearised loop has damping ratio ``zeta``.

    Parameters
    ----------
    arm : FlexibleArm
        Design model (gravity-free plane).
    torque_kp, torque_kd : sequence of float
        Joint PD torque gains (N m/rad, N m s/rad).
    theta : sequence of float
        Design configuration (rad).
    zeta : float
        Target damping ratio, in (0, 1).
    mode : int
        Target free-joint mode (1 = lowest).
    h0 : float or None
        The deflection-rate TD's filter factor (s) in the design loop; ``None``: true rates.
    scale : float, optional
        Use this ``g`` instead of solving for ``zeta`` (the result reports the damping it gives).

    The module docstring gives the loop and the search (root locus followed from ``g = 0``
    on a geometric grid, then :func:`scipy.optimize.brentq` to ``xtol = 1e-12 g``).
    """
    import scipy.optimize

    if any(g != 0.0 for g in arm.gravity):
        raise ValueError("gravity must be zero: the design linearises about a resting configuration of a horizontal arm")
    n = arm.n_joints
    kp = np.array(finite_vector("torque_kp", torque_kp, n))
    kd = np.array(finite_vector("torque_kd", torque_kd, n))
    theta = np.array(finite_vector("initial_theta", theta, n))
    zeta_t = _check_zeta(zeta)
    if scale is not None:
        scale = _check_strain_gain(scale)
    if h0 is not None:
        h0 = positive("rate_td_h0", h0)
    b, c, omega = modal_rate_direction(arm, theta, mode)
    direction = np.outer(b, c)
    A0, A1 = _loop_matrices(arm, theta, kp, kd, direction, h0)
    lam0 = np.linalg.eigvals(A0)
    target = complex(-0.01 * omega, omega)
    osc = lam0[lam0.imag > 0]
    if osc.size == 0:
        raise ValueError("the joint-PD loop has no oscillatory mode to damp at this configuration")
    start = complex(osc[np.argmin(np.abs(osc - target))])
    g_ref = 2.0 * omega / float(b @ b)  # first-order gain of Delta zeta = 1

    def follow(gs, lam):
        path = [lam]
        for g in gs:
            ev = np.linalg.eigvals(A0 + g * A1)
            lam = complex(ev[np.argmin(np.abs(ev - lam))])
            path.append(lam)
        return path

    if scale is not None:
        g = scale
        grid = np.geomspace(1e-4 * g, g, 200)
        lam = follow(grid, start)[-1]
    else:
        zeta0 = _damping(start)
        if zeta_t <= zeta0:
            raise ValueError(f"zeta = {zeta_t!r} is out of range: the joint PD alone already damps mode {mode} "
                             f"(the loop's mode at {abs(start):.4g} rad/s nearest the free-joint {omega:.4g} rad/s) "
                             f"with {zeta0:.4g}; ask for more")
        grid = np.concatenate([[0.0], g_ref * np.geomspace(1e-4, 1e2, 361)])
        path = follow(grid[1:], start)
        z = np.array([_damping(l) for l in path])
        above = np.nonzero(z >= zeta_t)[0]
        if above.size == 0:
            raise ValueError(f"zeta = {zeta_t!r} is out of range: modal rate feedback of mode {mode} reaches at most "
                             f"{z.max():.4g} on this loop (its mode at {abs(start):.4g} rad/s, damping {zeta0:.4g} "
                             f"with the joint PD alone, nearest the free-joint {omega:.4g} rad/s): ask for less, "
                             "target another strain_mode or give strain_gain")
        i = int(above[0])
        lo, hi = grid[i - 1], grid[i]
        l_lo, l_hi = path[i - 1], path[i]

        def nearest(g):
            ev = np.linalg.eigvals(A0 + g * A1)
            guess = l_lo + (l_hi - l_lo) * (g - lo) / (hi - lo)
            return complex(ev[np.argmin(np.abs(ev - guess))])

        g = scipy.optimize.brentq(lambda g: _damping(nearest(g)) - zeta_t, lo, hi, xtol=1e-12 * hi, rtol=1e-14)
        lam = nearest(g)
    ev = np.linalg.eigvals(A0 + g * A1)
    if ev.real.max() >= 0.0:
        raise ValueError(f"the loop with the strain-rate gain g = {g:.4g} is unstable (max Re = {ev.real.max():.3g} "
                         "1/s): lower zeta")
    return StrainRateDesign(gain=g * direction, scale=float(g), direction=direction, mode=int(mode),
                            zeta_target=zeta_t if scale is None else float("nan"), zeta=_damping(lam),
                            zeta_open=_damping(start), eigenvalue=lam, eigenvalues=ev, theta=theta, h0=h0, A0=A0,
                            A1=A1)


# --------------------------------------------------------------------------------------------- the controller
@dataclass(frozen=True, kw_only=True, eq=False)
class PDStrainController(Controller):
    """``"pd-strain"``: joint PD + :class:`StrainRateFeedback`; ``design`` is its :class:`StrainRateDesign`."""

    design: StrainRateDesign = field(default=None, repr=False)

    def describe(self) -> dict:
        out = super().describe()
        d = self.design
        out["design"] = {"mode": d.mode, "zeta_target": d.zeta_target, "zeta": d.zeta, "zeta_open": d.zeta_open,
                         "scale": d.scale, "frequency": abs(d.eigenvalue), "theta": d.theta.tolist(), "h0": d.h0}
        return out


#: The parameters of ``"pd-strain"`` (CLI ``--set``, sweep specs).
PD_STRAIN_PARAMETERS = frozenset({"poles", "kp", "kd", "torque_kp", "torque_kd", "initial_theta", "zeta", "strain_mode",
                                  "strain_gain", "rate_source", "rate_td_r", "rate_td_h0", "eso_input"})


def pd_strain(arm, **params) -> PDStrainController:
    """Build ``"pd-strain"`` (module docstring) on the design model ``arm``.

    Parameters (all optional): ``poles`` (2.5), ``kp``, ``kd`` (from the poles), ``torque_kp``,
    ``torque_kd`` (``kp M_ii``, ``kd M_ii`` at ``initial_theta``, the paper's PD baseline),
    ``initial_theta`` (design configuration, zeros), ``zeta`` (0.3), ``strain_mode`` (1),
    ``strain_gain`` (``g`` instead of the design for ``zeta``), ``rate_source`` (``"td"``: the
    TD on the measured deflections; ``"true"``: the true rates, no TD), ``rate_td_r`` (1e6),
    ``rate_td_h0`` (None: the control period; the design then assumes 0.5 ms), ``eso_input``.
    """
    from .._validation import angles, per_joint, physical, ranged
    from ..model.arm import FlexibleArm
    from ..model.timescale import inverse_mass_blocks
    from .feedback import pd_gains_from_poles
    from .parts import DeflectionRateTD, JointPD

    if not isinstance(arm, FlexibleArm):
        raise TypeError(f"arm must be a flexarm.FlexibleArm, got {type(arm).__name__}")
    unknown = set(params) - PD_STRAIN_PARAMETERS
    if unknown:
        raise ValueError(f"unknown parameter(s) {sorted(unknown)} for 'pd-strain': allowed are "
                         f"{sorted(PD_STRAIN_PARAMETERS)}")
    n = arm.n_joints
    o = dict(params)
    # every parameter is checked here, naming it, before the design (the mass matrix, the root locus)
    poles = per_joint("poles", o.pop("poles", 2.5), n, ranged("bandwidth"))
    gains = [pd_gains_from_poles(p) for p in poles]
    kp = np.array(per_joint("kp", o.pop("kp", [g[0] for g in gains]), n, ranged("virtual_kp")))
    kd = np.array(per_joint("kd", o.pop("kd", [g[1] for g in gains]), n, ranged("virtual_kd")))
    theta0 = np.array(angles("initial_theta", o.pop("initial_theta", np.zeros(n)), n))
    given_kp, given_kd = o.pop("torque_kp", None), o.pop("torque_kd", None)
    if given_kp is not None:
        given_kp = per_joint("torque_kp", given_kp, n, ranged("torque_kp"))
    if given_kd is not None:
        given_kd = per_joint("torque_kd", given_kd, n, ranged("torque_kd"))
    zeta = o.pop("zeta", 0.3)
    _check_zeta(zeta)
    mode = integer_in("strain_mode", o.pop("strain_mode", 1), 1, arm.n_modes,
                      f"the design model has {arm.n_modes} flexible modes")
    scale = o.pop("strain_gain", None)
    if scale is not None:
        scale = _check_strain_gain(scale)
    rate_source = choice("rate_source", o.pop("rate_source", "td"), ("td", "true"))
    rate_td_r = physical("rate_td_r", o.pop("rate_td_r", 1.0e6), "td_speed")
    h0 = o.pop("rate_td_h0", None)
    h0 = None if h0 is None else physical("rate_td_h0", h0, "td_filter")
    eso_input = choice("eso_input", o.pop("eso_input", "applied"), ("applied", "commanded"))
    Mdiag = np.diag(inverse_mass_blocks(arm, theta0).M_tt)
    torque_kp = tuple(kp * Mdiag) if given_kp is None else given_kp
    torque_kd = tuple(kd * Mdiag) if given_kd is None else given_kd
    design = design_strain_rate_feedback(
        arm, torque_kp, torque_kd, theta0, zeta=zeta, mode=mode,
        h0=None if rate_source == "true" else (DEFAULT_DESIGN_PERIOD if h0 is None else h0), scale=scale)
    estimator = (DeflectionRateTD(r=rate_td_r, h0=h0),) if rate_source == "td" else ()
    return PDStrainController(name="pd-strain", design_arm=arm, prefilter=NoPrefilter(), estimator=estimator,
                              slow_law=JointPD(kp=torque_kp, kd=torque_kd), decoupling=NoDecoupling(),
                              fast_law=StrainRateFeedback(gains=design.gain), eso_input=eso_input,
                              design=design)


def _register():
    from .composite import register

    register("pd-strain", pd_strain, parameters=PD_STRAIN_PARAMETERS,
             description="joint PD (the paper's PD gains) + strain-rate feedback -K_s dq_hat designed for a stated "
                         "first-mode damping (zeta, default 0.3)")


_register()
