import os
import sys
import time

import pytest

#: When this conftest was imported: the start of the session as the user sees it (pytest's own "passed in ..."
#: starts after ``pytest_sessionstart``, i.e. after the simulator's precompile below).
_IMPORTED = time.monotonic()
_PRECOMPILE_S = None

os.environ.setdefault("MPLBACKEND", "Agg")
# Python's default, bytecode cached in __pycache__: an environment that turns it off (this sandbox sets
# PYTHONDONTWRITEBYTECODE=1) makes every test subprocess (README commands, CLI runs, examples, workers) compile
# flexarm's ~90 modules from source again, ~0.2 s of CPU each
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
sys.dont_write_bytecode = False
# Ctrl-C at Python's default in the session and in every command it starts, as in a terminal: a session started in
# the background by a shell without job control (`pytest &` in a script) inherits SIGINT ignored, and so would
# every child (a process that starts with SIGINT ignored keeps it so), which the tests that interrupt a command
# (tests/test_fuzz_cli.py, test_sweep_interrupt.py, test_tune.py) then cannot interrupt
import signal  # noqa: E402

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

import flexarm  # noqa: E402


def three_link_arm(gravity=None, damping_ratio=0.0, boundary="payload"):
    """A 3-link arm with unequal mode counts and every kind of inertia."""
    L = flexarm.Link
    return flexarm.FlexibleArm(
        links=[
            L(length=1.0, density=2.0, rigidity=30.0, tip_mass=0.5, tip_inertia=0.01),
            L(length=0.7, density=1.0, rigidity=10.0, tip_mass=0.3, tip_inertia=0.002),
            L(length=0.5, density=1.5, rigidity=5.0, tip_mass=0.2, tip_inertia=0.001),
        ],
        modes=[2, 3, 1],
        hub_inertia=[0.1, 0.05, 0.02],
        gravity=gravity,
        damping_ratio=damping_ratio,
        mode_boundary=boundary,
    )


def pytest_configure(config):
    """In a pytest-xdist worker, one garbage collection instead of pytest's five at the end of the session (its
    ``unraisableexception`` plugin collects "harder" there to surface exceptions raised in ``__del__``; each test's
    own are reported with it, and a worker has sent every report by then).  A full collection of a worker's heap
    (every test module, hundreds of compiled kernels) takes ~0.5 s: the five were seconds at the end of a cold
    run in which both workers had finished their tests.  A private pytest name, hence the guard."""
    if not hasattr(config, "workerinput"):
        return
    try:
        from _pytest.unraisableexception import gc_collect_iterations_key
    except ImportError:  # another pytest: its default
        return
    config.stash[gc_collect_iterations_key] = 1


def pytest_sessionstart(session):
    """From a cold numba cache, compile the closed-loop simulator of the paper's schemes once, before any test,
    its compositions in two processes at once (flexarm.simulation.compilation), instead of serially in the first
    test.  Under pytest-xdist this runs in the controlling process only, so the workers start on a warm on-disk
    cache rather than each compiling the same code.

    ``FLEXARM_TEST_PRECOMPILE=0`` skips it (tests/mutation/run_mutations.py: a mutated copy compiles only the loops
    its selected tests use)."""
    if os.environ.get("FLEXARM_TEST_PRECOMPILE", "1") == "0" or hasattr(session.config, "workerinput"):
        return
    from flexarm.simulation.compilation import compile_simulator

    _start_boundscheck_grid(session.config)
    global _PRECOMPILE_S
    t0 = time.monotonic()
    compile_simulator(workers=2, progress=False)
    _PRECOMPILE_S = time.monotonic() - t0
    _raise_grid_priority()


_GRID = {}


