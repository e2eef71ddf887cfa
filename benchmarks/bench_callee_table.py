"""Benchmark: generated loops that call the plant step and the design model by address against linked copies.

The generated closed loop (:mod:`flexarm.simulation._loopgen`) calls the plant step
(:func:`flexarm.simulation._kernels.advance_k`) and the design model
(:func:`~flexarm.simulation._kernels.design_model_k`) through the table of
:mod:`flexarm.simulation._callee_table`.  This script builds, for each named controller on the default arm,
the same generated source once more with the two names bound to the kernels themselves (numba then links a copy
of each into the loop, the form before the table) and measures, in one process:

* **compile**: CPU time of compiling each form from scratch (uncached ``numba.njit`` of the same source; the
  callees themselves are compiled or loaded beforehand), the two forms alternated, best of ``--compile-rounds``;
* **per step**: CPU time per step of a 2 s maneuver of each form on the same arrays, interleaved, best of
  ``--rounds``; and whether the saved signals are bitwise the same.

    python benchmarks/bench_callee_table.py [--controllers pd,adrc-npd,ct-lqr] [--rounds 25] [--compile-rounds 2]

The host's load is printed before and after (the figures are comparable only on an otherwise idle machine).
"""

from __future__ import annotations

import argparse
import os
import time
from math import pi

import numba
import numpy as np

import flexarm
from flexarm.simulation import _kernels as sk
from flexarm.simulation import _loopgen
from flexarm.simulation import loop as sim_loop
from flexarm.simulation.loop import LOOP_ARGUMENTS, compiled_loop_for, loop_arguments, prepare


def loop_forms(setup):
    """``{"by address": dispatcher, "linked": factory}``: the loop as flexarm builds it, and a function that
    returns a fresh, uncached dispatcher of the same source whose plant step and design model are the kernels
    themselves (with ``linked=False``: of the table form)."""
    table = compiled_loop_for(setup)
    name = table.py_func.__name__
    src = _loopgen.loop_source(sim_loop._loop_plan_of(setup), name)

    def fresh(linked):
        ns = dict(table.py_func.__globals__)
        if linked:
            ns["advance_k"], ns["design_model_k"] = sk.advance_k, sk.design_model_k
        exec(compile(src, f"<{name} {'linked' if linked else 'by address'}>", "exec"), ns)
        return numba.njit(nogil=True, no_cfunc_wrapper=True)(ns[name])

    return table, fresh


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--controllers", default="pd,adrc-npd,ct-lqr")
    p.add_argument("--rounds", type=int, default=25, help="interleaved rounds of the per-step timing")
    p.add_argument("--compile-rounds", type=int, default=2, help="alternated compilations of each form")
    opts = p.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    arm = flexarm.cases.get_case(flexarm.cases.DEFAULT_CASE)
    traj = flexarm.trajectories.Maneuver(final=[pi / 3, pi / 4], speed=[2.0, 2.0])
    print(f"{'controller':12s} {'compile linked':>15s} {'by address':>11s} {'saved':>13s}   "
          f"{'us/step linked':>15s} {'by address':>11s} {'ratio':>6s}  bitwise")
    for name in opts.controllers.split(","):
        setup = prepare(arm, flexarm.controllers.build(name, arm), traj, duration=2.0)
        table, fresh = loop_forms(setup)
        table(*loop_arguments(setup))  # callees registered, the table form compiled or loaded
        compile_s = {True: [], False: []}
        linked = None
        for r in range(opts.compile_rounds):
            for form in ((True, False) if r % 2 == 0 else (False, True)):
                disp = fresh(form)
                t = time.process_time()
                disp(*loop_arguments(setup))
                compile_s[form].append(time.process_time() - t)
                if form:
                    linked = disp
        n_steps = int(setup.arg("ipar")[0])
        best = {True: np.inf, False: np.inf}
        outs = {}
        for r in range(opts.rounds):
            for form, disp in (((True, linked), (False, table)) if r % 2 == 0 else ((False, table), (True, linked))):
                args = loop_arguments(setup)
                t = time.process_time()
                disp(*args)
                best[form] = min(best[form], (time.process_time() - t) / n_steps * 1e6)
                outs[form] = args[LOOP_ARGUMENTS.index("outs")]
        same = all(np.array_equal(a, b) for a, b in zip(outs[True], outs[False]))
        c_link, c_tab = min(compile_s[True]), min(compile_s[False])
        print(f"{name:12s} {c_link:13.2f} s {c_tab:9.2f} s {c_link - c_tab:6.2f} s {100 * (c_link - c_tab) / c_link:3.0f} %"
              f"   {best[True]:15.3f} {best[False]:11.3f} {best[False] / best[True]:6.3f}  {same}", flush=True)
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
