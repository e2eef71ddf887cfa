"""[experiments] Design quantities of section 4.1, ours next to the paper's."""

from __future__ import annotations

import math

import numpy as np

from ...control import eso_gains
from ...model.timescale import perturbation_parameter
from . import paper
from .config import CONTROLLER_LABELS, CONTROLLERS

__all__ = ["slow_loop_bandwidth", "design_quantities"]


def slow_loop_bandwidth(kp: float, kd: float) -> float:
    r"""-3 dB bandwidth (rad/s) of the closed slow loop without feedforward, ``(kd s + kp) / (s^2 + kd s + kp)``.

    ``|G(j w)|^2 = 1/2`` gives ``w^4 - (2 kp + kd^2) w^2 - kp^2 = 0``, so
    ``w^2 = [(2 kp + kd^2) + sqrt((2 kp + kd^2)^2 + 4 kp^2)] / 2``; for the
    paper's kp = 6.25, kd = 5 (poles at -2.5) this is 6.206 rad/s (the paper: 6.20).
    """
    kp, kd = float(kp), float(kd)
    if kp <= 0 or kd <= 0:
        raise ValueError(f"kp and kd must be > 0, got {kp!r}, {kd!r}")
    b = 2.0 * kp + kd * kd
    return math.sqrt(0.5 * (b + math.sqrt(b * b + 4.0 * kp * kp)))


def _fmt(v, digits=4):
    if v is None:
        return "—"
    if isinstance(v, str):
        return v
    if isinstance(v, (list, tuple, np.ndarray)):
        return "(" + ", ".join(_fmt(x, digits) for x in v) + ")"
    v = float(v)
    if not math.isfinite(v):
        return "—"
    return f"{v:.{digits}g}"


def _per_controller(controllers, names, getter, digits=4):
    values = {n: getter(controllers[n]) for n in names if n in controllers}
    texts = {n: _fmt(v, digits) for n, v in values.items()}
    if len(set(texts.values())) == 1:
        return next(iter(texts.values())), next(iter(values.values()))
    return "; ".join(f"{CONTROLLER_LABELS[n]}: {t}" for n, t in texts.items()), {n: v for n, v in values.items()}


