"""[experiments] The section "The paper's stated arm" -- why the paper's settings fail on ``liu2018``.

``liu2018`` is flexarm's substitute for the paper's lost Table 1, built to match the two numbers the paper
states (mu = 0.0167 s, smallest natural frequency 59.81 rad/s).  With the paper's controller settings its
closed loops are unstable.  The default report is judged on another arm (:data:`flexarm.cases.DEFAULT_CASE`)
and shows liu2018's failure in one section, computed here:

* the linear analysis of the three loops on liu2018 (:func:`flexarm.experiments.reproduce.design.linear_stability`:
  least stable eigenvalue of the continuous and the sampled loop at the maneuver's two configurations);
* the growing mode (:func:`growth_run`): the nonlinear simulation of each loop at rest at the target
  configuration, started from a 1e-9 m deflection, whose deflection envelope grows as ``exp(sigma t)`` with
  the ``sigma`` of the linearised sampled loop -- the rate fitted to the simulation is reported next to the
  predicted one;
* one short nonlinear run per controller of the paper's maneuver at omega = 2 rad/s, up to its divergence
  (:func:`flexarm.experiments.reproduce.runner.execute`; the runs of Fig. 4 when the report's case is liu2018 itself);
* the mechanism in two sentences, with the numbers of this arm (:func:`mechanism`): the high-frequency joint
  inertia the PD derivative gain meets per sample, and the locked-joint frequencies inside the ESO band.

It does not rerun the whole case study on liu2018 (``flexarm reproduce --case liu2018`` does).
"""

from __future__ import annotations

import math

import numpy as np

from .config import CONTROLLER_LABELS as LBL
from .config import CONTROLLERS

__all__ = ["STATED_CASE", "growth_run", "fit_growth_rate", "mechanism", "GROWTH_SEED", "GROWTH_WINDOW"]

#: The arm whose failure the section shows.
STATED_CASE = "liu2018"
#: Initial tip-normal modal deflection of the growth runs (every modal coordinate, m).
GROWTH_SEED = 1e-9
#: Envelope range (m) over which the growth rate is fitted: far above the seed (the least stable mode dominates)
#: and far below any nonlinearity (deflections of 1e-3 m on metre-long links).
GROWTH_WINDOW = (1e-7, 1e-3)


