"""Benchmark: loop-at-a-time margins (:func:`flexarm.analysis.linearization.loop_margins`) and what they replaced.

For the sampled loops of the paper's three schemes on the default arm (both joints, theta_2 = 0, 1, 3 rad) it
measures, in one process, alternated, best of ``--rounds`` (CPU time):

* **margins**: :func:`loop_margins` as flexarm runs it (crossovers located on the exact response at the grid
  points and solved there);
* **FRD locator**: the step it replaced, :func:`control.stability_margins` on an interpolating
  :class:`control.FrequencyResponseData` of the same grid (python-control evaluates its spline frequency by
  frequency), which the earlier code ran before polishing the same crossovers;
* **response**: the exact response on the grid, flexarm's batched solves (``_response``) against ``L(s)`` of
  python-control;

and prints each total, the ratio, and the largest difference between the two responses.

    python benchmarks/bench_margins.py [--rounds 3] [--points 2000]

The host's load is printed before and after (compare the ratios, taken in the same minutes).
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import numpy as np


def _best(fn, rounds):
    best = np.inf
    for _ in range(rounds):
        t = time.process_time()
        fn()
        best = min(best, time.process_time() - t)
    return best


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--points", type=int, default=2000)
    args = p.parse_args(argv)

    import control

    import flexarm
    from flexarm.analysis import linearization as lin

    print(f"load average before: {os.getloadavg()}")
    arm = flexarm.cases.geared_two_link()
    loops = []
    for name in flexarm.controllers.PAPER_CONTROLLER_NAMES:
        ctrl = flexarm.controllers.from_paper(name, arm)
        for th2 in (0.0, 1.0, 3.0):
            loops += list(lin.joint_loop_margins(ctrl, (0.0, th2), sampled=True, points=args.points).loops)
    w_min = 0.05
    grids = [lin._frequency_grid(L, w_min, np.pi / L.dt * (1 - 1e-9), args.points) for L in loops]

    def margins():
        for L in loops:
            lin.loop_margins(L, w_min, None, args.points)

    def frd_locator():
        for L, g in zip(loops, grids):
            control.stability_margins(control.frd(lin._response(L, g), g, smooth=True), returnall=True)

    def ours():
        for L, g in zip(loops, grids):
            lin._response(L, g)

    def theirs():
        for L, g in zip(loops, grids):
            L(np.exp(1j * g * L.dt))

    rounds = max(1, args.rounds)
    res = {k: np.inf for k in ("margins", "frd", "ours", "theirs")}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for _ in range(rounds):  # alternated
            res["margins"] = min(res["margins"], _best(margins, 1))
            res["frd"] = min(res["frd"], _best(frd_locator, 1))
            res["ours"] = min(res["ours"], _best(ours, 1))
            res["theirs"] = min(res["theirs"], _best(theirs, 1))
        diff = max(np.abs(lin._response(L, g) - np.ravel(L(np.exp(1j * g * L.dt)))).max()
                   / np.abs(lin._response(L, g)).max() for L, g in zip(loops, grids))
    n = len(loops)
    sizes = sorted({L.A.shape[0] for L in loops})
    print(f"{n} sampled loops ({sizes} states), grids of {min(g.size for g in grids)}-{max(g.size for g in grids)} "
          f"points, best of {rounds}, CPU s:")
    print(f"  margins (loop_margins, whole)          {res['margins']:.3f}  ({1e3 * res['margins'] / n:.1f} ms a loop)")
    print(f"  python-control FRD locator (replaced)  {res['frd']:.3f}  ({res['frd'] / res['margins']:.1f}x the whole "
          "margins now)")
    print(f"  exact response, batched solves         {res['ours']:.3f}")
    print(f"  exact response, python-control L(s)    {res['theirs']:.3f}  ({res['theirs'] / res['ours']:.1f}x)")
    print(f"  largest relative difference of the two responses: {diff:.1e}")
    print(f"load average after: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
