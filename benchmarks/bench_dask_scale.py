"""Benchmark: a scale model of a sweep on a Dask cluster, calibrated and checked on a local cluster (issue 14).

1. Measures the per-task costs of :class:`flexarm.experiments.sweep.scale.TaskCosts` on a
   ``distributed.LocalCluster`` (processes, one thread each) on this machine: the round trip of a
   no-op task, the pipelined per-task cost of Dask (a burst of no-op tasks), the pickling of a chunk
   (spec core + cases) and of its result rows, the store's ``write_chunk`` (parquet + fsync), the
   worker's fixed cost per chunk and the cost of a case (the default arm, ADRC-PD, ``--duration`` s).
2. Checks the model: ``run_sweep`` on the local cluster with 1 and 2 workers, fixed chunk sizes,
   measured cases/s of the run phase next to the model's prediction for the same sweep.
3. Prints the predicted cases/s (and efficiency against ``W / case_s``) for 1..256 workers and
   chunks of 10..1000 cases, a sweep of ``--model-cases`` cases, with the chunk size flexarm picks by
   default (``runner.auto_chunk_size`` and the adaptive size: ~2 s of work per chunk on Dask, at
   least 2-4 chunks per worker) and the model's best chunk.

The machine is shared (2 cores; the client, the scheduler and the workers share them): the measured
points are what this machine gave at that moment.

    python benchmarks/bench_dask_scale.py [--duration 5] [--check-cases 400] [--model-cases 100000] [--quick]
"""

from __future__ import annotations

import argparse
import math
import os
import pickle
import shutil
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from flexarm.experiments.sweep import build_spec, run_sweep
from flexarm.experiments.sweep.runner import CHUNK_SECONDS
from flexarm.experiments.sweep.scale import TaskCosts, simulate_sweep
from flexarm.experiments.sweep.worker import ChunkResult, run_chunk, warmup

WORKERS = (1, 2, 4, 8, 16, 32, 64, 128, 256)
CHUNKS = (10, 30, 100, 300, 1000)


def _noop(x):
    return x


def _spec(cases, duration):
    return build_spec(case="geared_two_link", controller="adrc-pd", speed=f"1:6:{cases}", duration=duration)


def _fit(xs, ys):
    """Least-squares ``y = a + b x`` (a, b >= 0)."""
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    b = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
    b = max(b, 0.0)
    return max(my - b * mx, 0.0), b


def _best(f, repeat=5):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times)


