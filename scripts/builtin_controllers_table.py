"""Print the table of docs/controllers.md: pd-strain and the shaped schemes next to the paper's three.

Usage: ``python scripts/builtin_controllers_table.py [--controllers a,b,...] [--speeds 2,50] [--duration 6]``.
The default arm ``geared_two_link``, the paper's maneuver (0 -> (pi/3, pi/4)) at each speed, the nominal
plant and the +24.75 kg payload increase, every controller designed on the nominal arm with its defaults,
0.5 ms RK4 steps, the controller every step.  Per joint: overshoot (%), 2 % settling time (s), RMS error
(rad, Eq. 16), residual vibration (RMS tip deflection after the reference maneuver ends, m), the same
restricted to the flexible vibration (the tip deflection high-passed at a third of the first free-joint
frequency, 4th-order Butterworth run forwards and backwards, so the quasi-static bending of the slow
settling motion is removed) and the peak applied torque (N m).  Runs that diverge are marked.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import scipy.signal

import flexarm
from flexarm.control.input_shaping import flexible_mode

DEFAULT = "pd,adrc-pd,adrc-npd,pd-strain,zv+pd,zvd+pd,zvd+adrc-pd,zvd+adrc-npd"


def flexible_residual(res, cutoff):
    """RMS of the tip deflection high-passed at ``cutoff`` rad/s, after the reference maneuver ends (m), per link."""
    fs = 1.0 / float(np.median(np.diff(res.t)))
    sos = scipy.signal.butter(4, cutoff / (2 * math.pi), "highpass", fs=fs, output="sos")
    w = scipy.signal.sosfiltfilt(sos, res.tip_deflection, axis=0)
    after = res.t > float(np.max(res.trajectory.end_time))
    return np.sqrt(np.mean(w[after] ** 2, axis=0))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", default=DEFAULT)
    ap.add_argument("--speeds", default="2,50")
    ap.add_argument("--payloads", default="0,24.75")
    ap.add_argument("--duration", type=float, default=6.0)
    args = ap.parse_args(argv)
    arm = flexarm.cases.geared_two_link()
    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    ctrls = {c: flexarm.controllers.build(c, arm) for c in names}
    cutoff = flexible_mode(arm, np.zeros(2), 1, "free")[0] / 3.0
    print("| omega | payload (kg) | controller | overshoot (%) | settling (s) | RMS error (rad) | residual vibration (mm) "
          "| flexible residual (mm) | peak torque (N m) |")
    print("|---|---|---|---|---|---|---|---|---|")
    t_all = time.time()
    for speed in (float(s) for s in args.speeds.split(",")):
        traj = flexarm.trajectories.Maneuver(final=(math.pi / 3, math.pi / 4), speed=(speed, speed))
        for payload in (float(p) for p in args.payloads.split(",")):
            plant = arm.with_payload_increase(payload) if payload else arm
            for name, ctrl in ctrls.items():
                try:
                    res = flexarm.simulate(arm, ctrl, traj, duration=args.duration, plant=plant)
                    status = ""
                except flexarm.SimulationDiverged as exc:
                    res, status = exc.partial, " (diverged)"
                m = res.metrics()
                flex = flexible_residual(res, cutoff)
                pair = lambda key, f: " / ".join(f.format(mm[key]) for mm in m)  # noqa: E731
                res_mm = " / ".join(f"{1e3 * mm['residual_vibration']:.3f}" for mm in m)
                flex_mm = " / ".join(f"{1e3 * v:.4f}" for v in flex)
                print(f"| {speed:g} | {payload:g} | {name}{status} | {pair('overshoot', '{:.2f}')} | "
                      f"{pair('settling_time', '{:.2f}')} | {pair('rms_error', '{:.4f}')} | "
                      f"{res_mm} | {flex_mm} | {pair('peak_torque', '{:.0f}')} |", flush=True)
    print(f"\n(values joint 1 / joint 2; {time.time() - t_all:.0f} s)")


if __name__ == "__main__":
    main()
