"""Every command the README shows runs as written (in a temporary directory), and what it says of them holds.

Commands are the lines of the README's fenced ``bash`` blocks (``&&`` chains split) and its inline
`` `flexarm ...` `` spans; the ``python`` blocks run as one script.  Two parts of the Quick start are not run
here: ``pip install ...`` (it would repoint the shared installation; the package under test is this tree,
put on ``PYTHONPATH``) and ``python -m pytest`` (this suite itself; ``.ci/run`` runs exactly that line).
The full ``flexarm reproduce`` (the first Quick start command) runs in :func:`test_quick_start_reproduce`
(marked slow; it is the project's "done" check: the default report has no diverged run).
"""

import json
import os
import re
import shlex
import stat
import subprocess
import sys
from pathlib import Path

import pytest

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


def _env(tmp_path: Path) -> dict:
    """This tree's flexarm on PYTHONPATH and a ``flexarm`` executable for it first on PATH."""
    bin_dir = tmp_path / "_bin"
    bin_dir.mkdir(exist_ok=True)
    shim = bin_dir / "flexarm"
    shim.write_text(f"#!/bin/sh\nexec {shlex.quote(sys.executable)} -m flexarm.cli \"$@\"\n")
    shim.chmod(shim.stat().st_mode | stat.S_IEXEC)
    env = dict(os.environ, MPLBACKEND="Agg", PATH=f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src")] + [p for p in [os.environ.get("PYTHONPATH")] if p])
    return env


def _run(cmd: str, cwd: Path, env: dict, timeout=900):
    return subprocess.run(["bash", "-c", cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def test_quick_start_is_the_two_commands_and_the_ci_runs_the_test_command():
    text = README.read_text()
    quick = text[text.index("## Quick start"):]
    block = fenced_blocks(quick, "bash")[0]
    assert block.splitlines() == ["pip install -e . && flexarm reproduce",
                                  'pip install -e ".[test]" && python -m pytest']
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()
    assert ci[-1] == 'pip install -e ".[test]" && python -m pytest'
    cmds = readme_commands(text)
    assert FULL_REPRODUCE in cmds and "python -m pytest" not in cmds and not any("pip" in c for c in cmds)
    assert len(cmds) >= 8


def test_every_readme_command_runs_as_written(tmp_path):
    """Each command (but the full reproduction, below) in a fresh directory, in the README's order."""
    env = _env(tmp_path)
    work = tmp_path / "work"
    work.mkdir()
    cmds = [c for c in readme_commands(README.read_text()) if c != FULL_REPRODUCE]
    outputs = {}
    for cmd in cmds:
        proc = _run(cmd, work, env)
        assert proc.returncode == 0, f"{cmd!r} failed ({proc.returncode}):\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
        outputs[cmd] = proc.stdout
    # what the README says of them
    assert "Perturbation parameter" in outputs["flexarm analyze"]
    liu = next(v for k, v in outputs.items() if k.startswith("flexarm analyze liu2018"))
    geared = next(v for k, v in outputs.items() if k == "flexarm analyze --controller adrc-npd")
    # the default arm's loops are stable, liu2018's are not ("on liu2018: unstable")
    assert "continuous: stable" in geared and "sampled   : stable" in geared and "UNSTABLE" not in geared
    assert "continuous: UNSTABLE" in liu
    assert (work / "run.nc").is_file()
    summary = json.loads((work / "quick-report" / "summary.json").read_text())
    assert summary["case"]["name"] == "geared_two_link" and summary["settings"]["quick"]
    assert (work / "sweep-out").is_dir()


def test_readme_python_runs_as_written(tmp_path):
    """The README's Python blocks, as one script; and its statement that liu2018 diverges on the same call."""
    text = README.read_text()
    blocks = fenced_blocks(text, "python")
    assert len(blocks) >= 2
    script = tmp_path / "readme_use.py"
    script.write_text("\n".join(blocks) + '''
import json
print(json.dumps({"case": flexarm.cases.DEFAULT_CASE, "samples": int(res.t.size)}))
try:
    flexarm.simulate(flexarm.cases.liu2018(), flexarm.controllers.from_paper("adrc-npd", flexarm.cases.liu2018()),
                     traj, duration=6.0, dt=5e-4)
    print("liu2018: finished")
except flexarm.SimulationDiverged as exc:
    print(f"liu2018: diverged at {exc.time}; partial {exc.partial.n_samples}")
''')
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=_env(tmp_path), capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "run.nc").is_file()
    t_div = float(re.search(r"liu2018: diverged at ([0-9.]+)", proc.stdout).group(1))
    assert 0.5 < t_div < 2.0  # "after about a second"
    assert "0.00957" in text and "0.0167" in text
    assert '"case": "geared_two_link"' in proc.stdout


@pytest.mark.slow
def test_quick_start_reproduce(tmp_path):
    """``flexarm reproduce`` as written: the default case study, its full set of runs, none diverged; the first
    screen shows the headline comparison and the stated-arm section shows liu2018's instability."""
    env = _env(tmp_path)
    proc = _run(FULL_REPRODUCE, tmp_path, env, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = tmp_path / "flexarm-report"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["case"]["name"] == "geared_two_link" and not summary["settings"]["quick"]
    assert summary["counts"]["runs"] == 159 and summary["counts"]["diverged"] == 0
    html = (out / "report.html").read_text()
    top = html[: html.index('id="1-time-responses-figs-4-7"')]
    assert 'id="headline"' in top and "headline.png" in top and "claims:" in top and 'id="toc"' in top
    st = summary["stated_arm"]
    assert all(r["status"] == "diverged" for r in st["runs"].values())
    assert all(not r["stable"] for r in st["linear_stability"]["rows"] if r["controller"] != "pd"
               or r["loop"].startswith("sampled"))
    assert "159 runs, 0 diverged" in proc.stdout