def design_quantities(arm, controllers, mu_resolution=None) -> dict:
    """Rows ``{quantity, unit, ours, paper, note, value}`` and the K_f comparison, as plain data.

    ``value`` is the machine-readable number (or list, or per-controller dict); ``ours`` is its text.
    """
    pp = perturbation_parameter(arm, resolution=mu_resolution)
    adrc = [n for n in ("adrc-pd", "adrc-npd") if n in controllers]
    rows = []

    def add(quantity, unit, ours_text, value, paper_value, note="", paper_text=None):
        rows.append({"quantity": quantity, "unit": unit, "ours": ours_text, "value": value,
                     "paper": paper_text or _fmt(paper_value), "paper_value": paper_value, "note": note})

    add("perturbation parameter mu (Eq. 2)", "s", _fmt(pp.mu), pp.mu, paper.DESIGN["mu_s"],
        "theta_2 gridded over [0, 2 pi] (73 points) and refined; M does not depend on theta_1")
    add("smallest natural frequency (joints free, Eq. 2)", "rad/s", _fmt(pp.omega_min), pp.omega_min,
        paper.DESIGN["omega_min_rad_s"], f"attained at theta = {_fmt(list(pp.theta))} rad", paper_text="59.81")
    straight = np.zeros(arm.n_joints)
    for label, theta in (("straight arm", straight), ("mu configuration", pp.theta)):
        free = arm.natural_frequencies(theta, "free")
        locked = arm.natural_frequencies(theta, "locked")
        add(f"natural frequencies, joints free, {label}", "rad/s", _fmt(list(free)), free.tolist(), None,
            "the paper states only the smallest over the operating range")
        add(f"natural frequencies, joints locked, {label}", "rad/s", _fmt(list(locked)), locked.tolist(), None,
            "joints held fixed (what a stiff joint servo sees)")
    add("clamped-mass mode frequencies per link", "rad/s",
        "; ".join(f"link {i + 1}: {_fmt(list(f))}" for i, f in enumerate(arm.mode_frequencies())),
        [f.tolist() for f in arm.mode_frequencies()], None, "assumed modes of each link (payload boundary)")
    text, value = _per_controller(controllers, adrc, lambda c: list(c.kp))
    add("kp (virtual-control P gain)", "1/s^2", text, value, paper.DESIGN["kp"], "per joint")
    text, value = _per_controller(controllers, adrc, lambda c: list(c.kd))
    add("kd (virtual-control D gain)", "1/s", text, value, paper.DESIGN["kd"], "per joint")
    text, value = _per_controller(controllers, adrc, lambda c: [r.real for r in np.roots([1.0, c.kd[0], c.kp[0]])])
    add("slow closed-loop poles (joint 1)", "1/s", text, value, (-2.5, -2.5), "roots of s^2 + kd s + kp")
    text, value = _per_controller(controllers, adrc,
                                  lambda c: [slow_loop_bandwidth(p, d) for p, d in zip(c.kp, c.kd)])
    add("slow-loop bandwidth", "rad/s", text, value, paper.DESIGN["slow_bandwidth_rad_s"],
        "-3 dB bandwidth of (kd s + kp)/(s^2 + kd s + kp) (closed slow loop without the feedforward term), "
        "exact root of |G(jw)|^2 = 1/2; per joint", paper_text="6.20")
    text, value = _per_controller(controllers, adrc, lambda c: list(c.eso_omega0))
    add("ESO bandwidth omega_0", "rad/s", text, value, paper.DESIGN["eso_omega0"], "observer poles at -omega_0, per joint")
    text, value = _per_controller(controllers, adrc,
                                  lambda c: eso_gains(c.eso_omega0[0], 2 + c.eso_extended_states).tolist(), 6)
    add("ESO gains beta_1, beta_2, beta_3 (joint 1)", "1/s, 1/s^2, 1/s^3", text, value, paper.DESIGN["eso_gains"],
        "flexarm.control.eso_gains(omega_0, 2 + m): (s + omega_0)^(2+m), m = 1 extended state")
    text, value = _per_controller(controllers, adrc,
                                  lambda c: [[c.td_r1[i], c.td_h10[i], c.td_r2[i], c.td_h20[i]] for i in range(len(c.kp))])
    add("TD parameters (r1, h10, r2, h20) per joint", "", text, value, [list(paper.TD[1]), list(paper.TD[2])], "")
    if "adrc-npd" in controllers:
        c = controllers["adrc-npd"]
        v = [[c.alpha_p[i], c.alpha_d[i], c.delta_p[i], c.delta_d[i]] for i in range(len(c.kp))]
        add("NPD parameters (alpha_p, alpha_d, delta_p, delta_d) per joint", "", _fmt(v), v,
            [list(paper.NPD[1]), list(paper.NPD[2])], "ADRC-NPD")
    if "pd" in controllers:
        c = controllers["pd"]
        v = [list(c.torque_kp), list(c.torque_kd)]
        add("PD baseline torque gains ((K_P,1, K_P,2), (K_D,1, K_D,2))", "N m/rad, N m s/rad", _fmt(v), v, None,
            "the paper's Ref. [14] law is not printed; kp M_ii, kd M_ii at the initial configuration")
    text, value = _per_controller(controllers, list(controllers), lambda c: [list(c.lqr_Q), list(c.lqr_R)])
    add("LQR weights (Q_f, R_f) diagonals", "", text, value, [list(paper.LQR_Q), list(paper.LQR_R)], "")
    text, value = _per_controller(controllers, list(controllers), lambda c: list(c.lqr_theta))
    add("LQR design configuration", "rad", text, value, None, "where mu is attained (the paper does not say)")
    add("RK4 step = control period", "s", _fmt(paper.DESIGN["dt_s"]), paper.DESIGN["dt_s"], paper.DESIGN["dt_s"], "")

    # time-scale separation, from the numbers above
    c0 = controllers[adrc[0]] if adrc else next(iter(controllers.values()))
    bw = slow_loop_bandwidth(c0.kp[0], c0.kd[0])
    locked_min = float(min(arm.natural_frequencies(straight, "locked")[0], arm.natural_frequencies(pp.theta, "locked")[0]))
    separation = {
        "slow_bandwidth_rad_s": bw,
        "eso_omega0_rad_s": float(c0.eso_omega0[0]),
        "omega_min_free_rad_s": float(pp.omega_min),
        "lowest_locked_rad_s": locked_min,
        "free_over_bandwidth": float(pp.omega_min) / bw,
        "locked_over_bandwidth": locked_min / bw,
        "locked_over_eso": locked_min / float(c0.eso_omega0[0]),
    }
    add("separation: smallest free frequency / slow-loop bandwidth", "", _fmt(separation["free_over_bandwidth"], 3),
        separation["free_over_bandwidth"], paper.DESIGN["omega_min_rad_s"] / paper.DESIGN["slow_bandwidth_rad_s"],
        "the paper's premise (section 2.2): bandwidth much smaller than the first flexible mode")
    add("separation: lowest locked-joint frequency / slow-loop bandwidth", "", _fmt(separation["locked_over_bandwidth"], 3),
        separation["locked_over_bandwidth"], None, "< 1 means a flexible mode of the held arm is inside the slow loop")
    add("separation: lowest locked-joint frequency / ESO omega_0", "", _fmt(separation["locked_over_eso"], 3),
        separation["locked_over_eso"], None, "< 1 means a flexible mode of the held arm is inside the ESO bandwidth")

    # K_f
    kf = {n: np.asarray(c.K_f) for n, c in controllers.items()}
    names = list(kf)
    same = all(kf[n].shape == kf[names[0]].shape and np.allclose(kf[n], kf[names[0]], rtol=1e-12, atol=1e-14)
               for n in names)
    ours = kf["adrc-npd" if "adrc-npd" in kf else names[0]]
    kf_out = {"ours": ours.tolist(), "paper": paper.K_F.tolist(), "same_for_all_controllers": bool(same),
              "per_controller": None if same else {n: v.tolist() for n, v in kf.items()},
              "columns": [f"z_f,{lab}" for lab in arm.coordinate_labels()[arm.n_joints:]]
              + [f"dz_f,{lab}/dsigma" for lab in arm.coordinate_labels()[arm.n_joints:]]}
    if ours.shape == paper.K_F.shape:
        kf_out["max_abs_difference"] = float(np.max(np.abs(ours - paper.K_F)))
        kf_out["max_abs_ours"] = float(np.max(np.abs(ours)))
        kf_out["max_abs_paper"] = float(np.max(np.abs(paper.K_F)))
        kf_out["sign_agreement"] = float(np.mean(np.sign(ours) == np.sign(paper.K_F)))
    return {"rows": rows, "K_f": kf_out, "separation": separation,
            "perturbation": {"mu_s": pp.mu, "omega_min_rad_s": pp.omega_min, "theta_rad": list(map(float, pp.theta))}}


