"""Batched sweep runs (issue 14): the rows of flexarm.experiments.sweep.batch are those of one simulate() per case,
bit for bit -- finished, diverged and failed cases, sensors and actuators, decimated saving, reused buffers."""

import math
import struct

import numpy as np
import pytest

import flexarm
from flexarm.experiments.sweep import build_spec, load_results, run_sweep
from flexarm.experiments.sweep.batch import OutputBuffers
from flexarm.experiments.sweep.worker import run_case, run_case_batched, run_cases_batched, run_chunk
from flexarm.simulation.loop import (SimulationDiverged, _build_result, diverged_error, output_metrics, prepare,
                                     run_compiled, saved_rows, simulate)

VOLATILE = ("elapsed_s",)


def _bits(v):
    """A value as its exact bits (floats: the IEEE-754 bytes, so -0.0 != 0.0 and NaN == NaN)."""
    return struct.pack("<d", v) if isinstance(v, float) else v


def _same_rows(a, b):
    assert [r["case_id"] for r in a] == [r["case_id"] for r in b]
    for ra, rb in zip(a, b):
        assert set(ra) == set(rb)
        diff = {k: (ra[k], rb[k]) for k in ra if k not in VOLATILE and _bits(ra[k]) != _bits(rb[k])}
        assert not diff, (ra["case_id"], diff)


def _cases(spec):
    return [(c.case_id, c.params) for c in spec.iter_cases()]


# A mix on the default arm: two loop structures, two plants, speeds from slow to far too fast (the fastest cases
# diverge at the divergence bound of the grid's second value), so finished and diverged cases alternate in one chunk
# and the kept output buffers are reused after short (diverged) and full runs.
MIX = dict(case="geared_two_link", controller="pd,adrc-pd", speed="0.5,3,400", payload="0,5", duration=0.3,
           grid={"divergence_limit": [100.0, 0.02]})


@pytest.fixture(scope="module")
def mix():
    spec = build_spec(**MIX)
    return spec, spec.core(), _cases(spec)


def test_batched_rows_are_the_per_case_rows(mix):
    spec, core, cases = mix
    batched = run_chunk({**core, "batch": True}, cases).rows
    per_case = run_chunk({**core, "batch": False}, cases).rows
    _same_rows(batched, per_case)
    status = [r["status"] for r in batched]
    assert "ok" in status and "failed" in status  # both kinds are compared
    assert any(r["error"] and r["error"].startswith("SimulationDiverged: ") for r in batched)


def test_batched_rows_in_any_order_and_alone(mix):
    # a case's row does not depend on what ran before it in the same buffers
    _, core, cases = mix
    rev = run_cases_batched(core, cases[::-1])[::-1]
    alone = [run_case_batched(core, cid, p, OutputBuffers()) for cid, p in cases]
    _same_rows(rev, alone)
    _same_rows(rev, [run_case(core, cid, p)[0] for cid, p in cases])


def test_batched_rows_with_sensors_actuators_and_decimation():
    spec = build_spec({"sensors": {"delay": 1, "angle_noise": 1e-5, "encoder_counts": 4096},
                       "actuators": {"torque_limit": 300.0}},
                      case="geared_two_link", controller="adrc-pd,pd", speed="1,3", duration=0.3,
                      grid={"save_every": [1, 3], "control_every": [1, 2]})
    core = spec.core()
    cases = _cases(spec)
    batched = run_chunk({**core, "batch": True}, cases).rows
    _same_rows(batched, run_chunk({**core, "batch": False}, cases).rows)
    assert all(r["status"] == "ok" for r in batched), [r["error"] for r in batched]
    assert len({r["rms_error_1"] for r in batched}) == len(batched)  # the settings make a difference


def test_output_metrics_are_the_result_metrics():
    arm = flexarm.cases.geared_two_link()
    ctrl = flexarm.controllers.from_paper("adrc-pd", arm)
    traj = flexarm.trajectories.Maneuver(final=(np.pi / 3, np.pi / 4), speed=(2.0, 2.0))
    for save_every, control_every in ((1, 1), (4, 1), (2, 3)):
        setup = prepare(arm, ctrl, traj, 0.3, 5e-4, arm.with_payload_increase(3.0), control_every, save_every)
        status, step, _, _ = run_compiled(setup)
        assert status == 0
        rows = saved_rows(setup, status, step)
        assert rows == setup.n_saved == 600 // save_every + 1
        got = output_metrics(setup, rows, band=0.05)
        want = _build_result(setup, rows).metrics(band=0.05)
        assert [{k: _bits(v) for k, v in d.items()} for d in got] == [{k: _bits(v) for k, v in d.items()} for d in want]


