"""[experiments] A scale model of a sweep on a Dask cluster: cases/s versus workers and chunk size.

:func:`flexarm.experiments.sweep.run_sweep` on a Dask cluster is a pipeline of three
kinds of servers (``runner._DaskEngine`` and ``runner._run_locked``):

* **the client** (one thread, the process that called ``run_sweep``): pickles and
  submits a chunk, and for every finished chunk receives and unpickles its rows and
  writes them as one parquet part (``ResultStore.write_chunk``: an ``fsync`` per part),
  then submits the next chunk -- strictly one after the other;
* **the scheduler** (one process): a service time per task;
* **the workers** (``W`` of them, one thread each): a fixed cost per task (unpickling the
  chunk, pickling its result) plus ``chunk x case_s`` of simulation.

At most ``window = 2 W`` chunks are in flight (the runner's bound).  A task travels
client -> scheduler -> worker and back; ``latency_s`` is the round trip of a no-op task
not spent in the three servers (network, event loops).

:func:`simulate_sweep` is a discrete-event simulation of that pipeline (list scheduling
of the chunks on the earliest free worker, the client processing arrivals in order);
:func:`client_bound`, :func:`scheduler_bound` and :func:`worker_bound` are its asymptotes: the client
handles at most ``1 / client_s(chunk)`` chunks per second, the scheduler ``1 / scheduler_s``, ``W`` workers at most
``W / (worker_task_s + chunk case_s)`` chunks per second.  Its inputs, :class:`TaskCosts`,
are measured on a local cluster (``benchmarks/bench_dask_scale.py``), which also checks the
model against measured 1- and 2-worker sweeps (``docs/sweeps.md``).  What it leaves out:
CPU contention between the client, the scheduler and workers on one machine, a
scheduler's cost growing with the number of workers, and network bandwidth.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, fields

from ..._validation import integer_at_least, nonnegative, positive

__all__ = ["TaskCosts", "SweepPrediction", "simulate_sweep", "client_bound", "scheduler_bound", "worker_bound"]


@dataclass(frozen=True)
class TaskCosts:
    """Measured costs of one sweep task (seconds); every field finite and >= 0 (``case_s`` > 0).

    Attributes
    ----------
    case_s : float
        Worker time of one case (simulation, metrics, row), > 0.
    latency_s : float
        Round trip of a no-op task not spent in the client, scheduler or worker servers.
    scheduler_s : float
        Scheduler service time per task (serial: one scheduler).
    worker_task_s : float
        Worker's fixed cost per task (unpickling the chunk, pickling the result, run_chunk's set-up).
    submit_s, submit_per_case_s : float
        Client time to pickle and send one chunk: fixed + per case.
    result_s, result_per_case_s : float
        Client time to receive and unpickle one chunk's result: fixed + per case.
    store_s, store_per_case_s : float
        Client time to write one chunk's parquet part: fixed (the ``fsync``) + per row.
    """

    case_s: float
    latency_s: float = 0.0
    scheduler_s: float = 0.0
    worker_task_s: float = 0.0
    submit_s: float = 0.0
    submit_per_case_s: float = 0.0
    result_s: float = 0.0
    result_per_case_s: float = 0.0
    store_s: float = 0.0
    store_per_case_s: float = 0.0

    def __post_init__(self):
        for f in fields(self):
            check = positive if f.name == "case_s" else nonnegative
            object.__setattr__(self, f.name, check(f"TaskCosts.{f.name}", getattr(self, f.name)))

    def client_s(self, chunk: int) -> float:
        """Client time per chunk of ``chunk`` cases: submit + result + store write."""
        return (self.submit_s + self.result_s + self.store_s
                + chunk * (self.submit_per_case_s + self.result_per_case_s + self.store_per_case_s))

    def task_s(self, chunk: int) -> float:
        """Worker time per chunk of ``chunk`` cases."""
        return self.worker_task_s + chunk * self.case_s


@dataclass(frozen=True)
class SweepPrediction:
    """Outcome of :func:`simulate_sweep`: makespan (s), cases/s, the efficiency against ``W / case_s``, the bound."""

    cases: int
    workers: int
    chunk: int
    makespan_s: float
    cases_per_s: float
    efficiency: float
    limited_by: str


def client_bound(costs: TaskCosts, chunk: int) -> float:
    """Cases/s the client can take at most: ``chunk / client_s(chunk)`` (inf for a free client)."""
    c = costs.client_s(chunk)
    return math.inf if c == 0 else chunk / c


def scheduler_bound(costs: TaskCosts, chunk: int) -> float:
    """Cases/s the scheduler can dispatch at most: ``chunk / scheduler_s`` (inf for a free scheduler)."""
    return math.inf if costs.scheduler_s == 0 else chunk / costs.scheduler_s


def worker_bound(costs: TaskCosts, chunk: int, workers: int) -> float:
    """Cases/s ``workers`` workers can give at most: ``workers chunk / task_s(chunk)``."""
    return workers * chunk / costs.task_s(chunk)


def simulate_sweep(costs: TaskCosts, cases: int, chunk: int, workers: int, window: int | None = None) -> SweepPrediction:
    """Discrete-event simulation of a sweep of ``cases`` cases in chunks of ``chunk`` on ``workers`` workers.

    The client submits ``window`` chunks (default ``2 workers``, the runner's bound), then
    takes the finished chunks in order of arrival: for each, its result and store costs,
    then the submission of the next chunk.  A submitted chunk passes the scheduler (serial,
    ``scheduler_s`` each) and starts on the worker that is free first, ``latency_s / 2``
    after leaving the scheduler; its result reaches the client ``latency_s / 2`` after the
    worker finishes.  The makespan ends when the client has stored the last chunk.

    Parameters
    ----------
    costs : TaskCosts
    cases, chunk, workers : int
        Cases of the sweep (>= 1), cases per chunk (>= 1; the last chunk holds the rest), workers (>= 1).
    window : int, optional
        Chunks in flight (>= 1); default ``2 workers``.

    Returns
    -------
    SweepPrediction
        ``efficiency`` is ``cases_per_s / (workers / case_s)``; ``limited_by`` names the
        smallest of the three asymptotes (``"client"``, ``"scheduler"`` or ``"workers"``).
    """
    if not isinstance(costs, TaskCosts):
        raise TypeError(f"costs must be a TaskCosts, got {type(costs).__name__}")
    cases = integer_at_least("cases", cases, 1)
    chunk = integer_at_least("chunk", chunk, 1)
    workers = integer_at_least("workers", workers, 1)
    window = 2 * workers if window is None else integer_at_least("window", window, 1)
    sizes = [chunk] * (cases // chunk) + ([cases % chunk] if cases % chunk else [])
    half = 0.5 * costs.latency_s
    free = [0.0] * workers  # a heap of the workers' free times
    arrivals: list[tuple[float, int, int]] = []  # (arrival at the client, sequence, chunk size)
    client = 0.0
    sched = 0.0
    nxt = 0
    in_flight = 0
    seq = 0

    def submit(size):
        nonlocal client, sched, seq, in_flight
        client += costs.submit_s + size * costs.submit_per_case_s
        sched = max(sched, client) + costs.scheduler_s
        start = max(sched + half, heapq.heappop(free))
        end = start + costs.task_s(size)
        heapq.heappush(free, end)
        heapq.heappush(arrivals, (end + half, seq, size))
        seq += 1
        in_flight += 1

    while nxt < len(sizes) and in_flight < window:
        submit(sizes[nxt])
        nxt += 1
    while arrivals:
        t, _, size = heapq.heappop(arrivals)
        in_flight -= 1
        client = max(client, t) + costs.result_s + costs.store_s + size * (costs.result_per_case_s
                                                                          + costs.store_per_case_s)
        while nxt < len(sizes) and in_flight < window:
            submit(sizes[nxt])
            nxt += 1
    rate = cases / client
    bounds = {"workers": worker_bound(costs, chunk, workers), "scheduler": scheduler_bound(costs, chunk),
              "client": client_bound(costs, chunk)}
    return SweepPrediction(cases=cases, workers=workers, chunk=chunk, makespan_s=client, cases_per_s=rate,
                           efficiency=rate * costs.case_s / workers, limited_by=min(bounds, key=bounds.get))
