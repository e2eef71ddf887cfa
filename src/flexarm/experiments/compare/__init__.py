"""[experiments] ``flexarm compare``: registered controllers side by side on one arm, on the sweep engine.

:func:`compute_comparison` runs every controller (default: every built-in one,
:func:`default_controllers`) at the slow and the fast maneuver with the nominal and the heaviest payload
(full-rate time series), over a grid of speeds and of payloads (metrics only), on the sweep engine (local
processes or Dask); computes each controller's loop margins at the maneuver's target and its stability over
theta_2; ranks the controllers per metric (:mod:`.ranking`); checks the peak torques against the case's drives;
and writes the data.  :func:`flexarm.compare` (:func:`flexarm.report.compare.run_comparison`, the command
``flexarm compare``) adds the figures and ``report.html`` / ``report.md``.

Modules: :mod:`.config` (:class:`CompareSettings`), :mod:`.pipeline` (:func:`compute_comparison`, the
:class:`~.pipeline.ComparisonRenderer` hook of the report stage), :mod:`.ranking`, :mod:`.margins`.
"""

from .config import METRICS, CompareSettings, default_compare_settings, default_controllers
from .margins import controller_margins
from .pipeline import ComparisonRenderer, compute_comparison, run_key
from .ranking import overall_ranking, rank_table, rank_values, worst_joint

__all__ = ["compute_comparison", "ComparisonRenderer", "CompareSettings", "default_compare_settings",
           "default_controllers", "METRICS", "controller_margins", "rank_table", "rank_values", "overall_ranking",
           "worst_joint", "run_key"]
