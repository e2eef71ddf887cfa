"""Built-in case studies: registry, and the geared_two_link case (docs/case_studies.md).

The geared_two_link numbers quoted in the comments were measured with flexarm
(scripts under /tmp/case_search/ at the time the case was designed).
"""

import json
import math
from importlib.resources import files

import numpy as np
import pytest

import flexarm
from flexarm.model.cases import CASES, get_case
from flexarm.cli import main
from flexarm.control.composite import CONTROLLER_NAMES, from_paper
from flexarm.model.io import load_arm
from flexarm.analysis.linearization import linearize_closed_loop
from flexarm.control.trajectories import Maneuver

PAYLOAD = 24.75  # kg, section 4.2 of the paper
OMEGA0 = 20.0  # rad/s, the paper's ESO bandwidth
DT = 5e-4  # s, the paper's sampling time
FINAL = (math.pi / 3, math.pi / 4)
THETA2_GRID = np.linspace(0.0, math.pi, 9)  # M depends on theta_2 only, symmetric about pi


@pytest.fixture(scope="module")
def arm():
    return flexarm.cases.geared_two_link()


@pytest.fixture(scope="module")
def payload_arm(arm):
    return arm.with_payload_increase(PAYLOAD)


@pytest.fixture(scope="module")
def controllers(arm):
    # designed on the nominal arm, as in the paper
    return {name: from_paper(name, arm) for name in CONTROLLER_NAMES}


# ---------------------------------------------------------------- registry
def test_registered_and_built_by_name(arm):
    assert set(CASES) >= {"liu2018", "deluca_siciliano1991", "geared_two_link"}
    built = get_case("geared_two_link")
    assert built.links == arm.links and built.hub_inertia == (10.0, 25.6)
    assert built.damping_ratio == 0.01 and built.modes == (2, 2) and built.mode_boundary == "payload"
    # geometry and masses of liu2018, other stiffness
    liu = flexarm.cases.liu2018()
    for a, b in zip(arm.links, liu.links):
        assert (a.length, a.density, a.tip_mass) == (b.length, b.density, b.tip_mass)
    assert [k.rigidity for k in arm.links] == [4.22e5, 6.35e4]
    heavy = get_case("geared_two_link", payload_increase=PAYLOAD, modes=4)
    assert [k.tip_mass for k in heavy.links] == [10.0 + PAYLOAD, 5.0 + PAYLOAD] and heavy.modes == (4, 4)
    with pytest.raises(ValueError, match="geared_two_link"):
        get_case("no_such_case")


def test_shipped_toml_equals_builtin(arm):
    back = load_arm(files("flexarm.model") / "data" / "geared_two_link.toml")
    assert back.links == arm.links and back.hub_inertia == arm.hub_inertia
    assert back.damping_ratio == arm.damping_ratio and back.modes == arm.modes
    assert back.mode_boundary == arm.mode_boundary and back.gravity == arm.gravity


