"""[experiments] Evaluating one candidate design: linear constraints first, then the scenarios on the compiled loop.

:func:`evaluate` is what a worker runs (a local process, or a Dask worker through the sweep engine of
:mod:`flexarm.experiments.sweep.runner`): it works from plain data -- the scenario spec's
:meth:`~flexarm.experiments.sweep.SweepSpec.core`, the controller name and parameters, the constraints and
objectives -- so a remote worker needs nothing but flexarm.

1. **Linear constraints** (before any simulation): the controller's sampled-data loop, linearised about rest
   (:func:`flexarm.analysis.linearization.linearize_sampled` -- numerical, so any registered controller works;
   :func:`~flexarm.analysis.linearization.joint_loop_margins` for the margins), must be asymptotically stable at
   every ``theta_2`` of a grid over ``[0, 2 pi)`` (:func:`flexarm.analysis.case_criteria.theta2_grid`) for every
   plant payload of the set, and its loop-at-a-time vector margin ``min |1 + L_i|`` at every
   ``margin_every``-th grid point at least ``min_vector_margin``.  A candidate that fails is *pruned*: it is
   not simulated.
2. **Scenarios**: every case of the scenario spec is run by :func:`flexarm.experiments.sweep.worker.run_case`
   (the sweep's own worker, the compiled loop); per case the worst joint (link) of each metric.
3. **Objectives**: per metric the ``max`` (worst case) or ``mean`` over the scenarios; a settling time not
   reached within the record counts as the record length (censored); a diverged scenario makes the
   candidate infeasible.
4. **Simulated constraints**: peak torque per joint against absolute limits or a multiple of the baseline's
   peak torque in the same scenario; peak tip deflection against a fraction of the link length.

Constraint values follow Optuna's convention: ``c <= 0`` is satisfied.
"""

from __future__ import annotations

import math
import time
import traceback

import numpy as np

from ..memo import payload_plant

__all__ = ["evaluate", "evaluate_task", "linear_checks", "scenario_metrics", "aggregate"]


def _controller(core, name, params):
    """The controller of a candidate, built (and cached) the way the sweep's worker builds it."""
    from ...control.composite import controller_parameters
    from ...model.timescale import perturbation_parameter
    from ..sweep import worker as W

    params = dict(params)
    accepted = controller_parameters(name)
    if accepted is not None and {"mu", "lqr_theta"} <= set(accepted) and not ({"mu", "lqr_theta"} & set(params)):
        # the perturbation parameter depends on the design model only: once per worker
        arm = W._design_arm(core["arm"])
        pp = W._MU.get(W._key([W._key(core["arm"]), None]), lambda: perturbation_parameter(arm))
        params["mu"] = pp.mu
        params["lqr_theta"] = tuple(float(v) for v in np.asarray(pp.theta, dtype=float).ravel())
    trial_core = dict(core, controller={"overrides": params, "per_controller": {}})
    return W._controller(trial_core, name, params), trial_core


