"""[control] Slow-subsystem ADRC building blocks (Liu, Liu & Meng 2018, section 3.1).

* :mod:`~flexarm.control.tracking_differentiator` -- Han's discrete TD
  (:func:`fhan`, :class:`TrackingDifferentiator`, :class:`CascadedTD`);
* :mod:`~flexarm.control.eso` -- linear ESO (:func:`eso_gains`,
  :class:`LinearESO`);
* :mod:`~flexarm.control.feedback` -- PD / NPD virtual control
  (:func:`fal`, :func:`pd_gains_from_poles`, :func:`virtual_control_pd`,
  :func:`virtual_control_npd`).

Compiled per-sample kernels for the closed-loop simulator are in
:mod:`flexarm.control._kernels`.
"""

from .eso import (EulerObserverParameters, LinearESO, ZOHObserverMatrices,
                  eso_gains)
from .feedback import (PAPER_NPD_PARAMETERS, fal, pd_gains_from_poles,
                       virtual_control_npd, virtual_control_pd)
from .tracking_differentiator import (PAPER_TD_PARAMETERS, CascadedTD,
                                      TrackingDifferentiator, fhan)

__all__ = [
    "fhan",
    "TrackingDifferentiator",
    "CascadedTD",
    "PAPER_TD_PARAMETERS",
    "eso_gains",
    "LinearESO",
    "ZOHObserverMatrices",
    "EulerObserverParameters",
    "fal",
    "pd_gains_from_poles",
    "virtual_control_pd",
    "virtual_control_npd",
    "PAPER_NPD_PARAMETERS",
]
