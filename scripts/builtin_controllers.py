"""Compare the built-in controllers on the default arm: the paper's three and ct-lqr, adrc-bw, lqr-full.

Usage: ``python scripts/builtin_controllers.py [--case CASE] [--controllers a,b,...] [--speeds 2,50]
[--duration 6] [--set NAME:key=value ...]``.  Every controller is designed on the nominal arm with
its defaults (``flexarm.controllers.build(name, arm)``) and run on the paper's maneuver
(final angles pi/3, pi/4; RK4 at 0.5 ms) on the nominal arm and with the +24.75 kg payload.
Prints one markdown row per (speed, plant, controller): overshoot (%), 2 % settling time (s),
RMS tracking error (rad, Eq. 16), residual vibration (RMS tip deflection after the maneuver, m)
and peak torque (N m), joint 1 / joint 2 (docs/controllers.md has the table).
"""

from __future__ import annotations

import argparse
import json
import math

import flexarm


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default=flexarm.cases.DEFAULT_CASE)
    ap.add_argument("--controllers", default="pd,adrc-pd,adrc-npd,ct-lqr,adrc-bw,lqr-full")
    ap.add_argument("--speeds", default="2,50")
    ap.add_argument("--payloads", default="0,24.75")
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--set", action="append", default=[], metavar="NAME:key=value",
                    help="parameter of one controller, JSON value (e.g. lqr-full:integral=true)")
    args = ap.parse_args(argv)
    arm = flexarm.cases.get_case(args.case)
    names = args.controllers.split(",")
    params = {n: {} for n in names}
    for item in args.set:
        name, kv = item.split(":", 1)
        key, value = kv.split("=", 1)
        params[name][key] = json.loads(value)
    ctrls = {n: flexarm.controllers.build(n, arm, **params[n]) for n in names}
    print("| omega | plant | controller | overshoot (%) | settling (s) | RMS error (rad) | residual vibration (m) "
          "| peak torque (N m) |")
    print("|---|---|---|---|---|---|---|---|")
    for speed in (float(s) for s in args.speeds.split(",")):
        traj = flexarm.trajectories.Maneuver(final=(math.pi / 3, math.pi / 4), speed=(speed, speed))
        for payload in (float(p) for p in args.payloads.split(",")):
            plant = arm.with_payload_increase(payload) if payload else arm
            for name in names:
                label = "nominal" if not payload else f"+{payload:g} kg"
                try:
                    res = flexarm.simulate(arm, ctrls[name], traj, duration=args.duration, plant=plant)
                except flexarm.SimulationDiverged as exc:
                    print(f"| {speed:g} | {label} | {name} | diverged: {str(exc).splitlines()[0][:60]} | | | | |")
                    continue
                m = res.metrics()
                cell = lambda key, fmt: " / ".join(format(j[key], fmt) for j in m)  # noqa: E731
                print(f"| {speed:g} | {label} | {name} | {cell('overshoot', '.2f')} | {cell('settling_time', '.2f')} "
                      f"| {cell('rms_error', '.4f')} | {cell('residual_vibration', '.2e')} "
                      f"| {cell('peak_torque', '.0f')} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
