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


def test_simulate_json_and_output(tmp_path, capsys):
    out = tmp_path / "run.nc"
    code = main(["simulate", "--controller", "adrc-npd", "--speed", "2", "--duration", "0.2", "--output", str(out), "--json"])
    report = json.loads(capsys.readouterr().out)
    assert code == 0 and report["status"] == "ok" and len(report["metrics"]) == 2
    import flexarm
    res = flexarm.load_result(out)
    assert res.t[-1] == 0.2 and res.controller == "adrc-npd"
    # the metrics printed are those of the saved series
    np.testing.assert_allclose(res.metrics()[0]["rms_error"], report["metrics"][0]["rms_error"])


def test_simulate_divergence_exit_code_and_experiment_file(tmp_path, capsys):
    exp = tmp_path / "exp.toml"
    exp.write_text('controller = "pd"\nspeed = 2.0\nduration = 0.5\n')
    assert main(["simulate", str(exp), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert report["status"] == "diverged" and "t = " in report["error"]
    bad = tmp_path / "bad.toml"
    bad.write_text('controler = "pd"\n')
    assert main(["simulate", str(bad)]) == 2
    assert "controler" in capsys.readouterr().err
