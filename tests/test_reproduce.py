"""``flexarm reproduce``: the report of the paper's case study (quick set), its numbers, figures and HTML."""

import csv
import html
import json
import math
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

import flexarm
from flexarm.experiments.reproduce import ReproductionSettings, default_settings, run_measures, slow_loop_bandwidth
from flexarm.experiments.reproduce.claims import EVIDENCE_LINE_CHARS, NOT_TESTABLE, VERDICTS, evaluate_claims
from flexarm.report.reproduction.cli import parse_overrides
from flexarm.report.reproduction.figures import arm_shape
from flexarm.experiments.reproduce.measures import METRIC_KEYS, vibration_decay_time
from flexarm.experiments.reproduce.pipeline import experiment_specs, normalise_overrides
from flexarm.experiments.reproduce.runner import RunOutcome, RunSpec, deflection_runaway, truncate_result

FIGURES = [f"fig{k:02d}" for k in range(4, 12)]
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]


# --------------------------------------------------------------------------- the quick report, once
@pytest.fixture(scope="module")
def report(quick_report):
    """The README's ``flexarm reproduce --quick ...``, run as written (conftest.quick_report)."""
    return quick_report


def _close(a, b):
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, float) and math.isnan(a):
        return b is None or (isinstance(b, float) and math.isnan(b))
    return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0)


def _none_if_nan(v):
    return None if isinstance(v, float) and not math.isfinite(v) else v


def test_command_output(report):
    out, summary, proc = report
    assert "report:" in proc.stdout and "report.html" in proc.stdout
    assert "figure runs" in proc.stderr and "sweep runs and figures" in proc.stderr  # tqdm bars on stderr
    assert summary["settings"]["quick"] is True
    assert summary["command"].startswith("flexarm reproduce")


def test_every_file_written(report):
    out, summary, _ = report
    for name in ["report.html", "report.md", "summary.json", "animation.gif", "sweep_speed.csv", "sweep_payload.csv",
                 "runs.csv", "table_performance.csv", "table_design.csv", "table_kf.csv", "claims.csv", "headline.png",
                 "stated_arm.png"]:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for run in summary["stated_arm"]["runs"].values():
        assert (out / run["file"]).is_file(), run
    for fig in FIGURES:
        entry = summary["figures"][fig]
        assert entry["file"] == f"{fig}.png"
        assert entry["data"], fig
        for data in entry["data"]:
            assert (out / data).is_file(), (fig, data)


def test_figures_are_valid_images(report):
    from PIL import Image

    from flexarm.report.reproduction.figures import LAYOUT_KEY

    out, _, _ = report
    for fig in FIGURES + ["headline", "stated_arm"]:
        path = out / f"{fig}.png"
        with Image.open(path) as im:
            im.verify()
        with Image.open(path) as im:
            assert im.format == "PNG"
            small = fig == "headline"  # the first screen's figure
            assert im.size[0] >= (600 if small else 1200) and im.size[1] >= (400 if small else 800), (fig, im.size)
            im.load()
            assert np.unique(np.asarray(im.convert("L"))).size > 10, f"{fig} looks blank"
            # no legend over an axes (data), no text clipped by the figure's edge (figures.layout_problems)
            assert im.text.get(LAYOUT_KEY) == "ok", (fig, im.text.get(LAYOUT_KEY))
    with Image.open(out / "animation.gif") as im:
        assert im.format == "GIF" and im.n_frames > 5


def _check_metrics_from_the_definitions(res, metrics, band):
    """Overshoot, settling time and RMS error of a saved run, written out here from their definitions (section 4;
    Eq. 16), sample by sample, without flexarm.simulation.metrics."""
    theta0, final = res.theta_d[0], res.theta_d[-1]
    for j, m in enumerate(metrics):
        amp = final[j] - theta0[j]
        beyond = max(0.0, max(float(np.sign(amp) * (th - final[j])) for th in res.theta[:, j]))
        assert math.isclose(m["overshoot"], 100.0 * beyond / abs(amp), rel_tol=1e-12, abs_tol=1e-12), m
        rms = math.sqrt(sum((a - b) ** 2 for a, b in zip(res.theta_d[:, j], res.theta[:, j])) / res.t.size)
        assert math.isclose(m["rms_error"], rms, rel_tol=1e-9), m
        outside = [k for k in range(res.t.size) if abs(res.theta[k, j] - final[j]) > band * abs(amp)]
        if m["settling_time"] is None:  # still outside the band at the end
            assert outside and outside[-1] == res.t.size - 1
        else:  # the band is crossed, for the last time, between the last sample outside and the next one
            k = outside[-1]
            assert res.t[k] <= m["settling_time"] <= res.t[k + 1], (m, res.t[k])


def test_summary_equals_metrics_recomputed_from_saved_series(report):
    out, summary, _ = report
    s = summary["settings"]
    checked_ok = checked_div = 0
    for run in summary["runs"]:
        if not run["file"]:
            continue
        res = flexarm.load_result(out / run["file"])
        assert res.controller == run["controller"]
        assert res.n_samples == run["n_samples"]
        assert math.isclose(float(res.trajectory.speed[0]), run["speed"])
        if run["status"] == "ok":
            _check_metrics_from_the_definitions(res, run["metrics"], s["band"])
            metrics, extras = run_measures(res, s["band"], s["vibration_fraction"])
            for mine, theirs in zip(metrics, run["metrics"]):
                for key in METRIC_KEYS:
                    assert _close(_none_if_nan(mine[key]), theirs[key]), (run["id"], key, mine[key], theirs[key])
            for key, values in extras.items():
                for mine, theirs in zip(values, run["extras"][key]):
                    assert _close(_none_if_nan(mine), theirs), (run["id"], key)
            assert math.isclose(res.t[-1], s["duration"])
            checked_ok += 1
        else:
            assert run["diverged_at"] is not None and run["message"]
            assert all(m[k] is None for m in run["metrics"] for k in METRIC_KEYS), run["id"]
            assert res.t[-1] <= run["diverged_at"] + 1e-9
            checked_div += 1
    assert checked_ok + checked_div == 15  # the figure runs: 5 cases x 3 controllers


