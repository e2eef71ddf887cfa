"""``flexarm compare``: the ranking rules, a small comparison's files and metrics against ``flexarm.simulate``,
bad input refused before any work, diverged runs and unbuildable controllers reported, the report in Chromium."""

import csv
import html
import json
import math
import re
import subprocess
import sys
from math import pi

import numpy as np
import pytest

import flexarm
from flexarm.control import composite
from flexarm.experiments.compare import compute_comparison, default_compare_settings, default_controllers
from flexarm.experiments.compare.pipeline import diverged_at
from flexarm.experiments.compare.ranking import rank_table, rank_values, worst_joint
from flexarm.report.compare.writer import cell

from test_reproduce import CHROMIUM_FLAGS, _CHECK, _chromium

METRICS = ("overshoot", "settling_time", "rms_error", "residual_vibration", "peak_torque")
CONTROLLERS = ("pd", "adrc-pd")  # the paper's: compiled once for the session by conftest
BROKEN = "broken-for-compare-test"


# --------------------------------------------------------------------------- ranking on hand-made rows
def _row(status="ok", **per_joint):
    r = {"status": status}
    for m in METRICS:
        v1, v2 = per_joint.get(m, (1.0, 1.0))
        r[f"{m}_1"], r[f"{m}_2"] = v1, v2
    return r


def test_ranking_picks_the_true_best_per_column():
    rng = np.random.default_rng(7)
    rows = {}
    for c in ("a", "b", "c", "d"):
        rows[c] = _row(**{m: tuple(float(v) for v in rng.uniform(0.1, 10.0, 2)) for m in METRICS})
    rows["d"]["settling_time_2"] = math.nan  # d did not settle: infinite settling time
    rows["e"] = _row(status="failed")  # diverged: no values
    t = rank_table(rows, METRICS, 2)
    for m in METRICS:
        # the true best: the smallest worst-joint value, computed here from the raw per-joint numbers
        worst = {c: max(rows[c][f"{m}_1"], rows[c][f"{m}_2"]) for c in "abcd"}
        if m == "settling_time":
            worst.pop("d")
        best = min(worst, key=worst.get)
        assert t["winners"][m] == [best], m
        ranks = {r["controller"]: r["ranks"][m] for r in t["rows"]}
        order = sorted(worst, key=worst.get)
        assert [ranks[c] for c in order] == list(range(1, len(order) + 1))
        assert ranks["e"] == 5  # the failed run is last in every column
    ranks = {r["controller"]: r["ranks"]["settling_time"] for r in t["rows"]}
    assert ranks["d"] == 4  # unsettled: after every settled run, before the failed one
    mean = {r["controller"]: r["mean_rank"] for r in t["rows"]}
    assert t["winners"]["mean_rank"] == [min(mean, key=mean.get)]
    assert mean["e"] == 5.0


def test_ranking_ties_and_no_winner():
    ranks, winners = rank_values({"a": 1.0001, "b": 1.0002, "c": 2.0, "d": math.nan})
    assert ranks == {"a": 1, "b": 1, "c": 3, "d": 4} and winners == ["a", "b"]  # equal to 3 digits: tied
    ranks, winners = rank_values({"a": math.inf, "b": math.nan})
    assert winners == [] and ranks == {"a": 1, "b": 2}
    assert math.isnan(worst_joint(_row(status="failed"), "rms_error", 2))
    assert worst_joint(_row(rms_error=(0.3, 0.7)), "rms_error", 2) == 0.7


def test_default_controllers_are_the_builtin_bases_and_the_shaped_adrc():
    assert default_controllers() == (*flexarm.controllers.CONTROLLER_NAMES, "zvd+adrc-pd")
    assert default_compare_settings().controllers == default_controllers()
    s = default_compare_settings()
    assert (s.slow_speed, s.fast_speed, s.nominal_payload, s.heavy_payload) == (2.0, 50.0, 0.0, 24.75)


def test_divergence_time_read_from_a_real_divergence():
    arm = flexarm.cases.get_case(flexarm.cases.DEFAULT_CASE)
    ctrl = flexarm.controllers.build("adrc-pd", arm)
    traj = flexarm.trajectories.Maneuver(final=(pi / 3, pi / 4), speed=(50.0, 50.0))
    with pytest.raises(flexarm.SimulationDiverged) as exc:  # a tiny limit: "diverges" early in the maneuver
        flexarm.simulate(arm, ctrl, traj, duration=0.5, dt=5e-4, divergence_limit=1e-3)
    assert diverged_at(f"SimulationDiverged: {exc.value}") == pytest.approx(exc.value.time, rel=1e-5)
    assert diverged_at("ValueError: cannot build") is None
    row = {"status": "failed", "values": {"rms_error": math.nan}, "ranks": {"rms_error": 3},
           "diverged_at": exc.value.time}
    assert cell(row, "rms_error", False) == f"diverged at t = {exc.value.time:.3g} s"


