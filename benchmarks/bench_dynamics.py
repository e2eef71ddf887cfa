"""Benchmark: cost of one evaluation of the accelerations of Eq. (1).

Prints the time per call of the compiled kernel called from compiled code
(the way the simulator calls it), for liu2018 and for n = 1..6 links and
m = 1..5 modes per link, next to the plain NumPy reference.  Shapes with
generated straight-line code (``SPECIALISED_MODES``) are marked ``*``; for
liu2018 the generic loops are timed as well.

Each time is the best over many short batches, so that other processes on the
machine disturb it little.  ``--geometric-nonlinearity`` times instead the
foreshortening option (``geometric_nonlinearity=True``) against the same arms
without it, in one process: per call of the accelerations (generated code for
(2, 2) and (3, 3) modes, the generic loops otherwise) and per step of the compiled
closed loop (``flexarm.simulate``, RK4, four evaluations of the dynamics per step, pasted into the
plant step, plus the controller).

    python benchmarks/bench_dynamics.py [--quick] [--geometric-nonlinearity]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit

import flexarm
from flexarm.model import _kernels as k
from flexarm.model import _reference as ref


def _make_loop(kernel):
    @njit
    def loop(reps, x, xd, tau, nmodes, off, length, c0, c1, c2, jtip, jhub, jrot, gear, v, sv, w, tip, slope, gravity, damping,
             fore2, fore3, fore4, stiff, M, H, rhs, L, work, xdd):
        acc = 0.0
        for r in range(reps):
            x[0] += 1e-9  # defeat hoisting
            kernel(x, xd, tau, nmodes, off, length, c0, c1, c2, jtip, jhub, jrot, gear, v, sv, w, tip, slope, gravity, damping,
                   fore2, fore3, fore4, stiff, M, H, rhs, L, work, xdd)
            acc += xdd[0]
        return acc

    return loop


# the accelerations as a compiled kernel of their own (the statements of the plant step; flexarm.model._kernels.
# accelerations_k, for Python callers, evaluates them through the plant step)
_loop = _make_loop(k._accelerations_kernel())


def kernel_args(arm) -> tuple:
    """The arguments of an accelerations kernel after ``reps`` in :data:`_loop`: a fixed random state and torque,
    the arm's arrays, scratch buffers."""
    N, n = arm.n_coordinates, arm.n_joints
    rng = np.random.default_rng(0)
    x = rng.normal(size=N) * 0.3
    x[n:] *= 0.01
    xd = rng.normal(size=N)
    tau = rng.normal(size=n)
    a = arm.arrays
    bufs = (np.empty((N, N)), np.empty(N), np.empty(N), np.empty((N, N)), np.empty((k.WORK_ROWS, N)), np.empty(N))
    return (x, xd, tau, *a.dynamics_args(), a.stiff, *bufs)