def fit_growth_rate(t, envelope, window=GROWTH_WINDOW) -> tuple[float, tuple[float, float] | None]:
    """Least-squares slope of ``log(envelope)`` against ``t`` where ``window[0] < envelope < window[1]``.

    Returns ``(rate 1/s, (t_start, t_end))``, or ``(nan, None)`` with fewer than 4 samples in the window.
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(envelope, dtype=float)
    m = np.isfinite(e) & (e > window[0]) & (e < window[1])
    if m.sum() < 4:
        return math.nan, None
    slope = float(np.polyfit(t[m], np.log(e[m]), 1)[0])
    return slope, (float(t[m][0]), float(t[m][-1]))


def growth_run(arm, controller, theta, duration: float, dt: float = 5e-4, seed: float = GROWTH_SEED) -> dict:
    """The least stable mode of a loop, predicted and simulated.

    The sampled loop is linearised at rest at ``theta`` (:func:`flexarm.analysis.linearization.linearize_closed_loop`);
    the nonlinear closed loop is simulated at rest at ``theta`` (constant reference) from every modal coordinate
    at ``seed``.  The envelope of the largest tip deflection -- its running maximum over one period of the least
    stable mode -- is fitted with :func:`fit_growth_rate`.

    Returns
    -------
    dict
        ``predicted_rate`` and ``predicted_frequency`` (1/s, rad/s: real part and modulus of the least stable
        eigenvalue), ``fitted_rate``, ``fit_window`` (s), ``diverged_at`` (s or None), ``t`` and
        ``envelope`` (decimated to at most 2000 points for the figure), ``theta``.
    """
    from ...analysis.linearization import linearize_closed_loop
    from ...simulation.loop import SimulationDiverged, simulate
    from ...control.trajectories import Maneuver

    theta = tuple(float(v) for v in theta)
    lin = linearize_closed_loop(controller, theta, sampled=True, dt=dt)
    top = lin.table()[0]
    traj = Maneuver(initial=theta, final=theta, speed=(1.0,) * arm.n_joints)
    x0 = np.concatenate([theta, np.full(arm.n_modes, float(seed))])
    try:
        res = simulate(arm, controller, traj, duration=duration, dt=dt, x0=x0)
        t_div = None
    except SimulationDiverged as exc:
        res, t_div = exc.partial, float(exc.time)
    w = np.max(np.abs(res.tip_deflection), axis=1)
    period = 2.0 * math.pi / max(abs(top["imag"]), 1e-9)
    k = max(1, int(round(period / dt)))
    env = np.array([w[max(0, i - k + 1):i + 1].max() for i in range(w.size)])
    rate, window = fit_growth_rate(res.t, env)
    step = max(1, env.size // 2000)
    return {"controller": controller.name, "theta": list(theta), "predicted_rate": float(top["real"]),
            "predicted_frequency": float(top["frequency"]), "predicted_imag": float(abs(top["imag"])),
            "fitted_rate": rate, "fit_window": list(window) if window else None, "diverged_at": t_div,
            "t": res.t[::step].tolist(), "envelope": env[::step].tolist(), "seed": float(seed)}


def mechanism(arm, controllers, theta, dt: float) -> dict:
    """The numbers of the two mechanisms, at configuration ``theta``.

    * PD: the joint torque meets, at high frequency, the inertia ``J_hf,i = 1 / (M^-1)_ii`` (the arm's mass
      matrix at ``theta``, flexible coordinates included); a sampled derivative gain ``K_D`` acts with
      ``K_D T / J_hf`` per control period ``T`` and needs it below 2 (the discrete rate loop
      ``v(k+1) = (1 - K_D T / J) v(k)``).
    * ADRC: the locked-joint natural frequencies (joints held by the servo) against the ESO bandwidth
      omega_0 and the slow-loop bandwidth.
    """
    from .design import slow_loop_bandwidth

    x = arm.configuration(theta)
    n = arm.n_joints
    Minv = np.linalg.inv(arm.mass_matrix(x))
    j_hf = [float(1.0 / Minv[i, i]) for i in range(n)]
    out = {"theta": [float(v) for v in theta], "J_hf": j_hf, "dt": float(dt),
           "hub_inertia": [float(v) for v in arm.to_dict()["arm"]["hub_inertia"]],
           "locked_rad_s": [float(v) for v in arm.natural_frequencies(np.asarray(theta, float), "locked")]}
    if "pd" in controllers:
        kd = controllers["pd"].torque_kd
        out["pd_kd_T_over_J"] = [float(kd[i] * dt / j_hf[i]) for i in range(n)]
    adrc = [c for c in ("adrc-pd", "adrc-npd") if c in controllers]
    if adrc:
        c = controllers[adrc[0]]
        out["eso_omega0"] = float(c.eso_omega0[0])
        out["slow_bandwidth"] = float(slow_loop_bandwidth(c.kp[0], c.kd[0]))
    return out


def mechanism_sentences(mech: dict, linear_rows: list, case: str = STATED_CASE) -> list[str]:
    """The mechanism in two sentences (one for PD, one for the ADRC schemes), with the numbers of ``mech``."""
    def worst(ctrls, loop_kind):
        rows = [r for r in linear_rows if r["controller"] in ctrls and r["loop"].startswith(loop_kind)]
        return max(rows, key=lambda r: r["spectral_abscissa"]) if rows else None

    out = []
    pd = worst(("pd",), "sampled")
    if pd is not None and "pd_kd_T_over_J" in mech:
        i = int(np.argmax(mech["pd_kd_T_over_J"]))
        ratio, jhf = mech["pd_kd_T_over_J"][i], mech["J_hf"][i]
        if not pd["stable"] and ratio >= 2:
            out.append(
                f"**PD:** {case}'s joints carry "
                + ("no hub inertia" if not any(mech.get("hub_inertia", [0.0])) else "little hub inertia")
                + f", so at high frequency the torque of joint {i + 1} meets "
                f"only {jhf:.3g} kg m^2 and the derivative gain acts with K_D T / J = {ratio:.3g} per "
                f"{mech['dt'] * 1e3:g} ms sample (a sampled rate loop needs less than 2): the sampled loop has an "
                f"eigenvalue at the Nyquist frequency growing at {pd['spectral_abscissa']:.4g} 1/s.")
        else:
            out.append(f"**PD:** K_D T / J = {ratio:.3g} per sample (high-frequency joint inertia {jhf:.3g} kg m^2); "
                       f"its sampled loop is {'stable' if pd['stable'] else 'unstable'} (largest real part "
                       f"{pd['spectral_abscissa']:+.4g} 1/s).")
    ad = worst(("adrc-pd", "adrc-npd"), "continuous")
    if ad is not None and "eso_omega0" in mech:
        low = min(mech["locked_rad_s"])
        inside = [f for f in mech["locked_rad_s"] if f < mech["eso_omega0"]]
        if not ad["stable"] and inside:
            out.append(
                f"**ADRC-PD, ADRC-NPD:** the locked-joint frequencies of {case} ("
                + ", ".join(f"{f:.3g}" for f in inside) + f" rad/s) lie inside the ESO bandwidth omega_0 = "
                f"{mech['eso_omega0']:.3g} rad/s (slow loop {mech['slow_bandwidth']:.3g} rad/s), so the observer "
                f"takes the held arm's vibration for the disturbance it cancels and the decoupling law feeds it back, "
                f"which destabilises a flexible mode at {ad['eig_frequency']:.3g} rad/s growing at "
                f"{ad['spectral_abscissa']:.3g} 1/s.")
        else:
            out.append(f"**ADRC-PD, ADRC-NPD:** lowest locked-joint frequency {low:.3g} rad/s against the ESO "
                       f"bandwidth {mech['eso_omega0']:.3g} rad/s; the continuous loop is "
                       f"{'stable' if ad['stable'] else 'unstable'} (largest real part {ad['spectral_abscissa']:+.4g} 1/s).")
    return out


def growth_summary_rows(growth: dict) -> list[list[str]]:
    """Table rows: controller, predicted sigma and frequency, fitted sigma, divergence time."""
    rows = []
    for c in CONTROLLERS:
        g = growth.get(c)
        if g is None:
            continue
        fit = g["fitted_rate"]
        rows.append([LBL[c], f"{g['predicted_rate']:.4g}", f"{g['predicted_frequency']:.4g}",
                     "—" if fit is None or not math.isfinite(fit) else f"{fit:.4g}",
                     "—" if g["diverged_at"] is None else f"{g['diverged_at']:.3g}"])
    return rows