# --------------------------------------------------------------------------- bad input: before any work
@pytest.mark.parametrize("argv, option", [
    (["--controllers", "adrc-pd,nope"], "--controllers"),
    (["--controllers", ","], "--controllers"),
    (["--speed", "-2"], "--speed"),
    (["--speed", "2,fast"], "--speed"),
    (["--payload", "-1"], "--payload"),
    (["--duration", "0"], "--duration"),
    (["--workers", "0"], "--workers"),
    (["--case", "no-such-arm"], "--case"),
])
def test_cli_bad_input_is_one_line_naming_the_option(tmp_path, capsys, argv, option):
    from flexarm.cli import main

    out = tmp_path / "cmp"
    assert main(["compare", *argv, "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexarm compare: error: ") and option in lines[0], lines
    assert not out.exists()  # nothing was done


def test_cli_bad_input_from_the_shell(tmp_path):
    out = tmp_path / "cmp"
    proc = subprocess.run([sys.executable, "-m", "flexarm.cli", "compare", "--controllers", "nope", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "--controllers" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and not out.exists()


@pytest.mark.parametrize("kwargs, field", [
    ({"controllers": ["nope"]}, "controllers"), ({"controllers": []}, "controllers"),
    ({"speeds": [2.0, -5.0]}, "speeds"), ({"speeds": []}, "speeds"), ({"payloads": [-1.0]}, "payloads"),
    ({"duration": 0.0}, "duration"), ({"workers": 0}, "workers"),
])
def test_api_bad_input_raises_before_work(tmp_path, kwargs, field):
    out = tmp_path / "cmp"
    with pytest.raises(ValueError, match=field):
        flexarm.compare(out, progress=False, **kwargs)
    assert not out.exists()


# --------------------------------------------------------------------------- a small comparison
@pytest.fixture(scope="module")
def small(tmp_path_factory):
    def broken(arm, **params):
        raise ValueError("this test controller needs a three-link arm")

    composite.register(BROKEN, broken, description="a controller that cannot be built (test)")
    try:
        out = tmp_path_factory.mktemp("compare")
        s = default_compare_settings(quick=True).replace(
            controllers=(*CONTROLLERS, BROKEN), speeds=(2.0, 50.0), payloads=(0.0,), duration=1.0,
            scan_theta2=(0.0,), margin_points=120)
        summary = flexarm.compare(out, settings=s, workers=2, progress=False)
    finally:
        composite._REGISTRY.pop(BROKEN, None)
    return out, summary, s


def test_small_run_writes_the_files(small):
    out, summary, s = small
    for f in ("report.html", "report.md", "summary.json", "compare_runs.csv", "ranking.csv", "margins.csv",
              "stability_scan.csv", "metrics_speed.png", "responses_w2_p0.png", "responses_w50_p0.png"):
        assert (out / f).is_file() and (out / f).stat().st_size > 100, f
    with open(out / "stability_scan.csv") as fh:
        assert [(r["controller"], float(r["theta2"])) for r in csv.DictReader(fh)] == [(c, 0.0) for c in CONTROLLERS]
    on_disk = json.loads((out / "summary.json").read_text(), parse_constant=lambda c: pytest.fail(c))
    assert on_disk["controllers"]["compared"] == list(CONTROLLERS)
    assert summary["counts"] == {"runs": 4, "failed": 0, "controllers": 2}
    with open(out / "compare_runs.csv") as fh:
        assert len(list(csv.DictReader(fh))) == 4
    md = (out / "report.md").read_text()
    assert BROKEN in md and "three-link arm" in md  # the unbuildable controller is reported with its error
    assert BROKEN in summary["controllers"]["skipped"]
    for c in CONTROLLERS:
        m = summary["margins"][c]
        assert m["error"] is None and len(m["joints"]) == 2 and m["closed_loop_stable"] is True


def test_metrics_equal_those_of_simulate(small):
    """The sweep engine's numbers against an independent path: flexarm.simulate in this process."""
    out, summary, s = small
    arm = flexarm.cases.get_case(flexarm.cases.DEFAULT_CASE)
    assert len(summary["runs"]) == 4
    for r in summary["runs"]:
        ctrl = flexarm.controllers.build(r["controller"], arm)
        traj = flexarm.trajectories.Maneuver(final=s.final, speed=(r["speed"],) * 2, initial=(0.0, 0.0))
        res = flexarm.simulate(arm, ctrl, traj, duration=s.duration, dt=s.dt)
        for j, m in enumerate(res.metrics(band=s.band), start=1):
            for k in METRICS:
                want, got = float(m[k]), r[f"{k}_{j}"]
                if math.isnan(want):
                    assert got is None, (r["controller"], k, j)
                else:
                    assert got == pytest.approx(want, rel=1e-9, abs=1e-12), (r["controller"], r["speed"], k, j)


def test_ranking_in_the_summary_follows_the_runs(small):
    out, summary, s = small
    assert [(c["speed"], c["payload"]) for c in summary["ranking"]] == [(2.0, 0.0), (50.0, 0.0)]
    by = {(r["controller"], r["speed"]): r for r in summary["runs"]}
    for cond in summary["ranking"]:
        t = cond["table"]
        for m in METRICS:
            vals = {c: worst_joint(by[(c, cond["speed"])], m, 2) for c in CONTROLLERS}
            finite = {c: v for c, v in vals.items() if math.isfinite(v)}
            if finite and len({f"{v:.3g}" for v in finite.values()}) == len(finite):
                assert t["winners"][m] == [min(finite, key=finite.get)]


def test_report_opens_in_headless_chromium(small, tmp_path):
    chromium = _chromium()
    out, summary, _ = small
    text = (out / "report.html").read_text()
    assert "<script" not in text and "http://" not in text and "https://" not in text
    flags = CHROMIUM_FLAGS + [f"--user-data-dir={tmp_path / 'profile'}"]
    probe = out / "_chromium_check.html"
    probe.write_text(text.replace("<head>", "<head>\n" + _CHECK, 1))
    proc = subprocess.run([chromium, *flags, "--virtual-time-budget=10000", "--dump-dom", probe.as_uri()],
                          capture_output=True, text=True, timeout=180)
    probe.unlink()
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = re.search(r'<pre id="__check">(.*?)</pre>', proc.stdout, re.S)
    assert m, proc.stderr[-2000:]
    result = json.loads(html.unescape(m.group(1)))
    srcs = {i[0] for i in result["images"]}
    assert srcs == {"responses_w2_p0.png", "responses_w50_p0.png", "metrics_speed.png"}, srcs
    assert all(i[1] and i[2] > 0 for i in result["images"]), result["images"]
    assert result["errors"] == []
    assert "Ranking per condition" in proc.stdout and "Linear stability margins" in proc.stdout


def test_margins_of_a_shaped_controller_equal_those_of_the_controller_it_shapes():
    """An input shaper filters the reference, outside the feedback loop: the loop, hence its margins and its
    eigenvalues, must be those of the controller behind it (here computed by two independent linearisations)."""
    from flexarm.experiments.compare import controller_margins

    arm = flexarm.cases.get_case(flexarm.cases.DEFAULT_CASE)
    a = controller_margins(flexarm.controllers.build("adrc-pd", arm), (pi / 3, pi / 4), 5e-4, (), 100)
    b = controller_margins(flexarm.controllers.build("zvd+adrc-pd", arm), (pi / 3, pi / 4), 5e-4, (), 100)
    assert a["error"] is None and b["error"] is None and a["closed_loop_stable"] and b["closed_loop_stable"]
    assert b["spectral_abscissa"] == pytest.approx(a["spectral_abscissa"], rel=1e-8)
    for x, y in zip(a["joints"], b["joints"]):
        for k in ("gain_margin", "phase_margin_deg", "vector_margin"):
            assert y[k] == pytest.approx(x[k], rel=1e-8), k
    # and a loop with a margin: a finite gain range around 1 (ADRC-PD's ESO makes it bounded on both sides)
    assert all(0 < j["gain_margin_lower"] < 1 < j["gain_margin_upper"] for j in a["joints"])


def test_cli_lost_runs_exit_1_with_one_line(tmp_path, capsys, monkeypatch):
    """Runs lost to worker failures: the work ran but failed -> status 1 (as ``flexarm sweep``), one line."""
    import flexarm.report.compare as report_compare
    from flexarm.cli import main
    from flexarm.experiments.compare.pipeline import ComparisonIncomplete

    def lost(*args, **kwargs):
        raise ComparisonIncomplete("2 runs of the speeds sweep were lost to worker failures (killed)")

    monkeypatch.setattr(report_compare, "run_comparison", lost)
    assert main(["compare", "--controllers", "pd", "--out", str(tmp_path / "cmp")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["flexarm compare: error: 2 runs of the speeds sweep were lost to worker failures (killed)"]
