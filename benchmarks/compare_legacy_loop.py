"""Compare the contract's generated loop with the legacy hand-written loop (``legacy_loop.py``) on the existing cases.

The cases are those of the comparison tests (tests/test_simulation.py, test_sensing.py,
test_actuation.py): the paper's three schemes on liu2018 and on the stiff geared test arm, with
the options (Euler ESO, true rates, control every 2 steps, a plant with more modes and payload),
every sensor and actuator model at once, the LQR schedule, ``eso_input="commanded"``, no fast
loop, no BLC, 3 extended ESO states.  Prints, per case, the largest difference of the states
(theta, q, their rates) and torques (tau_s, tau_f, applied) relative to max(1, |legacy|), and the
ESO states; the contract requires <= 1e-12.

    python benchmarks/compare_legacy_loop.py
"""

from __future__ import annotations

import sys
from math import pi
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import legacy_loop as legacy  # noqa: E402
from conftest import stiff_geared_arm  # noqa: E402

import flexarm  # noqa: E402
from flexarm.control.composite import from_paper  # noqa: E402
from flexarm.simulation.actuation import Actuators  # noqa: E402
from flexarm.simulation.loop import prepare, run_compiled  # noqa: E402
from flexarm.simulation.sensing import Sensors  # noqa: E402


def cases():
    liu = flexarm.cases.liu2018()
    geared = stiff_geared_arm()
    fast = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(50.0, 50.0))
    slow = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(10.0, 10.0))
    for name in ("pd", "adrc-pd", "adrc-npd"):
        yield f"liu2018 {name}", liu, from_paper(name, liu, mu_resolution=19), fast, dict(
            duration=0.002 if name == "pd" else 0.1)
    yield "liu2018 adrc-npd euler/true/ctrl2/plant 3 modes", liu, from_paper(
        "adrc-npd", liu, eso_discretization="euler", rate_source="true", mu_resolution=19), slow, dict(
        duration=0.01, plant=flexarm.cases.liu2018(payload_increase=5.0, modes=3), control_every=2, save_every=2)
    sens = Sensors(encoder_counts=2048, angle_noise=1e-4, deflection_noise=1e-5, delay=1, seed=5)
    act = Actuators(torque_limit=(40.0, 15.0), torque_rate_limit=2e4)
    plant = stiff_geared_arm(modes=2).with_payload_increase(0.5)
    for name in ("pd", "adrc-pd", "adrc-npd"):
        yield f"stiff geared {name} sensors+actuators+schedule", geared, from_paper(
            name, geared, lqr_schedule=12, mu_resolution=19), fast, dict(
            duration=0.3, plant=plant, control_every=2, sensors=sens, actuators=act)
    for label, kw in (("commanded ESO input", dict(eso_input="commanded")), ("no fast loop", dict(fast=False)),
                      ("no BLC", dict(boundary_layer_correction=False))):
        yield f"stiff geared adrc-pd {label}", geared, from_paper("adrc-pd", geared, mu_resolution=19, **kw), fast, dict(
            duration=2.0, actuators=Actuators(torque_limit=10.0))
    # (3 extended states on the stiff geared arm, 1 mode per link, hangs the legacy loop: issue 13; on liu2018 it runs)
    yield "liu2018 adrc-pd 3 extended states", liu, from_paper("adrc-pd", liu, eso_extended_states=3,
                                                               mu_resolution=19), fast, dict(duration=0.1)
    yield "geared_two_link adrc-npd 6 s maneuver", flexarm.cases.geared_two_link(), from_paper(
        "adrc-npd", flexarm.cases.geared_two_link(), mu_resolution=19), flexarm.trajectories.Maneuver(
        final=(pi / 3, pi / 4), speed=(2.0, 2.0)), dict(duration=6.0)


def main():
    worst = 0.0
    print(f"{'case':<58}{'status':>8}{'states':>12}{'torques':>12}{'eso':>12}")
    for label, arm, ctrl, traj, kw in cases():
        new = prepare(arm, ctrl, traj, **kw)
        old = legacy.prepare(arm, ctrl, traj, **kw)
        st_new, step_new, _, _ = run_compiled(new)
        st_old, step_old, outs = legacy.run_legacy(old)
        rows = (min(step_new, step_old) - 1) // new.save_every + 1 if st_old else new.n_saved

        def rel(a, b):
            return float(np.abs(a[:rows] - b[:rows]).max() / max(1.0, np.abs(b[:rows]).max()))

        d_state = max(rel(new.output("out_x"), outs["out_x"]), rel(new.output("out_xd"), outs["out_xd"]))
        d_tau = max(rel(new.output(k), outs[k]) for k in ("out_taus", "out_tauf", "out_tau"))
        d_eso = float("nan")
        if ctrl.uses_adrc:
            eso = new.arg("sig_out")[0].reshape(outs["out_eso"].shape)
            d_eso = rel(eso, outs["out_eso"])
        same = (st_new == 0) == (st_old == 0)
        worst = max(worst, d_state, d_tau, 0.0 if np.isnan(d_eso) else d_eso)
        status = "ok" if st_old == 0 else f"div@{step_old}"
        print(f"{label:<58}{status + ('' if same else '!'):>8}{d_state:>12.3g}{d_tau:>12.3g}{d_eso:>12.3g}")
    print(f"largest relative difference: {worst:.3g} ({'<= 1e-12: same results' if worst <= 1e-12 else 'ABOVE 1e-12'})")
    return 0 if worst <= 1e-12 else 1


if __name__ == "__main__":
    sys.exit(main())