def linear_checks(controller, arm, constraints, dt, control_every, converged=None) -> dict:
    """Stability over the theta_2 grid and payloads, then vector margins on the sub-grid (module docstring, step 1).

    The cheap part first: the eigenvalues at every grid point (an unstable point ends the check); then the
    margins at every ``margin_every``-th point, heaviest payload first, stopping at the first point below
    ``min_vector_margin`` (the candidate is pruned: the reported margin is then the smallest found so far).
    ``converged(payload)``: the controller with its payload estimate converged to ``payload`` (constraint
    ``converged_parameter``); each plant is then also checked with that loop.
    """
    from ...analysis.case_criteria import theta2_grid
    from ...analysis.linearization import joint_loop_margins, linearize_sampled

    n = arm.n_joints
    grid = theta2_grid(constraints["theta2_points"])
    every = constraints["margin_every"]
    loops = []
    for p in constraints["payloads"]:
        plant = payload_plant(arm, p)  # the same plants for every trial: their modes found once per process
        loops.append((p, plant, controller, "as built"))
        if converged is not None:
            c = converged(p)
            if c.describe() != controller.describe():
                loops.append((p, plant, c, f"estimate at {p:g} kg"))
    worst_abscissa, at = -math.inf, None
    sm = [math.inf] * n
    sm_at = [None] * n
    rows = []

    def result(stable):
        return {"stable": stable, "spectral_abscissa": worst_abscissa, "at": at, "vector_margin": sm,
                "vector_margin_at": sm_at, "rows": rows}

    for payload, plant, ctrl, label in loops:
        for t2 in grid:
            theta0 = np.zeros(n)
            theta0[1] = t2
            abscissa = float(linearize_sampled(ctrl, theta0, plant=plant, dt=dt,
                                               control_every=control_every).spectral_abscissa)
            rows.append({"payload": payload, "loop": label, "theta2": float(t2), "spectral_abscissa": abscissa})
            if abscissa > worst_abscissa:
                worst_abscissa, at = abscissa, (payload, float(t2), label)
            if abscissa >= 0.0:  # unstable: the verdict is known, stop here
                return result(False)
    if not every:
        return result(True)
    for payload, plant, ctrl, label in sorted(loops, key=lambda lp: -lp[0]):
        for g, t2 in enumerate(grid):
            if g % every:
                continue
            theta0 = np.zeros(n)
            theta0[1] = t2
            m = joint_loop_margins(ctrl, theta0, plant=plant, sampled=True, dt=dt, control_every=control_every,
                                   points=constraints["frequency_points"], method="numerical")
            for j in range(n):
                if m.sm[j] < sm[j]:
                    sm[j], sm_at[j] = float(m.sm[j]), (payload, float(t2), label)
            rows.append({"payload": payload, "loop": label, "theta2": float(t2),
                         "spectral_abscissa": float(m.spectral_abscissa),
                         **{f"sm_{j + 1}": float(m.sm[j]) for j in range(n)},
                         **{f"pm_{j + 1}": float(m.pm[j]) for j in range(n)},
                         **{f"gm_lower_{j + 1}": float(m.gm_lower[j]) for j in range(n)},
                         **{f"gm_upper_{j + 1}": float(m.gm_upper[j]) for j in range(n)}})
            if min(sm) < constraints["min_vector_margin"] and constraints.get("stop_early", True):
                return result(True)
    return result(True)


def scenario_metrics(row, n, duration) -> dict:
    """Worst joint of each metric of a sweep result row; settling not reached = ``duration`` (censored)."""
    from .spec import OBJECTIVE_METRICS

    out = {"status": row["status"], "settled": True}
    for m in OBJECTIVE_METRICS:
        vals = [row.get(f"{m}_{j}", math.nan) for j in range(1, n + 1)]
        if m == "settling_time":
            if row["status"] == "ok" and any(not math.isfinite(v) for v in vals):
                out["settled"] = False
            vals = [duration if not math.isfinite(v) else v for v in vals]
        out[m] = float(max(vals)) if row["status"] == "ok" else math.nan
        out[f"{m}_joints"] = [float(v) for v in vals]
    return out


def aggregate(values, how) -> float:
    values = [v for v in values]
    if not values or any(not math.isfinite(v) for v in values):
        return math.nan
    return float(max(values)) if how == "max" else float(np.mean(values))


