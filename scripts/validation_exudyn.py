"""Validation: the tables of ``docs/validation_exudyn.md`` (flexarm against EXUDYN's ANCF arm).

Where it sits: outside the pipeline; it measures the model (and the simulated
closed loop) against an engine nobody in the project wrote.  Needs the extra
``pip install "flexarm[validation]"``; the EXUDYN model is ``tests/exudyn_reference.py``.

Usage::

    python scripts/validation_exudyn.py                       # every section, printed
    python scripts/validation_exudyn.py --write               # ... and written into docs/validation_exudyn.md
    python scripts/validation_exudyn.py --section open-loop --write   # one section (frequencies, open-loop, closed-loop)
    python scripts/validation_exudyn.py --quick               # coarse EXUDYN meshes and steps (a smoke run)

Each table states EXUDYN's own convergence next to the differences: the
change of its result when the element size is doubled and when the step is
doubled (and, for frequencies, when the penalty axial stiffness grows tenfold).
The arms are read from ``flexarm.cases`` through :meth:`ArmSpec.from_flexarm`,
so geared rotors (``rotor_inertia``, ``gear_ratio``) are modelled as soon as the
arms have them: re-running this script then re-measures everything.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import flexarm  # noqa: E402
from exudyn_reference import (ArmSpec, ExudynArm, SolverStopped, closed_loop, flexarm_open_loop,  # noqa: E402
                              matched_bending_damping, stiffness_proportional_plant, torque_pulse)

DOC = ROOT / "docs" / "validation_exudyn.md"
BASES = ("payload", "carried", "servo")
MODES = (2, 4, 6)


def _arms():
    """The two arms: the paper's substitute and the default arm, undamped (EXUDYN's cable has no modal damping)."""
    return {
        "liu2018": lambda modes=2, mode_boundary="payload": flexarm.cases.liu2018(modes=modes,
                                                                                  mode_boundary=mode_boundary),
        "geared_two_link": lambda modes=2, mode_boundary="payload": flexarm.cases.geared_two_link(
            modes=modes, mode_boundary=mode_boundary, damping_ratio=0.0),
    }


def _e(x):
    return "-" if x is None or not np.isfinite(x) else f"{x:.1e}"


def _rel_change(a, b):
    return np.abs(np.asarray(a) - np.asarray(b)) / np.abs(np.asarray(b))


# --------------------------------------------------------------------------- frequencies
def frequencies_section(quick=False):
    elements = 8 if quick else 32
    configs = [(0.0, 0.0), (0.0, 1.2), (0.0, 2.5)]
    out = ["### Natural frequencies", "",
           f"EXUDYN: {elements} ANCF elements per link, `EA = 1e7 EI / l^2`; `ComputeODE2Eigenvalues` about the "
           "straight configuration.  Entries: `(w_flexarm - w_EXUDYN) / w_EXUDYN` of the first four frequencies "
           "(free joints | locked joints).  \"EXUDYN conv.\": the largest relative change of those EXUDYN "
           f"frequencies with {elements // 2} elements (mesh) and with `EA` x 10 (axial).", ""]
    for name, make in _arms().items():
        spec = ArmSpec.from_flexarm(make())
        for theta in configs:
            ref, conv = {}, {}
            for joints in ("free", "locked"):
                w = ExudynArm(spec, theta, elements=elements, joints=joints).frequencies(4)
                wc = ExudynArm(spec, theta, elements=elements // 2, joints=joints).frequencies(4)
                wa = ExudynArm(spec, theta, elements=elements, joints=joints, axial_factor=1e8).frequencies(4)
                ref[joints] = w
                conv[joints] = (_rel_change(wc, w).max(), _rel_change(wa, w).max())
            out.append(f"**{name}, theta = ({theta[0]:g}, {theta[1]:g}) rad.**  EXUDYN free (rad/s): "
                       + ", ".join(f"{v:.4f}" for v in ref["free"]) + "; locked: "
                       + ", ".join(f"{v:.4f}" for v in ref["locked"]) + ".  EXUDYN conv. free: mesh "
                       f"{_e(conv['free'][0])}, axial {_e(conv['free'][1])}; locked: mesh {_e(conv['locked'][0])}, "
                       f"axial {_e(conv['locked'][1])}.")
            out += ["", "| basis | m | free w1 | w2 | w3 | w4 | locked w1 | w2 | w3 | w4 |",
                    "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
            for basis in BASES:
                for m in MODES:
                    arm = make(modes=m, mode_boundary=basis)
                    cells = []
                    for joints in ("free", "locked"):
                        w = arm.natural_frequencies(theta, joints)[:4]
                        cells += [_e(v) for v in (w - ref[joints]) / ref[joints]]
                    out.append(f"| {basis} | {m} | " + " | ".join(cells) + " |")
            out.append("")
    return "\n".join(out)


# --------------------------------------------------------------------------- open loop
OPEN_LOOP = {
    # arm: (torque amplitudes (N m) at scale 1, EXUDYN elements, EXUDYN step (s))
    "liu2018": ((20.0, 5.0), 32, 2.5e-5),
    "geared_two_link": ((200.0, 50.0), 16, 5e-5),
}
SCALES = (0.01, 10.0, 30.0)
THETA0 = (0.0, 1.2)
PULSE, DURATION = 0.5, 1.0


def _rel_response(a, ref):
    """max |a - ref| / max |ref - ref(0)| for theta (n) and tip deflections (n)."""
    th = np.abs(a["theta"] - ref["theta"]).max(axis=0) / np.abs(ref["theta"] - ref["theta"][0]).max(axis=0)
    d = np.abs(a["tip_deflection"] - ref["tip_deflection"]).max(axis=0) / np.abs(ref["tip_deflection"]).max(axis=0)
    return np.concatenate([th, d])


def open_loop_section(quick=False):
    out = ["### Open-loop responses", "",
           f"Torque pulse `tau(t) = s A sin(2 pi t / {PULSE:g} s)` on `[0, {PULSE:g}] s` (one period), response to "
           f"t = {DURATION:g} s from rest at theta = ({THETA0[0]:g}, {THETA0[1]:g}) rad, undamped.  flexarm: RK4, "
           "step 2.5e-5 s (from 1e-4 s to 5e-5 s the entries change by <= 1 % of themselves).  EXUDYN: generalized-alpha "
           "(rho_inf = 0.98), index-3 constraints.  Entries: `max|x_flexarm - x_EXUDYN| / max|x_EXUDYN - x(0)|`, "
           "sampled every 1 ms, for theta_1, theta_2 and the tip deflections d_1, d_2; \"EXUDYN conv.\" rows are "
           "EXUDYN with half the elements (mesh) or twice the step (step) against its reference.  \"+ fs\" rows: "
           "flexarm with `geometric_nonlinearity=True` (foreshortening and geometric stiffening), the others "
           "without it (the paper's model).", ""]
    for name, make in _arms().items():
        amp, elements, step = OPEN_LOOP[name]
        if quick:
            elements, step = 8, 1e-4
        spec = ArmSpec.from_flexarm(make())
        for scale in SCALES:
            tau = torque_pulse(np.asarray(amp) * scale, PULSE)
            every = int(round(1e-3 / step))
            t0 = time.perf_counter()
            ref = ExudynArm(spec, THETA0, elements=elements).simulate(DURATION, step, torque=tau, record_every=every)
            mesh = ExudynArm(spec, THETA0, elements=elements // 2).simulate(DURATION, step, torque=tau,
                                                                            record_every=every)
            coarse = ExudynArm(spec, THETA0, elements=elements).simulate(DURATION, 2 * step, torque=tau,
                                                                         record_every=every // 2)
            cost = time.perf_counter() - t0
            span = np.abs(ref["theta"] - ref["theta"][0]).max(axis=0)
            defl = np.abs(ref["tip_deflection"]).max(axis=0)
            out += [f"**{name}, s A = ({amp[0] * scale:g}, {amp[1] * scale:g}) N m.**  EXUDYN ({elements} elements, "
                    f"step {step:g} s): max |theta - theta(0)| = {span[0]:.3g}, {span[1]:.3g} rad; max |d| = "
                    f"{defl[0]:.3g}, {defl[1]:.3g} m (d / l = {defl[0] / spec.length[0]:.1e}, "
                    f"{defl[1] / spec.length[1]:.1e}).", "",
                    "| model | m | theta_1 | theta_2 | d_1 | d_2 |", "|---|---:|---:|---:|---:|---:|",
                    "| EXUDYN conv. (mesh) | - | " + " | ".join(_e(v) for v in _rel_response(mesh, ref)) + " |",
                    "| EXUDYN conv. (step) | - | " + " | ".join(_e(v) for v in _rel_response(coarse, ref)) + " |"]
            for basis in ("payload", "servo"):
                for fs in (False, True):
                    for m in MODES:
                        arm = make(modes=m, mode_boundary=basis).replace(geometric_nonlinearity=fs)
                        fa = flexarm_open_loop(arm, tau, DURATION, 2.5e-5, record_every=40, theta0=THETA0)
                        label = f"flexarm {basis}" + (" + fs" if fs else "")
                        out.append(f"| {label} | {m} | " + " | ".join(_e(v) for v in _rel_response(fa, ref)) + " |")
            out.append("")
            print(f"  open loop {name} scale {scale:g}: EXUDYN {cost:.0f} s", file=sys.stderr)
    return "\n".join(out)


# --------------------------------------------------------------------------- closed loop
def _flexarm_closed(design, ctrl, traj, duration, plant):
    every = {2: 1, 4: 4, 6: 8}[plant.modes[0]]
    try:
        res = flexarm.simulate(design, ctrl, traj, duration=duration, dt=5e-4 / every, control_every=every,
                               plant=plant, save_every=every)
    except flexarm.SimulationDiverged as exc:
        return None, exc.time
    return {"theta": np.asarray(res.theta), "tip_deflection": np.asarray(res.tip_deflection)}, None


CLOSED_LOOP_DURATION = 1.6  # the maneuver (pi / 2 s at 2 rad/s) and its settling


def _cells(val, ref):
    """max |val - ref| (rad, m) with the relative value (to max |ref|) in brackets, theta_1..n, d_1..n."""
    n = ref["theta"].shape[0]
    step = max(1, round((val["theta"].shape[0] - 1) / (n - 1)))  # EXUDYN rows are per EXUDYN step
    val = {k: v[::step] for k, v in val.items()}
    k = min(n, val["theta"].shape[0])
    cells = []
    for field in ("theta", "tip_deflection"):
        d = np.abs(val[field][:k] - ref[field][:k]).max(axis=0)
        s = np.abs(ref[field][:k]).max(axis=0)
        cells += [f"{a:.1e} ({a / b:.0e})" for a, b in zip(d, s)]
    return cells


def closed_loop_section(quick=False):
    from math import pi

    duration = 0.5 if quick else CLOSED_LOOP_DURATION
    design = flexarm.cases.geared_two_link()
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(2.0, 2.0))
    dk = matched_bending_damping(design)
    spec = ArmSpec.from_flexarm(design, bending_damping=dk)
    # (elements, EXUDYN steps per 0.5 ms control period): reference, half the elements, twice the step
    runs = [(32, 8), (16, 8), (32, 4)] if not quick else [(8, 2), (4, 2), (8, 1)]
    label = lambda el, sub: f"EXUDYN {el} el., step {0.5 / sub:g} ms"  # noqa: E731
    ref_key = label(*runs[0])
    plants = [(f"flexarm {m} modes, 1 % modal damping (the default arm)", flexarm.cases.geared_two_link(modes=m))
              for m in (2, 4, 6)]
    plants += [(f"flexarm {m} modes, EXUDYN's damping", stiffness_proportional_plant(
        flexarm.cases.geared_two_link(modes=m), dk)) for m in (2, 4)]
    out = ["### Closed loop", "",
           "The paper's three controllers with the paper's settings (`flexarm.controllers.from_paper(name, arm)`), "
           "designed on the default arm `geared_two_link()` (2 modes, \"payload\", 1 % modal damping), control period "
           f"0.5 ms, maneuver to (pi/3, pi/4) rad at 2 rad/s, {duration:g} s.  Plants: the default arm with its 1 % "
           "modal damping in flexarm (2, 4 or 6 modes, RK4 at 0.5, 0.125, 0.0625 ms); EXUDYN's cable with its "
           "stiffness-proportional bending damping `d_K = 2 zeta EI_i / omega_i1` (the same damping as flexarm's on "
           "each link's first clamped-mass mode, more on higher modes: "
           f"d_K = {dk[0]:.1f}, {dk[1]:.1f} N m^2 s; `exudyn_reference.matched_bending_damping`), where the controller "
           "is flexarm's plain-Python loop (`flexarm.simulation._reference.ReferenceController`) called from the "
           "pre-step user function, fed the joint angles and rates and the design modes fitted to the cable's "
           "deflection; and flexarm with EXUDYN's damping model, `D = (d_K / EI) K` "
           "(`exudyn_reference.stiffness_proportional_plant`; 2 and 4 modes: with 6 the stiffly damped top modes "
           "exceed RK4's stability bound).  Entries: max |dtheta_i| (rad) and max |d d_i| (m) against "
           f"{ref_key}, relative in brackets (to max |theta_i|, max |d_i|); the first two rows of every controller are "
           "EXUDYN's own convergence (half the elements, twice the step), to be read beside every difference.", "",
           "| controller | run | theta_1 | theta_2 | d_1 | d_2 |", "|---|---|---:|---:|---:|---:|"]
    for name in ("pd", "adrc-pd", "adrc-npd"):
        ctrl = flexarm.controllers.from_paper(name, design)
        ex = {}
        for elements, sub in runs:
            try:
                ex[label(elements, sub)] = closed_loop(design, ctrl, traj, duration, spec, elements=elements,
                                                       substeps=sub, record_every=1)
            except SolverStopped as exc:  # the solver stops when the loop diverges
                ex[label(elements, sub)] = exc
        ref = ex.pop(ref_key)
        rows = list(ex.items())
        for key, plant in plants:
            res, t_div = _flexarm_closed(design, ctrl, traj, duration, plant)
            rows.append((key, res if res is not None else f"diverged at t = {t_div:.3f} s"))
        if isinstance(ref, Exception):
            out.append(f"| {name} | {ref_key} | {_stopped(ref)} | | | |")
            continue
        for key, val in rows:
            if isinstance(val, (Exception, str)):
                out.append(f"| {name} | {key} | {val if isinstance(val, str) else _stopped(val)} | | | |")
                continue
            out.append(f"| {name} | {key} | " + " | ".join(_cells(val, ref)) + " |")
    out.append("")
    if not quick:
        out += long_run_table(design, traj, spec)
    return "\n".join(out)


LONG_RUN = 3.0


def _late(rows, t_end):
    """'stable' or 'unstable' (d_1 in the last third > 10 x the first third) with max |d_1| in the last third."""
    d = np.abs(rows["tip_deflection"][:, 0])
    k = d.size * 2 // 3
    grown = d[k:].max() > 10 * d[: d.size // 3].max()
    return f"{'unstable' if grown else 'stable'}: max |d_1| after {t_end * 2 / 3:g} s = {d[k:].max():.1e} m"


def long_run_table(design, traj, spec):
    """3 s runs: damped plants stay stable; the undamped one carries a slowly growing spillover mode."""
    from flexarm.analysis.linearization import linearize_closed_loop

    out = [f"**Long run, {LONG_RUN:g} s.** Damped as above (EXUDYN 16 el., 62.5 us; flexarm 1 % modal), and flexarm's "
           "6-mode plant undamped; last column: the spectral abscissa (1/s) of the linearised sampled loop at "
           "theta = (0, 0), 6-mode plant, undamped / 1 % damped (`flexarm.analysis.linearize_closed_loop`, "
           "`sampled=True`), with the frequency (rad/s) of its least stable eigenvalue.", "",
           "| controller | EXUDYN damped | flexarm 2 modes | flexarm 4 modes | flexarm 6 modes | flexarm 6 modes, "
           "undamped | linear: undamped / damped |", "|---|---|---|---|---|---|---|"]
    for name in ("pd", "adrc-pd", "adrc-npd"):
        ctrl = flexarm.controllers.from_paper(name, design)
        cells = []
        try:
            cells.append(_late(closed_loop(design, ctrl, traj, LONG_RUN, spec, elements=16, substeps=8), LONG_RUN))
        except SolverStopped as exc:
            cells.append(_stopped(exc))
        for m, z in ((2, 0.01), (4, 0.01), (6, 0.01), (6, 0.0)):
            res, t_div = _flexarm_closed(design, ctrl, traj, LONG_RUN, flexarm.cases.geared_two_link(modes=m,
                                                                                                 damping_ratio=z))
            cells.append(f"diverged at t = {t_div:.3f} s" if res is None else _late(res, LONG_RUN))
        lin = []
        for z in (0.0, 0.01):
            lc = linearize_closed_loop(ctrl, (0.0, 0.0), plant=flexarm.cases.geared_two_link(modes=6, damping_ratio=z),
                                       sampled=True)
            lin.append(f"{lc.spectral_abscissa:+.2f} ({lc.table()[0]['frequency']:.0f})")
        cells.append(" / ".join(lin))
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    out.append("")
    return out


def _stopped(exc):
    if isinstance(exc, SolverStopped):
        return f"diverged: EXUDYN's Newton iteration failed after t = {exc.time:.4f} s"
    return f"failed: {type(exc).__name__}: {exc}"


SECTIONS = {"frequencies": frequencies_section, "open-loop": open_loop_section, "closed-loop": closed_loop_section}


def write_section(name, text, path=DOC):
    """Replace the text between ``<!-- BEGIN name -->`` and ``<!-- END name -->`` in the doc."""
    doc = path.read_text()
    begin, end = f"<!-- BEGIN {name} -->", f"<!-- END {name} -->"
    if begin not in doc or end not in doc:
        raise ValueError(f"{path} has no {begin} ... {end} block")
    head, rest = doc.split(begin, 1)
    _, tail = rest.split(end, 1)
    path.write_text(f"{head}{begin}\n{text}\n{end}{tail}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--section", choices=["all", *SECTIONS], default="all")
    p.add_argument("--quick", action="store_true", help="coarse EXUDYN meshes and steps (smoke run)")
    p.add_argument("--write", action="store_true", help=f"write the tables into {DOC.relative_to(ROOT)}")
    args = p.parse_args(argv)
    names = list(SECTIONS) if args.section == "all" else [args.section]
    for name in names:
        t0 = time.perf_counter()
        text = SECTIONS[name](quick=args.quick)
        print(text)
        print(f"[{name}: {time.perf_counter() - t0:.0f} s]", file=sys.stderr)
        if args.write:
            write_section(name, text)


if __name__ == "__main__":
    main()
