"""Tests for flexarm.trajectories."""

import dataclasses
import math

import numpy as np
import pytest

from flexarm.control.trajectories import (
    Maneuver,
    Sampled,
    Step,
    Trajectory,
    trajectory_from_dict,
)

PAPER = dict(final=(math.pi / 3, math.pi / 4), speed=(2.0, 2.0))


# --------------------------------------------------------------------------
# Maneuver
# --------------------------------------------------------------------------
def test_maneuver_paper_interface():
    m = Maneuver(**PAPER)
    assert isinstance(m, Trajectory)
    assert m.n_joints == 2
    np.testing.assert_array_equal(m.initial, [0.0, 0.0])
    np.testing.assert_allclose(m.final, [math.pi / 3, math.pi / 4])
    np.testing.assert_allclose(m.amplitude, [math.pi / 3, math.pi / 4])
    np.testing.assert_allclose(m.end_time, [math.pi / 2, math.pi / 2])


def test_maneuver_endpoints_and_rest():
    m = Maneuver(final=(1.0, -0.5), speed=(2.0, 5.0), initial=(0.2, 0.3))
    pos, vel, acc = m.evaluate(np.array([0.0]))
    np.testing.assert_allclose(pos[0], [0.2, 0.3], atol=1e-15)
    np.testing.assert_allclose(vel[0], [0.0, 0.0], atol=1e-15)
    for j, te in enumerate(m.end_time):
        p, v, _ = m.evaluate(np.array([te]))
        assert p[0, j] == pytest.approx(m.final[j], abs=1e-14)
        assert v[0, j] == pytest.approx(0.0, abs=1e-12)
    # well after both maneuvers: exactly final, zero vel/acc
    p, v, a = m.evaluate(np.array([10.0, 100.0]))
    np.testing.assert_array_equal(p, np.tile(m.final, (2, 1)))
    np.testing.assert_array_equal(v, 0.0)
    np.testing.assert_array_equal(a, 0.0)
    # before start: held at initial
    p, v, a = m.evaluate(np.array([-1.0]))
    np.testing.assert_array_equal(p[0], m.initial)
    np.testing.assert_array_equal(v, 0.0)


def test_maneuver_matches_paper_formula():
    m = Maneuver(**PAPER)
    t = np.linspace(0.0, 3.0, 301)
    pos, _, _ = m.evaluate(t)
    a = np.array(PAPER["final"])
    w = np.array(PAPER["speed"])
    expected = np.where(
        (w * t[:, None]) <= np.pi,
        a / 2 * (np.sin(w * t[:, None] - np.pi / 2) + 1.0),
        a,
    )
    np.testing.assert_allclose(pos, expected, atol=1e-14)
    # monotone rise for a positive amplitude
    assert np.all(np.diff(pos, axis=0) >= -1e-15)


def test_maneuver_derivatives_match_finite_differences():
    m = Maneuver(final=(1.2, -0.7), speed=(3.0, 1.5), initial=(0.1, 0.0))
    t = np.linspace(0.05, 2.0, 50)
    h = 1e-6
    p_plus, v_plus, _ = m.evaluate(t + h)
    p_minus, v_minus, _ = m.evaluate(t - h)
    _, vel, acc = m.evaluate(t)
    # avoid the acceleration jump at t = pi/omega
    ok = np.abs(t[:, None] - m.end_time[None, :]) > 10 * h
    np.testing.assert_allclose(((p_plus - p_minus) / (2 * h))[ok], vel[ok], atol=1e-7)
    np.testing.assert_allclose(((v_plus - v_minus) / (2 * h))[ok], acc[ok], atol=1e-6)


def test_maneuver_shapes_dtype_and_scalar_time():
    m = Maneuver(final=(1.0, 2.0, 3.0), speed=4.0)
    np.testing.assert_array_equal(m.speed, [4.0, 4.0, 4.0])
    out = m.evaluate(np.linspace(0, 1, 7))
    for arr in out:
        assert arr.shape == (7, 3)
        assert arr.dtype == np.float64
    assert m.evaluate(0.3)[0].shape == (1, 3)


def test_maneuver_is_frozen_and_keyword_only():
    m = Maneuver(**PAPER)
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.speed = (1.0, 1.0)  # type: ignore[misc]
    with pytest.raises(ValueError):
        m.final[0] = 5.0  # read-only array
    with pytest.raises(TypeError):
        Maneuver((1.0, 2.0), (1.0, 1.0))  # type: ignore[misc]


