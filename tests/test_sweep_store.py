"""The result store under stress: one writer (lock, stale lock), damaged parts, a full disk, huge grids, first chunk."""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from flexarm.cli import EXIT_CODES, main
from flexarm.experiments.sweep import build_spec, load_results, run_sweep
from flexarm.experiments.sweep.store import LOCK_FILE, METRICS_DIR, ResultStore, StoreLock, StoreLocked, StoreWarning

ARGS = dict(controller="pd,adrc-pd", speed="2,20", payload="0,24.75", duration=0.05)
VOLATILE = ["elapsed_s", "timeseries"]
SRC = str(Path(__file__).resolve().parents[1] / "src")


def spec(**kw):
    return build_spec(**{**ARGS, **kw})


def table(path):
    df = load_results(path)
    return df.drop(columns=[c for c in VOLATILE if c in df.columns]).sort_values("case_id").reset_index(drop=True)


def parts(root):
    return sorted((Path(root) / METRICS_DIR).glob("part-*.parquet"))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A clean run of the spec, and a copy left in four parts (one per chunk of 2 cases, not compacted)."""
    d = tmp_path_factory.mktemp("ref")
    run_sweep(spec(), d / "clean", workers=1, progress=False)
    run_sweep(spec(), d / "parts", workers=1, progress=False, chunk_size=2, compact=False)
    assert len(parts(d / "parts")) == 4
    return d / "clean", d / "parts"


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([SRC, env.get("PYTHONPATH", "")])
    return env


# ---------------------------------------------------------------------------
# one writer at a time
# ---------------------------------------------------------------------------
def test_a_second_writer_is_refused_with_the_holder_named(tmp_path):
    root = tmp_path / "store"
    root.mkdir()
    with StoreLock(root):
        record = json.loads((root / LOCK_FILE).read_text())
        assert record["pid"] == os.getpid() and record["host"]
        with pytest.raises(StoreLocked, match=rf"pid {os.getpid()} on host {record['host']}"):
            run_sweep(spec(), root, workers=1, progress=False)
        # and on the command line: exit status 4, one line naming the holder
        assert main(["sweep", "--controller", "pd", "--speed", "2", "--duration", "0.05", "--out", str(root),
                     "--no-progress"]) == EXIT_CODES["store locked"] == 4
    # released: the sweep runs, and the lock is free (emptied) afterwards
    s = run_sweep(spec(), root, workers=1, progress=False)
    assert s.ran == 8 and (root / LOCK_FILE).read_text() == ""


def test_stale_lock_of_a_dead_process_is_taken_over(tmp_path):
    root = tmp_path / "store"
    root.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (root / LOCK_FILE).write_text(json.dumps({"pid": dead.pid, "host": os.uname().nodename, "started": "earlier"}))
    with pytest.warns(StoreWarning, match=rf"took over the stale lock .*pid {dead.pid} .* is no longer running"):
        s = run_sweep(spec(), root, workers=1, progress=False)
    assert s.ran == 8 and len(load_results(root)) == 8
    # a lock file with garbage in it (a writer killed while writing it) is stale too
    (root / LOCK_FILE).write_bytes(b"\x00\x01garbage")
    with pytest.warns(StoreWarning, match="stale lock"):
        assert run_sweep(spec(), root, workers=1, progress=False).skipped == 8


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX flock, signals and processes")
def test_another_process_holds_the_lock_then_is_killed(tmp_path, capsys):
    """The lock is held by another process; the sweep command runs in this one (its ``main``, what
    ``python -m flexarm.experiments.sweep`` calls): its exit status and stderr are the command's."""
    from flexarm.experiments.sweep.__main__ import main

    out = tmp_path / "store"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from flexarm.experiments.sweep.store import StoreLock; "
                               f"StoreLock({str(out)!r}).acquire(); print('locked', flush=True); time.sleep(300)"],
        env=_env(), stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        argv = ["sweep", "--controller", "pd,adrc-pd", "--speed", "2,20", "--payload", "0,24.75", "--duration", "0.05",
                "--out", str(out), "--workers", "1", "--no-progress"]
        capsys.readouterr()
        rc = main(argv)
        err = capsys.readouterr().err
        assert rc == 4, err
        assert f"pid {holder.pid} on host" in err and len(err.strip().splitlines()) == 1
        assert "Traceback" not in err and not parts(out)  # nothing was run or written
        holder.kill()  # kill -9: the lock file still names it, but the kernel dropped its flock
        holder.wait()
        rc = main(argv)
        err = capsys.readouterr().err
        assert rc == 0, err
        assert f"flexarm sweep: warning: took over the stale lock of {out}: pid {holder.pid}" in err
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait()
        holder.stdout.close()
    df = pd.read_parquet(out / METRICS_DIR)  # plain pandas: every case once
    assert len(df) == 8 and df["case_id"].is_unique


