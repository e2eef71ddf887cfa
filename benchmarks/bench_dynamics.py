"""Benchmark: cost of one evaluation of the accelerations of Eq. (1).

Prints the time per call of the compiled kernel called from compiled code
(the way the simulator calls it), for liu2018 and for n = 1..6 links and
m = 1..5 modes per link, next to the plain NumPy reference.

    python benchmarks/bench_dynamics.py [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit

import flexarm
from flexarm import _dynamics_kernels as k
from flexarm import _dynamics_reference as ref


@njit(cache=True)
def _loop(reps, x, xd, tau, nmodes, off, length, c0, c1, c2, jtip, jhub, v, sv, w, tip, slope, gravity, damping, stiff,
          M, H, rhs, L, work, xdd):
    acc = 0.0
    for r in range(reps):
        x[0] += 1e-9  # defeat hoisting
        k.accelerations_k(x, xd, tau, nmodes, off, length, c0, c1, c2, jtip, jhub, v, sv, w, tip, slope, gravity,
                          damping, stiff, M, H, rhs, L, work, xdd)
        acc += xdd[0]
    return acc


def compiled_cost(arm, reps=200_000) -> float:
    N, n = arm.n_coordinates, arm.n_joints
    rng = np.random.default_rng(0)
    x = rng.normal(size=N) * 0.3
    x[n:] *= 0.01
    xd = rng.normal(size=N)
    tau = rng.normal(size=n)
    a = arm.arrays
    bufs = (np.empty((N, N)), np.empty(N), np.empty(N), np.empty((N, N)), np.empty((k.WORK_ROWS, N)), np.empty(N))
    args = (x, xd, tau, *a.dynamics_args(), a.stiff, *bufs)
    _loop(10, *args)
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        _loop(reps, *args)
        best = min(best, (time.perf_counter() - t0) / reps)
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


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = p.parse_args()
    reps = 20_000 if args.quick else 200_000
    arm = flexarm.cases.liu2018()
    c = compiled_cost(arm, reps)
    print(f"liu2018 (n=2, m=2, N=6): compiled accelerations {c * 1e9:.0f} ns/call "
          f"(target < 1000 ns), NumPy reference {numpy_cost(arm) * 1e6:.0f} us/call")
    print()
    print("compiled ns/call (NumPy reference us/call in brackets)")
    print("n \\ m " + "".join(f"{m:>18d}" for m in range(1, 6)))
    for n in range(1, 7):
        row = []
        for m in range(1, 6):
            a = chain(n, m)
            row.append(f"{compiled_cost(a, reps // 4) * 1e9:8.0f} [{numpy_cost(a, 3) * 1e6:6.0f}]")
        print(f"{n:<5d} " + "".join(f"{r:>18s}" for r in row))


if __name__ == "__main__":
    main()