def test_tables_and_csv_agree_with_the_runs(report):
    out, summary, _ = report
    runs = {r["id"]: r for r in summary["runs"]}
    for row in summary["tables"]["performance"]:
        run = runs[row["run_id"]]
        m = run["metrics"][row["joint"] - 1]
        assert _close(row["overshoot"], m["overshoot"]) and _close(row["settling_time"], m["settling_time"])
        assert row["status"] == run["status"]
    with (out / "sweep_speed.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 * len(summary["settings"]["speed_grid"])
    for row in rows:
        run = runs[row["run_id"]]
        assert row["status"] == run["status"]
        for j in (1, 2):
            for key in ("overshoot", "settling_time", "rms_error"):
                v = row[f"{key}_{j}"]
                assert _close(None if v == "" else float(v), run["metrics"][j - 1][key]), (row["run_id"], key)
    assert summary["counts"]["runs"] == len(summary["runs"])
    assert summary["counts"]["diverged"] == sum(r["status"] == "diverged" for r in summary["runs"])


def test_claims_have_verdicts_from_the_numbers(report):
    out, summary, _ = report
    runs = {r["id"]: r for r in summary["runs"]}
    assert len(summary["claims"]) >= 30
    for c in summary["claims"]:
        assert c["verdict"] in VERDICTS, c
        assert c["evidence"]
        diverged = [runs[i] for i in c["diverged_runs"]]
        assert all(r["status"] == "diverged" for r in diverged)
        if diverged and c["id"] != "S1":  # S1 is about the divergences themselves
            assert c["verdict"] == NOT_TESTABLE, c["id"]
        else:
            assert c["verdict"] != NOT_TESTABLE, c["id"]
        # one line naming the evidence in the report; the whole of it, with every run used, in claims.csv
        line = c["evidence_line"]
        assert line and "\n" not in line and len(line) <= EVIDENCE_LINE_CHARS, (c["id"], line)
        assert " more" not in line, line
        assert all(i in runs for i in c["used_runs"]) and len(c["used_runs"]) == c["runs_used"]
    with (out / "claims.csv").open() as fh:
        rows = {r["id"]: r for r in csv.DictReader(fh)}
    for c in summary["claims"]:
        assert rows[c["id"]]["evidence"] == c["evidence"] and rows[c["id"]]["verdict"] == c["verdict"]
        assert json.loads(rows[c["id"]]["used_runs"]) == c["used_runs"]
    ids = {c["id"] for c in summary["claims"]}
    assert {"S1", "4.2c", "4.3b", "4.4a", "4.4g", "4.4l", "A1", "A5"} <= ids


def test_report_states_settings_design_and_divergence(report):
    out, summary, _ = report
    md = (out / "report.md").read_text()
    assert "does not hold (diverged)" not in md and "more)" not in md
    for fig in FIGURES:
        assert f"{fig}.png" in md
    assert "animation.gif" in md and "magnified" in md
    assert "6.20" in md and "-3 dB" in md           # the paper's slow-loop bandwidth and how ours is computed
    assert "K_f" in md and "0.0167" in md and "59.81" in md
    assert "4 s per run" in md
    for run in summary["runs"]:
        if run["file"] and run["status"] == "diverged":
            assert f"diverged at t = {run['diverged_at']:.3g} s" in md, run["id"]
    design = {r["quantity"]: r for r in summary["design"]["rows"]}
    bw = design["slow-loop bandwidth"]
    assert bw["paper_value"] == 6.20
    # by its definition, the -3 dB point of the slow loop T(s) = (kd s + kp) / (s^2 + kd s + kp) with the paper's
    # gains (both poles at -2.5: kp = 6.25, kd = 5)
    kp, kd = summary["controllers"]["adrc-pd"]["kp"][0], summary["controllers"]["adrc-pd"]["kd"][0]
    assert (kp, kd) == (6.25, 5.0)
    jw = 1j * np.atleast_1d(bw["value"])[0]
    assert math.isclose(abs((kd * jw + kp) / (jw**2 + kd * jw + kp)), 1 / math.sqrt(2), rel_tol=1e-9)
    assert summary["design"]["K_f"]["paper"][0][0] == -0.0342 and len(summary["design"]["K_f"]["ours"]) == 2
    assert summary["animation"]["magnification"] >= 1


def _chromium():
    path = shutil.which("chromium") or ("/usr/bin/chromium" if os.path.exists("/usr/bin/chromium") else None)
    if path is None:
        msg = ("the chromium binary is missing: install Debian's chromium package (.ci/run does "
               "'apt-get install -y chromium')")
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    return path


_CHECK = """<script>
window.__errors = [];
window.addEventListener('error', function (e) {
  var t = e.target;
  window.__errors.push('error: ' + (e.message || (t && (t.src || t.href)) || 'unknown'));
}, true);
(function () {
  var orig = console.error;
  console.error = function () {
    window.__errors.push('console.error: ' + Array.prototype.join.call(arguments, ' '));
    return orig.apply(console, arguments);
  };
})();
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var pre = document.createElement('pre');
  pre.id = '__check';
  pre.textContent = JSON.stringify({
    images: imgs.map(function (i) { return [i.getAttribute('src'), i.complete, i.naturalWidth, i.naturalHeight]; }),
    errors: window.__errors
  });
  document.body.appendChild(pre);
});
</script>"""


def test_report_html_in_headless_chromium(report, tmp_path):
    chromium = _chromium()
    out, summary, _ = report
    text = (out / "report.html").read_text()
    assert "<script" not in text  # the report itself needs no JavaScript
    assert "http://" not in text and "https://" not in text  # opens from disk, nothing remote
    flags = CHROMIUM_FLAGS + [f"--user-data-dir={tmp_path / 'profile'}"]

    shot = tmp_path / "report.png"
    proc = subprocess.run([chromium, *flags, f"--screenshot={shot}", "--window-size=1280,2400",
                           "--virtual-time-budget=10000", (out / "report.html").as_uri()],
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0 and shot.is_file(), proc.stderr[-3000:]
    from PIL import Image

    with Image.open(shot) as im:
        assert im.size == (1280, 2400)
        assert np.unique(np.asarray(im.convert("L"))).size > 10

    # same page with a probe script next to it (relative image paths resolve the same way)
    probe = out / "_chromium_check.html"
    probe.write_text(text.replace("<head>", "<head>\n" + _CHECK, 1))
    proc = subprocess.run([chromium, *flags, "--enable-logging=stderr", "--v=0", "--virtual-time-budget=10000",
                           "--dump-dom", probe.as_uri()], capture_output=True, text=True, timeout=180)
    probe.unlink()
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = re.search(r'<pre id="__check">(.*?)</pre>', proc.stdout, re.S)
    assert m, f"probe result missing from the DOM:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    result = json.loads(html.unescape(m.group(1)))
    srcs = [i[0] for i in result["images"]]
    assert set(srcs) == {f"{f}.png" for f in FIGURES} | {"animation.gif", "headline.png", "stated_arm.png"}, srcs
    broken = [i for i in result["images"] if not (i[1] and i[2] > 0)]
    assert not broken, f"images that did not load: {broken}"
    assert result["errors"] == [], result["errors"]
    console = [line for line in proc.stderr.splitlines() if ":CONSOLE" in line]
    assert console == [], console


_SCREEN = """<script>
window.addEventListener('load', function () {
  function rect(el) { if (!el) return null; var r = el.getBoundingClientRect();
    return {top: r.top + window.scrollY, bottom: r.bottom + window.scrollY, left: r.left, right: r.right}; }
  var ids = ['what-was-run', 'headline', 'headline-figure', 'claim-counts', 'toc', '10-settings-used',
             '11-design-quantities', '1-time-responses-figs-4-7'];
  var out = {viewport: [window.innerWidth, window.innerHeight], rects: {}, spans: [], links: [],
             width: document.documentElement.scrollWidth};
  ids.forEach(function (i) { out.rects[i] = rect(document.getElementById(i)); });
  var img = document.querySelector('#headline-figure img');
  out.rects['headline-img'] = rect(img);
  out.headline_rows = document.querySelectorAll('#headline tbody tr').length;
  document.querySelectorAll('#claims td.span').forEach(function (td) {
    var cs = window.getComputedStyle(td);
    out.spans.push([td.getBoundingClientRect().height, parseFloat(cs.fontSize), td.scrollWidth, td.clientWidth]);
  });
  document.querySelectorAll('#toc a').forEach(function (a) {
    var id = a.getAttribute('href').slice(1);
    out.links.push([id, !!document.getElementById(id)]);
  });
  var pre = document.createElement('pre'); pre.id = '__screen'; pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


def _probe(chromium, out, tmp_path, script, marker, size):
    text = (out / "report.html").read_text()
    probe = out / f"_probe_{marker}.html"
    probe.write_text(text.replace("<head>", "<head>\n" + script, 1))
    flags = CHROMIUM_FLAGS + [f"--user-data-dir={tmp_path / ('profile-' + marker)}", f"--window-size={size}",
                              "--hide-scrollbars"]
    try:
        proc = subprocess.run([chromium, *flags, "--virtual-time-budget=10000", "--dump-dom", probe.as_uri()],
                              capture_output=True, text=True, timeout=180)
    finally:
        probe.unlink()
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = re.search(rf'<pre id="__{marker}">(.*?)</pre>', proc.stdout, re.S)
    assert m, f"probe result missing:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    return json.loads(html.unescape(m.group(1)))


@pytest.mark.parametrize("size", ["1280,800", "1366,768"])
def test_first_screen_holds_the_result(report, tmp_path, size):
    """What was run, the headline table and figure, the claim counts and the contents fit the first screen;
    settings and design quantities come after; every evidence line is one line; the contents' links resolve."""
    chromium = _chromium()
    out, summary, _ = report
    r = _probe(chromium, out, tmp_path, _SCREEN, "screen", size)
    w, h = r["viewport"]
    # the page's viewport: the window less what the browser keeps for itself (headless Chromium: ~140 px)
    assert w == int(size.split(",")[0]) and 0.75 * int(size.split(",")[1]) <= h <= int(size.split(",")[1])
    rects = r["rects"]
    for key in ("what-was-run", "headline", "headline-figure", "headline-img", "claim-counts", "toc"):
        assert rects[key] is not None, key
        assert rects[key]["bottom"] <= h, (key, rects[key], h)  # on the first screen
        assert rects[key]["right"] <= w + 1, (key, rects[key], w)
    assert rects["headline-img"]["bottom"] - rects["headline-img"]["top"] > 150  # a figure one can read
    for later in ("10-settings-used", "11-design-quantities", "1-time-responses-figs-4-7"):
        assert rects[later]["top"] > rects["toc"]["bottom"], later
    assert rects["10-settings-used"]["top"] > h
    assert r["headline_rows"] == 6  # three schemes at omega = 2 and 50
    assert r["width"] <= w  # no horizontal scrolling
    assert r["links"] and all(ok for _, ok in r["links"]), r["links"]
    assert len(r["spans"]) == len(summary["claims"])
    for height, font, scroll_w, client_w in r["spans"]:
        assert height < 2.2 * font, (height, font)  # one line of text (padding included)
        assert scroll_w <= client_w + 1


def test_first_screen_numbers(report):
    """The headline table holds the numbers of the runs, ours beside the paper's."""
    from flexarm.experiments.reproduce import paper
    from flexarm.report.reproduction.writer import headline_rows

    out, summary, _ = report
    rows = headline_rows(summary)
    runs = {r["id"]: r for r in summary["runs"]}
    s = summary["settings"]
    assert [(float(r[0]), r[1]) for r in rows] == [(w, lab) for w in (s["slow_speed"], s["fast_speed"])
                                                   for lab in ("PD", "ADRC-PD", "ADRC-NPD")]
    md = (out / "report.md").read_text()
    top = md[: md.index("## 1.")]
    for row in rows:
        c = {"PD": "pd", "ADRC-PD": "adrc-pd", "ADRC-NPD": "adrc-npd"}[row[1]]
        run = runs[f"{c}_w{float(row[0]):.4g}_dM0"]
        if run["status"] != "ok":
            assert row[2] == "diverged"
            continue
        pp = paper.PERFORMANCE[(float(row[0]), c)]
        for k, (key, j) in enumerate([("overshoot", 1), ("overshoot", 2)]):
            ours = f"{run['metrics'][j - 1][key]:.2f}"
            want = f"{ours} (—)" if pp[key][j - 1] is None else f"{ours} ({pp[key][j - 1]:.2f})"
            assert row[2 + k] == want
        assert row[6] == f"{run['metrics'][0]['rms_error']:.3g}"
        assert " | ".join(row[:3]) in top
    assert "The paper's 37 claims:" in top and "Contents:" in top


# --------------------------------------------------------------------------- the paper's stated arm
def test_stated_arm_section(report):
    """liu2018 in its own section: the linear analysis says unstable, the simulated growth rate equals the
    predicted one, and one short maneuver run per controller diverges; the case study itself is not rerun."""
    out, summary, _ = report
    st = summary["stated_arm"]
    assert st["case"] == "liu2018" and not st["is_main_case"] and summary["case"]["name"] == "geared_two_link"
    assert math.isclose(st["perturbation"]["mu_s"], 0.0167, rel_tol=0.01)
    assert math.isclose(st["perturbation"]["omega_min_rad_s"], 59.81, rel_tol=0.001)
    rows = st["linear_stability"]["rows"]
    assert {r["controller"] for r in rows} == {"pd", "adrc-pd", "adrc-npd"}
    for c in ("pd", "adrc-pd", "adrc-npd"):
        assert not all(r["stable"] for r in rows if r["controller"] == c), c
    for c, g in st["growth"].items():
        # physics against physics: the nonlinear simulation's growth rate is the linearisation's
        assert g["predicted_rate"] > 0 and math.isclose(g["fitted_rate"], g["predicted_rate"], rel_tol=0.02), (c, g)
        assert g["diverged_at"] is not None
    assert set(st["runs"]) == {"pd", "adrc-pd", "adrc-npd"}
    for c, r in st["runs"].items():
        assert r["status"] == "diverged", c
        res = flexarm.load_result(out / r["file"])
        assert res.t[-1] <= r["diverged_at"] + 1e-9 and res.controller == c
    assert len(st["sentences"]) == 2 and "K_D T / J" in st["sentences"][0] and "ESO" in st["sentences"][1]
    # the whole case study stays on the default arm: only 3 + 3 extra runs on liu2018
    assert all(not r["id"].startswith("liu2018") for r in summary["runs"])
    md = (out / "report.md").read_text()
    sec = md[md.index("## 7. The paper's stated arm"): md.index("## 8.")]
    assert "stated_arm.png" in sec and "--case liu2018" in sec and "**Mechanism.**" in sec
    for c, g in st["growth"].items():
        assert f"{g['fitted_rate']:.4g}" in sec


def test_layout_problems_detects_a_legend_over_data_and_a_clipped_label():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    from flexarm.report.reproduction.figures import _figure_legend, layout_problems

    fig, ax = plt.subplots(figsize=(4, 3), layout="constrained")
    ax.plot([0, 1], [0, 1], label="a line")
    ax.legend(loc="upper left")
    assert any("legend overlaps the axes" in p for p in layout_problems(fig))
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(4, 3))
    ax.plot([0, 1], [0, 1])
    ax.set_ylabel("a label far too long to fit " * 4)
    fig.subplots_adjust(left=0.01)
    assert any("clipped" in p for p in layout_problems(fig))
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(4, 3), layout="constrained")
    ax.plot([0, 1], [0, 1], label="a line")
    _figure_legend(fig, *ax.get_legend_handles_labels())
    assert layout_problems(fig) == []
    plt.close(fig)


