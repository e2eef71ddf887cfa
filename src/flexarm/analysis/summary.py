"""[analysis] Open-loop analysis report of an arm: modes, natural frequencies, mu, fast subsystem.

Computation only; :mod:`flexarm.cli` formats it.
"""

from __future__ import annotations

import re

import numpy as np

from ..model.timescale import fast_subsystem, perturbation_parameter

__all__ = ["analyze_arm", "format_analysis"]


def analyze_arm(arm, resolution: int | None = None) -> dict:
    """Design quantities of an arm as plain data (JSON-serialisable).

    Keys: ``parameters`` (the arm's description), ``mode_frequencies`` (per link,
    rad/s and Hz), ``perturbation_parameter`` (mu in s, omega_min in rad/s and
    the configuration), ``natural_frequencies`` (free and locked, at that
    configuration and at the straight configuration), ``fast_subsystem``
    (controllability at the mu configuration).
    """
    from .._validation import instance
    from ..model.arm import FlexibleArm

    instance("arm", arm, FlexibleArm, "a flexarm.FlexibleArm")
    pp = perturbation_parameter(arm, resolution=resolution)
    straight = np.zeros(arm.n_joints)
    fast = fast_subsystem(arm, pp.theta, pp.mu)
    return {
        "parameters": arm.to_dict(),
        "mode_frequencies": [
            {"link": i + 1, "rad_s": f.tolist(), "hz": (f / (2 * np.pi)).tolist()} for i, f in enumerate(arm.mode_frequencies())
        ],
        "perturbation_parameter": {"mu_s": pp.mu, "omega_min_rad_s": pp.omega_min, "theta_rad": pp.theta.tolist()},
        "natural_frequencies": {
            "at_mu_configuration": {
                "theta_rad": pp.theta.tolist(),
                "free_rad_s": arm.natural_frequencies(pp.theta, "free").tolist(),
                "locked_rad_s": arm.natural_frequencies(pp.theta, "locked").tolist(),
            },
            "straight": {
                "theta_rad": straight.tolist(),
                "free_rad_s": arm.natural_frequencies(straight, "free").tolist(),
                "locked_rad_s": arm.natural_frequencies(straight, "locked").tolist(),
            },
        },
        "fast_subsystem": {
            "theta_rad": pp.theta.tolist(),
            "states": int(fast.A.shape[0]),
            "inputs": int(fast.B.shape[1]),
            "controllable": bool(fast.is_controllable()),
        },
    }


def _nums(values, fmt="{:.2f}") -> str:
    return ", ".join(fmt.format(v) for v in values)


def format_analysis(report: dict) -> str:
    """Human-readable text of :func:`analyze_arm`'s report."""
    p = report["parameters"]
    out = ["Arm parameters"]
    out.append(f"  modes per link: {p['arm']['modes']}, mode boundary: {p['arm']['mode_boundary']}, "
               f"damping ratio: {p['arm']['damping_ratio']}, gravity: {p['arm']['gravity']} m/s^2")
    out.append("  link  length[m]  density[kg/m]  EI[N m^2]  tip mass[kg]  tip inertia[kg m^2]  hub inertia[kg m^2]")
    for i, link in enumerate(p["link"]):
        out.append(f"  {i + 1:>4}  {link['length']:>9.4g}  {link['density']:>13.4g}  {link['rigidity']:>9.5g}  "
                   f"{link['tip_mass']:>12.4g}  {link['tip_inertia']:>19.4g}  {p['arm']['hub_inertia'][i]:>19.4g}")
    if "rotor_inertia" in p["arm"]:  # geared joint drives (written only for arms that have them)
        jm, ratio = p["arm"]["rotor_inertia"], p["arm"]["gear_ratio"]
        out.append(f"  joint drives: rotor inertia J_m [{_nums(jm, '{:.4g}')}] kg m^2, gear ratio N "
                   f"[{_nums(ratio, '{:.4g}')}], reflected J_m N^2 [{_nums([j * g * g for j, g in zip(jm, ratio)], '{:.4g}')}] kg m^2")
    out.append("Clamped-mass mode frequencies")
    for m in report["mode_frequencies"]:
        out.append(f"  link {m['link']}: {_nums(m['rad_s'])} rad/s  ({_nums(m['hz'], '{:.3f}')} Hz)")
    pp = report["perturbation_parameter"]
    out.append("Perturbation parameter (Eq. 2)")
    out.append(f"  mu = {pp['mu_s']:.5f} s, smallest free natural frequency {pp['omega_min_rad_s']:.2f} rad/s "
               f"at theta = [{_nums(pp['theta_rad'], '{:.4f}')}] rad")
    for key, title in (("at_mu_configuration", "at the mu configuration"), ("straight", "straight arm")):
        nf = report["natural_frequencies"][key]
        out.append(f"Natural frequencies, {title} (theta = [{_nums(nf['theta_rad'], '{:.4f}')}] rad)")
        out.append(f"  joints free:   {_nums(nf['free_rad_s'])} rad/s")
        out.append(f"  joints locked: {_nums(nf['locked_rad_s'])} rad/s")
    fs = report["fast_subsystem"]
    out.append(f"Fast subsystem: {fs['states']} states, {fs['inputs']} inputs, "
               f"{'controllable' if fs['controllable'] else 'NOT controllable'} (PBH test)")
    return "\n".join(out)


