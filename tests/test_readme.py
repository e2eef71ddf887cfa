"""Every command the README shows runs as written (in a temporary directory), and what it says of them holds.

The commands are those of :mod:`readme_commands`; the ``python`` blocks run as one script.  The quick
reproduction runs once for the session (the ``quick_report`` fixture, whose report tests/test_reproduce.py
checks); the full ``flexarm reproduce`` (the first Quick start command) runs in
:func:`test_quick_start_reproduce` (marked slow; it is the project's "done" check: the default report has no
diverged run).
"""

import json
import re
import subprocess
import sys

import pytest

from readme_commands import (FULL_REPRODUCE, README, ROOT, command_env, fenced_blocks, quick_reproduce_command,
                             readme_commands, run_command)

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


def test_every_readme_command_runs_as_written(tmp_path, quick_report):
    """Each command in a fresh directory, in the README's order -- but the full reproduction (below) and the
    quick one, which the session's report fixture runs as written (``quick_report``; its checks are in
    tests/test_reproduce.py)."""
    env = command_env(tmp_path)
    work = tmp_path / "work"
    work.mkdir()
    quick = quick_reproduce_command(README.read_text())
    out, summary, proc = quick_report
    assert proc.args[-1] == quick and proc.returncode == 0
    cmds = [c for c in readme_commands(README.read_text()) if c not in (FULL_REPRODUCE, quick)]
    outputs = {}
    for cmd in cmds:
        proc = run_command(cmd, work, env)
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
    assert summary["case"]["name"] == "geared_two_link" and summary["settings"]["quick"]
    assert summary["workers"] == 1  # command_env's LOKY_MAX_CPU_COUNT=1, honoured by the default worker count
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
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=command_env(tmp_path), capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "run.nc").is_file()
    t_div = float(re.search(r"liu2018: diverged at ([0-9.]+)", proc.stdout).group(1))
    assert 0.5 < t_div < 2.0  # "after about a second"
    assert '"case": "geared_two_link"' in proc.stdout
    # the README's "print(...mu)  # 0.0109 s" is what the line prints, and that mu is 1 / the lowest free-joint
    # frequency of the default arm, checked with the independent finite-element model at the configuration it
    # reports: the 2-mode assumed-modes value lies above the FE one (Ritz) by less than 3 % (1.9 %: the geared
    # joints are nearly locked for the flexible motion, where the payload modes converge slowly)
    import flexarm
    from fe_reference import arm_fe_frequencies

    said = float(re.search(r"print\(flexarm\.perturbation_parameter\(arm\)\.mu\)\s+# ([0-9.]+) s", text).group(1))
    printed = [float(line) for line in proc.stdout.splitlines() if re.fullmatch(r"[0-9.]+(e-?\d+)?", line.strip())]
    assert len(printed) == 1 and round(printed[0], 4) == said, (printed, said)
    arm = flexarm.cases.get_case(flexarm.cases.DEFAULT_CASE)
    theta = flexarm.perturbation_parameter(arm, resolution=25).theta
    w_fe = arm_fe_frequencies(arm, theta, "free", n_modes=1)[0]
    assert w_fe <= 1.0 / printed[0] <= 1.03 * w_fe, (1.0 / printed[0], w_fe)
    assert "0.0167" in text  # liu2018's, the paper's stated value (tests/test_timescale.py)


@pytest.mark.slow
def test_quick_start_reproduce(tmp_path):
    """``flexarm reproduce`` as written: the default case study, its full set of runs, none diverged; the first
    screen shows the headline comparison and the stated-arm section shows liu2018's instability."""
    env = command_env(tmp_path)
    proc = run_command(FULL_REPRODUCE, tmp_path, env, timeout=1800)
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
