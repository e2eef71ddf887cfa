"""[public API] flexarm: planar multi-flexible-link manipulators; the names of every pipeline stage.

Assumed-modes dynamics, two-time-scale (singular perturbation) analysis and
composite ADRC + LQR control, after Liu, Liu & Meng, "Active Disturbance
Rejection Control for a Multiple-Flexible-Link Manipulator", J. Harbin Inst.
Technol. 25(1):18-28, 2018.

The package reads as its pipeline, each stage importing only from the ones
before it: :mod:`flexarm.model` (arm, modes, dynamics, time scales, cases) ->
:mod:`flexarm.control` (ADRC blocks, trajectories, composite controllers) ->
:mod:`flexarm.simulation` (closed loop, sensors, actuators, results, metrics) ->
:mod:`flexarm.analysis` (linearisation, margins) -> :mod:`flexarm.experiments`
(sweeps, the reproduction) -> :mod:`flexarm.report` (figures, documents);
:mod:`flexarm.cli` is the command line on top.
"""

import sys as _sys

from ._startup import quiet_interrupt as _quiet_interrupt

with _quiet_interrupt():  # Ctrl-C while the command line starts: exit 130, no traceback (flexarm._startup)
    from .model import cases
    from .control import composite as controllers

    # ``from flexarm.controllers import Controller, Prefilter, ...`` (the public name of flexarm.control.composite)
    _sys.modules.setdefault(__name__ + ".controllers", controllers)
    from .control import trajectories
    from .experiments import sweep
    from .simulation.actuation import Actuators
    from .model.arm import FlexibleArm, Link
    from .model.io import load_arm, save_arm
    from .simulation.results import SimulationResult, load_result
    from .simulation.loop import SimulationDiverged, simulate
    from .simulation.sensing import Sensors
    from .model.modes import ClampedMassModes, clamped_mass_modes, clamped_mass_roots
    from .model.timescale import (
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

from ._version import __version__


def reproduce(out_dir="flexarm-report", **kwargs) -> dict:
    """Redo the case study of section 4 of the paper and write its report into ``out_dir`` (``flexarm reproduce``).

    :func:`flexarm.report.reproduction.run_reproduction` (keywords ``quick``, ``workers``, ``case``,
    ``controller_overrides``, ``settings``, ``progress``, ``command``, ``extended``, ``extended_settings``,
    ``controllers``); :func:`flexarm.experiments.reproduce.compute_reproduction` computes the same data
    without the figures and documents.  Returns the content of ``summary.json``.
    """
    from .report.reproduction import run_reproduction

    return run_reproduction(out_dir, **kwargs)
def compare(out_dir="flexarm-compare", **kwargs) -> dict:
    """Compare registered controllers on one arm and write the report into ``out_dir`` (``flexarm compare``).

    :func:`flexarm.report.compare.run_comparison` (keywords ``controllers``, ``case``, ``speeds``, ``payloads``,
    ``duration``, ``quick``, ``settings``, ``workers``, ``scheduler``, ``progress``, ``command``);
    :func:`flexarm.experiments.compare.compute_comparison` computes the same data without the figures and
    documents.  Returns the content of ``summary.json`` (``docs/compare.md``).
    """
    from .report.compare import run_comparison

    return run_comparison(out_dir, **kwargs)


def tune(spec, out, *, workers=None, scheduler=None, trials=None, report=True, progress=True):
    """Tune a controller's parameters (``flexarm tune``): search, trial store, design file and report.

    ``spec``: a tuning spec file (path), its table (dict) or a :class:`flexarm.experiments.tune.TuneSpec`;
    ``out``: the tuning directory (an interrupted tuning resumes there).  Runs
    :func:`flexarm.experiments.tune.run_tuning` and, with ``report``, writes ``pareto.png`` and ``report.html``
    (:func:`flexarm.report.tuning.write_tuning_report`).  Returns the
    :class:`~flexarm.experiments.tune.TuningResult`.  Needs Optuna (the ``tune`` extra); ``docs/tuning.md``.
    """
    from collections.abc import Mapping

    from .experiments.tune import TuneSpec, load_tune_spec, run_tuning
    from .report.tuning import write_tuning_report

    if isinstance(spec, Mapping):
        spec = TuneSpec.from_dict(spec)
    elif not isinstance(spec, TuneSpec):
        spec = load_tune_spec(spec)
    result = run_tuning(spec, out, workers=workers, scheduler=scheduler, trials=trials, progress=progress)
    if report:
        write_tuning_report(result)
    return result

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
    "reproduce",
    "compare",
    "tune",
]
