"""Print the acceptance criteria of a case-study arm as markdown (docs/case_studies.md).

Usage: ``python scripts/case_criteria.py [CASE] [--theta2-points 36] [--no-margins] [--no-runs]``
(CASE: a built-in case, default ``flexarm.cases.DEFAULT_CASE``).  The three loops with the paper's
settings, designed on the nominal arm, are linearised at every theta_2 of the grid (nominal and
+24.75 kg plant, continuous and sampled at 0.5 ms); then RK4's resolution of the design model's
modes; then the paper's maneuvers against the case's stated drive limits and the small-deflection
range (flexarm.analysis.case_criteria).  A full run (36 theta_2 values with margins, 12 simulations) takes a
few minutes.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

import flexarm
from flexarm.analysis import case_criteria as cc


def _fmt(v, digits=3):
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, str):
        return v
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    return f"{v:.{digits}g}"


def table(df, columns, headers, digits=3):
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for _, row in df.iterrows():
        lines.append("| " + " | ".join(_fmt(row[c], digits) for c in columns) + " |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", nargs="?", default=flexarm.cases.DEFAULT_CASE)
    ap.add_argument("--theta2-points", type=int, default=36)
    ap.add_argument("--no-margins", action="store_true")
    ap.add_argument("--no-runs", action="store_true")
    args = ap.parse_args(argv)
    arm = flexarm.cases.get_case(args.case)
    grid = cc.theta2_grid(args.theta2_points)
    print(f"## {args.case}: linear stability, theta_2 on {args.theta2_points} points over [0, 2 pi)\n")
    summary = cc.stability_summary(cc.linear_stability(arm, grid, margins=not args.no_margins))
    summary["theta2_deg"] = np.degrees(summary["theta2_at_max"])
    cols = ["controller", "plant", "loop", "max_abscissa", "theta2_deg"]
    heads = ["controller", "plant", "loop", "max Re(lambda) (1/s)", "at theta_2 (deg)"]
    if not args.no_margins:
        for j in (1, 2):
            cols += [f"gm_lower_{j}", f"gm_upper_{j}", f"pm_{j}", f"sm_{j}"]
            heads += [f"gain interval j{j} (low)", f"(high)", f"phase margin j{j} (deg)", f"vector margin j{j}"]
    print(table(summary, cols, heads))
    print("\n## RK4 resolution of the design model's modes (dt = 0.5 ms)\n")
    r = cc.rk4_resolution(arm)
    heavy = cc.rk4_resolution(arm.with_payload_increase(cc.PAPER_PAYLOAD_INCREASE))
    print(f"highest free-joint frequency {r['highest_frequency']:.1f} rad/s at theta_2 = "
          f"{math.degrees(r['theta2']):.1f} deg: omega dt = {r['omega_dt']:.3f}; lowest free {r['lowest_frequency']:.1f} "
          f"rad/s, lowest locked {r['lowest_locked_frequency']:.1f} rad/s; with the payload: highest "
          f"{heavy['highest_frequency']:.1f} rad/s (omega dt = {heavy['omega_dt']:.3f}), lowest locked "
          f"{heavy['lowest_locked_frequency']:.1f} rad/s")
    if args.no_runs:
        return 0
    drives = flexarm.cases.joint_drives(args.case)
    limits = flexarm.cases.torque_limits(args.case)
    speeds = None if drives is None else [d.max_joint_speed for d in drives]
    print(f"\n## The paper's maneuvers (6 s, RK4 at 0.5 ms); torque limits {limits} N m, joint speed limits "
          f"{None if speeds is None else [round(s, 3) for s in speeds]} rad/s, small deflection <= "
          f"{cc.SMALL_DEFLECTION:.0%} of the link length\n")
    env = cc.maneuver_envelope(arm, torque_limits=limits, speed_limits=speeds)
    for j in (1, 2):
        env[f"defl_pct_{j}"] = 100 * env[f"deflection_ratio_{j}"]
    cols = ["speed", "plant", "controller", "status"]
    heads = ["omega (rad/s)", "plant", "controller", "run"]
    for j in (1, 2):
        cols += [f"peak_torque_{j}", f"torque_ratio_{j}", f"speed_ratio_{j}", f"defl_pct_{j}"]
        heads += [f"peak torque j{j} (N m)", "/ limit", "peak rate / limit", f"tip defl. link {j} (% of l)"]
    cols += ["within_torque", "within_speed", "small_deflection"]
    heads += ["torque ok", "speed ok", "small defl."]
    print(table(env, cols, heads))
    print()
    cols = ["speed", "plant", "controller"] + [f"{k}_{j}" for k in ("overshoot", "settling_time") for j in (1, 2)]
    heads = ["omega (rad/s)", "plant", "controller", "overshoot j1 (%)", "overshoot j2 (%)", "settling j1 (s)",
             "settling j2 (s)"]
    print(table(env, cols, heads))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
