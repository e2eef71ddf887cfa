"""[report] The reproduction of Liu, Liu & Meng (2018), section 4, rendered: figures, animation, report.md / report.html.

:func:`run_reproduction` (also ``flexarm.reproduce``, the command ``flexarm reproduce``) runs the case study
of :mod:`flexarm.experiments.reproduce` (runs, measures, claims, data files) with the renderer of this
package, and writes the report (docs/report.md).

Modules: :mod:`.pipeline` (``run_reproduction``, :class:`ReproductionRenderer`: the figure tasks queued in
the experiment's parallel maps, then the documents), :mod:`.figures` (Figs. 4-11, the first screen's and the
stated arm's figures, the animation, the layout check), :mod:`.writer` (``report.md`` / ``report.html``),
:mod:`.extended_figures` and :mod:`.extended_writer` (the robustness studies' figures and sections),
:mod:`.cli` (``flexarm reproduce``).  The document model is :mod:`flexarm.report.document`.
"""

from .pipeline import ReproductionRenderer, run_reproduction

__all__ = ["run_reproduction", "ReproductionRenderer"]
