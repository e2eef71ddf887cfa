# %% [markdown]
# # Compare the three controllers
#
# PD, ADRC-PD and ADRC-NPD with the paper's settings on the same short maneuver (omega = 2 rad/s),
# with the payload increase of section 4.2 on the plant (the controllers keep the nominal model).
# Every run that diverges is reported with its time; its metrics are not compared.

# %%
from math import pi
from pathlib import Path

import flexarm

HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()
arm = flexarm.load_arm(HERE / "two_link_arm.toml")
plant = arm.with_payload_increase(24.75)
traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))

# %%
rows = []
for name in ("pd", "adrc-pd", "adrc-npd"):
    ctrl = flexarm.controllers.from_paper(name, arm)
    try:
        res = flexarm.simulate(arm, ctrl, traj, duration=1.0, plant=plant)
        m = res.metrics()
        rows.append((name, "ok", m[0]["rms_error"], m[1]["rms_error"], max(x["peak_deflection"] for x in m)))
    except flexarm.SimulationDiverged as exc:
        rows.append((name, f"diverged at t = {exc.time:.4g} s", float("nan"), float("nan"), float("nan")))

# %%
print(f"{'controller':<10} {'status':<26} {'RMS e1 [rad]':>13} {'RMS e2 [rad]':>13} {'peak defl. [m]':>15}")
for name, status, e1, e2, w in rows:
    print(f"{name:<10} {status:<26} {e1:>13.4g} {e2:>13.4g} {w:>15.4g}")
