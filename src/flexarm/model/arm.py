"""[model] The planar n-flexible-link arm: parameters and the assumed-modes dynamics, Eq. (1).

Reference: Y. Liu, H. Liu, Y. Meng, "Active Disturbance Rejection Control for a
Multiple-Flexible-Link Manipulator", J. Harbin Inst. Technol. 25(1):18-28, 2018,
section 2.1; A. De Luca, B. Siciliano, "Closed-form dynamic model of planar
multilink lightweight robots", IEEE Trans. SMC 21(4):826-839, 1991.

Kinematics
----------
Link ``i`` is an inextensible Euler-Bernoulli beam clamped to its hub at joint
``i``.  Its frame is rotated by ``alpha_i = theta_1 + ... + theta_i + sum_{k<i}
w_k'(l_k)``; a point at distance ``s`` along the link sits at
``o_i + R(alpha_i) [s, w_i(s)]`` with ``w_i(s) = sum_j phi_ij(s) q_ij`` and
link ``i+1`` starts at the tip of link ``i``.  Lumped mass ``m_i`` (joint
``i+1`` or, for the last link, the payload) and rotary inertia ``J_i`` sit at the
tip of link ``i``; an optional hub inertia turns with link ``i``'s base frame.

Geared joint drives
-------------------
Joint ``i`` may carry a motor rotor of inertia ``J_m,i`` (``rotor_inertia``)
behind a gearbox of ratio ``N_i`` (``gear_ratio``), mounted on the carrier of
the joint: the tip cross-section of link ``i-1`` (the ground for joint 1),
whose angle is ``alpha_i - theta_i``.  The rotor turns at the carrier's rate
plus ``N_i`` times the joint rate, so its angle ``alpha_i + (N_i - 1) theta_i
= r_i . x`` is linear in ``x`` and it adds ``J_m,i r_i r_i^T`` to ``M`` and
nothing to the bias forces (kinetic energy ``1/2 J_m (omega_carrier + N
dtheta_i)^2``, cross terms with the carrier -- the gyroscopic coupling --
kept).  For ``N_i = 1`` the rotor is a hub of inertia ``J_m,i`` clamped to link
``i``'s root; for ``N_i >> 1`` it adds ``J_m N^2`` to the joint's diagonal entry
and ``O(J_m N)`` elsewhere.  The rotor's mass belongs to the lumped mass at the
tip of link ``i-1``.  See ``docs/model.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from . import _kernels as _k
from .._validation import RANGES, choice, describe, in_interval, integer_in, per_joint, physical, real_array
from .._validation import real as real_number
from .modes import MAX_MODES, MAX_RATIO, ClampedMassModes, RitzModes, clamped_mass_modes, servo_modes

__all__ = ["Link", "FlexibleArm", "ArmArrays"]

MODE_BOUNDARIES = ("payload", "carried", "servo")


def _gear_ratio(name, value):
    """A gear ratio: a real number whose magnitude lies in ``RANGES["gear_ratio"]`` (the sign reverses the drive)."""
    v = real_number(name, value)
    low, high = RANGES["gear_ratio"][:2]
    if not low <= abs(v) <= high:
        raise ValueError(f"{name} = {describe(value)} is out of range: must be nonzero and finite with |{name}| in "
                         f"[{low:g}, {high:g}] (a negative ratio is a reversing gearbox)")
    return v


@dataclass(frozen=True, kw_only=True)
class Link:
    """One flexible link, SI units.

    Parameters
    ----------
    length : float
        ``l_i`` (m), in [1e-3, 1e3].
    density : float
        Linear density ``rho_i`` (kg/m), in [1e-6, 1e5].
    rigidity : float
        Bending rigidity ``EI_i`` (N m^2), in [1e-6, 1e12].
    tip_mass : float
        Lumped mass ``m_i`` at the tip (joint ``i+1``, or the payload for the last link), kg, in [0, 1e6].
    tip_inertia : float
        Rotary inertia of that mass about the tip (kg m^2), in [0, 1e6].

    Notes
    -----
    The ranges (:data:`flexarm._validation.RANGES`) cover any real arm and keep every
    derived quantity inside float64; a value outside them is refused with a ``ValueError``
    naming the field and the range.
    """

    length: float
    density: float
    rigidity: float
    tip_mass: float = 0.0
    tip_inertia: float = 0.0

    def __post_init__(self):
        for name in ("length", "density", "rigidity", "tip_mass", "tip_inertia"):
            object.__setattr__(self, name, physical(name, getattr(self, name)))

    @property
    def mass(self) -> float:
        """Mass of the beam alone, ``rho l`` (kg)."""
        return self.density * self.length


def _finite_array(name: str, value) -> np.ndarray:
    """``value`` as a float array of real numbers (no strings, bools, NaN or infinities)."""
    arr = np.ascontiguousarray(real_array(name, value))
    # (for the short state vectors of the hot paths a Python loop is several times faster than the ufunc)
    finite = all(map(math.isfinite, arr.ravel().tolist())) if arr.size <= 64 else bool(np.isfinite(arr).all())
    if not finite:
        raise ValueError(f"{name} = {value!r} is out of range: every entry must be finite")
    return arr


def _finite_vector(name: str, value, size: int, what: str) -> np.ndarray:
    arr = _finite_array(name, value)
    if arr.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},) = {what}, got {arr.shape}")
    return arr


@dataclass(frozen=True)
class ArmArrays:
    """Arrays consumed by the compiled kernels (see :mod:`flexarm.model._kernels`)."""

    nmodes: np.ndarray
    off: np.ndarray
    length: np.ndarray
    c0: np.ndarray
    c1: np.ndarray
    c2: np.ndarray
    jtip: np.ndarray
    jhub: np.ndarray
    jrot: np.ndarray
    gear: np.ndarray
    v: np.ndarray
    sv: np.ndarray
    w: np.ndarray
    tip: np.ndarray
    slope: np.ndarray
    gravity: np.ndarray
    damping: np.ndarray
    stiff: np.ndarray
    fore2: np.ndarray
    fore3: np.ndarray
    fore4: np.ndarray

    def dynamics_args(self) -> tuple:
        """Arguments of :func:`mass_bias_k` after ``x, xd`` and before the outputs.

        The last three, ``fore2, fore3, fore4``, are the foreshortening integrals
        of ``geometric_nonlinearity=True`` (empty, first dimension 0, when it is off).
        """
        return (
            self.nmodes, self.off, self.length, self.c0, self.c1, self.c2, self.jtip, self.jhub,
            self.jrot, self.gear, self.v, self.sv, self.w, self.tip, self.slope, self.gravity, self.damping,
            self.fore2, self.fore3, self.fore4,
        )


class FlexibleArm:
    """Planar arm of ``n`` flexible links modelled with clamped-mass assumed modes.

    Parameters
    ----------
    links : sequence of Link
        The links from the base outwards (at least one).
    modes : int or sequence of int
        Assumed modes per link (1 to 50, :data:`flexarm.model.modes.MAX_MODES`); a sequence gives one count
        per link.  Each link's boundary load (tip mass and inertia, with ``"carried"`` everything
        outboard) must be at most 1e6 times its own mass ``rho l`` and inertia ``rho l^3``
        (:data:`flexarm.model.modes.MAX_RATIO`).
    damping_ratio : float
        Viscous modal damping ratio ``zeta`` in [0, 1): ``D = diag(2 zeta omega_ij m_ij)``
        with the clamped-mass mode's frequency and modal mass.
    mode_boundary : {"payload", "carried", "servo"}
        Boundary condition of the mode shapes.  ``"payload"`` (the paper's): link
        ``i``'s tip carries ``m_i`` and ``J_i`` only.  ``"carried"`` (De Luca &
        Siciliano 1991): link ``i``'s tip carries everything outboard of it
        (masses, hub and rotor inertias, and rotary inertia about the tip in the
        straight configuration, the outboard joints locked).  ``"servo"``: for control design with servoed joints,
        the first ``m - 1`` payload shapes and the static deflection under a tip
        moment, orthogonalised on the payload problem, on every link but the last
        (:func:`flexarm.model.modes.servo_modes`); with ``m >= 3`` it converges for
        free- and locked-joint frequencies alike (``docs/validation_exudyn.md``).
    hub_inertia : sequence of float, optional
        Hub inertia at each joint (kg m^2, in [0, 1e6]): a rigid body clamped to link
        ``i``'s root, turning with link ``i``'s base frame.
    rotor_inertia : sequence of float, optional
        Motor rotor inertia ``J_m`` at each joint (kg m^2, in [0, 1e3], default 0),
        about the motor shaft, the rotor mounted on the joint's carrier (link
        ``i-1``'s tip, the ground for joint 1) and driving the joint through
        the gearbox of ``gear_ratio``.
    gear_ratio : sequence of float, optional
        Gear ratio ``N`` at each joint (``|N|`` in [1e-3, 1e5]; default 1): motor
        rate relative to the carrier divided by the joint rate.  A negative
        ratio is a reversing gearbox; only the sign of the carrier coupling
        changes.  ``J_m N^2`` is the rotor inertia reflected to the joint.
    gravity : sequence of 2 floats, optional
        Gravity vector in the base frame (m/s^2, each component in [-1e3, 1e3]) for an arm in a vertical plane.
        Default: horizontal plane, no gravity (the paper's case).
    geometric_nonlinearity : bool
        Second-order foreshortening of every link (default False, the paper's
        model): a point at arc length ``s`` sits at ``(s - u(s), w(s))`` in its
        link frame with ``u(s) = 1/2 ∫_0^s (w')^2 ds``, for the link's own mass,
        its tip mass and everything outboard.  ``M`` and ``H`` are exact for that
        kinematics, so the centrifugal and axial-load (geometric) stiffening
        follow from it; energy is conserved.  ``docs/model.md``, "Foreshortening".

    Notes
    -----
    Generalised coordinates ``x = [theta_1..theta_n, q_11..q_1m, q_21.., ...]``.
    Modes are normalised to ``phi_ij(l_i) = 1``: ``q_ij`` is metres of tip
    deflection and the tip deflection of link ``i`` is ``sum_j q_ij``.
    """

    def __init__(
        self,
        links: Sequence[Link],
        modes: int | Sequence[int] = 2,
        damping_ratio: float = 0.0,
        mode_boundary: str = "payload",
        hub_inertia: Sequence[float] | None = None,
        gravity: Sequence[float] | None = None,
        rotor_inertia: Sequence[float] | None = None,
        gear_ratio: Sequence[float] | None = None,
        geometric_nonlinearity: bool = False,
    ):
        if isinstance(links, Link):
            links = [links]
        if isinstance(links, (str, bytes)) or not hasattr(links, "__iter__"):
            raise ValueError(f"links must be a sequence of flexarm.Link, got {type(links).__name__}")
        links = tuple(links)
        if len(links) < 1:
            raise ValueError("links must hold at least one Link, got 0")
        for i, link in enumerate(links):
            if not isinstance(link, Link):
                raise ValueError(f"links[{i}] must be a flexarm.Link, got {type(link).__name__}")
        n = len(links)
        counts = per_joint("modes", modes, n,
                           lambda name, v: integer_in(name, v, 1, MAX_MODES, "modes per link flexarm.model.modes resolves"))
        self.links = links
        self.modes = counts
        self.damping_ratio = in_interval("damping_ratio", damping_ratio, 0.0, 1.0)
        self.mode_boundary = choice("mode_boundary", mode_boundary, MODE_BOUNDARIES)
        self.hub_inertia = (0.0,) * n if hub_inertia is None else per_joint(
            "hub_inertia", hub_inertia, n, lambda name, v: physical(name, v, "hub_inertia"))
        self.rotor_inertia = (0.0,) * n if rotor_inertia is None else per_joint(
            "rotor_inertia", rotor_inertia, n, lambda name, v: physical(name, v, "rotor_inertia"))
        self.gear_ratio = (1.0,) * n if gear_ratio is None else per_joint("gear_ratio", gear_ratio, n, _gear_ratio)
        if not isinstance(geometric_nonlinearity, (bool, np.bool_)):
            raise TypeError(f"geometric_nonlinearity must be True or False, got {geometric_nonlinearity!r}")
        self.geometric_nonlinearity = bool(geometric_nonlinearity)
        if gravity is None:
            grav = (0.0, 0.0)
        else:
            if isinstance(gravity, (str, bytes)) or not isinstance(gravity, (Sequence, np.ndarray)):
                raise ValueError(f"gravity must be a sequence of 2 numbers (x, y in the base frame, m/s^2), got "
                                 f"{gravity!r}")
            grav = tuple(gravity)
            if len(grav) != 2:
                raise ValueError(f"gravity must have 2 entries (x, y in the base frame), got {len(grav)}")
            grav = tuple(physical(f"gravity[{i}]", g, "gravity") for i, g in enumerate(grav))
        self.gravity = grav
        self._check_boundary_loads()

    def _check_boundary_loads(self) -> None:
        """Each link's boundary load within what the clamped-mass modes support (before any work)."""
        for i, (link, (mass, inertia)) in enumerate(zip(self.links, self.boundary_conditions())):
            own_m, own_j = link.density * link.length, link.density * link.length**3
            for what, load, own, unit in (("mass", mass, own_m, "kg"), ("inertia", inertia, own_j, "kg m^2")):
                if load > MAX_RATIO * own:
                    field = f"links[{i}].tip_{what}"
                    carried = " (with everything outboard: mode_boundary='carried')" if self.mode_boundary == "carried" else ""
                    raise ValueError(
                        f"{field}: tip {what} {load:.4g} {unit}{carried} is {load / own:.3g} times the link's own "
                        f"{'rho l' if what == 'mass' else 'rho l^3'} = {own:.4g} {unit}: must be at most {MAX_RATIO:g} "
                        "times (clamped-mass modes, flexarm.model.modes 'Supported range')")

    # ------------------------------------------------------------------ basics
    def __repr__(self) -> str:
        return (
            f"FlexibleArm(links={list(self.links)!r}, modes={list(self.modes)!r}, damping_ratio={self.damping_ratio!r}, "
            f"mode_boundary={self.mode_boundary!r}, hub_inertia={list(self.hub_inertia)!r}, gravity={list(self.gravity)!r}, "
            f"rotor_inertia={list(self.rotor_inertia)!r}, gear_ratio={list(self.gear_ratio)!r}, "
            f"geometric_nonlinearity={self.geometric_nonlinearity!r})"
        )

    @property
    def n_joints(self) -> int:
        """Number of links/joints ``n``."""
        return len(self.links)

    @property
    def n_modes(self) -> int:
        """Total number of modal coordinates ``sum_i m_i``."""
        return int(sum(self.modes))

    @property
    def n_coordinates(self) -> int:
        """``N = n + sum_i m_i``."""
        return self.n_joints + self.n_modes

    def coordinate_labels(self) -> list[str]:
        """Names of the generalised coordinates: ``theta1..thetan, q11, q12, ...``."""
        labels = [f"theta{i + 1}" for i in range(self.n_joints)]
        for i, m in enumerate(self.modes):
            labels += [f"q{i + 1}{j + 1}" if m < 10 else f"q{i + 1}_{j + 1}" for j in range(m)]
        return labels

    def replace(self, **changes) -> "FlexibleArm":
        """A copy with some constructor arguments changed (``links``, ``modes``, ...)."""
        kwargs = dict(
            links=self.links, modes=self.modes, damping_ratio=self.damping_ratio,
            mode_boundary=self.mode_boundary, hub_inertia=self.hub_inertia, gravity=self.gravity,
            rotor_inertia=self.rotor_inertia, gear_ratio=self.gear_ratio,
            geometric_nonlinearity=self.geometric_nonlinearity,
        )
        kwargs.update(changes)
        return FlexibleArm(**kwargs)

    def with_payload_increase(self, increase: float) -> "FlexibleArm":
        """Add ``increase`` kg to every lumped tip mass (section 4.2: ``m_i = m_i0 + dM_p``)."""
        inc = physical("payload_increase", increase)
        return self.replace(links=[replace(link, tip_mass=link.tip_mass + inc) for link in self.links])

    def to_dict(self) -> dict:
        """Plain-data description (the TOML layout of :func:`flexarm.model.io.load_arm`).

        ``rotor_inertia`` and ``gear_ratio`` are written only for an arm with geared drives (any
        rotor inertia > 0 or ratio != 1), and ``geometric_nonlinearity`` only when it is on, so that
        other arms keep the description (and the sweep-store identities derived from it) they had
        before these options existed.
        """
        arm = {
            "modes": list(self.modes), "damping_ratio": self.damping_ratio, "mode_boundary": self.mode_boundary,
            "hub_inertia": list(self.hub_inertia), "gravity": list(self.gravity),
        }
        if any(j != 0.0 for j in self.rotor_inertia) or any(g != 1.0 for g in self.gear_ratio):
            arm.update(rotor_inertia=list(self.rotor_inertia), gear_ratio=list(self.gear_ratio))
        if self.geometric_nonlinearity:
            arm["geometric_nonlinearity"] = True
        return {
            "arm": arm,
            "link": [
                {"length": k.length, "density": k.density, "rigidity": k.rigidity, "tip_mass": k.tip_mass,
                 "tip_inertia": k.tip_inertia}
                for k in self.links
            ],
        }

    # ------------------------------------------------------------------ modes
    def reflected_inertia(self) -> tuple[float, ...]:
        """Rotor inertia reflected to each joint, ``J_m N^2`` (kg m^2)."""
        return tuple(j * g * g for j, g in zip(self.rotor_inertia, self.gear_ratio))

    def boundary_conditions(self, kind: str | None = None) -> list[tuple[float, float]]:
        """Tip mass and rotary inertia used as boundary condition of each link's modes.

        ``kind`` ("payload", "carried" or "servo") overrides the arm's ``mode_boundary``;
        for ``"servo"`` the modes are orthogonalised on the payload problem, whose
        loads are returned.  With ``"carried"`` the outboard arm is a rigid body in the
        straight configuration with its joints locked: a locked joint's rotor
        then turns with its carrier, so it counts with ``J_m`` (not ``J_m N^2``),
        like a hub inertia.
        """
        kind = self.mode_boundary if kind is None else choice("kind", kind, MODE_BOUNDARIES)
        if kind == "servo":
            kind = "payload"
        out = []
        n = self.n_joints
        for i, link in enumerate(self.links):
            mass, inertia = link.tip_mass, link.tip_inertia
            if kind == "carried":
                dist = 0.0  # distance from link i's tip to the root of link k (straight arm)
                for k in range(i + 1, n):
                    lk = self.links[k]
                    mass += lk.mass + lk.tip_mass
                    inertia += self.hub_inertia[k] + self.rotor_inertia[k] + lk.tip_inertia
                    inertia += lk.density * ((dist + lk.length) ** 3 - dist**3) / 3.0
                    inertia += lk.tip_mass * (dist + lk.length) ** 2
                    dist += lk.length
            out.append((mass, inertia))
        return out

    @cached_property
    def mode_shapes(self) -> tuple[ClampedMassModes | RitzModes, ...]:
        """Mode shapes of every link (:class:`flexarm.model.modes.ClampedMassModes`; ``RitzModes`` for "servo")."""
        if self.mode_boundary == "servo":
            n = self.n_joints
            return tuple(
                servo_modes(m, link.length, link.density, link.rigidity, bm, bj, tip_moment=i < n - 1)
                for i, (m, link, (bm, bj)) in enumerate(zip(self.modes, self.links, self.boundary_conditions()))
            )
        return tuple(
            clamped_mass_modes(m, link.length, link.density, link.rigidity, bm, bj)
            for m, link, (bm, bj) in zip(self.modes, self.links, self.boundary_conditions())
        )

    def mode_frequencies(self) -> list[np.ndarray]:
        """Clamped-mass mode frequencies of each link (rad/s), one array per link."""
        return [modes.frequencies.copy() for modes in self.mode_shapes]

    # ------------------------------------------------------------------ arrays
    @cached_property
    def arrays(self) -> ArmArrays:
        """Condensed modal integrals and parameters for the compiled kernels."""
        n = self.n_joints
        mmax = max(self.modes)
        N = self.n_coordinates
        nmodes = np.array(self.modes, dtype=np.int64)
        off = n + np.concatenate([[0], np.cumsum(nmodes)[:-1]]).astype(np.int64)
        length = np.array([k.length for k in self.links])
        rho = np.array([k.density for k in self.links])
        mt = np.array([k.tip_mass for k in self.links])
        c0 = rho * length + mt
        c1 = rho * length**2 / 2 + mt * length
        c2 = rho * length**3 / 3 + mt * length**2
        v = np.zeros((n, mmax))
        sv = np.zeros((n, mmax))
        w = np.zeros((n, mmax, mmax))
        tip = np.zeros((n, mmax))
        slope = np.zeros((n, mmax))
        damping = np.zeros(N)
        stiff = np.zeros((N, N))
        nf = n if self.geometric_nonlinearity else 0
        fore2 = np.zeros((nf, 3, mmax, mmax))
        fore3 = np.zeros((nf, mmax, mmax, mmax))
        fore4 = np.zeros((nf, mmax, mmax, mmax, mmax))
        for i, (modes, link) in enumerate(zip(self.mode_shapes, self.links)):
            m = modes.count
            g = modes.integrals()
            v[i, :m] = link.density * g["int_phi"] + link.tip_mass * g["tip"]
            sv[i, :m] = link.density * g["int_s_phi"] + link.tip_mass * link.length * g["tip"]
            w[i, :m, :m] = link.density * g["int_phi_phi"] + link.tip_mass * np.outer(g["tip"], g["tip"])
            tip[i, :m] = g["tip"]
            slope[i, :m] = g["tip_slope"]
            o = off[i]
            stiff[o:o + m, o:o + m] = link.rigidity * g["int_dd_dd"]
            damping[o:o + m] = 2.0 * self.damping_ratio * modes.frequencies * modes.modal_masses()
            if nf:
                f = modes.foreshortening_integrals()
                rho, mt, Gl = link.density, link.tip_mass, f["G_tip"]
                fore2[i, 0, :m, :m] = Gl
                fore2[i, 1, :m, :m] = rho * f["int_G"] + mt * Gl
                fore2[i, 2, :m, :m] = rho * f["int_s_G"] + mt * link.length * Gl
                fore3[i, :m, :m, :m] = rho * f["int_phi_G"] + mt * np.einsum("k,jl->kjl", g["tip"], Gl)
                fore4[i, :m, :m, :m, :m] = rho * f["int_G_G"] + mt * np.einsum("jk,lp->jklp", Gl, Gl)
        return ArmArrays(
            nmodes=nmodes, off=off, length=length, c0=c0, c1=c1, c2=c2,
            jtip=np.array([k.tip_inertia for k in self.links]), jhub=np.array(self.hub_inertia, dtype=float),
            jrot=np.array(self.rotor_inertia, dtype=float), gear=np.array(self.gear_ratio, dtype=float), v=v, sv=sv, w=w, tip=tip, slope=slope, gravity=np.array(self.gravity, dtype=float),
            damping=damping, stiff=stiff, fore2=fore2, fore3=fore3, fore4=fore4,
        )

    # ------------------------------------------------------------------ dynamics
    def _state(self, x, name="x") -> np.ndarray:
        return _finite_vector(name, x, self.n_coordinates, "[theta (n), q (sum m)]")

    def _mass_bias(self, x, xd):
        N = self.n_coordinates
        M = np.empty((N, N))
        H = np.empty(N)
        work = np.empty((_k.WORK_ROWS, N))
        _k.mass_bias_k(x, xd, *self.arrays.dynamics_args(), M, H, work)
        return M, H

    def mass_matrix(self, x) -> np.ndarray:
        """Mass matrix ``M(theta, q)`` of Eq. (1), (N, N), symmetric positive definite."""
        x = self._state(x)
        return self._mass_bias(x, np.zeros_like(x))[0]

    def bias_forces(self, x, xd) -> np.ndarray:
        """``H(theta, dtheta, q, dq)`` of Eq. (1), (N,): Coriolis, centrifugal, gravity and viscous damping.

        Everything in Eq. (1) except ``K q`` and ``tau``.
        """
        return self._mass_bias(self._state(x), self._state(xd, "xd"))[1]

    def stiffness_matrix(self) -> np.ndarray:
        """Stiffness ``K`` of Eq. (1) on the full coordinates (N, N), zero theta rows and columns."""
        return self.arrays.stiff.copy()

    def damping_matrix(self) -> np.ndarray:
        """Viscous modal damping ``D = diag(2 zeta omega_ij m_ij)`` on the full coordinates (N, N)."""
        return np.diag(self.arrays.damping)

    def rest_linearization(self, theta) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, M)`` of Eq. (1) linearised about rest at joint angles ``theta`` (``q = 0``).

        ``d/dt [x; xd] = A [x; xd] + B tau`` with ``A = [[0, I], [-M^-1 K, -M^-1 D]]``,
        ``B = [0; M^-1 [I; 0]]``: Coriolis and centrifugal forces are quadratic in the rates and
        vanish to first order at rest.  Only for a horizontal arm (no gravity), where rest is an
        equilibrium with zero torque; callers check that and the angles first.
        """
        N, n = self.n_coordinates, self.n_joints
        M = self.mass_matrix(self.configuration(theta))
        Minv = np.linalg.inv(M)
        A = np.zeros((2 * N, 2 * N))
        A[:N, N:] = np.eye(N)
        A[N:, :N] = -Minv @ self.stiffness_matrix()
        A[N:, N:] = -Minv @ self.damping_matrix()
        B = np.zeros((2 * N, n))
        B[N:] = Minv[:, :n]
        return A, B, M

    def accelerations(self, x, xd, tau) -> np.ndarray:
        """``xdd`` from ``M xdd + H + K x = [tau; 0]`` (Eq. 1), (N,)."""
        x = self._state(x)
        xd = self._state(xd, "xd")
        tau = _finite_vector("tau", tau, self.n_joints, "one torque per joint")
        N = self.n_coordinates
        out = np.empty(N)
        # the plant step of the simulator with a step of zero length (flexarm.model._kernels.accelerations_k)
        ok = _k.accelerations_through_step(
            x, xd, tau, self.arrays.dynamics_args(), self.arrays.stiff,
            (np.empty((N, N)), np.empty(N), np.empty(N), np.empty((N, N)), np.empty((_k.WORK_ROWS, N))), out,
        )
        if not ok:
            raise FloatingPointError("mass matrix is not positive definite at this state")
        return out

    def kinetic_energy(self, x, xd) -> float:
        """``T = xd^T M xd / 2`` (J)."""
        xd = self._state(xd, "xd")
        return 0.5 * float(xd @ self.mass_matrix(x) @ xd)

    def potential_energy(self, x) -> float:
        """Elastic plus gravitational potential ``V = q^T K q / 2 - g . sum ∫ p dm`` (J)."""
        x = self._state(x)
        a = self.arrays
        vg = _k.potential_gravity_k(x, a.nmodes, a.off, a.length, a.c0, a.c1, a.v, a.tip, a.slope, a.gravity, a.fore2)
        return 0.5 * float(x @ a.stiff @ x) + vg

    def energy(self, x, xd) -> float:
        """Total mechanical energy ``T + V`` (J)."""
        return self.kinetic_energy(x, xd) + self.potential_energy(x)

    def tip_positions(self, x) -> np.ndarray:
        """Position of the tip of every link in the base frame, (n, 2), m."""
        x = self._state(x)
        a = self.arrays
        out = np.empty((self.n_joints, 2))
        _k.tip_positions_k(x, a.nmodes, a.off, a.length, a.tip, a.slope, a.fore2, out)
        return out

    def end_effector(self, x) -> np.ndarray:
        """End-effector (payload) position, (2,), m."""
        return self.tip_positions(x)[-1]

    def tip_deflections(self, x) -> np.ndarray:
        """Tip deflection ``w_i(l_i) = sum_j q_ij`` of every link, (n,), m."""
        x = self._state(x)
        a = self.arrays
        return np.array([a.tip[i, : a.nmodes[i]] @ x[a.off[i]: a.off[i] + a.nmodes[i]] for i in range(self.n_joints)])

    def deflection(self, link: int, x, s) -> np.ndarray:
        """Deflection ``w_i(s)`` of link ``link`` (0-based) at positions ``s`` (m)."""
        x = self._state(x)
        if isinstance(link, (bool, np.bool_)) or not isinstance(link, (int, np.integer)) or not 0 <= link < self.n_joints:
            raise ValueError(f"link = {link!r} is not allowed: must be an integer in [0, {self.n_joints - 1}] (0-based)")
        s_arr = _finite_array("s", s)
        a = self.arrays
        o, m = a.off[link], a.nmodes[link]
        return x[o:o + m] @ self.mode_shapes[link].shape(s_arr)

    def configuration(self, theta) -> np.ndarray:
        """Full coordinate vector for joint angles ``theta`` and zero deflection."""
        theta = _finite_vector("theta", theta, self.n_joints, "one angle per joint")
        x = np.zeros(self.n_coordinates)
        x[: self.n_joints] = theta
        return x

    # ------------------------------------------------------------------ linear analysis
    def natural_frequencies(self, theta, joints: str = "free") -> np.ndarray:
        """Natural frequencies of the flexible motion at joint angles ``theta`` (rad/s, sorted).

        ``joints="free"``: ``sqrt(eig(N_qq K))`` with ``N = M^-1`` at ``q = 0``
        (section 2.2; zero joint torque, the joints move).  ``joints="locked"``:
        ``sqrt(eig(M_qq^-1 K))`` (joints clamped).  Solved as the symmetric
        generalised problem ``K z = omega^2 S z`` with ``S = N_qq^-1 = M_qq -
        M_qtheta M_thetatheta^-1 M_thetaq`` (free) or ``S = M_qq`` (locked).
        """
        import scipy.linalg

        choice("joints", joints, ("free", "locked"))
        M = self.mass_matrix(self.configuration(theta))
        n = self.n_joints
        Mtt, Mtq, Mqq = M[:n, :n], M[:n, n:], M[n:, n:]
        S = Mqq - Mtq.T @ np.linalg.solve(Mtt, Mtq) if joints == "free" else Mqq
        K = self.arrays.stiff[n:, n:]
        lam = scipy.linalg.eigh(K, S, eigvals_only=True)
        return np.sqrt(np.clip(np.sort(lam), 0.0, None))