def test_a_panel_without_values_says_so(tmp_path):
    from PIL import Image

    from flexarm.report.reproduction.figures import LAYOUT_KEY, rms_sweep_figure

    s = default_settings(True)
    rows = []
    for c in ("pd", "adrc-pd", "adrc-npd"):
        for w in s.speed_grid:
            rows.append({"controller": c, "speed": w, "payload": 0.0, "status": "diverged", "diverged_at": 0.5 + w / 100,
                         **{f"{k}_{j}": None for k in METRIC_KEYS for j in (1, 2)}})
    import matplotlib.pyplot as plt

    seen = []
    orig = plt.close

    def spy(fig=None):
        if fig is not None and hasattr(fig, "axes"):
            seen.append([(ax.axison, [t.get_text() for t in ax.texts]) for ax in fig.axes])
        return orig(fig)

    plt.close = spy
    try:
        rms_sweep_figure(rows, s, str(tmp_path / "f.png"))
    finally:
        plt.close = orig
    (panels,) = seen
    assert len(panels) == 2
    for axison, texts in panels:
        assert not axison  # no empty axes ...
        assert any("no values" in t and "All 15 runs of this panel diverged" in t for t in texts)  # ... but why
    with Image.open(tmp_path / "f.png") as im:
        assert im.text.get(LAYOUT_KEY) == "ok"