def _start_boundscheck_grid(config):
    """Start tests/boundscheck_grid.py (one serial subprocess, ~60 CPU-s, mostly compilation with bounds checks)
    with the session, at a lower priority, when the session runs tests/test_boundscheck.py whole: beside the
    precompile, whose two processes leave a core idle while one waits for the other's plant step, instead of as
    the longest test of one worker.  The test waits for it (``boundscheck_grid.BACKGROUND_ENV`` names the run's
    directory, for the xdist workers too); otherwise the test starts it itself."""
    import tempfile
    from pathlib import Path

    import boundscheck_grid

    test = Path(boundscheck_grid.__file__).resolve().with_name("test_boundscheck.py")
    if config.option.keyword or config.option.markexpr:
        return
    whole = [Path(a).resolve() for a in map(str, config.args) if "::" not in a]  # files and folders, not test ids
    if not any(p == test or p in test.parents for p in whole):
        return
    run = Path(tempfile.mkdtemp(prefix="flexarm-boundscheck-"))
    _GRID["run"], _GRID["proc"] = run, boundscheck_grid.start(run, nice=10)
    os.environ[boundscheck_grid.BACKGROUND_ENV] = str(run)


def _raise_grid_priority():
    """The background grid back to the normal priority once the precompile is done (its processes' nice value 0).

    At nice 10 it used the core that the precompile leaves idle, but beside the two busy test workers it got a
    tenth of a core: the fewer CPU-seconds the tests take, the longer their last test waited for it at the end
    of the run (3-8 s, then 17 s once the tests stopped compiling a separate accelerations kernel), with a core
    idle whenever the other worker had finished.  At the normal priority it shares the cores from the workers'
    start and ends before them.  Raising a priority needs the privilege to (root, ``CAP_SYS_NICE`` or
    ``RLIMIT_NICE``); without it the grid stays at nice 10, as before."""
    proc = _GRID.get("proc")
    if proc is None or proc.poll() is not None:
        return
    try:
        os.setpriority(os.PRIO_PGRP, proc.pid, 0)  # its own process group: the shell and the script
    except OSError:
        pass


def pytest_sessionfinish(session):
    """Stop the background bounds-checked grid if the session ended before its test waited for it; remove its
    directory."""
    proc = _GRID.pop("proc", None)
    if proc is None:
        return
    import shutil

    import boundscheck_grid

    boundscheck_grid.stop(proc)
    shutil.rmtree(_GRID.pop("run"), ignore_errors=True)


def pytest_terminal_summary(terminalreporter):
    """The whole session's wall time, the precompile included (pytest's "passed in ..." leaves it out)."""
    if hasattr(terminalreporter.config, "workerinput"):
        return
    pre = "skipped" if _PRECOMPILE_S is None else f"{_PRECOMPILE_S:.0f} s"
    terminalreporter.write_line(f"session wall time {time.monotonic() - _IMPORTED:.0f} s since conftest import "
                                f"(simulator precompile {pre}; pytest's figure below starts after it)")


