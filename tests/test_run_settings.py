"""The simulator's set-up checks: run settings that make a run meaningless or too big are refused before work."""

from math import pi

import numpy as np
import pytest

import flexarm
from flexarm.simulation.loop import MEMORY_BUDGET, check_run_settings, run_memory_bytes

TRAJ = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))


@pytest.fixture(scope="module")
def arm():
    return flexarm.cases.geared_two_link()


@pytest.fixture(scope="module")
def ctrl(arm):
    return flexarm.controllers.from_paper("adrc-pd", arm, mu_resolution=9)


def _result_bytes(res):
    arrays = [res.t, res.theta, res.dtheta, res.q, res.dq, res.theta_d, res.theta_d_hat, res.dtheta_d_hat,
              res.ddtheta_d_hat, res.eso, res.tau_s, res.tau_f, res.tau_applied, res.theta_measured, res.q_measured,
              res.tip_deflection, res.end_effector]
    return sum(np.asarray(a).nbytes for a in arrays if a is not None)


@pytest.mark.parametrize("save_every", [1, 7])
def test_the_memory_estimate_bounds_what_a_run_keeps(arm, ctrl, save_every):
    res = flexarm.simulate(arm, ctrl, TRAJ, duration=0.2, save_every=save_every)
    n_steps = 400
    saved, inputs = run_memory_bytes(n_steps, 1, save_every, arm.n_joints, arm.n_coordinates, arm.n_modes,
                                     2 + ctrl.eso_extended_states)
    kept = _result_bytes(res)
    # an upper bound (it counts the tip positions of every link while the result keeps the end effector's)
    assert kept <= saved <= 1.2 * kept
    assert inputs == 8 * (n_steps + 1) * 3 * arm.n_joints  # the reference at every control instant


def test_a_run_over_the_memory_budget_is_refused_before_it_starts(arm, ctrl):
    # the case: duration = 1e8 s would need tens of TiB
    with pytest.raises(ValueError, match=r"duration = 100000000\.0 s at dt = 0\.0005 s with save_every = 1 needs "
                                         r"[0-9.]+ TiB .* over the memory budget of 2 GiB: raise save_every"):
        flexarm.simulate(arm, ctrl, TRAJ, duration=1e8)
    # a budget is a limit, not a target: 4 s of a 2-link arm fit a 1 MiB budget only when decimated
    with pytest.raises(ValueError, match=r"over the memory budget of 1 MiB"):
        flexarm.simulate(arm, ctrl, TRAJ, duration=4.0, memory_budget=2**20)
    res = flexarm.simulate(arm, ctrl, TRAJ, duration=4.0, memory_budget=2**20, save_every=40)
    assert res.t[-1] == pytest.approx(4.0) and len(res.t) == 201
    assert MEMORY_BUDGET == 2 * 1024**3


@pytest.mark.parametrize("kwargs, pattern", [
    (dict(save_every=401), r"save_every = 401 is out of range: must be at most the run's 400 steps"),
    (dict(control_every=401), r"control_every = 401 is out of range: must be at most the run's 400 steps"),
    (dict(sensors=flexarm.Sensors(delay=400)), r"delay = 400 control samples \(0\.2 s\) is out of range: must be "
                                               r"shorter than the run"),
    (dict(sensors=flexarm.Sensors(delay=200), control_every=2), r"delay = 200 control samples"),
    (dict(memory_budget=-1.0), r"memory_budget = -1\.0 is out of range"),
    (dict(memory_budget="lots"), r"memory_budget = 'lots' is out of range"),
])
def test_meaningless_settings_are_refused(arm, ctrl, kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        flexarm.simulate(arm, ctrl, TRAJ, duration=0.2, **kwargs)


def test_the_longest_meaningful_settings_are_accepted(arm, ctrl):
    res = flexarm.simulate(arm, ctrl, TRAJ, duration=0.2, save_every=400, control_every=100,
                           sensors=flexarm.Sensors(delay=3))
    assert list(res.t) == [0.0, 0.2]


def test_check_run_settings_returns_the_budget():
    assert check_run_settings(1.0, 1e-3, 1000, 1, 1, 0, (8, 8)) == MEMORY_BUDGET
    assert check_run_settings(1.0, 1e-3, 1000, 1, 1, 0, (8, 8), memory_budget=1e3) == 1000
