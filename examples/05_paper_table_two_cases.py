"""The paper's performance table (sections 4.2, 4.3) on liu2018 and on geared_two_link.

Overshoot and 2 % settling time of both joints for the three controllers at omega = 2 and 50 rad/s,
with and without the +24.75 kg payload increase (controllers designed on the nominal arm), next to
the numbers the paper prints.  On liu2018 (the substitute for the lost Table 1) every loop with the
paper's settings is unstable and the runs diverge; geared_two_link is flexarm's well-separated arm.

    python examples/05_paper_table_two_cases.py
"""

# %%
from math import pi

import flexarm
from flexarm.control.composite import from_paper

PAPER = {  # (omega, controller): overshoot theta1, theta2 [%], settling theta1, theta2 [s]
    (2.0, "pd"): (8.76, 13.20, 2.99, 3.17), (2.0, "adrc-pd"): (4.75, 4.82, 2.49, 2.29),
    (2.0, "adrc-npd"): (4.74, 3.54, 2.05, 1.79), (50.0, "pd"): (11.25, 22.08, 2.14, 2.35),
    (50.0, "adrc-npd"): (3.60, 7.24, 0.94, 0.74),
}

# %%
for case in ("liu2018", "geared_two_link"):
    arm = flexarm.cases.get_case(case)
    controllers = {name: from_paper(name, arm) for name in flexarm.controllers.PAPER_CONTROLLER_NAMES}
    print(f"\n{case}")
    for omega in (2.0, 50.0):
        for payload in (0.0, 24.75):
            plant = arm.with_payload_increase(payload) if payload else arm
            traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(omega, omega))
            for name, ctrl in controllers.items():
                try:
                    m = flexarm.simulate(arm, ctrl, traj, duration=6.0, plant=plant).metrics()
                    ours = (f"{m[0]['overshoot']:6.2f} /{m[1]['overshoot']:6.2f} %  "
                            f"{m[0]['settling_time']:5.2f} /{m[1]['settling_time']:5.2f} s")
                except flexarm.SimulationDiverged as exc:
                    ours = f"diverged at t = {exc.time:.4f} s"
                paper = PAPER.get((omega, name)) if payload == 0.0 else None
                ref = "" if paper is None else "   paper {:.2f} / {:.2f} %  {:.2f} / {:.2f} s".format(*paper)
                print(f"  omega {omega:4.0f}  +{payload:5.2f} kg  {name:9s} {ours:40s}{ref}")
