"""[experiments] Studies built from many closed-loop runs: fifth stage of the pipeline model -> control -> simulation -> analysis -> experiments -> report.

* :mod:`~flexarm.experiments.sweep` -- experiment specs, parallel and distributed sweeps, the
  resumable result store (``flexarm sweep``, ``flexarm results``);
* :mod:`~flexarm.experiments.reproduce` -- the case study of Liu, Liu & Meng (2018), section 4
  (``flexarm reproduce``).

Subpackages are imported on use (``import flexarm.experiments.reproduce``).
"""
