"""Benchmark: closed-loop steps per second of the compiled simulator, and its compile / start-up times.

For each of the paper's controllers on liu2018 and geared_two_link (2 links x 2 modes) and on 3x3
and 4x4 arms (links x modes), times a 10 s run at dt = 0.5 ms (20,000 RK4 steps, controller every
step) of the contract's generated loop (:mod:`flexarm.simulation._loopgen`) and, in the same
process and interleaved, of the hand-written loop flexarm had before the controller contract
(``benchmarks/legacy_loop.py``, the speed anchor), and compares with the plain-Python loop
(:mod:`flexarm.simulation._reference`) on a short run.  The timed run holds the initial
configuration (a Step to it, from rest): all 20,000 steps run and the per-step work is the same as
during a maneuver.  The paper's maneuver is also run: with the paper's settings it diverges on the
substitute arm liu2018 (see docs/control.md), so it is timed over the steps it completed, printed
too; on geared_two_link (docs/case_studies.md) the whole 10 s maneuver runs.

Then, in new processes: the start-up of a process that imports flexarm and simulates with the
on-disk numba cache, and (``--cold``) the first simulation of each of the paper's three schemes
from an empty numba cache (``NUMBA_CACHE_DIR`` set to a new directory: every kernel and both
generated loops are compiled), then again from the cache it wrote.

    python benchmarks/bench_simulation.py [--quick] [--cold]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from math import pi
from pathlib import Path

import numpy as np

import flexarm
from flexarm.simulation._reference import simulate_reference
from flexarm.simulation.loop import prepare, run_compiled

sys.path.insert(0, str(Path(__file__).resolve().parent))
import legacy_loop  # noqa: E402


def chain(n, m):
    links = [flexarm.Link(length=1.0, density=4.0, rigidity=400.0, tip_mass=2.0) for _ in range(n)]
    return flexarm.FlexibleArm(links, modes=m)


def steps_per_second(arm, ctrl, traj, duration, repeats=3, legacy=True):
    """Best-of-``repeats`` steps/s of the new loop and (interleaved) of the legacy loop; steps done; status."""
    new = prepare(arm, ctrl, traj, duration=duration, dt=5e-4)
    old = legacy_loop.prepare(arm, ctrl, traj, duration=duration, dt=5e-4) if legacy else None
    run_compiled(new)  # compile / load cache
    if legacy:
        legacy_loop.run_legacy(old)
    best_new = best_old = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        status, step, _, _ = run_compiled(new)
        best_new = min(best_new, time.perf_counter() - t0)
        if legacy:
            t0 = time.perf_counter()
            legacy_loop.run_legacy(old)
            best_old = min(best_old, time.perf_counter() - t0)
    return step / best_new, (step / best_old if legacy else np.nan), step, status


def python_steps_per_second(arm, ctrl, traj, steps=40):
    setup = prepare(arm, ctrl, traj, duration=steps * 5e-4, dt=5e-4)
    t0 = time.perf_counter()
    simulate_reference(setup)
    return steps / (time.perf_counter() - t0)


STARTUP = """
import time; t0 = time.perf_counter()
import flexarm
from math import pi
arm = flexarm.cases.liu2018()
ctrls = [flexarm.controllers.from_paper(name, arm) for name in ("pd", "adrc-pd", "adrc-npd")]
t1 = time.perf_counter()
traj = flexarm.trajectories.Maneuver(final=(pi/3, pi/4), speed=(50.0, 50.0))
for c in ctrls:
    flexarm.simulate(arm, c, traj, duration=0.002)
t2 = time.perf_counter()
print(f"{t1 - t0:.2f} {t2 - t1:.2f}")
"""


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="only liu2018, fewer repeats")
    p.add_argument("--cold", action="store_true", help="also time the first simulation from an empty numba cache")
    args = p.parse_args()
    duration = 10.0
    arms = [("liu2018 (2x2)", flexarm.cases.liu2018()), ("geared (2x2)", flexarm.cases.geared_two_link())]
    if not args.quick:
        arms += [("3x3", chain(3, 3)), ("4x4", chain(4, 4))]
    print("steps/s, best of the repeats; new = generated loop of the contract, legacy = the hand-written loop "
          "before it (same process, runs interleaved); the machine may be shared: compare the ratio")
    print(f"{'arm':<15}{'controller':<10}{'new steps/s':>13}{'legacy':>11}{'new/legacy':>11}{'python':>9}"
          f"{'new/python':>11}{'maneuver':>10}  (maneuver: steps/s over the steps before divergence)")
    for label, arm in arms:
        n = arm.n_joints
        hold = flexarm.trajectories.Step(final=[0.0] * n)
        traj = flexarm.trajectories.Maneuver(final=[pi / 3, pi / 4] + [pi / 6] * (n - 2), speed=[2.0] * n)
        for name in flexarm.controllers.PAPER_CONTROLLER_NAMES:
            ctrl = flexarm.controllers.from_paper(name, arm, mu_resolution=19)
            sps, old, steps, status = steps_per_second(arm, ctrl, hold, duration, repeats=3 if args.quick else 5)
            assert status == 0 and steps == 20000
            py = python_steps_per_second(arm, ctrl, hold, steps=40)
            msps, _, msteps, mstatus = steps_per_second(arm, ctrl, traj, duration, repeats=2, legacy=False)
            tail = "finished" if mstatus == 0 else f"diverged after {msteps}"
            print(f"{label:<15}{name:<10}{sps:>13,.0f}{old:>11,.0f}{sps / old:>11.3f}{py:>9,.0f}{sps / py:>11,.0f}"
                  f"{msps:>10,.0f}  {tail}")
    out = subprocess.run([sys.executable, "-c", STARTUP], capture_output=True, text=True, check=True).stdout.split()
    print(f"new process, cached kernels: import + build the 3 controllers {out[0]} s, first simulate of each {out[1]} s")
    if args.cold:
        with tempfile.TemporaryDirectory() as cache:
            env = {**os.environ, "NUMBA_CACHE_DIR": cache}
            for label in ("empty numba cache", "the cache it wrote"):
                t0 = time.perf_counter()
                out = subprocess.run([sys.executable, "-c", STARTUP], capture_output=True, text=True, check=True,
                                     env=env).stdout.split()
                print(f"new process, {label}: import + build {out[0]} s, first simulate of pd, adrc-pd, adrc-npd "
                      f"{out[1]} s (process {time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
