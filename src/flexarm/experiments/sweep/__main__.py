"""[experiments] ``python -m flexarm.experiments.sweep sweep|results ...``: the sweep commands without the main ``flexarm`` CLI."""

from __future__ import annotations

import argparse
import sys

from .cli import add_parsers


def build_parser() -> argparse.ArgumentParser:
    from .._cli import ArgumentParser, CommandParser

    parser = CommandParser(prog="python -m flexarm.experiments.sweep", description="flexarm sweeps: sweep | results")
    # optional: run_parser asks for the command, after argparse has named an unknown option
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)
    add_parsers(sub)
    return parser


def main(argv=None) -> int:
    from ..._startup import interrupted_exit
    from .._cli import run_parser

    return interrupted_exit(run_parser(build_parser, argv))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
