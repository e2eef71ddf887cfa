"""[experiments] Command line of the tuner: ``flexarm tune SPEC.toml --out DIR [--workers N] [--scheduler ADDR]``.

:func:`add_parser` registers the subcommand; the report (``pareto.png``, ``report.html``) is written by the
report stage, whose writer the caller passes (:mod:`flexarm.cli` passes
:func:`flexarm.report.tuning.write_tuning_report`), so this module imports nothing to its right.
"""

from __future__ import annotations

__all__ = ["add_parser", "cmd_tune"]


def add_parser(subparsers, report_writer=None) -> None:
    """Register ``tune`` on ``subparsers``; ``report_writer(result)`` writes the report after a tuning."""
    p = subparsers.add_parser(
        "tune", help="tune a controller's parameters over scenarios (Optuna; resumable trial store)",
        description="Search the parameters of a registered controller within the bounds of SPEC.toml over its "
                    "scenarios, pruning candidates that fail the linear constraints before simulating them; write "
                    "the trials, the Pareto front, the chosen design (design.toml, accepted by simulate and sweep) "
                    "and a report comparing it with the baseline. Rerunning the same command resumes "
                    "(docs/tuning.md). Needs Optuna (pip install 'flexarm[tune]').")
    p.add_argument("spec", metavar="SPEC.toml", help="tuning spec (see docs/tuning.md, examples/specs/)")
    p.add_argument("--out", required=True, metavar="DIR", help="tuning directory (created; resumed if it exists)")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: spec, else the cores this process may use)")
    p.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="Dask scheduler address (tcp://HOST:PORT): evaluate the trials on that cluster")
    p.add_argument("--trials", type=int, default=None, help="total trials (default: the spec's [search] trials)")
    p.add_argument("--no-report", action="store_true", help="do not write pareto.png and report.html")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_tune, report_writer=report_writer)


def cmd_tune(args) -> int:
    from .._cli import EXIT_CODES, check_output_dir
    from .spec import load_tune_spec
    from .study import TuningInterrupted, run_tuning

    try:
        import optuna  # noqa: F401
    except ImportError:
        raise ValueError("flexarm tune needs Optuna: pip install 'flexarm[tune]' (or pip install optuna)") from None
    check_output_dir("--out", args.out)
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers = {args.workers!r} is not allowed: must be an integer >= 1")
    spec = load_tune_spec(args.spec)
    try:
        result = run_tuning(spec, args.out, workers=args.workers, scheduler=args.scheduler, trials=args.trials,
                            progress=not args.quiet)
    except TuningInterrupted as exc:
        import sys

        print(f"flexarm tune: {exc}", file=sys.stderr)
        return EXIT_CODES[exc.signal_name]
    if args.report_writer is not None and not args.no_report:
        args.report_writer(result)
    print(format_result(result))
    return 0


def format_result(result) -> str:
    s = result.summary
    c = s["counts"]
    lines = [f"tuning of {s['controller']['name']} in {result.out}: {c['finished']} trials, {c['feasible']} feasible, "
             f"{c.get('pruned', 0)} pruned, {c.get('fail', 0)} failed; Pareto front {c['pareto']} trial(s)"]
    ch = s["chosen"]
    names = [f"{how} {m}" for m, how in s["objectives"]]
    base = s["baseline"].get("objectives") or [None] * len(names)
    if ch is None:
        lines.append("no feasible trial: no design written (see trials.csv: violations)")
    else:
        lines.append(f"chosen: trial {ch['trial']} (rule '{ch['rule']}'), written to {result.design_file}")
        for nm, v, b in zip(names, ch["objectives"], base):
            lines.append(f"  {nm:>24s}: {v:10.4g}   baseline ({s['baseline_controller']['name']}) "
                         + (f"{b:.4g}" if b is not None else "-"))
        lines.append("  parameters: " + ", ".join(f"{k} = {v}" for k, v in ch["params"].items()))
    return "\n".join(lines)