def test_maneuver_equality_hash_and_dict_round_trip():
    a = Maneuver(**PAPER)
    b = Maneuver(final=list(PAPER["final"]), speed=2.0)
    assert a == b and hash(a) == hash(b)
    assert a != Maneuver(final=PAPER["final"], speed=3.0)
    assert trajectory_from_dict(a.to_dict()) == a


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(final=(1.0, 2.0), speed=-1.0), "speed"),
        (dict(final=(1.0, 2.0), speed=0.0), "speed"),
        (dict(final=(1.0, 2.0), speed=(1.0, math.inf)), "speed"),
        (dict(final=(1.0, 2.0), speed=(1.0, 1.0, 1.0)), "speed"),
        (dict(final=(1.0, math.nan), speed=1.0), "final"),
        (dict(final=(), speed=1.0), "final"),
        (dict(final=[[1.0, 2.0]], speed=1.0), "final"),
        (dict(final=("a", 2.0), speed=1.0), "final"),
        (dict(final=(1.0, 2.0), speed=1.0, initial=(0.0,)), "initial"),
    ],
)
def test_maneuver_invalid_inputs_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=rf"Maneuver\.{field}"):
        Maneuver(**kwargs)


def test_speed_error_message_gives_value_and_range():
    with pytest.raises(ValueError, match=r"\[1e-06, 10000\] rad/s.*-3"):
        Maneuver(final=(1.0,), speed=-3.0)


# --------------------------------------------------------------------------
# Step
# --------------------------------------------------------------------------
def test_step():
    s = Step(final=(1.0, -2.0), time=(0.5, 1.0), initial=(0.1, 0.0))
    pos, vel, acc = s.evaluate(np.array([0.0, 0.49, 0.5, 0.99, 1.0, 5.0]))
    np.testing.assert_array_equal(pos[:, 0], [0.1, 0.1, 1.0, 1.0, 1.0, 1.0])
    np.testing.assert_array_equal(pos[:, 1], [0.0, 0.0, 0.0, 0.0, -2.0, -2.0])
    np.testing.assert_array_equal(vel, 0.0)
    np.testing.assert_array_equal(acc, 0.0)
    np.testing.assert_array_equal(s.end_time, [0.5, 1.0])
    np.testing.assert_array_equal(s.amplitude, [0.9, -2.0])
    assert trajectory_from_dict(s.to_dict()) == s


def test_step_defaults_and_invalid():
    s = Step(final=(1.0, 2.0))
    np.testing.assert_array_equal(s.end_time, [0.0, 0.0])
    np.testing.assert_array_equal(s.initial, [0.0, 0.0])
    with pytest.raises(ValueError, match=r"Step\.time"):
        Step(final=(1.0,), time=-0.1)
    with pytest.raises(ValueError, match=r"Step\.final"):
        Step(final=(math.inf,))


# --------------------------------------------------------------------------
# Sampled
# --------------------------------------------------------------------------
def _poly(t):
    p = 1.0 + 2.0 * t - t**2 + 0.5 * t**3
    dp = 2.0 - 2.0 * t + 1.5 * t**2
    ddp = -2.0 + 3.0 * t
    return p, dp, ddp


def test_sampled_reproduces_cubic_polynomial():
    ts = np.linspace(0.0, 2.0, 9)
    p, _, _ = _poly(ts)
    s = Sampled(t=ts, theta=np.column_stack([p, -p]))
    tq = np.linspace(0.0, 2.0, 57)
    pos, vel, acc = s.evaluate(tq)
    ep, edp, eddp = _poly(tq)
    np.testing.assert_allclose(pos[:, 0], ep, atol=1e-12)
    np.testing.assert_allclose(vel[:, 0], edp, atol=1e-11)
    np.testing.assert_allclose(acc[:, 0], eddp, atol=1e-10)
    np.testing.assert_allclose(pos[:, 1], -ep, atol=1e-12)
    np.testing.assert_allclose(s.initial, [p[0], -p[0]])
    np.testing.assert_allclose(s.final, [p[-1], -p[-1]])


def test_sampled_held_constant_outside_range():
    ts = np.linspace(1.0, 2.0, 6)
    s = Sampled(t=ts, theta=ts**2)
    assert s.n_joints == 1
    pos, vel, acc = s.evaluate(np.array([0.0, 0.99, 2.01, 10.0]))
    np.testing.assert_allclose(pos[:, 0], [1.0, 1.0, 4.0, 4.0])
    np.testing.assert_array_equal(vel, 0.0)
    np.testing.assert_array_equal(acc, 0.0)


