"""[model] Built-in case studies: the arms the rest of the pipeline is run on.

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
``geared_two_link`` (:data:`DEFAULT_CASE`)
    flexarm's default arm, not from the paper: the geometry and masses of
    ``liu2018`` with steel-tube links (108 x 4.0 mm and 57 x 6.3 mm), geared
    joint drives modelled as motor rotors on the carrier (2.0 kW and 1.0 kW
    servo motors through ratio-160 strain-wave gears, reflected inertia 51.2
    and 25.6 kg m^2) and 1 % structural damping, on which the paper's three
    controllers with the paper's settings are linearly stable and RK4 at
    0.5 ms resolves the modes (see ``docs/case_studies.md``).  Its drives are
    :data:`GEARED_TWO_LINK_DRIVES`; :func:`torque_limits` gives their peak
    joint torques.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .._validation import in_interval, physical, positive
from .arm import FlexibleArm, Link

__all__ = ["liu2018", "deluca_siciliano1991", "geared_two_link", "CASES", "DEFAULT_CASE", "get_case", "JointDrive",
           "joint_drives", "torque_limits", "tube_section", "GEARED_TWO_LINK_DRIVES", "GEARED_TWO_LINK_TUBES"]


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
    inc = physical("payload_increase", payload_increase)
    return arm.with_payload_increase(inc) if inc else arm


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


@dataclass(frozen=True, kw_only=True)
class JointDrive:
    """A joint drive: a servo motor behind a gearbox, with catalogue-like ratings (SI units).

    Parameters
    ----------
    motor, gearbox : str
        What the numbers stand for (a class of catalogue parts, not a product).
    rotor_inertia : float
        Motor rotor inertia ``J_m`` (kg m^2).
    rated_torque, peak_torque : float
        Motor torque, continuous (rated) and peak (N m, motor shaft).
    max_speed : float
        Motor speed limit (rad/s).
    gear_ratio : float
        ``N``: motor rate relative to the carrier over the joint rate.
    efficiency : float
        Gearbox efficiency in (0, 1] used to convert motor torque to joint torque.
    """

    motor: str
    rotor_inertia: float
    rated_torque: float
    peak_torque: float
    max_speed: float
    gearbox: str
    gear_ratio: float
    efficiency: float

    def __post_init__(self):
        for name in ("rotor_inertia", "rated_torque", "peak_torque", "max_speed", "gear_ratio"):
            object.__setattr__(self, name, positive(name, getattr(self, name)))
        object.__setattr__(self, "efficiency", in_interval("efficiency", self.efficiency, 0.0, 1.0, closed_high=True))
        if self.efficiency == 0.0:
            raise ValueError("efficiency = 0.0 is out of range: must be in (0, 1]")
        if self.peak_torque < self.rated_torque:
            raise ValueError(f"peak_torque = {self.peak_torque!r} is out of range: must be >= rated_torque "
                             f"= {self.rated_torque!r}")

    @property
    def reflected_inertia(self) -> float:
        """``J_m N^2`` (kg m^2), the rotor inertia seen at the joint."""
        return self.rotor_inertia * self.gear_ratio**2

    @property
    def peak_joint_torque(self) -> float:
        """Peak joint-side torque ``T_peak N eta`` (N m)."""
        return self.peak_torque * self.gear_ratio * self.efficiency

    @property
    def rated_joint_torque(self) -> float:
        """Continuous joint-side torque ``T_rated N eta`` (N m)."""
        return self.rated_torque * self.gear_ratio * self.efficiency

    @property
    def max_joint_speed(self) -> float:
        """Joint speed at the motor's speed limit, ``omega_max / N`` (rad/s)."""
        return self.max_speed / self.gear_ratio


def tube_section(outer_diameter: float, wall: float, youngs_modulus: float = 210e9,
                 density: float = 7850.0) -> tuple[float, float]:
    """Linear density ``rho A`` (kg/m) and bending rigidity ``E I`` (N m^2) of a round tube.

    ``A = pi (D^2 - d^2) / 4``, ``I = pi (D^4 - d^4) / 64`` with ``d = D - 2 t``.
    Defaults: structural steel (E = 210 GPa, 7850 kg/m^3).  Lengths in m.
    """
    D = positive("outer_diameter", outer_diameter)
    t = positive("wall", wall)
    if 2.0 * t > D:
        raise ValueError(f"wall = {wall!r} is out of range: must be at most outer_diameter / 2 = {D / 2!r}")
    E = positive("youngs_modulus", youngs_modulus)
    rho = positive("density", density)
    d = D - 2.0 * t
    return rho * math.pi * (D**2 - d**2) / 4.0, E * math.pi * (D**4 - d**4) / 64.0


_RPM = 2.0 * math.pi / 60.0

#: The joint drives of :func:`geared_two_link`, joint 1 (shoulder) then joint 2 (elbow); see docs/case_studies.md.
GEARED_TWO_LINK_DRIVES = (
    JointDrive(motor="2.0 kW medium-inertia AC servo motor (2000 rpm rated, 3000 rpm max)",
               rotor_inertia=2.0e-3, rated_torque=9.55, peak_torque=28.6, max_speed=3000.0 * _RPM,
               gearbox="strain-wave (harmonic-drive) gear, ratio 160", gear_ratio=160.0, efficiency=0.7),
    JointDrive(motor="1.0 kW medium-inertia AC servo motor (2000 rpm rated, 3000 rpm max)",
               rotor_inertia=1.0e-3, rated_torque=4.77, peak_torque=14.3, max_speed=3000.0 * _RPM,
               gearbox="strain-wave (harmonic-drive) gear, ratio 160", gear_ratio=160.0, efficiency=0.7),
)

