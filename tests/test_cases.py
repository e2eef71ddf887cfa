"""Built-in case studies: registry, and the default arm geared_two_link judged by its criteria (docs/case_studies.md).

The criteria (issue 10, section 2): the paper's three loops with the paper's settings, designed on the nominal
arm, linearly stable at every theta_2 of a grid, continuous and sampled at 0.5 ms, nominal and with the
+24.75 kg payload; RK4 at 0.5 ms resolves the design model's modes; the paper's maneuvers against the stated
drive limits and the small-deflection range.  Numbers quoted in comments were measured with
``python scripts/case_criteria.py`` (36 values of theta_2); the tests use coarser grids.

Two kinds of thresholds: the criteria themselves (stable, omega_max dt < 0.5, locked frequencies above the
ESO bandwidth, within the drive limits) and *regression pins* of the default arm's measured margins, set with
room below the measured value (each says so and quotes it): they guard the design of ``geared_two_link`` against
a change that erodes it, not a law of physics.
"""

import json
import math
from importlib.resources import files

import numpy as np
import pytest

import flexarm
from flexarm.analysis import case_criteria as cc
from flexarm.model.cases import (CASES, DEFAULT_CASE, GEARED_TWO_LINK_DRIVES, GEARED_TWO_LINK_TUBES, JointDrive, get_case,
                           joint_drives, torque_limits, tube_section)
from flexarm.cli import main
from flexarm.control.composite import PAPER_CONTROLLER_NAMES, from_paper
from flexarm.model.io import load_arm
from flexarm.control.trajectories import Maneuver

PAYLOAD = 24.75  # kg, section 4.2 of the paper
OMEGA0 = 20.0  # rad/s, the paper's ESO bandwidth
DT = 5e-4  # s, the paper's sampling time
FINAL = (math.pi / 3, math.pi / 4)
GRID = cc.theta2_grid(12)  # theta_2 over [0, 2 pi), includes 0 (the least stable configuration)


@pytest.fixture(scope="module")
def arm():
    return flexarm.cases.geared_two_link()


@pytest.fixture(scope="module")
def payload_arm(arm):
    return arm.with_payload_increase(PAYLOAD)


@pytest.fixture(scope="module")
def controllers(arm):
    # designed on the nominal arm, as in the paper
    return {name: from_paper(name, arm) for name in PAPER_CONTROLLER_NAMES}


@pytest.fixture(scope="module")
def envelope(arm):
    # the paper's 12 runs (3 controllers x omega = 2, 50 x nominal, payload), 6 s each
    speeds = [d.max_joint_speed for d in GEARED_TWO_LINK_DRIVES]
    return cc.maneuver_envelope(arm, torque_limits=torque_limits("geared_two_link"), speed_limits=speeds)


# ---------------------------------------------------------------- registry, parameters
def test_default_case_is_the_geared_arm():
    assert DEFAULT_CASE == "geared_two_link" and DEFAULT_CASE in CASES
    assert set(CASES) >= {"liu2018", "deluca_siciliano1991", "geared_two_link"}
    with pytest.raises(ValueError, match="geared_two_link"):
        get_case("no_such_case")


def test_keeps_liu2018_geometry_and_masses_with_stated_drives_and_tubes(arm):
    liu = flexarm.cases.liu2018()
    for a, b in zip(arm.links, liu.links):
        assert (a.length, a.density, a.tip_mass, a.tip_inertia) == (b.length, b.density, b.tip_mass, b.tip_inertia)
    assert arm.hub_inertia == (0.0, 0.0) and arm.damping_ratio == 0.01 and arm.modes == (2, 2)
    assert arm.mode_boundary == "payload"
    assert arm.rotor_inertia == tuple(d.rotor_inertia for d in GEARED_TWO_LINK_DRIVES)
    assert arm.gear_ratio == tuple(d.gear_ratio for d in GEARED_TWO_LINK_DRIVES)
    for link, (D, t) in zip(arm.links, GEARED_TWO_LINK_TUBES):
        rho_a, ei = tube_section(D, t)
        assert link.rigidity == ei
        assert rho_a == pytest.approx(link.density, rel=0.03)  # the bare tube: 10.26 and 7.88 kg/m
    heavy = get_case("geared_two_link", payload_increase=PAYLOAD, modes=4)
    assert [k.tip_mass for k in heavy.links] == [10.0 + PAYLOAD, 5.0 + PAYLOAD] and heavy.modes == (4, 4)


