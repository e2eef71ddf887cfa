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
    from flexarm.model.io import save_arm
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
    exp.write_text('case = "liu2018"\ncontroller = "pd"\nspeed = 2.0\nduration = 0.5\n')
    assert main(["simulate", str(exp), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert report["status"] == "diverged" and "t = " in report["error"]
    bad = tmp_path / "bad.toml"
    bad.write_text('controler = "pd"\n')
    assert main(["simulate", str(bad)]) == 2
    assert "controler" in capsys.readouterr().err


def test_simulate_sensors_and_actuators_from_options_and_file(tmp_path, capsys):
    import flexarm

    out = tmp_path / "run.nc"
    code = main(["simulate", "--controller", "adrc-pd", "--duration", "0.3", "--encoder-counts", "1024", "--delay", "2",
                 "--torque-limit", "7,4", "--torque-rate-limit", "1e4", "--output", str(out), "--json"])
    capsys.readouterr()
    assert code == 0
    res = flexarm.load_result(out)
    q = 2 * np.pi / 1024
    assert np.abs(res.theta_measured / q - np.round(res.theta_measured / q)).max() < 1e-9
    assert np.all(np.abs(res.tau_applied) <= np.array([7.0, 4.0]) + 1e-12)
    assert res.attrs["sensors_delay"] == 2 and res.attrs["sensors_encoder_counts"] == 1024
    # the same from an experiment file's [sensors] / [actuators] tables
    exp = tmp_path / "exp.toml"
    exp.write_text('controller = "adrc-pd"\nduration = 0.3\n[sensors]\nencoder_counts = 1024\ndelay = 2\n'
                   '[actuators]\ntorque_limit = [7.0, 4.0]\ntorque_rate_limit = 1e4\noutput = "x"\n'.replace('output = "x"\n', ''))
    out2 = tmp_path / "run2.nc"
    assert main(["simulate", str(exp), "--output", str(out2)]) == 0
    np.testing.assert_array_equal(flexarm.load_result(out2).theta, res.theta)
    # bad values name the field
    capsys.readouterr()
    exp.write_text('[sensors]\ndelay = -3\n')
    assert main(["simulate", str(exp)]) == 2
    assert "delay" in capsys.readouterr().err
    exp.write_text('[actuators]\ntorque_limt = 3\n')
    assert main(["simulate", str(exp)]) == 2
    assert "torque_limt" in capsys.readouterr().err
    assert main(["simulate", "--torque-limit", "lots"]) == 2
    assert "--torque-limit" in capsys.readouterr().err


def test_simulate_as_the_issue_tried_it_tracks_on_the_default_arm(capsys):
    """``flexarm simulate --controller adrc-npd --speed 2`` (no case): the default arm, a finished run."""
    assert main(["simulate", "--controller", "adrc-npd", "--speed", "2", "--duration", "3", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["status"] == "ok" and report["error"] is None
    assert all(m["overshoot"] is not None for m in report["metrics"])
