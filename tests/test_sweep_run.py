"""Running sweeps locally: determinism across engines and worker counts, failures, resume, store, CLI."""

import math
import re
from math import pi

import numpy as np
import pandas as pd
import pytest

import flexarm
from flexarm.experiments.sweep import build_spec, load_results, load_timeseries, run_sweep
from flexarm.experiments.sweep.__main__ import main as sweep_main

# Short cases.  The assertions do not depend on which closed loops of liu2018 converge (that is
# physics, still being tuned): they check consistency, and failures are forced where a test needs them.
SMALL = dict(case="liu2018", controller="pd,adrc-pd", speed="2,20", payload="0,24.75", duration=0.3)
VOLATILE = ["elapsed_s", "timeseries"]
ERROR = r"^[A-Za-z_.]+: "  # "ExceptionName: message"


def small_spec(**kw):
    return build_spec(**{**SMALL, **kw})


def table(path):
    df = load_results(path)
    return df.drop(columns=[c for c in VOLATILE if c in df.columns]).sort_values("case_id").reset_index(drop=True)


@pytest.fixture(scope="module")
def serial_store(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "store"
    summary = run_sweep(small_spec(), out, workers=1, progress=False)
    return out, summary


def test_serial_run_records_every_case(serial_store):
    out, s = serial_store
    assert (s.total, s.ran, s.skipped, s.remaining, s.lost) == (8, 8, 0, 0, 0)
    assert s.engine == "serial" and s.interrupted is None
    df = load_results(out)
    assert len(df) == 8 and df["case_id"].is_unique
    assert list(df.columns[:5]) == ["case_id", "controller", "payload", "speed", "status"]
    assert set(df.status) <= {"ok", "failed"} and (df.status == "ok").sum() == s.done
    failed = df[df.status == "failed"]
    assert failed["error"].str.match(ERROR).all() and failed["rms_error_1"].isna().all()
    ok = df[df.status == "ok"]
    assert ok["error"].isna().all() and np.isfinite(ok["rms_error_1"]).all() and np.isfinite(ok["peak_torque_2"]).all()
    for m in ("overshoot", "settling_time", "rms_error", "peak_deflection", "rms_deflection", "residual_vibration",
              "residual_peak", "peak_torque", "control_effort"):
        assert f"{m}_1" in df.columns and f"{m}_2" in df.columns
    # one consolidated part after a finished sweep
    assert len(list((out / "metrics.parquet").glob("*.parquet"))) == 1
    assert len(pd.read_parquet(out / "metrics.parquet")) == 8
    assert s.cases_per_s > 0 and f"8 in the spec: {s.done} done, {s.failed} failed, 0 skipped" in s.format()


@pytest.mark.parametrize("controller, payload, speed", [("adrc-pd", 24.75, 20.0), ("pd", 0.0, 2.0)])
def test_same_numbers_as_the_simulation_api(serial_store, controller, payload, speed):
    out, _ = serial_store
    row = load_results(out).set_index(["controller", "payload", "speed"]).loc[(controller, payload, speed)]
    arm = flexarm.cases.liu2018()
    ctrl = flexarm.controllers.from_paper(controller, arm)
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(speed, speed))
    try:
        res = flexarm.simulate(arm, ctrl, traj, duration=0.3, dt=5e-4,
                               plant=flexarm.cases.liu2018(payload_increase=payload))
    except Exception as exc:
        assert row["status"] == "failed" and row["error"] == f"{type(exc).__name__}: {exc}"
        return
    assert row["status"] == "ok"
    for j, m in enumerate(res.metrics(), start=1):
        for k, v in m.items():
            if k != "joint":
                assert row[f"{k}_{j}"] == v or (math.isnan(v) and math.isnan(row[f"{k}_{j}"]))


def test_divergence_is_a_failed_case(tmp_path):
    # a divergence bound of 1 mrad makes every maneuver "diverge" within a few steps
    spec = small_spec(grid={"divergence_limit": [1e-3]})
    s = run_sweep(spec, tmp_path / "d", workers=1, progress=False)
    df = load_results(tmp_path / "d")
    assert (s.done, s.failed) == (0, 8) and (df.status == "failed").all()
    assert df["error"].str.startswith("SimulationDiverged: simulation diverged at t = ").all()
    assert df["overshoot_1"].isna().all() and (df["divergence_limit"] == 1e-3).all()


