"""Every example script in examples/ runs to completion (in a temporary working directory)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))


def test_examples_exist():
    assert len(SCRIPTS) >= 4, f"expected the example scripts in {EXAMPLES}"
    assert (EXAMPLES / "two_link_arm.toml").is_file()
    for script in SCRIPTS:
        assert "# %%" in script.read_text(), f"{script.name} has no '# %%' cells"


@pytest.mark.parametrize("script", SCRIPTS, ids=[s.name for s in SCRIPTS])
def test_example_runs(script, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, f"{script.name} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
    assert proc.stdout.strip(), f"{script.name} printed nothing"
    if script.name.startswith("04_"):
        from PIL import Image

        with Image.open(tmp_path / "comparison.png") as im:
            assert im.size[0] > 600 and im.size[1] > 400
    if script.name.startswith("02_"):
        assert (tmp_path / "adrc-npd.nc").is_file()
    if script.name.startswith("07_"):
        # the user-written part ran compiled and, in plain Python, through the slow path with the same numbers
        assert "slow path" in proc.stdout
        diff = float(proc.stdout.rsplit("largest difference", 1)[1].split()[0])
        assert diff < 1e-9
