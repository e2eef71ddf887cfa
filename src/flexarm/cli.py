"""Command-line interface: ``flexarm analyze | simulate | reproduce | sweep | results``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["main"]


def _load_arm(spec: str | None, modes: int | None = None, payload: float | None = None):
    from .cases import CASES, get_case
    from .io import load_arm

    spec = spec or "liu2018"
    if spec in CASES:
        arm = get_case(spec)
    elif Path(spec).suffix == ".toml":
        if not Path(spec).is_file():
            raise ValueError(f"arm file {spec!r} does not exist")
        arm = load_arm(spec)
    else:
        raise ValueError(f"CASE = {spec!r} is neither a built-in case ({', '.join(CASES)}) nor a .toml arm file")
    if modes is not None:
        arm = arm.replace(modes=modes)
    if payload:
        arm = arm.with_payload_increase(payload)
    return arm


def _cmd_analyze(args) -> int:
    from .analysis import analyze_arm, format_analysis

    arm = _load_arm(args.case, args.modes)
    report = analyze_arm(arm, resolution=args.resolution)
    print(json.dumps(report, indent=2) if args.json else format_analysis(report))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flexarm", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("analyze", help="modes, natural frequencies, perturbation parameter mu, fast subsystem")
    p.add_argument("case", nargs="?", default="liu2018", help="built-in case name or ARM.toml (default liu2018)")
    p.add_argument("--modes", type=int, default=None, help="assumed modes per link (overrides the case)")
    p.add_argument("--resolution", type=int, default=None, help="grid points per joint for mu (default 73)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=_cmd_analyze)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:
        print(f"flexarm {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