def test_animation_keeps_every_arm_inside_its_frame(report):
    """Every frame of every panel (finished runs and liu2018's diverging ones) lies inside the axes limits."""
    from flexarm.report.reproduction.figures import animation_frames, animation_magnification

    out, summary, _ = report
    s = default_settings(True)
    for kind in ("fig06", "stated"):
        if kind == "fig06":
            runs = [r for r in summary["runs"] if "fig06" in r["figures"]]
            arm = flexarm.cases.get_case(summary["case"]["name"])
            items = [(r["controller"], r["file"], r["status"], r["diverged_at"]) for r in runs]
        else:
            arm = flexarm.cases.liu2018()
            items = [(c, r["file"], r["status"], r["diverged_at"]) for c, r in summary["stated_arm"]["runs"].items()]
        outcomes = {}
        for c, file, status, t_div in items:
            res = flexarm.load_result(out / file)
            outcomes[c] = RunOutcome(spec=RunSpec(c, float(res.trajectory.speed[0]), 0.0, True), status=status,
                                     diverged_at=t_div, message=None, metrics=[], extras={}, wall_time=0.0,
                                     n_samples=res.n_samples, result=res)
        mag = animation_magnification(arm, outcomes)
        frames = animation_frames(arm, outcomes, s, mag)
        lo, hi = frames["limits"]
        for c, per_frame in frames["shapes"].items():
            for shapes in per_frame:
                pts = np.concatenate(shapes)
                assert np.all(np.isfinite(pts)) and pts.min() >= lo and pts.max() <= hi, (kind, c)
        if kind == "fig06":
            assert summary["animation"]["limits"] == [lo, hi]
            assert all(v is None for v in frames["frozen"].values())


# --------------------------------------------------------------------------- units (fast)
def test_slow_loop_bandwidth_is_the_minus_3_db_point():
    kp, kd = 6.25, 5.0
    w = slow_loop_bandwidth(kp, kd)
    g = abs((kd * 1j * w + kp) / ((1j * w) ** 2 + kd * 1j * w + kp))
    assert math.isclose(g, 1 / math.sqrt(2), rel_tol=1e-12)
    assert round(w, 2) == 6.21 and abs(w - 6.20) < 0.01  # the paper prints 6.20
    with pytest.raises(ValueError):
        slow_loop_bandwidth(0.0, 5.0)


def test_arm_shape_follows_the_model_kinematics():
    arm = flexarm.cases.liu2018()
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = np.concatenate([rng.uniform(-2, 2, 2), rng.normal(scale=0.05, size=arm.n_modes)])
        for mag in (1.0, 10.0):
            shapes = arm_shape(arm, x, mag)
            xm = x.copy()
            xm[2:] *= mag
            tips = arm.tip_positions(xm)
            for i, pts in enumerate(shapes):
                assert np.allclose(pts[-1], tips[i], atol=1e-12)
            assert np.allclose(shapes[0][0], 0.0) and np.allclose(shapes[1][0], tips[0])
    rigid = arm_shape(arm, np.array([0.0, np.pi / 2, 0.3, 0.1, 0.2, 0.0]), 0.0, points=2)
    assert np.allclose(rigid[1][-1], [2.0, 1.6])


def test_vibration_decay_time():
    t = np.linspace(0, 10, 1001)
    w = np.exp(-t)[:, None] * np.sin(20 * t)[:, None]
    d = vibration_decay_time(t, w, 0.05)[0]
    assert 2.5 < d < 3.2  # exp(-t) = 0.05 near t = 3
    assert np.isnan(vibration_decay_time(t, np.sin(t)[:, None], 0.05)[0])  # never decays
    assert np.isnan(vibration_decay_time(t, np.zeros((t.size, 1)))[0])


def test_add_parser_hooks_into_an_argparse_cli():
    import argparse

    from flexarm.report.reproduction.cli import add_parser, run_command

    parser = argparse.ArgumentParser(prog="flexarm")
    sub = parser.add_subparsers(dest="command", required=True)
    add_parser(sub)
    args = parser.parse_args(["reproduce", "--out", "x", "--quick", "--workers", "3", "--set", "eso_omega0=30"])
    assert args.func is run_command and args.command == "reproduce"
    assert args.out == "x" and args.quick and args.workers == 3 and args.set == ["eso_omega0=30"]
    args = parser.parse_args(["reproduce"])
    assert args.out == "flexarm-report" and not args.quick and args.workers is None
    assert args.case == flexarm.cases.DEFAULT_CASE == "geared_two_link"
    # the report stage's entry point, and the former one (forwarded to `flexarm reproduce`)
    for module in ("flexarm.report.reproduction", "flexarm.experiments.reproduce"):
        proc = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True)
        assert proc.returncode == 0 and "--quick" in proc.stdout and "--workers" in proc.stdout, module
        assert "flexarm reproduce" in proc.stdout, module


def test_overrides_parsing():
    assert parse_overrides(["eso_omega0=30", "adrc-npd.kp=[4, 4]", "rate_source=true"]) == {
        "eso_omega0": 30, "adrc-npd": {"kp": [4, 4]}, "rate_source": True}
    per = normalise_overrides({"eso_omega0": 30.0, "adrc-npd": {"eso_omega0": 10.0, "kp": 4.0}})
    assert per["pd"] == {"eso_omega0": 30.0} and per["adrc-npd"] == {"eso_omega0": 10.0, "kp": 4.0}
    with pytest.raises(ValueError):
        parse_overrides(["nonsense"])
    with pytest.raises(ValueError):
        normalise_overrides({"adrc-pd": 3.0})