def controller_settings(controllers) -> dict:
    """``describe()`` of every controller (plain data, K_f included)."""
    return {n: c.describe() for n, c in controllers.items()}


def linear_stability(controllers, configurations, dt=5e-4) -> dict:
    """Least stable eigenvalue of every controller's linearised closed loop (flexarm.analysis.linearization) at rest at
    each configuration, continuous-time controller and the sampled-data loop as simulated.

    ``{"rows": [...], "error": None}``; ``rows`` empty and ``error`` set if the analysis is unavailable.
    """
    try:
        from ...analysis.linearization import linearize_closed_loop, linearize_sampled
        from ...control.composite import PaperController
    except Exception as exc:  # pragma: no cover - module missing in an older flexarm
        return {"rows": [], "error": f"flexarm.analysis.linearization unavailable: {exc}"}
    rows = []
    try:
        for name in controllers:
            paper_scheme = isinstance(controllers[name], PaperController)
            for label, theta in configurations.items():
                for sampled in (False, True):
                    if paper_scheme:
                        lin = linearize_closed_loop(controllers[name], tuple(theta), sampled=sampled, dt=dt)
                    elif sampled:  # any other controller: the sampled loop, linearised from its parts
                        lin = linearize_sampled(controllers[name], tuple(theta), dt=dt)
                    else:
                        continue
                    top = lin.table()[0]
                    rows.append({"controller": name, "configuration": label, "theta_rad": [float(v) for v in theta],
                                 "loop": f"sampled ({dt * 1e3:g} ms ZOH)" if sampled else "continuous",
                                 "spectral_abscissa": float(lin.spectral_abscissa), "stable": bool(lin.is_stable),
                                 "eig_real": top["real"], "eig_imag": abs(top["imag"]),
                                 "eig_frequency": top["frequency"], "eig_damping_ratio": top["damping_ratio"]})
    except Exception as exc:  # pragma: no cover - report, do not fail the reproduction
        return {"rows": rows, "error": f"linearisation failed: {exc}"}
    return {"rows": rows, "error": None}
