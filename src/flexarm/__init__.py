"""flexarm: planar multi-flexible-link manipulators.

Assumed-modes dynamics, two-time-scale (singular perturbation) analysis and
composite ADRC + LQR control, after Liu, Liu & Meng, "Active Disturbance
Rejection Control for a Multiple-Flexible-Link Manipulator", J. Harbin Inst.
Technol. 25(1):18-28, 2018.
"""

from ._startup import quiet_interrupt as _quiet_interrupt

with _quiet_interrupt():  # Ctrl-C while the command line starts: exit 130, no traceback (flexarm._startup)
    from . import cases, controllers, sweep, trajectories
    from .actuation import Actuators
    from .arm import FlexibleArm, Link
    from .io import load_arm, save_arm
    from .results import SimulationResult, load_result
    from .simulation import SimulationDiverged, simulate
    from .sensing import Sensors
    from .modes import ClampedMassModes, clamped_mass_modes, clamped_mass_roots
    from .timescale import (
        FastSubsystem,
        PerturbationParameter,
        SlowSubsystem,
        boundary_layer_correction,
        fast_subsystem,
        inverse_mass_blocks,
        perturbation_parameter,
        quasi_static_deflection,
        slow_manifold,
        slow_subsystem,
    )

__version__ = "0.1.0"

__all__ = [
    "Link",
    "FlexibleArm",
    "cases",
    "load_arm",
    "save_arm",
    "ClampedMassModes",
    "clamped_mass_modes",
    "clamped_mass_roots",
    "perturbation_parameter",
    "PerturbationParameter",
    "inverse_mass_blocks",
    "slow_subsystem",
    "SlowSubsystem",
    "slow_manifold",
    "quasi_static_deflection",
    "fast_subsystem",
    "FastSubsystem",
    "boundary_layer_correction",
    "controllers",
    "sweep",
    "trajectories",
    "simulate",
    "Sensors",
    "Actuators",
    "SimulationDiverged",
    "SimulationResult",
    "load_result",
]