def test_settings_and_experiment_set():
    full = default_settings()
    assert len(full.speed_grid) >= 25 and min(full.speed_grid) == 1.0 and max(full.speed_grid) == 50.0
    assert len(full.payload_levels) >= 5 and full.payload_levels[0] == 0.0 and full.payload_levels[-1] == 24.75
    assert full.duration == 8.0 and full.dt == 5e-4
    plan = experiment_specs(full)
    keys = [s.key for s in plan["specs"]]
    assert len(keys) == len(set(keys))
    series = [s for s in plan["specs"] if s.keep_series]
    assert len(series) == 15  # Figs. 4-7 and 10, three controllers each
    assert len(plan["speed_sweep"]) == 3 * len(full.speed_grid)
    with pytest.raises(ValueError):
        ReproductionSettings(duration=1.0001, speed_grid=(1,), payload_levels=(0,), payload_speed_grid=(1,))
    with pytest.raises(ValueError):
        ReproductionSettings(speed_grid=(), payload_levels=(0,), payload_speed_grid=(1,))


def _fake(ctrl, speed, payload, diverged=False, os_=(5.0, 5.0), ts=(2.0, 2.0)):
    spec = RunSpec(ctrl, speed, payload)
    metrics = [{"joint": j + 1, **{k: (math.nan if diverged else 1.0) for k in METRIC_KEYS}} for j in range(2)]
    if not diverged:
        for j in range(2):
            metrics[j]["overshoot"], metrics[j]["settling_time"] = os_[j], ts[j]
    extras = {"vibration_decay_time": [1.0, 1.0], "reference_end_fraction": [0.3, 0.3],
              "initial_stage_peak_error": [0.1, 0.1]}
    return RunOutcome(spec=spec, status="diverged" if diverged else "ok", diverged_at=0.01 if diverged else None,
                      message="x" if diverged else None, metrics=metrics, extras=extras, wall_time=0.0, n_samples=1)


def test_claim_verdicts_follow_the_numbers():
    s = default_settings(True)
    claim = [c for c in flexarm.experiments.reproduce.claims.CLAIMS if c.id == "4.2c"]

    def verdict(outcomes):
        return evaluate_claims({o.spec.key: o for o in outcomes}, s, claims=claim)[0]["verdict"]

    good = [_fake("adrc-pd", 2.0, 0.0, os_=(4.75, 4.82), ts=(2.49, 2.29)),
            _fake("pd", 2.0, 0.0, os_=(8.76, 13.2), ts=(2.99, 3.17))]
    assert verdict(good) == "holds"
    bad = [_fake("adrc-pd", 2.0, 0.0, os_=(9.0, 4.82), ts=(2.49, 2.29)), good[1]]
    assert verdict(bad) == "does not hold"
    unsettled_adrc = [_fake("adrc-pd", 2.0, 0.0, os_=(4.75, 4.82), ts=(math.nan, 2.29)), good[1]]
    assert verdict(unsettled_adrc) == "does not hold"  # not settled = longer than the record
    diverged = [good[0], _fake("pd", 2.0, 0.0, diverged=True)]
    assert verdict(diverged) == NOT_TESTABLE
    assert verdict(good[:1]) == "not evaluated"


def test_every_claim_evaluates_when_no_run_diverged():
    from flexarm.experiments.reproduce.measures import EXTRA_KEYS

    s = default_settings()
    rng = np.random.default_rng(0)
    outcomes = {}
    for spec in experiment_specs(s)["specs"]:
        metrics = [{"joint": j + 1, **{k: float(rng.uniform(0.1, 5.0)) for k in METRIC_KEYS}} for j in range(2)]
        extras = {k: [float(rng.uniform(0.1, 1.0)) for _ in range(2)] for k in EXTRA_KEYS}
        outcomes[spec.key] = RunOutcome(spec=spec, status="ok", diverged_at=None, message=None, metrics=metrics,
                                        extras=extras, wall_time=0.0, n_samples=1)
    design = {"separation": {"free_over_bandwidth": 9.6, "omega_min_free_rad_s": 59.8, "slow_bandwidth_rad_s": 6.2,
                             "lowest_locked_rad_s": 4.9, "eso_omega0_rad_s": 20.0}}
    claims = evaluate_claims(outcomes, s, design)
    assert {c["verdict"] for c in claims} <= {"holds", "does not hold"}
    assert next(c for c in claims if c["id"] == "S1")["verdict"] == "holds"
    assert next(c for c in claims if c["id"] == "P1")["verdict"] == "holds"


def test_deflection_runaway_cuts_the_run():
    arm = flexarm.cases.liu2018()
    ctrl = flexarm.controllers.from_paper("adrc-npd", arm)
    traj = flexarm.trajectories.Maneuver(final=(np.pi / 3, np.pi / 4), speed=(2.0, 2.0))
    res = flexarm.simulate(arm, ctrl, traj, duration=0.05)
    assert deflection_runaway(res, arm, 1.0) is None
    hit = deflection_runaway(res, arm, 1e-9)
    assert hit is not None
    k, link, value = hit
    assert abs(value) > 1e-9 * arm.links[link].length
    cut = truncate_result(res, k + 1)
    assert cut.n_samples == k + 1 and np.array_equal(cut.theta, res.theta[: k + 1])
    assert deflection_runaway(res, arm, None) is None


def _tiny_settings(**kw):
    # small figures: these runs check numbers and files, not pictures (the quick report's figures are checked)
    return ReproductionSettings(**{**dict(duration=0.3, speed_grid=(2.0, 50.0), payload_levels=(0.0, 24.75),
                                          payload_speed_grid=(2.0, 50.0), error_speed=10.0, animation_duration=0.2,
                                          animation_frame_step=0.1, figure_dpi=50), **kw})


