"""Every example script in examples/ runs to completion (in a temporary working directory), and one number it
prints is checked against an expectation that does not come from flexarm's own output (a closed form, the
paper's published value, a physical bound)."""

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))
NUM = r"([-+]?[0-9.]+(?:e[-+]?\d+)?|nan)"


def _tip_mass_roots(mass_ratio, count):
    """Roots of the closed-form frequency equation of a cantilever with a tip mass (no rotary inertia),
    1 + cos x cosh x + (M / rho l) x (cos x sinh x - sin x cosh x) = 0, by bracketing and brentq."""
    from scipy.optimize import brentq

    def f(x):
        return (1 + math.cos(x) * math.cosh(x)
                + mass_ratio * x * (math.cos(x) * math.sinh(x) - math.sin(x) * math.cosh(x))) / math.cosh(x)

    xs = np.linspace(0.05, 4.0 * count, 4000)
    v = np.array([f(x) for x in xs])
    idx = np.flatnonzero(np.sign(v[:-1]) != np.sign(v[1:]))[:count]
    return np.array([brentq(f, xs[i], xs[i + 1], xtol=1e-14) for i in idx])


def _check_01(out, tmp_path):
    # link 1 of liu2018 (l = 2 m, rho = 10 kg/m, EI = 5184 N m^2, tip mass 10 kg): its clamped-mass frequencies are
    # the roots of the closed-form tip-mass equation; mu and omega_min are the paper's stated numbers
    link1 = [float(v) for v in re.search(r"link 1: \[\s*([0-9.]+)\s+([0-9.]+)\s*\] rad/s", out).groups()]
    x = _tip_mass_roots(10.0 / (10.0 * 2.0), 2)
    np.testing.assert_allclose(link1, np.round(x**2 * math.sqrt(5184.0 / (10.0 * 2.0**4)), 2), atol=0.0051)
    mu, w = re.search(r"mu = ([0-9.]+) s .*frequency ([0-9.]+) rad/s", out).groups()
    assert (float(mu), float(w)) == (0.0167, 59.81)


def _check_02(out, tmp_path):
    # the paper's slow-loop gains (both poles at -2.5: kp = 6.25, kd = 5, section 4.1) and one sample per 0.5 ms
    # step over 4 s, both ends included
    assert "kp = (6.25, 6.25), kd = (5.0, 5.0)" in out
    assert int(re.search(r"saved adrc-npd\.nc with (\d+) samples", out).group(1)) == round(4.0 / 5e-4) + 1
    assert (tmp_path / "adrc-npd.nc").is_file()


def _check_03(out, tmp_path):
    # section 4.2's claim on the arm where the design works: with the payload increase the ADRC schemes track both
    # joints with a smaller RMS error than PD; on liu2018 PD diverges within milliseconds (the sampled derivative)
    rows = {(m[0], m[1]): m[2:] for m in re.findall(rf"^(\S+)\s+(pd|adrc-pd|adrc-npd)\s+(ok|diverged at t = {NUM} s)"
                                                   rf"\s+{NUM}\s+{NUM}", out, re.M)}
    pd = [float(v) for v in rows[("geared_two_link", "pd")][2:]]
    for name in ("adrc-pd", "adrc-npd"):
        ours = [float(v) for v in rows[("geared_two_link", name)][2:]]
        assert ours[0] < pd[0] and ours[1] < pd[1], (name, ours, pd)
    assert float(rows[("liu2018", "pd")][1]) < 0.05


def _check_04(out, tmp_path):
    from PIL import Image

    with Image.open(tmp_path / "comparison.png") as im:
        assert im.size[0] > 600 and im.size[1] > 400
    # every loop on the default arm is stable: at 3 s each joint is within 2 % of its step (pi/3, pi/4)
    finals = re.findall(rf"^(pd|adrc-pd|adrc-npd): theta\(3 s\) = {NUM}, {NUM} rad", out, re.M)
    assert len(finals) == 3, out
    for _, t1, t2 in finals:
        assert abs(float(t1) - math.pi / 3) < 0.02 * math.pi / 3 and abs(float(t2) - math.pi / 4) < 0.02 * math.pi / 4


def _check_05(out, tmp_path):
    # section 4.2's claim at omega = 2 on the nominal default arm: the ADRC schemes overshoot less than PD
    geared = out[out.index("geared_two_link"):]
    os_ = {name: (float(a), float(b)) for name, a, b in
           re.findall(rf"omega\s+2\s+\+ 0\.00 kg\s+(pd|adrc-pd|adrc-npd)\s+{NUM} /\s*{NUM} %", geared)}
    assert set(os_) == {"pd", "adrc-pd", "adrc-npd"}, geared
    for name in ("adrc-pd", "adrc-npd"):
        assert all(a < b for a, b in zip(os_[name], os_["pd"])), os_


def _check_06(out, tmp_path):
    # with the torque limit the applied torque never exceeds it, and the maneuver asks for more: the peak torque
    # printed is the limit itself, on both joints
    for limit, p1, p2 in re.findall(rf"torque limit {NUM} N m, ESO fed \w+\s.*peak torque\s+{NUM} /\s*{NUM} N m", out):
        # (the limit is printed to 1 N m, the peaks to 0.1 N m)
        assert abs(float(p1) - float(limit)) <= 0.55 and abs(float(p2) - float(limit)) <= 0.55
    assert len(re.findall("torque limit", out)) == 2


def _check_07(out, tmp_path):
    # the user-written part ran compiled and, in plain Python, through the slow path with the same numbers
    assert "slow path" in out
    diff = float(out.rsplit("largest difference", 1)[1].split()[0])
    assert diff < 1e-9


CHECKS = {f"0{k}": globals()[f"_check_0{k}"] for k in range(1, 8)}


def test_examples_exist():
    assert len(SCRIPTS) >= 4, f"expected the example scripts in {EXAMPLES}"
    assert (EXAMPLES / "two_link_arm.toml").is_file()
    for script in SCRIPTS:
        assert "# %%" in script.read_text(), f"{script.name} has no '# %%' cells"
    assert {s.name[:2] for s in SCRIPTS} <= set(CHECKS), "every example needs its check in CHECKS"


@pytest.mark.parametrize("script", SCRIPTS, ids=[s.name for s in SCRIPTS])
def test_example_runs(script, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, f"{script.name} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
    assert proc.stdout.strip(), f"{script.name} printed nothing"
    CHECKS[script.name[:2]](proc.stdout, tmp_path)
