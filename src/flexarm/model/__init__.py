"""[model] The arm and its dynamics: first stage of the pipeline model -> control -> simulation -> analysis -> experiments -> report.

* :mod:`~flexarm.model.arm` -- :class:`Link`, :class:`FlexibleArm`: parameters and the
  assumed-modes dynamics of Eq. (1) (compiled kernels in :mod:`flexarm.model._kernels`, a plain
  NumPy reference of the same equations in :mod:`flexarm.model._reference`);
* :mod:`~flexarm.model.modes` -- clamped-mass mode shapes of an Euler-Bernoulli beam;
* :mod:`~flexarm.model.timescale` -- the two-time-scale structure of section 2.2 (perturbation
  parameter, Eq. 2; slow subsystem, Eq. 8; slow manifold, Eq. 7; fast subsystem; boundary-layer
  correction, Eq. 15);
* :mod:`~flexarm.model.cases` -- the built-in arms; :mod:`~flexarm.model.io` -- arms as TOML.

Nothing here imports from the later stages.
"""

from . import cases
from .arm import ArmArrays, FlexibleArm, Link
from .io import arm_from_dict, arm_to_toml, load_arm, read_toml, save_arm
from .modes import ClampedMassModes, clamped_mass_modes, clamped_mass_roots
from .timescale import (
    FastSubsystem,
    InverseMassBlocks,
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

__all__ = [
    "cases", "Link", "FlexibleArm", "ArmArrays", "load_arm", "save_arm", "arm_from_dict", "arm_to_toml", "read_toml",
    "ClampedMassModes", "clamped_mass_modes", "clamped_mass_roots", "InverseMassBlocks", "inverse_mass_blocks",
    "PerturbationParameter", "perturbation_parameter", "SlowSubsystem", "slow_subsystem", "slow_manifold",
    "quasi_static_deflection", "FastSubsystem", "fast_subsystem", "boundary_layer_correction",
]