@pytest.mark.parametrize("engine, workers, chunk", [("processes", 2, 1), ("processes", 2, 3), ("threads", 2, 2)])
def test_identical_numbers_across_engines_and_workers(serial_store, tmp_path, engine, workers, chunk):
    out, _ = serial_store
    s = run_sweep(small_spec(), tmp_path / "s", workers=workers, engine=engine, chunk_size=chunk, progress=False)
    assert s.workers == workers and s.chunk_size == chunk and s.ran == 8
    pd.testing.assert_frame_equal(table(out), table(tmp_path / "s"))


def test_resume_and_extend_skip_finished_cases(serial_store, tmp_path):
    import shutil

    out = tmp_path / "store"
    shutil.copytree(serial_store[0], out)
    bigger = small_spec(speed="2,11,20")
    s = run_sweep(bigger, out, workers=1, progress=False)
    assert (s.total, s.skipped, s.ran) == (12, 8, 4)
    df = load_results(out)
    assert len(df) == 12 and df["case_id"].is_unique
    assert sorted(df.speed.unique()) == [2.0, 11.0, 20.0]
    again = run_sweep(bigger, out, workers=2, progress=False)
    assert (again.skipped, again.ran, again.remaining) == (12, 0, 0)
    assert len(load_results(out)) == 12
    # the rows of the first run are kept unchanged
    first = table(serial_store[0])
    pd.testing.assert_frame_equal(table(out).set_index("case_id").loc[first.case_id].reset_index(), first)


def test_store_refuses_another_experiment(serial_store, tmp_path):
    import shutil

    out = tmp_path / "store"
    shutil.copytree(serial_store[0], out)
    with pytest.raises(ValueError, match=r"holds a sweep with simulation\.duration = 0\.3, this spec has "
                                         r"simulation\.duration = 0\.2"):
        run_sweep(small_spec(duration=0.2), out, progress=False)
    with pytest.raises(ValueError, match=r"holds a sweep with swept = "):
        run_sweep(small_spec(grid={"eso_omega0": [20.0]}), out, progress=False)


def test_any_exception_is_a_failed_case(tmp_path):
    # payload ~ N(2, 10): negative draws make the plant builder raise ValueError (a failed case, not a failed sweep)
    spec = build_spec(controller="adrc-pd", speed="5", duration=0.1, draws=6, seed=3,
                      montecarlo={"payload": {"dist": "normal", "mean": 2.0, "std": 10.0}})
    s = run_sweep(spec, tmp_path / "mc", workers=1, progress=False)
    df = load_results(tmp_path / "mc")
    neg = df[df.payload < 0]
    assert len(neg) >= 1 and (neg.status == "failed").all()
    assert neg["error"].str.contains("ValueError: payload_increase = ").all()
    assert not df[df.payload >= 0]["error"].fillna("").str.contains("payload_increase").any()
    assert s.failed == len(neg) and (df.seed == 3).all() and sorted(df.draw) == list(range(6))


def test_time_series_store(tmp_path):
    spec = small_spec(timeseries=True, decimation=20)
    run_sweep(spec, tmp_path / "ts", workers=2, chunk_size=3, progress=False)
    df = load_results(tmp_path / "ts")
    assert df["timeseries"].notna().all() and df["timeseries"].nunique() == 3
    ds = load_timeseries(tmp_path / "ts")
    assert set(ds["case"].values) == set(df.case_id)
    assert set(ds.data_vars) >= {"t", "theta", "theta_d", "tip_deflection", "tau_s", "tau_f", "n_samples"}
    ids = df.case_id.tolist()[:2]
    one = load_timeseries(tmp_path / "ts", ids)
    assert list(one["case"].values) == ids
    n = 600 // 20 + 1
    ok_all = df.status == "ok"
    assert (ds["n_samples"].sel(case=df.case_id[ok_all].tolist()) == n).all()
    m = int(one["n_samples"].values[0])
    np.testing.assert_allclose(one["t"].values[0, :m], np.arange(m) * 20 * 5e-4)
    assert one["theta"].shape == (2, one.sizes["sample"], 2) and one.sizes["sample"] <= ds.sizes["sample"]
    # a failed case keeps its series up to the divergence
    div = small_spec(timeseries=True, decimation=1, grid={"divergence_limit": [1e-3]})
    run_sweep(div, tmp_path / "div", workers=1, progress=False)
    dsd = load_timeseries(tmp_path / "div")
    assert ((dsd["n_samples"] >= 1) & (dsd["n_samples"] < 601)).all()
    for c in range(dsd.sizes["case"]):  # NaN padding beyond each case's own samples
        k = int(dsd["n_samples"][c])
        assert np.isnan(dsd["theta"].values[c, k:]).all() and np.isfinite(dsd["t"].values[c, :k]).all()