def measure_costs(client, spec, sizes=(10, 100, 1000)):
    """:class:`TaskCosts` measured on ``client``'s cluster and in this process; also returns the raw figures."""
    from flexarm.experiments.sweep.store import ResultStore

    raw = {}
    # round trip of a no-op task, one at a time
    for i in range(10):
        client.submit(_noop, i, pure=False).result()
    lat = []
    for i in range(100):
        t0 = time.perf_counter()
        client.submit(_noop, i, pure=False).result()
        lat.append(time.perf_counter() - t0)
    raw["round_trip_s"] = statistics.median(lat)
    # pipelined: a burst of no-op tasks
    burst = 2000
    t0 = time.perf_counter()
    client.gather(client.map(_noop, range(burst), pure=False))
    raw["burst_per_task_s"] = (time.perf_counter() - t0) / burst
    # the cost of a case in a worker (batched chunk, as the sweep runs it)
    core = {**spec.core(), "batch": True}
    cases = [(c.case_id, c.params) for c in spec.iter_cases()]
    sample = cases[:: max(1, len(cases) // 40)][:40]
    run_chunk(core, sample[:2])
    t0 = time.perf_counter()
    result = run_chunk(core, sample)
    case_s = (time.perf_counter() - t0) / len(sample)
    raw["case_s"] = case_s
    empty_s = _best(lambda: run_chunk(core, []), 20)
    # pickling of a chunk's arguments and of its result, vs chunk size
    row = result.rows[0]
    sub, sub_l, res_d, res_l, store_w = [], [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        store = ResultStore(Path(tmp) / "s", spec)
        try:
            for c in sizes:
                chunk = [cases[i % len(cases)] for i in range(c)]
                blob = pickle.dumps((core, chunk), protocol=5)
                sub.append(_best(lambda: pickle.dumps((core, chunk), protocol=5)))
                sub_l.append(_best(lambda: pickle.loads(blob)))
                rows = [dict(row, case_id=f"{i:016x}") for i in range(c)]
                res = ChunkResult(rows, None, 1.0, os.getpid())
                rblob = pickle.dumps(res, protocol=5)
                res_d.append(_best(lambda: pickle.dumps(res, protocol=5)))
                res_l.append(_best(lambda: pickle.loads(rblob)))
                store_w.append(_best(lambda: store.write_chunk([dict(r) for r in rows])))
        finally:
            store.close()
    submit = _fit(sizes, sub)
    result_l = _fit(sizes, res_l)
    store_fit = _fit(sizes, store_w)
    worker_fixed = empty_s + _fit(sizes, sub_l)[0] + _fit(sizes, res_d)[0]
    worker_per_case = _fit(sizes, sub_l)[1] + _fit(sizes, res_d)[1]
    raw.update(submit=submit, result=result_l, store=store_fit, worker_fixed=worker_fixed, empty_chunk_s=empty_s)
    sched = raw["burst_per_task_s"]
    costs = TaskCosts(case_s=case_s + worker_per_case, latency_s=max(0.0, raw["round_trip_s"] - sched),
                      scheduler_s=sched, worker_task_s=worker_fixed, submit_s=submit[0], submit_per_case_s=submit[1],
                      result_s=result_l[0], result_per_case_s=result_l[1], store_s=store_fit[0],
                      store_per_case_s=store_fit[1])
    return costs, raw


def default_chunk(costs: TaskCosts, cases: int, workers: int) -> int:
    """The chunk size flexarm settles on for a Dask sweep (runner.auto_chunk_size / _AdaptiveSize, steady state)."""
    by_time = math.ceil(CHUNK_SECONDS["dask"] / costs.case_s)
    by_balance = math.ceil(cases / (4 * workers))
    return int(max(1, min(by_time, by_balance, 1000)))


def check_points(spec, workers_list, chunks, costs_by_workers):
    from distributed import Client, LocalCluster

    print("\n== check: run_sweep on a local cluster (run phase) against the model (1-worker costs)")
    print("  (model: the 1-worker costs; model*: the same with the worker time per case this sweep measured, i.e. the "
          "cores the workers actually got on the shared machine)")
    print(f"{'workers':>7s} {'chunk':>6s} {'measured':>10s} {'model':>10s} {'model/meas.':>12s} {'case ms':>8s} "
          f"{'model*':>10s} {'model*/meas.':>13s}")
    out = []
    for w in workers_list:
        cluster = LocalCluster(n_workers=w, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
        try:
            client.run(warmup)
            # each worker builds the spec's controller once (its caches): outside the run phase, as in a long sweep
            first = [(c.case_id, c.params) for _, c in zip(range(1), spec.iter_cases())]
            client.run(run_chunk, spec.core(), first)
            if w not in costs_by_workers:  # for the record: the costs this cluster gives (the model uses the 1-worker ones)
                own, _ = measure_costs(client, spec)
                costs_by_workers[w] = own
                print(f"  ({w}-worker cluster's own costs: round trip {1e3 * (own.latency_s + own.scheduler_s):.2f} ms, "
                      f"burst {1e3 * own.scheduler_s:.2f} ms per task, case {1e3 * own.case_s:.2f} ms)")
            costs = costs_by_workers[1]
            for c in chunks:
                with tempfile.TemporaryDirectory() as tmp:
                    s = run_sweep(spec, Path(tmp) / "s", scheduler=client, chunk_size=c, progress=False)
                measured = s.ran / s.run_s
                model = simulate_sweep(costs, spec.n_cases, c, w).cases_per_s
                seen = s.worker_s / s.ran  # worker seconds per case in this sweep (load included)
                star = simulate_sweep(replace(costs, case_s=seen), spec.n_cases, c, w).cases_per_s
                out.append((w, c, measured, model, star))
                print(f"{w:7d} {c:6d} {measured:10.1f} {model:10.1f} {model / measured:12.3f} {1e3 * seen:8.2f} "
                      f"{star:10.1f} {star / measured:13.3f}")
        finally:
            client.close()
            cluster.close()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds per case (default 5)")
    ap.add_argument("--check-cases", type=int, default=400, help="cases of each measured sweep (default 400)")
    ap.add_argument("--check-chunks", default="10,50", help="chunk sizes of the measured sweeps (default 10,50)")
    ap.add_argument("--model-cases", type=int, default=100_000, help="cases of the modelled sweep (default 100000)")
    ap.add_argument("--quick", action="store_true", help="fewer measured points")
    args = ap.parse_args(argv)
    from distributed import Client, LocalCluster

    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()} (shared)")
    warmup()
    spec = _spec(args.check_cases, args.duration)
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    try:
        client.run(warmup)
        client.run(run_chunk, spec.core(), [(c.case_id, c.params) for _, c in zip(range(1), spec.iter_cases())])
        costs, raw = measure_costs(client, spec)
    finally:
        client.close()
        cluster.close()
    print("\n== measured per-task costs (1-worker LocalCluster, this process for pickling and the store)")
    print(f"round trip of a no-op task        {1e3 * raw['round_trip_s']:8.3f} ms")
    print(f"burst of no-op tasks, per task    {1e3 * raw['burst_per_task_s']:8.3f} ms  (scheduler_s)")
    print(f"case ({args.duration:g} s, batched worker)      {1e3 * raw['case_s']:8.3f} ms")
    print(f"empty run_chunk                   {1e3 * raw['empty_chunk_s']:8.3f} ms")
    for key, label in (("submit", "pickle a chunk (client)"), ("result", "unpickle a result (client)"),
                       ("store", "write_chunk (client)")):
        a, b = raw[key]
        print(f"{label:33s} {1e3 * a:8.3f} ms + {1e6 * b:7.2f} us per case")
    print(f"model: {costs}")
    chunks = [int(c) for c in args.check_chunks.split(",")]
    check_points(spec, (1,) if args.quick else (1, 2), chunks, {1: costs})

    n = args.model_cases
    print(f"\n== model: cases/s (efficiency vs W / case_s) for {n} cases of {args.duration:g} s, by workers and chunk")
    head = " ".join(f"{'chunk ' + str(c):>16s}" for c in CHUNKS)
    print(f"{'W':>4s} {head} {'default':>8s} {'at default':>16s} {'best chunk':>10s}")
    for w in WORKERS:
        cells = []
        for c in CHUNKS:
            p = simulate_sweep(costs, n, c, w)
            cells.append(f"{p.cases_per_s:9.0f} ({100 * p.efficiency:3.0f}%)")
        d = default_chunk(costs, n, w)
        pd_ = simulate_sweep(costs, n, d, w)
        grid = sorted({*CHUNKS, d, *range(10, 1001, 10)})
        best = max(grid, key=lambda c: simulate_sweep(costs, n, c, w).cases_per_s)
        pb = simulate_sweep(costs, n, best, w)
        print(f"{w:4d} {' '.join(f'{x:>16s}' for x in cells)} {d:8d} {pd_.cases_per_s:9.0f} ({100 * pd_.efficiency:3.0f}%)"
              f" {best:10d} ({100 * pb.efficiency:3.0f}%, {pb.limited_by})")
    print("default: the chunk flexarm settles on (CHUNK_SECONDS['dask'] = 2 s of work per chunk, at most a quarter of a "
          "worker's share); best: the model's best chunk in 10..1000 and what bounds it there")
    return 0


if __name__ == "__main__":
    sys.exit(main())
