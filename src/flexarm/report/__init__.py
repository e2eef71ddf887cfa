"""[report] Figures and documents shared by the experiments: last stage of the pipeline model -> control -> simulation -> analysis -> experiments -> report.

* :mod:`~flexarm.report.plotting` -- matplotlib figures of simulation results (imported lazily by
  :meth:`flexarm.SimulationResult.plot`);
* :mod:`~flexarm.report.document` -- a small document model rendered to Markdown and self-contained HTML.
"""
