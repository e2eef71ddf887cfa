"""[simulation] The closed loop in time: third stage of the pipeline model -> control -> simulation -> analysis -> experiments -> report.

* :mod:`~flexarm.simulation.loop` -- :func:`simulate`, the one entry point (plant, controller,
  reference, sensors, actuators, what to save); the compiled loop is in
  :mod:`flexarm.simulation._kernels`, a plain-Python loop of the same maths in
  :mod:`flexarm.simulation._reference`;
* :mod:`~flexarm.simulation.sensing` / :mod:`~flexarm.simulation.actuation` -- non-ideal sensors
  and actuators;
* :mod:`~flexarm.simulation.results` -- :class:`SimulationResult` (labelled data, export, ``.plot()``);
* :mod:`~flexarm.simulation.metrics` -- overshoot, settling time, RMS error (Eq. 16), vibration.
"""

from .actuation import Actuators
from .loop import LOOP_ARGUMENTS, LoopSetup, SimulationDiverged, measurement_matrix, prepare, run_compiled, simulate
from .results import SimulationResult, load_result
from .sensing import Sensors

__all__ = [
    "simulate", "SimulationDiverged", "prepare", "run_compiled", "LoopSetup", "LOOP_ARGUMENTS", "measurement_matrix",
    "Sensors", "Actuators", "SimulationResult", "load_result",
]