def test_custom_settings_overrides_torque_limits_and_compile_notice(tmp_path, monkeypatch, capsys):
    """A small custom run with overrides; a monkeypatched drive limit is stated and the runs beyond it named
    with their peak torque; a cold cache (monkeypatched) prints the compile notice and a progress bar."""
    import flexarm.simulation.compilation as fc

    tiny = _tiny_settings()
    monkeypatch.setattr(flexarm.cases, "torque_limits", lambda name: (900.0, 300.0))
    monkeypatch.setattr(fc, "simulator_cache_is_warm", lambda *args, **kwargs: False)
    summary = flexarm.reproduce(tmp_path, workers=1, settings=tiny, progress=True,
                                                 controller_overrides={"eso_omega0": 30.0,
                                                                       "adrc-npd": {"eso_omega0": 25.0}})
    err = capsys.readouterr().err
    assert re.search(r"compiling the simulator, first run only, about \d+ s", err), err[-2000:]
    assert re.search(r"compiling the simulator: \d+/\d+ loop", err), err[-2000:]  # the bar, with elapsed time
    assert err.index("compiling the simulator, first run only") < err.index("figure runs")
    assert summary["compile"]["cold"] and summary["numba_cache"].startswith("cold")
    # drive limits: every finished run above a limit is named, with its peak, and no other
    tq = summary["torque"]
    assert tq["limits"] == [900.0, 300.0]
    expected = {(r["id"], j + 1): m["peak_torque"] for r in summary["runs"] if r["status"] == "ok"
                for j, m in enumerate(r["metrics"]) if m["peak_torque"] > (900.0, 300.0)[j]}
    assert expected, "the monkeypatched limits should be exceeded by some runs"
    assert {(e["run_id"], e["joint"]): e["peak_torque"] for e in tq["exceeding"]} == expected
    md = (tmp_path / "report.md").read_text()
    sec = md[md.index("## 6. Drive torques"): md.index("## 7.")]
    assert "joint 1: 900 N m, joint 2: 300 N m" in sec
    for (run_id, j), v in expected.items():
        assert f"| {run_id} |" in sec and f"{v:.4g}" in sec
    assert "runs exceed the drive torque limits" in md[: md.index("## 1.")]
    assert summary["controllers"]["adrc-pd"]["eso_omega0"] == [30.0, 30.0]
    assert summary["controllers"]["adrc-npd"]["eso_omega0"] == [25.0, 25.0]
    assert summary["controller_overrides"]["pd"] == {"eso_omega0": 30.0}
    assert summary["settings"]["duration"] == 0.3 and summary["workers"] == 1
    md = (tmp_path / "report.md").read_text()
    assert "eso_omega0" in md and "Controller overrides: none" not in md
    for fig in FIGURES:
        assert (tmp_path / f"{fig}.png").is_file()
    with pytest.raises(ValueError):
        flexarm.reproduce(tmp_path, case="no-such-case", settings=tiny)


def test_compute_reproduction_writes_the_data_and_no_report(tmp_path):
    """The experiments stage alone: the same runs, tables and data files, no figure and no document; the report
    stage's run on the same settings gives the same numbers."""
    from flexarm.experiments.reproduce import compute_reproduction

    tiny = _tiny_settings(speed_grid=(2.0,), payload_levels=(0.0,), payload_speed_grid=(2.0,))
    data = compute_reproduction(tmp_path / "data", workers=1, settings=tiny, progress=False)
    written = {p.name for p in (tmp_path / "data").iterdir()}
    assert {"summary.json", "runs.csv", "sweep_speed.csv", "sweep_payload.csv", "claims.csv", "table_performance.csv",
            "runs", "stated_arm"} <= written
    assert not [n for n in written if n.endswith((".png", ".gif", ".html", ".md"))], written
    assert all("file" not in f for f in data["figures"].values()) and "report_s" not in data["timings"]
    full = flexarm.reproduce(tmp_path / "full", workers=1, settings=tiny, progress=False)
    assert (tmp_path / "full" / "report.html").is_file()
    assert [r["metrics"] for r in data["runs"]] == [r["metrics"] for r in full["runs"]]
    assert [c["verdict"] for c in data["claims"]] == [c["verdict"] for c in full["claims"]]
    with pytest.raises(AttributeError, match="flexarm.reproduce"):
        flexarm.experiments.reproduce.run_reproduction  # noqa: B018 - moved to the report stage


def test_case_liu2018_redoes_the_whole_case_study_on_it(tmp_path):
    """--case liu2018: every run on liu2018 (its loops diverge), claims resting on them not testable, and the
    stated-arm section reuses the case study's own runs (no extra maneuver runs).  The whole report, figures
    included (kept: the report stage drawn from a case study whose PD runs all diverge)."""
    tiny = _tiny_settings(duration=0.5)  # PD diverges within 10 ms, the ADRC loops after ~1 s
    summary = flexarm.reproduce(tmp_path, workers=2, case="liu2018", settings=tiny, progress=False)
    assert summary["case"]["name"] == "liu2018"
    plan = experiment_specs(tiny)
    assert summary["counts"]["runs"] == len(plan["specs"])
    assert summary["counts"]["diverged_by_controller"]["pd"] == summary["counts"]["runs_by_controller"]["pd"]
    st = summary["stated_arm"]
    assert st["is_main_case"] and st["linear_stability"] == summary["design"]["linear_stability"]
    fig04 = {r["controller"]: r for r in summary["runs"] if "fig04" in r["figures"]}
    for c, r in st["runs"].items():
        assert r["file"] == fig04[c]["file"] and r["status"] == fig04[c]["status"]
    assert not (tmp_path / "stated_arm" / "runs").exists() or not list((tmp_path / "stated_arm" / "runs").iterdir())
    verdicts = {c["id"]: c["verdict"] for c in summary["claims"]}
    assert verdicts["S1"] == "does not hold" and verdicts["4.2a"] == NOT_TESTABLE


# --------------------------------------------------------------------------- robustness studies (--extended)
EXT_FIGURES = ["ext_sensors", "ext_torque", "ext_modes", "ext_montecarlo"]


def _tiny_extended():
    from flexarm.experiments.reproduce.extended import ExtendedSettings

    return ExtendedSettings(quick=True, duration=3.0, noise_levels=(0.0, 3e-3), encoder_counts=(1024,), delays=(0, 4),
                            control_periods=(10,), torque_fractions=(0.25,), extra_modes=(1,), fine_substeps=2, draws=20, settle_time=2.5,
                            figure_dpi=100, series_points=400)


@pytest.fixture(scope="module")
def extended_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("extended")
    tiny = ReproductionSettings(duration=0.2, speed_grid=(2.0, 50.0), payload_levels=(0.0,), payload_speed_grid=(2.0,),
                                error_speed=10.0, animation_duration=0.1, animation_frame_step=0.05, figure_dpi=100)
    returned = flexarm.reproduce(out, workers=2, settings=tiny, progress=False, extended=True,
                                                  extended_settings=_tiny_extended())
    assert "extended" in returned
    summary = json.loads((out / "summary.json").read_text(),
                         parse_constant=lambda c: pytest.fail(f"summary.json is not strict JSON: {c}"))
    return out, summary


def _arm_of(ext):
    from flexarm.experiments.reproduce.extended import resolve_extended_case

    arm, name, _ = resolve_extended_case(ext["settings"]["case"])
    assert name == ext["case"]["name"]
    return arm


def _direct(arm, row, ext):
    """Redo a study run with flexarm.simulate from the parameters summary.json states."""
    from dataclasses import replace

    s = ext["settings"]
    p = row["plant"]
    plant = arm
    if p["ei_scale"] != 1.0 or p["rho_scale"] != 1.0 or p["payload"] or p["modes"]:
        plant = arm.replace(links=[replace(k, rigidity=k.rigidity * p["ei_scale"], density=k.density * p["rho_scale"],
                                           tip_mass=k.tip_mass + p["payload"]) for k in arm.links],
                            **({"modes": p["modes"]} if p["modes"] else {}))
    ctrl = flexarm.controllers.from_paper(row["controller"], arm, **({"eso_input": row["eso_input"]}
                                                                     if row["eso_input"] != "applied" else {}))
    sens = flexarm.Sensors(**row["sensors"]) if row["sensors"] else None
    act = flexarm.Actuators(torque_limit=tuple(row["actuators"]["torque_limit"])) if row["actuators"] else None
    traj = flexarm.trajectories.Maneuver(final=tuple(s["final"]), speed=(s["speed"],) * 2)
    k = row.get("substeps", 1)
    res = flexarm.simulate(arm, ctrl, traj, duration=s["duration"], dt=s["dt"] / k,
                           control_every=k * row.get("control_every", 1), plant=plant, sensors=sens, actuators=act)
    return res.metrics(band=s["band"])


