"""flexarm.experiments.common: the parallel map's ``meanwhile`` hook; the default number of workers."""

import os
import time

import pytest

from flexarm.experiments.common import default_workers, parallel_map


def _wait_for(paths, timeout=30.0):
    deadline = time.monotonic() + timeout
    while not all(os.path.exists(p) for p in paths) and time.monotonic() < deadline:
        time.sleep(0.01)
    return all(os.path.exists(p) for p in paths)


def _mark(path, wait=False):
    """A task: write ``path``; with ``wait``, then wait for meanwhile's marker ``path + '.meanwhile'``.
    Returns whether that marker existed, and this process's id."""
    with open(path, "w") as f:
        f.write(str(os.getpid()))
    return (_wait_for([path + ".meanwhile"]) if wait else os.path.exists(path + ".meanwhile")), os.getpid()


@pytest.mark.parametrize("start", ["loky", "fork"])
def test_meanwhile_runs_here_while_the_workers_run_the_tasks(tmp_path, start):
    # a handshake, no timing: meanwhile waits for the tasks to start (they were handed to the workers before
    # it was called), the tasks wait for meanwhile's markers (it ran before their results were collected)
    paths = [str(tmp_path / f"task{i}") for i in range(2)]
    seen = {}

    def meanwhile():
        seen["tasks_started"] = _wait_for(paths)
        for p in paths:
            open(p + ".meanwhile", "w").close()
        seen["pid"] = os.getpid()

    out = parallel_map([(f"t{i}", _mark, (p, True)) for i, p in enumerate(paths)], 2, False, "test",
                       start=start, meanwhile=meanwhile)
    assert sorted(tag for tag, _ in out) == ["t0", "t1"]
    assert seen == {"tasks_started": True, "pid": os.getpid()}
    assert all(saw and pid != os.getpid() for _, (saw, pid) in out)


def test_meanwhile_runs_first_with_one_worker(tmp_path):
    paths = [str(tmp_path / f"task{i}") for i in range(2)]

    def meanwhile():
        for p in paths:
            open(p + ".meanwhile", "w").close()

    out = parallel_map([(f"t{i}", _mark, (p,)) for i, p in enumerate(paths)], 1, False, "test", meanwhile=meanwhile)
    assert [tag for tag, _ in out] == ["t0", "t1"]
    assert all(before and pid == os.getpid() for _, (before, pid) in out)


def test_default_workers_are_the_cores_this_process_may_use(monkeypatch):
    # not os.cpu_count(): the CPU affinity and LOKY_MAX_CPU_COUNT limit it (and a container's quota, not set here)
    monkeypatch.delenv("LOKY_MAX_CPU_COUNT", raising=False)
    allowed = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert 1 <= default_workers() <= allowed
    monkeypatch.setenv("LOKY_MAX_CPU_COUNT", "1")
    assert default_workers() == 1
    # every study takes its default from here
    from flexarm.experiments import sweep
    from flexarm.experiments.reproduce import pipeline

    assert sweep.default_workers is default_workers and pipeline.default_workers is default_workers
