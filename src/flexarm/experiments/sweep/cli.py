"""[experiments] Command line of sweeps: ``flexarm sweep`` and ``flexarm results``.

:func:`add_parsers` registers both subcommands on an ``argparse`` subparsers
object; each sets ``func`` (returning the exit code) like the other
``flexarm`` commands.  ``python -m flexarm.experiments.sweep`` runs them standalone.
"""

from __future__ import annotations

import argparse
import re
import sys

__all__ = ["add_parsers", "cmd_sweep", "cmd_results", "format_results"]

EXIT_INTERRUPTED = {"SIGINT": 130, "SIGTERM": 143}
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _key_value(text: str) -> tuple[str, str]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: must be NAME=VALUES, e.g. eso_omega0=10,20,40")
    k, v = text.split("=", 1)
    if not k.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: must be NAME=VALUES with a name")
    return k.strip(), v.strip()


def _distribution(text: str) -> tuple[str, dict]:
    name, rest = _key_value(text)
    if ":" not in rest:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not allowed: must be NAME=DIST:A,B with DIST uniform (low, high), normal (mean, std) "
            "or lognormal (median, sigma), e.g. payload=uniform:0,30")
    dist, args = rest.split(":", 1)
    keys = {"uniform": ("low", "high"), "normal": ("mean", "std"), "lognormal": ("median", "sigma")}.get(dist)
    parts = args.split(",")
    if keys is None or len(parts) != 2:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not allowed: must be NAME=DIST:A,B with DIST uniform, normal or lognormal")
    try:
        a, b = float(parts[0]), float(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: A and B must be numbers") from None
    return name, {"dist": dist, keys[0]: a, keys[1]: b}


def add_parsers(subparsers) -> None:
    """Register ``sweep`` and ``results`` on ``subparsers`` (from ``ArgumentParser.add_subparsers``)."""
    p = subparsers.add_parser(
        "sweep", help="run a parameter sweep (grid x Monte Carlo) into a resumable result store",
        description="Run every case of a sweep not yet in --out; rerunning the same command resumes. "
                    "Options override / extend SPEC.toml. Value lists: 'a,b,c' or 'start:stop:count'.")
    p.add_argument("spec", nargs="?", metavar="SPEC.toml", help="experiment spec (see docs/sweeps.md)")
    p.add_argument("--case", help="design model: built-in case name or ARM.toml (default flexarm.cases.DEFAULT_CASE, geared_two_link)")
    p.add_argument("--controller", help="controllers to sweep, e.g. pd,adrc-pd,adrc-npd (default adrc-npd)")
    p.add_argument("--speed", help="maneuver speeds (rad/s), e.g. 1:50:50")
    p.add_argument("--payload", help="payload increases of the plant (kg), e.g. 0,8.25,16.5,24.75")
    p.add_argument("--plant-modes", help="assumed modes per link of the plant (grid axis modes), e.g. 2,3,4")
    p.add_argument("--angle-noise", help="std of white noise on the measured joint angles (rad), e.g. 0,1e-4,1e-3")
    p.add_argument("--deflection-noise", help="std of white noise on the measured modal coordinates (m), e.g. 0,1e-4")
    p.add_argument("--encoder-counts", help="encoder counts per revolution (0: no quantisation), e.g. 0,1024,4096")
    p.add_argument("--delay", help="measurement delay in control samples, e.g. 0,1,2,4")
    p.add_argument("--torque-limit", help="torque saturation of every joint (N m; inf: none), e.g. inf,200,100")
    p.add_argument("--torque-rate-limit", help="torque rate limit of every joint (N m/s; inf: none), e.g. inf,1e4")
    p.add_argument("--duration", type=float, help="simulated time per case (s, default 5)")
    p.add_argument("--dt", type=float, help="RK4 step (s, default 5e-4)")
    p.add_argument("--grid", type=_key_value, action="append", default=[], metavar="NAME=VALUES",
                   help="another grid axis, e.g. eso_omega0=10,20,40 or ei_scale=0.8:1.2:5 (repeatable)")
    p.add_argument("--mc", type=_distribution, action="append", default=[], metavar="NAME=DIST:A,B",
                   help="a Monte Carlo parameter, e.g. payload=uniform:0,30 or ei_scale=normal:1,0.05 (repeatable)")
    p.add_argument("--draws", type=int, help="Monte Carlo draws per grid point")
    p.add_argument("--seed", type=int, help="Monte Carlo seed (default 0)")
    p.add_argument("--timeseries", action="store_true", default=None, help="keep time series (NetCDF per chunk)")
    p.add_argument("--decimation", type=int, help="keep every k-th sample of the time series (default 10)")
    p.add_argument("--out", required=True, metavar="DIR", help="result store directory")
    p.add_argument("--workers", type=int, help="local worker processes (default: the cores this process may use)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler, e.g. tcp://HOST:8786")
    p.add_argument("--engine", choices=("auto", "serial", "processes", "threads", "dask"), help="execution engine")
    p.add_argument("--chunk-size", type=int, help="cases per chunk (default: automatic)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-batch", action="store_true", default=None,
                   help="run every case through flexarm.simulate instead of batched (the same numbers)")
    p.add_argument("--dry-run", action="store_true",
                   help="validate (the first case of every controller is built, not run) and print the number of "
                        "cases; run nothing")
    p.set_defaults(func=cmd_sweep)

    r = subparsers.add_parser("results", help="summarise (and export) the results of a sweep",
                              description="Print a summary table of a sweep's result store; --csv exports all rows.")
    r.add_argument("dir", metavar="DIR", help="result store directory (the --out of flexarm sweep)")
    r.add_argument("--csv", metavar="FILE", help="write every row to FILE as CSV")
    r.add_argument("--by", default=None, help="columns to group the summary by (default: controller)")
    r.set_defaults(func=cmd_results)


def _spec_from_args(args):
    from .loading import build_spec

    return build_spec(
        args.spec, case=args.case, controller=args.controller, speed=args.speed, payload=args.payload,
        duration=args.duration, dt=args.dt, grid=dict(args.grid), draws=args.draws, seed=args.seed,
        montecarlo=dict(args.mc) or None, timeseries=args.timeseries, decimation=args.decimation,
        angle_noise=args.angle_noise, deflection_noise=args.deflection_noise, encoder_counts=args.encoder_counts,
        delay=args.delay, torque_limit=args.torque_limit, torque_rate_limit=args.torque_rate_limit,
        plant_modes=args.plant_modes,
    )


def cmd_sweep(args) -> int:
    from .._cli import check_output_dir
    from .runner import SweepInterrupted, run_sweep

    spec = _spec_from_args(args)
    if not args.dry_run:
        check_output_dir("--out", args.out)
    if args.dry_run:
        from .runner import check_runnable

        check_runnable(spec)  # the first case of every controller is built (settings only a builder can check)
        axes = ", ".join(f"{k} ({len(v)})" for k, v in spec.grid.items())
        mc = f" x {spec.draws} Monte Carlo draws ({', '.join(sorted(spec.distributions))})" if spec.draws else ""
        print(f"{spec.n_cases} cases: {axes}{mc}")
        return 0
    if args.scheduler is None and args.engine in (None, "auto", "serial", "processes", "threads"):
        # a cold numba cache: compile the simulator once, with a notice (flexarm.simulation.compilation),
        # instead of letting every local worker compile it alone
        from ...simulation.compilation import compile_simulator
        from .runner import default_workers

        # the paper's schemes' compositions (any arm, any gains); other registered controllers compile in the workers
        compile_simulator(workers=min(2, args.workers or default_workers()), progress=not args.no_progress)
    try:
        summary = run_sweep(spec, args.out, workers=args.workers, scheduler=args.scheduler, engine=args.engine,
                            chunk_size=args.chunk_size, progress=not args.no_progress,
                            batch=False if args.no_batch else None)
    except SweepInterrupted as exc:
        print(exc.summary.format(), flush=True)
        return EXIT_INTERRUPTED.get(exc.summary.interrupted, 130)
    except KeyboardInterrupt:  # before any case ran
        print("sweep interrupted before it started", file=sys.stderr)
        return 130
    print(summary.format(), flush=True)
    return 1 if summary.lost else 0


def format_results(df, by=None) -> str:
    """Summary table: cases, ok, failed and medians of the main metrics per group."""
    import pandas as pd

    if by is None:
        by = ["controller"] if "controller" in df.columns else []
    elif isinstance(by, str):
        by = [b.strip() for b in by.split(",") if b.strip()]
    for b in by:
        if b not in df.columns:
            raise ValueError(f"--by = {b!r} is not allowed: must be a column of the results "
                             f"({', '.join(c for c in df.columns if not c.startswith(('elapsed', 'timeseries')))})")
    lines = [f"{len(df)} case(s) in the store" + (f" of {df.attrs['n_cases']} in the spec" if df.attrs.get("n_cases")
                                                   else "")]
    if df.empty:
        return lines[0]
    ok = df["status"] == "ok"
    lines[0] += f": {int(ok.sum())} ok, {int((~ok).sum())} failed"
    metric_cols = [c for c in df.columns if c.rsplit("_", 1)[0] in ("settling_time", "overshoot", "rms_error")]
    work = df.assign(_ok=ok.astype(int), _failed=(~ok).astype(int))
    if by:
        g = work.groupby(by, sort=True, dropna=False)
        table = pd.DataFrame({"cases": g.size(), "ok": g["_ok"].sum(), "failed": g["_failed"].sum()})
        for c in metric_cols:
            table[f"median {c}"] = work[ok].groupby(by, sort=True, dropna=False)[c].median()
    else:
        table = pd.DataFrame({"cases": [len(df)], "ok": [int(ok.sum())], "failed": [int((~ok).sum())]})
        for c in metric_cols:
            table[f"median {c}"] = [df.loc[ok, c].median()]
    with pd.option_context("display.width", 200, "display.max_columns", 50, "display.float_format", "{:.4g}".format):
        lines.append(table.to_string())
    if (~ok).any():
        kinds = df.loc[~ok, "error"].fillna("").map(lambda e: _NUMBER.sub("#", e)[:100])
        errors = kinds.value_counts().head(5)
        lines.append("most frequent errors:")
        lines += [f"  {n:6d} x {msg}" for msg, n in errors.items()]
    return "\n".join(lines)


def cmd_results(args) -> int:
    from .._cli import check_output_file
    from .store import load_results

    if args.csv:
        check_output_file("--csv", args.csv)
    df = load_results(args.dir)
    print(format_results(df, args.by))
    if args.csv:
        df.to_csv(args.csv, index=False)
        print(f"wrote {len(df)} row(s) to {args.csv}")
    return 0
