"""[experiments] Batched runs: the cases of a chunk through the compiled loop back to back, no result objects.

:func:`flexarm.experiments.sweep.worker.run_cases_batched` is what a sweep worker runs for a chunk when no time series
are kept (the default; ``run_sweep(..., batch=False)`` / ``[execution] batch = false``
turns it off).  The cases of a chunk share a controller structure (the spec varies
the controller settings slowest) and differ in their parameters -- speeds, payloads,
gains, noise seeds -- so, per chunk:

* the controller, the design model and the plant come from the worker's caches
  (:mod:`flexarm.experiments.sweep.worker`), the observer and measurement matrices
  from the set-up caches of :mod:`flexarm.simulation.loop`;
* each case's loop inputs are built by :func:`flexarm.simulation.loop.prepare` (the
  arrays :func:`flexarm.simulate` builds), and its generated loop runs on **one set of
  output arrays kept across the chunk** (:class:`OutputBuffers`; the loop writes every
  column of every row it saves, and only the rows it saved are read), so a case pays no
  allocation and no page faults for its outputs;
* the metrics are computed straight from the loop's outputs
  (:func:`flexarm.simulation.loop.output_metrics`: the functions and array layouts of
  :meth:`SimulationResult.metrics`), and a diverged case gets the message of
  :class:`flexarm.simulation.loop.SimulationDiverged` without its partial result, so no
  :class:`~flexarm.simulation.results.SimulationResult` (about twenty array copies and
  checks per case) is built.

The batched worker functions are :func:`flexarm.experiments.sweep.worker.run_cases_batched` and
:func:`~flexarm.experiments.sweep.worker.run_case_batched` (this module holds the buffers; the worker imports it).
The rows are bit-identical to :func:`flexarm.experiments.sweep.worker.run_case`'s (tested
in ``tests/test_sweep_batch.py``, for finished, diverged and failed cases, with sensors and
actuators).  A case whose controller has a part without a compiled step (the slow path)
goes through ``run_case``.  Throughput, batched against per case:
``benchmarks/bench_sweep_kernel.py`` (``docs/performance.md``).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import replace

__all__ = ["OutputBuffers"]


class OutputBuffers:
    """The compiled loop's output arrays, reused across the cases of a chunk (the last ``size`` shapes).

    :meth:`attach` returns a copy of a :class:`~flexarm.simulation.loop.LoopSetup` whose
    ``outs`` and ``sig_out`` are the kept arrays of the same shapes (the setup's own, on
    the first use of a shape).  A run overwrites every column of the rows it saves, and
    :func:`~flexarm.simulation.loop.output_metrics` reads only those rows.
    """

    def __init__(self, size: int = 4):
        self.size = size
        self.sets: OrderedDict = OrderedDict()

    def attach(self, setup):
        from ...simulation.loop import LOOP_ARGUMENTS

        i_outs, i_sig = LOOP_ARGUMENTS.index("outs"), LOOP_ARGUMENTS.index("sig_out")
        outs, sig = setup.args[i_outs], setup.args[i_sig]
        key = (tuple(a.shape for a in outs), tuple(a.shape for a in sig))
        kept = self.sets.get(key)
        if kept is None:
            kept = (outs, sig)
            self.sets[key] = kept
            while len(self.sets) > self.size:
                self.sets.popitem(last=False)
        else:
            self.sets.move_to_end(key)
        args = list(setup.args)
        args[i_outs], args[i_sig] = kept
        return replace(setup, args=tuple(args))
