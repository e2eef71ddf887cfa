"""Tracking differentiator: f_fh formula, continuity, TD physics, validation.

Paper: Liu, Liu & Meng (2018), section 3.1 (TD) and section 4.1 (maneuver
a/2 [sin(w t - pi/2) + 1], TD parameters).
"""

import math

import numpy as np
import pytest
import scipy.optimize
import scipy.signal

from flexarm.control import (PAPER_TD_PARAMETERS, CascadedTD,
                             TrackingDifferentiator, fhan)

DT = 5e-4


def maneuver(t, a=np.pi / 3, w=2.0):
    """Paper's desired trajectory (section 4.1) and its exact derivatives."""
    on = w * t <= np.pi
    th = np.where(on, a / 2 * (np.sin(w * t - np.pi / 2) + 1), a)
    dth = np.where(on, a * w / 2 * np.sin(w * t), 0.0)
    ddth = np.where(on, a * w**2 / 2 * np.cos(w * t), 0.0)
    return th, dth, ddth


# --------------------------------------------------------------------------
# f_fh
# --------------------------------------------------------------------------

# (x1 - u, x2, r, h0, expected) computed by hand from the printed formula.
HAND_POINTS = [
    # r = h0 = 1: d = 1, d0 = 1.
    # |y| <= d0, |a| <= d: y = 0.3, a = 0.1 + 0.3 = 0.4 -> -r a/d
    (0.2, 0.1, 1.0, 1.0, -0.4),
    # |y| <= d0, |a| > d: y = 0.9, a = 1.3 -> -r sign(a)
    (0.5, 0.4, 1.0, 1.0, -1.0),
    # |y| > d0, |a| > d: y = 3, a0 = 5, a = 1 + 2 = 3 -> -1
    (2.0, 1.0, 1.0, 1.0, -1.0),
    # |y| > d0, |a| <= d: y = 3, a0 = 5, a = -1.75 + 2 = 0.25 -> -0.25
    (4.75, -1.75, 1.0, 1.0, -0.25),
    # mirrored: y = -3, a = 1.75 - 2 = -0.25 -> +0.25
    (-4.75, 1.75, 1.0, 1.0, 0.25),
    # mirrored, saturated: y = -0.9, a = -1.3 -> +r
    (-0.5, -0.4, 1.0, 1.0, 1.0),
    # r = 4, h0 = 0.5: d = 2, d0 = 1.
    # y = 2 + 1 = 3 > d0, a0 = sqrt(4 + 96) = 10, a = 2 + 4 = 6 > d -> -4
    (2.0, 2.0, 4.0, 0.5, -4.0),
    # y = 4.75 - 1.75 = 3, a = -3.5 + 4 = 0.5 <= d -> -4 * 0.5 / 2 = -1
    (4.75, -3.5, 4.0, 0.5, -1.0),
    # y = 0.25 + 0.25 = 0.5 <= d0, a = 0.5 + 1 = 1.5 <= d -> -3
    (0.25, 0.5, 4.0, 0.5, -3.0),
    # at rest on target
    (0.0, 0.0, 3000.0, 0.04, 0.0),
]


@pytest.mark.parametrize("e, v, r, h0, expected", HAND_POINTS)
def test_fhan_hand_points(e, v, r, h0, expected):
    assert fhan(e, v, r, h0) == pytest.approx(expected, rel=1e-14, abs=1e-14)


def test_fhan_vectorised_matches_scalar():
    e = np.linspace(-6, 6, 41)
    v = np.linspace(3, -3, 41)
    out = fhan(e, v, 4.0, 0.5)
    assert out.shape == (41,)
    assert np.array_equal(out, [fhan(a, b, 4.0, 0.5) for a, b in zip(e, v)])
    grid = fhan(e[:, None], v[None, :], 4.0, 0.5)
    assert grid.shape == (41, 41)
    assert grid[3, 7] == fhan(e[3], v[7], 4.0, 0.5)
    assert isinstance(fhan(1.0, 2.0, 4.0, 0.5), float)


def test_fhan_is_odd_and_bounded():
    rng = np.random.default_rng(0)
    e = rng.normal(scale=5, size=500)
    v = rng.normal(scale=5, size=500)
    f = fhan(e, v, 4.0, 0.5)
    assert np.allclose(fhan(-e, -v, 4.0, 0.5), -f, atol=1e-14)
    assert np.all(np.abs(f) <= 4.0 + 1e-12)


@pytest.mark.parametrize("r, h0", [(1.0, 1.0), (4.0, 0.5), (3000.0, 0.04)])
@pytest.mark.parametrize("sgn", [1.0, -1.0])
def test_fhan_continuous_across_y_equals_d0(r, h0, sgn):
    d = r * h0
    d0 = h0 * d
    for x2 in (-0.3 * d, 0.0, 0.2 * d, -2 * d):
        e_star = sgn * d0 - h0 * x2          # y = x1 - u + h0 x2 = +-d0
        jumps = []
        for eps in (1e-3, 1e-6, 1e-9):
            step = eps * d0
            jumps.append(abs(fhan(e_star + step, x2, r, h0)
                             - fhan(e_star - step, x2, r, h0)))
        # Lipschitz-type decay: the jump shrinks with the step ...
        assert jumps[2] <= jumps[0] + 1e-15
        # ... and vanishes (relative to the bound r of f_fh)
        assert jumps[2] < 1e-6 * r


