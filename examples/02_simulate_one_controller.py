# %% [markdown]
# # Simulate one controller
#
# ADRC-NPD (section 3 of the paper, settings of section 4.1) on flexarm's default arm
# (`flexarm.cases.DEFAULT_CASE`, geared_two_link), following the paper's maneuver to (pi/3, pi/4) rad
# at omega = 2 rad/s.  The run is kept short so the example finishes in seconds.  A closed loop can
# diverge (on liu2018, flexarm's substitute for the paper's lost Table 1, the paper's settings are
# unstable): `simulate` then raises `SimulationDiverged`, whose `.partial` holds the result up to the
# divergence.

# %%
from math import pi

import flexarm

arm = flexarm.cases.get_case(flexarm.cases.DEFAULT_CASE)
ctrl = flexarm.controllers.from_paper("adrc-npd", arm)
traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))
print(f"controller {ctrl.name}: kp = {ctrl.kp}, kd = {ctrl.kd}, ESO omega_0 = {ctrl.eso_omega0}, mu = {ctrl.mu:.4f} s")

# %% Simulate 4 s at the paper's 0.5 ms step
try:
    res = flexarm.simulate(arm, ctrl, traj, duration=4.0, dt=5e-4)
    diverged = None
except flexarm.SimulationDiverged as exc:
    res, diverged = exc.partial, exc
print(res)

# %% Metrics; a run that diverged has none (its record stops at the divergence)
if diverged is not None:
    print(f"DIVERGED at t = {diverged.time:.4g} s: {diverged}")
else:
    # settling time is NaN while the response is still outside the 2 % band at the end of the record
    for m in res.metrics():
        print(f"joint {m['joint']}: overshoot {m['overshoot']:.3g} %, settling time {m['settling_time']:.3g} s, "
              f"RMS error {m['rms_error']:.3g} rad, peak tip deflection {m['peak_deflection']:.3g} m")

# %% Save the time series (NetCDF, readable with flexarm.load_result)
res.save("adrc-npd.nc")
print("saved adrc-npd.nc with", flexarm.load_result("adrc-npd.nc").n_samples, "samples")
