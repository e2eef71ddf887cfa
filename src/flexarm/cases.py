"""Built-in case studies.

``liu2018``
    The two-link arm of Liu, Liu & Meng (2018), section 4.  The paper's Table 1
    (physical parameters) was lost from the published text; flexarm ships a
    substitute that reproduces the two design quantities the paper states for
    it: perturbation parameter ``mu = 0.0167 s`` and smallest natural frequency
    59.81 rad/s (joints free, theta_2 over [0, 2 pi], two modes per link,
    "payload" mode boundary).  See ``docs/model.md``.
``deluca_siciliano1991``
    The two-link arm of De Luca & Siciliano (1991), a published check of the
    clamped-mass modes (0.48, 1.80 Hz on link 1 and 2.18, 15.91 Hz on link 2
    with the "carried" boundary convention).
``geared_two_link``
    flexarm's own well-separated two-link arm, not from the paper: the
    geometry and masses of ``liu2018`` with steel-tube links (EI = 4.22e5,
    6.35e4 N m^2), geared joint actuators (reflected rotor inertia 10 and
    25.6 kg m^2) and 1 % structural damping, on which the paper's three
    controllers with the paper's settings are stable and track (see
    ``docs/case_studies.md``).
"""

from __future__ import annotations

from .arm import FlexibleArm, Link

__all__ = ["liu2018", "deluca_siciliano1991", "geared_two_link", "CASES", "get_case", "DEFAULT_CASE", "torque_limits"]


def liu2018(payload_increase: float = 0.0, modes=2, damping_ratio: float = 0.0, mode_boundary: str = "payload") -> FlexibleArm:
    """The paper's two-link case study (substitute for the lost Table 1).

    Parameters
    ----------
    payload_increase : float
        ``dM_p`` (kg) added to both lumped masses, ``m_i = m_i0 + dM_p``
        (section 4.2; the paper uses 24.75 kg).
    modes, damping_ratio, mode_boundary
        Passed to :class:`flexarm.FlexibleArm`; the paper uses 2 modes, no damping, "payload".

    Notes
    -----
    ``l = (2.0, 1.6) m``, ``rho = (10, 8) kg/m``, ``EI = (5184, 3110) N m^2``,
    ``m_10 = 10 kg`` (joint 2), ``m_20 = 5 kg`` (payload), no rotary or hub inertia.
    """
    arm = FlexibleArm(
        links=[
            Link(length=2.0, density=10.0, rigidity=5184.0, tip_mass=10.0),
            Link(length=1.6, density=8.0, rigidity=3110.0, tip_mass=5.0),
        ],
        modes=modes,
        damping_ratio=damping_ratio,
        mode_boundary=mode_boundary,
    )
    return arm.with_payload_increase(payload_increase) if payload_increase else arm


def deluca_siciliano1991(modes=2, mode_boundary: str = "carried") -> FlexibleArm:
    """De Luca & Siciliano's (1991) two-link arm: l = 0.5 m, rho = 0.2 kg/m, EI = 1 N m^2.

    Joint-2 hub mass 1 kg with hub inertia 0.1 kg m^2, payload 0.1 kg with 0.0005 kg m^2.
    """
    return FlexibleArm(
        links=[
            Link(length=0.5, density=0.2, rigidity=1.0, tip_mass=1.0),
            Link(length=0.5, density=0.2, rigidity=1.0, tip_mass=0.1, tip_inertia=0.0005),
        ],
        modes=modes,
        mode_boundary=mode_boundary,
        hub_inertia=[0.0, 0.1],
    )