def test_diverged_error_is_the_message_of_simulate():
    arm = flexarm.cases.geared_two_link()
    ctrl = flexarm.controllers.from_paper("pd", arm)
    traj = flexarm.trajectories.Maneuver(final=(np.pi / 3, np.pi / 4), speed=(2.0, 2.0))
    with pytest.raises(SimulationDiverged) as info:
        simulate(arm, ctrl, traj, 0.3, divergence_limit=1e-3)
    setup = prepare(arm, ctrl, traj, 0.3, divergence_limit=1e-3)
    status, step, x, xd = run_compiled(setup)
    exc = diverged_error(setup, status, step, x, xd, None)
    assert status != 0 and str(exc) == str(info.value) and exc.time == info.value.time
    assert exc.state == info.value.state and exc.partial is None
    # the partial result of simulate holds the rows saved before the failing step
    assert info.value.partial.n_samples == saved_rows(setup, status, step) == step


def test_output_buffers_are_reused_per_shape():
    arm = flexarm.cases.geared_two_link()
    ctrl = flexarm.controllers.from_paper("adrc-pd", arm)
    traj = flexarm.trajectories.Maneuver(final=(np.pi / 3, np.pi / 4), speed=(2.0, 2.0))
    buffers = OutputBuffers(size=2)
    a = buffers.attach(prepare(arm, ctrl, traj, 0.1))
    b = buffers.attach(prepare(arm, ctrl, traj, 0.1))
    c = buffers.attach(prepare(arm, ctrl, traj, 0.2))
    assert all(x is y for x, y in zip(a.arg("outs"), b.arg("outs")))
    assert all(x is y for x, y in zip(a.arg("sig_out"), b.arg("sig_out")))
    assert c.arg("outs")[0].shape == (401,) and a.arg("outs")[0].shape == (201,)
    buffers.attach(prepare(arm, ctrl, traj, 0.3))
    assert len(buffers.sets) == 2  # bounded


def test_sweep_numbers_identical_batched_or_not(tmp_path):
    spec = build_spec(**MIX)
    a = run_sweep(spec, tmp_path / "a", workers=1, progress=False)
    b = run_sweep(spec, tmp_path / "b", workers=2, chunk_size=3, progress=False, batch=False)
    assert a.ran == b.ran == spec.n_cases
    ta, tb = (load_results(tmp_path / x).drop(columns=list(VOLATILE)).sort_values("case_id").reset_index(drop=True)
              for x in "ab")
    import pandas as pd

    pd.testing.assert_frame_equal(ta, tb, check_exact=True)


def test_batch_option_is_checked(tmp_path):
    spec = build_spec(case="geared_two_link", speed="2", duration=0.01)
    with pytest.raises(TypeError, match=r"^batch must be True or False, got 'yes'"):
        run_sweep(spec, tmp_path / "x", workers=1, progress=False, batch="yes")
    assert not (tmp_path / "x").exists() or not any((tmp_path / "x").iterdir())
    with pytest.raises(ValueError, match=r"execution\.batch"):
        build_spec({"execution": {"batch": 1}}, case="geared_two_link")
    assert build_spec({"execution": {"batch": False}}, case="geared_two_link").execution["batch"] is False


def test_spec_batch_false_runs_case_by_case(tmp_path, monkeypatch):
    from flexarm.experiments.sweep import worker as worker_module

    calls = []
    real = worker_module.run_cases_batched
    monkeypatch.setattr(worker_module, "run_cases_batched", lambda core, cases: calls.append(len(cases)) or real(core, cases))
    spec = build_spec({"execution": {"batch": False}}, case="geared_two_link", speed="1,2", duration=0.05)
    run_sweep(spec, tmp_path / "off", workers=1, progress=False)
    assert calls == []
    run_sweep(spec, tmp_path / "on", workers=1, progress=False, batch=True)  # the argument wins
    assert sum(calls) == 2


# --------------------------------------------------------------------------- the compiled metrics and their reference
def _kernel_metrics(t, th, thd, th0, thf, end, w, u, band):
    from flexarm.simulation._metrics_kernels import METRIC_ORDER, joint_metrics_k

    out = np.empty((th.shape[1], len(METRIC_ORDER)))
    ok = joint_metrics_k(t, th, thd, np.asarray(th0, float), np.asarray(thf, float), float(np.max(end)), w, u,
                         band, out)
    return ok, [{"joint": j + 1, **{m: float(out[j, c]) for c, m in enumerate(METRIC_ORDER)}}
                for j in range(th.shape[1])]


def _reference_metrics(t, th, thd, th0, thf, end, w, u, band):
    from flexarm.simulation.metrics import joint_metrics

    return joint_metrics(t, th, thd, th0, thf, end, w, u, band=band)


def _as_bits(rows):
    return [{k: _bits(v) for k, v in d.items()} for d in rows]


