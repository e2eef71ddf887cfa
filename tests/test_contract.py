"""The controller contract (flexarm.control.contract): compositions of parts, the generated compiled loop,
the plain-Python reference loop (and slow path), the registry, input checks, the numerical linearisation."""

import json
import subprocess
import sys
import warnings
from dataclasses import dataclass
from math import pi

import numba
import numpy as np
import pytest
from conftest import stiff_geared_arm

import flexarm
from flexarm.analysis.linearization import joint_loop_margins, linearize_closed_loop, linearize_sampled
from flexarm.control import _kernels as ck
from flexarm.control.composite import (ADRCFeedback, Controller, DeflectionRateTD, ExtendedStateObserver, JointPD,
                                 LQRFastLaw, MassDecoupling, NoDecoupling, NoFastLaw, NoPrefilter, SlowLaw,
                                 SlowPathWarning, TDPrefilter, build, from_paper)
from flexarm.model._kernels import WORK_ROWS
from flexarm.simulation._reference import simulate_reference
from flexarm.simulation.loop import _build_result, prepare, run_compiled

FAST = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(50.0, 50.0))


@pytest.fixture(scope="module")
def arm():
    return stiff_geared_arm()


def _compare(setup, tol=1e-9):
    status, _, _, _ = run_compiled(setup)
    assert status == 0
    comp = _build_result(setup, setup.n_saved)
    ref = simulate_reference(setup)
    n = comp.n_joints
    for name, c, r in (("x", np.hstack([comp.theta, comp.q]), ref["x"]), ("xd", np.hstack([comp.dtheta, comp.dq]), ref["xd"]),
                       ("tau_s", comp.tau_s, ref["tau_s"]), ("tau_f", comp.tau_f, ref["tau_f"]),
                       ("tau", comp.tau_applied, ref["tau"]), ("r", np.stack([comp.theta_d_hat, comp.dtheta_d_hat,
                                                                               comp.ddtheta_d_hat], -1), ref["td"])):
        if np.all(np.isnan(c)):
            continue
        err = np.abs(c - r).max() / max(1.0, np.abs(r).max())
        assert err < tol, (name, err)
    return comp, ref, n


@pytest.mark.parametrize("name", ["pd", "adrc-pd", "adrc-npd"])
def test_paper_schemes_are_compositions_of_the_builtin_parts(arm, name):
    c = from_paper(name, arm, mu_resolution=19)
    assert isinstance(c, Controller) and c.compiled
    roles = [(role, type(p)) for role, p in c.parts]
    if name == "pd":
        assert roles == [("prefilter", NoPrefilter), ("estimator", DeflectionRateTD), ("slow_law", JointPD),
                         ("decoupling", NoDecoupling), ("fast_law", LQRFastLaw)]
        assert c.slow_law.kp == c.torque_kp
    else:
        assert roles == [("prefilter", TDPrefilter), ("estimator", ExtendedStateObserver),
                         ("estimator", DeflectionRateTD), ("slow_law", ADRCFeedback), ("decoupling", MassDecoupling),
                         ("fast_law", LQRFastLaw)]
        assert c.slow_law.law == ("npd" if name == "adrc-npd" else "pd")
        assert c.estimator[0].omega0 == c.eso_omega0
    np.testing.assert_array_equal(c.fast_law.K_f, c.K_f)
    # the options map to parts: no fast loop, true deflection rates
    assert isinstance(from_paper(name, arm, fast=False, mu_resolution=19).fast_law, NoFastLaw)
    assert not any(isinstance(e, DeflectionRateTD) for e in from_paper(name, arm, rate_source="true",
                                                                         mu_resolution=19).estimator)
    # the registry builds the same controller
    b = build(name, arm, mu_resolution=19)
    assert type(b) is type(c) and b.describe() == c.describe()