def test_extended_files_figures_and_report_sections(extended_report):
    from PIL import Image

    from flexarm.report.reproduction.figures import LAYOUT_KEY

    out, summary = extended_report
    ext = summary["extended"]
    for fig in EXT_FIGURES:
        assert ext["figures"][fig]["file"] == f"{fig}.png"
        path = out / f"{fig}.png"
        with Image.open(path) as im:
            im.verify()
        with Image.open(path) as im:
            assert im.format == "PNG" and im.size[0] >= 1200 and im.size[1] >= 800
            im.load()
            assert np.unique(np.asarray(im.convert("L"))).size > 10, f"{fig} looks blank"
            assert im.text.get(LAYOUT_KEY) == "ok", (fig, im.text.get(LAYOUT_KEY))  # legends off the data
    for name in ["ext_sensors.csv", "ext_torque.csv", "ext_modes.csv", "ext_montecarlo.csv", "ext_settle_fraction.csv",
                 "ext_series.npz"]:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    md = (out / "report.md").read_text()
    html_text = (out / "report.html").read_text()
    for head in ["12. Robustness studies", "12.1 Sensor noise", "12.2 Torque limits", "12.3 Unmodelled modes",
                 "12.4 Monte Carlo", "13. Tuned and payload-aware designs", "14. Files", "Why not liu2018"]:
        assert head in md, head
    assert md.count("**Verdict.**") == 4 and md.count("**Setup.**") == 4
    for fig in EXT_FIGURES:
        assert f"({fig}.png)" in md and f'src="{fig}.png"' in html_text
    for key in ("sensors", "torque", "modes", "montecarlo"):
        study = ext["studies"][key]
        assert study["rows"] and study["verdict"] and all(isinstance(v, str) and v for v in study["verdict"])
    assert ext["case"]["name"] != "liu2018"
    record = ext["liu2018_record"]  # one row of each study on liu2018: its nominal loops diverge
    assert record and all(r["status"] == "diverged" for r in record if r["study"] == "nominal")
    # the verdict sentences carry the numbers of the table
    mc = ext["studies"]["montecarlo"]
    for c in ("pd", "adrc-pd", "adrc-npd"):
        assert f"{100 * mc['aggregate'][c]['settled_by']['fraction']:.1f} %" in " ".join(mc["verdict"])


def test_extended_tuned_and_payload_aware_section(extended_report):
    """Section 11: the designs on the paper's maneuvers and the Monte Carlo; a row equals a direct simulation."""
    from pathlib import Path

    from flexarm.experiments.reproduce import study_tuning
    from flexarm.experiments.tune import load_design
    from PIL import Image

    out, summary = extended_report
    tun = summary["extended"]["tuning"]
    designs = tun["designs"]
    assert designs[:3] == ["paper", "tuned", "payload-aware"]
    assert len(tun["maneuvers"]) == 4 * len(designs)
    assert all(tun["montecarlo"][d]["draws"] == summary["extended"]["settings"]["draws"] for d in designs)
    with Image.open(out / "ext_tuning.png") as im:
        assert im.size[0] >= 1000
    for f in ("ext_tuning_maneuvers.csv", "ext_tuning_montecarlo.csv"):
        assert (out / f).stat().st_size > 0
    assert tun["verdict"] and all(isinstance(v, str) and v for v in tun["verdict"])
    md = (out / "report.md").read_text()
    assert "payload-aware (RLS)" in md and "settled by" in md
    # the tuned design at omega = 2 with the payload, from its shipped file, simulated directly
    arm = _arm_of(summary["extended"])
    d = load_design(Path(study_tuning.__file__).parent / "data" / "tuned_geared_two_link.toml")
    s = summary["extended"]["settings"]
    res = flexarm.simulate(arm, flexarm.controllers.build(d["name"], arm, **d["params"]),
                           flexarm.trajectories.Maneuver(final=tuple(s["final"]), speed=(2.0, 2.0)),
                           duration=s["duration"], plant=arm.with_payload_increase(24.75))
    row = next(r for r in tun["maneuvers"] if r["design"] == "tuned" and r["speed"] == 2.0 and r["payload"] == 24.75)
    m = res.metrics(band=s["band"])
    assert row["overshoot"] == pytest.approx(max(j["overshoot"] for j in m), rel=1e-9)
    assert row["rms_error"] == pytest.approx(max(j["rms_error"] for j in m), rel=1e-9)


def test_extended_rows_equal_direct_simulations(extended_report):
    out, summary = extended_report
    ext = summary["extended"]
    arm = _arm_of(ext)
    runs = [next(r for r in ext["studies"]["sensors"]["rows"] if r["kind"] == "noise" and r["level"] > 0
                 and r["controller"] == "adrc-npd"),
            next(r for r in ext["studies"]["torque"]["rows"] if r["fraction"] < 1 and r["eso_input"] == "commanded"),
            next(r for r in ext["studies"]["modes"]["rows"] if r["extra_modes"] > 0 and r["controller"] == "pd")]
    for row in runs:
        assert row["status"] == "ok", row["run_id"]
    checked = 0
    for row in runs:
        spec = ext["runs"][row["run_id"]]
        metrics = _direct(arm, spec, ext)
        for j, m in enumerate(metrics):
            for key in ("overshoot", "settling_time", "rms_error", "residual_vibration", "peak_torque"):
                assert _close(_none_if_nan(m[key]), row[key][j]), (row["run_id"], key, m[key], row[key][j])
        checked += 1
    assert checked == 3
    # one Monte Carlo draw, with the plant built here from the drawn numbers
    mrow = next(r for r in ext["studies"]["montecarlo"]["rows"] if r["controller"] == "adrc-pd" and r["draw"] == 3)
    spec = {"controller": "adrc-pd", "eso_input": "applied", "sensors": None, "actuators": None,
            "plant": {"modes": None, "ei_scale": mrow["ei_scale"], "rho_scale": mrow["rho_scale"],
                      "payload": mrow["payload"]}}
    metrics = _direct(arm, spec, ext)
    for j, m in enumerate(metrics):
        for key in ("overshoot", "settling_time", "rms_error"):
            assert _close(_none_if_nan(m[key]), mrow[f"{key}_{j + 1}"]), (key, m[key], mrow[f"{key}_{j + 1}"])