@pytest.mark.parametrize("seed", range(12))
def test_compiled_metrics_are_numpy_bit_for_bit(seed):
    """Random responses (settled, not settled, inside the band from the start, no residual window, strided views):
    the compiled metrics equal flexarm.simulation.metrics.joint_metrics bit for bit."""
    rng = np.random.default_rng(seed)
    T = int(rng.integers(1, 3000))
    n = int(rng.integers(2, 5))
    t = np.arange(T) * 5e-4 * rng.uniform(0.5, 2.0)
    th0 = rng.uniform(-1, 1, n)
    thf = th0 + rng.choice([-1.0, 1.0], n) * rng.uniform(0.1, 2.0, n)
    # a second-order-like approach to the target with noise; joint 0 starts inside the band on some seeds
    decay = np.exp(-np.outer(t, rng.uniform(0.5, 30.0, n)))
    th = thf - (thf - th0) * decay * np.cos(np.outer(t, rng.uniform(1, 40, n))) + 1e-3 * rng.standard_normal((T, n))
    if seed % 3 == 0:
        th[:, 0] = thf[0] + 1e-4 * rng.standard_normal(T)
    big = np.empty((T, n + 3))  # a strided view, as the loop's state array gives
    big[:, :n] = th
    thd = thf - (thf - th0) * np.exp(-np.outer(t, np.full(n, 3.0)))
    w = 1e-3 * rng.standard_normal((T, n))
    u = 100 * rng.standard_normal((T, n))
    end = rng.uniform(0, t[-1] * (1.5 if seed % 4 == 0 else 0.8), n)  # seed % 4 == 0: maybe no residual window
    band = float(rng.choice([0.02, 0.05, 0.5]))
    ok, got = _kernel_metrics(t, big[:, :n], thd, th0, thf, end, w, u, band)
    want = _reference_metrics(t, np.array(big[:, :n]), thd, th0, thf, end, w, u, band)
    assert ok
    assert _as_bits(got) == _as_bits(want)


def test_compiled_metrics_defer_to_numpy_where_they_cannot_promise_its_bits():
    t = np.arange(50) * 0.01
    th = np.linspace(0.0, 1.0, 50)[:, None] * np.ones((1, 2))
    args = dict(th0=[0.0, 0.0], thf=[1.0, 1.0], end=[0.2, 0.2], band=0.02)
    w, u = np.zeros((50, 2)), np.ones((50, 2))
    # the response reaches the target exactly: a zero maximum excursion (its sign is NumPy's)
    assert not _kernel_metrics(t, th, th, args["th0"], args["thf"], args["end"], w, u, 0.02)[0]
    nan = th * 0.9
    nan[10, 1] = np.nan
    assert not _kernel_metrics(t, nan, th, args["th0"], args["thf"], args["end"], w, u, 0.02)[0]
    one = (th * 0.9)[:, :1]  # one joint: NumPy sums pairwise
    assert not _kernel_metrics(t, one, one, [0.0], [1.0], [0.2], w[:, :1], u[:, :1], 0.02)[0]
    assert _kernel_metrics(t, th * 0.9, th, args["th0"], args["thf"], args["end"], w, u, 0.02)[0]
    # output_metrics falls back to the NumPy reference then: still the result's metrics
    arm = flexarm.FlexibleArm(links=[flexarm.Link(length=1.0, density=2.0, rigidity=30.0, tip_mass=0.5)], modes=[1],
                              hub_inertia=[0.1])
    ctrl = flexarm.controllers.from_paper("pd", arm)
    traj = flexarm.trajectories.Maneuver(final=(0.5,), speed=(5.0,))
    setup = prepare(arm, ctrl, traj, 0.2)
    status, step, _, _ = run_compiled(setup)
    assert status == 0
    assert _as_bits(output_metrics(setup, setup.n_saved)) == _as_bits(_build_result(setup, setup.n_saved).metrics())


def test_deflection_rows_are_the_kinematics_deflections():
    from flexarm.simulation._metrics_kernels import deflection_rows_k
    from flexarm.simulation.loop import _kinematics_rows

    from conftest import three_link_arm

    arm = three_link_arm()
    a = arm.arrays
    X = np.random.default_rng(3).standard_normal((40, arm.n_coordinates))
    tips, want, got = np.empty((40, 3, 2)), np.empty((40, 3)), np.empty((40, 3))
    _kinematics_rows(X, a.nmodes, a.off, a.length, a.tip, a.slope, a.fore2, tips, want)
    deflection_rows_k(X, a.nmodes, a.off, a.tip, got)
    assert got.tobytes() == want.tobytes() and np.any(got != 0)
    # and the plain NumPy sum of the same maths: w_i = sum_j tip[i, j] q_ij
    numpy = np.stack([X[:, a.off[i]:a.off[i] + a.nmodes[i]] @ a.tip[i, :a.nmodes[i]] for i in range(3)], axis=1)
    np.testing.assert_allclose(got, numpy, rtol=1e-13, atol=1e-15)


def test_the_workers_arm_key_memo_follows_the_object():
    # the key of the chunk's arm description is kept for the object last keyed: another description (or the first
    # one again) must get its own key, an equal copy the same key
    from flexarm.experiments.sweep import worker

    a = {"links": [{"length": 1.0}], "modes": 2}
    b = {"links": [{"length": 2.0}], "modes": 2}
    for d in (a, b, a, dict(b), b):
        assert worker._arm_key(d) == worker._key(d)
    assert worker._arm_key(dict(a)) == worker._arm_key(a) != worker._arm_key(b)
