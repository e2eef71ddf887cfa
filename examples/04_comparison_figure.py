# %% [markdown]
# # One figure: the layout of the paper's Figs. 4-7
#
# theta_1, theta_2 with the desired trajectory and the tip deflections of both links, one line
# per controller (`flexarm.report.plotting.plot_comparison`), written to `comparison.png`.  A run that
# diverges is drawn up to the divergence and labelled so.

# %%
from math import pi

import matplotlib

matplotlib.use("Agg")

import flexarm  # noqa: E402
from flexarm.report.plotting import plot_comparison  # noqa: E402

arm = flexarm.cases.get_case(flexarm.cases.DEFAULT_CASE)  # geared_two_link
traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(10.0, 10.0))

# %%
results = {}
for name in ("pd", "adrc-pd", "adrc-npd"):
    ctrl = flexarm.controllers.from_paper(name, arm)
    try:
        results[name] = flexarm.simulate(arm, ctrl, traj, duration=3.0, save_every=2)
    except flexarm.SimulationDiverged as exc:
        results[f"{name} (diverged at t = {exc.time:.3g} s)"] = exc.partial
        print(f"{name}: diverged at t = {exc.time:.4g} s")
for name, res in results.items():
    if "diverged" not in name:
        print(f"{name}: theta(3 s) = {res.theta[-1, 0]:.4f}, {res.theta[-1, 1]:.4f} rad")

# %%
fig = plot_comparison(results)
for ax in fig.axes[2:]:                       # keep the deflection axes readable if a run blew up
    finite = [abs(r.tip_deflection).max() for k, r in results.items() if "diverged" not in k]
    if finite:
        ax.set_ylim(-1.2 * max(finite), 1.2 * max(finite))
fig.suptitle(f"{flexarm.cases.DEFAULT_CASE}, omega = 10 rad/s, first 3 s")
fig.savefig("comparison.png", dpi=120)
print("wrote comparison.png")
