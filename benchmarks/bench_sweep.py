"""Benchmark: throughput of a sweep (liu2018, ADRC-NPD, 5 s per case).

The sweep is the paper's speed study at the section 4.2 payload: ``--cases``
maneuver speeds in [1, 50] rad/s, payload increase 24.75 kg, ADRC-NPD, 5 s of
simulated time each.  Prints

* the single-case speed: ``flexarm.simulate`` + metrics of a sample of the
  same cases in a plain loop in this process (warm, one BLAS thread -- the
  workers' setting -- and, for reference, the default BLAS threads);
* cases/s of the sweep for 1 worker (serial), 2 local processes, 2 threads
  and a Dask cluster (2 worker processes, 1 thread each: a local cluster
  started here, or ``--scheduler ADDRESS``), each into a fresh store;
* the ratio of each parallel rate to ``workers x single-case speed`` (target >= 80 %).

    python benchmarks/bench_sweep.py [--cases 1000] [--engines serial,processes,threads,dask] [--scheduler ADDR]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import flexarm
from flexarm.experiments.sweep import build_spec, run_sweep
from flexarm.experiments.sweep.worker import blas_threads, build_case_inputs, warmup


def bench_spec(cases: int, duration: float):
    return build_spec(controller="adrc-npd", speed=f"1:50:{cases}", payload="24.75", duration=duration)


def single_case_speed(spec, sample: int, blas: int | None) -> tuple[float, int]:
    """Cases/s of simulate + metrics over ``sample`` cases spread over the spec, in this process."""
    core = spec.core()
    step = max(1, spec.n_cases // sample)
    cases = [c for i, c in enumerate(spec.iter_cases()) if i % step == 0][:sample]
    inputs = [build_case_inputs(core, c.params) for c in cases]  # controllers/plants built outside the clock
    ok = 0

    def run():
        nonlocal ok
        ok = 0
        t0 = time.perf_counter()
        for arm, ctrl, traj, plant, sim in inputs:
            try:
                flexarm.simulate(arm, ctrl, traj, duration=sim["duration"], dt=sim["dt"], plant=plant).metrics()
                ok += 1
            except Exception:
                pass
        return time.perf_counter() - t0

    c0 = time.process_time()
    if blas is None:
        t = run()
    else:
        with blas_threads(blas):
            t = run()
    cpu = time.process_time() - c0
    return len(inputs) / t, ok, cpu / len(inputs)


def _cpu_children() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _dask_cpu(client) -> float:
    return sum(client.run(time.process_time).values())


def start_local_cluster(n_workers: int):
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None)
    return cluster, Client(cluster)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", type=int, default=1000, help="cases in the sweep (default 1000)")
    ap.add_argument("--duration", type=float, default=5.0, help="simulated time per case (s, default 5)")
    ap.add_argument("--sample", type=int, default=40, help="cases timed for the single-case speed (default 40)")
    ap.add_argument("--engines", default="serial,processes,threads,dask",
                    help="comma-separated engines to time (default serial,processes,threads,dask)")
    ap.add_argument("--workers", type=int, default=2, help="parallel workers (default 2)")
    ap.add_argument("--scheduler", help="use this Dask scheduler instead of starting a local cluster")
    ap.add_argument("--keep", help="keep the stores under this directory")
    args = ap.parse_args(argv)

    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    spec = bench_spec(args.cases, args.duration)
    print(f"sweep: {spec.n_cases} cases, liu2018 ADRC-NPD, payload +24.75 kg, speed 1..50 rad/s, "
          f"{args.duration:g} s each (dt 0.5 ms)")
    warmup(spec.core())
    single1, ok1, cpu1 = single_case_speed(spec, args.sample, blas=1)
    single_default, _, cpu_default = single_case_speed(spec, args.sample, blas=None)
    print(f"single case (plain simulate + metrics, {args.sample} cases of the sweep, {ok1} ok): "
          f"{single1:.2f} cases/s with 1 BLAS thread ({1e3 * cpu1:.0f} ms CPU/case), "
          f"{single_default:.2f} cases/s with the default BLAS threads ({1e3 * cpu_default:.0f} ms CPU/case)")
    ref = max(single1, single_default)
    ref_cpu = min(cpu1, cpu_default)

    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    results = {}
    for engine in [e.strip() for e in args.engines.split(",") if e.strip()]:
        out = root / engine
        shutil.rmtree(out, ignore_errors=True)
        cluster = client = None
        kw = {}
        if engine == "serial":
            kw = dict(workers=1, engine="serial")
        elif engine in ("processes", "threads"):
            kw = dict(workers=args.workers, engine=engine)
        elif engine == "dask":
            if args.scheduler:
                kw = dict(scheduler=args.scheduler)
            else:
                cluster, client = start_local_cluster(args.workers)
                kw = dict(scheduler=client)
        else:
            print(f"unknown engine {engine!r}", file=sys.stderr)
            return 2
        try:
            dask_client = kw.get("scheduler") if engine == "dask" else None
            if isinstance(dask_client, str):
                from distributed import Client

                client = dask_client = Client(dask_client)
            if dask_client is not None:
                kw["scheduler"] = dask_client
                from flexarm.experiments.sweep.worker import warmup as _w

                dask_client.run(_w)  # load the kernels outside the clock, as run_sweep does
            cpu0 = time.process_time() + _cpu_children() + (_dask_cpu(dask_client) if dask_client else 0.0)
            t0 = time.perf_counter()
            s = run_sweep(spec, out, progress=False, **kw)
            wall = time.perf_counter() - t0
            cpu = time.process_time() + _cpu_children() + (_dask_cpu(dask_client) if dask_client else 0.0) - cpu0
        finally:
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()
        rate = s.ran / wall
        ideal = s.workers * ref
        results[engine] = rate
        print(f"{engine:9s}: {s.workers} worker(s), {s.ran} cases ({s.done} ok, {s.failed} failed) in {wall:7.2f} s "
              f"= {rate:6.2f} cases/s, chunks of {s.chunk_size}, overhead {100 * s.overhead:4.1f} %, "
              f"{100 * rate / ideal:5.1f} % of {s.workers} x single-case speed")
        print(f"{'':11s}CPU: {cpu / wall:4.2f} cores busy on average, {1e3 * cpu / max(s.ran, 1):.0f} ms CPU/case "
              f"({100 * ref_cpu * s.ran / cpu:5.1f} % CPU efficiency vs the single-case loop)")
    if not args.keep:
        shutil.rmtree(root, ignore_errors=True)
    load1 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"machine: {os.cpu_count()} cores, 1-min load average {load0:.2f} at start, {load1:.2f} at end "
          "(other processes' load lowers the parallel figures)")
    print("note: a case that diverges stops there (see ok/failed), so the rates depend on the current physics; "
          "the single-case loop runs the same cases")
    if "processes" in results and "threads" in results:
        pick = "processes" if results["processes"] >= results["threads"] else "threads"
        print(f"local engine: {pick} ({results['processes']:.2f} vs {results['threads']:.2f} cases/s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
