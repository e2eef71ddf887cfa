"""[experiments] ``flexarm reproduce --extended``: "Tuned and payload-aware designs" (the paper's two open problems).

Three designs side by side on the arm of the robustness studies, every one designed on the nominal arm:

* **paper** -- the paper's ADRC-NPD with its section 4.1 settings (``from_paper("adrc-npd", arm)``);
* **tuned** -- the design ``flexarm tune`` chose for this arm (:data:`TUNED_DESIGNS`: a design file shipped with
  flexarm, written by ``flexarm tune examples/specs/tune_default_arm_npd.toml``; its header says how);
* **payload-aware** -- the paper's settings with the decoupling law updated from an online estimate of the payload
  (``"adrc-payload"``, :mod:`flexarm.control.payload`);
* **tuned payload-aware** -- ``"adrc-payload"`` with the parameters ``flexarm tune`` chose for it
  (``examples/specs/tune_default_arm_payload.toml``: the linear checks include the loop with the estimate
  converged), when a design is shipped for the arm.

On (1) the paper's maneuvers (omega = 2 and 50 rad/s) with the paper's payloads (0 and +24.75 kg): worst-joint
settling time (2 % band), overshoot, RMS error, peak torque, and the linearised sampled loop's stability and
vector margins over a theta_2 grid for each plant (for the payload-aware designs also with the estimate
converged to the plant's payload: ``initial_payload`` = payload); (2) the Monte Carlo of the robustness studies (the same
draws of EI, rho and payload, :func:`flexarm.experiments.reproduce.extended.mc_draws`): the fraction of draws
settled within the band by 3 s and by 6 s.  The verdicts are computed from the numbers, and say where a design
does not help.
"""

from __future__ import annotations

import math
import time
from math import pi
from pathlib import Path

import numpy as np

__all__ = ["run_tuning_study", "TUNED_DESIGNS", "DESIGNS", "tuned_design"]

#: Shipped tuned designs, by case name and design (files in ``flexarm/experiments/reproduce/data``).
TUNED_DESIGNS = {"geared_two_link": {"tuned": "tuned_geared_two_link.toml",
                                     "tuned-payload-aware": "tuned_payload_geared_two_link.toml"}}
#: The designs compared, in table order.
DESIGNS = ("paper", "tuned", "payload-aware", "tuned-payload-aware")
LABELS = {"paper": "paper's settings (ADRC-NPD)", "tuned": "tuned ADRC-NPD", "payload-aware": "payload-aware (RLS)",
          "tuned-payload-aware": "tuned payload-aware"}
#: Designs with an online payload estimate (``initial_payload`` parameter).
PAYLOAD_AWARE = ("payload-aware", "tuned-payload-aware")
SPEEDS = (2.0, 50.0)
PAYLOADS = (0.0, 24.75)
SETTLE_TIMES = (3.0, 6.0)  # the stated times; those beyond the record length are replaced by the record length
THETA2_POINTS = 6


def tuned_design(case_name: str, design: str = "tuned"):
    """``(name, params, file)`` of the shipped tuned design of ``case_name``, or None."""
    from ..tune.design import load_design

    f = TUNED_DESIGNS.get(case_name, {}).get(design)
    if f is None:
        return None
    path = Path(__file__).parent / "data" / f
    d = load_design(path)
    return d["name"], d["params"], f"flexarm/experiments/reproduce/data/{f}"


def _controllers(arm, name):
    from ...control.composite import build, from_paper

    out = {"paper": from_paper("adrc-npd", arm)}
    shipped = {}
    for d in ("tuned", "tuned-payload-aware"):
        td = tuned_design(name, d)
        if td is not None:
            shipped[d] = td
    if "tuned" in shipped:
        out["tuned"] = build(shipped["tuned"][0], arm, **shipped["tuned"][1])
    out["payload-aware"] = build("adrc-payload", arm)
    if "tuned-payload-aware" in shipped:
        out["tuned-payload-aware"] = build(shipped["tuned-payload-aware"][0], arm, **shipped["tuned-payload-aware"][1])
    return out, shipped


def _linear(ctrl, arm, payload, dt, initial_payload=None):
    """Worst spectral abscissa over the theta_2 grid and min vector margin (at theta_2 = 0 and pi) for a plant."""
    from ...analysis.case_criteria import theta2_grid
    from ...analysis.linearization import joint_loop_margins, linearize_sampled

    plant = arm.with_payload_increase(payload) if payload else arm
    margins = {t2: joint_loop_margins(ctrl, (0.0, t2), plant=plant, sampled=True, dt=dt, points=600,
                                      method="numerical") for t2 in (0.0, pi)}
    worst = -math.inf
    for t2 in theta2_grid(THETA2_POINTS):
        t2 = float(t2)
        # where the margins were taken their linearisation gives the spectral abscissa too (one, not two)
        lin = margins[t2] if t2 in margins else linearize_sampled(ctrl, (0.0, t2), plant=plant, dt=dt)
        worst = max(worst, float(lin.spectral_abscissa))
    sm = [min(float(m.sm[j]) for m in margins.values()) for j in range(arm.n_joints)]
    return {"spectral_abscissa": worst, "stable": worst < 0, "vector_margin": sm}


