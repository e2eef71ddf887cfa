"""Benchmark: per-step cost of the compiled closed loop against an anchor of its own, per part and per arm shape.

All figures come from one process, timed side by side (best of several interleaved repeats of
short runs, in CPU time of the process: ``time.process_time``), so that a shared machine disturbs
the ratios less than the absolute times; the load average is printed before and after.  Sections:

1. **Anchor**: a plain hand-written numba loop of the same model size -- RK4 at 0.5 ms, four
   calls of the arm's compiled dynamics per step (the separately compiled kernel of
   ``flexarm.model._kernels._accelerations_kernel``),
   a joint PD ``tau = -Kp theta - Kd dtheta`` computed inline every step -- and, next to it, the
   full closed loop of every paper controller and of the other built-ins, through the compiled
   loop ``flexarm.simulate`` generates (:mod:`flexarm.simulation._loopgen`), called directly on
   arrays prepared beforehand (no Python set-up in the timing): us per step and ratio to the anchor
   (issue 14 target: at most 1.3x for the paper's controllers on 2 links x 2 modes).
2. **Per part**: the controller's per-step share, from compositions with parts replaced one at a
   time (cumulatively) by the contract's "none" parts (``NoPrefilter``, no estimator,
   ``NoFastLaw``, ``NoDecoupling``) and the design-model evaluation switched off: the difference
   of per-step costs is the part's share.  Then the plant alone (RK4 of the same dynamics, no
   controller).
3. **simulate() per call**: wall time of ``flexarm.simulate`` for a 20-step run (the per-call
   set-up: validation, observer and measurement matrices, reference, result building) and per
   step of a 10 s run minus the kernel's per step (the per-step work outside the kernel); with
   the set-up caches of :mod:`flexarm.simulation.loop` cold (first call for a new controller
   and plant) and warm (the cases of a sweep after the first).
4. **Shapes**: for n = 1..6 links x m = 1..5 modes per link: per step of the closed loop
   (``--table-controller``, default adrc-npd), per call of the dynamics alone (compiled,
   called from compiled code; the two interleaved, so that a slow spell of the host hits both) and
   the ratio ``CL(n, m) / (CL(2, 2) * dyn(n, m) / dyn(2, 2))``: how the closed loop scales against
   the dynamics it integrates (issue 14 target <= 1.5);
   ``*`` marks shapes with generated straight-line dynamics.

    python benchmarks/bench_closed_loop.py [--quick] [--no-table] [--table-controller NAME]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from math import pi

import numpy as np
from numba import njit

import flexarm
from flexarm.control.contract import Controller, NoDecoupling, NoFastLaw, NoPrefilter
from flexarm.model import _kernels as dk
from flexarm.model._kernels import _borrow
from flexarm.simulation import loop as sim_loop
from flexarm.simulation._kernels import advance_k
from flexarm.simulation.loop import LOOP_ARGUMENTS, compiled_loop_for, prepare

DT = 5e-4
#: The dynamics as a separately compiled kernel (the anchor calls it four times per step; flexarm's own
#: ``accelerations_k`` is the plant step with a zero step, for Python callers).
accelerations_k = dk._accelerations_kernel()
#: CPU time of this process: on a shared machine it leaves out the time the process waits for a core
#: (wall-clock best-of-N is hopeless at a load of 10+ on 2 cores); ns resolution on Linux.
_clock = time.process_time


# ------------------------------------------------------------------------------------------------ anchor
@njit(cache=True)
def anchor_loop(n_steps, x, xd, kp, kd, dt, nmodes, off, length, c0, c1, c2, jtip, jhub, jrot, gear, v, sv, w, tip,
                slope, gravity, damping, fore2, fore3, fore4, stiff, M, H, rhs, L, work, stage, tau):
    """Hand-written closed loop: joint PD inline, RK4 with the torque held; returns the steps done."""
    nm, of, ln, a0, a1_, a2_ = _borrow(nmodes), _borrow(off), _borrow(length), _borrow(c0), _borrow(c1), _borrow(c2)
    jt, jh, jr, gr, vv, svv, ww, tp = _borrow(jtip), _borrow(jhub), _borrow(jrot), _borrow(gear), _borrow(v), \
        _borrow(sv), _borrow(w), _borrow(tip)
    sl, g, dm, f2, f3, f4, K = _borrow(slope), _borrow(gravity), _borrow(damping), _borrow(fore2), _borrow(fore3), \
        _borrow(fore4), _borrow(stiff)
    M, H, rhs, L, work, tau = _borrow(M), _borrow(H), _borrow(rhs), _borrow(L), _borrow(work), _borrow(tau)
    x, xd = _borrow(x), _borrow(xd)
    xs, vs, k1, k2, k3, k4 = (_borrow(stage[0]), _borrow(stage[1]), _borrow(stage[2]), _borrow(stage[3]),
                              _borrow(stage[4]), _borrow(stage[5]))
    N = x.shape[0]
    n = tau.shape[0]
    h2 = 0.5 * dt
    h6 = dt / 6.0
    for k in range(n_steps):
        for i in range(n):
            tau[i] = -kp * x[i] - kd * xd[i]
        ok = accelerations_k(x, xd, tau, nm, of, ln, a0, a1_, a2_, jt, jh, jr, gr, vv, svv, ww, tp, sl, g, dm, f2, f3,
                                f4, K, M, H, rhs, L, work, k1)
        for r in range(N):
            xs[r] = x[r] + h2 * xd[r]
            vs[r] = xd[r] + h2 * k1[r]
        ok &= accelerations_k(xs, vs, tau, nm, of, ln, a0, a1_, a2_, jt, jh, jr, gr, vv, svv, ww, tp, sl, g, dm, f2,
                                 f3, f4, K, M, H, rhs, L, work, k2)
        for r in range(N):
            xs[r] = x[r] + h2 * (xd[r] + h2 * k1[r])
            vs[r] = xd[r] + h2 * k2[r]
        ok &= accelerations_k(xs, vs, tau, nm, of, ln, a0, a1_, a2_, jt, jh, jr, gr, vv, svv, ww, tp, sl, g, dm, f2,
                                 f3, f4, K, M, H, rhs, L, work, k3)
        for r in range(N):
            xs[r] = x[r] + dt * (xd[r] + h2 * k2[r])
            vs[r] = xd[r] + dt * k3[r]
        ok &= accelerations_k(xs, vs, tau, nm, of, ln, a0, a1_, a2_, jt, jh, jr, gr, vv, svv, ww, tp, sl, g, dm, f2,
                                 f3, f4, K, M, H, rhs, L, work, k4)
        for r in range(N):
            v1 = xd[r]
            v2 = xd[r] + h2 * k1[r]
            v3 = xd[r] + h2 * k2[r]
            v4 = xd[r] + dt * k3[r]
            x[r] += h6 * (v1 + 2.0 * v2 + 2.0 * v3 + v4)
            xd[r] += h6 * (k1[r] + 2.0 * k2[r] + 2.0 * k3[r] + k4[r])
        if not ok:
            return k
    return n_steps


def _anchor_runner(arm, n_steps):
    N, n = arm.n_coordinates, arm.n_joints
    a = arm.arrays
    x0 = np.zeros(N)
    x0[:n] = 0.1  # a small initial error: the PD pulls it back, the state stays bounded
    bufs = (np.empty((N, N)), np.empty(N), np.empty(N), np.empty((N, N)), np.empty((dk.WORK_ROWS, N)),
            np.empty((6, N)), np.zeros(n))

    def run():
        x, xd = x0.copy(), np.zeros(N)
        done = anchor_loop(n_steps, x, xd, 50.0, 10.0, DT, *a.dynamics_args(), a.stiff, *bufs)
        if done != n_steps or not np.all(np.isfinite(x)):
            raise RuntimeError(f"anchor run failed after {done} steps")

    return run


# ------------------------------------------------------------------------------------------------ closed loop
def _kernel_runner(setup, design_model=True):
    """A function running the compiled loop of ``setup`` on fresh copies of its arrays (set-up outside timing)."""
    loop = compiled_loop_for(setup)
    base = list(setup.args)
    ix, ixd, ip = LOOP_ARGUMENTS.index("x"), LOOP_ARGUMENTS.index("xd"), LOOP_ARGUMENTS.index("ipar")
    if not design_model:
        base[ip] = base[ip].copy()
        base[ip][6] = 0

    def run():
        args = list(base)
        args[ix], args[ixd] = base[ix].copy(), base[ixd].copy()
        parts = setup.fresh_part_arrays()
        args[LOOP_ARGUMENTS.index("parts")] = parts
        args[LOOP_ARGUMENTS.index("sig_src")] = tuple(parts[j][list(setup.part_arrays[j]).index(key)].reshape(-1)
                                                      for _, j, key in setup.signals)
        status, step = loop(*args)
        if status != 0:
            raise RuntimeError(f"closed loop stopped with status {status} at step {step}")

    return run


def per_step(runners, n_steps, repeats):
    """Best seconds per step of each runner, the runners interleaved ``repeats`` times (first call warms up)."""
    for r in runners.values():
        r()
    best = {k: np.inf for k in runners}
    for _ in range(repeats):
        for k, r in runners.items():
            t0 = _clock()
            r()
            best[k] = min(best[k], (_clock() - t0) / n_steps)
    return best


def hold(arm):
    """A Step holding the initial configuration, from a small offset (the controller works every step)."""
    return flexarm.trajectories.Step(final=[0.0] * arm.n_joints)


def offset_x0(arm):
    x0 = np.zeros(arm.n_coordinates)
    x0[:arm.n_joints] = 0.1
    return x0


def setup_for(arm, ctrl, duration):
    return prepare(arm, ctrl, hold(arm), duration=duration, dt=DT, x0=offset_x0(arm))


def section_anchor(arm, duration, repeats, names):
    n_steps = int(round(duration / DT))
    runners = {"anchor": _anchor_runner(arm, n_steps)}
    for name in names:
        ctrl = flexarm.controllers.build(name, arm)
        runners[name] = _kernel_runner(setup_for(arm, ctrl, duration))
    best = per_step(runners, n_steps, repeats)
    print(f"\n1. closed loop per step, {arm.n_joints} links x {arm.modes} modes, {n_steps} RK4 steps of 0.5 ms, "
          f"best of {repeats} interleaved")
    print(f"{'loop':<16}{'us/step':>9}{'x anchor':>10}   target (paper controllers): <= 1.3x")
    for k, v in best.items():
        tag = ""
        if k in flexarm.controllers.PAPER_CONTROLLER_NAMES:
            tag = "  meets" if v / best["anchor"] <= 1.3 else f"  misses by {(v / best['anchor'] / 1.3 - 1) * 100:.0f}%"
        print(f"{k:<16}{v * 1e6:>9.3f}{v / best['anchor']:>10.3f}{tag}")
    return best


def _variants(ctrl):
    """Cumulative removals: (label, controller, design model on)."""
    out = [("full", ctrl, True)]
    # a plain Controller of the same parts (a PaperController derives its parts from its settings)
    c = Controller(name=ctrl.name, design_arm=ctrl.design_arm, prefilter=ctrl.prefilter, estimator=ctrl.estimator,
                   slow_law=ctrl.slow_law, decoupling=ctrl.decoupling, fast_law=ctrl.fast_law, eso_input=ctrl.eso_input)
    if not isinstance(c.prefilter, NoPrefilter):
        c = dataclasses.replace(c, prefilter=NoPrefilter())
        out.append(("- prefilter", c, True))
    for e in ctrl.estimator:
        c = dataclasses.replace(c, estimator=tuple(x for x in c.estimator if x is not e))
        out.append((f"- {type(e).__name__}", c, True))
    for role, none in (("fast_law", NoFastLaw()), ("decoupling", NoDecoupling())):
        if not isinstance(getattr(c, role), type(none)):
            had = c.needs_design_model
            c = dataclasses.replace(c, **{role: none})
            # the loop evaluates the design model's M, H only if a part needs them
            tail = " (+ design M, H)" if had and not c.needs_design_model else ""
            out.append((f"- {type(getattr(ctrl, role)).__name__}{tail}", c, True))
    if c.needs_design_model:
        out.append(("- design M, H", c, False))
    return out


@njit(cache=True)
def plant_only_loop(n_steps, x, xd, tau, dt, plant, stiff, bufs, stage, limits):
    """The loop's plant side alone (advance_k: RK4 and divergence checks), torque zero."""
    for k in range(n_steps):
        st = advance_k(x, xd, tau, dt, plant, stiff, bufs, stage, limits, 1.0e7)
        if st != 0:
            return k
    return n_steps


