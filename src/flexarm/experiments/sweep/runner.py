"""[experiments] Executing a sweep: chunking, engines (serial, local processes, threads, Dask), progress, signals.

Engines
-------
``"processes"`` (the local default for more than one worker)
    A :class:`concurrent.futures.ProcessPoolExecutor` of ``workers`` processes
    (default: every core this process may use), forked after the compiled
    kernels are loaded in the parent, so workers start at once.  The closed-loop
    kernel holds the GIL, so threads do not run cases in parallel: measured on
    the 2-core machine (``benchmarks/bench_sweep.py``), 2 threads give ~1x the
    single-process rate, 2 processes ~2x.
``"threads"``
    A thread pool (kept for comparison; see above).
``"serial"``
    In this process (the default for ``workers=1``).
``"dask"``
    A running Dask distributed cluster (``scheduler="tcp://HOST:PORT"`` or a
    ``distributed.Client``); workers need nothing but flexarm installed.

Cases go out in chunks (consecutive cases of the lazy case stream) with a
bounded number of chunks in flight, so neither the case list nor the results
are ever held in memory.  The chunk size is chosen so a chunk takes about
``CHUNK_SECONDS`` of worker time (the per-chunk cost -- a Dask round trip,
pickling, writing one parquet part -- is a few to a few tens of ms, i.e.
well under 5 %), but small enough that every worker gets several chunks: it
starts from an estimate of the case cost and follows the measured cost as
chunks come back (diverging cases stop early and are much cheaper), shrinking
towards the end so no worker is left with a long last chunk.  The first
estimate is measured (:func:`measure_case_seconds`: the spec's first case run
for a few hundred and a few thousand steps in this process), so the first
chunks, which a kill early in a sweep loses, are about ``CHUNK_SECONDS`` long
whatever the model's size (``benchmarks/bench_first_chunk.py``).
"""

from __future__ import annotations

import errno
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from itertools import islice

from ..common import default_workers
from .sweepspec import ENGINES, SweepSpec
from .store import ResultStore

__all__ = ["run_sweep", "SweepSummary", "SweepInterrupted", "auto_chunk_size", "default_workers", "measure_case_seconds",
           "open_engine"]

#: Target worker time of one chunk (s), per engine.
CHUNK_SECONDS = {"serial": 1.0, "processes": 1.0, "threads": 1.0, "dask": 2.0}
#: Rough cost of one case (s): fixed part + per RK4 step (liu2018 on this machine).
CASE_FIXED_S = 0.01
CASE_STEP_S = 3e-6