def test_sampled_end_time_and_round_trip():
    ts = np.arange(6.0)
    theta = np.column_stack([[0, 1, 2, 2, 2, 2], [0, 1, 2, 3, 4, 5]]).astype(float)
    s = Sampled(t=ts, theta=theta)
    np.testing.assert_array_equal(s.end_time, [2.0, 5.0])
    s2 = trajectory_from_dict(s.to_dict())
    assert s2 == s and hash(s2) == hash(s)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(t=[0.0, 1.0, 1.0], theta=[0.0, 1.0, 2.0]), "t"),
        (dict(t=[0.0, 2.0, 1.0], theta=[0.0, 1.0, 2.0]), "t"),
        (dict(t=[0.0], theta=[0.0]), "t"),
        (dict(t=[0.0, math.nan], theta=[0.0, 1.0]), "t"),
        (dict(t=[0.0, 1.0, 2.0], theta=[0.0, 1.0]), "theta"),
        (dict(t=[0.0, 1.0], theta=[0.0, math.nan]), "theta"),
    ],
)
def test_sampled_invalid_inputs_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=rf"Sampled\.{field}"):
        Sampled(**kwargs)


def test_evaluate_rejects_bad_time():
    m = Maneuver(**PAPER)
    with pytest.raises(ValueError, match="t must"):
        m.evaluate(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="t must"):
        m.evaluate([0.0, math.nan])


def test_trajectory_from_dict_unknown_type():
    with pytest.raises(ValueError, match="type"):
        trajectory_from_dict({"type": "spiral"})


def _maneuver_on_every_sample(m, t):
    # the section 4.1 formulas evaluated on every sample, then selected: the straightforward implementation
    tt = np.asarray(t, dtype=float).reshape(-1)[:, None]
    w = m.speed[None, :]
    half = 0.5 * (m.final - m.initial)[None, :]
    phase = w * tt
    active = (phase >= 0.0) & (phase <= np.pi)
    cos = np.cos(phase)
    pos = np.where(active, m.initial + half * (1.0 - cos), np.where(phase > np.pi, m.final, m.initial))
    vel = np.where(active, half * w * np.sin(phase), 0.0)
    acc = np.where(active, half * w**2 * cos, 0.0)
    return pos, vel, acc


@pytest.mark.parametrize("seed", range(6))
def test_maneuver_bit_for_bit_the_formula_on_every_sample(seed):
    # evaluate / reference_array take the sines and cosines of the active samples only: the same numbers, bit
    # for bit, as the formulas on every sample (negative amplitudes, per-joint speeds, times before the start and
    # exactly at both ends of the motion included)
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 5))
    speed = rng.uniform(0.5, 60, n)
    if seed % 2:  # joints sharing a speed (the paper's maneuvers) take one evaluation of the trigonometry
        speed[: max(1, n - 1)] = speed[0]
    m = Maneuver(final=rng.uniform(-3, 3, n), speed=speed, initial=rng.uniform(-1, 1, n))
    t = np.concatenate([[-0.1, 0.0], np.pi / m.speed, np.arange(int(rng.integers(1, 3000))) * 5e-4,
                        rng.uniform(-1, 8, 50)])
    expected = _maneuver_on_every_sample(m, t)
    got = m.evaluate(t)
    stacked = m.reference_array(t)
    assert stacked.shape == (t.size, n, 3) and stacked.flags.c_contiguous
    for k in range(3):
        assert got[k].dtype == np.float64 and got[k].shape == (t.size, n)
        assert got[k].tobytes() == expected[k].tobytes()
        assert np.ascontiguousarray(stacked[:, :, k]).tobytes() == expected[k].tobytes()
    # a scalar time and a maneuver entirely held (no active sample)
    assert m.reference_array(100.0).tobytes() == np.stack(_maneuver_on_every_sample(m, 100.0), axis=-1).tobytes()


def test_reference_array_stacks_evaluate_for_every_kind():
    t = np.linspace(-0.5, 3.0, 41)
    for traj in (Step(final=[0.3, -0.2], time=[0.5, 1.0]),
                 Sampled(t=[0.0, 1.0, 2.0], theta=[[0.0, 0.0], [0.5, 0.2], [1.0, -0.3]])):
        ref = traj.reference_array(t)
        assert ref.shape == (t.size, 2, 3) and ref.flags.c_contiguous
        assert ref.tobytes() == np.stack(traj.evaluate(t), axis=-1).tobytes()
