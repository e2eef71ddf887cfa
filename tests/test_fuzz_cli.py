"""Fuzzing the command line with invalid inputs: exit status 2, one line on stderr naming the field, no traceback.

Over 100 invalid command lines for every command (``analyze``, ``simulate``,
``sweep``, ``results``, ``reproduce``): malformed option values, out-of-range
values, unknown keys and wrong structures in TOML files (``link = [1, 2]``, ``arm =
5``), binary and garbage files, garbage JSON, ``--set`` parse errors, output paths
that cannot be written (a missing folder, an existing file, a directory, a path
under ``/proc``).  They run in-process through ``flexarm.cli.main`` (cheap); a few
run as real processes, where a traceback, Ctrl-C at start-up (exit 130) and the
exit status of the installed module entry points are visible.

The controller paths have their own generator (:func:`_controller_cases`): ``--controller``
and ``--set`` of ``simulate``, ``analyze --controller``, ``reproduce --controllers / --set``,
``sweep --controller / --grid`` on controller parameters, experiment files and sweep specs
with bad controller sections, and options given before the command (``flexarm --nonsense``).
It discovers the registered controllers and their declared parameters, so that a controller
registered later is fuzzed once it is merged; the expensive steps (the compiled loop, the
analysis, the reproduction's design and workers, the sweep's store) are trapped
(``tests/_fuzzing.py``): reaching one is a failure ("not refused before the work started").
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flexarm.cli import EXIT_CODES, main

UNWRITABLE = "/proc/flexarm-fuzz/out"  # not creatable, even for root


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli-fuzz")
    f = {}

    def w(name, text, binary=False):
        p = d / name
        (p.write_bytes if binary else p.write_text)(text)
        f[name] = str(p)

    w("link_list.toml", "link = [1, 2]\n")
    w("arm_int.toml", "arm = 5\n[[link]]\nlength = 1.0\ndensity = 1.0\nrigidity = 1.0\n")
    w("binary.toml", bytes(range(256)) * 4, binary=True)
    w("garbage.toml", "[[link\nlength = = 3\n")
    w("bad_link.toml", "[[link]]\nlength = -1.0\ndensity = 1.0\nrigidity = 1.0\n")
    w("str_link.toml", '[[link]]\nlength = "1.0"\ndensity = 1.0\nrigidity = 1.0\n')
    w("unknown_link.toml", "[[link]]\nlength = 1.0\ndensity = 1.0\nrigidity = 1.0\nmass = 3.0\n")
    w("absurd.toml", "[[link]]\nlength = 1e-60\ndensity = 1.0\nrigidity = 1.0\n")
    w("gravity.toml", "[arm]\ngravity = 9.81\n[[link]]\nlength = 1.0\ndensity = 1.0\nrigidity = 1.0\n")
    w("no_link.toml", "[arm]\nmodes = 2\n")
    w("exp_unknown.toml", 'controler = "pd"\n')
    w("exp_arm_int.toml", "arm = 5\n")
    w("exp_speed_str.toml", 'speed = "fast"\n')
    w("exp_sensors_int.toml", "sensors = 5\n")
    w("exp_params_int.toml", "controller_parameters = 3\n")
    w("exp_duration_str.toml", 'duration = "6"\n')
    w("exp_final_scalar.toml", "final = 1.0\n")
    w("exp_control_every.toml", "control_every = 1.5\n")
    w("exp_output_int.toml", "output = 5\n")
    w("exp_delay.toml", "[sensors]\ndelay = -3\n")
    w("exp_act_unknown.toml", "[actuators]\ntorque_limt = 3\n")
    w("exp_controller.toml", 'controller = "lqr"\n')
    w("exp_payload.toml", "payload = -5.0\n")
    w("spec_arm_int.toml", "arm = 5\n")
    w("spec_grid_list.toml", "grid = [1, 2]\n")
    w("spec_unknown.toml", "[grd]\nspeed = 1\n")
    w("spec_speed.toml", "[grid]\nspeed = [2.0, -1.0]\n")
    w("spec_mc.toml", '[montecarlo]\ndraws = 3\npayload = { dist = "gamma" }\n')
    w("a_file.txt", "not a directory\n")
    # experiment files and sweep specs with bad controller sections
    for name, text in {
        "exp_ctrl_int.toml": "controller = 5\n",
        "exp_ctrl_params_list.toml": "controller_parameters = [1, 2]\n",
        "exp_kp_str.toml": '[controller_parameters]\nkp = "x"\n',
        "exp_fast_str.toml": '[controller_parameters]\nfast = "no"\n',
        "exp_blc_int.toml": "[controller_parameters]\nboundary_layer_correction = 0\n",
        "exp_omega_neg.toml": "[controller_parameters]\neso_omega0 = -1.0\n",
        "exp_omega_huge.toml": "[controller_parameters]\neso_omega0 = 1e60\n",
        "exp_lqr_q_len.toml": "[controller_parameters]\nlqr_Q = [1.0, 2.0]\n",
        "exp_lqr_theta_nan.toml": "[controller_parameters]\nlqr_theta = [nan, 0.0]\n",
        "exp_unknown_param.toml": "[controller_parameters]\nkq = 1.0\n",
        "exp_nested_param.toml": "[controller_parameters.kp]\nvalue = 1.0\n",
        "exp_ext_states.toml": "[controller_parameters]\neso_extended_states = 11\n",
        "spec_ctrl_int.toml": "controller = 5\n",
        "spec_ctrl_name.toml": '[controller]\nname = "lqr"\n',
        "spec_ctrl_names_dup.toml": '[controller]\nname = ["pd", 5]\n',
        "spec_ctrl_kp.toml": '[controller]\nkp = "x"\n',
        "spec_ctrl_fast.toml": '[controller]\nfast = "no"\n',
        "spec_ctrl_omega.toml": "[controller]\neso_omega0 = [20.0, -1.0]\n",
        "spec_ctrl_omega_huge.toml": "[controller]\neso_omega0 = 1e60\n",
        "spec_ctrl_sub_bogus.toml": "[controller.pd]\nbogus = 1\n",
        "spec_ctrl_sub_unknown.toml": "[controller.lqr]\nkp = 1.0\n",
        "spec_ctrl_sub_int.toml": "[controller]\npd = 5\n",
        "spec_ctrl_ext.toml": '[controller]\nname = "adrc-npd"\n[controller.adrc-npd]\neso_extended_states = 0\n',
        "spec_ctrl_lqr_r.toml": "[controller]\nlqr_R = [1.0, 1.0, 1.0]\n",
        "spec_ctrl_mu_res.toml": "[controller]\nmu_resolution = 1000000\n",
        # mu = 1e-7: the Riccati equation has no accurate solution on liu2018 (on the default geared_two_link it has)
        "spec_ctrl_mu.toml": "[arm]\ncase = \"liu2018\"\n[controller]\nmu = 1e-7\nlqr_theta = [0.0, 1.57]\n",
        "spec_grid_kp.toml": '[grid]\nkp = [1.0, "x"]\n',
        "spec_grid_fast.toml": '[grid]\nfast = ["yes"]\n',
    }.items():
        w(name, text)
    store = d / "fake_store"
    store.mkdir()
    (store / "spec.json").write_text("garbage{")
    f["fake_store"] = str(store)
    nostore = d / "not_a_store"
    nostore.mkdir()
    f["not_a_store"] = str(nostore)
    f["dir"] = str(d)
    f["missing"] = str(d / "missing.toml")
    # an empty but valid store, to read
    from flexarm.experiments.sweep import build_spec
    from flexarm.experiments.sweep.store import ResultStore

    ResultStore(d / "empty_store", build_spec(duration=0.01)).close()
    f["empty_store"] = str(d / "empty_store")
    return f


def _cases(f):
    """(argv, token the one-line error must contain)."""
    c = []
    add = lambda argv, token: c.append((argv, token))  # noqa: E731
    # --- analyze
    for argv, tok in [(["analyze", "nosuchcase"], "CASE"), (["analyze", "--modes", "0"], "modes"),
                      (["analyze", "--modes", "51"], "modes"), (["analyze", "--modes", "two"], "--modes"),
                      (["analyze", "--resolution", "1"], "resolution"), (["analyze", "--resolution", "1.5"], "--resolution"),
                      (["analyze", "--controller", "lqr"], "--controller"), (["analyze", "--bogus"], "--bogus"),
                      (["analyze", f["missing"]], "missing.toml"), (["analyze", f["link_list.toml"]], "link"),
                      (["analyze", f["arm_int.toml"]], "arm"), (["analyze", f["binary.toml"]], "binary.toml"),
                      (["analyze", f["garbage.toml"]], "garbage.toml"), (["analyze", f["bad_link.toml"]], "length"),
                      (["analyze", f["str_link.toml"]], "length"), (["analyze", f["unknown_link.toml"]], "mass"),
                      (["analyze", f["absurd.toml"]], "length"), (["analyze", f["gravity.toml"]], "gravity"),
                      (["analyze", f["no_link.toml"]], "link"), (["analyze", f["dir"]], "CASE"),
                      (["analyze", "a", "b"], "unrecognized")]:
        add(argv, tok)
    # --- simulate: option values
    sim = ["simulate"]
    for opt, val, tok in [("--speed", "abc", "--speed"), ("--speed", "-2", "speed"), ("--speed", "0", "speed"),
                          ("--speed", "1e60", "speed"), ("--payload", "x", "--payload"), ("--payload", "-1", "payload"),
                          ("--payload", "1e60", "payload"), ("--plant-modes", "0", "modes"),
                          ("--plant-modes", "2.5", "--plant-modes"), ("--duration", "-1", "duration"),
                          ("--duration", "0", "duration"), ("--duration", "nan", "duration"),
                          ("--duration", "1e8", "duration"), ("--duration", "0.30001", "duration"),
                          ("--dt", "0.05", "dt"), ("--dt", "0", "dt"), ("--dt", "inf", "dt"),
                          ("--control-every", "0", "control_every"), ("--control-every", "100000", "control_every"),
                          ("--control-every", "x", "--control-every"), ("--save-every", "0", "save_every"),
                          ("--save-every", "10000000", "save_every"),
                          ("--encoder-counts", "2", "encoder_counts"), ("--encoder-counts", "1e3", "--encoder-counts"),
                          ("--angle-noise", "-1", "angle_noise"), ("--angle-noise", "10", "angle_noise"),
                          ("--deflection-noise", "-0.001", "deflection_noise"),
                          ("--deflection-noise", "-1e-3", "--deflection-noise"), ("--delay", "-1", "delay"),
                          ("--delay", "100000", "delay"), ("--seed", "-1", "seed"),
                          ("--torque-limit", "lots", "--torque-limit"), ("--torque-limit", "-5", "torque_limit"),
                          ("--torque-limit", "1,2,3", "torque_limit"), ("--torque-limit", "0", "torque_limit"),
                          ("--torque-rate-limit", "0", "torque_rate_limit"), ("--torque-rate-limit", "1,,2", "--torque-rate-limit"),
                          ("--controller", "lqr", "--controller"), ("--case", "nosuch", "CASE"),
                          ("--arm", f["missing"], "missing.toml"), ("--arm", f["link_list.toml"], "link"),
                          ("--output", "run.txt", "--output"), ("--output", "/nonexistent/run.nc", "--output"),
                          ("--output", f["dir"], "--output"), ("--output", UNWRITABLE + ".nc", "--output")]:
        # a short run in case the value were accepted (the run-length options keep the default 6 s)
        short = [] if opt in ("--duration", "--delay", "--control-every", "--save-every") else ["--duration", "0.01"]
        add(sim + [opt, val] + short, tok)
    for item, tok in [("kp=abc", "kp"), ("=3", "NAME=VALUE"), ("noequals", "NAME=VALUE"), ("kp=[4, 4", "kp"),
                      ("eso_omega0={", "eso_omega0"), ("bogus_param=1", "bogus_param"), ("rate_source=td", "rate_source")]:
        add(sim + ["--set", item, "--duration", "0.01"], tok)
    for name, tok in [("exp_unknown.toml", "controler"), ("exp_arm_int.toml", "arm"), ("exp_speed_str.toml", "speed"),
                      ("exp_sensors_int.toml", "sensors"), ("exp_params_int.toml", "controller_parameters"),
                      ("exp_duration_str.toml", "duration"), ("exp_final_scalar.toml", "final"),
                      ("exp_control_every.toml", "control_every"), ("exp_output_int.toml", "output"),
                      ("exp_delay.toml", "delay"), ("exp_act_unknown.toml", "torque_limt"),
                      ("exp_controller.toml", "controller"), ("exp_payload.toml", "payload"),
                      ("binary.toml", "binary.toml"), ("garbage.toml", "garbage.toml"), ("missing", "missing.toml")]:
        add(sim + [f[name]], tok)
    add(sim + [f["dir"]], "experiment file")
    # --- sweep
    sw = ["sweep", "--dry-run", "--out", f["dir"] + "/never"]
    for opts, tok in [(["--speed", "1:50"], "grid.speed"), (["--speed", "fast"], "grid.speed"),
                      (["--speed", "0,-1"], "grid.speed"), (["--speed", "1:1:3"], "grid.speed"),
                      (["--payload", "-1"], "grid.payload"), (["--controller", "lqr"], "grid.controller"),
                      (["--grid", "noequals"], "--grid"), (["--grid", "nonsense=1"], "grid.nonsense"),
                      (["--grid", "eso_omega0=0,10"], "eso_omega0"), (["--mc", "payload"], "--mc"),
                      (["--mc", "payload=gamma:1,2"], "--mc"), (["--mc", "payload=uniform:a,b"], "--mc"),
                      (["--mc", "payload=uniform:2,1", "--draws", "3"], "payload"), (["--draws", "0"], "draws"),
                      (["--draws", "5"], "draws"), (["--draws", "x"], "--draws"), (["--duration", "-1"], "duration"),
                      (["--duration", "x"], "--duration"), (["--dt", "1"], "dt"), (["--decimation", "0"], "decimation"),
                      (["--seed", "-1", "--mc", "payload=uniform:0,1", "--draws", "2"], "seed"),
                      (["--case", "nope"], "arm.case"), (["--case", f["missing"]], "arm.file"),
                      (["--plant-modes", "0"], "grid.modes"), (["--encoder-counts", "2"], "encoder_counts"),
                      (["--delay", "-1"], "grid.delay"), (["--torque-limit", "0"], "torque_limit"),
                      (["--angle-noise", "-1"], "angle_noise"), (["--engine", "gpu"], "--engine"),
                      (["--duration", "1:1000:1000000"], "--duration"),
                      (["--grid", "duration=1:1000:1000000"], "grid.duration"),
                      ([f["missing"]], "SPEC"), ([f["binary.toml"]], "binary.toml"), ([f["garbage.toml"]], "garbage.toml"),
                      ([f["spec_arm_int.toml"]], "arm"), ([f["spec_grid_list.toml"]], "grid"),
                      ([f["spec_unknown.toml"]], "grd"), ([f["spec_speed.toml"]], "grid.speed"),
                      ([f["spec_mc.toml"]], "montecarlo.payload.dist")]:
        add(sw + opts, tok)
    run = ["sweep", "--duration", "0.01", "--no-progress"]
    for opts, tok in [(["--out", f["a_file.txt"]], "--out"), (["--out", UNWRITABLE], "--out"),
                      (["--out", f["dir"] + "/s1", "--workers", "0"], "workers"),
                      (["--out", f["dir"] + "/s2", "--chunk-size", "0"], "chunk_size"),
                      (["--out", f["dir"] + "/s3", "--workers", "two"], "--workers")]:
        add(run + opts, tok)
    add(["sweep", "--speed", "2"], "--out")
    # --- results
    for argv, tok in [(["results", f["dir"] + "/nothing"], "DIR"), (["results", f["not_a_store"]], "DIR"),
                      (["results", f["fake_store"]], "spec.json"), (["results", f["a_file.txt"]], "DIR"),
                      (["results", f["empty_store"], "--csv", "/nonexistent/x.csv"], "--csv"),
                      (["results", f["empty_store"], "--csv", f["dir"]], "--csv"),
                      (["results", f["empty_store"], "--csv", UNWRITABLE + ".csv"], "--csv"),
                      (["results", f["empty_store"], "--by", "nonsense"], "--by"), (["results"], "DIR")]:
        add(argv, tok)
    # --- reproduce
    for argv, tok in [(["reproduce", "--workers", "0"], "--workers"), (["reproduce", "--workers", "x"], "--workers"),
                      (["reproduce", "--draws", "3"], "--extended"), (["reproduce", "--extended-case", "x"], "--extended"),
                      (["reproduce", "--extended", "--draws", "0"], "--draws"),
                      (["reproduce", "--out", f["a_file.txt"]], "--out"), (["reproduce", "--out", UNWRITABLE], "--out"),
                      (["reproduce", "--case", "nope"], "--case"), (["reproduce", "--case", f["missing"]], "--case"),
                      (["reproduce", "--extended", "--extended-case", "nope"], "--extended-case"),
                      (["reproduce", "--set", "noequals"], "--set"), (["reproduce", "--bogus"], "--bogus")]:
        add(argv, tok)
    add(["nonsense"], "nonsense")
    return c


#: bad JSON values for any controller parameter (``--set NAME=VALUE``): a string where nothing takes "no", a
#: table, NaN and -inf (JSON extensions Python reads), a nested list
BAD_SET_VALUES = ['"no"', '{"__bogus__": 1}', "NaN", "-Infinity", '[[["x"]]]']


def _controller_cases(f):
    """The --controller / --set / --controllers paths, experiment files and specs with bad controller sections.

    The registered controllers and their declared parameters are discovered
    (``controller_names()``, ``controller_parameters(name)``): a controller registered by a
    module imported with flexarm is fuzzed as soon as it is merged; of the ``PREFIX+NAME``
    wrapper names a sample (every prefix before the first controller, the first prefix before
    every controller: ``_fuzzing.fuzzed_controller_names``).
    """
    from flexarm.controllers import controller_parameters

    from _fuzzing import fuzzed_controller_names as controller_names  # a sample of the wrapper names (its docstring)

    c = []
    add = lambda argv, token: c.append((argv, token))  # noqa: E731
    # --- flexarm itself
    add(["--nonsense"], "--nonsense")
    add(["--nonsense", "simulate"], "--nonsense")
    add([], "command")
    add(["--controller", "pd"], "--controller")
    # --- simulate --controller / --set, for every registered controller and declared parameter
    sim = ["simulate", "--duration", "0.01"]
    for bad in ("lqr", "", "PD", "adrc_pd", "pd,adrc-pd"):
        add(sim + ["--controller", bad], "--controller")
    for name in controller_names():
        declared = controller_parameters(name)
        if declared is None:
            continue
        add(sim + ["--controller", name, "--set", "__bogus__=1"], "__bogus__")
        for i, param in enumerate(sorted(declared)):  # three of the bad values each, in turn
            for j in range(3):
                value = BAD_SET_VALUES[(i + j) % len(BAD_SET_VALUES)]
                add(sim + ["--controller", name, "--set", f"{param}={value}"], param)
    for item, tok in [("kp=-1", "kp"), ("kp=[1, 2, 3]", "kp"), ("fast=0", "fast"), ("eso_omega0=1e60", "eso_omega0"),
                      ("lqr_theta=[1e4, 0]", "lqr_theta"), ("mu=1e-9", "mu"), ("eso_extended_states=11",
                                                                              "eso_extended_states"),
                      ("lqr_schedule=100000", "lqr_schedule"), ("mu_resolution=1000000", "mu_resolution"),
                      ("rate_source=\"measured\"", "rate_source")]:
        add(sim + ["--controller", "adrc-npd", "--set", item], tok)
    # mu = 1e-7 is a valid design on the default arm geared_two_link; on liu2018 its Riccati equation has no
    # accurate stabilising solution (refused naming mu)
    add(sim + ["--case", "liu2018", "--controller", "adrc-npd", "--set", "mu=1e-7"], "mu")
    for name, tok in [("exp_ctrl_int.toml", "controller"), ("exp_ctrl_params_list.toml", "controller_parameters"),
                      ("exp_kp_str.toml", "kp"), ("exp_fast_str.toml", "fast"),
                      ("exp_blc_int.toml", "boundary_layer_correction"), ("exp_omega_neg.toml", "eso_omega0"),
                      ("exp_omega_huge.toml", "eso_omega0"), ("exp_lqr_q_len.toml", "lqr_Q"),
                      ("exp_lqr_theta_nan.toml", "lqr_theta"), ("exp_unknown_param.toml", "kq"),
                      ("exp_nested_param.toml", "kp"), ("exp_ext_states.toml", "eso_extended_states")]:
        add(sim + [f[name]], tok)
    # --- analyze --controller
    for bad in ("lqr", "", "Adrc-Pd"):
        add(["analyze", "--controller", bad], "--controller")
    for name in controller_names():
        add(["analyze", "--controller", name, "--resolution", "1"], "resolution")
        add(["analyze", "--controller", name, "--resolution", "1000000"], "resolution")
    # --- reproduce --controllers / --set
    rep = ["reproduce", "--quick", "--workers", "1", "--no-progress", "--out", f["dir"] + "/never-report"]
    for bad, tok in [("lqr", "--controllers"), ("", "--controllers"), (",", "--controllers"), ("pd,pd", "controllers"),
                     ("pd,lqr", "lqr"), ("PD", "--controllers")]:
        add(rep + ["--controllers", bad], tok)
    for name in controller_names():
        declared = controller_parameters(name)
        if declared is None:
            continue
        add(rep + ["--controllers", name, "--set", f"{name}.__bogus__=1"], "__bogus__")
        for param in sorted(declared):
            add(rep + ["--controllers", name, "--set", f"{name}.{param}={BAD_SET_VALUES[0]}"], param)
            add(rep + ["--controllers", name, "--set", f"{param}={BAD_SET_VALUES[2]}"], param)
    for item, tok in [("adrc-npd=5", "adrc-npd"), ("kp=abc", "kp"), ("fast=no", "fast"), ("lqr.kp=1", "lqr.kp")]:
        add(rep + ["--set", item], tok)
    # --- sweep --controller / --grid on controller parameters / specs with bad controller sections
    sw = ["sweep", "--dry-run", "--duration", "0.01", "--out", f["dir"] + "/never"]
    for bad, tok in [("lqr", "grid.controller"), ("pd,,adrc-pd", "grid.controller"), ("", "grid.controller"),
                     ("pd,PD", "grid.controller")]:
        add(sw + ["--controller", bad], tok)
    for name in controller_names():
        declared = controller_parameters(name)
        if declared is None:
            continue
        add(sw + ["--controller", name, "--grid", "__bogus__=1"], "__bogus__")
        for param in sorted(declared):
            add(sw + ["--controller", name, "--grid", f"{param}=no"], param)
    for item, tok in [("eso_omega0=1e60", "eso_omega0"), ("kp=0:1:3", "kp"), ("eso_extended_states=0,1", "eso_extended_states"),
                      ("lqr_schedule=1", "lqr_schedule"), ("mu=1e-9", "mu"), ("alpha_p=0.5,1.5", "alpha_p")]:
        add(sw + ["--controller", "adrc-npd", "--grid", item], tok)
    for name, tok in [("spec_ctrl_int.toml", "controller"), ("spec_ctrl_name.toml", "controller.name"),
                      ("spec_ctrl_names_dup.toml", "controller.name"), ("spec_ctrl_kp.toml", "controller.kp"),
                      ("spec_ctrl_fast.toml", "controller.fast"), ("spec_ctrl_omega.toml", "controller.eso_omega0"),
                      ("spec_ctrl_omega_huge.toml", "controller.eso_omega0"), ("spec_ctrl_sub_bogus.toml", "bogus"),
                      ("spec_ctrl_sub_unknown.toml", "lqr"), ("spec_ctrl_sub_int.toml", "controller.pd"),
                      ("spec_ctrl_ext.toml", "eso_extended_states"), ("spec_ctrl_lqr_r.toml", "lqr_R"),
                      ("spec_ctrl_mu_res.toml", "mu_resolution"), ("spec_ctrl_mu.toml", "mu"),
                      ("spec_grid_kp.toml", "grid.kp"), ("spec_grid_fast.toml", "grid.fast")]:
        add(sw + [f[name]], tok)
    return c


#: the expensive steps no refused command line may reach
_WORK = (("flexarm.simulation.loop", "run_compiled"), ("flexarm.simulation._reference", "run_reference"),
         ("flexarm.analysis.summary", "analyze_arm"), ("flexarm.analysis.summary", "analyze_controller"),
         ("flexarm.experiments.reproduce.pipeline", "design_quantities"),
         ("flexarm.experiments.reproduce.pipeline", "start_workers"),
         ("flexarm.experiments.reproduce.pipeline", "warm_up"),
         ("flexarm.experiments.sweep.runner", "ResultStore"), ("flexarm.experiments.sweep.runner", "_run_locked"))


def test_at_least_100_invalid_command_lines(files):
    assert len(_cases(files)) >= 100
    assert len(_controller_cases(files)) >= 300


def test_every_registered_controller_parameter_is_fuzzed_on_the_command_line(files):
    from flexarm.controllers import controller_parameters

    from _fuzzing import fuzzed_controller_names as controller_names  # every controller, every wrapper prefix

    argvs = [" ".join(argv) for argv, _ in _controller_cases(files)]
    for name in controller_names():
        for param in controller_parameters(name) or ():
            for where in ("simulate", "reproduce", "sweep"):
                assert any(a.startswith(where) and f" {name} " in a + " " and f"{param}=" in a for a in argvs), \
                    (where, name, param)


def test_controller_command_lines_exit_2_with_one_line_before_any_work(files, capsys):
    from _fuzzing import WorkStarted, guarded

    problems = []
    cases = _controller_cases(files)
    t_all = time.perf_counter()
    for argv, token in cases:
        try:
            with guarded(_WORK):
                code = main(argv)
        except WorkStarted as exc:
            capsys.readouterr()
            problems.append(f"{argv}: not refused before the work started ({exc} was reached)")
            continue
        except BaseException as exc:  # main must not raise (SystemExit included)
            problems.append(f"{argv}: raised {type(exc).__name__}: {exc}")
            continue
        out = capsys.readouterr()
        lines = [line for line in out.err.splitlines() if line.strip()]
        if code != EXIT_CODES["invalid input"]:
            problems.append(f"{argv}: exit status {code}, stderr {out.err[-300:]!r}")
        elif len(lines) != 1 or "Traceback" in out.err:
            problems.append(f"{argv}: stderr is not one line: {out.err[-400:]!r}")
        elif token.lower() not in lines[0].lower():
            problems.append(f"{argv}: the error does not name {token!r}: {lines[0]}")
    print(f"CLI controller fuzz: {len(cases)} invalid command lines tried, {len(cases) - len(problems)} clear, "
          f"{time.perf_counter() - t_all:.1f} s")
    assert not problems, f"{len(problems)} of {len(cases)}:\n" + "\n".join(problems[:80])


def test_every_invalid_command_line_exits_2_with_one_line_naming_the_field(files, capsys):
    problems = []
    cases = _cases(files)
    t_all = time.perf_counter()
    for argv, token in cases:
        try:
            code = main(argv)
        except BaseException as exc:  # main must not raise (SystemExit included)
            problems.append(f"{argv}: raised {type(exc).__name__}: {exc}")
            continue
        out = capsys.readouterr()
        lines = [line for line in out.err.splitlines() if line.strip()]
        if code != EXIT_CODES["invalid input"]:
            problems.append(f"{argv}: exit status {code}, stderr {out.err[-300:]!r}")
        elif len(lines) != 1 or "Traceback" in out.err:
            problems.append(f"{argv}: stderr is not one line: {out.err[-400:]!r}")
        elif token.lower() not in lines[0].lower():
            problems.append(f"{argv}: the error does not name {token!r}: {lines[0]}")
    print(f"CLI fuzz: {len(cases)} invalid command lines tried, {len(cases) - len(problems)} clear, "
          f"{time.perf_counter() - t_all:.1f} s")
    assert not problems, f"{len(problems)} of {len(cases)}:\n" + "\n".join(problems)


def _run(args, **kw):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).resolve().parents[1] / "src"), env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, env=env, timeout=300, **kw)


@pytest.mark.parametrize("args, token", [
    (["flexarm.cli", "simulate", "--set", "kp=abc"], "kp"),
    (["flexarm.experiments.sweep", "sweep", "--speed", "1:50", "--out", "x"], "grid.speed"),
    (["flexarm.report.reproduction", "--workers", "0"], "--workers"),
    (["flexarm.experiments.reproduce", "--workers", "0"], "--workers"),  # the former entry point, forwarded
])
def test_real_processes_exit_2_without_a_traceback(args, token):
    proc = _run(args)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and token in proc.stderr


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX signals")
@pytest.mark.parametrize("delay", [0.4, 1.0])
def test_ctrl_c_during_start_up_exits_130_without_a_traceback(delay):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).resolve().parents[1] / "src"), env.get("PYTHONPATH", "")])
    proc = subprocess.Popen([sys.executable, "-m", "flexarm.cli", "analyze", "--resolution", "9"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(delay)  # flexarm (numba, SciPy, the kernels) is still loading
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    if proc.returncode == 0:  # pragma: no cover - a very fast machine finished first
        pytest.skip("the command finished before the interrupt")
    assert proc.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1 and "interrupted" in err