def slow_loop_bandwidth(kp: float, kd: float) -> float:
    """-3 dB bandwidth (rad/s) of the slow closed loop without feedforward (section 4.1).

    ``T(s) = (kd s + kp) / (s^2 + kd s + kp)``, the tracking transfer function of
    the double integrator under the PD law of Eq. (13) with the feedforward term
    removed; ``|T(j w)| = 1/sqrt(2)`` is solved with :func:`scipy.optimize.brentq`.
    Poles at -2.5 (kp = 6.25, kd = 5) give 6.20 rad/s, the paper's figure.
    """
    from scipy.optimize import brentq

    def gap(w):
        s = 1j * w
        return abs((kd * s + kp) / (s * s + kd * s + kp)) - 1.0 / np.sqrt(2.0)

    hi = 1.0
    while gap(hi) > 0:
        hi *= 2.0
    return float(brentq(gap, 1e-9, hi, xtol=1e-12))


def td_bandwidth(h0: float) -> float:
    """-3 dB bandwidth of the TD in its linear zone, where it acts as ``1 / (h0 s + 1)^2``: ``sqrt(sqrt(2) - 1) / h0``."""
    return float(np.sqrt(np.sqrt(2.0) - 1.0) / h0)


def analyze_controller(controller, theta=None, dt: float = 5e-4) -> dict:
    """Design quantities and linear stability of a composite controller (plain data).

    Keys: ``gains`` (kp, kd, ESO gains, PD torque gains), ``slow_loop_bandwidth_rad_s``,
    ``time_scales`` (TD, ESO and PD bandwidths per joint, Remark 3.1, and the arm's
    locked and free frequencies at the design configuration), ``K_f`` (n x 2m),
    ``linear`` (least-damped closed-loop eigenvalues, continuous and sampled, at the
    LQR design configuration and at ``theta`` if given, with the loop-at-a-time
    margins of every joint loop, ``joint_margins``, from
    :func:`flexarm.analysis.linearization.joint_loop_margins`: the loop broken at the
    actuator of joint ``i``, all others closed; ``margins_meaningful`` is
    ``False`` when the intact loop is unstable).
    """
    from .._validation import angles, instance, time_step
    from ..control import eso_gains
    from ..control.composite import Controller, PaperController
    from .linearization import joint_loop_margins, linearize_closed_loop

    instance("controller", controller, Controller, "a flexarm.controllers.Controller")
    theta = None if theta is None else angles("theta", theta, controller.design_arm.n_joints)
    dt = time_step("dt", dt)
    if not isinstance(controller, PaperController):
        return _analyze_contract_controller(controller, theta, dt)
    arm = controller.design_arm
    n = arm.n_joints
    ne = 2 + controller.eso_extended_states
    bw = [slow_loop_bandwidth(kp, kd) for kp, kd in zip(controller.kp, controller.kd)]
    configs = [tuple(controller.lqr_theta)] + ([tuple(map(float, theta))] if theta is not None else [])
    linear = []
    for th in configs:
        entry = {"theta_rad": list(th)}
        for key, sampled in (("continuous", False), ("sampled", True)):
            lin = linearize_closed_loop(controller, th, sampled=sampled, dt=dt)
            entry[key] = {"stable": lin.is_stable, "spectral_abscissa": lin.spectral_abscissa, "least_damped": lin.table()[:4]}
            margins = joint_loop_margins(controller, th, sampled=sampled, dt=dt)
            entry[key]["margins_meaningful"] = margins.closed_loop_stable
            entry[key]["joint_margins"] = margins.table()
        linear.append(entry)
    th0 = np.array(controller.lqr_theta)
    return {
        "controller": controller.name,
        "gains": {
            "kp": list(controller.kp), "kd": list(controller.kd),
            "eso_gains": [eso_gains(w, ne).tolist() for w in controller.eso_omega0],
            "torque_kp": list(controller.torque_kp), "torque_kd": list(controller.torque_kd),
        },
        "slow_loop_bandwidth_rad_s": bw,
        "time_scales": {
            "pd_bandwidth_rad_s": bw,
            "eso_bandwidth_rad_s": list(controller.eso_omega0),
            "td_stage1_bandwidth_rad_s": [td_bandwidth(h) for h in controller.td_h10],
            "td_stage2_bandwidth_rad_s": [td_bandwidth(h) for h in controller.td_h20],
            "remark_3_1_holds": bool(all(min(e, td_bandwidth(h)) > b for e, h, b in zip(controller.eso_omega0, controller.td_h10, bw))),
            "locked_frequencies_rad_s": arm.natural_frequencies(th0, "locked").tolist(),
            "free_frequencies_rad_s": arm.natural_frequencies(th0, "free").tolist(),
        },
        "mu_s": controller.mu,
        "lqr_theta_rad": list(controller.lqr_theta),
        "K_f": np.asarray(controller.K_f).tolist(),
        "linear": linear,
        "n_joints": n,
    }