@pytest.mark.parametrize("r, h0", [(1.0, 1.0), (4.0, 0.5), (3000.0, 0.04)])
def test_fhan_continuous_across_a_equals_d(r, h0):
    d = r * h0
    d0 = h0 * d

    def a_of(e, x2):
        y = e + h0 * x2
        if abs(y) > d0:
            return x2 + 0.5 * (math.sqrt(d * d + 8 * r * abs(y)) - d) * np.sign(y)
        return x2 + y / h0

    # boundary points |a| = d inside both y-branches
    cases = []
    x2 = 0.1 * d                              # linear y zone: a = x2 + y/h0
    cases.append((h0 * (d - x2) - h0 * x2, x2))
    x2 = -0.5 * d                             # outer y zone: solve a = d
    e_hi = scipy.optimize.brentq(lambda e: a_of(e, x2) - d,
                                 d0 - h0 * x2 + 1e-12, 100 * d0 + 100 * d)
    cases.append((e_hi, x2))
    cases.append((-e_hi, -x2))                # a = -d by symmetry
    for e_star, x2 in cases:
        assert abs(abs(a_of(e_star, x2)) - d) < 1e-9 * d
        for eps in (1e-6, 1e-10):
            step = eps * max(d0, 1.0)
            jump = abs(fhan(e_star + step, x2, r, h0)
                       - fhan(e_star - step, x2, r, h0))
            assert jump < 1e-4 * r
        # both sides approach -r sign(a)
        lim = -r * np.sign(a_of(e_star, x2))
        assert fhan(e_star + 1e-10 * max(d0, 1), x2, r, h0) == pytest.approx(
            lim, rel=1e-6)


# --------------------------------------------------------------------------
# TD
# --------------------------------------------------------------------------


@pytest.mark.parametrize("height", [0.01, 1.0, 10.0, 200.0, -5.0])
@pytest.mark.parametrize("h0", [0.04, 0.01])
def test_td_step_response_no_overshoot_and_settles(height, h0):
    td = TrackingDifferentiator(r=3000.0, h0=h0, dt=DT)
    n = int(2.0 / DT)
    y1, y2 = td.run(np.full(n, height), x0=[0.0, 0.0])
    s = np.sign(height)
    # monotone approach, never beyond the step
    assert np.all(s * y1 <= abs(height) * (1 + 1e-12))
    assert np.all(np.diff(s * y1) >= -1e-12 * abs(height))
    # reaches the step (critically damped tail ~ t exp(-t/h0))
    assert abs(y1[-1] - height) < 1e-6 * abs(height)
    assert abs(y2[-1]) < 1e-4 * abs(height) / h0


def test_td_output_convention_first_sample():
    td = TrackingDifferentiator(r=4.0, h0=0.5, dt=0.1)
    y1, y2 = td.run([2.0, 2.0], x0=[0.0, 1.0])
    # state after processing input 0: x1 = 0 + 0.1*1, x2 = 1 + 0.1 f(0-2, 1)
    assert y1[0] == pytest.approx(0.1)
    assert y2[0] == pytest.approx(1.0 + 0.1 * fhan(-2.0, 1.0, 4.0, 0.5))
    assert len(y1) == len(y2) == 2


def test_td_default_initial_state_is_at_rest_on_first_sample():
    td = TrackingDifferentiator(r=3000.0, h0=0.04, dt=DT)
    y1, y2 = td.run(np.full(100, 0.7))
    assert np.allclose(y1, 0.7, atol=0, rtol=1e-15)
    assert np.allclose(y2, 0.0, atol=1e-15)


@pytest.mark.parametrize("h0", [0.04, 0.01, 0.005])
def test_td_derivative_of_paper_maneuver_within_lag_bound(h0):
    """y2 ~ dtheta_d/dt.  In its linear zone the TD is the critically damped
    filter 1/(h0 s + 1)^2 (non-negative impulse response, mean delay 2 h0),
    so |y2 - dtheta| <= 2 h0 max|ddtheta|; similarly |y1 - theta| <=
    2 h0 max|dtheta|.  Checked over the whole record (TD starts at rest, as
    does the maneuver).  The lower bound shows the lag really is 2 h0."""
    t = np.arange(0.0, 3.0, DT)
    th, dth, ddth = maneuver(t)
    y1, y2 = TrackingDifferentiator(r=3000.0, h0=h0, dt=DT).run(th)
    bound_rate = 2 * h0 * np.abs(ddth).max()
    err_rate = np.abs(y2 - dth).max()
    assert err_rate <= 1.02 * bound_rate
    assert err_rate >= 0.5 * bound_rate
    assert np.abs(y1 - th).max() <= 1.02 * 2 * h0 * np.abs(dth).max()
    if h0 <= 0.005:  # 2% of the peak rate a w / 2
        assert err_rate < 0.02 * np.abs(dth).max()


