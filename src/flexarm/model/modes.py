"""[model] Clamped-mass mode shapes of an Euler-Bernoulli beam.

Each link of the arm is discretised by the assumed-modes method (section 2.1 of
Liu, Liu & Meng 2018, and their Refs. [1, 3, 4]) with the eigenfunctions of a
beam clamped at the joint and carrying, at its tip, a point mass ``M`` and a
rotary inertia ``J`` (the *clamped-mass* modes of De Luca & Siciliano 1991).

Beam equation and boundary conditions (``s`` along the link, ``w(s, t)`` the
transverse deflection)::

    EI w'''' + rho w_tt = 0,
    w(0) = w'(0) = 0,
    EI w''(l) = -J w_tt'(l),        EI w'''(l) = M w_tt(l).

With ``w = phi(s) exp(i omega t)`` and ``beta^4 = omega^2 rho / EI`` this gives
``phi'' (l) = J beta^4/rho phi'(l)`` and ``phi'''(l) = -M beta^4/rho phi(l)``.

Numerics
--------
The shape is written in the well-conditioned basis
``{exp(x (xi - 1)), exp(-x xi), cos(x xi), sin(x xi)}`` with ``xi = s/l`` and
``x = beta l``, so no ``cosh - sinh`` cancellation happens even for high modes.
The frequency equation is the determinant of the 4 x 4 boundary matrix in this
basis (rows scaled to be O(1)); its roots are bracketed by a scan and refined
with :func:`scipy.optimize.brentq`, so any number of modes is available without
tables.  Shapes are normalised so that ``phi(l) = 1``: the modal coordinate
``q_ij`` is then the tip deflection (m) contributed by mode ``j``.
Modal integrals are computed by composite Gauss-Legendre quadrature.

Supported range
---------------
At most :data:`MAX_MODES` = 50 modes per link (the 192-point quadrature keeps the
modal integrals orthogonal to ~1e-10 up to 60 modes) and tip-mass and tip-inertia
ratios ``M / (rho l)``, ``J / (rho l^3)`` of at most :data:`MAX_RATIO` = 1e6.  For
large ratios the lowest roots approach 0 as ``x_1^4 -> 3 rho l / M`` (the tip mass
on the cantilever's static stiffness ``3 EI / l^3``); at the limit the two lowest
roots of the worst case (both ratios 1e6) are 0.0298 and 0.0625, still above the
scan's start (1e-3) and farther apart than its step (0.02), so no root is missed.
Larger ratios are refused (a payload a million times the beam's mass is a rigid
pendulum, not a flexible link).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .._validation import integer_in, nonnegative, physical

__all__ = ["ClampedMassModes", "RitzModes", "TipMomentShape", "clamped_mass_roots", "clamped_mass_modes", "servo_modes",
           "MAX_MODES", "MAX_RATIO"]

#: Most modes per link (see "Supported range" above).
MAX_MODES = 50
#: Largest tip-mass ratio ``M / (rho l)`` and tip-inertia ratio ``J / (rho l^3)``.
MAX_RATIO = 1e6

_SCAN_STEP = 0.02
_QUAD_PANELS = 8
_QUAD_POINTS = 24


def _boundary_matrices(x, mass_ratio: float, inertia_ratio: float) -> np.ndarray:
    """Scaled boundary-condition matrices of the clamped-mass beam at the points ``x = beta l`` (an array; the
    matrices stacked, ``x.size`` x 4 x 4).

    ``mass_ratio = M / (rho l)`` and ``inertia_ratio = J / (rho l^3)``.
    Rows: ``phi(0)``, ``phi'(0)/beta``, ``phi''(l)/beta^2 - j x^3 phi'(l)/beta``
    and ``phi'''(l)/beta^3 + mu x phi(l)``, the last two divided by
    ``1 + j x^3`` and ``1 + mu x`` so that every entry is O(1).
    """
    x = np.asarray(x, dtype=float)
    ex = np.exp(-x)
    c, s = np.cos(x), np.sin(x)
    jx3 = inertia_ratio * x**3
    mx = mass_ratio * x
    one, zero = np.ones_like(x), np.zeros_like(x)
    out = np.empty((x.size, 4, 4))
    out[:, 0] = np.stack([ex, one, one, zero], axis=-1)
    out[:, 1] = np.stack([ex, -one, zero, one], axis=-1)
    out[:, 2] = np.stack([1.0 - jx3, ex * (1.0 + jx3), -c + jx3 * s, -s - jx3 * c], axis=-1) / (1.0 + jx3)[:, None]
    out[:, 3] = np.stack([1.0 + mx, ex * (-1.0 + mx), s + mx * c, -c + mx * s], axis=-1) / (1.0 + mx)[:, None]
    return out


def _boundary_matrix(x: float, mass_ratio: float, inertia_ratio: float) -> np.ndarray:
    """The boundary matrix at one point ``x`` (:func:`_boundary_matrices`)."""
    return _boundary_matrices(np.array([x], dtype=float), mass_ratio, inertia_ratio)[0]


def _frequency_function(x: float, mass_ratio: float, inertia_ratio: float) -> float:
    return float(np.linalg.det(_boundary_matrix(x, mass_ratio, inertia_ratio)))


#: Scan points evaluated at once by :func:`clamped_mass_roots` (one batched determinant per block).
_SCAN_BLOCK = 128


def clamped_mass_roots(count: int, mass_ratio: float = 0.0, inertia_ratio: float = 0.0) -> np.ndarray:
    """First ``count`` roots ``beta_j l`` of the clamped-mass frequency equation.

    Parameters
    ----------
    count : int
        Number of roots (modes), >= 1.
    mass_ratio : float
        Tip mass over beam mass, ``M / (rho l)`` (>= 0).
    inertia_ratio : float
        Tip rotary inertia over ``rho l^3`` (>= 0).

    Returns
    -------
    numpy.ndarray
        Increasing roots ``x_j = beta_j l``; ``omega_j = x_j^2 sqrt(EI / (rho l^4))``.

    Notes
    -----
    For ``M = J = 0`` this is the cantilever equation ``1 + cos x cosh x = 0``
    (roots 1.87510, 4.69409, 7.85476, ...).  Roots are bracketed by a sign scan
    with step 0.02 (consecutive roots are more than ``pi/2`` apart for this
    Sturm-Liouville problem; the determinants of a block of 128 scan points in
    one batched call, the same values as one by one) and refined with Brent's
    method to 1e-14.
    """
    from scipy.optimize import brentq

    count = integer_in("count", count, 1, MAX_MODES, "modes per link the modal quadrature resolves")
    mass_ratio = _ratio("mass_ratio", mass_ratio)
    inertia_ratio = _ratio("inertia_ratio", inertia_ratio)
    roots: list[float] = []
    a = 1e-3
    fa = _frequency_function(a, mass_ratio, inertia_ratio)
    while len(roots) < count:
        # the next block of scan points a + step, a + 2 step, ... (added one after the other, as a loop would) and
        # their determinants in one call
        xs = np.add.accumulate(np.concatenate([[a], np.full(_SCAN_BLOCK, _SCAN_STEP)]))[1:]
        fs = np.linalg.det(_boundary_matrices(xs, mass_ratio, inertia_ratio))
        for b, fb in zip(xs.tolist(), fs.tolist()):
            if fa == 0.0:
                roots.append(a)
            elif fa * fb < 0.0:
                roots.append(brentq(_frequency_function, a, b, args=(mass_ratio, inertia_ratio), xtol=1e-14,
                                    rtol=1e-15))
            a, fa = b, fb
            if len(roots) == count:
                break
        if a > 10.0 * (count + 2) * np.pi:  # pragma: no cover - cannot happen for a physical beam
            raise RuntimeError("clamped-mass frequency equation: roots not found")
    return np.array(roots)


def _ratio(name: str, value) -> float:
    v = nonnegative(name, value)
    if v > MAX_RATIO:
        raise ValueError(f"{name} = {value!r} is out of range: must be in [0, {MAX_RATIO:g}] (a tip load over "
                         f"{MAX_RATIO:g} times the beam's is a rigid pendulum; flexarm.model.modes, 'Supported range')")
    return v


def _basis(x: float, xi: np.ndarray, order: int) -> np.ndarray:
    """Basis functions and their ``order``-th xi-derivatives divided by x**order: (4, len(xi))."""
    e1 = np.exp(x * (xi - 1.0))
    e2 = np.exp(-x * xi) * (-1.0) ** order
    k = order % 4
    cx, sx = np.cos(x * xi), np.sin(x * xi)
    cos_d = [cx, -sx, -cx, sx][k]
    sin_d = [sx, cx, -sx, -cx][k]
    return np.array([e1, e2, cos_d, sin_d])


class _ModeSet:
    """Quadrature, modal integrals and modal masses shared by every mode set (needs ``shape``)."""

    def quadrature(self) -> tuple[np.ndarray, np.ndarray]:
        """Composite Gauss-Legendre nodes and weights on ``[0, l]``."""
        return _quadrature(self.length)

    def integrals(self) -> dict[str, np.ndarray]:
        """Modal integrals over the beam alone (no tip mass), by Gauss quadrature.

        Returns a dict with ``int_phi`` = ∫phi ds, ``int_s_phi`` = ∫ s phi ds,
        ``int_phi_phi`` = ∫ phi phi^T ds, ``int_dd_dd`` = ∫ phi'' phi''^T ds,
        ``tip`` = phi(l), ``tip_slope`` = phi'(l).
        """
        s, w = self.quadrature()
        phi = self.shape(s)
        dd = self.shape(s, 2)
        return {
            "int_phi": phi @ w,
            "int_s_phi": phi @ (w * s),
            "int_phi_phi": (phi * w) @ phi.T,
            "int_dd_dd": (dd * w) @ dd.T,
            "tip": self.shape(np.array([self.length]))[:, 0],
            "tip_slope": self.shape(np.array([self.length]), 1)[:, 0],
        }

    def slope_products(self, s: np.ndarray) -> np.ndarray:
        """``G(s) = ∫_0^s phi'(t) phi'(t)^T dt`` at the quadrature nodes ``s`` of :meth:`quadrature`, (m, m, len(s)).

        The foreshortening of the link is ``u(s) = q^T G(s) q / 2`` (``docs/model.md``,
        "Foreshortening").  Composite rule: the whole panels before the node, plus
        the panel's 24-point Gauss rule mapped onto ``[panel start, s]``.
        """
        s = np.asarray(s, dtype=float)
        nodes, w = self.quadrature()
        if s.shape != nodes.shape or np.any(s != nodes):
            raise ValueError("slope_products is defined at the nodes of quadrature() only")
        m = self.count
        h = self.length / _QUAD_PANELS
        panel = np.minimum((s / h).astype(int), _QUAD_PANELS - 1)
        start = panel * h
        d1 = self.shape(s, 1)
        whole = np.einsum("jn,kn,n->jkn", d1, d1, w).reshape(m, m, _QUAD_PANELS, _QUAD_POINTS).sum(axis=3)
        before = np.concatenate([np.zeros((m, m, 1)), np.cumsum(whole, axis=2)[:, :, :-1]], axis=2)
        xg, wg = np.polynomial.legendre.leggauss(_QUAD_POINTS)
        sub = start[:, None] + (s - start)[:, None] * 0.5 * (xg[None, :] + 1.0)
        wsub = (s - start)[:, None] * 0.5 * wg[None, :]
        d1s = self.shape(sub.ravel(), 1).reshape(m, s.size, _QUAD_POINTS)
        return before[:, :, panel] + np.einsum("jnr,knr,nr->jkn", d1s, d1s, wsub)

    def foreshortening_integrals(self) -> dict[str, np.ndarray]:
        """Integrals of the foreshortening ``u(s) = q^T G(s) q / 2`` over the beam alone (no tip mass).

        ``G_tip`` = ``G(l)`` (m, m); ``int_G`` = ∫ G ds = ∫ (l - t) phi' phi'^T dt and
        ``int_s_G`` = ∫ s G ds = ∫ (l^2 - t^2)/2 phi' phi'^T dt (orders of
        integration swapped: single integrals); ``int_phi_G`` (m, m, m), entry
        ``[k, j, l]`` = ∫ phi_k G_jl ds; ``int_G_G`` (m, m, m, m), entry ``[j, k, l, p]``
        = ∫ G_jk G_lp ds (with :meth:`slope_products`).  Used by
        :attr:`flexarm.FlexibleArm.arrays` for ``geometric_nonlinearity=True``.
        """
        s, w = self.quadrature()
        length = self.length
        d1 = self.shape(s, 1)
        phi = self.shape(s)
        G = self.slope_products(s)
        return {
            "G_tip": (d1 * w) @ d1.T,
            "int_G": (d1 * (w * (length - s))) @ d1.T,
            "int_s_G": (d1 * (w * 0.5 * (length**2 - s**2))) @ d1.T,
            "int_phi_G": np.einsum("kn,jln,n->kjl", phi, G, w),
            "int_G_G": np.einsum("jkn,lpn,n->jklp", G, G, w),
        }

    def modal_masses(self) -> np.ndarray:
        """Modal masses of the boundary-value problem the modes solve (kg).

        ``m_j = rho ∫ phi_j^2 ds + M phi_j(l)^2 + J phi_j'(l)^2``; with it the
        modal stiffness is ``omega_j^2 m_j = EI ∫ (phi_j'')^2 ds``.
        """
        g = self.integrals()
        return (
            self.density * np.diag(g["int_phi_phi"])
            + self.boundary_mass * g["tip"] ** 2
            + self.boundary_inertia * g["tip_slope"] ** 2
        )


@dataclass(frozen=True)
class ClampedMassModes(_ModeSet):
    """Clamped-mass mode shapes of one link, normalised to ``phi_j(l) = 1``.

    Attributes
    ----------
    length, density, rigidity : float
        ``l`` (m), ``rho`` (kg/m) and ``EI`` (N m^2) of the link.
    boundary_mass, boundary_inertia : float
        Tip mass ``M`` (kg) and rotary inertia ``J`` (kg m^2) used as boundary
        condition of the eigenproblem.
    roots : numpy.ndarray
        ``beta_j l`` for each mode.
    coefficients : numpy.ndarray
        ``(m, 4)`` coefficients of each shape in the basis
        ``exp(x(xi-1)), exp(-x xi), cos(x xi), sin(x xi)``.
    """

    length: float
    density: float
    rigidity: float
    boundary_mass: float
    boundary_inertia: float
    roots: np.ndarray
    coefficients: np.ndarray

    @property
    def count(self) -> int:
        return len(self.roots)

    @property
    def frequencies(self) -> np.ndarray:
        """Natural frequencies ``omega_j = (beta_j l)^2 sqrt(EI / (rho l^4))`` in rad/s."""
        return self.roots**2 * np.sqrt(self.rigidity / (self.density * self.length**4))

    def shape(self, s: np.ndarray, derivative: int = 0) -> np.ndarray:
        """``d^k phi_j / ds^k`` at positions ``s`` (m): array ``(m, len(s))``."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        xi = s / self.length
        out = np.empty((self.count, s.size))
        for j, (x, c) in enumerate(zip(self.roots, self.coefficients)):
            out[j] = c @ _basis(x, xi, derivative) * (x / self.length) ** derivative
        return out


@functools.lru_cache(maxsize=4)
def _gauss_legendre(points: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on ``[-1, 1]`` (NumPy's ``leggauss``), computed once per order (read-only)."""
    xg, wg = np.polynomial.legendre.leggauss(points)
    xg.flags.writeable = False
    wg.flags.writeable = False
    return xg, wg


def _quadrature(length: float) -> tuple[np.ndarray, np.ndarray]:
    xg, wg = _gauss_legendre(_QUAD_POINTS)
    h = length / _QUAD_PANELS
    starts = np.arange(_QUAD_PANELS) * h
    s = (starts[:, None] + 0.5 * h * (xg[None, :] + 1.0)).ravel()
    w = np.tile(0.5 * h * wg, _QUAD_PANELS)
    return s, w


def clamped_mass_modes(
    count: int, length: float, density: float, rigidity: float, boundary_mass: float = 0.0, boundary_inertia: float = 0.0
) -> ClampedMassModes:
    """Compute ``count`` clamped-mass modes of a link, normalised to unit tip deflection.

    Parameters
    ----------
    count : int
        Number of modes.
    length, density, rigidity : float
        ``l`` (m), ``rho`` (kg/m), ``EI`` (N m^2).
    boundary_mass, boundary_inertia : float
        Tip mass and rotary inertia of the boundary condition.

    Raises
    ------
    ValueError
        A parameter outside its physical range (:data:`flexarm._validation.RANGES`)
        or tip ratios above :data:`MAX_RATIO`.
    """
    length = physical("length", length)
    density = physical("density", density)
    rigidity = physical("rigidity", rigidity)
    boundary_mass = nonnegative("boundary_mass", boundary_mass)
    boundary_inertia = nonnegative("boundary_inertia", boundary_inertia)
    mass_ratio = boundary_mass / (density * length)
    inertia_ratio = boundary_inertia / (density * length**3)
    if mass_ratio > MAX_RATIO or inertia_ratio > MAX_RATIO:
        raise ValueError(
            f"boundary_mass / (density * length) = {mass_ratio:.3g} and boundary_inertia / (density * length^3) = "
            f"{inertia_ratio:.3g}: each must be at most {MAX_RATIO:g} (flexarm.model.modes, 'Supported range')")
    roots = clamped_mass_roots(count, mass_ratio, inertia_ratio)
    coeffs = np.empty((count, 4))
    for j, x in enumerate(roots):
        _, _, vt = np.linalg.svd(_boundary_matrix(x, mass_ratio, inertia_ratio))
        c = vt[-1]
        tip = c @ _basis(x, np.array([1.0]), 0)[:, 0]
        if abs(tip) < 1e-12:  # pragma: no cover - only for an infinite tip mass
            raise ValueError("mode shape has a node at the tip; cannot normalise phi(l) = 1")
        coeffs[j] = c / tip
    return ClampedMassModes(
        length=float(length),
        density=float(density),
        rigidity=float(rigidity),
        boundary_mass=float(boundary_mass),
        boundary_inertia=float(boundary_inertia),
        roots=roots,
        coefficients=coeffs,
    )


@dataclass(frozen=True)
class RitzModes(_ModeSet):
    """Mode shapes that are Ritz vectors of one boundary problem in the span of other shapes.

    ``phi_j = sum_k T_jk psi_k`` with ``psi`` the shapes of ``bases`` (stacked);
    ``T`` makes the ``phi_j`` orthogonal in the stiffness ``EI ∫ phi'' phi''`` and
    in the mass ``rho ∫ phi phi + M phi(l) phi(l) + J phi'(l) phi'(l)`` of the
    clamped beam with tip mass ``M = boundary_mass`` and inertia ``J =
    boundary_inertia``, and normalises them to ``phi_j(l) = 1``.  The interface
    (``count``, ``frequencies``, ``shape``, ``integrals``, ``modal_masses``) is
    that of :class:`ClampedMassModes`.

    Attributes
    ----------
    length, density, rigidity, boundary_mass, boundary_inertia : float
        As :class:`ClampedMassModes`.
    bases : tuple of ClampedMassModes
        The shapes spanning the subspace.
    transform : numpy.ndarray
        ``(m, sum of the bases' counts)`` matrix ``T``.
    ritz_frequencies : numpy.ndarray
        Ritz values ``omega_j`` (rad/s) of the boundary problem in that span.
    """

    length: float
    density: float
    rigidity: float
    boundary_mass: float
    boundary_inertia: float
    bases: tuple
    transform: np.ndarray
    ritz_frequencies: np.ndarray

    @property
    def count(self) -> int:
        return self.transform.shape[0]

    @property
    def frequencies(self) -> np.ndarray:
        """Ritz frequencies ``omega_j`` (rad/s) of the boundary problem in the span (upper bounds of its own)."""
        return self.ritz_frequencies.copy()

    def shape(self, s: np.ndarray, derivative: int = 0) -> np.ndarray:
        """``d^k phi_j / ds^k`` at positions ``s`` (m): array ``(m, len(s))``."""
        return self.transform @ np.vstack([b.shape(s, derivative) for b in self.bases])


@dataclass(frozen=True)
class TipMomentShape:
    """Static deflection of a clamped beam under a bending moment at its tip, ``psi(s) = (s / l)^2``.

    Constant curvature ``2 / l^2``, normalised to ``psi(l) = 1`` (one shape, ``count = 1``).
    """

    length: float

    @property
    def count(self) -> int:
        return 1

    def shape(self, s: np.ndarray, derivative: int = 0) -> np.ndarray:
        """``d^k psi / ds^k`` at positions ``s`` (m): array ``(1, len(s))``."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        l2 = self.length**2
        values = [s**2 / l2, 2.0 * s / l2, np.full_like(s, 2.0 / l2)]
        return (values[derivative] if derivative < 3 else np.zeros_like(s))[None, :]


def servo_modes(
    count: int, length: float, density: float, rigidity: float, boundary_mass: float = 0.0,
    boundary_inertia: float = 0.0, tip_moment: bool = True,
) -> ClampedMassModes | RitzModes:
    """Mode shapes for links whose outboard joint is servoed: clamped-mass shapes plus a tip-moment shape.

    The span of the first ``count - 1`` clamped-mass modes with tip load
    ``(M, J) = (boundary_mass, boundary_inertia)`` and of the static deflection
    under a tip moment (:class:`TipMomentShape`), orthogonalised as Ritz vectors
    of that clamped-mass problem (:class:`RitzModes`).  Clamped-mass shapes with
    ``J = 0`` all have ``phi''(l) = 0``: no combination carries the bending moment
    that a locked (servoed) outboard joint puts on the link's tip, so the
    locked-joint frequencies converge only like ``1/m`` (``docs/validation_fe.md``);
    the tip-moment shape adds exactly that deformation (a residual-flexibility
    or attachment shape, as in component mode synthesis) while the clamped-mass
    shapes keep representing the free joint (``docs/validation_exudyn.md``).

    Parameters
    ----------
    count : int
        Number of shapes, >= 1; with ``count == 1`` or ``tip_moment=False`` (a
        link with nothing outboard) the clamped-mass shapes are returned.
    length, density, rigidity : float
        ``l`` (m), ``rho`` (kg/m), ``EI`` (N m^2).
    boundary_mass, boundary_inertia : float
        Tip mass (kg) and rotary inertia (kg m^2) of the clamped-mass problem.
    tip_moment : bool
        Add the tip-moment shape.
    """
    from scipy.linalg import eigh

    if int(count) != count or count < 1:
        raise ValueError(f"count must be an integer >= 1, got {count!r}")
    if count == 1 or not tip_moment:
        return clamped_mass_modes(count, length, density, rigidity, boundary_mass, boundary_inertia)
    pm, pj = float(boundary_mass), float(boundary_inertia)
    bases = (clamped_mass_modes(int(count) - 1, length, density, rigidity, pm, pj), TipMomentShape(float(length)))
    s, w = _quadrature(length)
    psi = np.vstack([b.shape(s) for b in bases])
    dd = np.vstack([b.shape(s, 2) for b in bases])
    end = np.array([float(length)])
    tip = np.concatenate([b.shape(end)[:, 0] for b in bases])
    slope = np.concatenate([b.shape(end, 1)[:, 0] for b in bases])
    K = rigidity * (dd * w) @ dd.T
    M = density * (psi * w) @ psi.T + pm * np.outer(tip, tip) + pj * np.outer(slope, slope)
    lam, vec = eigh(K, M)
    T = vec.T / (vec.T @ tip)[:, None]
    return RitzModes(
        length=float(length), density=float(density), rigidity=float(rigidity), boundary_mass=pm,
        boundary_inertia=pj, bases=bases, transform=T, ritz_frequencies=np.sqrt(np.clip(lam, 0.0, None)),
    )
