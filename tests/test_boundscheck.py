"""The compiled kernels with numba's bounds checking on, over a grid of arm shapes and controllers.

An index past an array in a compiled kernel is undefined behaviour: it read past the
design model's arrays and hung the loop for a 1-link, 1-mode arm (a scratch row of
length ``max(N_d, n_eso)`` passed as a length-``N_d`` state).  With
``NUMBA_BOUNDSCHECK=1`` every such access raises ``IndexError``; this test runs
``tests/boundscheck_grid.py`` (n = 1..4 links x m = 1..5 modes x every controller x ESO
order 1..3, plus plant/sensor/actuator variants and the arm's own kernels) in one
subprocess with bounds checking and a fresh numba cache directory, so the checked
machine code never reaches the normal cache.  Compilation dominates its cost
(~70 s of CPU with ``NUMBA_OPT=0``, which the test sets, 87 s at numba's default level 3, both measured when the
grid still compiled a separate accelerations kernel, ~21 s of it; ``FlexibleArm.accelerations`` now runs the plant
step).
The shapes that hung are also compared with the plain-Python reference loop (same
numbers, in the normal process).
"""

import json
import os
from pathlib import Path

import pytest

import boundscheck_grid


@pytest.mark.slow
def test_kernels_in_bounds_over_the_shape_grid(tmp_path):
    # the grid's subprocess starts with the session when the whole suite runs (tests/conftest.py, next to the
    # simulator's precompile, whose two processes leave a core idle while one waits for the other); otherwise here
    background = os.environ.get(boundscheck_grid.BACKGROUND_ENV)
    run = Path(background) if background else tmp_path
    proc = None if background else boundscheck_grid.start(run)
    try:
        rc, stdout, stderr = boundscheck_grid.wait(run, timeout=900)
    except TimeoutError:  # a hang in a kernel is a failure too
        pytest.fail("the bounds-checked shape grid did not finish within 900 s (a kernel hangs?)")
    finally:
        if proc is not None:  # (the session's own run is stopped by tests/conftest.py)
            boundscheck_grid.stop(proc)
    assert rc == 0, stderr[-3000:]
    report = json.loads(stdout.strip().splitlines()[-1])
    assert report["boundscheck"] is True and report["opt"] == 0  # the subprocess ran with bounds checking
    # 20 shapes x (pd + 2 ADRC x 3 ESO orders) + 4 variants; 6 arm methods on 21 arms (`accelerations` through the
    # plant step, see tests/boundscheck_grid.py)
    assert report["runs"] == 20 * 7 + 4 and report["arm_calls"] == 21 * 6
    # compile_simulator's split of the plant-side kernels between two processes works: compiled alone first
    # (flexarm.simulation._loopgen.compile_callees), the plant step and the design model were not compiled again
    # by any loop of the grid (their argument types are the loops'), nor the plant step by FlexibleArm.accelerations
    assert report["callee_compiles"] == {"advance_k": 1, "design_model_k": 1}, report["callee_compiles"]
    # the checked code was written to the fresh cache, not next to the sources
    assert any((run / "numba-cache").rglob("*.nbi"))


@pytest.mark.parametrize("links, modes, ext", [(1, 1, 1), (1, 1, 3), (2, 1, 3), (1, 2, 3)])
def test_the_shapes_that_hung_match_the_python_loop(links, modes, ext):
    # the shapes whose scratch rows were longer than the design model: now in bounds and the same numbers
    # as the plain-Python reference loop
    import numpy as np

    import flexarm
    from flexarm.simulation._reference import simulate_reference
    from flexarm.simulation.loop import _build_result, prepare, run_compiled

    arm = flexarm.FlexibleArm([flexarm.Link(length=1.0 - 0.2 * i, density=2.0, rigidity=2e4, tip_mass=0.5)
                               for i in range(links)], modes=modes, hub_inertia=[1.0] * links)
    ctrl = flexarm.controllers.from_paper("adrc-npd", arm, eso_extended_states=ext, mu_resolution=5)
    traj = flexarm.trajectories.Maneuver(final=[0.5] * links, speed=[5.0] * links)
    setup = prepare(arm, ctrl, traj, duration=0.05)
    status, _, _, _ = run_compiled(setup)
    assert status == 0
    comp = _build_result(setup, setup.n_saved)
    ref = simulate_reference(setup)
    np.testing.assert_allclose(comp.theta, ref["x"][:, :links], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(comp.q, ref["x"][:, links:], rtol=1e-9, atol=1e-12 * max(1.0, np.abs(ref["x"]).max()))
    np.testing.assert_allclose(comp.tau_s, ref["tau_s"], rtol=1e-9, atol=1e-9 * np.abs(ref["tau_s"]).max())