def test_elbow_drive_is_inertia_matched_and_shoulder_uses_the_largest_standard_ratio(arm):
    # the elbow's reflected inertia J_m N^2 = 25.6 kg m^2 against 23.7 kg m^2 of link 2 and payload about joint 2
    l2, rho2, m2 = arm.links[1].length, arm.links[1].density, arm.links[1].tip_mass
    load = rho2 * l2**3 / 3 + m2 * l2**2
    assert GEARED_TWO_LINK_DRIVES[1].reflected_inertia == pytest.approx(load, rel=0.1)
    assert arm.reflected_inertia() == pytest.approx((51.2, 25.6))
    # and the reflected inertia enters theta_2's own diagonal entry, not the shoulder inertia
    bare = arm.replace(rotor_inertia=None, gear_ratio=None)
    dM = arm.mass_matrix(arm.configuration([0.0, 0.7])) - bare.mass_matrix(arm.configuration([0.0, 0.7]))
    j1, j2 = arm.rotor_inertia
    n1, n2 = arm.gear_ratio
    np.testing.assert_allclose(dM[:2, :2], [[j1 * n1**2 + j2, j2 * n2], [j2 * n2, j2 * n2**2]], rtol=1e-10)


def test_tube_section_against_the_thin_wall_limit():
    # A -> pi D t, I -> pi D^3 t / 8 as t / D -> 0; exact for the solid bar limit too
    for t in (1e-3, 1e-4):
        rho_a, ei = tube_section(0.1, t, youngs_modulus=1.0, density=1.0)
        assert rho_a == pytest.approx(math.pi * (0.1 - t) * t, rel=1e-12)
        assert ei == pytest.approx(math.pi * 0.1**3 * t / 8, rel=3 * t / 0.1)
    assert tube_section(0.1, 0.05, 1.0, 1.0) == pytest.approx((math.pi * 0.1**2 / 4, math.pi * 0.1**4 / 64))
    with pytest.raises(ValueError, match="wall"):
        tube_section(0.05, 0.03)
    with pytest.raises(ValueError, match="outer_diameter"):
        tube_section(-0.05, 0.003)


def test_torque_limits_are_peak_motor_torque_times_ratio_times_efficiency():
    assert torque_limits("geared_two_link") == pytest.approx((28.6 * 160 * 0.7, 14.3 * 160 * 0.7))
    assert torque_limits("liu2018") is None and torque_limits("deluca_siciliano1991") is None
    assert joint_drives("liu2018") is None and joint_drives("geared_two_link") == GEARED_TWO_LINK_DRIVES
    with pytest.raises(ValueError, match="case"):
        torque_limits("no_such_case")
    d = GEARED_TWO_LINK_DRIVES[0]
    assert d.rated_joint_torque < d.peak_joint_torque and d.max_joint_speed == pytest.approx(3000 * 2 * math.pi / 60 / 160)
    with pytest.raises(ValueError, match="efficiency"):
        JointDrive(motor="m", rotor_inertia=1e-3, rated_torque=1, peak_torque=3, max_speed=300, gearbox="g",
                   gear_ratio=100, efficiency=1.2)
    with pytest.raises(ValueError, match="peak_torque"):
        JointDrive(motor="m", rotor_inertia=1e-3, rated_torque=3, peak_torque=1, max_speed=300, gearbox="g",
                   gear_ratio=100, efficiency=0.8)


def test_shipped_toml_equals_builtin(arm):
    back = load_arm(files("flexarm.model") / "data" / "geared_two_link.toml")
    assert back.links == arm.links and back.hub_inertia == arm.hub_inertia
    assert back.rotor_inertia == arm.rotor_inertia and back.gear_ratio == arm.gear_ratio
    assert back.damping_ratio == arm.damping_ratio and back.modes == arm.modes
    assert back.mode_boundary == arm.mode_boundary and back.gravity == arm.gravity


def test_cli_finds_the_case(capsys, arm):
    assert main(["analyze", "geared_two_link", "--json", "--resolution", "25"]) == 0
    report = json.loads(capsys.readouterr().out)
    mu = flexarm.perturbation_parameter(arm, resolution=25).mu
    assert report["perturbation_parameter"]["mu_s"] == pytest.approx(mu, rel=1e-9)
    assert report["parameters"]["arm"]["gear_ratio"] == [160.0, 160.0]
    assert main(["analyze", "geared_two_link", "--resolution", "13"]) == 0
    assert "reflected J_m N^2 [51.2, 25.6] kg m^2" in capsys.readouterr().out
    assert main(["analyze", "liu2018", "--resolution", "13"]) == 0
    assert "joint drives" not in capsys.readouterr().out


