# %% [markdown]
# # Build an arm from a TOML file and analyse it
#
# The arm in `two_link_arm.toml` is flexarm's `liu2018` case study.  The analysis gives the
# clamped-mass mode frequencies of each link, the natural frequencies of the whole arm with the
# joints free and locked, and the perturbation parameter mu of Eq. (2) of Liu, Liu & Meng (2018).

# %%
from pathlib import Path

import numpy as np

import flexarm
from flexarm.analysis.summary import analyze_arm, format_analysis

HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()
arm = flexarm.load_arm(HERE / "two_link_arm.toml")
print(arm)

# %% The mode frequencies of each link (rad/s)
for i, f in enumerate(arm.mode_frequencies(), start=1):
    print(f"link {i}: {np.round(f, 2)} rad/s")

# %% Perturbation parameter and natural frequencies
pp = flexarm.perturbation_parameter(arm)
print(f"mu = {pp.mu:.4f} s (the paper: 0.0167 s), smallest free natural frequency "
      f"{pp.omega_min:.2f} rad/s at theta = {np.round(pp.theta, 3)} rad (the paper: 59.81 rad/s)")
straight = np.zeros(arm.n_joints)
print("joints free:  ", np.round(arm.natural_frequencies(straight, "free"), 2), "rad/s")
print("joints locked:", np.round(arm.natural_frequencies(straight, "locked"), 2), "rad/s")

# %% The whole analysis report (the same as `flexarm analyze examples/two_link_arm.toml`)
print(format_analysis(analyze_arm(arm)))