def test_cli_sweep_results_and_csv(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["sweep", "--controller", "pd,adrc-pd", "--speed", "2:20:2", "--payload", "0,24.75", "--duration", "0.3",
            "--out", str(out), "--workers", "1", "--no-progress"]
    assert sweep_main(argv) == 0
    text = capsys.readouterr().out
    assert re.search(r"8 in the spec: \d done, \d failed, 0 skipped", text) and "cases/s" in text
    assert sweep_main(argv) == 0
    assert "0 done, 0 failed, 8 skipped" in capsys.readouterr().out
    assert sweep_main(["results", str(out), "--csv", str(tmp_path / "r.csv")]) == 0
    text = capsys.readouterr().out
    n_ok = int((load_results(out).status == "ok").sum())
    assert f"8 case(s) in the store of 8 in the spec: {n_ok} ok, {8 - n_ok} failed" in text
    assert "adrc-pd" in text and "pd" in text
    csv = pd.read_csv(tmp_path / "r.csv")
    assert len(csv) == 8 and {"case_id", "controller", "speed", "payload", "status", "error"} <= set(csv.columns)
    assert sweep_main(["sweep", "--speed", "1:50:50", "--controller", "pd,adrc-npd", "--out", str(tmp_path / "x"),
                       "--dry-run"]) == 0
    assert "100 cases" in capsys.readouterr().out


def test_cli_errors(tmp_path, capsys):
    assert sweep_main(["sweep", "--speed", "1:50", "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert "grid.speed = '1:50' is not allowed: must be 'start:stop:count'" in err
    assert sweep_main(["sweep", "--controller", "lqr", "--out", str(tmp_path / "e")]) == 2
    assert "'lqr' is not allowed: must be one of 'pd', 'adrc-pd', 'adrc-npd'" in capsys.readouterr().err
    assert sweep_main(["sweep", "--grid", "eso_omega0=0,10", "--out", str(tmp_path / "e")]) == 2
    assert "grid.eso_omega0[0] = 0 is out of range: must be in [1e-06, 1e+06] rad/s" in capsys.readouterr().err
    assert sweep_main(["results", str(tmp_path / "nothing")]) == 2
    assert "must be a sweep output directory" in capsys.readouterr().err
    assert not (tmp_path / "e").exists()  # nothing ran, nothing written


def test_runner_argument_errors(tmp_path):
    with pytest.raises(ValueError, match=r"workers = 0 is not allowed: must be an integer >= 1"):
        run_sweep(small_spec(), tmp_path / "a", workers=0)
    with pytest.raises(ValueError, match=r"engine = 'gpu' is not allowed"):
        run_sweep(small_spec(), tmp_path / "a", engine="gpu")
    with pytest.raises(ValueError, match=r"engine = 'dask' needs a scheduler"):
        run_sweep(small_spec(), tmp_path / "a", engine="dask")
    # a setting only the controller builder can check (the grid of the perturbation parameter) fails before the run
    with pytest.raises(ValueError, match=r"cannot be built: .*mu_resolution"):
        run_sweep(build_spec({"controller": {"mu_resolution": 10**6}}, duration=0.1), tmp_path / "a")


def test_worker_death_loses_chunks_but_not_the_store(tmp_path, monkeypatch):
    import os

    from flexarm.experiments.sweep import worker

    real, real_batched = worker.run_case, worker.run_case_batched

    def dying(core, case_id, params, *buffers):
        if params["speed"] == 2.0 and params["controller"] == "adrc-pd":
            os._exit(3)  # a worker process dies (as on a segfault or the OOM killer)
        return (real_batched if buffers else real)(core, case_id, params, *buffers)

    monkeypatch.setattr(worker, "run_case", dying)  # forked workers inherit the patch
    monkeypatch.setattr(worker, "run_case_batched", dying)  # the batched path (the default) too
    spec = small_spec()
    s = run_sweep(spec, tmp_path / "w", workers=2, engine="processes", chunk_size=1, progress=False)
    assert s.lost >= 1 and s.ran + s.lost == 8 and s.remaining == s.lost
    assert "lost" in s.format() and "BrokenProcessPool" in s.format()
    monkeypatch.setattr(worker, "run_case", real)
    monkeypatch.setattr(worker, "run_case_batched", real_batched)
    again = run_sweep(spec, tmp_path / "w", workers=2, engine="processes", progress=False)
    assert again.skipped == s.ran and again.ran == s.lost and again.lost == 0
    assert len(load_results(tmp_path / "w")) == 8


def test_adaptive_chunk_size():
    from flexarm.experiments.sweep.runner import _AdaptiveSize, auto_chunk_size

    s = _AdaptiveSize(initial=10, target=2.0, slots=2, total=1000)
    sizes = [s()]
    s.observe(worker_s=0.1, cases=10)  # 10 ms per case: chunks grow towards 2 s of work ...
    sizes += [s() for _ in range(3)]
    assert sizes[1] > 10 and sum(sizes) <= 1000
    while s.left > 0:
        s.observe(worker_s=0.1, cases=10)
        sizes.append(s())
    assert sum(sizes) == 1000 and sizes[-1] <= 3  # ... and shrink at the end (no long last chunk)
    fixed = _AdaptiveSize(initial=7, target=2.0, slots=2, total=20, fixed=True)
    fixed.observe(0.1, 10)
    assert [fixed() for _ in range(3)] == [7, 7, 6]
    spec = build_spec(speed="1:50:1000", duration=5.0)
    assert 1 <= auto_chunk_size(spec, 1000, 2, "processes") <= auto_chunk_size(spec, 1000, 2, "dask") <= 125


# ---------------------------------------------------------------------------
# sensors and actuators (issue 6), on a stiff geared arm whose nominal closed loops track
# ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def geared(tmp_path_factory):
    from conftest import stiff_geared_arm
    from flexarm.model.io import save_arm

    path = tmp_path_factory.mktemp("arm") / "geared.toml"
    save_arm(stiff_geared_arm(), path)
    return path


def test_torque_limit_grid_bounds_the_stored_peak_torque(geared, tmp_path):
    spec = build_spec({"arm": {"file": str(geared)}}, controller="pd,adrc-npd", torque_limit="inf,10,5", duration=0.5)
    s = run_sweep(spec, tmp_path / "t", workers=1, progress=False)
    df = load_results(tmp_path / "t")
    assert s.ran == 6 and (df.status == "ok").all(), df.error.tolist()
    assert sorted(df.torque_limit.unique()) == [5.0, 10.0, math.inf]
    for _, row in df.iterrows():
        for j in (1, 2):
            assert row[f"peak_torque_{j}"] <= row["torque_limit"] * (1 + 1e-12)
    # the limits bind: unlimited, the maneuver needs more than 10 N m on joint 1
    free = df[df.torque_limit == math.inf]
    assert (free.peak_torque_1 > 10.0).all()
    assert (df[df.torque_limit == 5.0].peak_torque_1 == 5.0).all()


def test_sensor_settings_give_the_numbers_of_simulate(geared, tmp_path):
    from flexarm.model.io import load_arm
    from flexarm.simulation.sensing import Sensors

    spec = build_spec({"arm": {"file": str(geared)}, "sensors": {"delay": 1, "angle_noise": 1e-5}},
                      controller="pd,adrc-npd", speed="2", duration=0.5)
    run_sweep(spec, tmp_path / "d", workers=1, progress=False)
    df = load_results(tmp_path / "d")
    assert (df.delay == 1).all() and (df.angle_noise == 1e-5).all() and df.noise_seed.nunique() == 1
    arm = load_arm(geared)
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))
    for _, row in df.iterrows():
        assert row["status"] == "ok", row["error"]
        sensors = Sensors(delay=1, angle_noise=1e-5, seed=int(row["noise_seed"]))
        ctrl = flexarm.controllers.from_paper(row["controller"], arm)
        res = flexarm.simulate(arm, ctrl, traj, duration=0.5, dt=5e-4, sensors=sensors)
        ideal = flexarm.simulate(arm, ctrl, traj, duration=0.5, dt=5e-4)
        for j, m in enumerate(res.metrics(), start=1):
            for k, v in m.items():
                if k != "joint":
                    assert row[f"{k}_{j}"] == v or (math.isnan(v) and math.isnan(row[f"{k}_{j}"]))
        assert row["rms_error_1"] != ideal.metrics()[0]["rms_error"]  # the sensors made a difference


def test_noise_seeds_differ_between_draws_and_reproduce_across_runs(geared, tmp_path):
    # the plant is the same in every draw (std 0): draws differ only by their noise sequences
    mc = {"ei_scale": {"dist": "normal", "mean": 1.0, "std": 0.0}}
    spec = build_spec({"arm": {"file": str(geared)}, "sensors": {"angle_noise": 1e-4, "deflection_noise": 1e-5}},
                      controller="adrc-npd", speed="2", duration=0.3, draws=4, seed=9, montecarlo=mc)
    run_sweep(spec, tmp_path / "a", workers=1, progress=False)
    run_sweep(spec, tmp_path / "b", workers=2, engine="processes", chunk_size=1, progress=False)
    a = table(tmp_path / "a")
    pd.testing.assert_frame_equal(a, table(tmp_path / "b"))
    assert (a.status == "ok").all() and sorted(a.draw) == [0, 1, 2, 3]
    assert a.noise_seed.nunique() == 4 and a.rms_error_1.nunique() == 4
    # a fixed seed: the same noise in every draw, so the same numbers
    fixed = build_spec({"arm": {"file": str(geared)}, "sensors": {"angle_noise": 1e-4, "deflection_noise": 1e-5,
                                                                  "seed": 5}},
                       controller="adrc-npd", speed="2", duration=0.3, draws=2, seed=9, montecarlo=mc)
    run_sweep(fixed, tmp_path / "f", workers=1, progress=False)
    f = load_results(tmp_path / "f")
    assert (f.noise_seed == 5).all() and f.rms_error_1.nunique() == 1


def test_cli_sensor_actuator_and_plant_mode_axes(geared, tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["sweep", "--case", str(geared), "--controller", "adrc-npd", "--torque-limit", "inf,20", "--delay", "0,1",
            "--angle-noise", "1e-5", "--plant-modes", "1,2", "--duration", "0.2", "--out", str(out), "--workers", "1",
            "--no-progress"]
    assert sweep_main(argv[:-3] + ["--dry-run"]) == 0
    assert "8 cases: controller (1), modes (2), angle_noise (1), delay (2), torque_limit (2)" in capsys.readouterr().out
    assert sweep_main(argv) == 0
    assert re.search(r"8 in the spec: \d done", capsys.readouterr().out)
    df = load_results(out)
    assert {"torque_limit", "delay", "angle_noise", "modes", "noise_seed"} <= set(df.columns)
    assert sorted(df.modes.unique()) == [1, 2] and sorted(df.delay.unique()) == [0, 1]
    assert sweep_main(["results", str(out), "--by", "torque_limit"]) == 0
    assert "torque_limit" in capsys.readouterr().out
    assert sweep_main(["sweep", "--delay", "-1", "--out", str(tmp_path / "e")]) == 2
    assert "grid.delay[0] = -1 is not allowed: must be an integer >= 0" in capsys.readouterr().err
    assert sweep_main(["sweep", "--torque-limit", "0", "--out", str(tmp_path / "e")]) == 2
    assert "grid.torque_limit[0] = 0 is not allowed: must be a number > 0, or inf for no limit" in capsys.readouterr().err
