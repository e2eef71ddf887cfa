# %% [markdown]
# # A controller part of your own, compiled, without touching flexarm
#
# A controller in flexarm is a composition of parts (`docs/controllers.md`): prefilter ->
# estimator(s) -> slow law -> decoupling -> fast law.  Here we write a new **prefilter** -- a
# critically damped second-order low-pass on the reference,
#
#     r'' = omega^2 (theta_d - r) - 2 zeta omega r',
#
# discretised exactly (zero-order hold over the control period), whose states give the shaped
# angle and rate and whose right-hand side gives the acceleration -- and put it in front of the
# paper's ADRC-NPD in place of its tracking differentiators.  The part is a frozen dataclass with
# `arrays(ctx)` (its arrays for a run) and a `numba.njit` step `step(k, t, bus, *arrays) -> bool`;
# flexarm generates the closed loop around it and compiles it (cached on disk, so the second run
# of this script starts at once).  The same part without a compiled step runs through the
# plain-Python reference loop: the slow path, for prototyping, with a `SlowPathWarning`.

# %%
import warnings
from dataclasses import dataclass
from math import pi

import numba
import numpy as np
import scipy.linalg

import flexarm
from flexarm.control.composite import Controller, Prefilter, SlowPathWarning


@numba.njit(cache=True)
def lowpass_step(k, t, bus, Phi, Gamma, coef, state):
    """x_k = Phi x_{k-1} + Gamma theta_d,k per joint; r = [x1, x2, omega^2 (theta_d - x1) - 2 zeta omega x2]."""
    ref = bus.ref
    r = bus.r
    for i in range(ref.shape[0]):
        u = ref[i, 0]
        x1 = state[i, 0]
        x2 = state[i, 1]
        state[i, 0] = Phi[i, 0, 0] * x1 + Phi[i, 0, 1] * x2 + Gamma[i, 0] * u
        state[i, 1] = Phi[i, 1, 0] * x1 + Phi[i, 1, 1] * x2 + Gamma[i, 1] * u
        r[i, 0] = state[i, 0]
        r[i, 1] = state[i, 1]
        r[i, 2] = coef[i, 0] * (u - state[i, 0]) - coef[i, 1] * state[i, 1]
    return True


def lowpass_step_py(k, t, bus, Phi, Gamma, coef, state):
    """The same step in plain NumPy (the reference, and the slow path)."""
    u = bus.ref[:, 0]
    state[:] = np.einsum("ijk,ik->ij", Phi, state) + Gamma * u[:, None]
    bus.r[:, 0] = state[:, 0]
    bus.r[:, 1] = state[:, 1]
    bus.r[:, 2] = coef[:, 0] * (u - state[:, 0]) - coef[:, 1] * state[:, 1]
    return True


@dataclass(frozen=True, kw_only=True)
class LowPassPrefilter(Prefilter):
    """Critically damped (zeta = 1 by default) second-order low-pass of bandwidth ``omega`` rad/s on theta_d."""

    omega: float = 8.0
    zeta: float = 1.0
    compiled_step = staticmethod(lowpass_step)
    python_step = staticmethod(lowpass_step_py)
    state_arrays = ("state",)

    def __post_init__(self):
        for name in ("omega", "zeta"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                raise ValueError(f"{name} = {v!r} is out of range: must be a finite number > 0")

    def arrays(self, ctx):
        n, w, z = ctx.n_joints, float(self.omega), float(self.zeta)
        A = np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
        B = np.array([[0.0], [w * w]])
        E = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, 3))]]) * ctx.control_period)
        state = np.zeros((n, 2))
        state[:, 0] = ctx.reference0[:, 0]  # at rest at the initial reference
        return {"Phi": np.repeat(E[None, :2, :2], n, axis=0), "Gamma": np.repeat(E[None, :2, 2], n, axis=0),
                "coef": np.tile([w * w, 2.0 * z * w], (n, 1)), "state": state}


# %% The paper's ADRC-NPD, and the same controller with the new prefilter (every other part kept)
arm = flexarm.cases.geared_two_link()  # flexarm's arm on which the paper's settings are stable
paper = flexarm.controllers.from_paper("adrc-npd", arm)
mine = Controller(name="adrc-npd-lowpass", design_arm=arm, prefilter=LowPassPrefilter(omega=8.0),
                  estimator=paper.estimator, slow_law=paper.slow_law, decoupling=paper.decoupling,
                  fast_law=paper.fast_law)
print("parts:", ", ".join(f"{role} {part.label}" for role, part in mine.parts))
traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))

# %% Both compiled (the first run of a new composition compiles its loop; later ones load it)
for ctrl in (paper, mine):
    res = flexarm.simulate(arm, ctrl, traj, duration=4.0)
    m = res.metrics()
    print(f"{ctrl.name:>17}: overshoot {m[0]['overshoot']:6.2f} / {m[1]['overshoot']:6.2f} %, settling "
          f"{m[0]['settling_time']:.2f} / {m[1]['settling_time']:.2f} s, peak tip deflection "
          f"{m[0]['peak_deflection']:.2e} / {m[1]['peak_deflection']:.2e} m")

# %% The same part in plain Python only: the slow path (a warning says so), same numbers
@dataclass(frozen=True, kw_only=True)
class LowPassPrefilterPython(LowPassPrefilter):
    compiled_step = None


slow = Controller(name="adrc-npd-lowpass-python", design_arm=arm, prefilter=LowPassPrefilterPython(omega=8.0),
                  estimator=paper.estimator, slow_law=paper.slow_law, decoupling=paper.decoupling,
                  fast_law=paper.fast_law)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    res_py = flexarm.simulate(arm, slow, traj, duration=0.2)
print("SlowPathWarning:", next(str(w.message) for w in caught if issubclass(w.category, SlowPathWarning)))
res_c = flexarm.simulate(arm, mine, traj, duration=0.2)
diff = max(np.abs(res_py.theta - res_c.theta).max(), np.abs(res_py.tau_s - res_c.tau_s).max() / np.abs(res_c.tau_s).max())
print(f"plain Python vs compiled over 0.2 s: largest difference {diff:.2e} (angles rad, torque relative)")
