"""Shared machinery of the fuzz tests: run invalid inputs, classify what each did, trap work started too early.

A case is ``Case(label, call, field, guards)``: ``call()`` must raise ``ValueError`` or
``TypeError`` whose one-line message names ``field`` (as a word, case-insensitive), within
:data:`LIMIT_S`; ``guards`` are ``(module, attribute)`` pairs of the expensive steps (the
design, the run, the workers) that must not have been reached when the call is refused:
each is replaced, for the call, by a function raising :class:`WorkStarted`.
"""

from __future__ import annotations

import importlib
import re
import signal
import sys
import time
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from unittest import mock

LIMIT_S = 20.0  # a call that takes longer than this counts as a hang


class WorkStarted(BaseException):
    """Raised by a guarded expensive step: the input was not refused before the work started."""


class _Hang(BaseException):
    pass


@dataclass
class Case:
    label: str
    call: object
    field: str
    guards: tuple = field(default_factory=tuple)


@contextmanager
def _time_limit(seconds):
    if not hasattr(signal, "setitimer") or sys.platform.startswith("win"):  # pragma: no cover
        yield
        return

    def on_alarm(signum, frame):
        raise _Hang()

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _trap(where):
    def trapped(*args, **kwargs):
        raise WorkStarted(where)

    return trapped


@contextmanager
def guarded(guards):
    with ExitStack() as stack:
        for module, attr in guards:
            target = importlib.import_module(module)
            *owners, name = attr.split(".")
            for owner in owners:  # "Class.method"
                target = getattr(target, owner)
            stack.enter_context(mock.patch.object(target, name, _trap(f"{module}.{attr}")))
        yield


def names(message: str, field: str) -> bool:
    """Whether ``message`` names ``field`` as a word (case-insensitive): ``arm`` is not named by ``flexarm``."""
    return re.search(rf"(?<![A-Za-z0-9_]){re.escape(field)}(?![A-Za-z0-9_])", message, re.IGNORECASE) is not None


def outcome(case: Case) -> str | None:
    """``None`` if the case was refused clearly, else what went wrong (one line)."""
    t0 = time.perf_counter()
    try:
        with _time_limit(LIMIT_S), guarded(case.guards):
            case.call()
    except _Hang:
        return f"{case.label}: hangs (> {LIMIT_S} s)"
    except WorkStarted as exc:
        return f"{case.label}: not refused before the work started ({exc} was reached)"
    except (ValueError, TypeError) as exc:
        msg = str(exc)
        if not names(msg, case.field):
            return f"{case.label}: {type(exc).__name__} does not name {case.field!r}: {msg[:200]}"
        if "\n" in msg.strip():
            return f"{case.label}: message is not one line: {msg[:200]!r}"
        return None
    except Exception as exc:  # any other type is a bug
        return f"{case.label}: {type(exc).__name__} (not ValueError/TypeError): {str(exc)[:200]}"
    return f"{case.label}: accepted silently ({time.perf_counter() - t0:.2f} s)"


def run_cases(cases, title):
    """Run every case; returns ``(problems, seconds)`` and prints the counts tried / clear."""
    t0 = time.perf_counter()
    problems = [p for p in (outcome(c) for c in cases) if p is not None]
    seconds = time.perf_counter() - t0
    print(f"{title}: {len(cases)} invalid inputs tried, {len(cases) - len(problems)} refused clearly, {seconds:.1f} s")
    return problems, seconds


def fuzzed_controller_names(names=None) -> tuple:
    """The registered controller names the fuzz feeds: a sample of the wrapper names, not all of them.

    Every registered controller (the paper's schemes, the built-ins beyond the paper, any
    controller a module registers), every wrapper prefix (``zv``, ``zvd``, ``ei``, ...) in
    front of the first registered controller, and the first wrapper prefix in front of every
    registered controller.  The wrappers' own parameters are the same for every inner
    controller and checked before it is built (``register_wrapper(check=...)``), so the
    other ``PREFIX+NAME`` combinations repeat cases already tried; all of them would be
    ``len(prefixes) * len(controllers)`` more names (24 with 3 shapers and 8 controllers, and
    the API fuzz then took about 6 minutes instead of under one).
    """
    from flexarm.control.composite import _wrapped
    from flexarm.controllers import controller_names

    names = tuple(controller_names() if names is None else names)
    base = [n for n in names if _wrapped(n) is None]
    wrapped = [(n, *(lambda w: (w[0].name, w[1]))(_wrapped(n))) for n in names if _wrapped(n) is not None]
    prefixes = list(dict.fromkeys(p for _, p, _ in wrapped))
    chosen = list(base)
    for name, prefix, inner in wrapped:
        if (base and inner == base[0]) or (prefixes and prefix == prefixes[0]):
            chosen.append(name)
    return tuple(chosen)
