"""The scan behind geared_two_link's drives and tubes (docs/case_studies.md, "How the numbers were chosen").

Usage: ``python scripts/geared_arm_scan.py [--theta2-points 6]`` (about 5 minutes on one core).

liu2018's geometry and lumped masses, 1 % modal damping, two modes per link, drives modelled as rotors
behind ratio-160 gears with reflected inertias G1 (shoulder) and G2 (elbow); the link rigidities EI1, EI2
vary.  For each combination: the highest free-joint natural frequency times 0.5 ms (RK4 resolves the design
model's modes if < 0.5), and, for those that pass, the largest closed-loop real part of the paper's three
loops (designed on the nominal arm) over a theta_2 grid, nominal and +24.75 kg, continuous and sampled.
Prints one markdown row per combination that passes the RK4 criterion, then a count per G2.
"""

from __future__ import annotations

import argparse
import itertools

import flexarm
from flexarm.analysis import case_criteria as cc

G1 = (10.0, 25.0, 45.0, 70.0)  # kg m^2, shoulder J_m N^2
G2 = (5.0, 12.0, 25.0, 40.0)  # kg m^2, elbow J_m N^2
EI1 = (1.8e5, 2.4e5, 3.1e5, 4.0e5, 5.5e5)  # N m^2
EI2 = (6e4, 8e4, 1.0e5, 1.4e5, 1.85e5)  # N m^2
RATIO = 160.0


def arm(g1, g2, ei1, ei2):
    L = flexarm.Link
    return flexarm.FlexibleArm([L(length=2.0, density=10.0, rigidity=ei1, tip_mass=10.0),
                                L(length=1.6, density=8.0, rigidity=ei2, tip_mass=5.0)],
                               modes=2, damping_ratio=0.01, rotor_inertia=[g1 / RATIO**2, g2 / RATIO**2],
                               gear_ratio=[RATIO, RATIO])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--theta2-points", type=int, default=6)
    args = ap.parse_args(argv)
    grid = cc.theta2_grid(args.theta2_points)
    print("| G1 | G2 | EI1 | EI2 | lowest free (rad/s) | omega_max dt | worst nominal | worst payload | stable |")
    print("|---|---|---|---|---|---|---|---|---|")
    counts = {g: [0, 0] for g in G2}
    for g1, g2, ei1, ei2 in itertools.product(G1, G2, EI1, EI2):
        a = arm(g1, g2, ei1, ei2)
        rk4 = cc.rk4_resolution(a, cc.theta2_grid(12))
        if not rk4["resolved"]:
            continue
        s = cc.stability_summary(cc.linear_stability(a, grid, margins=False))
        nominal = s[s.plant == "nominal"].max_abscissa.max()
        payload = s[s.plant == "payload"].max_abscissa.max()
        stable = bool(s.stable.all())
        counts[g2][0] += 1
        counts[g2][1] += stable
        print(f"| {g1:g} | {g2:g} | {ei1:.3g} | {ei2:.3g} | {rk4['lowest_frequency']:.0f} | {rk4['omega_dt']:.3f} | "
              f"{nominal:.3f} | {payload:.3f} | {'yes' if stable else 'no'} |", flush=True)
    print()
    for g2, (passed, stable) in counts.items():
        print(f"G2 = {g2:g} kg m^2: {stable} of {passed} RK4-resolved combinations stable")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