def geared_two_link(payload_increase: float = 0.0, modes=2, damping_ratio: float = 0.01,
                    mode_boundary: str = "payload") -> FlexibleArm:
    """flexarm's own well-separated two-link arm (not from the paper).

    A physically plausible variant of :func:`liu2018` on which the paper's
    three controllers with the paper's settings
    (``flexarm.controllers.from_paper(name, arm)``) are stable, in continuous
    time and sampled at 0.5 ms, and track the section-4 maneuvers.  Geometry
    and lumped masses are those of ``liu2018``; the links are stiffer, the
    joints carry the reflected inertia of geared motors and the structure has
    light modal damping.

    Parameters
    ----------
    payload_increase : float
        ``dM_p`` (kg) added to both lumped masses, ``m_i = m_i0 + dM_p``
        (section 4.2 of the paper uses 24.75 kg).  The controllers should be
        designed on the nominal arm and this one used as the plant.
    modes : int or sequence of int
        Assumed modes per link (default 2, as in the paper).
    damping_ratio : float
        Modal damping ratio of the links (default 0.01, i.e. 1 %, the low end
        of what is measured on bolted metal arm structures).  With 0 the
        loops stay linearly stable, but the least-damped flexible mode is then
        only just stable (real part -0.05 1/s), see ``docs/case_studies.md``.
    mode_boundary : {"payload", "carried"}
        Boundary condition of the mode shapes (default the paper's "payload").

    Returns
    -------
    FlexibleArm

    Notes
    -----
    Parameters (SI units):

    * lengths ``l = (2.0, 1.6) m``, linear densities ``rho = (10, 8) kg/m``,
      lumped masses ``m_10 = 10 kg`` (joint 2: motor, gearbox, housing) and
      ``m_20 = 5 kg`` (payload), no rotary tip inertia: as ``liu2018``.
    * Link 1: steel tube (E = 210 GPa, 7850 kg/m^3), outer diameter 116 mm,
      wall 3.6 mm: A = 1.271e-3 m^2, rho A = 9.98 kg/m, I = 2.010e-6 m^4,
      ``EI_1 = 4.22e5 N m^2``.
    * Link 2: steel tube, outer diameter 55 mm, wall 6.7 mm: A = 1.017e-3
      m^2, rho A = 7.98 kg/m, I = 3.022e-7 m^4, ``EI_2 = 6.35e4 N m^2``.
    * Hub inertias: the rotor inertia reflected through the gearbox,
      ``J_m N^2``, with the same motor (``J_m = 1.0e-3 kg m^2``) at both
      joints: ``J_1 = 10.0 kg m^2`` (shoulder, N = 100) and ``J_2 = 25.6 kg
      m^2`` (elbow, N = 160, about the 23.7 kg m^2 of link 2 and payload
      about joint 2, i.e. inertia-matched).

    Why these numbers (measured with flexarm, two modes per link):

    * The hubs give the joints a high-frequency inertia ``1/N_thetatheta`` of
      10.2 and 1.6 kg m^2, so the PD baseline's derivative gain acts with
      ``K_D T / J = 0.07`` per 0.5 ms sample (about 6 on ``liu2018``).
    * Locked-joint frequencies 38.2-67.8 rad/s (lowest over theta_2; 21.9 rad/s
      with the +24.75 kg payload), above the ESO bandwidth of 20 rad/s (4.95
      rad/s on ``liu2018``).  Free-joint frequencies 104.5-914 rad/s
      (``mu = 0.00957 s``); the highest times the 0.5 ms step is 0.46, so RK4
      at the paper's step is accurate.  Much stiffer links would move the
      locked frequencies further up but the highest mode above
      ``0.5 / dt``: on this mass distribution the highest free frequency is
      about 24 times the lowest locked one (140 times with four modes per link).
    * The elbow inertia limits the slow-loop gain mismatch caused by the
      payload increase (the rigid-arm inertia of joint 2 grows 2.3-fold
      instead of 3.7-fold), which keeps ADRC-NPD stable with the payload.
    """
    arm = FlexibleArm(
        links=[
            Link(length=2.0, density=10.0, rigidity=4.22e5, tip_mass=10.0),
            Link(length=1.6, density=8.0, rigidity=6.35e4, tip_mass=5.0),
        ],
        modes=modes,
        damping_ratio=damping_ratio,
        mode_boundary=mode_boundary,
        hub_inertia=[10.0, 25.6],
    )
    return arm.with_payload_increase(payload_increase) if payload_increase else arm


CASES = {"liu2018": liu2018, "deluca_siciliano1991": deluca_siciliano1991, "geared_two_link": geared_two_link}


def get_case(name: str, **kwargs) -> FlexibleArm:
    """Build a built-in case by name."""
    if name not in CASES:
        raise ValueError(f"case = {name!r} is not known: must be one of {', '.join(map(repr, CASES))}")
    return CASES[name](**kwargs)


#: The arm used when no case is named (``flexarm reproduce``, ``simulate``, ``sweep``, ``analyze``, the README):
#: one on which the paper's design can work.  ``liu2018`` stays the arm that matches the paper's two stated
#: numbers; the report shows its failure in a section of its own.
DEFAULT_CASE = "geared_two_link"


def torque_limits(name: str) -> tuple | None:
    """Peak torque of each joint's drive (N m) of a built-in case, or None when the case states none.

    Placeholder until the geared motors of ``geared_two_link`` are modelled: no case states drive limits yet.
    """
    if name not in CASES:
        raise ValueError(f"case = {name!r} is not known: must be one of {', '.join(map(repr, CASES))}")
    return None
