"""The mutation run's planted bugs (tests/mutation/run_mutations.py) still apply to today's sources.

The run itself is not part of the suite (tens of minutes); this checks in a fraction of a second that every
patch's snippet occurs exactly once in its file, so a moved line is noticed here and not when the run is due.
"""

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "tests" / "mutation" / "run_mutations.py"


def _load():
    spec = importlib.util.spec_from_file_location("flexarm_run_mutations", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


RUN = _load()


def test_script_is_not_collected_by_default():
    # pytest collects test_*.py / *_test.py only: the run must stay a script
    assert not SCRIPT.name.startswith("test_") and not SCRIPT.stem.endswith("_test")


def test_at_least_twenty_distinct_mutations_across_the_pipeline():
    names = [m.name for m in RUN.MUTATIONS]
    assert len(names) == len(set(names))
    assert len(names) >= 20
    stages = {m.file.split("/", 1)[0] for m in RUN.MUTATIONS}
    assert {"model", "control", "simulation", "analysis"} <= stages


@pytest.mark.parametrize("mut", RUN.MUTATIONS, ids=lambda m: m.name)
def test_patch_applies_exactly_once(mut, tmp_path):
    src = ROOT / "src" / "flexarm" / mut.file
    assert src.is_file(), f"{mut.name}: no file src/flexarm/{mut.file}"
    text = src.read_text()
    assert mut.old != mut.new
    assert text.count(mut.old) == 1, f"{mut.name}: snippet found {text.count(mut.old)} times in {mut.file}"
    # the script's own apply() on a copy changes the file, and only at the snippet
    dest = tmp_path / "src" / "flexarm" / mut.file
    dest.parent.mkdir(parents=True)
    dest.write_text(text)
    RUN.apply(mut, tmp_path)
    mutated = dest.read_text()
    head, tail = text.split(mut.old)
    assert mutated == head + mut.new + tail
    # every mapped test file, or file::function, exists
    assert not RUN.missing_tests(mut), f"{mut.name}: tests not found: {RUN.missing_tests(mut)}"


def test_copy_starts_without_numba_cache(tmp_path):
    # a cached kernel beside the sources must not travel into a cold copy
    copy = RUN.copy_tree(tmp_path / "copy")
    assert (copy / "src" / "flexarm" / "model" / "_kernels.py").is_file()
    assert not list((copy / "src").rglob("*.nb[ic]"))
