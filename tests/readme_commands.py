"""The commands of the README (shared by tests/test_readme.py and the quick-report fixture of conftest.py).

Commands are the lines of the README's fenced ``bash`` blocks (``&&`` chains split) and its inline
`` `flexarm ...` `` spans.  Two parts of the Quick start are not commands to run in the tests: ``pip install ...``
(it would repoint the shared installation; the package under test is this tree, put on ``PYTHONPATH``) and
``python -m pytest`` (the suite itself; ``.ci/run`` runs exactly that line).
"""

import os
import re
import shlex
import stat
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
FULL_REPRODUCE = "flexarm reproduce"


def fenced_blocks(text: str, lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", text, re.M | re.S)


def inline_commands(text: str) -> list[str]:
    return [m for m in re.findall(r"`(flexarm [^`]+)`", text)]


def readme_commands(text: str) -> list[str]:
    """Every shell command of the README, in order, without duplicates (see the module docstring)."""
    out = []
    for block in fenced_blocks(text, "bash"):
        for line in block.splitlines():
            line = line.split(" #", 1)[0].strip()
            if not line or line.startswith("#"):
                continue
            for part in (p.strip() for p in line.split("&&")):
                if part.startswith("pip install") or part == "python -m pytest":
                    continue
                out.append(part)
    out += inline_commands(text)
    return list(dict.fromkeys(out))


def command_env(tmp_path: Path) -> dict:
    """This tree's flexarm on PYTHONPATH and a ``flexarm`` executable for it first on PATH.

    ``LOKY_MAX_CPU_COUNT=1``: a command sees one core (:func:`flexarm.experiments.common.default_workers`), as
    on a one-core machine, so the reproductions and the sweep run their work in their own process instead of
    starting two workers that each import flexarm, matplotlib and python-control and load the compiled loops
    (the quick reproduction: 15.8-18.2 CPU-s against 22.4-25.1 s with two): the suite's own workers keep both
    cores busy already.  The pools are tested where they are the subject (tests/test_reproduce.py,
    tests/test_sweep_*.py, tests/test_tune.py)."""
    bin_dir = tmp_path / "_bin"
    bin_dir.mkdir(exist_ok=True)
    shim = bin_dir / "flexarm"
    shim.write_text(f"#!/bin/sh\nexec {shlex.quote(sys.executable)} -m flexarm.cli \"$@\"\n")
    shim.chmod(shim.stat().st_mode | stat.S_IEXEC)
    env = dict(os.environ, MPLBACKEND="Agg", LOKY_MAX_CPU_COUNT="1",
               PATH=f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src")] + [p for p in [os.environ.get("PYTHONPATH")] if p])
    return env


def run_command(cmd: str, cwd: Path, env: dict, timeout=900):
    return subprocess.run(["bash", "-c", cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)




def quick_reproduce_command(text: str) -> str:
    """The README's quick reproduction (the report fixture of the tests runs it)."""
    return next(c for c in readme_commands(text) if c.startswith("flexarm reproduce --quick"))
