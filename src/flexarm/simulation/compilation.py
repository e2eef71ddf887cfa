"""[simulation] Compile the closed-loop simulator ahead of the first run, in parallel where it helps, and say so.

numba compiles the simulator on first use and caches the machine code on disk (``__pycache__/*.nbi|*.nbc``
next to the sources), so only the first run after installing (or after ``find src -name '*.nb[ic]' -delete``)
pays for it.  The simulator is the plant side (:mod:`flexarm.simulation._kernels`: RK4 on Eq. 1, sensors,
actuators, saving), compiled once, and one generated loop per controller composition
(:mod:`flexarm.simulation._loopgen`; the paper's three schemes use two).  :func:`compile_simulator` compiles
the loops of the given controllers -- the distinct compositions in parallel processes when ``workers > 1``
-- printing :func:`notice` and a progress bar; :func:`simulator_cache_is_warm` tells whether it is needed.
The compiled code, and so every result, is the same whichever process compiled it (numba links the cached
object code; ``benchmarks/bench_first_run.py`` checks it bit for bit).
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import threading
import time

__all__ = ["simulator_cache_is_warm", "compile_simulator", "notice", "COMPILE_ESTIMATE_S"]

#: Wall-clock estimate (s) of the first compilation of the paper's three schemes on an idle 2-core machine,
#: in one process ("serial") and with the compositions in two processes ("parallel"); measured with
#: ``benchmarks/bench_first_run.py`` and rounded up (17 Dec 2026: 71.6 s serial; 46.9 s parallel with the two
#: processes splitting the plant-side kernels, 50.8 s before; 18 Dec 2026, the bookkeeping pasted into the loops and
#: fewer foreshortening terms: 36.7 s serial, 25.7 s parallel).
COMPILE_ESTIMATE_S = {"serial": 45, "parallel": 35}


def _probe_trajectory(n):
    from ..control.trajectories import Maneuver

    return Maneuver(final=(0.1,) * n, speed=(1.0,) * n)


def _as_list(controllers):
    return list(controllers) if isinstance(controllers, (list, tuple)) else [controllers]


def _default_controllers():
    """The default arm and the paper's three schemes (the main job's simulator)."""
    from ..control.composite import PAPER_CONTROLLER_NAMES, from_paper
    from ..model.cases import DEFAULT_CASE, get_case

    arm = get_case(DEFAULT_CASE)
    # mu and the LQR configuration given: the compiled code does not depend on them, so skip their search
    return arm, [from_paper(name, arm, mu=0.01, lqr_theta=(0.0,) * arm.n_joints) for name in PAPER_CONTROLLER_NAMES]


def simulator_cache_is_warm(arm=None, controllers=None) -> bool:
    """Whether numba's on-disk cache holds the plant kernels and the loop of every controller given.

    A heuristic on numba's cache index (True when numba's internals cannot be read).  Without arguments:
    the plant kernels only.
    """
    try:
        from . import _kernels as sk

        if not sk.advance_k._cache._cache_file._load_index():
            return False
        if arm is None or controllers is None:
            return True
        from .loop import loop_is_cached, prepare

        traj = _probe_trajectory(arm.n_joints)
        return all(loop_is_cached(prepare(arm, c, traj, duration=1e-3, dt=5e-4)) for c in _as_list(controllers))
    except Exception:  # pragma: no cover - numba internals changed
        return True


def notice(workers: int, compositions: int = 2) -> str:
    """The line printed before a cold compilation."""
    parallel = workers > 1 and compositions > 1
    est = COMPILE_ESTIMATE_S["parallel" if parallel else "serial"]
    return (f"compiling the simulator, first run only, about {est} s"
            + (f" ({min(workers, compositions)} processes)" if parallel else "") + "; numba caches it for later runs")


#: How long (s) a process that compiled the design model waits for the other one's plant step to reach the cache
#: before it compiles the plant step itself (a fallback: the two never wait for each other otherwise).
PLANT_STEP_WAIT_S = 300.0


def _wait_for_plant_step(marker, timeout: float) -> bool:
    """Wait until the plant step is in numba's on-disk cache or the file ``marker`` exists (the other process is
    done with it, cached or not), at most ``timeout`` s; whether it stopped before the timeout."""
    from pathlib import Path

    end = time.monotonic() + timeout
    # simulator_cache_is_warm() without arguments: whether the plant step (advance_k) is in the cache
    while not (simulator_cache_is_warm() or (marker is not None and Path(marker).exists())):
        if time.monotonic() >= end:
            return False
        time.sleep(0.05)
    return True


def _compile_one(arm, controller, role=None, marker=None) -> tuple[str, float, float]:
    """Compile (or load) the loop of ``controller`` with a 4-step run; ``(name, wall s, CPU s)``.

    ``role`` splits the plant-side kernels that every loop calls between two processes that start together:
    ``"plant"`` compiles the plant step (``advance_k``, with the dynamics: ~40 % of a cold compilation) first and
    then creates the file ``marker``, ``"design"`` the design-model evaluation first, then waits until the plant
    step is in the on-disk cache or ``marker`` exists (the plant step could not be cached, or its compilation
    failed; at most :data:`PLANT_STEP_WAIT_S`); each loop then loads the other process's part instead of compiling
    it again.
    """
    from pathlib import Path

    from . import _loopgen
    from .loop import SimulationDiverged, prepare, simulate

    t0, c0 = time.perf_counter(), sum(os.times()[:2])
    traj = _probe_trajectory(arm.n_joints)
    if role is not None:
        setup = prepare(arm, controller, traj, duration=2e-3, dt=5e-4)
        try:
            _loopgen.compile_callees(setup, role)
        finally:
            if role == "plant" and marker is not None:
                Path(marker).touch()
        if role == "design":
            _wait_for_plant_step(marker, PLANT_STEP_WAIT_S)
    try:
        simulate(arm, controller, traj, duration=2e-3, dt=5e-4)
    except SimulationDiverged:  # pragma: no cover - 4 steps at rest
        pass
    return controller.name, time.perf_counter() - t0, sum(os.times()[:2]) - c0


def _compositions(arm, controllers):
    """One controller per distinct compiled loop (controllers sharing a composition share its loop)."""
    from . import _loopgen
    from .loop import prepare

    seen, out = set(), []
    for c in controllers:
        setup = prepare(arm, c, _probe_trajectory(arm.n_joints), duration=1e-3, dt=5e-4)
        key = _loopgen.loop_plan(c, [tuple(a) for a in setup.part_arrays]).key
        if key not in seen:
            seen.add(key)
            out.append(c)
    return out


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


def compile_simulator(arm=None, controllers=None, workers: int = 2, progress: bool = True, force: bool = False,
                      file=None) -> dict:
    """Compile the simulator of ``controllers`` on ``arm`` into numba's on-disk cache if it is not there yet.

    Parameters
    ----------
    arm, controllers : FlexibleArm, Controller or list of Controller, optional
        What will be simulated; default the default arm (:data:`flexarm.cases.DEFAULT_CASE`) and the
        paper's three schemes.  Only the composition of a controller matters (its gains do not).
    workers : int
        Processes (joblib's loky pool, the one the reproduction and sweeps reuse): 1 compiles in this
        process; 2 or more compile the distinct compositions in parallel.
    progress : bool
        Print :func:`notice` and a progress bar (loops compiled, elapsed time) on ``file``.
    force : bool
        Compile (or load) even if :func:`simulator_cache_is_warm` says the cache is warm.
    file : file-like, optional
        Where the notice and the bar go (default ``sys.stderr``).

    Returns
    -------
    dict
        ``{"cold": bool, "wall_s": float, "parts": {controller name: {"wall_s": ..., "cpu_s": ...}}}``;
        ``cold`` False (and nothing done) when the cache was warm.
    """
    from .._validation import integer_at_least

    workers = integer_at_least("workers", workers, 1)
    if arm is None or controllers is None:
        arm, controllers = _default_controllers()
    controllers = _as_list(controllers)
    cold = not simulator_cache_is_warm(arm, controllers)
    if not (cold or force):
        return {"cold": False, "wall_s": 0.0, "parts": {}}
    from tqdm.auto import tqdm

    file = sys.stderr if file is None else file
    t0 = time.perf_counter()
    todo = _compositions(arm, controllers)
    if progress:
        tqdm.write(notice(workers, len(todo)), file=file)
    bar = tqdm(total=len(todo), desc="compiling the simulator", unit="loop", file=file, disable=not progress,
               dynamic_ncols=True, bar_format="{desc}: {n}/{total} loops [{elapsed}]{postfix}")
    parts = {}
    with _Ticker(bar):
        if workers > 1 and len(todo) > 1:
            from joblib import Parallel, delayed

            # the first two compositions start together: one compiles the plant step first, the other the design
            # model (and waits for the plant step), so that no kernel is compiled twice; the rest load both
            roles = ["plant", "design"] + [None] * (len(todo) - 2)
            tmp = tempfile.mkdtemp(prefix="flexarm-compile-")
            marker = os.path.join(tmp, "plant-step-done")
            gen = Parallel(n_jobs=min(workers, len(todo)), backend="loky", return_as="generator_unordered",
                           batch_size=1)(delayed(_compile_one)(arm, c, r, marker) for c, r in zip(todo, roles))
        else:
            tmp = None
            gen = (_compile_one(arm, c) for c in todo)
        try:
            for name, wall, cpu in gen:
                parts[name] = {"wall_s": wall, "cpu_s": cpu}
                bar.set_postfix_str(f"{name} {wall:.0f} s", refresh=False)
                bar.update(1)
        finally:
            if tmp is not None:
                shutil.rmtree(tmp, ignore_errors=True)
    bar.close()
    return {"cold": cold, "wall_s": time.perf_counter() - t0, "parts": parts}
