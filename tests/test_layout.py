"""The package reads as its pipeline: each module imports only from its own stage or the stages before it.

Stages, left to right: shared helpers -> model -> control -> simulation -> analysis -> experiments -> report
-> cli -> the public API (``flexarm/__init__.py``).  Every import of a flexarm module, at module level or inside a
function, is checked; the deliberate exceptions (:data:`ALLOWED`) are :meth:`flexarm.SimulationResult.plot`, which
imports the plotting function of the report stage when called (results are data; plotting is kept apart from them,
as in python-control), and the former ``python -m flexarm.experiments.reproduce`` entry point, which forwards to the
command line.  Each module's docstring starts with its stage in brackets.
"""

import ast
from pathlib import Path

import pytest

import flexarm

SRC = Path(flexarm.__file__).parent
RANK = {"_validation": 0, "_version": 0, "_startup": 0, "model": 1, "control": 2, "simulation": 3, "analysis": 4, "experiments": 5,
        "report": 6, "cli": 7, "__init__": 8}
TAG = {0: "[shared by every stage]", 1: "[model]", 2: "[control]", 3: "[simulation]", 4: "[analysis]",
       5: "[experiments]", 6: "[report]", 7: "[cli", 8: "[public API]"}
# (importer, imported) pairs allowed against the direction, with the reason
ALLOWED = {
    ("flexarm.simulation.results", "flexarm.report.plotting"): "SimulationResult.plot() delegates to the report stage",
    ("flexarm.experiments.reproduce.__main__", "flexarm.cli"): "the former `python -m flexarm.experiments.reproduce` "
                                                              "forwards to `flexarm reproduce` (nothing imports it)",
}


def _modules():
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC.parent).with_suffix("")
        parts = list(rel.parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        yield ".".join(parts), path, is_pkg


def _rank(module: str) -> int:
    parts = module.split(".")
    if len(parts) == 1:
        return RANK["__init__"]
    return RANK[parts[1]]


def _imports(module: str, path: Path, is_pkg: bool):
    package = module if is_pkg else module.rsplit(".", 1)[0]
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("flexarm"):
                continue
            # `from pkg import submodule` imports the submodule
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                yield (sub if (SRC.parent / Path(*sub.split("."))).with_suffix(".py").exists()
                       or (SRC.parent / Path(*sub.split("."))).is_dir() else target), node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("flexarm"):
                    yield alias.name, node.lineno


def test_every_import_points_left():
    bad = []
    for module, path, is_pkg in _modules():
        own = _rank(module)
        for target, line in _imports(module, path, is_pkg):
            if target == "flexarm" or (module, target) in ALLOWED:
                if target == "flexarm" and own < RANK["__init__"]:
                    bad.append(f"{module}:{line} imports the public API package 'flexarm'")
                continue
            if _rank(target) > own:
                bad.append(f"{module}:{line} imports {target} (a later stage)")
    assert not bad, "imports against the pipeline:\n" + "\n".join(bad)


def test_allowed_exceptions_are_still_needed():
    found = set()
    for module, path, is_pkg in _modules():
        for target, _ in _imports(module, path, is_pkg):
            found.add((module, target))
    assert set(ALLOWED) <= found, f"stale entries in ALLOWED: {set(ALLOWED) - found}"


def test_first_docstring_line_names_the_stage():
    bad = []
    for module, path, is_pkg in _modules():
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        tag = TAG[_rank(module)] if module.count(".") else TAG[8]
        if module.split(".")[-1] in ("_validation", "_version", "_startup"):
            tag = TAG[0]
        if not doc.startswith(tag):
            bad.append(f"{module}: {doc[:60]!r} should start with {tag!r}")
    assert not bad, "\n".join(bad)
