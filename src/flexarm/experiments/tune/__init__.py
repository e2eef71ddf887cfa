"""[experiments] Automatic tuning of any registered controller (``flexarm tune``): search, scenarios, trial store.

>>> from flexarm.experiments.tune import load_tune_spec, run_tuning          # doctest: +SKIP
>>> spec = load_tune_spec("examples/specs/tune_default_arm.toml")
>>> result = run_tuning(spec, "out/tune", workers=2)   # resumable: rerun the same call after an interruption
>>> result.chosen["params"], result.design_file

* :mod:`~flexarm.experiments.tune.spec` -- the TOML layout (search space, scenarios, objectives, constraints);
* :mod:`~flexarm.experiments.tune.evaluate` -- one candidate: linear constraints, then the scenarios;
* :mod:`~flexarm.experiments.tune.study` -- the Optuna study, batches on the sweep engine, the results;
* :mod:`~flexarm.experiments.tune.design` -- the chosen design as a TOML file other commands accept.

Optuna is needed only here (the ``tune`` extra).  ``docs/tuning.md`` documents the whole.
"""

from .design import load_design, set_arguments, write_design
from .spec import TuneSpec, load_tune_spec
from .study import TuningInterrupted, TuningResult, pareto_front, run_tuning

__all__ = ["TuneSpec", "load_tune_spec", "run_tuning", "TuningResult", "TuningInterrupted", "pareto_front",
           "load_design", "write_design", "set_arguments"]