def _analyze_contract_controller(controller, theta=None, dt: float = 5e-4) -> dict:
    """:func:`analyze_controller` for any controller on the contract: its parts, and the sampled-data loop
    linearised from the parts' steps (:func:`flexarm.analysis.linearization.sampled_loop_numerically`) at rest
    at the configuration ``theta`` (default zeros)."""
    from .linearization import joint_loop_margins, linearize_sampled

    arm = controller.design_arm
    n = arm.n_joints
    if theta is None:
        theta = getattr(controller, "lqr_theta", None) or (0.0,) * n
    th = tuple(map(float, theta))
    lin = linearize_sampled(controller, th, dt=dt)
    margins = joint_loop_margins(controller, th, sampled=True, dt=dt, method="numerical")
    entry = {"theta_rad": list(th), "sampled": {"stable": lin.is_stable, "spectral_abscissa": lin.spectral_abscissa,
                                                "least_damped": lin.table()[:4],
                                                "margins_meaningful": margins.closed_loop_stable,
                                                "joint_margins": margins.table()}}
    return {"controller": controller.name, "parts": {f"{i}:{role}": p.describe() for i, (role, p) in
                                                     enumerate(controller.parts)},
            "linear": [entry], "n_joints": n, "method": "numerical (sampled-data loop from the parts' steps)"}


