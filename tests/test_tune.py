"""flexarm tune: spec checks, a tiny tuning, the chosen design re-simulated, resume after SIGINT, reproducibility.

The tunings here are tiny (a few trials of 1 s runs on a coarse linear grid): they check the machinery, not the
quality of a design.  Resume and reproducibility are checked together: a tuning interrupted by SIGINT through the
command line (2 worker processes) and resumed gives the same trials -- parameters and objectives -- as an
uninterrupted tuning in this process (1 worker).
"""

import json
import math
import os
import signal
import subprocess
import sys
import time
from math import pi
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("optuna")

import flexarm  # noqa: E402
from flexarm.experiments.tune import TuneSpec, load_design, load_tune_spec, pareto_front, run_tuning  # noqa: E402
from flexarm.experiments.tune.evaluate import evaluate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TINY = {
    "arm": {"case": "geared_two_link"},
    "controller": {"name": "adrc-npd"},
    "parameters": {"poles": {"low": 2.0, "high": 4.0}, "eso_omega0": {"low": 12.0, "high": 30.0, "log": True}},
    "scenarios": {"grid": {"payload": [0.0, 24.75]}, "simulation": {"duration": 1.0}},
    "objectives": {"rms_error": "max", "overshoot": "mean"},
    "constraints": {"theta2_points": 1, "margin_every": 1, "min_vector_margin": 0.1, "frequency_points": 100,
                    "max_tip_deflection": 0.05, "max_peak_torque_ratio": 1.5},
    "search": {"trials": 6, "batch": 2, "seed": 11, "startup_trials": 2},
}


def _spec(**changes):
    data = json.loads(json.dumps(TINY))
    for section, table in changes.items():
        data.setdefault(section, {}).update(table)
    return TuneSpec.from_dict(data)


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune") / "a"
    return run_tuning(_spec(), out, workers=1, progress=False)


def _trials(df):
    cols = [c for c in df.columns if c.startswith("param.")] + ["trial", "state", "max_rms_error", "mean_overshoot"]
    return df[cols].sort_values("trial").reset_index(drop=True)


def test_outputs_and_a_chosen_design(tuned):
    out = tuned.out
    for f in ("trials.csv", "pareto.csv", "design.toml", "baseline.json", "tuning.json", "trials.journal"):
        assert (out / f).is_file(), f
    assert len(tuned.trials) == 6
    ch = tuned.chosen
    assert ch is not None
    front = tuned.pareto
    assert ch["trial"] in set(front["trial"])
    # the front is what pareto_front says of the feasible trials, and every front row is feasible
    assert front["feasible"].all()
    # a pruned trial was never simulated
    for t in tuned.summary["pareto"]:
        assert t["state"] == "complete"


def test_chosen_design_resimulated_confirms_reported_objectives(tuned):
    """Load design.toml, simulate every scenario independently of the tuner, recompute the objectives."""
    design = load_design(tuned.design_file)
    arm = flexarm.cases.get_case(design["arm"]["case"])
    ctrl = flexarm.controllers.build(design["name"], arm, **design["params"])
    spec = _spec()
    rms, over = [], []
    reported = {c["case_id"]: c for c in tuned.chosen["cases"]}
    for case in spec.scenarios.iter_cases():
        plant = arm.with_payload_increase(case.params["payload"]) if case.params["payload"] else arm
        res = flexarm.simulate(arm, ctrl, flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0)),
                               duration=1.0, plant=plant)
        m = res.metrics()
        rms.append(max(j["rms_error"] for j in m))
        over.append(max(j["overshoot"] for j in m))
        assert reported[case.case_id]["rms_error"] == pytest.approx(rms[-1], rel=1e-12)
    assert tuned.chosen["objectives"] == pytest.approx([max(rms), float(np.mean(over))], rel=1e-12)


def test_design_file_is_a_sweep_spec(tuned):
    from flexarm.experiments.sweep import load_spec

    s = load_spec(tuned.design_file)
    assert s.controller["overrides"] == {k: v for k, v in load_design(tuned.design_file)["params"].items()}


def _finished(out):
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    path = out / "trials.journal"
    if not path.exists():
        return 0
    try:
        study = optuna.load_study(study_name="flexarm-tune", storage=JournalStorage(JournalFileBackend(str(path))))
    except Exception:
        return 0
    return sum(t.state.is_finished() for t in study.get_trials(deepcopy=False))