def compiled_cost(arm, reps=200_000, loop=None) -> float:
    """Best seconds per call over batches of ~1 ms, ``reps`` calls in all."""
    loop = _loop if loop is None else loop
    args = kernel_args(arm)
    loop(10, *args)
    t0 = time.perf_counter()
    loop(100, *args)
    batch = int(min(max(100, 1e-3 / max((time.perf_counter() - t0) / 100, 1e-9)), reps))
    best = np.inf
    for _ in range(max(3, reps // batch)):
        t0 = time.perf_counter()
        loop(batch, *args)
        best = min(best, (time.perf_counter() - t0) / batch)
    return best


def numpy_cost(arm, reps=20) -> float:
    N, n = arm.n_coordinates, arm.n_joints
    x = np.full(N, 0.1)
    xd = np.full(N, 0.2)
    tau = np.ones(n)
    ref.accelerations(arm, x, xd, tau)
    t0 = time.perf_counter()
    for _ in range(reps):
        ref.accelerations(arm, x, xd, tau)
    return (time.perf_counter() - t0) / reps


def chain(n, m):
    links = [flexarm.Link(length=1.0, density=2.0, rigidity=50.0, tip_mass=0.5) for _ in range(n)]
    return flexarm.FlexibleArm(links, modes=m)


def closed_loop_step_cost(plant, duration=1.0, repeat=3) -> float:
    """Best seconds per 0.5 ms step of ``flexarm.simulate`` (ADRC-NPD on the default arm's design model)."""
    from math import pi

    design = flexarm.cases.geared_two_link()
    ctrl = flexarm.controllers.from_paper("adrc-npd", design)
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))
    every = max(1, max(plant.modes) // 2) ** 2  # 1, 4 (m = 4): steps small enough for the plant's modes
    run = lambda: flexarm.simulate(design, ctrl, traj, duration=duration, dt=5e-4 / every,  # noqa: E731
                                   control_every=every, plant=plant, save_every=every)
    run()
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        run()
        best = min(best, (time.perf_counter() - t0) / (duration / 5e-4 * every))
    return best


def geometric_nonlinearity_table(reps):
    """ns per call of the accelerations and us per closed-loop step, option off / on, and the ratio."""
    arms = {
        "liu2018 (2, 2), generated": flexarm.cases.liu2018(),
        "geared_two_link (2, 2), generated": flexarm.cases.geared_two_link(),
        "deluca_siciliano1991 (3, 3), generated": flexarm.cases.deluca_siciliano1991(modes=3),
        "geared_two_link servo (4, 4), generic": flexarm.cases.geared_two_link(modes=4, mode_boundary="servo"),
        "geared_two_link servo (6, 6), generic": flexarm.cases.geared_two_link(modes=6, mode_boundary="servo"),
        "chain n=3 (2, 2, 2), generic": chain(3, 2),
    }
    print("geometric_nonlinearity: compiled accelerations, ns/call (off -> on, ratio)")
    for name, arm in arms.items():
        off = compiled_cost(arm, reps)
        on = compiled_cost(arm.replace(geometric_nonlinearity=True), reps)
        print(f"  {name:42s} {off * 1e9:7.0f} -> {on * 1e9:7.0f}   x {on / off:.2f}")
    print("geometric_nonlinearity: closed-loop step (flexarm.simulate, ADRC-NPD, RK4), us/step (off -> on, ratio)")
    for name, plant in (("geared_two_link (2, 2) plant, 0.5 ms", flexarm.cases.geared_two_link()),
                        ("geared_two_link servo (4, 4) plant, 0.125 ms", flexarm.cases.geared_two_link(
                            modes=4, mode_boundary="servo"))):
        off = closed_loop_step_cost(plant)
        on = closed_loop_step_cost(plant.replace(geometric_nonlinearity=True))
        print(f"  {name:42s} {off * 1e6:7.2f} -> {on * 1e6:7.2f}   x {on / off:.2f}")


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.add_argument("--geometric-nonlinearity", action="store_true",
                   help="time the foreshortening option against the arms without it")
    args = p.parse_args()
    reps = 100_000 if args.quick else 1_000_000
    if args.geometric_nonlinearity:
        geometric_nonlinearity_table(reps // 5)
        return
    arm = flexarm.cases.liu2018()
    c = compiled_cost(arm, reps)
    generic = compiled_cost(arm, reps, _make_loop(k._accelerations_kernel(())))
    tag = "generated code" if tuple(arm.modes) in k.SPECIALISED_MODES else "generic loops"
    print(f"liu2018 (n=2, m=2, N=6): compiled accelerations {c * 1e9:.0f} ns/call ({tag}; generic loops "
          f"{generic * 1e9:.0f} ns/call) (target < 1000 ns), NumPy reference {numpy_cost(arm) * 1e6:.0f} us/call")
    print()
    print("compiled ns/call (NumPy reference us/call in brackets; * generated code)")
    print("n \\ m " + "".join(f"{m:>19d}" for m in range(1, 6)))
    for n in range(1, 7):
        row = []
        for m in range(1, 6):
            a = chain(n, m)
            mark = "*" if tuple(a.modes) in k.SPECIALISED_MODES else " "
            row.append(f"{compiled_cost(a, reps // 10) * 1e9:8.0f}{mark}[{numpy_cost(a, 3) * 1e6:6.0f}]")
        print(f"{n:<5d} " + "".join(f"{r:>19s}" for r in row))


if __name__ == "__main__":
    main()
