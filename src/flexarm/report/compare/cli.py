"""[report] ``flexarm compare``: the command line of the controller comparison (kept light: heavy imports on run).

``add_parser(subparsers)`` adds the ``compare`` sub-command to flexarm's argparse parser.  Every option is
checked before any work (a bad one: exit status 2, one line naming it; :mod:`flexarm.experiments._cli`); runs
lost to worker failures give status 1 (run the command again: the stores resume).
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

__all__ = ["add_parser", "run_command", "parse_list"]

DESCRIPTION = (
    "Compare registered controllers on one arm: time responses at the slowest and the fastest speed (default 2 and "
    "50 rad/s), nominal and heaviest payload; overshoot, 2 % settling time, RMS error, residual vibration and peak "
    "torque versus speed and payload; the linear stability margins of each at the design configuration; a table "
    "ranking them per metric with the winner of each column. Runs on the sweep engine (local processes or a Dask "
    "cluster) and writes report.html, report.md, summary.json, the CSVs and the figures into DIR (docs/compare.md)."
)


def parse_list(option: str, text, check) -> tuple | None:
    """``"2,50"`` -> ``(2.0, 50.0)``, each value checked by ``check(option, value)``; ``None`` stays ``None``."""
    if text is None:
        return None
    items = [t.strip() for t in str(text).split(",") if t.strip()]
    if not items:
        raise ValueError(f"{option} = {text!r} is not allowed: must be one or more comma-separated numbers")
    out = []
    for t in items:
        try:
            v = float(t)
        except ValueError:
            raise ValueError(f"{option} = {text!r} is not allowed: {t!r} is not a number") from None
        out.append(check(option, v))
    return tuple(out)


def _configure(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    from ...model.cases import DEFAULT_CASE

    p.add_argument("--case", default=DEFAULT_CASE, help=f"built-in case or ARM.toml (default {DEFAULT_CASE})")
    p.add_argument("--controllers", default=None, metavar="A,B,...",
                   help="registered controllers, comma-separated (default: every built-in base controller "
                        "flexarm.controllers.CONTROLLER_NAMES plus zvd+adrc-pd)")
    p.add_argument("--speed", default=None, metavar="W[,W...]",
                   help="maneuver speeds omega (rad/s), each > 0 (default 2,3,5,7.5,10,15,20,30,40,50); the time "
                        "responses and the ranking are at the slowest and the fastest")
    p.add_argument("--payload", default=None, metavar="DM[,DM...]",
                   help="payload increases of the plant (kg), each >= 0 (default 0,6.1875,12.375,18.5625,24.75); the "
                        "ranking is at the smallest and the largest")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="simulated time of every run (s), default 8")
    p.add_argument("--quick", action="store_true", help="coarse set: 4 s runs, speeds 2,10,50, payloads 0,24.75")
    p.add_argument("--out", default="flexarm-compare", metavar="DIR", help="output directory (default ./flexarm-compare)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: the cores this process may use)")
    p.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="run the sweeps on this Dask scheduler (tcp://HOST:PORT); the analysis stays local")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    p.set_defaults(func=run_command)
    return p


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``compare`` to an ``argparse`` sub-parser collection; returns the new parser."""
    p = subparsers.add_parser("compare", help="compare controllers on one arm: ranking, margins, HTML report",
                              description=DESCRIPTION)
    return _configure(p)


def _check(args):
    """Every option checked before any work; returns ``(controllers, speeds, payloads)``."""
    from ..._validation import integer_at_least, physical, positive
    from ...control.composite import controller_names
    from ...experiments._cli import check_output_dir
    from ...model.cases import CASES

    names = None
    if args.controllers is not None:
        names = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
        bad = [c for c in names if c not in controller_names()]
        if bad or not names:
            what = f"unknown name(s) {', '.join(map(repr, bad))}" if bad else "names no controller"
            raise ValueError(f"--controllers = {args.controllers!r} is not allowed: {what}; registered controllers: "
                             f"{', '.join(controller_names())}")
        if len(set(names)) != len(names):
            raise ValueError(f"--controllers = {args.controllers!r} is not allowed: a controller is named twice")
    speeds = parse_list("--speed", args.speed, positive)
    payloads = parse_list("--payload", args.payload, lambda o, v: physical(o, v, "payload_increase"))
    if args.duration is not None:
        positive("--duration", args.duration)
    if args.workers is not None:
        integer_at_least("--workers", args.workers, 1)
    if args.case not in CASES and not (str(args.case).endswith(".toml") and Path(args.case).is_file()):
        raise ValueError(f"--case = {args.case!r} is not allowed: must be a built-in case ({', '.join(CASES)}) or an "
                         "existing ARM.toml file")
    if args.scheduler is not None:
        from ...experiments.sweep.runner import _check_scheduler

        try:
            _check_scheduler(args.scheduler)
        except ValueError as exc:
            raise ValueError(f"--{exc}") from None
    check_output_dir("--out", args.out)
    return names, speeds, payloads


def run_command(args) -> int:
    """Run the comparison for parsed ``args``; 0 on success (diverged runs are results, not errors)."""
    import time

    from . import run_comparison

    names, speeds, payloads = _check(args)
    argv = ["flexarm", "compare", "--case", str(args.case)]
    for opt, v in (("--controllers", args.controllers), ("--speed", args.speed), ("--payload", args.payload),
                   ("--duration", args.duration), ("--workers", args.workers), ("--scheduler", args.scheduler)):
        if v is not None:
            argv += [opt, str(v)]
    if args.quick:
        argv.append("--quick")
    argv += ["--out", str(args.out)]
    import sys

    from ...experiments._cli import EXIT_CODES
    from ...experiments.compare.pipeline import ComparisonIncomplete

    t0 = time.perf_counter()
    try:
        summary = run_comparison(args.out, controllers=names, case=args.case, speeds=speeds, payloads=payloads,
                                 duration=args.duration, quick=args.quick, workers=args.workers,
                                 scheduler=args.scheduler, progress=args.progress, command=shlex.join(argv))
    except ComparisonIncomplete as exc:  # the work ran but failed: status 1, as a sweep with lost chunks
        print(f"flexarm compare: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_CODES["failed"]
    c = summary["counts"]
    ov = summary["overall"]
    print(f"report: {Path(args.out) / 'report.html'} ({c['controllers']} controllers, {c['runs']} runs, {c['failed']} "
          f"failed) in {time.perf_counter() - t0:.1f} s; best mean rank: {', '.join(ov['winners'])}")
    for n, err in summary["controllers"]["skipped"].items():
        print(f"not compared: {n}: {err}")
    return 0