def test_a_new_composition_of_builtin_parts_runs_compiled_and_equals_the_reference_loop(arm):
    # an ESO in front of a joint PD (torque), with the TD prefilter, no decoupling, no fast loop: a composition
    # that none of the paper's schemes uses; every saved signal of the compiled loop equals the Python loop's
    paper = from_paper("adrc-pd", arm, mu_resolution=19)
    ctrl = Controller(name="eso-pd", design_arm=arm, prefilter=paper.prefilter,
                      estimator=ExtendedStateObserver(omega0=(20.0, 25.0), extended_states=2),
                      slow_law=JointPD(kp=(60.0, 20.0), kd=(20.0, 6.0)))
    assert isinstance(ctrl.decoupling, NoDecoupling) and isinstance(ctrl.fast_law, NoFastLaw)
    setup = prepare(arm, ctrl, FAST, duration=0.3, actuators=flexarm.Actuators(torque_limit=30.0))
    comp, ref, n = _compare(setup)
    assert comp.eso.shape == (comp.t.size, 2, 4)
    np.testing.assert_allclose(comp.eso, ref["eso"], rtol=0, atol=1e-9 * np.abs(ref["eso"]).max())
    np.testing.assert_array_equal(comp.tau_f, 0.0)
    # the options were active: the torque limit was reached on both joints, the prefilter shaped the reference
    np.testing.assert_allclose(np.abs(comp.tau_applied).max(axis=0), 30.0)
    assert np.all(np.abs(comp.theta_d_hat - comp.theta_d).max(axis=0) > 0.1)


@numba.njit(cache=True)
def _copy_reference_allocating_k(k, t, bus):
    """NoPrefilter's step (``r = ref``), after allocating temporaries filled with NaN of the sizes of the loop's own
    scratch arrays (the bus fields, the plant step's and the design model's buffers, the delay ring), 16 of each at
    once (any freed chunk of the allocator's lists would be handed out)."""
    n, N = bus.ref.shape[0], bus.M.shape[0]
    for size in (n, 3 * n, N, N * N, 2 * N, 6 * N, WORK_ROWS * N, 64, 256, 1024):
        tmps = [np.full(size, np.nan) for _ in range(16)]
        tmps[0][0] = 1.0
    return ck.copy_reference_step_k(k, t, bus)


@dataclass(frozen=True, kw_only=True)
class _AllocatingNoPrefilter(NoPrefilter):
    compiled_step = staticmethod(_copy_reference_allocating_k)


def test_a_step_that_allocates_does_not_reach_the_loop_s_memory(arm):
    # the contract asks for allocation-free steps (speed); one that allocates must still give the same numbers: the
    # loop's scratch and bus arrays (one block, the design model's buffers and a delay ring among them) stay
    # allocated while it runs (numba frees an array after its last use, and the loop uses them through borrowed
    # views that hold no reference), so a temporary never lands on them.  The plain run is the paper's PD (its
    # loop compiled with the session; the same template and scratch block as every loop, and the cheapest
    # composition to compile a second time); the other differs only in a prefilter that allocates before the same
    # copy of the reference
    paper = from_paper("pd", arm, mu_resolution=19)
    assert paper.needs_design_model  # its fast law reads the design model's M and H (the design buffers in use)
    allocating = Controller(name="copy", design_arm=arm, prefilter=_AllocatingNoPrefilter(), estimator=paper.estimator,
                            slow_law=paper.slow_law, decoupling=paper.decoupling, fast_law=paper.fast_law)
    plain, allocating = (flexarm.simulate(arm, c, FAST, duration=0.1, sensors=flexarm.Sensors(delay=3),
                                          actuators=flexarm.Actuators(torque_limit=(40.0, 15.0)))
                         for c in (paper, allocating))
    for name in ("theta", "q", "dtheta", "dq", "tau_s", "tau_f", "tau_applied"):
        assert np.array_equal(getattr(plain, name), getattr(allocating, name)), name
    assert np.abs(plain.tau_f).max() > 0.0  # the fast law (and so the design model) acted
    assert np.abs(plain.tau_applied).max() > 1.0  # a run that moved


