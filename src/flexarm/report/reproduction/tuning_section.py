"""[report] The section "Tuned and payload-aware designs" of the extended report and its figure.

The numbers come from :func:`flexarm.experiments.reproduce.study_tuning.run_tuning_study` (issue 12: the
paper's two open problems, parameter tuning and the uncertain payload, on the default arm).
"""

from __future__ import annotations

import math

import numpy as np

from ...experiments.reproduce.study_tuning import LABELS, PAYLOADS, SPEEDS, _t

__all__ = ["figure", "write_section"]


def figure(path, mc, designs, s, rows):
    """``ext_tuning.png``: the Monte Carlo settled fraction versus time and the settling times of the paper's maneuvers."""
    from .figures import _plt

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    t = np.linspace(0, s.duration, 61)
    for d in designs:
        axes[0].plot(t, 100 * np.array(mc[d]["curve"]), label=LABELS[d])
    axes[0].set_xlabel("t [s]")
    axes[0].set_ylabel("draws settled within the band [%]")
    axes[0].set_title(f"Monte Carlo, {mc[designs[0]]['draws']} draws of EI, rho, payload (omega = {s.speed:g} rad/s)")
    axes[0].grid(True, alpha=0.3)
    axes[0].legend()
    labels = [f"omega {w:g}\n+{p:g} kg" for w in SPEEDS for p in PAYLOADS]
    x = np.arange(len(labels))
    width = 0.8 / len(designs)
    for i, d in enumerate(designs):
        vals = [next(r for r in rows if r["design"] == d and r["speed"] == w and r["payload"] == p) for w in SPEEDS
                for p in PAYLOADS]
        y = [r["settling_time"] if r["settled"] else s.duration for r in vals]
        bars = axes[1].bar(x + (i - (len(designs) - 1) / 2) * width, y, width, label=LABELS[d])
        for b, r in zip(bars, vals):
            if not r["settled"]:
                axes[1].text(b.get_x() + b.get_width() / 2, s.duration, "not\nsettled", ha="center", va="bottom",
                             fontsize=7)
    axes[1].set_xticks(x, labels)
    axes[1].set_ylabel("settling time, worst joint [s]")
    axes[1].set_ylim(0, s.duration * 1.25)
    axes[1].set_title("The paper's maneuvers")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=s.figure_dpi)
    plt.close(fig)


def write_section(doc, data: dict, number) -> None:
    """Append the section to the report Document ``doc`` (heading ``number``)."""
    designs = data["designs"]
    doc.h(1, f"{number}. Tuned and payload-aware designs")
    shipped = data.get("shipped") or {}
    intro = (f"The paper's two open problems (section 5): how to adjust the parameters, and how to handle the "
             f"uncertain payload. On the arm **{data['case']}**, all designed on the nominal arm: the paper's "
             f"settings; the payload-aware scheme (`adrc-payload`: the paper's settings with the decoupling law "
             f"updated from an online recursive-least-squares estimate of the payload, docs/payload.md)")
    if shipped:
        intro += "; and the designs `flexarm tune` chose (docs/tuning.md): " + "; ".join(
            f"{LABELS[d]} ({v['name']}: " + ", ".join(f"`{k} = {_short(x)}`" for k, x in v["params"].items())
            + f"; `{v['file']}`)" for d, v in shipped.items())
    else:
        intro += " (no tuned design is shipped for this arm)"
    doc.p(intro + ".")
    hdr = ["omega [rad/s]", "payload [kg]", "design", "settling [s]", "overshoot [%]", "RMS error [rad]",
           "peak torque [N m] j1 / j2", "stable (theta_2 grid)", "min vector margin",
           "estimate converged: stable, min vector margin"]
    body = []
    for r in data["maneuvers"]:
        body.append([f"{r['speed']:g}", f"{r['payload']:g}", data["labels"][r["design"]],
                     f"{r['settling_time']:.2f}" if r["settled"] else ("not settled" if r["status"] == "ok" else r["status"]),
                     _f(r["overshoot"]), _f(r["rms_error"]), " / ".join(_f(v, 4) for v in r["peak_torque"]),
                     str(r["linear_stable"]), _f(min(r["linear_vector_margin"])),
                     "—" if r.get("converged_stable") is None else
                     f"{r['converged_stable']}, {_f(r['converged_vector_margin'])}"])
    doc.table(hdr, body, caption="The paper's maneuvers: worst joint; linearised sampled loop for that plant")
    mc = data["montecarlo"]
    ms = data["mc_settings"]
    doc.table(["design"] + [f"settled by {t:g} s" for t in data["settle_times"]] + ["diverged"],
              [[data["labels"][d]] + [f"{100 * mc[d][f'settled_by_{t:g}']:.1f} %" for t in data["settle_times"]]
               + [mc[d]["diverged"]] for d in designs],
              caption=f"Monte Carlo: {ms['draws']} draws (seed {ms['seed']}) of EI x U{tuple(ms['ei_range'])}, rho x "
                      f"U{tuple(ms['rho_range'])}, payload U{tuple(ms['payload_range'])} kg at omega = {ms['speed']:g} "
                      f"rad/s (the draws of the Monte Carlo study above)")
    doc.img("ext_tuning.png", "tuned and payload-aware designs",
            "Left: fraction of the Monte Carlo draws settled by time t. Right: settling time on the paper's maneuvers.")
    doc.ul(data["verdict"])


def _short(v):
    if isinstance(v, list):
        return "[" + ", ".join(_short(x) for x in v) + "]"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _f(v, digits=3):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v:.{digits}g}"
