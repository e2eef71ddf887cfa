"""Benchmark: the first ``flexarm reproduce`` on a fresh clone (cold numba cache), and the second (warm).

Copies the tracked sources (``git ls-files src``, so no ``__pycache__``/numba cache comes along) into a
temporary directory -- the state of a fresh clone; installing is excluded: the copy is put on PYTHONPATH,
as ``pip install -e .`` would -- and runs ``python -m flexarm reproduce`` there twice, timing wall and CPU
(user + system) of every process.  Prints the split that ``summary.json`` records:

* compile: the simulator's loops, one per controller composition (:mod:`flexarm.simulation.compilation`;
  wall, and CPU of each compiling process);
* runs: the closed-loop runs (CPU summed over the worker processes; wall of the stage);
* figures: figures and the animation (CPU summed over the workers);
* analysis and the rest: design quantities, linear analyses, CSV, report (the main process).

``--compare-serial`` adds a third run on another fresh copy with ``--workers 1`` (the simulator compiled in
one process) and checks that every number of every run is bitwise the same as the first run's
(the parallel compilation must give the same machine code).  ``--quick`` runs the quick experiment set.
Machine load is printed before each run: the numbers are only comparable on an idle machine.

    python benchmarks/bench_first_run.py [--quick] [--workers N] [--compare-serial]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIMIT_S = 150.0  # the first run's target on the project's 2-core machine (issue 10)


def fresh_copy(dest: Path) -> Path:
    """The tracked files of src/ (as a clone has them) under ``dest``; returns the src directory."""
    files = subprocess.run(["git", "ls-files", "src"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    for f in files:
        target = dest / f
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, target)
    return dest / "src"


def run(src: Path, out: Path, quick: bool, workers: int | None) -> dict:
    """One ``flexarm reproduce`` in a new process; wall, CPU of the process tree (waited-for children), summary."""
    env = dict(os.environ, PYTHONPATH=str(src), MPLBACKEND="Agg")
    cmd = [sys.executable, "-m", "flexarm.report.reproduction", "--out", str(out), "--no-progress"]
    cmd += ["--quick"] if quick else []
    cmd += ["--workers", str(workers)] if workers else []
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=out.parent, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"flexarm reproduce failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}")
    summary = json.loads((out / "summary.json").read_text())
    return {"wall_s": wall, "cpu_children_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
            "load": load, "summary": summary, "stdout": proc.stdout.strip()}


def split(r: dict) -> list[str]:
    s = r["summary"]
    t, p, comp = s["timings"], s.get("profile", {}), s.get("compile", {})
    lines = [f"  machine load (1 min) at start: {r['load']:.2f}; {s['workers']} worker process(es); "
             f"numba cache: {s['numba_cache']}"]
    lines.append("  install:  excluded (a fresh copy of src/ on PYTHONPATH, as pip install -e . would)")
    if comp.get("cold"):
        parts = ", ".join(f"{k} {v['wall_s']:.1f} s wall / {v['cpu_s']:.1f} s CPU" for k, v in comp["parts"].items())
        lines.append(f"  compile:  {t.get('compile_s', comp['wall_s']):6.1f} s wall   ({parts})")
    else:
        lines.append("  compile:     0.0 s (warm cache)")
    lines.append(f"  workers:  {t['workers_ready_s']:6.1f} s wall   (start the pool, load the cached simulator)")
    runs, figs, ana = (p.get(k, {"tasks": 0, "wall_s": 0.0, "cpu_s": 0.0}) for k in ("runs", "figures", "analysis"))
    stage = t["figure_runs_s"] + t["sweeps_and_figures_s"] + t["sweep_figures_s"]
    lines.append(f"  runs:     {runs['cpu_s']:6.1f} s CPU    ({runs['tasks']} runs, summed over the workers)")
    lines.append(f"  figures:  {figs['cpu_s']:6.1f} s CPU    ({figs['tasks']} figures and the animation)")
    lines.append(f"  analysis: {ana['cpu_s']:6.1f} s CPU    (linear analyses in the workers)")
    lines.append(f"  (runs, figures and analyses share the workers: {stage:.1f} s wall for the three stages)")
    lines.append(f"  design:   {t['design_s']:6.1f} s wall   (main process, during the compilation)")
    lines.append(f"  total:    {r['wall_s']:6.1f} s wall, {r['cpu_children_s']:.1f} s CPU of the processes waited for "
                 f"(main {p.get('main_cpu_s', float('nan')):.1f} s)")
    return lines


def numbers(summary: dict) -> dict:
    return {r["id"]: (r["status"], r["diverged_at"], json.dumps(r["metrics"]), json.dumps(r["extras"]))
            for r in summary["runs"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the quick experiment set")
    ap.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    ap.add_argument("--compare-serial", action="store_true",
                    help="also compile in one process (--workers 1) on a fresh copy and compare every number")
    ap.add_argument("--keep", action="store_true", help="keep the temporary directory")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="flexarm-first-run-"))
    try:
        src = fresh_copy(tmp / "clone")
        print(f"fresh copy of src/ in {tmp / 'clone'}; {os.cpu_count()} cores")
        first = run(src, tmp / "clone" / "report-cold", args.quick, args.workers)
        print(f"first run (cold numba cache): {first['stdout'].splitlines()[-1]}")
        print("\n".join(split(first)))
        verdict = "under" if first["wall_s"] < LIMIT_S else "OVER"
        print(f"  -> {first['wall_s']:.1f} s, {verdict} the {LIMIT_S:g} s target of a first run on 2 idle cores")
        second = run(src, tmp / "clone" / "report-warm", args.quick, args.workers)
        print(f"second run (warm cache): {second['wall_s']:.1f} s wall, {second['cpu_children_s']:.1f} s CPU")
        print("\n".join(split(second)))
        same = numbers(first["summary"]) == numbers(second["summary"])
        print(f"  every run's numbers bitwise equal to the first run's: {same}")
        if args.compare_serial:
            src2 = tmp / "clone2" / "src"  # the same sources as the first copy, without its cache
            shutil.copytree(src, src2, ignore=shutil.ignore_patterns("__pycache__"))
            serial = run(src2, tmp / "clone2" / "report-serial", args.quick, 1)
            print(f"first run compiled in one process (--workers 1): {serial['wall_s']:.1f} s wall, "
                  f"{serial['cpu_children_s']:.1f} s CPU")
            print("\n".join(split(serial)))
            same_serial = numbers(first["summary"]) == numbers(serial["summary"])
            print(f"  every run's numbers bitwise equal to the parallel compilation's: {same_serial}")
            if not same_serial:
                return 1
        return 0 if same else 1
    finally:
        if args.keep:
            print(f"kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
