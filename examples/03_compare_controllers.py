# %% [markdown]
# # Compare the three controllers
#
# PD, ADRC-PD and ADRC-NPD with the paper's settings on the same maneuver (omega = 2 rad/s), on
# flexarm's default arm and on liu2018 (the substitute for the paper's lost Table 1), with the payload
# increase of section 4.2 on the plant (the controllers keep the nominal model).  Every run that
# diverges is reported with its time; its metrics are not compared.

# %%
from math import pi

import flexarm

traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))

# %%
rows = []
for case in (flexarm.cases.DEFAULT_CASE, "liu2018"):
    arm = flexarm.cases.get_case(case)
    plant = arm.with_payload_increase(24.75)
    for name in ("pd", "adrc-pd", "adrc-npd"):
        ctrl = flexarm.controllers.from_paper(name, arm)
        try:
            res = flexarm.simulate(arm, ctrl, traj, duration=4.0, plant=plant)
            m = res.metrics()
            rows.append((case, name, "ok", m[0]["rms_error"], m[1]["rms_error"], max(x["peak_deflection"] for x in m)))
        except flexarm.SimulationDiverged as exc:
            rows.append((case, name, f"diverged at t = {exc.time:.4g} s", float("nan"), float("nan"), float("nan")))

# %%
print(f"{'arm':<16} {'controller':<10} {'status':<26} {'RMS e1 [rad]':>13} {'RMS e2 [rad]':>13} {'peak defl. [m]':>15}")
for case, name, status, e1, e2, w in rows:
    print(f"{case:<16} {name:<10} {status:<26} {e1:>13.4g} {e2:>13.4g} {w:>15.4g}")
