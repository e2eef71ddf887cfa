"""[shared by every stage] Start-up of the command line: Ctrl-C while flexarm loads exits 130 without a traceback.

``import flexarm`` loads numba, SciPy and the compiled kernels (about a second), before
the command line's ``main`` -- which turns Ctrl-C into exit status 130 -- can run.  The
package imports its modules inside :func:`quiet_interrupt`: a ``KeyboardInterrupt``
during them, in a process started as the ``flexarm`` command or ``python -m
flexarm...``, ends the process with status 130 and one line on stderr.  In any other
process (a library import) the interrupt propagates unchanged.
"""

from __future__ import annotations

import contextlib
import os
import sys

__all__ = ["quiet_interrupt", "started_as_cli", "interrupted_exit"]

_OPTIONS_WITH_VALUE = {"-W", "-X", "--check-hash-based-pycs"}


def started_as_cli(argv=None, script=None) -> bool:
    """True when this interpreter was started as ``flexarm ...`` or ``python ... -m flexarm[.sub] ...``."""
    argv = list(getattr(sys, "orig_argv", []) if argv is None else argv)
    i = 1
    while i < len(argv):
        a = argv[i]
        if a == "-m":
            return i + 1 < len(argv) and argv[i + 1].split(".")[0] == "flexarm"
        if a.startswith("-m"):
            return a[2:].split(".")[0] == "flexarm"
        if a == "-c" or a.startswith("-c") or not a.startswith("-") or a == "-":
            break  # -c code, a script or stdin: not the command line
        i += 2 if a in _OPTIONS_WITH_VALUE else 1
    script = sys.argv[0] if script is None else script
    return os.path.basename(script or "") in ("flexarm", "flexarm.exe", "flexarm-script.py")


def interrupted_exit(code: int) -> int:
    """Return ``code``; in a ``flexarm`` process ended by SIGINT / SIGTERM (130 / 143), exit with it now.

    CPython marks a ``KeyboardInterrupt`` that lands inside C code running Python source
    (``PyRun_String``, used by some extension modules while they load) as unhandled even
    when it is caught, and then ends the process by SIGINT (status -2 / 130 in the shell
    but a signal, not an exit status, to a parent) at exit.  ``os._exit`` after flushing
    the standard streams gives the documented status instead; the commands release their
    resources (worker processes, the store's lock) before they return it.
    """
    if code in (130, 143) and started_as_cli():
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # pragma: no cover - a closed stream
                pass
        os._exit(code)
    return code


@contextlib.contextmanager
def quiet_interrupt():
    """Run the package's imports; Ctrl-C during them ends a ``flexarm`` command with status 130."""
    try:
        yield
    except KeyboardInterrupt:
        if not started_as_cli():
            raise
        sys.stderr.write("flexarm: error: interrupted while starting\n")
        interrupted_exit(130)
        raise SystemExit(130) from None  # pragma: no cover - interrupted_exit does not return here