def test_cascade_acceleration_approximates_second_derivative():
    """Fast cascade (h0 = 0.005 in both stages): ddtheta_hat is within 5 %
    of the peak acceleration except in 0.05 s windows after the jumps of
    theta_d'' at t = 0 and t = pi / w."""
    t = np.arange(0.0, 3.0, DT)
    th, dth, ddth = maneuver(t)
    c = CascadedTD(r1=3000.0, h10=0.005, r2=3000.0, h20=0.005, dt=DT)
    th_h, dth_h, ddth_h = c.run(th)
    peak = np.abs(ddth).max()
    t_jump = np.pi / 2.0
    mask = ((t > 0.05) & (t < t_jump)) | (t > t_jump + 0.05)
    assert np.abs(ddth_h - ddth)[mask].max() < 0.05 * peak
    assert np.abs(dth_h - dth).max() < 0.02 * np.abs(dth).max()
    assert np.abs(th_h - th).max() < 0.01 * np.abs(th).max()


@pytest.mark.parametrize("joint", [1, 2])
def test_paper_cascade_is_fourth_order_linear_filter(joint):
    """With the paper's parameters the TDs stay in their linear zone for the
    maneuver, so the cascade is ddtheta_hat = s^2 / ((h10 s+1)^2 (h20 s+1)^2)
    theta_d up to the O(dt) discretisation (here < 2 % of the peak)."""
    t = np.arange(0.0, 3.0, DT)
    th, _, _ = maneuver(t)
    c = CascadedTD.from_paper(joint, DT)
    assert (c.r1, c.h10, c.r2, c.h20) == tuple(
        PAPER_TD_PARAMETERS[joint][k] for k in ("r1", "h10", "r2", "h20"))
    th_h, dth_h, ddth_h = c.run(th)
    p1 = np.polymul([c.h10, 1.0], [c.h10, 1.0])
    p2 = np.polymul([c.h20, 1.0], [c.h20, 1.0])
    _, acc_lin, _ = scipy.signal.lsim(([1.0, 0.0, 0.0], np.polymul(p1, p2)),
                                      th, t)
    _, rate_lin, _ = scipy.signal.lsim(([1.0, 0.0], p1), th, t)
    assert np.abs(ddth_h - acc_lin).max() < 0.02 * np.abs(acc_lin).max()
    assert np.abs(dth_h - rate_lin).max() < 0.01 * np.abs(rate_lin).max()


def test_cascade_stages_compose():
    t = np.arange(0.0, 1.0, DT)
    th, _, _ = maneuver(t)
    c = CascadedTD.from_paper(1, DT)
    a, b = c.stage1.run(th)
    _, acc = c.stage2.run(b)
    out = c.run(th)
    assert np.array_equal(out[0], a)
    assert np.array_equal(out[1], b)
    assert np.array_equal(out[2], acc)


# --------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------


@pytest.mark.parametrize("field", ["r", "h0", "dt"])
@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf, "x", None, True])
def test_td_invalid_parameters(field, bad):
    kw = dict(r=3000.0, h0=0.04, dt=DT)
    kw[field] = bad
    with pytest.raises(ValueError, match=field):
        TrackingDifferentiator(**kw)


@pytest.mark.parametrize("field", ["r1", "h10", "r2", "h20", "dt"])
@pytest.mark.parametrize("bad", [0.0, -2.0, np.nan])
def test_cascade_invalid_parameters(field, bad):
    kw = dict(r1=3000.0, h10=0.04, r2=1500.0, h20=0.03, dt=DT)
    kw[field] = bad
    with pytest.raises(ValueError, match=field):
        CascadedTD(**kw)


def test_td_is_frozen_and_keyword_only():
    td = TrackingDifferentiator(r=3000.0, h0=0.04, dt=DT)
    with pytest.raises(AttributeError):
        td.r = 1.0
    with pytest.raises(TypeError):
        TrackingDifferentiator(3000.0, 0.04, DT)
    with pytest.raises(ValueError, match="joint"):
        CascadedTD.from_paper(3, DT)


def test_td_invalid_run_inputs():
    td = TrackingDifferentiator(r=3000.0, h0=0.04, dt=DT)
    with pytest.raises(ValueError, match="signal"):
        td.run(np.ones((3, 2)))
    with pytest.raises(ValueError, match="signal"):
        td.run([0.0, np.nan])
    with pytest.raises(ValueError, match="x0"):
        td.run([0.0, 1.0], x0=[1.0, 2.0, 3.0])


@pytest.mark.parametrize("field, args", [
    ("r", (0.0, 0.0, -1.0, 0.04)),
    ("h0", (0.0, 0.0, 1.0, 0.0)),
    ("x1_minus_u", (np.nan, 0.0, 1.0, 1.0)),
    ("x2", (0.0, np.inf, 1.0, 1.0)),
])
def test_fhan_invalid_inputs(field, args):
    with pytest.raises(ValueError, match=field):
        fhan(*args)
