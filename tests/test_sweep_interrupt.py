"""Interrupt a sweep running in a subprocess (SIGINT, SIGTERM, kill -9), then resume it."""

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flexarm.experiments.sweep import build_spec, load_results, run_sweep
from flexarm.experiments.sweep.store import StoreWarning

ARGS = dict(case="liu2018", controller="adrc-pd", speed="1:30:50", payload="0,24.75", duration=0.2)
N_CASES = 100


def _children(pid):
    """Pids of the direct children of ``pid`` (Linux /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="uses /proc and fork")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=["SIGINT", "SIGTERM", "kill-9"])
def test_interrupt_then_resume(tmp_path, sig):
    out = tmp_path / "store"
    cmd = [sys.executable, "-m", "flexarm.experiments.sweep", "sweep", "--case", ARGS["case"], "--controller", ARGS["controller"],
           "--speed", ARGS["speed"],
           "--payload", ARGS["payload"], "--duration", str(ARGS["duration"]), "--out", str(out), "--workers", "2",
           "--chunk-size", "1", "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    parts = out / "metrics.parquet"
    deadline = time.monotonic() + 90
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if parts.is_dir() and len(list(parts.glob("part-*.parquet"))) >= 2:
                break
            time.sleep(0.01)
        assert proc.poll() is None, f"sweep ended before it could be interrupted: {proc.communicate()}"
        workers = _children(proc.pid)
        assert len(workers) >= 2
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    if sig == signal.SIGKILL:
        assert proc.returncode == -signal.SIGKILL
    else:
        name = "SIGINT" if sig == signal.SIGINT else "SIGTERM"
        assert proc.returncode == (130 if sig == signal.SIGINT else 143), stderr
        assert f"sweep interrupted by {name}" in stdout and "run the same command again to resume" in stdout
    # no worker outlives the sweep (kill -9 included: they die with their parent)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.1)
    assert not any(_alive(p) for p in workers)

    # the store is consistent: every part readable, no duplicates, only whole chunks
    before = load_results(out)
    assert 2 <= len(before) < N_CASES
    assert before["case_id"].is_unique
    assert set(before.status) <= {"ok", "failed"}
    assert not [p for p in parts.iterdir() if not p.name.startswith("part-") or p.suffix != ".parquet"]

    # the same sweep again resumes: the finished cases are skipped, the rest run
    spec = build_spec(**ARGS)
    if sig == signal.SIGKILL:  # the killed sweep could not release its lock: the resume takes it over
        with pytest.warns(StoreWarning, match=r"took over the stale lock .* is no longer running"):
            summary = run_sweep(spec, out, workers=2, progress=False)
    else:
        summary = run_sweep(spec, out, workers=2, progress=False)
    assert summary.skipped == len(before) and summary.ran == N_CASES - len(before)
    after = load_results(out)
    assert len(after) == N_CASES and after["case_id"].is_unique
    assert set(after.case_id) == {c.case_id for c in spec.iter_cases()}
    kept = after.set_index("case_id").loc[before.case_id]
    assert (kept["rms_error_1"].fillna(-1).values == before["rms_error_1"].fillna(-1).values).all()
    assert not list((out / ".tmp").glob("*")) or sig == signal.SIGKILL
