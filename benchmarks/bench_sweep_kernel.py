"""Benchmark: a sweep's throughput against the compiled loop alone, batched against per case (issue 14).

The default arm (``geared_two_link``), ADRC-PD, the section 4.1 maneuver at speeds spread
over ``--speeds`` (rad/s, where the loop is stable on this arm), dt = 0.5 ms.  Prints, for
``--cases`` five-second cases (default 1,000):

(a) the kernel-only throughput: cases/s of just the compiled loop call
    (``flexarm.simulation.loop.compiled_loop_for(setup)(*args)``) on inputs prepared beforehand, one
    process, every case of the sweep;
(b) the sweep's throughput on ``--workers`` local processes (default 2), ``run_sweep`` end to end
    (start-up, every chunk written to the store, compaction) and its run phase only, batched
    (the default worker path, :mod:`flexarm.experiments.sweep.batch`) and per case
    (``batch=False``: one ``flexarm.simulate`` + metrics each);
(c) the ratio of (b) to ``workers x (a)`` (target >= 90 %), (a) and (b) alternated for ``--rounds`` rounds
    (default 3), each taking its fastest round (the machine is shared: one pass of each moved the ratio between
    76 % and 95 % for the same code);

then the same for ``--short-cases`` one-second cases (default 10,000; kernel-only on every
``--short-sample``-th case), and with ``--profile`` where a worker's time goes per case
(cProfile of ``run_chunk``, batched and per case, and the store's ``write_chunk``).

The machine is shared: read the ratios measured in the same run, not the absolute rates.

    python benchmarks/bench_sweep_kernel.py [--cases 1000] [--short-cases 10000] [--workers 2] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import shutil
import sys
import tempfile
import time
from pathlib import Path

from flexarm.experiments.sweep import build_spec, run_sweep
from flexarm.experiments.sweep.worker import blas_threads, build_case_inputs, case_realism, run_chunk, warmup
from flexarm.simulation.loop import compiled_loop_for, loop_arguments, prepare


def bench_spec(cases: int, duration: float, speeds: tuple[float, float], controller: str):
    return build_spec(case="geared_two_link", controller=controller, speed=f"{speeds[0]}:{speeds[1]}:{cases}",
                      duration=duration)


def kernel_only(spec, every: int = 1) -> tuple[float, float, int, int]:
    """``(wall s, CPU s of the loop calls, cases timed, cases that finished)`` over every ``every``-th case."""
    core = spec.core()
    total, cpu, timed, ok = 0.0, 0.0, 0, 0
    with blas_threads(1):
        for i, case in enumerate(spec.iter_cases()):
            if i % every:
                continue
            arm, ctrl, traj, plant, sim = build_case_inputs(core, case.params)
            sensors, actuators, _ = case_realism(core, case.params)
            setup = prepare(arm, ctrl, traj, sim["duration"], sim["dt"], plant, sim["control_every"],
                            sim["save_every"], divergence_limit=sim.get("divergence_limit"), sensors=sensors,
                            actuators=actuators)
            loop = compiled_loop_for(setup)
            args = loop_arguments(setup)
            c0, t0 = time.process_time(), time.perf_counter()
            status, _ = loop(*args)
            total += time.perf_counter() - t0
            cpu += time.process_time() - c0
            timed += 1
            ok += int(status) == 0
    return total, cpu, timed, ok


def _cpu_all() -> float:
    """CPU seconds of this process and of its reaped children (the sweep's worker processes)."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + r.ru_utime + r.ru_stime


def sweep_rate(spec, root: Path, name: str, workers: int, batch: bool):
    out = root / name
    shutil.rmtree(out, ignore_errors=True)
    c0, t0 = _cpu_all(), time.perf_counter()
    s = run_sweep(spec, out, workers=workers, engine="processes" if workers > 1 else "serial", progress=False,
                  batch=batch)
    wall = time.perf_counter() - t0
    cpu = _cpu_all() - c0
    shutil.rmtree(out, ignore_errors=True)
    return s, wall, cpu


def section(label, spec, root, workers, every, args):
    load = os.getloadavg()[0]
    print(f"\n== {label}: {spec.n_cases} cases of {spec.simulation['duration']:g} s, geared_two_link "
          f"{args.controller}, speeds {args.speeds[0]:g}..{args.speeds[1]:g} rad/s (load {load:.2f})")
    interleaved(spec, args.interleaved)
    if args.no_sweeps:
        return None
    # (a) and (b) alternate for --rounds rounds and each keeps its fastest round: on a shared machine a single
    # kernel-only pass and a single sweep, minutes apart, moved the ratio between 76 % and 95 % for the same code
    best_k, best_s = None, {}
    for rnd in range(args.rounds):
        k_s, k_cpu, k_n, k_ok = kernel_only(spec, every)
        if best_k is None or k_s < best_k[0]:
            best_k = (k_s, k_cpu, k_n, k_ok)
        walls = {}
        for batch in (True, False):
            s, wall, cpu = sweep_rate(spec, root, f"{label}-{batch}", workers, batch)
            walls[batch] = wall
            if batch not in best_s or wall < best_s[batch][1]:
                best_s[batch] = (s, wall, cpu)
        print(f"    round {rnd + 1}: kernel only {1e3 * k_s / k_n:.2f} ms per case; sweep {walls[True]:.2f} s batched, "
              f"{walls[False]:.2f} s per case (load {os.getloadavg()[0]:.2f})")
    k_s, k_cpu, k_n, k_ok = best_k
    a = k_n / k_s
    print(f"(a) kernel only, 1 process: {k_n} cases ({k_ok} finished), {1e3 * k_s / k_n:.2f} ms per case "
          f"({1e3 * k_cpu / k_n:.2f} ms CPU) = {a:.1f} cases/s (fastest of {args.rounds} rounds)")
    out = {}
    for batch in (True, False):
        s, wall, cpu = best_s[batch]
        e2e, run = s.ran / wall, s.ran / s.run_s
        out[batch] = e2e
        tag = "batched " if batch else "per case"
        print(f"(b) sweep, {s.workers} workers, {tag} (fastest of {args.rounds}): {s.ran} cases ({s.done} ok, "
              f"{s.failed} failed) in {wall:.2f} s "
              f"= {e2e:.1f} cases/s end to end ({run:.1f} cases/s in the run phase, chunks of up to "
              f"{s.chunk_size}, overhead {100 * s.overhead:.1f} %)")
        print(f"(c)   {tag}: {100 * e2e / (s.workers * a):5.1f} % of {s.workers} x kernel-only end to end, "
              f"{100 * run / (s.workers * a):5.1f} % in the run phase; CPU: {1e3 * cpu / s.ran:.2f} ms per case in "
              f"all processes, kernel share {100 * (k_cpu / k_n) / (cpu / s.ran):5.1f} %, "
              f"{cpu / wall:.2f} cores busy")
    print(f"    batched / per case: {out[True] / out[False]:.3f}x")
    return a, out


def interleaved(spec, cases: int, repeats: int = 3):
    """CPU ms per case in one process, the same ``cases`` cases, runs interleaved (best of ``repeats``): the compiled
    loop alone, a batched chunk, a per-case chunk.  Robust to the load of a shared machine (ratios of one run)."""
    core = spec.core()
    step = max(1, spec.n_cases // cases)
    chunk = [(c.case_id, c.params) for i, c in enumerate(spec.iter_cases()) if i % step == 0][:cases]
    sub = build_spec(case="geared_two_link", controller=spec.grid["controller"][0], duration=spec.simulation["duration"],
                     speed=",".join(repr(p["speed"]) for _, p in chunk))
    run_chunk({**core, "batch": True}, chunk[:2])
    run_chunk({**core, "batch": False}, chunk[:2])
    best = {"kernel": 1e9, "batched": 1e9, "per case": 1e9}
    for _ in range(repeats):
        _, k_cpu, k_n, _ = kernel_only(sub)
        best["kernel"] = min(best["kernel"], k_cpu / k_n)
        for label, batch in (("batched", True), ("per case", False)):
            c0 = time.process_time()
            with blas_threads(1):
                run_chunk({**core, "batch": batch}, chunk)
            best[label] = min(best[label], (time.process_time() - c0) / len(chunk))
    k = best["kernel"]
    print(f"(d) one worker, {len(chunk)} cases interleaved x {repeats} (CPU, best): kernel {1e3 * k:.2f} ms per case, "
          f"batched chunk {1e3 * best['batched']:.2f} ms ({100 * k / best['batched']:.1f} % kernel, "
          f"{1e3 * (best['batched'] - k):.2f} ms other), per-case chunk {1e3 * best['per case']:.2f} ms "
          f"({100 * k / best['per case']:.1f} % kernel, {1e3 * (best['per case'] - k):.2f} ms other); "
          f"batched / per case {best['per case'] / best['batched']:.3f}x")
    return best


def profile(spec, cases: int):
    core = spec.core()
    chunk = [(c.case_id, c.params) for i, c in zip(range(cases), spec.iter_cases())]
    run_chunk(core, chunk[:2])
    names = {"compiled loop (run_compiled)": "run_compiled", "prepare": "prepare",
             "SimulationResult (_build_result)": "_build_result", "metrics (SimulationResult.metrics)": "metrics",
             "metrics (output_metrics)": "output_metrics", "controller/plant look-up (build_case_inputs)":
             "build_case_inputs", "sensors/actuators (case_realism)": "case_realism"}
    for batch in (True, False):
        c = {**core, "batch": batch}
        pr = cProfile.Profile()
        t0 = time.perf_counter()
        pr.enable()
        run_chunk(c, chunk)
        pr.disable()
        wall = time.perf_counter() - t0
        st = pstats.Stats(pr)
        cum = {}
        for (_, _, fn), (_, _, tt, ct, _) in st.stats.items():
            cum[fn] = cum.get(fn, 0.0) + ct
        print(f"\nprofile of run_chunk, {len(chunk)} cases, {'batched' if batch else 'per case'}: "
              f"{1e3 * wall / len(chunk):.2f} ms per case under cProfile")
        for label, fn in names.items():
            if fn in cum:
                print(f"  {label:48s} {1e3 * cum[fn] / len(chunk):7.3f} ms per case (cumulative)")
        st.sort_stats("tottime").print_stats(12)
    # the parent's cost per chunk: writing its parquet part
    from flexarm.experiments.sweep.store import ResultStore

    rows = run_chunk(core, chunk).rows
    with tempfile.TemporaryDirectory() as tmp:
        store = ResultStore(Path(tmp) / "s", spec)
        try:
            times = []
            for _ in range(5):
                t0 = time.perf_counter()
                store.write_chunk([dict(r) for r in rows])
                times.append(time.perf_counter() - t0)
        finally:
            store.close()
    print(f"store.write_chunk of {len(rows)} rows: best {1e3 * min(times):.1f} ms, median "
          f"{1e3 * sorted(times)[2]:.1f} ms (in the sweep's parent process)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", type=int, default=1000, help="five-second cases (default 1000; 0: skip)")
    ap.add_argument("--short-cases", type=int, default=10000, help="one-second cases (default 10000; 0: skip)")
    ap.add_argument("--short-sample", type=int, default=10, help="kernel-only on every k-th short case (default 10)")
    ap.add_argument("--workers", type=int, default=2, help="sweep workers (default 2)")
    ap.add_argument("--controller", default="adrc-pd", help="controller (default adrc-pd)")
    ap.add_argument("--speeds", type=float, nargs=2, default=(1.0, 6.0), metavar=("LOW", "HIGH"),
                    help="maneuver speeds (rad/s, default 1 6)")
    ap.add_argument("--profile", action="store_true", help="profile a worker's chunk (cProfile)")
    ap.add_argument("--interleaved", type=int, default=40, help="cases of the interleaved CPU comparison (default 40)")
    ap.add_argument("--no-sweeps", action="store_true", help="only (d), the interleaved comparison (no (a)-(c))")
    ap.add_argument("--rounds", type=int, default=3,
                    help="rounds of (a) and (b), alternated; each keeps its fastest (default 3)")
    args = ap.parse_args(argv)
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()} at start (shared: read the ratios)")
    warmup()
    root = Path(tempfile.mkdtemp(prefix="bench_sweep_kernel_"))
    try:
        if args.profile:
            profile(bench_spec(200, 5.0, args.speeds, args.controller), 40)
        if args.cases:
            section("five-second cases", bench_spec(args.cases, 5.0, args.speeds, args.controller), root,
                    args.workers, 1, args)
        if args.short_cases:
            section("one-second cases", bench_spec(args.short_cases, 1.0, args.speeds, args.controller), root,
                    args.workers, args.short_sample, args)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(f"\nload average {os.getloadavg()} at end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
