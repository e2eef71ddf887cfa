"""[experiments] What every command line shares: exit codes, one-line errors, output-path checks, the runner.

``flexarm`` (:mod:`flexarm.cli`), ``flexarm reproduce`` (:mod:`flexarm.report.reproduction.cli`) and
``flexarm sweep`` / ``results`` (:mod:`flexarm.experiments.sweep.cli`) use these, so they sit below all three.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import warnings
from pathlib import Path

__all__ = ["EXIT_CODES", "ArgumentParser", "CommandParser", "check_output_file", "check_output_dir", "run_parser"]

#: Exit status of every ``flexarm`` command.
EXIT_CODES = {
    "ok": 0, "failed": 1, "invalid input": 2, "i/o error": 3, "store locked": 4, "SIGINT": 130, "SIGTERM": 143,
}


class ArgumentParser(argparse.ArgumentParser):
    """``argparse`` parser whose usage errors are one line on stderr (exit status 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class CommandParser(ArgumentParser):
    """The top-level parser of a command set (``flexarm COMMAND ...``): an option given before the command is named
    as unknown (argparse would take the next word for the command and report an invalid choice)."""

    def parse_known_args(self, args=None, namespace=None):
        argv = list(sys.argv[1:] if args is None else args)
        own = {s for a in self._actions for s in a.option_strings}
        for token in argv:
            if not token.startswith("-") or token == "-":
                break  # the command: what follows is its own
            if token.split("=", 1)[0] not in own:
                self.error(f"unrecognized arguments: {token} (options go after the command: {self.prog} COMMAND "
                           f"{token} ...)")
        return super().parse_known_args(argv, namespace)


def _one_line(text) -> str:
    return " ".join(str(text).split())


def _write_probe(folder: Path) -> str | None:
    """``None`` if a file can be created in ``folder``, else the reason."""
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".flexarm-write-test-"):
            pass
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def check_output_file(option: str, path, suffixes=None) -> Path:
    """Check, before any work, that ``path`` can be written; ``ValueError`` naming ``option`` otherwise."""
    p = Path(path)
    if suffixes and p.suffix.lower() not in suffixes:
        raise ValueError(f"{option} = {str(path)!r} is not allowed: must end in {' or '.join(suffixes)}")
    if p.is_dir():
        raise ValueError(f"{option} = {str(path)!r} is not allowed: it is a directory, must be a file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"{option} = {str(path)!r} is not allowed: the folder {str(parent)!r} does not exist")
    reason = _write_probe(parent)
    if reason is None and p.exists() and not os.access(p, os.W_OK):
        reason = "the file is not writable"
    if reason:
        raise ValueError(f"{option} = {str(path)!r} is not allowed: cannot write there ({reason})")
    return p


def check_output_dir(option: str, path) -> Path:
    """Check, before any work, that the directory ``path`` exists or can be created and written."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{option} = {str(path)!r} is not allowed: must be a directory (it is a file)")
    anc = p
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise ValueError(f"{option} = {str(path)!r} is not allowed: {str(anc)!r} is a file, not a folder")
    reason = _write_probe(anc)
    if reason:
        raise ValueError(f"{option} = {str(path)!r} is not allowed: cannot write in {str(anc)!r} ({reason})")
    return p


def _os_error_message(exc: OSError) -> str:
    if exc.strerror and getattr(exc, "filename", None):
        return f"{exc.strerror}: {exc.filename}"
    return _one_line(exc.strerror or exc)



def run_parser(parser, argv=None, name: str | None = None) -> int:
    """Parse ``argv`` and run the chosen command; returns the exit status (:data:`EXIT_CODES`).

    ``parser`` is an ``argparse.ArgumentParser`` or a function building one (called here, so a
    Ctrl-C while it is built is handled too).

    Usage errors, ``ValueError`` / ``TypeError`` (invalid input) give status 2, an ``OSError``
    during the work status 3, a locked sweep store status 4 and Ctrl-C status 130: each a
    single line on stderr, without a traceback.  Warnings are printed as one line each.
    """
    from .sweep.store import StoreLocked

    prog = "flexarm" if name is None else f"flexarm {name}"

    def say(kind, text):
        print(f"{prog}: {kind}: {_one_line(text)}", file=sys.stderr, flush=True)

    def show(message, category, filename, lineno, file=None, line=None):
        say("warning", message)

    try:
        if not isinstance(parser, argparse.ArgumentParser):
            parser = parser()
        args = parser.parse_args(argv)
        if not hasattr(args, "func"):  # no command (the sub-commands are optional so that a bad option is named)
            choices = next((a.choices for a in parser._actions if isinstance(a, argparse._SubParsersAction)), {})
            parser.error(f"a command is required: one of {', '.join(choices)}")
        prog = f"flexarm {name or args.command}"
        with warnings.catch_warnings():
            warnings.showwarning = show
            return args.func(args)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2, already printed)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    except KeyboardInterrupt:
        say("error", "interrupted")
        return EXIT_CODES["SIGINT"]
    except StoreLocked as exc:
        say("error", exc)
        return EXIT_CODES["store locked"]
    except (ValueError, TypeError) as exc:
        say("error", exc)
        return EXIT_CODES["invalid input"]
    except OSError as exc:
        say("error", _os_error_message(exc))
        return EXIT_CODES["i/o error"]