def test_sigint_then_resume_gives_the_uninterrupted_trials(tuned, tmp_path):
    spec_file = tmp_path / "tiny.toml"
    from flexarm.experiments.tune.design import toml_value

    lines = []
    for section, table in TINY.items():
        subs = {k: v for k, v in table.items() if isinstance(v, dict)}
        plain = {k: v for k, v in table.items() if not isinstance(v, dict)}
        if plain or not subs:
            lines.append(f"[{section}]")
            lines += [f"{k} = {toml_value(v)}" for k, v in plain.items()]
        for k, v in subs.items():
            if section == "parameters":
                if f"[{section}]" not in lines:
                    lines.append(f"[{section}]")
                lines.append(f"{k} = {{ " + ", ".join(f"{a} = {toml_value(b)}" for a, b in v.items()) + " }")
            else:
                lines.append(f"[{section}.{k}]")
                lines += [f"{a} = {toml_value(b)}" for a, b in v.items()]
    spec_file.write_text("\n".join(lines) + "\n")
    assert load_tune_spec(spec_file).identity() == _spec().identity()
    out = tmp_path / "b"
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    cmd = [sys.executable, "-m", "flexarm.cli", "tune", str(spec_file), "--out", str(out), "--workers", "2",
           "--quiet", "--no-report"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 600
    while _finished(out) < 2 and proc.poll() is None and time.time() < deadline:
        time.sleep(0.2)
    assert proc.poll() is None, "the tuning ended before it could be interrupted: " + proc.stderr.read()[-2000:]
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err[-2000:]
    assert "resume" in err
    done = _finished(out)
    assert 2 <= done < 6
    # resume (here through the API, 2 workers) and compare with the uninterrupted single-worker run
    res = run_tuning(load_tune_spec(spec_file), out, workers=2, progress=False)
    assert res.summary["timings"]["trials_this_run"] == 6 - done
    a, b = _trials(tuned.trials), _trials(res.trials)
    assert a.drop(columns=["max_rms_error", "mean_overshoot"]).equals(b.drop(columns=["max_rms_error", "mean_overshoot"]))
    np.testing.assert_array_equal(a["max_rms_error"].to_numpy(), b["max_rms_error"].to_numpy())
    np.testing.assert_array_equal(a["mean_overshoot"].to_numpy(), b["mean_overshoot"].to_numpy())
    assert res.chosen["trial"] == tuned.chosen["trial"]


def test_a_store_of_another_problem_is_refused(tuned):
    with pytest.raises(ValueError, match="another problem"):
        run_tuning(_spec(search={"seed": 12}), tuned.out, workers=1, progress=False)


def test_linear_failure_prunes_before_simulation():
    spec = _spec()
    job = {"core": spec.scenarios.core(), "cases": [(c.case_id, c.params) for c in spec.scenarios.iter_cases()],
           "name": "adrc-npd", "params": {"poles": 2.5}, "constraints": dict(spec.constraints, min_vector_margin=0.99),
           "objectives": [["rms_error", "max"]], "baseline_peaks": None, "number": 0}
    out = evaluate(job)
    assert out["status"] == "pruned" and out["cases"] == [] and "vector margin" in out["violations"][0]
    assert out["constraints"][1] > 0  # the margin constraint is the one violated
    out = evaluate({**job, "constraints": dict(spec.constraints, min_vector_margin=0.0)})
    assert out["status"] == "ok" and len(out["cases"]) == 2 and all(math.isfinite(v) for v in out["objectives"])


def test_pareto_front():
    v = np.array([[1, 5], [2, 2], [3, 1], [3, 3], [2, 2], [5, 5]])
    assert set(pareto_front(v)) == {0, 1, 2, 4}


@pytest.mark.parametrize("section, table, field", [
    ("parameters", {"poles": {"low": 4.0, "high": 2.0}}, "parameters.poles.high"),
    ("parameters", {"nonsense": {"low": 1.0, "high": 2.0}}, "parameters.nonsense"),
    ("parameters", {"poles": {"low": 0.0, "high": 2.0, "log": True}}, "parameters.poles.low"),
    ("objectives", {"speed": "max"}, "objectives.speed"),
    ("objectives", {"overshoot": "median"}, "objectives.overshoot"),
    ("constraints", {"min_vector_margin": 1.5}, "constraints.min_vector_margin"),
    ("constraints", {"frobnicate": 1}, "constraints.frobnicate"),
    ("search", {"sampler": "grid"}, "search.sampler"),
    ("search", {"batch": 0}, "search.batch"),
    ("controller", {"name": "no-such"}, "controller.name"),
])
def test_bad_specs_name_the_field(section, table, field):
    data = json.loads(json.dumps(TINY))
    data[section] = table if section != "controller" else {**data[section], **table}
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        TuneSpec.from_dict(data)


def test_example_spec_of_this_tree_loads():
    spec = load_tune_spec(ROOT / "examples" / "specs" / "tune_default_arm_npd.toml")
    assert spec.controller["name"] == "adrc-npd" and spec.scenarios.n_cases == 4


def test_example_spec_for_adrc_bw(tmp_path):
    """The lead's example (bandwidth ADRC): loads, and a 2-trial tuning on 0.5 s runs finishes with a design."""
    if "adrc-bw" not in flexarm.controllers.controller_names():
        pytest.skip("'adrc-bw' is not registered in this flexarm (it comes with the controller-architecture issue)")
    from flexarm.model.io import read_toml

    data = read_toml(ROOT / "examples" / "specs" / "tune_default_arm.toml", "SPEC")
    load_tune_spec(ROOT / "examples" / "specs" / "tune_default_arm.toml")
    data["scenarios"]["simulation"] = {"duration": 0.5}
    data["constraints"].update(theta2_points=1, margin_every=1, frequency_points=100)
    data["search"].update(trials=2, batch=2, startup_trials=2)
    res = run_tuning(TuneSpec.from_dict(data), tmp_path / "bw", workers=1, progress=False)
    assert len(res.trials) == 2


def test_report_files(tuned):
    from PIL import Image

    from flexarm.report.tuning import write_tuning_report

    html_path = write_tuning_report(tuned)
    text = html_path.read_text()
    assert f"Trial {tuned.chosen['trial']}" in text and "Every scenario" in text and 'src="pareto.png"' in text
    with Image.open(tuned.out / "pareto.png") as im:
        assert im.format == "PNG" and im.size[0] > 600
    assert (tuned.out / "report.md").read_text().count("| baseline |") == 2  # one row per scenario


def test_simulate_command_accepts_the_design_file(tuned, capsys):
    from flexarm.cli import main

    assert main(["simulate", str(tuned.design_file), "--duration", "1.0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["controller"] == "adrc-npd"
    nominal = next(c for c in tuned.chosen["cases"] if c["payload"] == 0.0)
    assert max(m["rms_error"] for m in out["metrics"]) == pytest.approx(nominal["rms_error"], rel=1e-12)


def test_dask_engine_gives_the_same_trials(tuned, tmp_path):
    """The first two batches through a Dask cluster equal those of the local run (same draws, same numbers)."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        res = run_tuning(_spec(), tmp_path / "dask", scheduler=client, trials=4, progress=False)
    a = _trials(tuned.trials).iloc[:4].reset_index(drop=True)
    b = _trials(res.trials)
    cols = [c for c in a.columns if c.startswith("param.")] + ["state"]
    assert a[cols].equals(b[cols])
    np.testing.assert_array_equal(a["max_rms_error"].to_numpy(), b["max_rms_error"].to_numpy())


@pytest.mark.parametrize("argv, text", [
    (["tune", "nope.toml", "--out", "o"], "SPEC"),
    (["tune", "SPEC", "--out", "o", "--workers", "0"], "--workers"),
    (["tune", "SPEC", "--out", "o", "--trials", "0"], "trials"),
])
def test_cli_bad_input_is_one_line_exit_2(argv, text, tmp_path, capsys, monkeypatch):
    from flexarm.cli import main
    from flexarm.experiments.tune.design import toml_value

    monkeypatch.chdir(tmp_path)
    (tmp_path / "SPEC").write_text('[controller]\nname = "adrc-npd"\n[parameters]\npoles = { low = 2.0, high = 3.0 }\n'
                                   "[constraints]\ntheta2_points = " + toml_value(1) + "\n")
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err and text in err