class _Terminate(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C."""


class _Deferred:
    """Hold SIGINT/SIGTERM while a finished chunk is written; raise them after (main thread only)."""

    def __init__(self):
        self.active = threading.current_thread() is threading.main_thread()
        self.caught = None
        self.saved = {}

    def _hold(self, signum, frame):
        self.caught = self.caught or signum

    def __enter__(self):
        if self.active:
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.saved[sig] = signal.signal(sig, self._hold)
        return self

    def __exit__(self, *exc):
        for sig, handler in self.saved.items():
            signal.signal(sig, handler)
        if self.caught is not None and exc[0] is None:
            raise _Terminate() if self.caught == signal.SIGTERM else KeyboardInterrupt()
        return False


@dataclass
class SweepSummary:
    """Outcome of :func:`run_sweep`."""

    out: str
    total: int
    done: int = 0
    failed: int = 0
    skipped: int = 0
    elapsed_s: float = 0.0
    run_s: float = 0.0
    engine: str = ""
    workers: int = 1
    chunk_size: int = 1
    chunks: int = 0
    worker_s: float = 0.0
    interrupted: str | None = None
    lost: int = 0
    extra: dict = field(default_factory=dict)

    @property
    def ran(self) -> int:
        return self.done + self.failed

    @property
    def remaining(self) -> int:
        """Cases of the spec not in the store after this run (interrupted, or lost to worker failures)."""
        return self.total - self.skipped - self.ran

    @property
    def cases_per_s(self) -> float:
        return self.ran / self.elapsed_s if self.elapsed_s > 0 else float("nan")

    @property
    def overhead(self) -> float:
        """1 - (worker time) / (workers x wall time of the run phase): scheduling, I/O and idle tails."""
        if self.run_s <= 0 or self.workers <= 0:
            return float("nan")
        return max(0.0, 1.0 - self.worker_s / (self.workers * self.run_s))

    def format(self) -> str:
        state = f"interrupted by {self.interrupted}" if self.interrupted else "finished"
        lines = [
            f"sweep {state}: {self.out}",
            f"  cases     {self.total} in the spec: {self.done} done, {self.failed} failed, {self.skipped} skipped "
            f"(already in the store), {self.remaining} remaining",
            f"  time      {self.elapsed_s:.2f} s ({self.run_s:.2f} s running), {self.cases_per_s:.2f} cases/s",
            f"  engine    {self.engine}, {self.workers} worker(s), {self.chunks} chunk(s) of up to {self.chunk_size} "
            f"case(s), overhead {100 * self.overhead:.1f} %" if self.ran else f"  engine    {self.engine}",
        ]
        if self.lost:
            lines.append(f"  lost      {self.lost} case(s) whose chunk failed outside the simulation (not recorded): "
                         + "; ".join(self.extra.get("errors", [])))
        if self.interrupted or self.lost:
            lines.append("  run the same command again to resume (finished cases are skipped)")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        return {"out": self.out, "total": self.total, "done": self.done, "failed": self.failed,
                "skipped": self.skipped, "remaining": self.remaining, "elapsed_s": self.elapsed_s,
                "run_s": self.run_s, "cases_per_s": self.cases_per_s, "engine": self.engine,
                "workers": self.workers, "chunk_size": self.chunk_size, "chunks": self.chunks,
                "overhead": self.overhead, "interrupted": self.interrupted, "lost": self.lost}


class SweepInterrupted(KeyboardInterrupt):
    """Raised by :func:`run_sweep` on SIGINT / SIGTERM after the store is left consistent; ``.summary``."""

    def __init__(self, summary: SweepSummary):
        super().__init__(summary.interrupted)
        self.summary = summary


def _max_steps(spec: SweepSpec) -> float:
    durations = spec.grid.get("duration", (spec.simulation["duration"],))
    dts = spec.grid.get("dt", (spec.simulation["dt"],))
    return max(durations) / min(dts)


def measure_case_seconds(spec: SweepSpec, short: int = 200, long: int = 4000) -> float | None:
    """Seconds one case of ``spec`` takes in this process, measured (``None`` if it cannot be built).

    Runs the spec's first case (``simulate`` and its metrics) for ``short`` and ``long``
    steps -- after one warm-up run that loads the compiled kernels, best of two each --
    and fits ``t = a + b * steps``: ``a`` is the per-run cost (set-up, metrics), ``b`` the
    cost of a step.  The estimate is ``CASE_FIXED_S + a + b * steps`` of the spec's
    longest case; it follows the model's size (links, modes), the sensors and actuators,
    and the machine's speed and load, which the fixed estimate of :func:`auto_chunk_size`
    does not.  A case that diverges early is cheaper, so the estimate errs towards small
    first chunks (the adaptive size follows the measured cost of the chunks after that).
    """
    from ...simulation.loop import SimulationDiverged, simulate
    from .worker import build_case_inputs, case_realism

    core = spec.core()
    params = {k: v[0] for k, v in spec.grid.items()}
    params.update({k: d.nominal for k, d in spec.distributions.items()})
    try:
        arm, ctrl, traj, plant, sim = build_case_inputs(core, params)
        sensors, actuators, _ = case_realism(core, params)
        dt = sim["dt"]
        n_steps = int(round(sim["duration"] / dt))

        def timed(steps, repeat=2):
            best, done = math.inf, steps
            for _ in range(repeat):
                t0 = time.perf_counter()
                try:
                    res = simulate(arm, ctrl, traj, duration=steps * dt, dt=dt, plant=plant, sensors=sensors,
                                   actuators=actuators, divergence_limit=sim.get("divergence_limit"))
                    done = steps
                except SimulationDiverged as exc:
                    res = exc.partial
                    done = max(1, int(round(exc.time / dt)))
                res.metrics()
                best = min(best, time.perf_counter() - t0)
            return best, done

        floor = (sensors.delay + 1 if sensors is not None else 1) + 1
        short, long = max(floor, min(short, n_steps)), max(floor, min(long, n_steps))
        timed(short, repeat=1)  # loads the kernels
        t1, d1 = timed(short)
        t2, d2 = timed(long)
    except Exception:  # the cases report their own errors; fall back to the fixed estimate
        return None
    if d2 > d1 and t2 > t1:
        per_step = (t2 - t1) / (d2 - d1)
        per_run = max(0.0, t1 - per_step * d1)
    else:  # the probe diverged early (or timing noise): an upper bound
        per_step, per_run = t2 / d2, 0.0
    return CASE_FIXED_S + per_run + per_step * _max_steps(spec)


def auto_chunk_size(spec: SweepSpec, to_run: int, slots: int, engine: str, case_seconds: float | None = None) -> int:
    """Cases per chunk: ~``CHUNK_SECONDS`` of work, and at least 4 chunks per worker slot.

    ``case_seconds`` is the cost of a case (:func:`measure_case_seconds`); without it a
    fixed estimate ``CASE_FIXED_S + CASE_STEP_S * steps`` (liu2018 on the test machine).
    """
    est = case_seconds if case_seconds is not None and case_seconds > 0 else CASE_FIXED_S + CASE_STEP_S * _max_steps(spec)
    by_time = math.ceil(CHUNK_SECONDS.get(engine, 1.0) / est)
    by_balance = math.ceil(max(to_run, 1) / (4 * max(slots, 1)))
    return int(max(1, min(by_time, by_balance, 1000)))


class _NoBar:
    def update(self, n=1):
        pass

    def set_postfix(self, **kw):
        pass

    def close(self):
        pass


def _progress_bar(total: int, enabled: bool):
    """A tqdm bar with ETA on stderr (none when disabled or tqdm is missing)."""
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - tqdm is optional
        return _NoBar()
    tqdm.monitor_interval = 0  # no monitor thread (workers may be forked later)
    return tqdm(total=total, unit="case", file=sys.stderr, smoothing=0.05, mininterval=0.5, dynamic_ncols=True,
                desc="sweep")


def check_runnable(spec: SweepSpec) -> None:
    """Build (not run) the first case of every controller: settings only the builders can check fail now."""
    from ...simulation.loop import prepare
    from .worker import build_case_inputs, case_realism

    core = spec.core()
    axes = {k: v[0] for k, v in spec.grid.items()}
    for name in spec.grid["controller"]:
        params = {**axes, "controller": name}
        # Monte Carlo parameters at their nominal values (a draw out of range fails as a case, not the spec)
        params.update({k: d.nominal for k, d in spec.distributions.items()})
        try:
            arm, ctrl, traj, plant, sim = build_case_inputs(core, params)
            sensors, actuators, _ = case_realism(core, params)
            prepare(arm, ctrl, traj, sim["duration"], sim["dt"], plant, sim["control_every"], sim["save_every"],
                    divergence_limit=sim.get("divergence_limit"), sensors=sensors, actuators=actuators)
        except ValueError as exc:
            shown = ", ".join(f"{k} = {v!r}" for k, v in params.items())
            raise ValueError(f"the spec's case ({shown}) cannot be built: {exc}") from None


def _chunks(cases, sizer):
    """Consecutive blocks of the case stream; ``sizer()`` gives the size of the next block."""
    it = iter(cases)
    while True:
        block = list(islice(it, sizer()))
        if not block:
            return
        yield [(c.case_id, c.params) for c in block]


class _AdaptiveSize:
    """Chunk size from the measured cost of a case: ~``target`` s of work per chunk, and never so
    large that the remaining cases make fewer than 2 chunks per worker slot (no straggling tail)."""

    def __init__(self, initial, target, slots, total, fixed=False):
        self.size = self.max_size = initial
        self.target = target
        self.slots = slots
        self.left = total  # cases not yet handed out
        self.fixed = fixed

    def __call__(self):
        size = min(self.size, self.left) if self.left > 0 else 1
        self.left -= size
        return max(1, size)

    def observe(self, worker_s, cases):
        if self.fixed or cases <= 0 or worker_s <= 0:
            return
        per_case = worker_s / cases
        by_time = math.ceil(self.target / per_case)
        by_balance = math.ceil(self.left / (2 * self.slots)) if self.left > 0 else 1
        self.size = int(max(1, min(by_time, by_balance, 1000)))
        self.max_size = max(self.max_size, self.size)


# ---------------------------------------------------------------------------
# engines: submit(chunk) -> handle; next_done() -> (handle, ChunkResult | Exception)
# ---------------------------------------------------------------------------
class _SerialEngine:
    name = "serial"

    def __init__(self, core, task=None):
        self.core = core
        self.queue = []
        self.slots = 1
        self.task = task

    def submit(self, chunk):
        self.queue.append(chunk)
        return chunk

    def next_done(self):
        from .worker import run_chunk

        chunk = self.queue.pop(0)
        return chunk, (self.task or run_chunk)(self.core, chunk)

    def close(self, cancel=False):
        self.queue.clear()


class _FuturesEngine:
    def __init__(self, core, workers, kind, task=None):
        import concurrent.futures as cf
        import multiprocessing as mp

        from .worker import _worker_init, run_chunk

        self.cf = cf
        self.core = core
        self.slots = workers
        self.name = kind
        self.run_chunk = task or run_chunk
        if kind == "threads":
            self.ex = cf.ThreadPoolExecutor(max_workers=workers)
        else:
            method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
            self.ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(method),
                                             initializer=_worker_init)
        self.pending = {}

    def submit(self, chunk):
        try:
            fut = self.ex.submit(self.run_chunk, self.core, chunk)
        except self.cf.BrokenExecutor as exc:  # a worker died earlier: this chunk is lost too
            fut = self.cf.Future()
            fut.set_exception(exc)
        self.pending[fut] = chunk
        return fut

    def next_done(self):
        done, _ = self.cf.wait(list(self.pending), return_when=self.cf.FIRST_COMPLETED)
        fut = next(iter(done))
        chunk = self.pending.pop(fut)
        try:
            return chunk, fut.result()
        except Exception as exc:  # the chunk as a whole failed (e.g. a worker process died)
            return chunk, exc

    def close(self, cancel=False):
        if not cancel:
            self.ex.shutdown(wait=True)
            return
        self.ex.shutdown(wait=False, cancel_futures=True)
        procs = getattr(self.ex, "_processes", None) or {}
        for p in list(procs.values()):
            try:
                p.terminate()
            except Exception:  # pragma: no cover
                pass
        for p in list(procs.values()):
            try:
                p.join(timeout=5)
            except Exception:  # pragma: no cover
                pass


class _DaskEngine:
    name = "dask"

    def __init__(self, core, scheduler, task=None):
        from distributed import Client, as_completed

        from .worker import run_chunk, warmup

        if isinstance(scheduler, str):
            try:
                self.client = Client(scheduler, timeout="30s")
            except (OSError, TimeoutError) as exc:
                raise ValueError(f"scheduler = {scheduler!r} is not allowed: must be the address of a running "
                                 f"Dask scheduler, e.g. 'tcp://HOST:8786' ({type(exc).__name__}: {exc})") from None
            self.own = True
        else:
            self.client = scheduler
            self.own = False
        self.run_chunk = task or run_chunk
        self.core = core
        info = self.client.scheduler_info()
        workers = info.get("workers", {})
        if not workers:
            self.client.wait_for_workers(1, timeout=60)
            workers = self.client.scheduler_info().get("workers", {})
        self.slots = max(1, sum(w.get("nthreads", 1) for w in workers.values()))
        # load flexarm's kernels on every worker before the clock of the cases starts
        warm = [self.client.submit(warmup, pure=False, workers=[addr], allow_other_workers=False)
                for addr in workers]
        self.client.gather(warm)
        self.ac = as_completed()
        self.pending = {}

    def submit(self, chunk):
        fut = self.client.submit(self.run_chunk, self.core, chunk, pure=False)
        self.pending[fut.key] = (fut, chunk)
        self.ac.add(fut)
        return fut

    def next_done(self):
        fut = next(self.ac)
        _, chunk = self.pending.pop(fut.key)
        try:
            return chunk, fut.result()
        except Exception as exc:
            return chunk, exc
        finally:
            fut.release()

    def close(self, cancel=False):
        if cancel and self.pending:
            try:
                self.client.cancel([f for f, _ in self.pending.values()])
            except Exception:  # pragma: no cover
                pass
        self.pending.clear()
        if self.own:
            try:
                self.client.close(timeout=10)
            except Exception:  # pragma: no cover
                pass


def _check_scheduler(scheduler):
    """``None``, a Dask scheduler address (``"tcp://HOST:PORT"``, ``"HOST:PORT"``) or a ``distributed.Client``."""
    from ..._validation import describe

    if scheduler is None:
        return None
    if isinstance(scheduler, str):
        import re

        if not re.fullmatch(r"(?:[a-z][a-z0-9+.-]*://)?(?:\[[0-9a-fA-F:]+\]|[^\s:/\[\]]+):\d{1,5}", scheduler):
            raise ValueError(f"scheduler = {describe(scheduler)} is not allowed: must be the address of a Dask "
                             f"scheduler, 'tcp://HOST:PORT' or 'HOST:PORT' (e.g. 'tcp://127.0.0.1:8786')")
        return scheduler
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - the dask extra is not installed
        Client = ()
    if not (Client and isinstance(scheduler, Client)):
        raise TypeError(f"scheduler must be a Dask scheduler address (str) or a distributed.Client, got "
                        f"{describe(scheduler)} of type {type(scheduler).__name__}")
    return scheduler
def open_engine(core, *, workers: int = 1, scheduler=None, engine: str = "auto", task=None):
    """An engine running ``task(core, chunk)`` (default :func:`~flexarm.experiments.sweep.worker.run_chunk`).

    The sweep's engines for other experiments built on its workers (the tuner,
    :mod:`flexarm.experiments.tune`): ``submit(chunk)``, ``next_done() -> (chunk, result or Exception)``,
    ``close(cancel=False)``, ``slots`` (parallel workers), ``name``.  ``engine`` as in :func:`run_sweep`;
    ``task`` must be a module-level function (it is pickled to the workers).  Local processes are forked from
    this process: load the compiled kernels here first (:func:`~flexarm.experiments.sweep.worker.warmup`).
    """
    if engine not in ENGINES:
        raise ValueError(f"engine = {engine!r} is not allowed: must be one of {', '.join(map(repr, ENGINES))}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r} is not allowed: must be an integer >= 1")
    if engine == "auto":
        engine = "dask" if scheduler is not None else ("serial" if workers == 1 else "processes")
    if engine == "dask":
        if scheduler is None:
            raise ValueError("engine = 'dask' needs a scheduler address (--scheduler tcp://HOST:PORT)")
        return _DaskEngine(core, scheduler, task=task)
    if scheduler is not None:
        raise ValueError(f"engine = {engine!r} cannot use a scheduler: use engine 'dask' (or 'auto')")
    if engine == "serial":
        return _SerialEngine(core, task=task)
    return _FuturesEngine(core, workers, engine, task=task)


# ---------------------------------------------------------------------------
def run_sweep(spec: SweepSpec, out, *, workers: int | None = None, scheduler=None, engine: str | None = None,
              chunk_size: int | None = None, progress: bool = True, compact: bool = True,
              max_in_flight: int | None = None, batch: bool | None = None) -> SweepSummary:
    """Run every case of ``spec`` not yet in the store ``out``; returns a :class:`SweepSummary`.

    Parameters
    ----------
    spec : SweepSpec
    out : path
        Result store directory (created; resumed when it holds results of the same spec).
    workers : int, optional
        Local workers (default: spec ``[execution]``, else the cores this process may use,
        :func:`~flexarm.experiments.common.default_workers`).  Ignored with a scheduler.
    scheduler : str or distributed.Client, optional
        Dask scheduler address (``"tcp://HOST:PORT"``) or a client: run on that cluster.
    engine : {"auto", "serial", "processes", "threads", "dask"}
        ``"auto"``: Dask with a scheduler, else serial for one worker and processes otherwise.
    chunk_size : int, optional
        Cases per chunk (default: :func:`auto_chunk_size`).
    progress : bool
        Show a progress bar with ETA on stderr.
    compact : bool
        Merge the store's parquet parts into one file when the sweep completes.
    max_in_flight : int, optional
        Chunks in flight at once (default 2 per worker, 1 serial).
    batch : bool, optional
        Run the cases of a chunk batched (:mod:`flexarm.experiments.sweep.batch`: the same rows, bit for bit,
        with less Python work per case); default the spec's ``[execution] batch``, else ``True``.  Time series
        are always run case by case.

    Raises
    ------
    ValueError
        Invalid settings, before any case runs.
    SweepInterrupted
        On SIGINT/SIGTERM (a ``KeyboardInterrupt``), after the running chunks
        are dropped; finished chunks are in the store and a rerun resumes.
    """
    from ..._validation import boolean, describe, path_like
    from .._cli import check_output_dir

    t_start = time.perf_counter()
    if not isinstance(spec, SweepSpec):
        raise ValueError(f"spec must be a flexarm.experiments.sweep.SweepSpec, got {describe(spec)} of type "
                         f"{type(spec).__name__}")
    out = check_output_dir("out", path_like("out", out))
    progress = boolean("progress", progress)
    compact = boolean("compact", compact)
    ex = spec.execution
    batch = boolean("batch", batch if batch is not None else ex.get("batch", True))
    scheduler = _check_scheduler(scheduler if scheduler is not None else ex.get("scheduler"))
    engine = engine if engine is not None else (ex.get("engine") or "auto")
    if not isinstance(engine, str) or engine not in ENGINES:
        raise ValueError(f"engine = {describe(engine)} is not allowed: must be one of {', '.join(map(repr, ENGINES))}")
    if workers is None:
        workers = ex.get("workers") or default_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {describe(workers)} is not allowed: must be an integer >= 1")
    chunk_size = chunk_size if chunk_size is not None else ex.get("chunk_size")
    if chunk_size is not None and (isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1):
        raise ValueError(f"chunk_size = {describe(chunk_size)} is not allowed: must be an integer >= 1")
    if max_in_flight is not None and (isinstance(max_in_flight, bool) or not isinstance(max_in_flight, int)
                                      or max_in_flight < 1):
        raise ValueError(f"max_in_flight = {describe(max_in_flight)} is not allowed: must be an integer >= 1 or None")
    if engine == "auto":
        engine = "dask" if scheduler is not None else ("serial" if workers == 1 else "processes")
    if engine == "dask" and scheduler is None:
        raise ValueError("engine = 'dask' needs a scheduler address (--scheduler tcp://HOST:PORT)")
    if engine != "dask" and scheduler is not None:
        raise ValueError(f"engine = {engine!r} cannot use a scheduler: use engine 'dask' (or 'auto')")

    check_runnable(spec)
    store = ResultStore(out, spec)  # takes the store's lock (StoreLocked if another sweep writes it)
    try:
        return _run_locked(spec, store, out, workers, scheduler, engine, chunk_size, progress, compact, max_in_flight,
                           t_start, batch)
    except OSError as exc:
        if exc.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", -1)):
            raise OSError(exc.errno, f"{exc.strerror} while writing the result store {out} (the finished chunks are "
                                     "kept, no temporary file is left): free space and run the same sweep again to "
                                     "resume", exc.filename) from None
        raise
    finally:
        store.close()


def _run_locked(spec, store, out, workers, scheduler, engine, chunk_size, progress, compact, max_in_flight, t_start,
                batch=True):
    done_ids = store.done_ids()
    summary = SweepSummary(out=str(out), total=spec.n_cases, engine=engine)

    def pending():
        for case in spec.iter_cases():
            if case.case_id in done_ids:
                continue
            yield case

    if done_ids:
        skipped = sum(1 for c in spec.iter_cases() if c.case_id in done_ids)
    else:
        skipped = 0
    summary.skipped = skipped
    to_run = spec.n_cases - skipped

    core = {**spec.core(), "batch": batch}
    eng = None
    bar = None
    interrupted = None
    finished = False
    in_flight = 0
    old_term = None
    if threading.current_thread() is threading.main_thread():
        def _on_term(signum, frame):
            raise _Terminate()

        old_term = signal.signal(signal.SIGTERM, _on_term)
    try:
        if to_run > 0:
            if engine == "processes":
                from .worker import warmup

                warmup(core)  # forked workers inherit the loaded kernels
                eng = _FuturesEngine(core, workers, "processes")
            elif engine == "threads":
                eng = _FuturesEngine(core, workers, "threads")
            elif engine == "serial":
                eng = _SerialEngine(core)
            else:
                eng = _DaskEngine(core, scheduler)
            summary.workers = eng.slots
            # the first chunks hold ~CHUNK_SECONDS of work at the measured case cost (a kill early loses little);
            # no need to measure when every worker gets only a couple of cases anyway
            few = math.ceil(max(to_run, 1) / (4 * max(eng.slots, 1))) <= 2
            size = chunk_size or auto_chunk_size(spec, to_run, eng.slots, engine,
                                                 case_seconds=None if few else measure_case_seconds(spec))
            sizer = _AdaptiveSize(size, CHUNK_SECONDS.get(engine, 1.0), eng.slots, to_run, fixed=bool(chunk_size))
            summary.chunk_size = size
            window = max_in_flight or (2 * eng.slots if engine != "serial" else 1)
            chunks = _chunks(pending(), sizer)
            t_run = time.perf_counter()
            summary.run_s = -t_run  # completed below (or on interruption)
            exhausted = False

            def fill():
                nonlocal in_flight, exhausted
                while not exhausted and in_flight < window:
                    chunk = next(chunks, None)
                    if chunk is None:
                        exhausted = True
                        return
                    eng.submit(chunk)
                    in_flight += 1

            fill()
            bar = _progress_bar(to_run, progress)
            while in_flight:
                chunk, result = eng.next_done()
                in_flight -= 1
                if isinstance(result, Exception):
                    # the chunk as a whole failed (a worker died, the cluster went away): not a case failure,
                    # so nothing is recorded and a rerun retries these cases
                    summary.lost += len(chunk)
                    errors = summary.extra.setdefault("errors", [])
                    if len(errors) < 5:
                        errors.append(f"{type(result).__name__}: {result}")
                    bar.update(len(chunk))
                    fill()
                    continue
                rows, blob, wsec = result.rows, result.timeseries, result.worker_s
                with _Deferred():  # a finished chunk is always stored whole
                    store.write_chunk(rows, blob)
                n_failed = sum(1 for r in rows if r["status"] != "ok")
                summary.failed += n_failed
                summary.done += len(rows) - n_failed
                summary.worker_s += wsec
                summary.chunks += 1
                sizer.observe(summary.worker_s, summary.ran)
                summary.chunk_size = sizer.max_size
                bar.update(len(rows))
                if summary.failed:
                    bar.set_postfix(failed=summary.failed, refresh=False)
                fill()
            summary.run_s = time.perf_counter() - t_run
        finished = True
    except KeyboardInterrupt as exc:
        if summary.run_s < 0:
            summary.run_s += time.perf_counter()
        interrupted = "SIGTERM" if isinstance(exc, _Terminate) else "SIGINT"
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
        if bar is not None:
            bar.close()
        if eng is not None:
            try:
                eng.close(cancel=not finished)
            except KeyboardInterrupt:  # pragma: no cover - a second Ctrl-C while shutting down
                eng.close(cancel=True)
    if interrupted is None and compact:
        store.compact()
    summary.elapsed_s = time.perf_counter() - t_start
    if interrupted is not None:
        summary.interrupted = interrupted
        raise SweepInterrupted(summary)
    return summary
