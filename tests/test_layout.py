"""The package reads as its pipeline: each module imports only from its own stage or the stages before it.

Stages, left to right: shared helpers -> model -> control -> simulation -> analysis -> experiments -> report
-> cli -> the public API (``flexarm/__init__.py``).  Every import of a flexarm module, at module level or inside a
function, is checked; the deliberate exceptions (:data:`ALLOWED`) are :meth:`flexarm.SimulationResult.plot`, which
imports the plotting function of the report stage when called (results are data; plotting is kept apart from them,
as in python-control), and the former ``python -m flexarm.experiments.reproduce`` entry point, which forwards to the
command line.  Each module's docstring starts with its stage in brackets.
"""

import ast
import functools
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


@functools.cache
def _tree(path: Path) -> ast.Module:
    """The parsed source of ``path``, once per session (the tests below only read it)."""
    return ast.parse(path.read_text(), str(path))


def _imports(module: str, path: Path, is_pkg: bool):
    package = module if is_pkg else module.rsplit(".", 1)[0]
    tree = _tree(path)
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
        doc = ast.get_docstring(_tree(path)) or ""
        tag = TAG[_rank(module)] if module.count(".") else TAG[8]
        if module.split(".")[-1] in ("_validation", "_version", "_startup"):
            tag = TAG[0]
        if not doc.startswith(tag):
            bad.append(f"{module}: {doc[:60]!r} should start with {tag!r}")
    assert not bad, "\n".join(bad)


# --------------------------------------------------------------------------------------------- module size
#: No module under src/flexarm is longer than this many lines (a longer one holds several concepts: split it).
MAX_MODULE_LINES = 1000
#: Modules allowed beyond MAX_MODULE_LINES, with the reason.  Keep it short; remove an entry once the module is split.
LONG_MODULES = {
    # the compiled (numba) dynamics kernels of the arm: kernels call one another, and numba's on-disk cache does not
    # notice when a kernel in another module changes (docs/performance.md), so they are kept in one module
    "flexarm.model._kernels": "compiled dynamics kernels that call one another (numba cache invalidation)",
}


def _line_count(path: Path) -> int:
    return len(path.read_text().splitlines())


def test_no_module_exceeds_the_stated_size():
    long = {module: _line_count(path) for module, path, _ in _modules() if _line_count(path) > MAX_MODULE_LINES}
    bad = [f"{m}: {n} lines" for m, n in sorted(long.items()) if m not in LONG_MODULES]
    assert not bad, f"modules longer than {MAX_MODULE_LINES} lines (split them by concept):\n" + "\n".join(bad)
    stale = sorted(set(LONG_MODULES) - set(long))
    assert not stale, f"LONG_MODULES entries no longer needed (shorter than {MAX_MODULE_LINES} lines): {stale}"


def test_the_split_modules_are_short():
    """The two former largest modules (sweep/spec.py 1,319 lines, reproduce/extended.py 1,456) are split by concept."""
    exp = SRC / "experiments"
    for rel in ("sweep/spec.py", "sweep/parameters.py", "sweep/axes.py", "sweep/case_ids.py", "sweep/sweepspec.py",
                "sweep/loading.py", "reproduce/extended.py", "reproduce/extended_settings.py",
                "reproduce/extended_runs.py", "reproduce/study_sensors.py", "reproduce/study_torque.py",
                "reproduce/study_modes.py", "reproduce/study_montecarlo.py"):
        assert _line_count(exp / rel) < 700, rel


# --------------------------------------------------------------------------------------------- import circles
#: Import circles allowed (every import counts, at module level or inside a function), with the reason.  Each is a
#: lazy import inside a function, made at call time, so no module is ever imported half-initialised.
CIRCLES = {
    frozenset({"flexarm.simulation.results", "flexarm.report.plotting"}):
        "SimulationResult.plot() imports the report stage's plotting function when called (see ALLOWED)",
}
#: flexarm.control.composite imports the built-in controllers at its end so that they register themselves, and they
#: import composite's registry lazily: circles between composite and these modules are the registration pattern
_REGISTERING = {"flexarm.control.bandwidth_adrc", "flexarm.control.computed_torque", "flexarm.control.full_lqr",
                "flexarm.control.strain_feedback", "flexarm.control.input_shaping", "flexarm.control.payload",
                "flexarm.control._builtin"}


def _import_graph() -> dict[str, set[str]]:
    known = {module for module, _, _ in _modules()}
    graph = {module: set() for module in known}
    for module, path, is_pkg in _modules():
        for target, _ in _imports(module, path, is_pkg):
            if target in known and target != module:
                graph[module].add(target)
    return graph