#: The test groups (module files; ``quick_report``) that take more than ~3 s, longest first (by ``--durations=0`` of
#: cold runs; the first six kept in their earlier order, which decides which worker compiles which kernels): under
#: pytest-xdist (with ``--no-loadscope-reorder``, which keeps this order instead of xdist's own by number of tests)
#: they are handed out first and the short groups last, so that no worker is left with a long group while the other
#: has finished (a cold run ended with a 10 s group in one worker alone, when only the first 15 were listed here).
#: Not among them: tests/test_boundscheck.py, whose long test waits for the grid started with the session (best
#: late, when the grid has finished; :func:`_start_boundscheck_grid`): it comes first of the short groups.
LONG_GROUPS = ("tests/test_builtin_controllers.py", "quick_report",
               "tests/test_input_shaping.py", "tests/test_dynamics_kernels.py", "tests/test_reproduce.py",
               "tests/test_contract.py", "tests/test_examples.py", "tests/test_readme.py",
               "tests/test_exudyn_validation.py", "tests/test_strain_feedback.py", "tests/test_linear_analysis.py",
               "tests/test_tune.py", "tests/test_arm.py", "tests/test_fuzz_cli.py", "tests/test_fe_validation.py",
               "tests/test_layout.py", "tests/test_sweep_interrupt.py", "tests/test_sweep_batch.py",
               "tests/test_sweep_dask.py", "tests/test_foreshortening.py", "tests/test_compare.py",
               "tests/test_fuzz_control.py", "tests/test_sweep_run.py")


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``--dist loadgroup``) every test module runs in one worker, so a module-scoped fixture
    (a compiled kernel, a reproduction) is built once, not once per worker; the tests that read the session's quick
    report (tests/test_readme.py and tests/test_reproduce.py) form one group, so the README's quick reproduction
    runs once.  The groups of :data:`LONG_GROUPS` come first (a stable sort: the order inside a module is kept)."""
    groups = {}
    for item in items:
        if "quick_report" in getattr(item, "fixturenames", ()):
            group = "quick_report"
        else:
            group = item.nodeid.split("::", 1)[0]
        groups[item.nodeid] = group
        item.add_marker(pytest.mark.xdist_group(group))
    rank = {g: i for i, g in enumerate(LONG_GROUPS)}
    items.sort(key=lambda item: rank.get(groups[item.nodeid], len(rank)))


@pytest.fixture(scope="session")
def quick_report(tmp_path_factory):
    """The README's quick reproduction, run as written in a temporary directory: ``(out, summary, process)``."""
    import json

    from readme_commands import README, command_env, quick_reproduce_command, run_command

    cmd = quick_reproduce_command(README.read_text())
    work = tmp_path_factory.mktemp("readme-quick")
    proc = run_command(cmd, work, command_env(work))
    assert proc.returncode == 0, f"{cmd!r} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}"
    out = work / cmd.split("--out", 1)[1].split()[0]
    summary = json.loads((out / "summary.json").read_text(),
                         parse_constant=lambda c: pytest.fail(f"summary.json is not strict JSON: {c}"))
    return out, summary, proc


@pytest.fixture
def liu():
    return flexarm.cases.liu2018()


@pytest.fixture
def arm3():
    return three_link_arm(gravity=[0.0, -9.81], damping_ratio=0.02)


def random_state(arm, rng, qscale=0.05):
    N, n = arm.n_coordinates, arm.n_joints
    x = rng.normal(size=N)
    x[n:] *= qscale
    xd = rng.normal(size=N)
    return x, xd


def slow_mass_bias(arm, theta, dtheta):
    """``M(theta, 0)`` and ``H(theta, dtheta, 0, 0)`` of ``arm`` (the slow quantities, Eqs. 5-8) from the compiled
    design model that every loop calls, :func:`flexarm.simulation._kernels.design_model_k` (the statements of
    :func:`flexarm.model._kernels.slow_mass_bias_k` after the state is set; tests/test_simulation_kernels.py), on
    the argument types of the loop's call, so a session compiles it once (the simulator's precompile).  Only the
    first ``n`` entries of ``theta`` and ``dtheta`` are read."""
    import numpy as np

    from flexarm.model._kernels import WORK_ROWS
    from flexarm.simulation._kernels import design_model_k

    N, n = arm.n_coordinates, arm.n_joints
    xhat = np.zeros((n, 3))
    xhat[:, 1] = dtheta[:n]
    M, H = np.full((N, N), np.nan), np.full(N, np.nan)
    design_model_k(np.array(theta[:n], dtype=float), xhat, arm.arrays.dynamics_args(), M, H,
                   np.empty(N), np.empty(N), np.full((WORK_ROWS, N), np.nan))
    return M, H


def stiff_geared_arm(modes=1):
    """A stiff two-link arm with reflected motor inertia on which the paper's three controllers are stable.

    Locked-joint frequencies 103 / 315 rad/s (theta_2 = pi/2), well above the ESO (20 rad/s) and slow-loop
    (6.2 rad/s) bandwidths, so the nominal loops track (used to test features of the closed loop whose effect
    must be visible against a working baseline).
    """
    L = flexarm.Link
    return flexarm.FlexibleArm(
        links=[L(length=1.0, density=2.0, rigidity=2e4, tip_mass=1.0), L(length=0.8, density=1.5, rigidity=1e4, tip_mass=0.5)],
        modes=modes,
        hub_inertia=[1.0, 0.5],
    )