def evaluate(job: dict) -> dict:
    """Evaluate one candidate; never raises (an error is the result's ``status = "failed"``).

    ``job``: ``core`` (scenario spec core), ``cases`` [(case_id, params)], ``name``, ``params`` (controller),
    ``constraints``, ``objectives`` [(metric, aggregate)], ``baseline_peaks`` {case_id: [peak torque per joint]}
    or None, ``linear`` (bool: run the linear checks), ``prune`` (bool, default True: a linear violation stops
    the evaluation before the scenarios), ``number`` (trial number, or None for the baseline).
    """
    from ..sweep.worker import run_case, _design_arm

    t0 = time.perf_counter()
    core, cons = job["core"], job["constraints"]
    n = len(core["trajectory"]["final"])
    sim = core["simulation"]
    out = {"number": job.get("number"), "name": job["name"], "params": job["params"], "status": "ok",
           "error": None, "linear": None, "cases": [], "objectives": None, "constraints": None,
           "violations": []}
    try:
        controller, trial_core = _controller(core, job["name"], job["params"])
        arm = _design_arm(core["arm"])
        if job.get("linear", True):
            name = cons.get("converged_parameter")
            converged = (lambda p: _controller(core, job["name"], {**job["params"], name: p})[0]) if name else None
            lin = linear_checks(controller, arm, cons, sim["dt"], sim["control_every"], converged)
            out["linear"] = lin
            if not lin["stable"]:
                out["violations"].append(f"linearised loop unstable (abscissa {lin['spectral_abscissa']:+.3g} 1/s at "
                                         f"payload {lin['at'][0]:g} kg, theta_2 {lin['at'][1]:.3f} rad, "
                                         f"{lin['at'][2]})")
            elif min(lin["vector_margin"]) < cons["min_vector_margin"]:
                j = int(np.argmin(lin["vector_margin"]))
                out["violations"].append(f"vector margin {lin['vector_margin'][j]:.3f} < {cons['min_vector_margin']:g} "
                                         f"(joint {j + 1}, payload {lin['vector_margin_at'][j][0]:g} kg, theta_2 "
                                         f"{lin['vector_margin_at'][j][1]:.3f} rad, {lin['vector_margin_at'][j][2]})")
            if out["violations"] and job.get("prune", True):
                out["status"] = "pruned"
                out["constraints"] = _linear_constraint_values(lin, cons)
                out["elapsed_s"] = time.perf_counter() - t0
                return out
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for case_id, params in job["cases"]:
                params = {**params, "controller": job["name"]}  # the scenario spec's name is the tuned controller's
                row, _ = run_case(trial_core, case_id, params)
                m = scenario_metrics(row, n, float(params.get("duration", sim["duration"])))
                out["cases"].append({"case_id": case_id, **{k: v for k, v in params.items()}, **m,
                                     "error": row.get("error")})
        out["objectives"] = [aggregate([c[m] for c in out["cases"]], how) for m, how in job["objectives"]]
        linear_violations = list(out["violations"])
        out["constraints"] = _constraint_values(out, cons, job.get("baseline_peaks"), arm, n)
        out["violations"] = linear_violations
        diverged = [c["case_id"] for c in out["cases"] if c["status"] != "ok"]
        if diverged:
            out["violations"].append(f"{len(diverged)} scenario(s) diverged")
        elif any(v > 0 for v in out["constraints"]):
            out["violations"].append("simulated constraint(s) violated: " + ", ".join(
                f"{k} {v:+.3g}" for k, v in zip(_CONSTRAINT_NAMES, out["constraints"]) if v > 0))
    except Exception as exc:  # recorded, the tuning goes on
        out["status"] = "failed"
        out["error"] = f"{type(exc).__name__}: {exc}"[:2000]
        out["traceback"] = traceback.format_exc(limit=4)[-2000:]
    out["elapsed_s"] = time.perf_counter() - t0
    return out


#: Names of the constraint values (in order), each satisfied when <= 0.
_CONSTRAINT_NAMES = ("stability", "vector_margin", "diverged", "peak_torque", "tip_deflection")


def _linear_constraint_values(lin, cons):
    stab = 1.0 + lin["spectral_abscissa"] if not lin["stable"] else -1.0
    sm = min(lin["vector_margin"])
    sm = sm if math.isfinite(sm) else 1.0  # no margins computed (margin_every = 0)
    return [float(stab), float(cons["min_vector_margin"] - sm), 0.0, 0.0, 0.0]


def _constraint_values(out, cons, baseline_peaks, arm, n):
    lin = out["linear"]
    vals = _linear_constraint_values(lin, cons) if lin is not None else [-1.0, -1.0, 0.0, 0.0, 0.0]
    cases = out["cases"]
    vals[2] = float(sum(c["status"] != "ok" for c in cases))
    torque = -math.inf
    for c in cases:
        if c["status"] != "ok":
            continue
        peaks = c["peak_torque_joints"]
        for j in range(n):
            if cons.get("max_peak_torque") is not None:
                torque = max(torque, peaks[j] / cons["max_peak_torque"][j] - 1.0)
            if cons.get("max_peak_torque_ratio") is not None and baseline_peaks and c["case_id"] in baseline_peaks:
                ref = baseline_peaks[c["case_id"]][j]
                if math.isfinite(ref) and ref > 0:
                    torque = max(torque, peaks[j] / (cons["max_peak_torque_ratio"] * ref) - 1.0)
    vals[3] = float(torque) if math.isfinite(torque) else 0.0
    defl = -math.inf
    if cons.get("max_tip_deflection") is not None:
        lengths = [k.length for k in arm.links]
        for c in cases:
            if c["status"] == "ok":
                for j in range(n):
                    defl = max(defl, c["peak_deflection_joints"][j] / (cons["max_tip_deflection"] * lengths[j]) - 1.0)
    vals[4] = float(defl) if math.isfinite(defl) else 0.0
    return vals


def evaluate_task(core, job):
    """The engine's task signature ``task(core, chunk)`` (:func:`flexarm.experiments.sweep.runner.open_engine`)."""
    from ..sweep.worker import blas_threads

    with blas_threads(1):
        return evaluate(job)
