"""Simulation layer: compile the closed-loop simulator ahead of the first run, in parallel, and say so.

numba compiles the closed loop (:func:`flexarm._simulation_kernels.closed_loop_k`) on its first call and
caches the machine code on disk (``__pycache__/*.nbi|*.nbc`` next to the sources), so only the first run
after installing (or after ``find src -name '*.nb[ic]' -delete``) pays for it.  Measured with
``benchmarks/bench_first_run.py`` on this project's 2-core machine, the compilation costs about 37 s of
CPU in one process: the plant's RK4 step with the generated accelerations code (``rk4_step_k``, ~16 s),
the controller update (``controller_step_k``, ~13 s) and the loop itself (~7 s, which links and optimises
the two again).  The two halves do not depend on each other, so :func:`compile_simulator` compiles them in
two processes at once, then the loop (which loads both from the cache), and the critical path drops to
about 23 s.  The compiled code is the same as a compilation in one process
(:func:`flexarm._simulation_kernels.callee_arguments` explains why; the benchmark checks it bit for bit).

:func:`simulator_cache_is_warm` tells whether this is needed; :func:`compile_simulator` does it, printing
:func:`notice` and a progress bar on stderr when asked to.
"""

from __future__ import annotations

import sys
import threading
import time

__all__ = ["simulator_cache_is_warm", "compile_simulator", "compile_part", "notice", "COMPILE_ESTIMATE_S",
           "PARTS"]

#: Wall-clock estimate (s) of the first compilation on an idle 2-core machine, one process ("serial") and
#: the parts in parallel ("parallel"); measured with ``benchmarks/bench_first_run.py``, rounded up.
COMPILE_ESTIMATE_S = {"serial": 40, "parallel": 28}

#: Stages of the parallel compilation; the parts of a stage are independent of each other.
PARTS = (("rk4_step_k", "controller_step_k"), ("closed_loop_k",))


def simulator_cache_is_warm() -> bool:
    """Whether numba's on-disk cache holds a compiled closed loop for the current sources.

    Reads numba's cache index of :func:`~flexarm._simulation_kernels.closed_loop_k` (a non-empty index means
    a compiled loop matching the source file's stamp is on disk); True when numba's internals cannot be read.
    """
    try:
        from . import _simulation_kernels as sk

        return bool(sk.closed_loop_k._cache._cache_file._load_index())
    except Exception:  # pragma: no cover - numba internals changed
        return True


def notice(workers: int) -> str:
    """The line printed before a cold compilation."""
    est = COMPILE_ESTIMATE_S["parallel" if workers > 1 else "serial"]
    return (f"compiling the simulator, first run only, about {est} s"
            + (f" ({min(workers, 2)} processes)" if workers > 1 else "") + "; numba caches it for later runs")


def _sample_setup():
    """The loop setup of a 2 ms ADRC-PD run on the default case: the argument types every run uses."""
    from math import pi

    from .cases import DEFAULT_CASE, get_case
    from .controllers import from_paper
    from .simulation import prepare
    from .trajectories import Maneuver

    arm = get_case(DEFAULT_CASE)
    # mu and the LQR configuration given: no search over theta_2 (seconds) just to get the types
    ctrl = from_paper("adrc-pd", arm, mu=0.01, lqr_theta=(0.0, 0.0))
    traj = Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))
    return arm, ctrl, traj, prepare(arm, ctrl, traj, duration=2e-3, dt=5e-4)


def _cpu_seconds() -> float:
    """User + system CPU time of this process (s)."""
    import os

    t = os.times()
    return t.user + t.system


def compile_part(name: str) -> tuple[str, float, float]:
    """Compile one part of the simulator in this process (loading what the cache holds).

    Returns ``(name, wall seconds, CPU seconds of this process)``.

    ``name`` is one of the parts in :data:`PARTS`: ``"rk4_step_k"`` or ``"controller_step_k"`` (compiled for
    the types they get inside the loop), or ``"closed_loop_k"`` (a 2 ms simulation, which compiles or loads
    the loop and the result kernels).
    """
    names = [p for stage in PARTS for p in stage]
    if name not in names:
        raise ValueError(f"name = {name!r} must be one of {names}")
    t0, c0 = time.perf_counter(), _cpu_seconds()
    import numba

    from . import _simulation_kernels as sk
    from .simulation import SimulationDiverged, simulate

    arm, ctrl, traj, setup = _sample_setup()
    if name == "closed_loop_k":
        try:
            simulate(arm, ctrl, traj, duration=2e-3, dt=5e-4)
        except SimulationDiverged:  # pragma: no cover - 4 steps at rest
            pass
    else:
        dispatcher, args = sk.callee_arguments(setup.args)[name]
        dispatcher.compile(tuple(numba.typeof(a) for a in args))
    return name, time.perf_counter() - t0, _cpu_seconds() - c0


class _Ticker:
    """Refresh a tqdm bar once a second (elapsed time) while a long call blocks the caller."""

    def __init__(self, bar):
        self.bar = bar
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.wait(1.0):
            self.bar.refresh()

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def compile_simulator(workers: int = 2, progress: bool = True, force: bool = False, file=None) -> dict:
    """Compile the simulator into numba's on-disk cache if it is not there yet.

    Parameters
    ----------
    workers : int
        Processes (joblib's loky pool, the one :mod:`flexarm.reproduce` and :mod:`flexarm.sweep` reuse):
        1 compiles in this process; 2 or more compile the independent parts of :data:`PARTS` in parallel.
    progress : bool
        Print :func:`notice` and a progress bar (parts compiled, elapsed time) on ``file``.
    force : bool
        Compile (or load) even if :func:`simulator_cache_is_warm` says the cache is warm.
    file : file-like, optional
        Where the notice and the bar go (default ``sys.stderr``).

    Returns
    -------
    dict
        ``{"cold": bool, "wall_s": float, "parts": {name: {"wall_s": ..., "cpu_s": ...}}}``; ``cold`` False
        (and nothing done) when the cache was warm.
    """
    if int(workers) < 1:
        raise ValueError(f"workers = {workers!r} must be >= 1")
    workers = int(workers)
    cold = not simulator_cache_is_warm()
    if not (cold or force):
        return {"cold": False, "wall_s": 0.0, "parts": {}}
    from tqdm.auto import tqdm

    file = sys.stderr if file is None else file
    t0 = time.perf_counter()
    parts = {}
    if progress:
        tqdm.write(notice(workers), file=file)
    stages = PARTS if workers > 1 else (("closed_loop_k",),)
    bar = tqdm(total=sum(len(s) for s in stages), desc="compiling the simulator", unit="part", file=file,
               disable=not progress, dynamic_ncols=True, bar_format="{desc}: {n}/{total} parts [{elapsed}]{postfix}")
    with _Ticker(bar):
        for stage in stages:
            if workers > 1:
                from joblib import Parallel, delayed

                gen = Parallel(n_jobs=workers, backend="loky", return_as="generator_unordered", batch_size=1)(
                    delayed(compile_part)(name) for name in stage)
            else:
                gen = (compile_part(name) for name in stage)
            for name, wall, cpu in gen:
                parts[name] = {"wall_s": wall, "cpu_s": cpu}
                bar.set_postfix_str(f"{name} {wall:.0f} s", refresh=False)
                bar.update(1)
    bar.close()
    return {"cold": cold, "wall_s": time.perf_counter() - t0, "parts": parts}