def run_tuning_study(out_dir, settings, workers: int = 1, progress: bool = True, figure=None) -> dict:
    """Run the section's runs and linear analyses; write ``ext_tuning*.csv`` and ``ext_tuning.png``; plain data."""
    from ...control.composite import build
    from ...simulation.compilation import compile_simulator
    from .extended import ExtRun, _execute, default_payload_range, mc_draws, resolve_extended_case, settle_fraction
    from .extended import settle_time_of, worst
    from .runner import write_csv

    t0 = time.perf_counter()
    out = Path(out_dir)
    arm, name, origin = resolve_extended_case(settings.case)
    ctrls, shipped = _controllers(arm, name)
    designs = [d for d in DESIGNS if d in ctrls]
    s = settings
    settle_times = sorted({min(t, s.duration) for t in SETTLE_TIMES})
    payload_range = s.payload_range if s.payload_range is not None else default_payload_range(arm)
    draws = mc_draws(s, payload_range)
    arms = {"study": arm}
    controllers = {("study", d, "applied"): ctrls[d] for d in designs}
    runs = {}
    for d in designs:
        for w in SPEEDS:
            for p in PAYLOADS:
                runs["man", d, w, p] = (ExtRun(controller=d, payload=p, modal=False), w)
        for dr in draws:
            runs["mc", d, dr["draw"]] = (ExtRun(controller=d, ei_scale=dr["ei_scale"], rho_scale=dr["rho_scale"],
                                                payload=dr["payload"], draw=dr["draw"], modal=False), s.speed)
    # the tuned and payload-aware designs are compositions of their own: on a cold cache compile each loop once (in
    # parallel processes) before the runs, rather than in every worker at once
    compile_simulator(arm, [ctrls[d] for d in designs], workers=workers, progress=progress)
    outcomes = {}
    for w in sorted({v[1] for v in runs.values()}):
        sub = [r for r, ww in runs.values() if ww == w]
        chunks = [sub[i:i + s.mc_chunk] for i in range(0, len(sub), s.mc_chunk)]
        res = _execute(chunks, arms, controllers, s.replace(speed=w), workers, progress,
                       f"extended: tuned and payload-aware designs, omega {w:g}")
        outcomes.update({(k, w): v for k, v in res.items()})

    def get(key):
        run, w = runs[key]
        return outcomes[(run.key, w)]

    # (1) maneuvers
    rows = []
    for w in SPEEDS:
        for p in PAYLOADS:
            for d in designs:
                o = get(("man", d, w, p))
                ts = settle_time_of(o)
                rows.append({"speed": w, "payload": p, "design": d, "status": o["status"],
                             "settling_time": ts, "settled": math.isfinite(ts),
                             "overshoot": worst(o, "overshoot"), "rms_error": worst(o, "rms_error"),
                             "peak_torque": [m["peak_torque"] for m in o["metrics"]],
                             "settling_time_joints": [m["settling_time"] for m in o["metrics"]],
                             "overshoot_joints": [m["overshoot"] for m in o["metrics"]]})
    # linear analysis per design and plant (the payload-aware design also with its estimate converged)
    linear, converged = {}, {}
    for d in designs:
        for p in PAYLOADS:
            linear[d, p] = _linear(ctrls[d], arm, p, s.dt)
            if d in PAYLOAD_AWARE and p:
                params = shipped["tuned-payload-aware"][1] if d == "tuned-payload-aware" else {}
                converged[d, p] = _linear(build("adrc-payload", arm, **{**params, "initial_payload": p}), arm, p, s.dt)
    for r in rows:
        r.update({f"linear_{k}": v for k, v in linear[r["design"], r["payload"]].items()})
        c = converged.get((r["design"], r["payload"]))
        r["converged_stable"] = None if c is None else c["stable"]
        r["converged_vector_margin"] = None if c is None else min(c["vector_margin"])
        r["converged_spectral_abscissa"] = None if c is None else c["spectral_abscissa"]
    # (2) Monte Carlo
    mc = {}
    mc_rows = []
    for d in designs:
        outs = [get(("mc", d, dr["draw"])) for dr in draws]
        mc[d] = {"draws": len(outs), "diverged": sum(o["status"] != "ok" for o in outs),
                 **{f"settled_by_{t:g}": settle_fraction(outs, t) for t in settle_times},
                 "curve": [settle_fraction(outs, float(t)) for t in np.linspace(0, s.duration, 61)]}
        for dr, o in zip(draws, outs):
            mc_rows.append({**dr, "design": d, "status": o["status"], "settle_time": settle_time_of(o),
                            "overshoot": worst(o, "overshoot"), "rms_error": worst(o, "rms_error")})
    write_csv(out / "ext_tuning_maneuvers.csv",
              [{k: (", ".join(f"{x:.6g}" for x in v) if isinstance(v, list) else v) for k, v in r.items()}
               for r in rows])
    write_csv(out / "ext_tuning_montecarlo.csv", mc_rows)
    if figure is not None:  # the report stage's drawing (flexarm.report.reproduction.tuning_section)
        figure(out / "ext_tuning.png", mc, designs, s, rows)
    verdict = _verdicts(rows, mc, designs, linear, converged, s, settle_times)
    return {"case": name, "origin": origin, "designs": designs, "labels": {d: LABELS[d] for d in designs},
            "shipped": {d: {"name": v[0], "params": v[1], "file": v[2]} for d, v in shipped.items()},
            "payload_aware": ctrls["payload-aware"].decoupling.describe(), "speeds": list(SPEEDS),
            "payloads": list(PAYLOADS), "maneuvers": rows, "linear": {f"{d}|{p:g}": v for (d, p), v in linear.items()},
            "linear_converged": {f"{d}|{p:g}": v for (d, p), v in converged.items()}, "montecarlo": mc,
            "mc_settings": {"draws": s.draws, "seed": s.seed, "ei_range": list(s.ei_range),
                            "rho_range": list(s.rho_range), "payload_range": list(payload_range), "speed": s.speed},
            "settle_times": settle_times, "verdict": verdict, "elapsed_s": time.perf_counter() - t0,
            "files": ["ext_tuning.png"] * (figure is not None) + ["ext_tuning_maneuvers.csv", "ext_tuning_montecarlo.csv"]}


