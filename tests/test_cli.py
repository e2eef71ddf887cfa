"""Command line: flexarm analyze."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest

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
    assert "mu =" in out and "controllable" in out
    # the arm's clamped-mass modes through TOML and the command line: De Luca & Siciliano's published 0.48, 1.80 Hz
    # (link 1) and 2.18, 15.91 Hz (link 2), to their digits ("carried" convention kept by the file)
    hz = {int(k): [float(v) for v in vals.split(", ")] for k, vals in
          re.findall(r"link (\d): [0-9., ]+ rad/s\s+\(([0-9., ]+) Hz\)", out)}
    assert [round(v, 2) for v in hz[1][:2]] == [0.48, 1.80] and [round(v, 2) for v in hz[2][:2]] == [2.18, 15.91]


def test_analyze_bad_input(capsys):
    assert main(["analyze", "nosuchcase"]) == 2
    assert "CASE" in capsys.readouterr().err
    assert main(["analyze", "--modes", "0"]) == 2
    assert "modes" in capsys.readouterr().err


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "flexarm.cli", "analyze", "--resolution", "9"], capture_output=True, text=True)
    assert out.returncode == 0 and "Perturbation parameter" in out.stdout
    # the default arm's mu: 1 / its lowest free-joint frequency at the configuration printed, which the independent
    # finite-element model (tests/fe_reference.py) gives from below (the assumed modes are a Ritz basis: above it,
    # by 1.9 % for the 2-mode payload basis of the geared arm)
    import flexarm
    from fe_reference import arm_fe_frequencies

    mu, w, t1, t2 = (float(v) for v in re.search(
        r"mu = ([0-9.]+) s, smallest free natural frequency ([0-9.]+) rad/s at theta = \[([-0-9.]+), ([-0-9.]+)\]",
        out.stdout).groups())
    assert w == pytest.approx(1.0 / mu, rel=1e-3)  # (printed to 4 digits)
    w_fe = arm_fe_frequencies(flexarm.cases.geared_two_link(), [t1, t2], "free", n_modes=1)[0]
    assert w_fe <= w <= 1.03 * w_fe, (w, w_fe)


def test_simulate_json_and_output(tmp_path, capsys):
    out = tmp_path / "run.nc"
    code = main(["simulate", "--controller", "adrc-npd", "--speed", "2", "--duration", "0.2", "--output", str(out), "--json"])
    report = json.loads(capsys.readouterr().out)
    assert code == 0 and report["status"] == "ok" and len(report["metrics"]) == 2
    import flexarm
    res = flexarm.load_result(out)
    assert res.t[-1] == 0.2 and res.controller == "adrc-npd"
    assert res.t.size == round(0.2 / 5e-4) + 1  # every 0.5 ms step saved, both ends included
    # the RMS error printed is Eq. (16) of the saved series, computed here from the samples
    for j in range(2):
        rms = np.sqrt(np.mean((res.theta_d[:, j] - res.theta[:, j]) ** 2))
        np.testing.assert_allclose(report["metrics"][j]["rms_error"], rms, rtol=1e-12)


def test_simulate_divergence_exit_code_and_experiment_file(tmp_path, capsys):
    exp = tmp_path / "exp.toml"
    exp.write_text('case = "liu2018"\ncontroller = "pd"\nspeed = 2.0\nduration = 0.5\n')
    assert main(["simulate", str(exp), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert report["status"] == "diverged" and "t = " in report["error"]
    # the sampled PD's unstable pole sits at the Nyquist frequency (docs/control.md): the state grows by a fixed
    # factor every 0.5 ms sample, a divergence within a few hundred samples, not a slow drift
    t_div = float(re.search(r"t = ([0-9.e-]+)", report["error"]).group(1))
    assert 0.0 < t_div < 0.05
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
    # a stable loop whose ESO removes the steady-state error: both joints inside the 2 % band of their step before
    # the end of the 3 s run (the reference arrives at 0.52 s), with an overshoot (%) and a finite settling time
    assert all(m["overshoot"] is not None for m in report["metrics"])
    assert all(m["settling_time"] is not None and 0.5 < m["settling_time"] < 3.0 for m in report["metrics"])


def test_the_parser_of_one_command_is_the_full_parser_s():
    # main() builds only the command it runs (flexarm.cli.build_parser(command)): that command's options, help and
    # defaults, and the top level (the list of commands), must be those of the parser with every command
    import argparse

    from flexarm import cli

    def commands(parser):
        return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices

    full = cli.build_parser()
    assert sorted(commands(full)) == sorted(cli.COMMANDS)
    for name in cli.COMMANDS:
        one = cli.build_parser(name)
        assert one.format_help() == full.format_help()
        assert list(commands(one)) == list(commands(full))
        assert commands(one)[name].format_help() == commands(full)[name].format_help()
        assert commands(one)[name]._defaults == commands(full)[name]._defaults
        assert [a.dest for a in commands(one)[name]._actions] == [a.dest for a in commands(full)[name]._actions]
        others = [c for c in cli.COMMANDS if c != name]
        assert all(len(commands(one)[c]._actions) == 0 for c in others)  # built without their options
    assert cli._command_of(["simulate", "--speed", "2"]) == "simulate"
    assert cli._command_of(["--help"]) is None and cli._command_of(["nonsense", "x"]) is None


def test_main_builds_a_command_s_parser_once_and_again_for_a_new_controller(capsys, monkeypatch):
    # main() keeps the parser of a command (3,500 command lines of tests/test_fuzz_cli.py built one each, most of
    # that file's time); a controller registered later is listed by the next --help and accepted by the next run
    import flexarm
    from flexarm import cli

    built = []
    cli._parser_for.cache_clear()
    real = cli.build_parser
    monkeypatch.setattr(cli, "build_parser", lambda command=None: built.append(command) or real(command))
    for _ in range(3):
        assert main(["simulate", "--set", "kp=abc"]) == 2
    assert main(["analyze", "nosuchcase"]) == 2
    assert built == ["simulate", "analyze"]
    capsys.readouterr()
    flexarm.controllers.register("test-cli-late", lambda a, **p: flexarm.controllers.from_paper("pd", a, **p),
                                 parameters=flexarm.controllers.controller_parameters("pd"))
    try:
        with pytest.raises(SystemExit):
            cli._parser("simulate").parse_args(["simulate", "--help"])
        assert "test-cli-late" in capsys.readouterr().out and built[-1] == "simulate"
        assert main(["simulate", "--controller", "test-cli-late", "--duration", "0.01", "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["controller"] == "test-cli-late"
    finally:
        flexarm.controllers._REGISTRY.pop("test-cli-late")
