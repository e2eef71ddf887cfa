"""[report] ``flexarm reproduce``: the command line of the reproduction (kept light: heavy imports happen on run).

``add_parser(subparsers)`` adds the ``reproduce`` sub-command to flexarm's
argparse parser; ``main(argv)`` is the stand-alone entry (``python -m flexarm.report.reproduction``; the
former ``python -m flexarm.experiments.reproduce`` forwards to ``flexarm reproduce``).
"""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path

__all__ = ["add_parser", "build_parser", "main", "run_command", "parse_overrides"]

DESCRIPTION = (
    "Redo every simulation of section 4 of Liu, Liu & Meng (2018) (Figs. 4-11) on flexarm's default arm "
    "(geared_two_link; --case liu2018 for the paper's stated arm, whose failure the report shows in a section of its "
    "own), compare with the numbers the paper prints, judge each of its claims, and write report.html, report.md, "
    "fig04.png..fig11.png, animation.gif, summary.json and the data (CSV, NetCDF) into DIR. With --extended, also the robustness studies of the three "
    "controllers (sensor noise, torque limits, unmodelled modes, Monte Carlo; docs/robustness.md)."
)


def parse_overrides(items) -> dict:
    """``["eso_omega0=30", "adrc-npd.kp=[4, 4]"]`` -> ``{"eso_omega0": 30, "adrc-npd": {"kp": [4, 4]}}`` (JSON values)."""
    from ...control.composite import controller_names

    CONTROLLERS = controller_names()
    out: dict = {}
    for item in items or []:
        if "=" not in item:
            raise ValueError(f"--set {item!r} must look like [CONTROLLER.]NAME=VALUE")
        key, text = item.split("=", 1)
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        if "." in key and key.split(".", 1)[0] in CONTROLLERS:
            ctrl, name = key.split(".", 1)
            out.setdefault(ctrl, {})[name] = value
        else:
            out[key] = value
    return out


