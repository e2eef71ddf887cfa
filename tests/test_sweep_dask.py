"""A real Dask cluster (scheduler + 2 workers as separate processes on 127.0.0.1) gives the local numbers.

``distributed`` is in the ``test`` extra (pyproject.toml): without it these tests skip, except under CI (``CI`` set,
as ``.ci/run`` does), where a missing ``distributed`` fails them -- the pattern of the browser test in
tests/test_reproduce.py.
"""

import os
import signal
import socket
import subprocess
import sys
import time

import pandas as pd
import pytest

try:
    import distributed  # noqa: F401

    MISSING = None
except ImportError as exc:
    MISSING = (f"dask.distributed is missing ({exc}): install the test extra, pip install -e \".[test]\" "
               "(it pulls dask[distributed])")
    if not os.environ.get("CI"):
        pytest.skip(MISSING, allow_module_level=True)

from flexarm.experiments.sweep import build_spec, load_results, run_sweep  # noqa: E402
from flexarm.experiments.sweep.__main__ import main as sweep_main  # noqa: E402

SPEC = dict(case="liu2018", controller="pd,adrc-pd", speed="2,8,20", payload="0,24.75", duration=0.3)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(procs):
    """Stop processes one after the other (workers before the scheduler: a worker whose scheduler
    vanished first waits to reconnect)."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    if MISSING:  # under CI: fail, not skip
        pytest.fail(MISSING, pytrace=False)
    from distributed import Client

    tmp = tmp_path_factory.mktemp("dask")
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    procs = []
    address = None
    for attempt in range(3):  # the free port could be taken between probing and binding
        port = _free_port()
        address = f"tcp://127.0.0.1:{port}"
        log = open(tmp / f"scheduler{attempt}.log", "wb")
        sched = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                  "--port", str(port), "--no-dashboard"], stdout=log, stderr=subprocess.STDOUT,
                                 cwd=tmp, env=env)
        deadline = time.monotonic() + 30
        up = False
        while time.monotonic() < deadline and sched.poll() is None:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
                up = True
                break
            except OSError:
                time.sleep(0.2)
        if up:
            procs.append(sched)
            break
        _stop([sched])
    else:
        pytest.fail("could not start a dask scheduler")
    try:
        for i in (1, 2):
            log = open(tmp / f"worker{i}.log", "wb")
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--no-nanny",
                 "--no-dashboard", "--name", f"w{i}", "--local-directory", str(tmp / f"w{i}")],
                stdout=log, stderr=subprocess.STDOUT, cwd=tmp, env=env))
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=90)
        yield address
    finally:
        _stop(procs[::-1])


def _table(path):
    df = load_results(path).drop(columns=["elapsed_s"])
    return df.sort_values("case_id").reset_index(drop=True)


def test_dask_cluster_gives_identical_numbers(dask_cluster, tmp_path):
    spec = build_spec(**SPEC)
    local = run_sweep(spec, tmp_path / "local", workers=1, progress=False)
    remote = run_sweep(spec, tmp_path / "dask", scheduler=dask_cluster, chunk_size=2, progress=False)
    assert remote.engine == "dask" and remote.workers == 2 and remote.chunks == 6
    assert (remote.done, remote.failed) == (local.done, local.failed) and remote.ran == 12
    pd.testing.assert_frame_equal(_table(tmp_path / "local"), _table(tmp_path / "dask"))
    # resume through the cluster: nothing left to do
    again = run_sweep(spec, tmp_path / "dask", scheduler=dask_cluster, progress=False)
    assert (again.skipped, again.ran) == (12, 0)


def test_cli_with_scheduler(dask_cluster, tmp_path, capsys):
    out = tmp_path / "cli"
    assert sweep_main(["sweep", "--controller", "adrc-pd", "--speed", "2,20", "--duration", "0.2", "--out", str(out),
                       "--scheduler", dask_cluster, "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "2 in the spec: " in text and "0 skipped" in text and "engine    dask, 2 worker(s)" in text
    assert len(load_results(out)) == 2