def test_extended_control_period_rows(extended_report):
    """The study-1 "period" rows: a stable one equals a direct flexarm.simulate(..., control_every=k) call, a
    diverged one diverges there at the same time; the table, the CSV and the verdict carry them."""
    out, summary = extended_report
    ext = summary["extended"]
    s = ext["settings"]
    arm = _arm_of(ext)
    assert s["control_periods"] == [1, 10]
    rows = [r for r in ext["studies"]["sensors"]["rows"] if r["kind"] == "period"]
    assert sorted((r["controller"], r["level"]) for r in rows) == sorted(
        (c, k) for c in ("pd", "adrc-pd", "adrc-npd") for k in (1, 10))
    for r in rows:
        assert r["control_every"] == r["level"] and math.isclose(r["control_period_s"], r["level"] * s["dt"])
        assert ext["runs"][r["run_id"]]["control_every"] == r["level"]
        assert r["linear"] is not None and isinstance(r["linear"]["stable"], bool)
    # k = 1 is the nominal run itself (reused, not rerun)
    for c in ("pd", "adrc-pd", "adrc-npd"):
        r1 = next(r for r in rows if r["controller"] == c and r["level"] == 1)
        assert r1["run_id"] == ext["nominal"][c]["run_id"]
    ok = next(r for r in rows if r["level"] == 10 and r["controller"] == "adrc-npd")
    assert ok["status"] == "ok", ok["run_id"]
    spec = ext["runs"][ok["run_id"]]
    assert spec["sensors"] is None and spec["substeps"] == 1
    for j, m in enumerate(_direct(arm, spec, ext)):
        for key in ("overshoot", "settling_time", "rms_error", "residual_vibration", "peak_torque"):
            assert _close(_none_if_nan(m[key]), ok[key][j]), (ok["run_id"], key, m[key], ok[key][j])
    for r in rows:
        spec = ext["runs"][r["run_id"]]
        if r["status"] != "ok" and spec["divergence_kind"] == "simulate":
            with pytest.raises(flexarm.SimulationDiverged) as exc:
                _direct(arm, spec, ext)
            assert math.isclose(exc.value.time, r["diverged_at"]), r["run_id"]
    # the table, the CSV and the verdict
    md = (out / "report.md").read_text()
    assert "control period 5 ms (every 10 step(s))" in md
    with (out / "ext_sensors.csv").open() as fh:
        csv_rows = [r for r in csv.DictReader(fh) if r["kind"] == "period"]
    assert len(csv_rows) == len(rows) and all(float(r["control_period_s"]) > 0 for r in csv_rows)
    verdict = " ".join(ext["studies"]["sensors"]["verdict"])
    assert "Control period (" in verdict and "Linearised sampled loop at rest" in verdict
    for c, label in (("pd", "PD"), ("adrc-pd", "ADRC-PD"), ("adrc-npd", "ADRC-NPD")):
        r10 = next(r for r in rows if r["controller"] == c and r["level"] == 10)
        if r10["status"] != "ok":
            assert f"{label} " in verdict and f"diverges at 5 ms (t = {r10['diverged_at']:.3g} s)" in verdict


def test_extended_monte_carlo_counts(extended_report):
    out, summary = extended_report
    ext = summary["extended"]
    s = ext["settings"]
    mc = ext["studies"]["montecarlo"]
    lo, hi = ext["payload_range"]
    draws = mc["draws"]
    assert len(draws) == s["draws"] == 20
    for d in draws:
        assert s["ei_range"][0] <= d["ei_scale"] <= s["ei_range"][1]
        assert s["rho_range"][0] <= d["rho_scale"] <= s["rho_range"][1]
        assert lo <= d["payload"] <= hi
    with (out / "ext_montecarlo.csv").open() as fh:
        csv_rows = list(csv.DictReader(fh))
    assert len(csv_rows) == 3 * s["draws"]

    def settled(r, t):
        ts = [r["settling_time_1"], r["settling_time_2"]]
        return r["status"] == "ok" and all(v is not None for v in ts) and max(ts) <= t

    for c in ("pd", "adrc-pd", "adrc-npd"):
        rows = [r for r in mc["rows"] if r["controller"] == c]
        assert [r["draw"] for r in rows] == list(range(s["draws"]))  # same draws for every controller
        agg = mc["aggregate"][c]
        t = s["settle_time"]
        assert agg["settled_by"]["fraction"] == sum(settled(r, t) for r in rows) / len(rows)
        assert agg["diverged"] == sum(r["status"] != "ok" for r in rows)
        for k, tk in enumerate(mc["t_grid"]):
            assert agg["curve"][k] == sum(settled(r, tk) for r in rows) / len(rows)
        cr = [r for r in csv_rows if r["controller"] == c]
        assert sum(1 for r in cr if r["settle_time"] not in ("", "inf") and float(r["settle_time"]) <= t) == \
            sum(settled(r, t) for r in rows)
    # the same seed gives the same draws
    from flexarm.experiments.reproduce.extended import mc_draws

    again = mc_draws(_tiny_extended(), tuple(ext["payload_range"]))
    assert [d["payload"] for d in again] == [d["payload"] for d in draws]


def test_extended_settings_and_cli():
    from flexarm.report.reproduction.cli import build_parser
    from flexarm.experiments.reproduce.extended import ExtendedSettings, default_extended_settings

    full, quick = default_extended_settings(), default_extended_settings(True)
    assert full.draws >= 500 and quick.draws < full.draws and full.duration == 6.0 and full.dt == 5e-4
    assert full.noise_levels[0] == 0.0 and len(full.noise_levels) >= 5 and full.band == 0.02
    assert default_extended_settings(True, draws=7, case="stiff-geared-test-arm").draws == 7
    with pytest.raises(ValueError):
        ExtendedSettings(duration=1.0001)
    with pytest.raises(ValueError):
        ExtendedSettings(torque_fractions=(1.5,))
    with pytest.raises(ValueError):
        ExtendedSettings(ei_range=(1.2, 0.8))
    assert full.control_periods[0] == 1 and len(full.control_periods) >= 3 and len(quick.control_periods) == 2
    assert ExtendedSettings(control_periods=(4, 2, 2.0)).control_periods == (1, 2, 4)
    for bad in ((2.5,), (0,), (-1,), ("x",), (10_000,)):
        with pytest.raises(ValueError):
            ExtendedSettings(control_periods=bad)
    args = build_parser().parse_args(["--extended", "--quick", "--draws", "30", "--extended-case", "geared_two_link"])
    assert args.extended and args.draws == 30 and args.extended_case == "geared_two_link"
    args = build_parser().parse_args([])
    assert not args.extended and args.draws is None and args.extended_case is None
    from flexarm.report.reproduction.cli import run_command

    with pytest.raises(ValueError, match="--draws and --extended-case need --extended"):  # exit status 2, one line
        run_command(build_parser().parse_args(["--draws", "30"]))


def test_extended_fallback_arm_is_stable():
    from flexarm.analysis.linearization import linearize_closed_loop
    from flexarm.experiments.reproduce.extended import FALLBACK_NAME, fallback_arm, resolve_extended_case

    arm, name, _ = resolve_extended_case(FALLBACK_NAME)
    assert name == FALLBACK_NAME and arm.modes == fallback_arm().modes
    for c in ("pd", "adrc-pd", "adrc-npd"):
        lin = linearize_closed_loop(flexarm.controllers.from_paper(c, arm), (0.0, 0.0), sampled=True, dt=5e-4)
        assert lin.is_stable, c
