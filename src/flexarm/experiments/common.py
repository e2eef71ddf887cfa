"""[experiments] What every study shares: the arm from a case argument, and one parallel map for mixed tasks.

* :func:`default_workers` -- how many worker processes a study starts when it is not told (the cores this process
  may use);
* :func:`resolve_case` -- ``(arm, name)`` from a built-in case name, an ``ARM.toml`` path, a
  :class:`~flexarm.FlexibleArm` or a callable (the ``case`` argument of ``flexarm reproduce``,
  ``flexarm compare`` and the robustness studies);
* :func:`parallel_map` -- run ``(tag, fn, args)`` tasks in joblib's loky process pool (or here with one
  worker) and return ``[(tag, result)]`` in completion order.  The reproduction mixes closed-loop runs,
  linear analyses and the report stage's figures in one map, so that no worker idles while another
  renders the animation; the tasks are plain functions, so this module does not know what they do.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from ..model.arm import FlexibleArm

__all__ = ["default_workers", "resolve_case", "parallel_map", "call_task", "cpu_seconds", "task_kind"]


def default_workers() -> int:
    """The cores this process may use: the default number of worker processes of the reproduction, sweeps,
    comparisons and tuning studies.

    ``joblib.cpu_count()``: the machine's CPUs, limited by the process's CPU affinity (``taskset``), by a
    container's CPU quota (Linux CFS, as Docker sets it) and by the environment variable ``LOKY_MAX_CPU_COUNT``.
    ``os.cpu_count()`` sees none of these: in a container given two CPUs of a 64-core host it says 64.
    """
    from joblib import cpu_count

    return max(1, int(cpu_count()))


def cpu_seconds() -> float:
    """User + system CPU time of this process so far (s)."""
    t = os.times()
    return t.user + t.system


def resolve_case(case, n_joints: int | None = None, purpose: str = "the paper's case study") -> tuple[FlexibleArm, str]:
    """``(arm, description)`` from a built-in case name, an ``ARM.toml`` path, a FlexibleArm or a callable.

    Parameters
    ----------
    case : str, os.PathLike, FlexibleArm, callable or None
        ``None``: :data:`flexarm.cases.DEFAULT_CASE`.
    n_joints : int, optional
        Required number of joints (``ValueError`` naming ``purpose`` otherwise); ``None``: any.
    purpose : str
        What needs ``n_joints`` links, for the error message.
    """
    from ..model.cases import CASES, DEFAULT_CASE, get_case
    from ..model.io import load_arm

    if case is None:
        case = DEFAULT_CASE
    if isinstance(case, FlexibleArm):
        arm, name = case, "custom FlexibleArm"
    elif isinstance(case, (str, os.PathLike)):
        spec = os.fspath(case)
        if spec in CASES:
            arm, name = get_case(spec), spec
        elif spec.endswith(".toml"):
            if not Path(spec).is_file():
                raise ValueError(f"case = {spec!r}: arm file does not exist")
            arm, name = load_arm(spec), spec
        else:
            raise ValueError(f"case = {spec!r} is neither a built-in case ({', '.join(CASES)}) nor an ARM.toml file")
    elif callable(case):
        arm, name = case(), getattr(case, "__name__", repr(case))
        if not isinstance(arm, FlexibleArm):
            raise ValueError(f"case() must return a FlexibleArm, got {type(arm).__name__}")
    else:
        from .._validation import describe

        raise ValueError(f"case must be a case name, an ARM.toml path, a FlexibleArm or a callable; got "
                         f"{describe(case)} of type {type(case).__name__}")
    if n_joints is not None and arm.n_joints != n_joints:
        raise ValueError(f"{purpose} has {n_joints} links; case {name!r} has {arm.n_joints}")
    return arm, name


def call_task(tag, fn, args):
    """Run one task; ``(tag, result, wall s, CPU s of the process that ran it)``."""
    t0, c0 = time.perf_counter(), cpu_seconds()
    result = fn(*args)
    return tag, result, time.perf_counter() - t0, cpu_seconds() - c0


def task_kind(tag: str) -> str:
    """``"runs"``, ``"figures"`` (a tag naming a ``.png`` / ``.gif`` file) or ``"analysis"``: the profile's split."""
    if tag == "run" or tag.startswith(("stated run", "growth")):
        return "runs"
    return "figures" if tag.endswith((".png", ".gif")) else "analysis"