def _t(v):
    """A settling time as text (``"not settled"`` when infinite)."""
    return "not settled" if not math.isfinite(v) else f"{v:.2f} s"


def _verdicts(rows, mc, designs, linear, converged, s, settle_times):
    out = []
    ref = {(r["speed"], r["payload"]): r for r in rows if r["design"] == "paper"}
    for d in designs:
        if d == "paper":
            continue
        better, worse, same = [], [], []
        for r in rows:
            if r["design"] != d:
                continue
            b = ref[r["speed"], r["payload"]]
            tag = f"omega {r['speed']:g}, +{r['payload']:g} kg"
            ts_r = r["settling_time"] if r["settled"] else math.inf
            ts_b = b["settling_time"] if b["settled"] else math.inf
            if ts_r < ts_b * 0.98 or (math.isfinite(ts_r) and not math.isfinite(ts_b)):
                better.append(f"{tag} ({_t(ts_b)} -> {_t(ts_r)})")
            elif ts_r > ts_b * 1.02 or (math.isfinite(ts_b) and not math.isfinite(ts_r)):
                worse.append(f"{tag} ({_t(ts_b)} -> {_t(ts_r)})")
            else:
                same.append(tag)
        text = f"{LABELS[d][0].upper() + LABELS[d][1:]} against the paper's settings, settling time (worst joint): "
        text += ("faster at " + "; ".join(better) if better else "faster nowhere")
        text += (". Slower at " + "; ".join(worse) if worse else "")
        text += (". No change (within 2 %) at " + "; ".join(same) if same else "") + "."
        out.append(text)
        f = {t: (mc[d][f"settled_by_{t:g}"], mc["paper"][f"settled_by_{t:g}"]) for t in settle_times}
        out.append(f"Monte Carlo ({mc[d]['draws']} draws): settled by " + ", ".join(
            f"{t:g} s {100 * a:.1f} % vs {100 * b:.1f} %" for t, (a, b) in f.items())
            + (" -- no better than the paper's settings here" if all(a <= b for a, b in f.values()) else "")
            + f"; diverged {mc[d]['diverged']} vs {mc['paper']['diverged']}.")
        lin = [(p, linear[d, p], linear["paper", p]) for p in PAYLOADS]
        out.append("Linearised loop over theta_2: " + "; ".join(
            f"+{p:g} kg: {'stable' if a['stable'] else 'UNSTABLE'}, min vector margin {min(a['vector_margin']):.3f} "
            f"(paper's {min(b['vector_margin']):.3f})" for p, a, b in lin) + ".")
    for (d, p), c in converged.items():
        txt = (f"{LABELS[d][0].upper() + LABELS[d][1:]} with its estimate converged (+{p:g} kg in the decoupling law, "
               f"+{p:g} kg plant), linearised over theta_2: ")
        if c["stable"]:
            txt += f"stable, min vector margin {min(c['vector_margin']):.3f}."
        else:
            txt += (f"UNSTABLE (largest real part {c['spectral_abscissa']:+.3g} 1/s): the heavier arm's flexible modes "
                    f"come down towards the ESO bandwidth and the correct, larger inertia in the decoupling law raises "
                    f"the loop gain there (with the estimate frozen there a small perturbation grows at that rate; "
                    f"tests/test_payload.py).")
            other = converged.get(("tuned-payload-aware", p)) if d == "payload-aware" else None
            if other is not None:
                txt += (" The tuned payload-aware design, whose tuning checked this loop, is "
                        + ("stable there." if other["stable"] else "not stable there either."))
        out.append(txt)
    if any(d in designs for d in PAYLOAD_AWARE):
        out.append("At omega = 50 rad/s the maneuver is nearly a step the drives cannot follow: the flexible modes "
                   "dominate the joint torques and the rigid-body regression learns little of the payload "
                   "(docs/payload.md).")
    return out