# ---------------------------------------------------------------------------
# damaged parts
# ---------------------------------------------------------------------------
def _damage(root):
    """Truncate one part, overwrite one with garbage, rewrite one with a mistyped column; returns their ids."""
    p = parts(root)
    lost = set()
    for path in p[:3]:
        lost |= set(pq.read_table(path).column("case_id").to_pylist())
    data = p[0].read_bytes()
    p[0].write_bytes(data[: len(data) // 2])
    p[1].write_bytes(os.urandom(len(p[1].read_bytes())))
    t = pq.read_table(p[2])
    t = t.set_column(t.column_names.index("speed"), "speed", pa.array([str(v) for v in t.column("speed").to_pylist()]))
    pq.write_table(t, p[2])
    return lost, p[:3]


def test_damaged_parts_are_moved_aside_and_their_cases_run_again(reference, tmp_path):
    clean, four = reference
    root = tmp_path / "store"
    shutil.copytree(four, root)
    lost, damaged = _damage(root)
    assert len(lost) == 6
    # reading: a one-line warning per damaged part, naming it; the intact part is returned
    with pytest.warns(StoreWarning) as record:
        df = load_results(root)
    msgs = [str(w.message) for w in record if issubclass(w.category, StoreWarning)]
    assert len(msgs) == 3 and all("\n" not in m for m in msgs)
    for path in damaged:
        assert sum(path.name in m for m in msgs) == 1
    assert any("column 'speed' has type string" in m for m in msgs)
    assert len(df) == 2 and not set(df.case_id) & lost
    assert sorted(p.name.split(".parquet")[0] for p in (root / "damaged").iterdir()) == sorted(
        p.name.split(".parquet")[0] for p in damaged)
    # resuming runs exactly the cases the damaged parts held, and the result equals a clean run
    s = run_sweep(spec(), root, workers=1, progress=False)
    assert (s.skipped, s.ran) == (2, 6)
    pd.testing.assert_frame_equal(table(root), table(clean))


def test_resume_detects_damage_itself_and_results_warns_on_the_command_line(reference, tmp_path, capsys):
    clean, four = reference
    root = tmp_path / "store"
    shutil.copytree(four, root)
    lost, _ = _damage(root)
    with pytest.warns(StoreWarning):
        s = run_sweep(spec(), root, workers=1, progress=False)
    assert (s.skipped, s.ran) == (2, 6)
    pd.testing.assert_frame_equal(table(root), table(clean))
    # flexarm results: one warning line per damaged part, then the summary
    shutil.rmtree(root)
    shutil.copytree(four, root)
    _damage(root)
    assert main(["results", str(root)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("flexarm results: warning: damaged part ") for line in err)


# ---------------------------------------------------------------------------
# a full disk
# ---------------------------------------------------------------------------
def _tmpfs(path, size_kb):
    """Mount a small tmpfs at ``path`` (root on Linux only); ``None`` if not possible."""
    if not sys.platform.startswith("linux") or os.geteuid() != 0 or shutil.which("mount") is None:
        return None
    path.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(path)], capture_output=True)
    return path if res.returncode == 0 else None


def _open_files_under(path):
    """Files under ``path`` this process holds open (Linux /proc)."""
    out = []
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith(str(path)):
            out.append(target)
    return out


def _fill(path, leave_bytes):
    """Fill the file system of ``path`` to ``leave_bytes`` free."""
    st = os.statvfs(path)
    free = st.f_bavail * st.f_frsize
    with open(path / "filler", "wb") as fh:
        fh.write(b"\0" * max(0, free - leave_bytes))


def test_full_disk_stops_cleanly_and_a_resume_gives_identical_results(reference, tmp_path):
    clean, _ = reference
    mnt = _tmpfs(tmp_path / "mnt", 1024)
    if mnt is None:
        pytest.skip("needs root to mount a small tmpfs (the simulated disk-full test below runs anywhere)")
    try:
        root = mnt / "store"
        _fill(mnt, 40 * 1024)  # room for the spec and a few parts
        with pytest.raises(OSError, match=r"No space left on device while writing the result store .* resume") as e:
            run_sweep(spec(), root, workers=1, progress=False, chunk_size=1)
        assert e.value.errno == errno.ENOSPC
        assert not list((root / ".tmp").iterdir())  # no temporary file left
        assert not _open_files_under(mnt)  # nor a deleted one held open (its space would stay in use)
        assert (root / LOCK_FILE).read_text() == ""  # the lock was released
        before = len(load_results(root))
        assert 0 <= before < 8
        (mnt / "filler").unlink()
        s = run_sweep(spec(), root, workers=1, progress=False, chunk_size=1)
        assert s.skipped == before and s.ran == 8 - before
        pd.testing.assert_frame_equal(table(root), table(clean))
        # the command line: exit status 3, one line
        root2 = mnt / "store2"
        _fill(mnt, 40 * 1024)
        code = main(["sweep", "--controller", "pd,adrc-pd", "--speed", "2,20", "--payload", "0,24.75", "--duration",
                     "0.05", "--out", str(root2), "--workers", "1", "--chunk-size", "1", "--no-progress"])
        assert code == EXIT_CODES["i/o error"] == 3
        assert not _open_files_under(mnt)
    finally:
        if subprocess.run(["umount", str(mnt)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(mnt)], capture_output=True)  # never leave the mount behind


def test_simulated_full_disk_leaves_no_temporary_file(reference, tmp_path, monkeypatch, capsys):
    clean, _ = reference
    calls = {"n": 0}
    real_write = pq.write_table

    def write_table(table, where, **kw):
        calls["n"] += 1
        if calls["n"] == 3:  # the third part: half written, then the disk is full
            where.write(b"PAR1" + b"\0" * 100)
            raise OSError(errno.ENOSPC, "No space left on device", getattr(where, "name", None))
        return real_write(table, where, **kw)

    monkeypatch.setattr(pq, "write_table", write_table)
    root = tmp_path / "store"
    code = main(["sweep", "--controller", "pd,adrc-pd", "--speed", "2,20", "--payload", "0,24.75", "--duration",
                 "0.05", "--out", str(root), "--workers", "1", "--chunk-size", "2", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 3 and len(err) == 1 and "No space left on device" in err[0] and "resume" in err[0], err
    assert not list((root / ".tmp").iterdir())  # the half-written part was removed
    monkeypatch.setattr(pq, "write_table", real_write)
    assert len(load_results(root)) == 4  # the two chunks written before
    s = run_sweep(spec(), root, workers=1, progress=False)
    assert (s.skipped, s.ran) == (4, 4)
    pd.testing.assert_frame_equal(table(root), table(clean))


# ---------------------------------------------------------------------------
# huge grids and the first chunk
# ---------------------------------------------------------------------------
def test_a_huge_grid_is_counted_without_being_built(capsys):
    import tracemalloc

    tracemalloc.start()
    assert main(["sweep", "--speed", "1:50:1000000000000", "--controller", "pd,adrc-npd", "--dry-run",
                 "--out", "never-written"]) == 0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert capsys.readouterr().out.startswith("2000000000000 cases: controller (2), speed (1000000000000)")
    assert peak < 50e6 and not Path("never-written").exists()
    # the lazy axis holds numpy.linspace's values exactly, so case ids do not depend on the axis' length
    s = build_spec(speed="1:50:1000000000000")
    ax = s.grid["speed"]
    assert (ax[0], ax[-1], len(ax)) == (1.0, 50.0, 10**12)
    assert s.to_dict()["grid"]["speed"] == "1.0:50.0:1000000000000"
    first = next(s.iter_cases())
    assert first.params["speed"] == 1.0


def test_first_chunk_is_sized_from_the_measured_case_cost(tmp_path, monkeypatch):
    import flexarm.experiments.sweep.runner as runner

    sp = spec(speed="1:20:40")
    est = runner.measure_case_seconds(sp)
    assert est is not None and est > runner.CASE_FIXED_S
    # with a case cost of 0.25 s the first chunks hold 4 cases (~1 s of work), whatever the fixed estimate says
    assert runner.auto_chunk_size(sp, 10**6, 1, "serial", case_seconds=0.25) == 4
    monkeypatch.setattr(runner, "measure_case_seconds", lambda spec: 0.25)
    written = []
    real = ResultStore.write_chunk

    def record(self, rows, blob=None):
        written.append(len(rows))
        return real(self, rows, blob)

    monkeypatch.setattr(ResultStore, "write_chunk", record)
    run_sweep(sp, tmp_path / "s", workers=1, progress=False)
    assert written[0] == 4


# ---------------------------------------------------------------------------
# compaction: one row per case
# ---------------------------------------------------------------------------
def _duplicate_a_part(root):
    """Copy the first part under another name: its 2 cases are now stored twice (10 rows for 8 cases)."""
    first = parts(root)[0]
    shutil.copy2(first, first.with_name("part-copy-000001.parquet"))
    assert sum(pq.ParquetFile(p).metadata.num_rows for p in parts(root)) == 10


def _single_part_ids(root):
    (merged,) = parts(root)
    return pq.read_table(merged).column("case_id").to_pylist()


def test_compaction_keeps_each_case_once(reference, tmp_path):
    from flexarm.experiments.sweep.store import compact_store

    clean, four = reference
    root = tmp_path / "store"
    shutil.copytree(four, root)
    _duplicate_a_part(root)
    assert compact_store(root) == 8  # rows kept: one per case
    ids = _single_part_ids(root)
    assert len(ids) == len(set(ids)) == 8
    pd.testing.assert_frame_equal(table(root), table(clean))


def test_a_resumed_sweep_compacts_a_store_holding_a_case_twice(reference, tmp_path):
    clean, four = reference
    root = tmp_path / "store"
    shutil.copytree(four, root)
    _duplicate_a_part(root)
    s = run_sweep(spec(), root, workers=1, progress=False)  # nothing to run; the store is compacted at the end
    assert (s.skipped, s.ran) == (8, 0)
    ids = _single_part_ids(root)
    assert sorted(ids) == sorted(set(ids)) and len(ids) == 8