def _configure(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--out", default="flexarm-report", metavar="DIR", help="output directory (default ./flexarm-report)")
    p.add_argument("--quick", action="store_true", help="coarse grids and 4 s runs (for tests, < 20 s)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes for the runs and figures (default: the cores this process may use)")
    from ...model.cases import DEFAULT_CASE

    p.add_argument("--case", default=DEFAULT_CASE,
                   help=f"built-in case or ARM.toml (default {DEFAULT_CASE}; --case liu2018 redoes the whole case "
                        "study on the paper's stated arm)")
    p.add_argument("--controllers", default=None, metavar="A,B,C",
                   help="registered controllers to run, comma-separated (default pd,adrc-pd,adrc-npd, the paper's); "
                        "the paper's claims about a scheme not in the set are 'not evaluated'")
    p.add_argument("--set", action="append", metavar="[CONTROLLER.]NAME=VALUE",
                   help="controller parameter override (JSON value), for all controllers or one, e.g. "
                        "--set eso_omega0=30 --set adrc-npd.kp=[4,4]; repeatable")
    p.add_argument("--extended", action="store_true",
                   help="also run the robustness studies (sensor noise / quantisation / delay, torque limits and ESO "
                        "wind-up, unmodelled modes, Monte Carlo over EI, rho and payload) on a stable arm; "
                        "see docs/robustness.md")
    p.add_argument("--draws", type=int, default=None, metavar="N",
                   help="Monte Carlo draws of --extended (default 500; 40 with --quick)")
    p.add_argument("--extended-case", default=None, metavar="NAME",
                   help="arm of the --extended studies: a built-in case, ARM.toml or 'stiff-geared-test-arm' "
                        "(default: geared_two_link if flexarm has it, else stiff-geared-test-arm)")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    p.set_defaults(func=run_command)
    return p


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``reproduce`` to an ``argparse`` sub-parser collection; returns the new parser."""
    p = subparsers.add_parser("reproduce", help="redo the paper's case study (Figs. 4-11): HTML report, figures, data",
                              description=DESCRIPTION)
    return _configure(p)


def build_parser() -> argparse.ArgumentParser:
    from ...experiments._cli import ArgumentParser

    return _configure(ArgumentParser(prog="flexarm reproduce", description=DESCRIPTION))


def _check_arguments(args) -> None:
    """The command line's own checks, before any work (the pipeline checks the rest)."""
    from ...experiments._cli import check_output_dir
    from ..._validation import integer_at_least

    if args.workers is not None:
        integer_at_least("--workers", args.workers, 1)
    if getattr(args, "draws", None) is not None:
        integer_at_least("--draws", args.draws, 1)
    check_output_dir("--out", args.out)
    for label, case in (("--case", args.case), ("--extended-case", getattr(args, "extended_case", None))):
        if case is None or case == "stiff-geared-test-arm":
            continue
        from ...model.cases import CASES

        if case not in CASES and not (case.endswith(".toml") and Path(case).is_file()):
            raise ValueError(f"{label} = {case!r} is not allowed: must be a built-in case ({', '.join(CASES)}) or an "
                             "existing ARM.toml file")


def run_command(args) -> int:
    """Run the reproduction for parsed ``args``; 0 on success (diverged runs are results, not errors)."""
    import time

    from .pipeline import run_reproduction

    overrides = parse_overrides(args.set)
    argv = ["flexarm", "reproduce", "--out", str(args.out)]
    if args.quick:
        argv.append("--quick")
    if args.workers is not None:
        argv += ["--workers", str(args.workers)]
    from ...model.cases import DEFAULT_CASE

    if args.case != DEFAULT_CASE:
        argv += ["--case", args.case]
    names = None
    if getattr(args, "controllers", None) is not None:
        from ...control.composite import controller_names

        names = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
        bad = [c for c in names if c not in controller_names()]
        if bad or not names:
            what = f"unknown name(s) {bad}" if bad else "no controller named"
            raise ValueError(f"--controllers {args.controllers!r}: {what}; registered controllers: "
                             f"{', '.join(controller_names())}")
        argv += ["--controllers", ",".join(names)]
    for item in args.set or []:
        argv += ["--set", item]
    extended = bool(getattr(args, "extended", False))
    draws = getattr(args, "draws", None)
    ext_case = getattr(args, "extended_case", None)
    ext_settings = None
    if not extended and (draws is not None or ext_case is not None):
        raise ValueError("--draws and --extended-case need --extended")
    _check_arguments(args)
    if extended:
        from ...experiments.reproduce.extended import default_extended_settings

        argv.append("--extended")
        if draws is not None:
            argv += ["--draws", str(draws)]
        if ext_case is not None:
            argv += ["--extended-case", ext_case]
        ext_settings = default_extended_settings(args.quick, draws=draws, case=ext_case)
    t0 = time.perf_counter()
    summary = run_reproduction(args.out, quick=args.quick, workers=args.workers, case=args.case,
                               controller_overrides=overrides, progress=args.progress, command=shlex.join(argv),
                               controllers=names,
                               extended=extended, extended_settings=ext_settings)
    from ...experiments.reproduce.claims import NOT_TESTABLE

    c = summary["counts"]
    v = c["verdicts"]
    print(f"report: {Path(args.out) / 'report.html'} (case {summary['case']['name']}: {c['runs']} runs, "
          f"{c['diverged']} diverged; {len(summary['claims'])} claims: {v.get('holds', 0)} hold, "
          f"{v.get('does not hold', 0)} do not hold, {v.get(NOT_TESTABLE, 0)} not testable because the runs they "
          f"rest on diverged) in {time.perf_counter() - t0:.1f} s")
    tq = summary.get("torque") or {}
    if tq.get("exceeding"):
        print(f"drive torque limits exceeded in {len({e['run_id'] for e in tq['exceeding']})} runs (report section 6)")
    ext = summary.get("extended")
    if ext:
        mc = ext["studies"]["montecarlo"]["aggregate"]
        t_s = ext["settings"]["settle_time"]
        print(f"robustness studies on {ext['case']['name']}: {ext['counts']['runs']} runs, {ext['counts']['diverged']} "
              f"diverged, in {ext['timings']['total_s']:.1f} s; Monte Carlo ({ext['settings']['draws']} draws) settled "
              f"by {t_s:g} s: " + ", ".join(f"{c} {100 * mc[c]['settled_by']['fraction']:.1f} %" for c in mc))
    return 0


def main(argv=None) -> int:
    from ..._startup import interrupted_exit
    from ...experiments._cli import run_parser

    return interrupted_exit(run_parser(build_parser, argv, name="reproduce"))
