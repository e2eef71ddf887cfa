"""[analysis] Linear analysis of arms and closed loops: fourth stage of the pipeline model -> control -> simulation -> analysis -> experiments -> report.

* :mod:`~flexarm.analysis.linearization` -- the composite closed loop linearised about a resting
  configuration (continuous and sampled), eigenvalues, damping, per-joint loop margins;
* :mod:`~flexarm.analysis.summary` -- the ``flexarm analyze`` report of an arm and of a controller.
"""

from .linearization import joint_loop_margins, linearize_closed_loop
from .summary import analyze_arm, analyze_controller, format_analysis, format_controller_analysis

__all__ = ["linearize_closed_loop", "joint_loop_margins", "analyze_arm", "analyze_controller", "format_analysis",
           "format_controller_analysis"]