def _forked(tasks, workers):
    """``call_task`` results of ``tasks`` from a pool of processes forked from this one, in completion order.

    The tasks are submitted when this is called (not when the results are first read); the pool shuts down
    once they have all been read."""
    import concurrent.futures as cf
    import multiprocessing as mp

    from .sweep.worker import _worker_init

    ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork"), initializer=_worker_init)
    futures = [ex.submit(call_task, *task) for task in tasks]

    def results():
        try:
            for fut in cf.as_completed(futures):
                yield fut.result()
        finally:
            ex.shutdown(wait=True, cancel_futures=True)

    return results()


def parallel_map(tasks, workers: int, progress: bool, desc: str, profile: dict | None = None,
                 start: str = "loky", meanwhile=None) -> list:
    """Run ``(tag, fn, args)`` tasks; ``[(tag, result)]`` in completion order.

    ``workers > 1``: joblib's loky pool (``start="loky"``: the one the caller's earlier maps started, reused), or
    (``start="fork"``, POSIX) a pool of processes forked from this one for this map -- they start at once with
    everything this process has imported, which pays when the loky pool is not running yet (a fresh loky
    worker imports flexarm, numba's kernels and the libraries the tasks need) -- one task at a time per worker;
    otherwise in this process, in order.  A tqdm bar on stderr (``progress``) names the last task done.
    ``profile`` (a dict) accumulates ``{kind: {"tasks", "wall_s", "cpu_s"}}`` per :func:`task_kind`, the CPU time
    measured in the process that ran the task.  A task whose tag is ``"run"`` returns an object with
    ``spec.run_id``, ``diverged`` and ``diverged_at`` (a reproduction run); the bar shows its status.
    ``meanwhile`` (a callable, no arguments) runs in this process once the tasks are handed to the workers and
    before their results are collected: work that does not need them overlaps theirs (with one worker it
    runs first).
    """
    import multiprocessing as mp

    from tqdm.auto import tqdm

    if start not in ("loky", "fork"):
        raise ValueError(f"start = {start!r} is not allowed: must be 'loky' or 'fork'")
    tasks = list(tasks)
    if workers <= 1 or len(tasks) <= 1:
        gen = (call_task(*task) for task in tasks)
    elif start == "fork" and "fork" in mp.get_all_start_methods():
        gen = _forked(tasks, workers)
    else:
        from joblib import Parallel, delayed

        # joblib dispatches the first tasks when the generator is made, before it is read
        gen = Parallel(n_jobs=workers, backend="loky", return_as="generator_unordered", batch_size=1)(
            delayed(call_task)(*task) for task in tasks)
    if meanwhile is not None:
        meanwhile()
    out = []
    bar = tqdm(gen, total=len(tasks), desc=desc, unit="task", file=sys.stderr, disable=not progress,
               dynamic_ncols=True)
    for tag, result, wall, cpu in bar:
        out.append((tag, result))
        if profile is not None:
            p = profile.setdefault(task_kind(tag), {"tasks": 0, "wall_s": 0.0, "cpu_s": 0.0})
            p["tasks"] += 1
            p["wall_s"] += wall
            p["cpu_s"] += cpu
        if tag == "run":
            status = "ok" if not result.diverged else f"diverged at {result.diverged_at:.3g} s"
            bar.set_postfix_str(f"{result.spec.run_id}: {status}", refresh=False)
        else:
            bar.set_postfix_str(f"{tag} written" if task_kind(tag) == "figures" else f"{tag} done", refresh=False)
    return out
