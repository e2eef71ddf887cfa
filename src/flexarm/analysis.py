"""Open-loop analysis report of an arm: modes, natural frequencies, mu, fast subsystem.

Computation only; :mod:`flexarm.cli` formats it.
"""

from __future__ import annotations

import numpy as np

from .timescale import fast_subsystem, perturbation_parameter

__all__ = ["analyze_arm", "format_analysis"]


def analyze_arm(arm, resolution: int | None = None) -> dict:
    """Design quantities of an arm as plain data (JSON-serialisable).

    Keys: ``parameters`` (the arm's description), ``mode_frequencies`` (per link,
    rad/s and Hz), ``perturbation_parameter`` (mu in s, omega_min in rad/s and
    the configuration), ``natural_frequencies`` (free and locked, at that
    configuration and at the straight configuration), ``fast_subsystem``
    (controllability at the mu configuration).
    """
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