# ---------------------------------------------------------------- criterion: linear stability over theta_2
def test_three_loops_linearly_stable_over_theta2_nominal_and_payload(arm):
    # 36-point grid: least stable ADRC-NPD with the payload, Re = -0.278 1/s at theta_2 = 0; nominal: PD -1.45,
    # ADRC-PD -1.37, ADRC-NPD -1.05; payload: PD -0.61, ADRC-PD -0.99.  Continuous and sampled agree to 0.01.
    table = cc.linear_stability(arm, GRID, margins=False)
    assert len(table) == 3 * 2 * 2 * GRID.size
    summary = cc.stability_summary(table)
    assert summary["stable"].all()
    # regression pin: the least stable loop at -0.278 1/s (36-point grid); -0.2 leaves room for the coarser grid
    assert (summary["max_abscissa"] < -0.2).all(), summary
    # and liu2018 (no drives) with the same settings is not: its ADRC loops are unstable even in continuous time
    liu = cc.stability_summary(cc.linear_stability(flexarm.cases.liu2018(), [0.0], payload_increase=0.0,
                                                   controllers=["adrc-npd"], margins=False))
    assert not liu["stable"].any()


def test_loop_margins_at_the_least_stable_configuration(arm):
    # theta_2 = 0, ADRC-NPD with the payload: vector margins 0.26 / 0.21, phase margins 17.4 / 14.4 deg,
    # gain intervals (0.61, 2.5) / (0.74, 8.4) (continuous; sampled within 0.01)
    table = cc.linear_stability(arm, [0.0], controllers=["adrc-npd"], margins=True, points=400)
    worst = table[(table.plant == "payload")]
    # regression pins of the measured margins above, with room (docs/case_studies.md lists them as the case's
    # criterion 1; they are the default arm's values, not a textbook target)
    assert (worst[["sm_1", "sm_2"]].to_numpy() > 0.15).all()
    assert (worst[["pm_1", "pm_2"]].to_numpy() > 10.0).all()
    assert (worst[["gm_lower_1", "gm_lower_2"]].to_numpy() < 0.85).all()
    assert (worst[["gm_upper_1", "gm_upper_2"]].to_numpy() > 2.0).all()


def test_structural_damping_is_what_keeps_the_payload_loops_stable(arm):
    # with zeta = 0 a lightly damped 120 rad/s flexible mode of the payload plant goes unstable under ADRC
    # (Re = +0.23 / +0.37 1/s at theta_2 = 2.09); 0.5 % modal damping already suffices (docs/case_studies.md)
    undamped = flexarm.cases.geared_two_link(damping_ratio=0.0)
    s = cc.stability_summary(cc.linear_stability(undamped, [2 * math.pi / 3], controllers=["adrc-pd"], margins=False))
    assert s.set_index(["plant", "loop"]).loc[("payload", "sampled"), "max_abscissa"] > 0.0
    half = flexarm.cases.geared_two_link(damping_ratio=0.005)
    assert cc.stability_summary(cc.linear_stability(half, [2 * math.pi / 3], controllers=["adrc-pd"],
                                                    margins=False))["stable"].all()


def test_pd_derivative_gain_per_sample_is_small(arm, controllers):
    # K_D T / J_hf with J_hf = 1 / diag(N_thetatheta) (the inertia a joint sees at high frequency); liu2018: about 6,
    # above the limit 2 of a sampled derivative loop.  Here the reflected rotor inertia sets J_hf
    from flexarm.model.timescale import inverse_mass_blocks

    j_hf = 1.0 / np.diag(inverse_mass_blocks(arm, (0.0, 0.0)).N_tt)
    assert np.all(j_hf > 0.9 * np.array(arm.reflected_inertia()))
    ratio = np.array(controllers["pd"].torque_kd) * DT / j_hf
    assert np.all(ratio < 0.2)


# ---------------------------------------------------------------- criterion: RK4 resolves the design model
def test_free_frequencies_resolved_by_rk4_at_the_paper_step(arm, payload_arm):
    # highest free-joint frequency 987 rad/s at theta_2 = 0: omega dt = 0.494 (0.449 with the payload)
    r = cc.rk4_resolution(arm, cc.theta2_grid(24))
    assert r["resolved"] and r["omega_dt"] < 0.5
    assert r["highest_frequency"] == pytest.approx(arm.natural_frequencies((0.0, 0.0), "free").max(), rel=1e-6)
    assert cc.rk4_resolution(payload_arm, cc.theta2_grid(24))["omega_dt"] < r["omega_dt"]
    assert 1.0 / r["lowest_frequency"] == pytest.approx(from_paper("pd", arm, mu_resolution=13).mu, rel=1e-3)


def test_locked_frequencies_above_eso_bandwidth(arm, payload_arm):
    # lowest locked-joint frequency over theta_2: 39.1 rad/s nominal, 21.5 rad/s with the payload
    # (liu2018: 4.95 rad/s, inside the slow-loop and ESO bandwidths: its ADRC loops are unstable)
    # criterion: above the ESO bandwidth, with the payload too; nominal: regression pin of 39.1 rad/s (> 35)
    assert cc.rk4_resolution(arm, cc.theta2_grid(12))["lowest_locked_frequency"] > 1.75 * OMEGA0
    assert cc.rk4_resolution(payload_arm, cc.theta2_grid(12))["lowest_locked_frequency"] > OMEGA0
    assert cc.rk4_resolution(flexarm.cases.liu2018(), cc.theta2_grid(12))["lowest_locked_frequency"] < 0.5 * OMEGA0