#: Link tubes of :func:`geared_two_link`: (outer diameter, wall) in m, structural steel (EN 10220 sizes).
GEARED_TWO_LINK_TUBES = ((0.108, 0.0040), (0.057, 0.0063))


def geared_two_link(payload_increase: float = 0.0, modes=2, damping_ratio: float = 0.01,
                    mode_boundary: str = "payload") -> FlexibleArm:
    """flexarm's default arm: liu2018's geometry and masses, steel-tube links, geared joint drives.

    Not from the paper.  The paper's controllers with the paper's settings
    (``flexarm.controllers.from_paper(name, arm)``) are linearly stable on it,
    continuous and sampled at 0.5 ms, over all of theta_2, nominal and with the
    +24.75 kg payload (controllers designed on the nominal arm); RK4 at 0.5 ms
    resolves its modes.  ``docs/case_studies.md`` states the numbers and how
    they were chosen.

    Parameters
    ----------
    payload_increase : float
        ``dM_p`` (kg) added to both lumped masses, ``m_i = m_i0 + dM_p``
        (section 4.2 of the paper uses 24.75 kg).  Design the controllers on the
        nominal arm and use this one as the plant.
    modes : int or sequence of int
        Assumed modes per link (default 2, as in the paper).
    damping_ratio : float
        Modal damping ratio of the links (default 0.01: 1 %, the low end of what
        is measured on bolted metal arm structures).
    mode_boundary : {"payload", "carried", "servo"}
        Boundary condition of the mode shapes (default the paper's "payload").

    Returns
    -------
    FlexibleArm

    Notes
    -----
    * Geometry and lumped masses of ``liu2018``: ``l = (2.0, 1.6) m``,
      ``rho = (10, 8) kg/m``, ``m_10 = 10 kg`` (joint 2: elbow motor, gearbox,
      housing), ``m_20 = 5 kg`` (payload).
    * Links: steel tubes (E = 210 GPa) 108 x 4.0 mm (``EI_1 = 3.716e5 N m^2``,
      bare tube 10.26 kg/m) and 57 x 6.3 mm (``EI_2 = 6.875e4 N m^2``,
      7.88 kg/m), :data:`GEARED_TWO_LINK_TUBES`.
    * Joint drives (:data:`GEARED_TWO_LINK_DRIVES`, modelled as rotors on the
      carrier, ``rotor_inertia`` and ``gear_ratio``): shoulder 2.0 kW servo
      motor (``J_m = 2.0e-3 kg m^2``, peak 28.6 N m), elbow 1.0 kW
      (``J_m = 1.0e-3 kg m^2``, peak 14.3 N m), both through ratio-160
      strain-wave gears (efficiency 0.7): reflected inertias 51.2 and
      25.6 kg m^2 (the elbow's matched to the 23.7 kg m^2 of link 2 and payload),
      peak joint torques 3203 and 1602 N m (:func:`torque_limits`).
    * No hub inertia (the drives are the rotors), no rotary tip inertia.
    """
    (D1, t1), (D2, t2) = GEARED_TWO_LINK_TUBES
    arm = FlexibleArm(
        links=[
            Link(length=2.0, density=10.0, rigidity=tube_section(D1, t1)[1], tip_mass=10.0),
            Link(length=1.6, density=8.0, rigidity=tube_section(D2, t2)[1], tip_mass=5.0),
        ],
        modes=modes,
        damping_ratio=damping_ratio,
        mode_boundary=mode_boundary,
        rotor_inertia=[d.rotor_inertia for d in GEARED_TWO_LINK_DRIVES],
        gear_ratio=[d.gear_ratio for d in GEARED_TWO_LINK_DRIVES],
    )
    inc = physical("payload_increase", payload_increase)
    return arm.with_payload_increase(inc) if inc else arm


CASES = {"liu2018": liu2018, "deluca_siciliano1991": deluca_siciliano1991, "geared_two_link": geared_two_link}

#: The arm used when no case is named (``flexarm reproduce``, ``simulate``, ``sweep``, the README's examples).
DEFAULT_CASE = "geared_two_link"

_DRIVES = {"geared_two_link": GEARED_TWO_LINK_DRIVES}


def _known(name: str) -> str:
    if not isinstance(name, str) or name not in CASES:
        raise ValueError(f"case = {name!r} is not known: must be one of {', '.join(map(repr, CASES))}")
    return name


def get_case(name: str, **kwargs) -> FlexibleArm:
    """Build a built-in case by name."""
    return CASES[_known(name)](**kwargs)


def joint_drives(name: str) -> tuple[JointDrive, ...] | None:
    """The stated joint drives of a built-in case, one per joint, or None if it states none."""
    return _DRIVES.get(_known(name))


def torque_limits(name: str) -> tuple[float, ...] | None:
    """Peak joint-side torque (N m) of each joint's stated drive, or None for cases without stated drives.

    Motor peak torque x gear ratio x gearbox efficiency (:attr:`JointDrive.peak_joint_torque`);
    ``geared_two_link``: 28.6 x 160 x 0.7 = 3203 N m and 14.3 x 160 x 0.7 = 1602 N m.
    """
    drives = joint_drives(name)
    return None if drives is None else tuple(d.peak_joint_torque for d in drives)
