"""Tests for flexarm.simulation.results and flexarm.report.plotting."""

import math

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from flexarm.simulation import metrics as M  # noqa: E402
from flexarm.report.plotting import plot_comparison, plot_result  # noqa: E402
from flexarm.simulation.results import VARIABLES, SimulationResult, load_result  # noqa: E402
from flexarm.control.trajectories import Maneuver, Sampled  # noqa: E402


def make_result(T=201, n=2, m=2, k=3, controller="ADRC-NPD", seed=0, **overrides):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 4.0, T)
    traj = Maneuver(final=tuple(np.linspace(math.pi / 3, math.pi / 4, n)), speed=2.0)
    theta_d, dtheta_d, ddtheta_d = traj.evaluate(t)
    theta = theta_d * (1.0 + 0.05 * np.sin(3.0 * t) * np.exp(-t))[:, None]
    nq = n * m
    kwargs = dict(
        t=t,
        theta=theta,
        dtheta=np.gradient(theta, t, axis=0),
        q=rng.normal(size=(T, nq)) * 1e-3,
        dq=rng.normal(size=(T, nq)),
        theta_d=theta_d,
        theta_d_hat=theta_d,
        dtheta_d_hat=dtheta_d,
        ddtheta_d_hat=ddtheta_d,
        eso=rng.normal(size=(T, n, k)),
        tau_s=rng.normal(size=(T, n)),
        tau_f=rng.normal(size=(T, n)) * 0.1,
        tip_deflection=0.01 * np.exp(-t)[:, None] * np.arange(1, n + 1)[None, :],
        end_effector=rng.normal(size=(T, 2)),
        controller=controller,
        trajectory=traj,
        dt=5e-4,
        control_period=1e-3,
        attrs={"payload_kg": 24.75, "note": "test", "seed": seed},
    )
    kwargs.update(overrides)
    return SimulationResult(**kwargs)


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def assert_rows_equal(rows_a, rows_b):
    assert len(rows_a) == len(rows_b)
    for ra, rb in zip(rows_a, rows_b):
        assert ra.keys() == rb.keys()
        for key in ra:
            np.testing.assert_equal(ra[key], rb[key], err_msg=key)


def assert_same(a: SimulationResult, b: SimulationResult):
    for name in VARIABLES:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.t, b.t)
    assert a.controller == b.controller
    assert a.trajectory == b.trajectory
    assert a.dt == b.dt and a.control_period == b.control_period
    assert a.mode_labels == b.mode_labels
    assert a.attrs == b.attrs


def test_defaults_and_properties():
    r = make_result(theta_d_hat=None, dtheta_d_hat=None, ddtheta_d_hat=None, eso=None,
                    tau_f=None, attrs=None)
    assert r.n_joints == 2 and r.n_modes == 4 and r.n_eso_states == 0
    assert r.mode_labels == ["q11", "q12", "q21", "q22"]
    assert np.all(np.isnan(r.theta_d_hat))
    np.testing.assert_array_equal(r.tau_f, 0.0)
    np.testing.assert_array_equal(r.tau, r.tau_s)
    assert r.eso.shape == (201, 2, 0)
    with pytest.raises(ValueError):
        r.theta[0, 0] = 1.0  # read-only
    assert "ADRC-NPD" in repr(r)


def test_metrics_uses_total_torque_and_trajectory():
    r = make_result()
    rows = r.metrics()
    direct = M.joint_metrics(r.t, r.theta, r.theta_d, r.trajectory.initial, r.trajectory.final,
                             r.trajectory.end_time, r.tip_deflection, r.tau_s + r.tau_f)
    assert_rows_equal(rows, direct)
    assert all(math.isfinite(row["settling_time"]) for row in rows)
    assert rows[0]["peak_torque"] == pytest.approx(np.max(np.abs(r.tau_s + r.tau_f)[:, 0]))
    assert len(rows) == 2 and rows[1]["joint"] == 2


def test_to_xarray_dims_coords_units():
    r = make_result()
    ds = r.to_xarray()
    assert dict(ds.sizes) == {"time": 201, "joint": 2, "mode": 4, "design_mode": 4, "eso_state": 3, "axis": 2}
    assert list(ds.joint.values) == [1, 2]
    assert list(ds["mode"].values) == ["q11", "q12", "q21", "q22"]
    assert list(ds.eso_state.values) == ["x1", "x2", "x3"]
    assert list(ds.eso_units.values) == ["rad", "rad/s", "rad/s^2"]
    assert list(ds.axis.values) == ["x", "y"]
    for name in ds.data_vars:
        assert "units" in ds[name].attrs, name
    assert ds.time.attrs["units"] == "s"
    assert ds.theta.attrs["units"] == "rad"
    assert ds.tau_s.attrs["units"] == "N m"
    assert ds.eso.dims == ("time", "joint", "eso_state")
    assert ds.attrs["controller"] == "ADRC-NPD"
    assert ds.attrs["payload_kg"] == 24.75
    np.testing.assert_array_equal(ds.theta.sel(joint=2).values, r.theta[:, 1])


