"""Non-ideal hardware on geared_two_link: encoder, noise, delay, torque limit and observer wind-up.

    python examples/06_non_ideal_hardware.py
"""

# %%
from math import pi

import flexarm
from flexarm.control.composite import from_paper

arm = flexarm.cases.geared_two_link()
traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))


def show(label, res):
    m = res.metrics()
    print(f"{label:44s} overshoot {m[0]['overshoot']:6.2f} /{m[1]['overshoot']:6.2f} %   "
          f"settling {m[0]['settling_time']:5.2f} /{m[1]['settling_time']:5.2f} s   "
          f"peak torque {m[0]['peak_torque']:8.1f} /{m[1]['peak_torque']:7.1f} N m")


# %% sensors: ideal, then a 4096-count encoder with angle and strain-gauge noise, then a delay
ctrl = from_paper("adrc-npd", arm)
show("ideal", flexarm.simulate(arm, ctrl, traj, duration=6.0))
sens = flexarm.Sensors(encoder_counts=4096, angle_noise=1e-4, deflection_noise=1e-5, seed=1)
show("encoder 4096 + noise", flexarm.simulate(arm, ctrl, traj, duration=6.0, sensors=sens))
show("1 ms control period (control_every=2)", flexarm.simulate(arm, ctrl, traj, duration=6.0, control_every=2))

# %% actuators: a torque limit well below what the maneuver asks for, ESO fed applied vs commanded torque
peak = max(m["peak_torque"] for m in flexarm.simulate(arm, ctrl, traj, duration=6.0).metrics())
limit = flexarm.Actuators(torque_limit=0.3 * peak)
for eso_input in ("applied", "commanded"):
    c = from_paper("adrc-npd", arm, eso_input=eso_input)
    try:
        show(f"torque limit {0.3 * peak:.0f} N m, ESO fed {eso_input}",
             flexarm.simulate(arm, c, traj, duration=6.0, actuators=limit))
    except flexarm.SimulationDiverged as exc:
        print(f"torque limit, ESO fed {eso_input}: diverged at t = {exc.time:.3f} s")