def test_loop_is_generated_once_per_composition_and_loaded_from_disk_in_another_process(arm):
    ctrl = from_paper("adrc-npd", arm, mu_resolution=19)
    setup = prepare(arm, ctrl, FAST, duration=0.2)
    status, _, _, _ = run_compiled(setup)
    assert status == 0
    here = _build_result(setup, setup.n_saved)
    # parameters are arrays, not code: another controller of the same composition uses the same loop
    other = prepare(arm, from_paper("adrc-pd", arm, eso_omega0=30.0, mu_resolution=19), FAST, duration=0.2)
    from flexarm.simulation.loop import compiled_loop_for

    assert compiled_loop_for(other) is compiled_loop_for(setup)
    code = f"""
import json, sys, numpy as np
sys.path.insert(0, {str(__import__('pathlib').Path(__file__).parent)!r})
from conftest import stiff_geared_arm
import flexarm
from math import pi
from flexarm.simulation.loop import prepare, run_compiled, compiled_loop_for, _build_result
arm = stiff_geared_arm()
ctrl = flexarm.controllers.from_paper("adrc-npd", arm, mu_resolution=19)
setup = prepare(arm, ctrl, flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(50.0, 50.0)), duration=0.2)
run_compiled(setup)
st = compiled_loop_for(setup).stats
res = _build_result(setup, setup.n_saved)
print(json.dumps({{"hits": sum(st.cache_hits.values()), "misses": sum(st.cache_misses.values()),
                  "theta": res.theta.tolist(), "tau": res.tau_applied.tolist()}}))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, check=True)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["hits"] == 1 and got["misses"] == 0
    # bit-identical across processes
    assert np.array_equal(np.array(got["theta"]), here.theta) and np.array_equal(np.array(got["tau"]), here.tau_applied)


def _python_only(part_cls):
    """A subclass of a built-in part without its compiled step (the slow path)."""
    return dataclass(frozen=True, kw_only=True)(type(f"{part_cls.__name__}Py", (part_cls,), {"compiled_step": None}))


def test_a_part_without_compiled_step_takes_the_slow_path_with_a_warning_and_the_same_results(arm):
    paper = from_paper("adrc-npd", arm, mu_resolution=19)
    slow_cls = _python_only(ADRCFeedback)
    slow = Controller(name="slow", design_arm=arm, prefilter=paper.prefilter, estimator=paper.estimator,
                      slow_law=slow_cls(**{k: getattr(paper.slow_law, k) for k in ("law", "kp", "kd", "alpha_p",
                                                                                     "delta_p", "alpha_d", "delta_d")}),
                      decoupling=paper.decoupling, fast_law=paper.fast_law)
    assert not slow.compiled
    with pytest.warns(SlowPathWarning, match="slow path"):
        a = flexarm.simulate(arm, slow, FAST, duration=0.05)
    b = flexarm.simulate(arm, paper, FAST, duration=0.05)
    np.testing.assert_allclose(a.theta, b.theta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.tau_s, b.tau_s, rtol=1e-9, atol=1e-9 * np.abs(b.tau_s).max())
    np.testing.assert_allclose(a.eso, b.eso, rtol=1e-9, atol=1e-9 * np.abs(b.eso).max())
    with pytest.raises(TypeError, match="no compiled step"):
        run_compiled(prepare(arm, slow, FAST, duration=0.01))


def test_a_failing_part_stops_the_run_with_its_message(arm):
    def refuse(k, t, bus):
        bus.v[:] = 0.0
        return k < 5

    @dataclass(frozen=True, kw_only=True)
    class Refuses(SlowLaw):
        python_step = staticmethod(refuse)
        failure = "the test law gave up"

        def arrays(self, ctx):
            return {}

    ctrl = Controller(name="refuses", design_arm=arm, slow_law=Refuses())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SlowPathWarning)
        with pytest.raises(flexarm.SimulationDiverged, match="slow law .*Refuses.* the test law gave up") as err:
            flexarm.simulate(arm, ctrl, FAST, duration=0.01)
    assert err.value.time == pytest.approx(5 * 5e-4)


@pytest.mark.parametrize("modes, links, ext", [(1, 1, 1), (1, 2, 3), (2, 1, 2)])
def test_small_arms_and_long_observers_run(modes, links, ext):
    # issue 13: 1 link x 1 mode, and 2 links x 1 mode with 3 extended ESO states, used to hang in the compiled loop
    L = flexarm.Link
    arm = flexarm.FlexibleArm([L(length=1.0, density=2.0, rigidity=2e4, tip_mass=1.0),
                               L(length=0.8, density=1.5, rigidity=1e4, tip_mass=0.5)][:links], modes=modes,
                              hub_inertia=[1.0, 0.5][:links])
    ctrl = from_paper("adrc-pd", arm, eso_extended_states=ext, mu_resolution=9, lqr_theta=(0.0,) * links,
)
    traj = flexarm.trajectories.Maneuver(final=(0.3,) * links, speed=(5.0,) * links)
    setup = prepare(arm, ctrl, traj, duration=0.2)
    comp, _, _ = _compare(setup)
    assert comp.eso.shape[2] == 2 + ext and np.all(np.isfinite(comp.theta))


def test_registry_builds_every_name_and_checks_parameters(arm):
    names = flexarm.controllers.controller_names()
    assert set(flexarm.controllers.PAPER_CONTROLLER_NAMES) <= set(names)
    assert set(flexarm.controllers.CONTROLLER_NAMES) <= set(names)
    with pytest.raises(ValueError, match="controller"):
        build("lqr-full-state-nope", arm)
    with pytest.raises(ValueError, match="unknown parameter.*gain"):
        build("adrc-pd", arm, gain=3)

    def builder(a, kp=10.0):
        return Controller(name="my-pd", design_arm=a, slow_law=JointPD(kp=kp, kd=1.0))

    flexarm.controllers.register("test-my-pd", builder, parameters=("kp",), description="test")
    try:
        c = build("test-my-pd", arm, kp=3.0)
        assert c.slow_law.kp == (3.0,)
        with pytest.raises(ValueError, match="already registered"):
            flexarm.controllers.register("test-my-pd", builder)
        with pytest.raises(ValueError, match="unknown parameter"):
            build("test-my-pd", arm, kd=1.0)
    finally:
        flexarm.controllers._REGISTRY.pop("test-my-pd")


@pytest.mark.parametrize("kwargs, exc, field", [
    (dict(fast="no"), TypeError, "fast"), (dict(boundary_layer_correction=1), TypeError, "boundary_layer_correction"),
    (dict(eso_omega0="20"), ValueError, "eso_omega0"), (dict(kp="6.25"), ValueError, "kp"),
    (dict(lqr_theta=[float("nan"), 0.0]), ValueError, "lqr_theta"), (dict(lqr_theta=[0.0]), ValueError, "lqr_theta"),
    (dict(initial_theta="0,0"), ValueError, "initial_theta"), (dict(mu="0.02"), ValueError, "mu"),
])
def test_bad_paper_settings_name_the_field(arm, kwargs, exc, field):
    with pytest.raises(exc, match=field):
        from_paper("adrc-pd", arm, mu_resolution=9, **kwargs)


def test_bad_simulate_inputs_name_the_argument(arm):
    ctrl = from_paper("pd", arm, mu_resolution=9)
    with pytest.raises(TypeError, match="arm must be a flexarm.FlexibleArm"):
        flexarm.simulate(None, ctrl, FAST, duration=0.1)
    with pytest.raises(TypeError, match="plant must be a flexarm.FlexibleArm.*liu2018"):
        flexarm.simulate(arm, ctrl, FAST, duration=0.1, plant="liu2018")
    with pytest.raises(TypeError, match="arm must be a flexarm.FlexibleArm"):
        from_paper("pd", "liu2018")


def test_bad_parts_and_compositions_are_refused(arm):
    with pytest.raises(TypeError, match="slow_law must be"):
        Controller(design_arm=arm, slow_law=NoPrefilter())
    with pytest.raises(TypeError, match="estimator\\[0\\]"):
        Controller(design_arm=arm, slow_law=JointPD(kp=1.0, kd=1.0), estimator=(JointPD(kp=1.0, kd=1.0),))
    with pytest.raises(ValueError, match="kp must have 2 entries"):
        Controller(design_arm=arm, slow_law=JointPD(kp=(1.0, 2.0, 3.0), kd=1.0))
    with pytest.raises(ValueError, match="gains must have shape"):
        Controller(design_arm=arm, slow_law=JointPD(kp=1.0, kd=1.0), fast_law=LQRFastLaw(gains=np.zeros((2, 3)), mu=0.1))
    with pytest.raises(TypeError, match="boundary_layer_correction must be True or False"):
        LQRFastLaw(gains=np.zeros((2, 4)), mu=0.1, boundary_layer_correction="yes")

    @dataclass(frozen=True, kw_only=True)
    class NotNumba(SlowLaw):
        compiled_step = staticmethod(lambda k, t, bus: True)

        def arrays(self, ctx):
            return {}

    with pytest.raises(TypeError, match="numba.njit"):
        run_compiled(prepare(arm, Controller(design_arm=arm, slow_law=NotNumba()), FAST, duration=0.01))

    @dataclass(frozen=True, kw_only=True)
    class BadArrays(SlowLaw):
        python_step = staticmethod(lambda k, t, bus, a: True)

        def arrays(self, ctx):
            return {"a": np.zeros(3, dtype=np.float32)}

    with pytest.raises(TypeError, match="float64 or int64"):
        prepare(arm, Controller(design_arm=arm, slow_law=BadArrays()), FAST, duration=0.01)


@pytest.mark.parametrize("name", ["pd", "adrc-pd", "adrc-npd"])
def test_numerical_linearisation_of_the_sampled_loop_equals_the_analytic_one(arm, name):
    ctrl = from_paper(name, arm, mu_resolution=19)
    th = (0.0, pi / 2)
    a = linearize_closed_loop(ctrl, th, sampled=True)
    b = linearize_sampled(ctrl, th)
    za, zb = np.linalg.eigvals(a.matrix), np.linalg.eigvals(b.matrix)
    za, zb = np.sort_complex(za[np.abs(za) > 1e-8]), np.sort_complex(zb[np.abs(zb) > 1e-8])
    # same nonzero spectrum (the ESO's triple pole splits by (round-off)^(1/3) in both)
    assert za.size == zb.size and np.abs(za - zb).max() < 1e-4
    assert b.spectral_abscissa == pytest.approx(a.spectral_abscissa, rel=1e-3)
    # and the same loop-at-a-time margins: the loop transfer at each actuator is realisation-independent
    ma = joint_loop_margins(ctrl, th, sampled=True, method="analytic")
    mb = joint_loop_margins(ctrl, th, sampled=True, method="numerical")
    for key in ("gm", "pm", "sm", "wgc"):
        np.testing.assert_allclose(getattr(mb, key), getattr(ma, key), rtol=1e-5)


def test_numerical_linearisation_of_a_new_composition_predicts_its_stability(arm):
    # a weak joint PD with the fast LQR (true deflection rates) on the stiff arm: the linearised sampled loop is
    # stable and a small initial joint error in the nonlinear simulation decays at its slowest rate
    ctrl = Controller(name="weak-pd", design_arm=arm, slow_law=JointPD(kp=(40.0, 8.0), kd=(12.0, 2.5)),
                      fast_law=from_paper("pd", arm, mu_resolution=19).fast_law)
    # true deflection rates (no rate TD: the fast law reads the loop's copy of the plant's rates), compiled as in
    # the Python loop; the loop of registered_weak_pd below, the same composition
    assert not any(isinstance(e, DeflectionRateTD) for e in ctrl.estimator)
    comp, _, _ = _compare(prepare(arm, ctrl, FAST, duration=0.1))
    assert np.abs(comp.tau_f).max() > 1.0  # the fast loop acted on the true rates
    th = np.array([0.0, pi / 2])
    lin = linearize_sampled(ctrl, th)
    assert lin.is_stable
    with pytest.raises(ValueError, match="sampled=True"):
        joint_loop_margins(ctrl, th, sampled=False)
    with pytest.raises(TypeError, match="paper's schemes"):  # a controller of another type
        linearize_closed_loop(ctrl, th, sampled=True)
    x0 = arm.configuration(th)
    x0[0] += 1e-4
    hold = flexarm.trajectories.Step(final=th, initial=th)
    res = flexarm.simulate(arm, ctrl, hold, duration=6.0, x0=x0)
    e = np.abs(res.theta[:, 0] - th[0])
    late = res.t > 3.0
    rate = np.polyfit(res.t[late], np.log(np.maximum.accumulate(e[late][::-1])[::-1]), 1)[0]
    slowest = max(lam.real for lam in lin.eigenvalues)
    assert slowest < 0 and rate == pytest.approx(slowest, rel=0.02)


@pytest.fixture
def registered_weak_pd():
    """A registered controller that is not one of the paper's (joint PD + the paper's fast LQR, true rates)."""
    def builder(arm, kp=(40.0, 8.0), kd=(12.0, 2.5)):
        return Controller(name="test-weak-pd", design_arm=arm, slow_law=JointPD(kp=kp, kd=kd),
                          fast_law=from_paper("pd", arm, rate_source="true", mu_resolution=19).fast_law)

    flexarm.controllers.register("test-weak-pd", builder, parameters=("kp", "kd"), description="test")
    yield "test-weak-pd"
    flexarm.controllers._REGISTRY.pop("test-weak-pd")


def test_cli_and_sweep_specs_accept_a_registered_controller(registered_weak_pd, tmp_path, capsys):
    from flexarm.cli import main
    from flexarm.experiments.sweep import worker
    from flexarm.experiments.sweep.spec import build_spec

    assert main(["simulate", "--case", "geared_two_link", "--controller", "test-weak-pd", "--duration", "0.2",
                 "--set", "kp=[50.0, 10.0]", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["controller"] == "test-weak-pd" and out["status"] == "ok"
    assert main(["analyze", "geared_two_link", "--controller", "test-weak-pd"]) == 0
    text = capsys.readouterr().out
    assert "sampled-data loop linearised from its parts" in text and "stable" in text
    assert main(["simulate", "--controller", "no-such-controller", "--duration", "0.2"]) == 2
    spec = build_spec(case="geared_two_link", controller=["adrc-pd", "test-weak-pd"], speed=[2.0], duration=0.5)
    cases = [c.params for c in spec.iter_cases()]
    assert sorted(c["controller"] for c in cases) == ["adrc-pd", "test-weak-pd"]
    for params in cases:
        _, ctrl, *_ = worker.build_case_inputs(spec.core(), params)
        assert ctrl.name == params["controller"]


def test_reproduction_runs_a_registered_controller_next_to_the_paper_s(registered_weak_pd, tmp_path):
    # the experiments stage (runs, linear analysis, claims); the report of added controllers, figures included,
    # is tests/test_builtin_controllers.py's
    from flexarm.experiments.reproduce import compute_reproduction, default_settings

    s = default_settings(True).replace(speed_grid=(2.0, 50.0), payload_levels=(0.0,), payload_speed_grid=(2.0,),
                                       duration=1.0)
    summary = compute_reproduction(tmp_path / "rep", settings=s, workers=1, progress=False, case="geared_two_link",
                                   controllers=("adrc-npd", "test-weak-pd"))
    assert summary["settings"]["controllers"] == ["adrc-npd", "test-weak-pd"]
    assert set(summary["counts"]["runs_by_controller"]) == {"adrc-npd", "test-weak-pd"}
    lin = [r for r in summary["design"]["linear_stability"]["rows"] if r["controller"] == "test-weak-pd"]
    assert lin and all(r["loop"].startswith("sampled") for r in lin)
    # claims on schemes that did not run are not evaluated; the others are judged
    verdicts = {c["id"]: c["verdict"] for c in summary["claims"]}
    assert verdicts["4.2a"] == "not evaluated"  # compares ADRC-PD and ADRC-NPD with PD: neither PD nor ADRC-PD ran
    assert any(v != "not evaluated" for v in verdicts.values())
    assert (tmp_path / "rep" / "runs.csv").is_file() and not (tmp_path / "rep" / "report.html").exists()