def _circles(graph) -> list[set[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index, low, on_stack, stack, out, counter = {}, {}, set(), [], [], [0]
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, it = work[-1]
            for nxt in it:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter[0]
                    counter[0] += 1
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(graph[nxt]))))
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = set()
                    while True:
                        m = stack.pop()
                        on_stack.discard(m)
                        component.add(m)
                        if m == node:
                            break
                    if len(component) > 1:
                        out.append(component)
    return out


def test_circle_finder_finds_a_circle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert _circles(graph) == [{"a", "b", "c"}]
    assert _circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_in_experiments():
    """No module of the experiments stage takes part in an import circle, counting lazy imports in functions too."""
    bad = [sorted(c) for c in _circles(_import_graph()) if any(m.startswith("flexarm.experiments") for m in c)]
    assert not bad, f"import circles in flexarm.experiments: {bad}"


def test_import_circles_are_only_the_stated_ones():
    unexpected = []
    for component in _circles(_import_graph()):
        if frozenset(component) in CIRCLES:
            continue
        if component - _REGISTERING == {"flexarm.control.composite"}:
            continue
        unexpected.append(sorted(component))
    assert not unexpected, f"import circles beyond CIRCLES: {unexpected}"


def test_split_modules_import_first_in_a_fresh_interpreter():
    """Each module of the split sweep spec and extended reproduction imports on its own (no order dependence); and
    ``import flexarm.cli`` imports no SciPy submodule, pandas, matplotlib, python-control or xarray."""
    import subprocess
    import sys

    modules = [f"flexarm.experiments.sweep.{m}" for m in ("parameters", "axes", "case_ids", "sweepspec", "loading",
                                                          "spec")]
    modules += [f"flexarm.experiments.reproduce.{m}" for m in ("extended_settings", "extended_runs", "study_sensors",
                                                               "study_torque", "study_modes", "study_montecarlo",
                                                               "extended", "study_tuning")]
    # first: flexarm and its command line import none of the heavy libraries, which the functions that use them
    # import (`flexarm simulate --help`: 0.7 instead of 1.2 s)
    heavy = ("scipy.linalg", "scipy.optimize", "scipy.interpolate", "scipy.integrate", "pandas", "matplotlib",
             "control", "xarray")
    code = ("import importlib, sys\n"
            "import flexarm.cli\n"
            f"loaded = [m for m in {heavy!r} if m in sys.modules]\n"
            "assert not loaded, f'import flexarm.cli imported {loaded}'\n"
            f"for name in {modules!r}:\n"
            "    for k in [k for k in sys.modules if k == 'flexarm' or k.startswith('flexarm.')]:\n"
            "        del sys.modules[k]\n"
            "    importlib.import_module(name)\n"
            "print('imported')\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0 and "imported" in done.stdout, done.stderr[-3000:]


def test_every_import_from_the_split_modules_resolves():
    """Every ``from <sweep spec / extended module> import name`` in the tree (lazy ones included, so a name moved
    out of the former single modules would otherwise fail only when that function runs) names an existing object."""
    import importlib

    split = {f"flexarm.experiments.sweep.{m}" for m in ("spec", "parameters", "axes", "case_ids", "sweepspec",
                                                         "loading")}
    split |= {f"flexarm.experiments.reproduce.{m}" for m in ("extended", "extended_settings", "extended_runs",
                                                             "study_sensors", "study_torque", "study_modes",
                                                             "study_montecarlo")}
    root = SRC.parents[1]
    files = [(m, p, pkg) for m, p, pkg in _modules()]
    for folder in ("tests", "scripts", "benchmarks", "examples"):
        files += [(None, p, False) for p in sorted((root / folder).rglob("*.py"))] if (root / folder).is_dir() else []
    missing, checked = [], 0
    for module, path, is_pkg in files:
        package = (module if is_pkg else module.rsplit(".", 1)[0]) if module else ""
        for node in ast.walk(_tree(path)):
            if not isinstance(node, ast.ImportFrom):
                continue
            if node.level:
                if not module:
                    continue
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target not in split:
                continue
            imported = importlib.import_module(target)
            for alias in node.names:
                checked += 1
                if alias.name != "*" and not hasattr(imported, alias.name):
                    missing.append(f"{path.name}:{node.lineno} from {target} import {alias.name}")
    assert checked >= 10, checked  # the tree does import from them (study_tuning, the tests, the sweep package)
    assert not missing, "\n".join(missing)