def test_cli_finds_the_case(capsys):
    assert main(["analyze", "geared_two_link", "--json", "--resolution", "25"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["perturbation_parameter"]["mu_s"] == pytest.approx(0.00957, abs=5e-5)


# ---------------------------------------------------------------- time-scale separation
def _extreme_frequencies(a, joints):
    f = np.array([a.natural_frequencies((0.0, t2), joints) for t2 in THETA2_GRID])
    return f[:, 0].min(), f[:, -1].max()


def test_locked_frequencies_above_eso_bandwidth(arm, payload_arm):
    # lowest locked-joint frequency over theta_2: 38.2 rad/s nominal, 21.9 rad/s with the payload
    # (liu2018: 4.95 rad/s, inside the slow-loop and ESO bandwidths: its ADRC loops are unstable)
    low, _ = _extreme_frequencies(arm, "locked")
    low_payload, _ = _extreme_frequencies(payload_arm, "locked")
    assert low > 1.75 * OMEGA0
    assert low_payload > OMEGA0
    low_liu, _ = _extreme_frequencies(flexarm.cases.liu2018(), "locked")
    assert low_liu < 0.5 * OMEGA0 < low


def test_free_frequencies_resolved_by_rk4_at_the_paper_step(arm):
    # highest free-joint frequency 914 rad/s: omega dt = 0.46 at 0.5 ms
    low, high = _extreme_frequencies(arm, "free")
    assert high * DT < 0.5
    assert 1.0 / low == pytest.approx(from_paper("pd", arm, mu_resolution=13).mu, rel=1e-6)


def test_pd_derivative_gain_per_sample_is_small(arm, controllers):
    # K_D T / J_hf with J_hf = 1 / diag(N_thetatheta): 0.066, 0.077 (liu2018: about 6, above the limit 2)
    from flexarm.model.timescale import inverse_mass_blocks

    j_hf = 1.0 / np.diag(inverse_mass_blocks(arm, (0.0, 0.0)).N_tt)
    ratio = np.array(controllers["pd"].torque_kd) * DT / j_hf
    assert np.all(ratio < 0.2)


# ---------------------------------------------------------------- criterion 1: linear stability
@pytest.mark.parametrize("theta2", [0.0, math.pi / 2, math.pi])
@pytest.mark.parametrize("payload", [False, True], ids=["nominal", "payload"])
@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_linear_closed_loop_stable(arm, payload_arm, controllers, name, payload, theta2):
    # least stable (spectral abscissa, 1/s) over theta_2 in {0, pi/4, ..., pi}: pd -1.34 / -0.57 (payload),
    # adrc-pd -2.45 / -1.10, adrc-npd -2.69 / -0.31; continuous and sampled agree to 0.03
    plant = payload_arm if payload else arm
    for sampled in (False, True):
        lin = linearize_closed_loop(controllers[name], (0.0, theta2), plant=plant, sampled=sampled, dt=DT)
        assert lin.spectral_abscissa < -0.1, (name, payload, theta2, sampled, lin.table()[:2])


def test_flexible_modes_keep_structural_damping_margin(arm, controllers):
    # flexible eigenvalues (|lambda| > 50 rad/s) keep most of the 1 % structural damping: Re <= -4.2 1/s
    for name, ctrl in controllers.items():
        for theta2 in (0.0, math.pi / 2):
            lam = linearize_closed_loop(ctrl, (0.0, theta2), sampled=True, dt=DT).eigenvalues
            assert lam[np.abs(lam) > 50.0].real.max() < -2.0, name


# ---------------------------------------------------------------- criteria 2 and 3: nonlinear runs
def test_adrc_npd_short_run_settles(arm, controllers):
    # 1.49 s / 1.78 s, overshoot 0.09 % / 2.99 %
    res = flexarm.simulate(arm, controllers["adrc-npd"], Maneuver(final=FINAL, speed=(2.0, 2.0)), duration=3.0, dt=DT)
    m = res.metrics()
    for joint in m:
        assert joint["settling_time"] < 2.5 and joint["overshoot"] < 5.0
    np.testing.assert_allclose(res.theta[-1], FINAL, atol=1e-3)
    assert np.abs(res.tip_deflection[-1]).max() < 1e-4


@pytest.mark.parametrize("speed", [2.0, 50.0])
@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_nominal_runs_settle_within_6_s(arm, controllers, name, speed):
    # slowest: pd at omega = 2, 3.32 s / 3.60 s
    m = flexarm.simulate(arm, controllers[name], Maneuver(final=FINAL, speed=(speed, speed)), duration=6.0, dt=DT).metrics()
    for joint in m:
        assert joint["settling_time"] < 4.5, (name, speed, m)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_payload_runs_stay_bounded(arm, payload_arm, controllers, name):
    # designed on the nominal arm; all stay bounded, ADRC-PD settles (3.27 s / 3.95 s), PD and ADRC-NPD
    # are within 9 % of the amplitude at 6 s and settle at about 7 s (docs/case_studies.md)
    res = flexarm.simulate(arm, controllers[name], Maneuver(final=FINAL, speed=(2.0, 2.0)), duration=6.0, dt=DT,
                           plant=payload_arm)
    err = np.abs(res.theta[-1] - FINAL) / np.array(FINAL)
    assert np.all(err < 0.1)
    if name == "adrc-pd":
        assert all(joint["settling_time"] < 4.5 for joint in res.metrics())


def test_rk4_at_the_paper_step_matches_a_quarter_step(arm, controllers):
    # control period held at 0.5 ms; over all 12 section-4 runs the largest angle difference is 3.6e-7 rad
    traj = Maneuver(final=FINAL, speed=(50.0, 50.0))
    coarse = flexarm.simulate(arm, controllers["pd"], traj, duration=2.0, dt=DT)
    fine = flexarm.simulate(arm, controllers["pd"], traj, duration=2.0, dt=DT / 4, control_every=4, save_every=4)
    np.testing.assert_allclose(coarse.t, fine.t, atol=1e-12)
    assert np.abs(coarse.theta - fine.theta).max() < 5e-6