def format_controller_analysis(rep: dict) -> str:
    """Text form of :func:`analyze_controller`."""
    out = [f"Controller {rep['controller']}"]
    if "parts" in rep:
        for key, desc in rep["parts"].items():
            cfg = ", ".join(f"{k}={v}" for k, v in desc.items() if k != "part" and not isinstance(v, list))
            out.append(f"  {key.split(':', 1)[1]:<10} {desc['part']}({cfg})")
        for entry in rep["linear"]:
            e = entry["sampled"]
            lead = e["least_damped"][0]
            out.append(f"  sampled-data loop linearised from its parts at theta = [{_nums(entry['theta_rad'], '{:.4f}')}] "
                       f"rad: {'stable' if e['stable'] else 'UNSTABLE'}, max Re = {e['spectral_abscissa']:.4g} 1/s "
                       f"(eigenvalue {lead['real']:.4g} {lead['imag']:+.4g}j, damping {lead['damping_ratio']:.3f})")
            out.extend(_format_joint_margins(e))
        return "\n".join(out)
    g = rep["gains"]
    out.append(f"  kp = {_nums(g['kp'])}, kd = {_nums(g['kd'])}; PD torque gains K_P = {_nums(g['torque_kp'])}, "
               f"K_D = {_nums(g['torque_kd'])}")
    out.append(f"  ESO gains per joint: {g['eso_gains']}")
    ts = rep["time_scales"]
    out.append(f"  slow-loop bandwidth (-3 dB, no feedforward): {_nums(rep['slow_loop_bandwidth_rad_s'])} rad/s")
    out.append(f"  TD bandwidths (linear zone): stage 1 {_nums(ts['td_stage1_bandwidth_rad_s'])}, stage 2 "
               f"{_nums(ts['td_stage2_bandwidth_rad_s'])} rad/s; ESO {_nums(ts['eso_bandwidth_rad_s'])} rad/s; "
               f"Remark 3.1 (TD and ESO faster than PD): {'holds' if ts['remark_3_1_holds'] else 'does not hold'}")
    out.append(f"  arm at the LQR configuration: locked {_nums(ts['locked_frequencies_rad_s'])} rad/s, "
               f"free {_nums(ts['free_frequencies_rad_s'])} rad/s")
    out.append(f"  mu = {rep['mu_s']:.5f} s; K_f (rows = joints):")
    for row in rep["K_f"]:
        out.append("    " + "  ".join(f"{v:9.4f}" for v in row))
    for entry in rep["linear"]:
        out.append(f"  linearised closed loop at theta = [{_nums(entry['theta_rad'], '{:.4f}')}] rad:")
        for key in ("continuous", "sampled"):
            e = entry[key]
            lead = e["least_damped"][0]
            out.append(f"    {key:<10}: {'stable' if e['stable'] else 'UNSTABLE'}, max Re = {e['spectral_abscissa']:.4g} 1/s "
                       f"(eigenvalue {lead['real']:.4g} {lead['imag']:+.4g}j, damping {lead['damping_ratio']:.3f})")
            if "joint_margins" in e:
                out.extend(_format_joint_margins(e))
    return "\n".join(out)


def _format_joint_margins(e: dict) -> list[str]:
    def val(v, fmt, missing="-"):
        if v is None:  # keep the column: same width and alignment, no precision
            return re.sub(r"\.\d+[a-z]", "", fmt).format(missing)
        return fmt.format(v)

    out = ["      joint loop margins (loop broken at the joint's actuator, others closed):",
           "      joint   GM [dB] (ratio) at w_pc [rad/s]   gain range   PM [deg] at w_gc [rad/s]   "
           "vector margin at [rad/s]   open-loop RHP poles"]
    for m in e["joint_margins"]:
        gm = "inf" if m["gain_margin"] is None else f"{m['gain_margin_db']:+.2f} ({m['gain_margin']:.4g})"
        upper = "inf" if m["gain_margin_upper"] is None else f"{m['gain_margin_upper']:.3g}"
        rng = f"{m['gain_margin_lower']:.3g}-{upper}"
        out.append(f"      {m['joint']:>5}   {gm:>15} at {val(m['phase_crossover_rad_s'], '{:<10.4g}')}   {rng:>10}   "
                   f"{val(m['phase_margin_deg'], '{:>8.2f}')} at {val(m['gain_crossover_rad_s'], '{:<10.4g}')}   "
                   f"{val(m['vector_margin'], '{:>13.4f}')} at {val(m['vector_margin_rad_s'], '{:<8.4g}', 'inf')}   "
                   f"{m['open_loop_unstable_poles']:>19}")
    if not e["margins_meaningful"]:
        out.append("      the closed loop is UNSTABLE: these margins are not meaningful (not a distance to instability)")
    else:
        out.append("      (GM < 0 dB: a lower margin, the loop destabilises when that joint's gain drops by the ratio; "
                   "gain range: nearest crossover gains below and above 1)")
    return out