def test_to_pandas_columns():
    r = make_result()
    df = r.to_pandas()
    assert df.index.name == "time"
    assert df.shape == (201, 6 * 2 + 2 * 4 + 2 * 3 + 5 * 2 + 4 + 2)
    for col in ("theta_1", "theta_d_2", "dtheta_1", "theta_d_hat_1", "ddtheta_d_hat_2", "q11",
                "q22", "dq21", "tau_s_1", "tau_f_2", "tau_applied_1", "theta_measured_2", "qm_q12",
                "tip_deflection_1", "ee_x", "ee_y", "eso_1_3", "eso_2_1"):
        assert col in df.columns, col
    np.testing.assert_array_equal(df["eso_2_3"].to_numpy(), r.eso[:, 1, 2])
    np.testing.assert_array_equal(df["q21"].to_numpy(), r.q[:, 2])
    np.testing.assert_array_equal(df.index.to_numpy(), r.t)


def test_netcdf_round_trip(tmp_path):
    r = make_result()
    path = tmp_path / "run.nc"
    r.save(path)
    back = load_result(path)
    assert_same(r, back)
    assert_rows_equal(back.metrics(), r.metrics())


def test_netcdf_round_trip_empty_eso_nan_td_and_sampled_trajectory(tmp_path):
    t = np.linspace(0.0, 4.0, 101)
    traj = Sampled(t=np.linspace(0.0, 4.0, 9), theta=np.column_stack(
        [np.linspace(0.0, 1.0, 9), np.linspace(0.0, -1.0, 9)]))
    r = make_result(T=101, k=0, eso=None, theta_d_hat=None, dtheta_d_hat=None,
                    ddtheta_d_hat=None, trajectory=traj, controller="PD",
                    mode_labels=["a1", "a2", "b1", "b2"], theta_d=traj.position(t))
    path = tmp_path / "pd.nc"
    r.save(str(path))
    back = load_result(str(path))
    assert back.eso.shape == (101, 2, 0)
    assert np.all(np.isnan(back.theta_d_hat))
    assert_same(r, back)


def test_csv_round_trip(tmp_path):
    r = make_result()
    path = tmp_path / "run.csv"
    r.save(path)
    df = pd.read_csv(path, index_col="time")
    expected = r.to_pandas()
    assert list(df.columns) == list(expected.columns)
    np.testing.assert_allclose(df.to_numpy(), expected.to_numpy(), rtol=1e-14, atol=0)
    np.testing.assert_allclose(df.index.to_numpy(), r.t, rtol=1e-14)


def test_save_and_load_reject_other_extensions(tmp_path):
    r = make_result()
    with pytest.raises(ValueError, match="path"):
        r.save(tmp_path / "run.h5")
    with pytest.raises(ValueError, match="path"):
        load_result(tmp_path / "run.csv")


@pytest.mark.parametrize(
    "overrides, field",
    [
        (dict(t=np.r_[0.0, 0.0, np.linspace(0.1, 1.0, 199)]), "t"),
        (dict(theta=np.zeros((200, 2))), "theta"),
        (dict(dtheta=np.zeros((201, 3))), "dtheta"),
        (dict(dq=np.zeros((201, 3))), "dq"),
        (dict(eso=np.zeros((201, 2))), "eso"),
        (dict(tau_s=np.zeros(201)), "tau_s"),
        (dict(end_effector=np.zeros((201, 3))), "end_effector"),
        (dict(dt=0.0), "dt"),
        (dict(control_period=-1.0), "control_period"),
        (dict(controller=""), "controller"),
        (dict(trajectory="maneuver"), "trajectory"),
        (dict(trajectory=Maneuver(final=(1.0,), speed=1.0)), "trajectory"),
        (dict(mode_labels=["q1", "q2"]), "mode_labels"),
        (dict(mode_labels=["q", "q", "r", "s"]), "mode_labels"),
        (dict(attrs={"dt": 1.0}), "attrs"),
        (dict(attrs={"flag": True}), "attrs"),
        (dict(attrs={"lst": [1, 2]}), "attrs"),
    ],
)
def test_invalid_inputs_name_the_field(overrides, field):
    with pytest.raises(ValueError, match=field):
        make_result(**overrides)


def test_plot_result_axes_and_lines():
    r = make_result()
    fig = r.plot()
    axes = fig.get_axes()
    assert len(axes) == 3
    assert [len(ax.get_lines()) for ax in axes] == [4, 2, 2]
    assert "rad" in axes[0].get_ylabel()
    assert "m" in axes[1].get_ylabel()
    assert "N m" in axes[2].get_ylabel()
    assert "s" in axes[2].get_xlabel()
    # single Axes: joint angles only
    fig2, ax = plt.subplots()
    assert plot_result(r, ax=ax) is fig2
    assert len(ax.get_lines()) == 4
    with pytest.raises(ValueError, match="ax"):
        plot_result(r, ax=[ax, ax])


def test_plot_comparison_layout():
    results = {name: make_result(controller=name, seed=i)
               for i, name in enumerate(["PD", "ADRC-PD", "ADRC-NPD"])}
    fig = plot_comparison(results)
    axes = fig.get_axes()
    assert len(axes) == 4
    assert [len(ax.get_lines()) for ax in axes] == [4, 4, 3, 3]
    labels = [line.get_label() for line in axes[0].get_lines()]
    assert labels == ["PD", "ADRC-PD", "ADRC-NPD", "Desired"]
    assert [ax.get_title()[:3] for ax in axes] == ["(a)", "(b)", "(c)", "(d)"]
    assert "link 1" in axes[2].get_ylabel() and "[m]" in axes[2].get_ylabel()
    assert "rad" in axes[1].get_ylabel()
    with pytest.raises(ValueError, match="results"):
        plot_comparison({})
    with pytest.raises(ValueError, match="joints"):
        plot_comparison({"a": make_result(), "b": make_result(n=3)})