def section_parts(arm, duration, repeats, names):
    n_steps = int(round(duration / DT))
    print(f"\n2. the controller's per-step share, per part (cumulative removals; us per step, {arm.n_joints}x"
          f"{arm.modes}); the slow law and the loop's own work remain in the last line")
    N, n = arm.n_coordinates, arm.n_joints
    bufs = (np.empty((N, N)), np.empty(N), np.empty(N), np.empty((N, N)), np.empty((dk.WORK_ROWS, N)))
    a = arm.arrays

    def plant_run():
        x, xd = offset_x0(arm), np.zeros(N)
        plant_only_loop(n_steps, x, xd, np.zeros(n), DT, a.dynamics_args(), a.stiff, bufs, np.empty((6, N)),
                        np.full(N, 1e3))

    for name in names:
        ctrl = flexarm.controllers.build(name, arm)
        runners = {"anchor": _anchor_runner(arm, n_steps), "plant only": plant_run}
        labels = []
        for label, c, design in _variants(ctrl):
            runners[label] = _kernel_runner(setup_for(arm, c, duration), design_model=design)
            labels.append(label)
        best = per_step(runners, n_steps, repeats)
        print(f"{name}: anchor {best['anchor'] * 1e6:.3f} us, plant alone (RK4) {best['plant only'] * 1e6:.3f} us")
        prev = None
        for label in labels:
            v = best[label]
            share = "" if prev is None else f"   part's share {(prev - v) * 1e6:+.3f} us"
            print(f"   {label:<34}{v * 1e6:>9.3f} us/step{share}")
            prev = v
        print(f"   {'(what is left) - plant alone':<34}{(prev - best['plant only']) * 1e6:>9.3f} us/step "
              f"(slow law, sensors, bus, saving)")


