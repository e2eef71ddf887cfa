"""Independent finite-element reference model of a planar chain of flexible links.

This module deliberately shares NO code with :mod:`flexarm`.  It discretises
each link with 2-D Euler-Bernoulli frame elements (nodal DOFs u, v, rotation;
linear axial + cubic Hermite bending shape functions, consistent mass matrices
including the axial mass) rotated into global axes by each link's undeformed
orientation.  The links are made practically inextensible with a large axial
stiffness.  Two variants are provided:

* ``axial_factor=F`` (finite): a penalty ``EA = F * EI / l**2`` per link (the
  plain "large EA" frame model); the frequencies converge to the inextensible
  limit like 1/F (for liu2018 at theta_2 = 1.2 the largest relative shift of
  the first four frequencies is 5e-4 at F = 1e5, 5e-6 at F = 1e7, 5e-8 at
  F = 1e9; at theta_2 = 0 the axial DOFs decouple and F has no effect);
* ``axial_factor=None`` (default): the EA -> infinity limit taken exactly, by
  restricting K and M to the null space of the element elongations
  (``(u2 - u1) . t = 0`` per element).  This is what the validation uses: it
  is exactly the limit of the penalty model, with no EA-dependent error.

Eigenvalues are computed with ``scipy.linalg.eigh`` and then refined as
Rayleigh quotients evaluated through the element curvatures (see
:func:`fe_eigenvalues`), which brings the round-off from ~1e-7 down to
~1e-10 relative.

Joint modelling
---------------
* joint 1: translations fixed to ground; rotation free (``"free"``) or fixed
  (``"locked"``);
* joint i+1: the tip node of link i and the root node of link i+1 share their
  translations; their rotations are independent (``"free"``, a frictionless
  hinge) or one shared DOF (``"locked"``, a weld);
* the links are clamped to their hubs, i.e. the root cross-section of link i
  *is* the rotation DOF of joint i's hub.

Lumped quantities: ``m_i`` on the translations of the tip node of link i,
``J_i`` on the tip rotation DOF of link i, ``Jh_i`` on the root rotation DOF of
link i.  Geared drives (optional): the rotor of joint i (inertia ``Jm_i``,
gear ratio ``N_i``) sits on the carrier, the tip rotation DOF of link i-1 (the
ground for joint 1), and turns at ``omega_carrier + N_i (omega_root,i -
omega_carrier)``: it adds ``Jm_i r r^T`` to M with ``r`` the row of that rate
in the absolute nodal rotations (when welded, root and carrier are one DOF and
the rotor turns with it).  The system is linearised about the resting, undeformed configuration
(no prestress, no gravity), which for a frame model is just the linear FE
model in the rotated geometry.

Since the consistent-mass FE model is itself a Rayleigh-Ritz method, its
frequencies converge to the exact Euler-Bernoulli ones from above with
error O(h^4) (observed order ~4, see ``tests/test_fe_validation.py``).

Run ``python tests/fe_reference.py`` to print the markdown validation table
(assumed-modes flexarm model vs this FE model) used in docs/validation_fe.md.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

__all__ = [
    "fe_matrices",
    "fe_eigenvalues",
    "fe_frequencies",
    "fe_frequencies_with_error",
    "element_matrices",
    "validation_table",
    "elastic_frequencies",
    "LIU2018",
    "fe_convergence_table",
    "summary_table",
    "flexarm_arm",
    "arm_fe_frequencies",
    "ARM3",
    "ARMS",
    "CONFIGS",
]


# --------------------------------------------------------------------------- #
# element level
# --------------------------------------------------------------------------- #
def element_matrices(L, rho, EI, EA):
    """Local 6x6 stiffness and consistent mass of a 2-D frame element.

    DOF order: (u1, v1, r1, u2, v2, r2) in the element's local axes
    (u along the element, v transverse, r rotation).
    """
    k = np.zeros((6, 6))
    m = np.zeros((6, 6))
    # axial (linear shape functions)
    ax = [0, 3]
    k[np.ix_(ax, ax)] = EA / L * np.array([[1.0, -1.0], [-1.0, 1.0]])
    m[np.ix_(ax, ax)] = rho * L / 6.0 * np.array([[2.0, 1.0], [1.0, 2.0]])
    # bending (cubic Hermite)
    b = [1, 2, 4, 5]
    L2 = L * L
    k[np.ix_(b, b)] = EI / L**3 * np.array(
        [
            [12.0, 6 * L, -12.0, 6 * L],
            [6 * L, 4 * L2, -6 * L, 2 * L2],
            [-12.0, -6 * L, 12.0, -6 * L],
            [6 * L, 2 * L2, -6 * L, 4 * L2],
        ]
    )
    m[np.ix_(b, b)] = rho * L / 420.0 * np.array(
        [
            [156.0, 22 * L, 54.0, -13 * L],
            [22 * L, 4 * L2, 13 * L, -3 * L2],
            [54.0, 13 * L, 156.0, -22 * L],
            [-13 * L, -3 * L2, -22 * L, 4 * L2],
        ]
    )
    return k, m


def _rotation(phi):
    """T such that d_local = T @ d_global for one 6-DOF frame element."""
    c, s = np.cos(phi), np.sin(phi)
    r = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    T = np.zeros((6, 6))
    T[:3, :3] = r
    T[3:, 3:] = r
    return T


# --------------------------------------------------------------------------- #
# assembly
# --------------------------------------------------------------------------- #
def _as_array(x, n, name):
    if x is None:
        return np.zeros(n)
    a = np.asarray(x, dtype=float).reshape(-1)
    if a.size == 1 and n > 1:
        a = np.full(n, float(a[0]))
    if a.size != n:
        raise ValueError(f"{name}: expected {n} values, got {a.size}")
    return a


def fe_matrices(
    lengths,
    densities,
    rigidities,
    tip_masses=None,
    tip_inertias=None,
    hub_inertias=None,
    theta=None,
    joints="free",
    elements_per_link=40,
    axial_factor=None,
    return_strain=False,
    rotor_inertias=None,
    gear_ratios=None,
):
    """Assemble the reduced (boundary conditions applied) global K and M.

    Returns ``(K, M)`` as dense symmetric arrays (and, with
    ``return_strain=True``, also S with K = S^T S, S x being the element
    curvature/elongation "strains" of x).
    """
    lengths = np.asarray(lengths, dtype=float).reshape(-1)
    n = lengths.size
    rho = _as_array(densities, n, "densities")
    EI = _as_array(rigidities, n, "rigidities")
    mt = _as_array(tip_masses, n, "tip_masses")
    Jt = _as_array(tip_inertias, n, "tip_inertias")
    Jh = _as_array(hub_inertias, n, "hub_inertias")
    th = _as_array(theta, n, "theta")
    Jm = _as_array(rotor_inertias, n, "rotor_inertias")
    Ng = np.ones(n) if gear_ratios is None else _as_array(gear_ratios, n, "gear_ratios")
    if joints not in ("free", "locked"):
        raise ValueError("joints must be 'free' or 'locked'")
    ne = int(elements_per_link)
    if ne < 1:
        raise ValueError("elements_per_link must be >= 1")
    locked = joints == "locked"

    # translation "points": link i node k -> i*ne + k (joints shared)
    n_pts = n * ne + 1
    # rotation DOFs: free -> each link owns ne+1 rotations; locked -> shared
    n_rot = n * ne + 1 if locked else n * (ne + 1)

    def pt(i, k):
        return i * ne + k

    def rot(i, k):
        return i * ne + k if locked else i * (ne + 1) + k

    ndof = 2 * n_pts + n_rot

    def dofs(i, k):
        p = pt(i, k)
        return [2 * p, 2 * p + 1, 2 * n_pts + rot(i, k)]

    K = np.zeros((ndof, ndof))
    M = np.zeros((ndof, ndof))
    C = np.zeros((n * ne, ndof))  # one axial-elongation row per element
    ka = np.zeros(n * ne)  # EA / h of each element
    S = np.zeros((2 * n * ne, ndof))  # bending "strain" rows, K_bending = S^T S
    phi = np.cumsum(th)  # absolute orientation of each (undeformed) link
    for i in range(n):
        h = lengths[i] / ne
        # bending + axial *mass*; the axial stiffness is added below, either as
        # a penalty EA/h * (elongation)^2 or as an exact constraint
        kl, ml = element_matrices(h, rho[i], EI[i], 0.0)
        T = _rotation(phi[i])
        kg = T.T @ kl @ T
        mg = T.T @ ml @ T
        c, s = np.cos(phi[i]), np.sin(phi[i])
        # end curvatures of the cubic element (local v = -s u + c v, global):
        # k1 = (6 (v2 - v1)/h - 4 r1 - 2 r2)/h,  k2 = (-6 (v2 - v1)/h + 2 r1 + 4 r2)/h
        # and int EI k^2 = EI h/3 (k1^2 + k1 k2 + k2^2) = (a^2 + b^2) with
        # a = sqrt(EI h/3) (k1 + k2/2), b = sqrt(EI h/3) sqrt(3/4) k2
        dv = np.array([s, -c, 0.0, -s, c, 0.0]) / h  # (v2 - v1)/h in local axes
        r1 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
        r2 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
        k1 = (6.0 * dv - 4.0 * r1 - 2.0 * r2) / h
        k2 = (-6.0 * dv + 2.0 * r1 + 4.0 * r2) / h
        sq = np.sqrt(EI[i] * h / 3.0)
        for e in range(ne):
            idx = dofs(i, e) + dofs(i, e + 1)
            K[np.ix_(idx, idx)] += kg
            M[np.ix_(idx, idx)] += mg
            row = i * ne + e
            # elongation = (u2 - u1) . t  (t = link tangent)
            C[row, idx] = [-c, -s, 0.0, c, s, 0.0]
            ka[row] = (np.inf if axial_factor is None else axial_factor * EI[i] / lengths[i] ** 2) / h
            S[2 * row, idx] = sq * (k1 + 0.5 * k2)
            S[2 * row + 1, idx] = sq * np.sqrt(0.75) * k2
        # lumped quantities
        u, v, r_tip = dofs(i, ne)
        M[u, u] += mt[i]
        M[v, v] += mt[i]
        M[r_tip, r_tip] += Jt[i]
        r_root = dofs(i, 0)[2]
        M[r_root, r_root] += Jh[i]
        # rotor of joint i: rate = omega_carrier + N (omega_root - omega_carrier)
        rate = np.zeros(ndof)
        rate[r_root] += Ng[i]
        if i > 0:
            rate[dofs(i - 1, ne)[2]] += 1.0 - Ng[i]
        M += Jm[i] * np.outer(rate, rate)

    fixed = [0, 1]  # joint 1 translations
    if locked:
        fixed.append(2 * n_pts + rot(0, 0))
    keep = np.setdiff1d(np.arange(ndof), fixed)
    K = K[np.ix_(keep, keep)]
    M = M[np.ix_(keep, keep)]
    C = C[:, keep]
    S = S[:, keep]
    if axial_factor is None or not np.isfinite(axial_factor):
        # exact inextensibility: restrict to the null space of C
        Z = scipy.linalg.null_space(C)
        K = Z.T @ K @ Z
        M = Z.T @ M @ Z
        S = S @ Z
    else:
        K = K + C.T @ (ka[:, None] * C)
        S = np.vstack([S, np.sqrt(ka)[:, None] * C])
    K, M = 0.5 * (K + K.T), 0.5 * (M + M.T)
    if return_strain:
        return K, M, S
    return K, M


def fe_eigenvalues(*args, refine=True, count=None, **kwargs):
    """Generalised eigenvalues (omega^2, ascending) of the FE model.

    Same arguments as :func:`fe_matrices`; ``count`` limits the result to the
    lowest ``count`` eigenvalues (default: all).  ``scipy.linalg.eigh`` has an
    absolute eigenvalue error ~ eps * lambda_max, i.e. a relative error
    ~ eps * lambda_max / lambda_1 ~ 1e-7 for the fundamental of a 3 x 40
    element arm.  With ``refine=True`` each eigenvalue is recomputed as the
    Rayleigh quotient ||S x||^2 / x^T M x of its eigenvector, where
    K = S^T S is evaluated through the element curvatures (cancellation only
    ~ N^2 instead of ~ N^4): the eigenvector errors enter quadratically, so
    this restores ~1e-10 relative accuracy (or better).
    """
    K, M, S = fe_matrices(*args, return_strain=True, **kwargs)
    if count is None or count >= K.shape[0]:
        lam, X = scipy.linalg.eigh(K, M)
    else:
        lam, X = scipy.linalg.eigh(K, M, subset_by_index=[0, int(count) - 1])
    if refine:
        SX = S @ X
        lam = np.einsum("ij,ij->j", SX, SX) / np.einsum("ij,ij->j", X, M @ X)
        lam = np.sort(lam)
    return lam


def fe_frequencies(
    lengths,
    densities,
    rigidities,
    tip_masses=None,
    tip_inertias=None,
    hub_inertias=None,
    theta=None,
    joints="free",
    elements_per_link=40,
    axial_factor=None,
    n_modes=None,
    refine=True,
    rotor_inertias=None,
    gear_ratios=None,
):
    """Sorted nonzero natural frequencies (rad/s) of the FE model.

    For ``joints="free"`` the n rigid-body (zero-frequency) modes are dropped
    (and checked to really be numerically zero).  ``n_modes`` truncates the
    result to the lowest ``n_modes`` frequencies.
    """
    n = np.asarray(lengths, dtype=float).reshape(-1).size
    lam = fe_eigenvalues(
        lengths,
        densities,
        rigidities,
        tip_masses,
        tip_inertias,
        hub_inertias,
        theta,
        joints,
        elements_per_link,
        axial_factor,
        refine=refine,
        count=None if n_modes is None else n_modes + (n if joints == "free" else 0),
        rotor_inertias=rotor_inertias,
        gear_ratios=gear_ratios,
    )
    if joints == "free":
        rigid, lam = lam[:n], lam[n:]
        if np.max(np.abs(rigid)) > 1e-6 * lam[0]:
            raise RuntimeError(
                f"rigid-body eigenvalues not negligible: {rigid} vs first elastic {lam[0]}"
            )
    if lam[0] <= 0.0:
        raise RuntimeError(f"non-positive elastic eigenvalue {lam[0]}")
    w = np.sqrt(lam)
    return w if n_modes is None else w[:n_modes]


def fe_frequencies_with_error(*args, n_modes=None, elements_per_link=40, **kwargs):
    """FE frequencies and a (conservative) discretisation-error bound.

    The FE frequencies converge from above like h^4, so the error of the
    ``elements_per_link`` solution is ~ (w(N/2) - w(N)) / 15.  We return the
    un-divided difference |w(N/2) - w(N)| (a 15x safety factor) plus a
    round-off floor of 1e-9 * w as the bound (with the Rayleigh-quotient
    refinement the round-off is ~1e-10 relative up to N = 320).
    """
    ne = int(elements_per_link)
    w = fe_frequencies(*args, elements_per_link=ne, n_modes=n_modes, **kwargs)
    wc = fe_frequencies(*args, elements_per_link=max(ne // 2, 1), n_modes=n_modes, **kwargs)
    k = min(w.size, wc.size)
    err = np.full(w.size, np.inf)
    err[:k] = np.abs(wc[:k] - w[:k]) + 1e-9 * w[:k]
    return w, err


# --------------------------------------------------------------------------- #
# validation table vs the flexarm assumed-modes model
# --------------------------------------------------------------------------- #
LIU2018 = dict(
    lengths=(2.0, 1.6),
    densities=(10.0, 8.0),
    rigidities=(5184.0, 3110.0),
    tip_masses=(10.0, 5.0),
    tip_inertias=(0.0, 0.0),
    hub_inertias=(0.0, 0.0),
)


ARM3 = dict(  # a 3-link arm with tip and hub inertias (incl. joint 1's hub)
    lengths=(1.0, 0.8, 0.6),
    densities=(4.0, 3.0, 2.0),
    rigidities=(600.0, 300.0, 150.0),
    tip_masses=(3.0, 2.0, 1.0),
    tip_inertias=(0.02, 0.01, 0.005),
    hub_inertias=(0.05, 0.03, 0.02),
)
ARMS = {"liu2018": LIU2018, "arm3": ARM3}
CONFIGS = {
    "liu2018": [(0.0, 0.0), (0.0, 1.2)],
    "arm3": [(0.0, 0.0, 0.0), (0.3, 1.2, -0.8)],
}


def flexarm_arm(name, modes, boundary):
    """The flexarm model of ``ARMS[name]`` (liu2018 via flexarm.cases)."""
    import flexarm

    if name == "liu2018":
        return flexarm.cases.liu2018(modes=modes, mode_boundary=boundary)
    p = ARMS[name]
    links = [
        flexarm.Link(length=l, density=r, rigidity=e, tip_mass=m, tip_inertia=j)
        for l, r, e, m, j in zip(p["lengths"], p["densities"], p["rigidities"], p["tip_masses"], p["tip_inertias"])
    ]
    return flexarm.FlexibleArm(links=links, modes=modes, damping_ratio=0.0, mode_boundary=boundary,
                               hub_inertia=p["hub_inertias"])


def elastic_frequencies(arm, theta, joints):
    """Nonzero natural frequencies of a flexarm arm, sorted.

    ``FlexibleArm.natural_frequencies`` returns the sum(m_i) flexible
    frequencies; should an implementation also report the n rigid-body zeros
    (free joints), they are dropped here.
    """
    w = np.sort(np.asarray(arm.natural_frequencies(np.asarray(theta, float), joints=joints), float))
    return w[w > 1e-6 * w.max()]


def arm_fe_frequencies(arm, theta, joints="free", elements_per_link=10, n_modes=None):
    """:func:`fe_frequencies` of the physical parameters of a flexarm arm (links, hubs, rotors, gears).

    Only the arm's attributes are read (``links[i].length`` ..., ``hub_inertia``, ``rotor_inertia``,
    ``gear_ratio``); no flexarm code runs.  Ten elements per link give the first frequencies of the
    arms of the tests to ~1e-8 (O(h^4) convergence).
    """
    links = arm.links
    return fe_frequencies(
        [k.length for k in links], [k.density for k in links], [k.rigidity for k in links],
        tip_masses=[k.tip_mass for k in links], tip_inertias=[k.tip_inertia for k in links],
        hub_inertias=list(arm.hub_inertia), theta=np.asarray(theta, float), joints=joints,
        elements_per_link=elements_per_link, n_modes=n_modes, rotor_inertias=list(arm.rotor_inertia),
        gear_ratios=list(arm.gear_ratio),
    )


def validation_table(theta=(0.0, 0.0), max_modes=5, elements_per_link=80):
    """Markdown table: relative error of flexarm's liu2018 frequencies vs FE.

    Rows: mode-boundary convention and modes per link m = 1..max_modes;
    columns: the first 2n = 4 nonzero frequencies; entries
    (w_flexarm - w_FE) / w_FE.
    """
    import flexarm

    n = 2
    count = 2 * n
    th = np.asarray(theta, dtype=float)
    lines = [
        f"liu2018 arm, theta = ({', '.join(f'{t:g}' for t in th)}) rad; FE: "
        f"{elements_per_link} elements/link, inextensible (EA -> inf)."
    ]
    for joints in ("free", "locked"):
        w_fe, err = fe_frequencies_with_error(
            **LIU2018, theta=th, joints=joints, elements_per_link=elements_per_link, n_modes=count
        )
        lines.append("")
        lines.append(
            f'**joints = "{joints}"**: FE frequencies (rad/s) '
            + ", ".join(f"{x:.6f}" for x in w_fe)
            + "; FE error bound (relative) "
            + ", ".join(f"{e / x:.0e}" for e, x in zip(err, w_fe))
        )
        lines.append("")
        lines.append("| mode_boundary | m | " + " | ".join(f"w{k + 1}" for k in range(count)) + " |")
        lines.append("|---|---|" + "---:|" * count)
        for boundary in ("payload", "carried"):
            for m in range(1, max_modes + 1):
                arm = flexarm.cases.liu2018(modes=m, mode_boundary=boundary)
                w = elastic_frequencies(arm, th, joints)
                cells = [f"{(w[k] - w_fe[k]) / w_fe[k]:.2e}" if k < w.size else "-" for k in range(count)]
                lines.append(f"| {boundary} | {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summary_table(max_modes=5, elements_per_link=40):
    """Markdown table over all test arms/configurations (what the tests assert).

    Per case: relative error of w1, w2 at m = max_modes, and the smallest
    relative margin min_{m, k} (w_k(m) - w_k^FE + err_k^FE) / w_k^FE over all
    m = 1..max_modes and all sum(m_i) frequencies (>= 0: Ritz upper bound holds).
    """
    lines = ["| arm | theta (rad) | joints | mode_boundary | w1 err (m=5) | w2 err (m=5) | min upper-bound margin |",
             "|---|---|---|---|---:|---:|---:|"]
    for name, configs in CONFIGS.items():
        n = len(configs[0])
        for th in configs:
            for joints in ("free", "locked"):
                w_fe, err = fe_frequencies_with_error(**ARMS[name], theta=th, joints=joints,
                                                      elements_per_link=elements_per_link, n_modes=n * max_modes)
                for boundary in ("payload", "carried"):
                    margin = np.inf
                    for m in range(1, max_modes + 1):
                        w = elastic_frequencies(flexarm_arm(name, m, boundary), th, joints)
                        k = w.size
                        margin = min(margin, np.min((w - w_fe[:k] + err[:k]) / w_fe[:k]))
                    rel = (w[:2] - w_fe[:2]) / w_fe[:2]
                    lines.append(f"| {name} | ({', '.join(f'{t:g}' for t in th)}) | {joints} | {boundary} | "
                                 f"{rel[0]:.1e} | {rel[1]:.1e} | {margin:.1e} |")
    return "\n".join(lines)


CANTILEVER_BETA_L = (1.8751040687119611, 4.6940911329741746, 7.8547574382376126)


def fe_convergence_table(elements=(2, 4, 8, 16, 32, 64)):
    """Markdown table: FE error of the clamped-free cantilever vs elements, and observed order."""
    exact = np.asarray(CANTILEVER_BETA_L) ** 2  # l = rho = EI = 1
    errs = [fe_frequencies([1.0], [1.0], [1.0], joints="locked", elements_per_link=ne, n_modes=3) / exact - 1
            for ne in elements]
    lines = ["| elements | rel. error w1 | order | rel. error w2 | order | rel. error w3 | order |",
             "|---:|---:|---:|---:|---:|---:|---:|"]
    for k, ne in enumerate(elements):
        cells = []
        for j in range(3):
            order = f"{np.log2(errs[k - 1][j] / errs[k][j]):.2f}" if k else "-"
            cells += [f"{errs[k][j]:.2e}", order]
        lines.append(f"| {ne} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    import sys

    # usage: python tests/fe_reference.py [theta_2 ...]   (default theta_2 = 0)
    thetas = [float(a) for a in sys.argv[1:]] or [0.0]
    print("FE convergence, clamped-free cantilever (h = l / elements):\n")
    print(fe_convergence_table())
    for t2 in thetas:
        print()
        print(validation_table(theta=(0.0, t2)))
    print("\nAll tested cases (m = 5; FE 40 elements/link):\n")
    print(summary_table())
