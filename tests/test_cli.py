"""Command line: flexarm analyze."""

import json
import subprocess
import sys

import numpy as np

from flexarm.cli import main


def test_analyze_json(capsys):
    assert main(["analyze", "liu2018", "--json", "--resolution", "37"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert round(report["perturbation_parameter"]["mu_s"], 4) == 0.0167
    assert round(report["perturbation_parameter"]["omega_min_rad_s"], 2) == 59.81
    assert report["fast_subsystem"]["controllable"] is True
    free = report["natural_frequencies"]["at_mu_configuration"]["free_rad_s"]
    assert np.isclose(free[0], report["perturbation_parameter"]["omega_min_rad_s"])
    assert len(report["mode_frequencies"]) == 2


def test_analyze_text_and_toml(tmp_path, capsys):
    from flexarm.io import save_arm
    import flexarm
    path = tmp_path / "a.toml"
    save_arm(flexarm.cases.deluca_siciliano1991(), path)
    assert main(["analyze", str(path), "--modes", "3", "--resolution", "9"]) == 0
    out = capsys.readouterr().out
    assert "mu =" in out and "link 2" in out and "controllable" in out


def test_analyze_bad_input(capsys):
    assert main(["analyze", "nosuchcase"]) == 2
    assert "CASE" in capsys.readouterr().err
    assert main(["analyze", "--modes", "0"]) == 2
    assert "modes" in capsys.readouterr().err


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "flexarm.cli", "analyze", "--resolution", "9"], capture_output=True, text=True)
    assert out.returncode == 0 and "Perturbation parameter" in out.stdout