def _clear_caches():
    """Empty the set-up caches of :mod:`flexarm.simulation.loop` (absent before they existed: a no-op)."""
    getattr(sim_loop, "clear_setup_caches", lambda: None)()


def section_overhead(arm, repeats):
    print("\n3. flexarm.simulate per call (set-up + result) and per step outside the kernel")
    print("cold: the set-up caches emptied (a new controller or plant), warm: a sweep's next case; build: the "
          "controller's construction (not in the other columns); CPU ms, best of the repeats")
    print(f"{'controller':<12}{'build ms':>9}{'cold ms':>9}{'warm ms':>9}{'per step outside kernel (us), 10 s run':>42}")
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4) + (pi / 6,) * (arm.n_joints - 2),
                                         speed=(2.0,) * arm.n_joints)
    for name in flexarm.controllers.PAPER_CONTROLLER_NAMES:
        # cold: a controller the caches have not seen (a new omega0 / new mu makes new matrices)
        colds, warms, builds = [], [], []
        for r in range(repeats):
            params = {"mu_resolution": 19 + r} if name == "pd" else {"eso_omega0": 20.0 + 0.1 * r}
            t0 = _clock()
            c = flexarm.controllers.build(name, arm, **params)
            builds.append(_clock() - t0)
            _clear_caches()
            flexarm.simulate(arm, c, traj, duration=0.01)  # compiled loop loaded; the caches now hold c's matrices
            _clear_caches()
            t0 = _clock()
            flexarm.simulate(arm, c, traj, duration=20 * DT)
            colds.append(_clock() - t0)
            t0 = _clock()
            flexarm.simulate(arm, c, traj, duration=20 * DT)
            warms.append(_clock() - t0)
        c = flexarm.controllers.build(name, arm)
        long = 10.0
        n_steps = int(round(long / DT))
        setup = prepare(arm, c, traj, duration=long, dt=DT)
        kern = _kernel_runner(setup)
        best_sim, best_k = np.inf, np.inf
        for _ in range(max(2, repeats // 2)):
            t0 = _clock()
            flexarm.simulate(arm, c, traj, duration=long)
            best_sim = min(best_sim, _clock() - t0)
            t0 = _clock()
            kern()
            best_k = min(best_k, _clock() - t0)
        outside = (best_sim - best_k - min(warms)) / n_steps
        print(f"{name:<12}{min(builds) * 1e3:>9.2f}{min(colds) * 1e3:>9.2f}{min(warms) * 1e3:>9.2f}"
              f"{outside * 1e6:>42.3f}")


def chain(n, m):
    links = [flexarm.Link(length=1.0, density=4.0, rigidity=400.0, tip_mass=2.0) for _ in range(n)]
    return flexarm.FlexibleArm(links, modes=m)


def _dynamics_runner(arm, calls):
    """A function making ``calls`` calls of the compiled accelerations from compiled code (the loop of
    ``benchmarks/bench_dynamics.py``) at a fixed random state."""
    import sys
    from pathlib import Path

    here = str(Path(__file__).resolve().parent)
    if here not in sys.path:
        sys.path.insert(0, here)
    from bench_dynamics import _loop, kernel_args

    args = kernel_args(arm)

    def run():
        _loop(calls, *args)

    return run


def section_table(ctrl_name, quick):
    shapes = [(n, m) for n in range(1, 7) for m in range(1, 6)]
    if quick:
        shapes = [(1, 1), (1, 2), (2, 1), (2, 2), (2, 3), (3, 2), (3, 3), (4, 4)]
    print(f"\n4. per-step cost by shape ({ctrl_name}, holding its initial configuration): closed loop (CL, us/step), "
          "dynamics alone (us/call), ratio CL / (CL(2,2) dyn / dyn(2,2)); target <= 1.5; * generated dynamics")
    runners = {}
    for n, m in shapes:
        arm = chain(n, m)
        duration = 0.5 if n * (m + 1) <= 12 else 0.1
        n_steps = int(round(duration / DT))
        ctrl = flexarm.controllers.build(ctrl_name, arm)
        # at rest at the held configuration (the default gains are not tuned for every shape: from an
        # offset some diverge); the work per step is the same arithmetic
        setup = prepare(arm, ctrl, hold(arm), duration=duration, dt=DT)
        # the closed loop and its dynamics alone (4 calls per step, as in the plant step)
        runners[(n, m)] = (n_steps, {"cl": _kernel_runner(setup), "dyn": _dynamics_runner(arm, 4 * n_steps)})
    # The host has slow spells that last from tens of ms to seconds and slow the closed loop more than its
    # dynamics (up to ~3x against ~1.5x, measured at the same moments: a larger working set), so the two are
    # interleaved (5 rounds) and the whole table is measured in 4 passes (1 with --quick), a shape's figures the
    # best over all of them.  Measured once per shape, one side after the other, the ratio came out bimodal
    # (~6x or ~10-12x the dynamics, a different set of shapes in each run)
    res = {shape: [np.inf, np.inf] for shape in shapes}
    for _ in range(1 if quick else 4):
        for shape, (n_steps, pair) in runners.items():
            best = per_step(pair, n_steps, 5)
            res[shape] = [min(res[shape][0], best["cl"]), min(res[shape][1], best["dyn"] / 4)]
    cl22, dyn22 = res[(2, 2)]
    print(f"{'n x m':<8}{'N':>4}{'CL us':>10}{'dyn us':>10}{'CL/dyn':>8}{'ratio':>8}")
    worst = 0.0
    for (n, m), (cl, dyn) in res.items():
        ratio = cl / (cl22 * dyn / dyn22)
        worst = max(worst, ratio)
        star = "*" if (m,) * n in dk.SPECIALISED_MODES else " "
        print(f"{n} x {m}{star:<3}{n * (m + 1):>4}{cl * 1e6:>10.2f}{dyn * 1e6:>10.3f}{cl / dyn:>8.2f}{ratio:>8.2f}")
    print(f"worst ratio {worst:.2f} (target <= 1.5: {'met' if worst <= 1.5 else 'missed'})")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="shorter runs, fewer repeats, fewer shapes")
    p.add_argument("--no-table", action="store_true", help="skip the n x m table")
    p.add_argument("--table-controller", default="adrc-npd")
    p.add_argument("--sections", default="1234", help="which sections to run, e.g. 3 or 12 (default all)")
    args = p.parse_args()
    print(f"load average (1, 5, 15 min) at start: {os.getloadavg()}  ({os.cpu_count()} cores)")
    arm = flexarm.cases.geared_two_link()
    duration = 0.5 if args.quick else 1.0  # short runs, many repeats: the best one is the least disturbed
    repeats = 5 if args.quick else 15
    builtins = [c for c in flexarm.controllers.controller_names() if "+" not in c]
    if "1" in args.sections:
        section_anchor(arm, duration, repeats, builtins)
    if "2" in args.sections:
        section_parts(arm, duration, repeats,
                      ["adrc-npd"] if args.quick else list(flexarm.controllers.PAPER_CONTROLLER_NAMES))
    if "3" in args.sections:
        section_overhead(arm, 3 if args.quick else 5)
    if "4" in args.sections and not args.no_table:
        section_table(args.table_controller, args.quick)
    print(f"\nload average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
