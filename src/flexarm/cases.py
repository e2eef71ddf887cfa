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
"""

from __future__ import annotations

from .arm import FlexibleArm, Link

__all__ = ["liu2018", "deluca_siciliano1991", "CASES", "get_case"]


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


CASES = {"liu2018": liu2018, "deluca_siciliano1991": deluca_siciliano1991}


def get_case(name: str, **kwargs) -> FlexibleArm:
    """Build a built-in case by name."""
    if name not in CASES:
        raise ValueError(f"case = {name!r} is not known: must be one of {', '.join(map(repr, CASES))}")
    return CASES[name](**kwargs)
