"""[experiments] Reproduction of the case study of Liu, Liu & Meng (2018), section 4: the runs, numbers and verdicts.

:func:`compute_reproduction` redoes the experiments of Figs. 4-11 on a case (default
:data:`flexarm.cases.DEFAULT_CASE`, ``geared_two_link``), computes every run's measures, the design
quantities and linear analyses, judges each of the paper's claims from the numbers, and writes the data
(``summary.json``, CSV tables, the figure runs' NetCDF files).  The report -- figures, animation,
``report.html`` / ``report.md`` -- is drawn by the report stage: :func:`flexarm.reproduce`
(:func:`flexarm.report.reproduction.run_reproduction`, the command ``flexarm reproduce``) is this
computation with the renderer of :mod:`flexarm.report.reproduction`.  Its section "The paper's stated arm"
shows why the paper's settings fail on ``liu2018`` (:mod:`.stated_arm`).  The experiment set is
:class:`ReproductionSettings` (:func:`default_settings` for the full and the quick set); controller
parameters can be overridden.

With ``extended=True`` it also runs the robustness studies of :mod:`.extended` — sensor noise /
quantisation / delay, torque limits and ESO wind-up, unmodelled modes, a Monte Carlo over EI, rho and
payload — on a stable arm (default ``geared_two_link``), each with a setup, a table, a figure and a
computed verdict (docs/robustness.md).

Modules: :mod:`.config` (settings), :mod:`.paper` (the paper's numbers), :mod:`.runner` (parallel runs),
:mod:`.measures` (per-run numbers), :mod:`.design` (design quantities), :mod:`.claims` (criteria and
verdicts), :mod:`.stated_arm` (the section on liu2018), :mod:`.pipeline` (:func:`compute_reproduction`,
the :class:`~.pipeline.Renderer` hook of the report stage), :mod:`.extended` (robustness studies),
:mod:`.study_tuning` (the tuned and payload-aware designs, section 13 of the report with --extended).
"""

from .config import CONTROLLER_LABELS, CONTROLLERS, ReproductionSettings, default_settings
from .design import slow_loop_bandwidth
from .extended import ExtendedSettings, default_extended_settings, run_extended
from .measures import run_measures, vibration_decay_time
from .pipeline import Renderer, compute_reproduction

__all__ = ["compute_reproduction", "Renderer", "ReproductionSettings", "default_settings", "slow_loop_bandwidth",
           "run_measures", "vibration_decay_time", "CONTROLLERS", "CONTROLLER_LABELS", "ExtendedSettings",
           "default_extended_settings", "run_extended"]

_MOVED = {"run_reproduction": "flexarm.reproduce (flexarm.report.reproduction.run_reproduction) writes the report; "
                              "flexarm.experiments.reproduce.compute_reproduction computes its data only"}


def __getattr__(name):
    if name in _MOVED:
        raise AttributeError(f"flexarm.experiments.reproduce.{name} has moved to the report stage: {_MOVED[name]}")
    raise AttributeError(f"module 'flexarm.experiments.reproduce' has no attribute {name!r}")
