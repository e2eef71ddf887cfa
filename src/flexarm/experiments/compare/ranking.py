"""[experiments] Ranking controllers per metric: worst-joint values, ranks with ties, the winner of every column.

Rules (stated in the report):

* a run's value of a metric is its **worst joint** (or link): the largest of the joints' values -- overshoot,
  2 % settling time, RMS error (Eq. 16), residual vibration (RMS tip deflection after the reference has
  stopped), peak |torque|; lower is better for every one;
* a run that **failed** (diverged) has no value and ranks **last** in every column, after every run with a value;
* a run that **did not settle** within its record (some joint outside the band at the end) has an infinite
  settling time: it ranks after every settled run and before the failed ones;
* values that agree to :data:`TIE_DIGITS` significant digits (as the tables print them) are **tied**: they share
  the best rank of their group ("competition" ranking 1, 2, 2, 4) and every controller of rank 1 is a winner;
  a column where no run has a finite value (all failed or none settled) has no winner;
* the **mean rank** of a controller is the mean of its ranks over the columns; it is ranked the same way (to
  :data:`MEAN_RANK_DECIMALS` decimals).
"""

from __future__ import annotations

import math

__all__ = ["worst_joint", "rank_values", "rank_table", "overall_ranking", "TIE_DIGITS", "MEAN_RANK_DECIMALS"]

#: significant digits at which two values are tied (the tables print 3)
TIE_DIGITS = 3
#: decimals at which two mean ranks are tied
MEAN_RANK_DECIMALS = 2


def worst_joint(row: dict, metric: str, n_joints: int) -> float:
    """The worst joint's value of ``metric`` in a result row (columns ``<metric>_<joint>``, ``status``).

    NaN for a failed run; ``inf`` settling time when a joint did not settle (its value is NaN in an ``ok`` run).
    """
    if row.get("status") != "ok":
        return math.nan
    vals = []
    for j in range(1, n_joints + 1):
        v = row.get(f"{metric}_{j}")
        vals.append(math.nan if v is None else float(v))
    if metric == "settling_time" and any(not math.isfinite(v) for v in vals):
        return math.inf
    finite = [v for v in vals if math.isfinite(v)]
    return max(finite) if len(finite) == len(vals) else math.nan


def _key(v: float, digits: int):
    """Sort key: finite values (rounded to ``digits`` significant digits), then inf, then NaN."""
    if v is None or math.isnan(v):
        return (2, 0.0)
    if math.isinf(v):
        return (1, 0.0) if v > 0 else (0, -math.inf)
    return (0, float(f"{v:.{digits}g}"))


def rank_values(values: dict, digits: int = TIE_DIGITS) -> tuple[dict, list]:
    """``({name: rank}, winners)`` of ``{name: value}``, lower better (module rules; ``digits`` for ties)."""
    keys = {c: _key(v, digits) for c, v in values.items()}
    ranks = {c: 1 + sum(1 for d in keys.values() if d < k) for c, k in keys.items()}
    winners = [c for c in values if ranks[c] == 1 and keys[c][0] == 0]  # a winner has a finite value
    return ranks, winners


def rank_table(rows: dict, metrics, n_joints: int) -> dict:
    """Rank the controllers of one condition.

    Parameters
    ----------
    rows : dict
        ``{controller: result row}`` (one run per controller; ``None`` for a run that is missing, ranked as failed).
    metrics : sequence of str
    n_joints : int

    Returns
    -------
    dict
        ``{"columns": [*metrics, "mean_rank"], "rows": [{"controller", "status", "values": {metric: v},
        "ranks": {metric: r, "mean_rank": r}, "mean_rank": m}], "winners": {column: [controller, ...]}}``,
        rows in the order of ``rows``.
    """
    values = {c: {m: (worst_joint(r, m, n_joints) if r is not None else math.nan) for m in metrics}
              for c, r in rows.items()}
    ranks = {c: {} for c in rows}
    winners = {}
    for m in metrics:
        r, w = rank_values({c: values[c][m] for c in rows})
        for c in rows:
            ranks[c][m] = r[c]
        winners[m] = w
    mean = {c: sum(ranks[c][m] for m in metrics) / len(metrics) for c in rows}
    r, w = rank_values({c: round(mean[c], MEAN_RANK_DECIMALS) for c in rows}, digits=12)
    winners["mean_rank"] = w
    out_rows = []
    for c, row in rows.items():
        ranks[c]["mean_rank"] = r[c]
        out_rows.append({"controller": c, "status": "missing" if row is None else row.get("status"),
                         "run_id": None if row is None else row.get("case_id"), "values": values[c],
                         "ranks": ranks[c], "mean_rank": mean[c]})
    return {"columns": [*metrics, "mean_rank"], "rows": out_rows, "winners": winners}


def overall_ranking(tables: list, metrics) -> dict:
    """``{"mean_rank": {controller: m}, "ranks": {controller: r}, "winners": [...]}``: the mean of every metric rank
    over the conditions' tables."""
    names = [r["controller"] for r in tables[0]["rows"]] if tables else []
    mean = {c: 0.0 for c in names}
    count = 0
    for t in tables:
        for r in t["rows"]:
            mean[r["controller"]] += sum(r["ranks"][m] for m in metrics)
        count += len(metrics)
    mean = {c: v / max(count, 1) for c, v in mean.items()}
    ranks, winners = rank_values({c: round(v, MEAN_RANK_DECIMALS) for c, v in mean.items()}, digits=12)
    return {"mean_rank": mean, "ranks": ranks, "winners": winners}
