"""[experiments] Reproduction of the case study of Liu, Liu & Meng (2018), section 4 (``flexarm reproduce``).

:func:`run_reproduction` redoes Figs. 4-11 on a case (default ``liu2018``),
writes ``report.html`` / ``report.md``, the figures, an animation, the data
behind every figure and table and ``summary.json``, and judges each of the
paper's claims from the numbers.  The experiment set is
:class:`ReproductionSettings` (:func:`default_settings` for the full and the
quick set); controller parameters can be overridden.

With ``extended=True`` (``flexarm reproduce --extended``) it also runs the
robustness studies of :mod:`.extended` — sensor noise / quantisation / delay,
torque limits and ESO wind-up, unmodelled modes, a Monte Carlo over EI, rho and
payload — on a stable arm (default ``geared_two_link``), each with a setup, a
table, a figure and a computed verdict (docs/robustness.md).

Modules: :mod:`.config` (settings), :mod:`.paper` (the paper's numbers),
:mod:`.runner` (parallel runs), :mod:`.measures` (per-run numbers),
:mod:`.design` (design quantities), :mod:`.claims` (criteria and verdicts),
:mod:`.figures`, :mod:`.report`, :mod:`.pipeline`, :mod:`.cli`;
:mod:`.extended`, :mod:`.extended_figures`, :mod:`.extended_report` (robustness studies);
:mod:`.study_tuning` (the tuned and payload-aware designs, section 11 of the extended report).
"""

from .config import CONTROLLER_LABELS, CONTROLLERS, ReproductionSettings, default_settings
from .design import slow_loop_bandwidth
from .extended import ExtendedSettings, default_extended_settings, run_extended
from .measures import run_measures, vibration_decay_time
from .pipeline import run_reproduction

__all__ = ["run_reproduction", "ReproductionSettings", "default_settings", "slow_loop_bandwidth", "run_measures",
           "vibration_decay_time", "CONTROLLERS", "CONTROLLER_LABELS", "ExtendedSettings", "default_extended_settings",
           "run_extended"]