def test_rk4_at_the_paper_step_matches_a_quarter_step(arm, controllers):
    # control period held at 0.5 ms: RK4's error at the paper's step is negligible next to the motion
    traj = Maneuver(final=FINAL, speed=(50.0, 50.0))
    coarse = flexarm.simulate(arm, controllers["pd"], traj, duration=2.0, dt=DT)
    fine = flexarm.simulate(arm, controllers["pd"], traj, duration=2.0, dt=DT / 4, control_every=4, save_every=4)
    np.testing.assert_allclose(coarse.t, fine.t, atol=1e-12)
    assert np.abs(coarse.theta - fine.theta).max() < 5e-6


# ---------------------------------------------------------------- criterion: the paper's maneuvers vs the limits
def test_slow_maneuvers_stay_within_drive_limits_and_small_deflections(envelope):
    # omega = 2: peak torques <= 0.88 of the limit (ADRC-NPD with the payload at the shoulder, 2822 of 3203 N m),
    # joint rates <= 0.73 of the speed limit, tip deflections <= 0.65 % of the link length
    slow = envelope[envelope.speed == 2.0]
    assert len(slow) == 6 and (slow.status == "finished").all()
    assert slow.within_torque.all() and slow.within_speed.all() and slow.small_deflection.all()
    assert (slow[["deflection_ratio_1", "deflection_ratio_2"]].to_numpy() < 0.01).all()  # regression pin (0.65 %)


def test_fast_maneuvers_exceed_the_drives_and_the_small_deflection_range(envelope):
    # omega = 50 (pi/3 in 63 ms): about 30 kN m at the shoulder (9-10x its limit), 3-5x the motor speed limit,
    # tip deflections 5.9-12 % of the link length: no geared drive of this arm can run them, and the model's
    # small-deflection kinematics no longer hold; the report states so (docs/case_studies.md)
    fast = envelope[envelope.speed == 50.0]
    assert len(fast) == 6 and (fast.status == "finished").all()
    assert not fast.within_torque.any() and not fast.within_speed.any() and not fast.small_deflection.any()
    assert (fast.torque_ratio_1 > 5.0).all()  # regression pin (9-10x)
    # yet far below what following the reference would take (M_11 a w^2 / 2 ~ 3.9e5 N m): the loops lag it
    assert (fast.peak_torque_1 < 300.0 * FINAL[0] * 50.0**2 / 2).all()


def test_nominal_runs_settle_and_payload_runs_stay_bounded(envelope):
    # the design works on the nominal arm: all 6 nominal runs settle (2 %) within 6 s, slowest PD at omega = 2
    # (3.20 / 3.46 s); with the payload (controllers designed on the nominal arm) every run stays bounded
    nominal = envelope[envelope.plant == "nominal"]
    # settled (finite) within the 6 s runs: the criterion; < 4.5 s: regression pin of the slowest (3.46 s)
    assert (nominal[["settling_time_1", "settling_time_2"]].to_numpy() < 4.5).all()
    payload = envelope[envelope.plant == "payload"]
    assert (payload.status == "finished").all()
    assert (payload[["deflection_ratio_1", "deflection_ratio_2"]].to_numpy() < 0.15).all()  # bounded: regression pin


def test_adrc_npd_short_run_settles_at_the_reference(arm, controllers):
    res = flexarm.simulate(arm, controllers["adrc-npd"], Maneuver(final=FINAL, speed=(2.0, 2.0)), duration=3.0, dt=DT)
    for joint in res.metrics():  # regression pins of 1.48 / 1.46 s and 0.26 / 1.91 % (docs/case_studies.md)
        assert joint["settling_time"] < 2.5 and joint["overshoot"] < 5.0
    # no steady-state error: the ESO estimates and cancels the (here vanishing) total disturbance at rest
    np.testing.assert_allclose(res.theta[-1], FINAL, atol=1e-3)
    assert np.abs(res.tip_deflection[-1]).max() < 1e-4


def test_case_criteria_input_checks(arm):
    with pytest.raises(TypeError, match="arm"):
        cc.linear_stability("geared_two_link")
    with pytest.raises(ValueError, match="controllers"):
        cc.linear_stability(arm, [0.0], controllers=["lqr"])
    with pytest.raises(ValueError, match="torque_limits"):
        cc.maneuver_envelope(arm, torque_limits=(1.0,))
    with pytest.raises(ValueError, match="deflection_limit"):
        cc.maneuver_envelope(arm, deflection_limit=1.5)
    with pytest.raises(ValueError, match="payload_increase"):
        cc.linear_stability(arm, [0.0], payload_increase=-1.0)
