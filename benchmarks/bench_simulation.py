"""Benchmark: closed-loop steps per second of the compiled simulator.

For each controller on liu2018 (2 links x 2 modes) and on 3x3 and 4x4 arms
(links x modes), times a 10 s run at dt = 0.5 ms (20,000 RK4 steps, controller
every step) once compiled, and compares with the plain-Python loop
(:mod:`flexarm.simulation._reference`) on a short run.  The timed run holds the
initial configuration (a Step to it, from rest): all 20,000 steps run and the
per-step work is the same as during a maneuver.  The paper's maneuver is also
run: with the paper's settings it diverges on the substitute arm liu2018 (see
docs/control.md), so it is timed over the steps it completed, printed too; on
geared_two_link (docs/case_studies.md) the whole 10 s maneuver runs.  Also prints
the start-up time of a new process that imports flexarm and simulates with the
on-disk numba cache.

    python benchmarks/bench_simulation.py [--quick]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from math import pi

import numpy as np

import flexarm
from flexarm.simulation._reference import simulate_reference
from flexarm.simulation.loop import prepare, run_compiled


def chain(n, m):
    links = [flexarm.Link(length=1.0, density=4.0, rigidity=400.0, tip_mass=2.0) for _ in range(n)]
    return flexarm.FlexibleArm(links, modes=m)


def steps_per_second(arm, ctrl, traj, duration, repeats=3):
    setup = prepare(arm, ctrl, traj, duration=duration, dt=5e-4)
    run_compiled(setup)  # compile / load cache
    best, steps = np.inf, 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        status, step, _, _ = run_compiled(setup)
        best = min(best, time.perf_counter() - t0)
        steps = step
    return steps / best, steps, status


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
ctrl = flexarm.controllers.from_paper("adrc-npd", arm)
t1 = time.perf_counter()
flexarm.simulate(arm, ctrl, flexarm.trajectories.Maneuver(final=(pi/3, pi/4), speed=(50.0, 50.0)), duration=0.01)
t2 = time.perf_counter()
print(f"{t1 - t0:.2f} {t2 - t1:.2f}")
"""


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--quick", action="store_true", help="only liu2018, fewer repeats")
    args = p.parse_args()
    duration = 10.0
    arms = [("liu2018 (2x2)", flexarm.cases.liu2018()), ("geared (2x2)", flexarm.cases.geared_two_link())]
    if not args.quick:
        arms += [("3x3", chain(3, 3)), ("4x4", chain(4, 4))]
    print(f"{'arm':<16}{'controller':<10}{'steps/s':>12}{'python steps/s':>16}{'speed-up':>10}"
          f"{'maneuver steps/s':>18}{'(steps before divergence)':>27}")
    for label, arm in arms:
        n = arm.n_joints
        hold = flexarm.trajectories.Step(final=[0.0] * n)
        traj = flexarm.trajectories.Maneuver(final=[pi / 3, pi / 4] + [pi / 6] * (n - 2), speed=[2.0] * n)
        for name in flexarm.controllers.CONTROLLER_NAMES:
            ctrl = flexarm.controllers.from_paper(name, arm, mu_resolution=19)
            sps, steps, status = steps_per_second(arm, ctrl, hold, duration, repeats=2 if args.quick else 3)
            assert status == 0 and steps == 20000
            py = python_steps_per_second(arm, ctrl, hold, steps=40)
            msps, msteps, mstatus = steps_per_second(arm, ctrl, traj, duration, repeats=2)
            tail = "finished" if mstatus == 0 else f"diverged after {msteps}"
            print(f"{label:<16}{name:<10}{sps:>12,.0f}{py:>16,.0f}{sps / py:>10,.0f}{msps:>18,.0f}{tail:>27}")
    out = subprocess.run([sys.executable, "-c", STARTUP], capture_output=True, text=True, check=True).stdout.split()
    print(f"new process: import + build controller {out[0]} s, first simulate call (cached kernels) {out[1]} s")


if __name__ == "__main__":
    main()
