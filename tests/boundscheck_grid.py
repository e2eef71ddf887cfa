"""Run flexarm's compiled kernels over a grid of shapes; meant to run with ``NUMBA_BOUNDSCHECK=1``.

Used by ``tests/test_boundscheck.py`` in a subprocess with bounds checking on and a
fresh ``NUMBA_CACHE_DIR`` (so the bounds-checked machine code never lands in the
normal cache).  With bounds checking, an out-of-range index in a compiled kernel
raises ``IndexError`` instead of reading or writing past an array (which may hang,
crash or silently corrupt results).

Grid: n = 1..4 links x m = 1..5 modes per link (the same count on every link), every
controller ("pd", "adrc-pd", "adrc-npd"), ESO orders 1..3 (extended states; the PD
baseline has no ESO), a few control steps each; plus the paths the grid does not
reach (unequal mode counts, a plant with more modes than the design model, sensor
delay and noise, torque limits, a control period of 2 steps, the Euler ESO, the
commanded ESO input, an LQR schedule) and the public :class:`flexarm.FlexibleArm`
methods backed by compiled kernels, ``accelerations`` among them: it runs the plant step
``advance_k`` with a step of zero length, the kernel that every run of the grid runs, so it
compiles nothing more (``callee_compiles`` below counts one compilation of the plant step:
the method passes the loops' argument types).  Two compiled loops
serve all of it (the PD one and the ADRC one).  Not compiled a third time: the true-rate
source (``rate_source="true"``), a composition that differs from the ADRC one only by the
missing ``DeflectionRateTD`` part, i.e. by ``estimator_defaults_k``'s copy of the true
rates, which every loop runs (~12 s of compilation with bounds checks).  It only uses public
entry points (``flexarm.simulate``, ``flexarm.controllers.from_paper``, ``FlexibleArm``
methods), so it exercises whatever loop the simulator has.

Prints one JSON line ``{"runs": ..., "arm_calls": ..., "boundscheck": ...}`` on
success; any exception propagates (non-zero exit status, traceback on stderr).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

#: Set by tests/conftest.py when it started the grid with the session: the run's directory.
BACKGROUND_ENV = "FLEXARM_TEST_BOUNDSCHECK_RUN"


def start(run: Path, nice: int = 0) -> subprocess.Popen:
    """Start this script in a subprocess with bounds checking, writing into the directory ``run``.

    ``run/numba-cache`` is its fresh numba cache; ``stdout``, ``stderr`` and, once it has exited, ``rc`` (its exit
    status, written by a shell around it, so that a crash is reported too) are files there (:func:`wait`).
    ``NUMBA_OPT=0``: the bounds checks are emitted when numba lowers the code, before LLVM optimises it, so the
    unoptimised machine code checks the same accesses; it compiles ~20 % faster (and runs slower, which the grid's
    4-step runs do not notice).  ``nice``: a lower scheduling priority (the session's start runs it beside the
    simulator's precompile, which every other test waits for).  Its own process group (for a kill of the shell and
    the script), not its own session: with the kernel's autogroup scheduling a new session would get an equal
    share of the CPU whatever its nice value.
    """
    run = Path(run)
    run.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, NUMBA_BOUNDSCHECK="1", NUMBA_OPT="0", NUMBA_CACHE_DIR=str(run / "numba-cache"))
    env.pop(BACKGROUND_ENV, None)
    script = ('nice -n "$3" "$0" "$1" > "$2/stdout" 2> "$2/stderr"; echo $? > "$2/rc.part" && '
              'mv "$2/rc.part" "$2/rc"')
    return subprocess.Popen(["sh", "-c", script, sys.executable, str(Path(__file__).resolve()), str(run), str(nice)],
                            env=env, process_group=0, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def stop(proc: subprocess.Popen) -> None:
    """Kill a run started by :func:`start` (the shell and the script: its process group) if it is still running."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    proc.wait()


def wait(run: Path, timeout: float) -> tuple[int, str, str]:
    """``(exit status, stdout, stderr)`` of the run started by :func:`start`, once it has ended; ``TimeoutError``
    if it has not within ``timeout`` seconds (from now)."""
    run = Path(run)
    deadline = time.monotonic() + timeout
    while not (run / "rc").is_file():
        if time.monotonic() > deadline:
            raise TimeoutError(f"the bounds-checked grid in {run} has not finished within {timeout} s")
        time.sleep(0.2)
    return int((run / "rc").read_text()), (run / "stdout").read_text(), (run / "stderr").read_text()


def _arm(n: int, modes):
    import flexarm

    links = [flexarm.Link(length=1.0 - 0.15 * i, density=2.0 - 0.3 * i, rigidity=2.0e4 / (i + 1),
                          tip_mass=1.0 / (i + 1), tip_inertia=1e-3) for i in range(n)]
    return flexarm.FlexibleArm(links, modes=modes, hub_inertia=[1.0 / (i + 1) for i in range(n)], damping_ratio=0.01)


def _controller(name, arm, **extra):
    from flexarm.control.composite import from_paper

    n = arm.n_joints
    # mu and the LQR configuration given: the grid tests the loop, not the mu search over configurations
    return from_paper(name, arm, mu=0.01, lqr_theta=[0.0] * n, **extra)


def _run(arm, ctrl, steps=4, **kwargs):
    import flexarm

    n = arm.n_joints
    traj = flexarm.trajectories.Maneuver(final=[0.3] * n, speed=[50.0] * n)
    dt = 5e-4
    try:
        res = flexarm.simulate(arm, ctrl, traj, duration=steps * dt, dt=dt, **kwargs)
    except flexarm.SimulationDiverged:  # a diverged run still ran the kernels; shapes are what is tested
        return 1
    if not np.all(np.isfinite(res.theta)):
        raise AssertionError("non-finite angles in a finished run")
    return 1


def _arm_methods(arm) -> int:
    rng = np.random.default_rng(arm.n_coordinates)
    N = arm.n_coordinates
    x = rng.normal(size=N) * 0.1
    xd = rng.normal(size=N) * 0.1
    M = arm.mass_matrix(x)
    if M.shape != (N, N):
        raise AssertionError("mass matrix shape")
    arm.bias_forces(x, xd)
    if not np.all(np.isfinite(arm.accelerations(x, xd, np.zeros(arm.n_joints)))):
        raise AssertionError("non-finite accelerations")
    arm.energy(x, xd)
    arm.tip_positions(x)
    arm.tip_deflections(x)
    return 6


def _compile_callees_first():
    """Compile the plant step and the design model alone, as ``compile_simulator``'s two processes do
    (:func:`flexarm.simulation._loopgen.compile_callees`), before any loop: if their argument types are those the
    loops pass, no loop compiles them again (``callee_compiles`` in the report: one compilation each)."""
    import flexarm
    from flexarm.simulation._loopgen import compile_callees
    from flexarm.simulation.loop import prepare

    arm = _arm(2, 2)
    setup = prepare(arm, _controller("adrc-npd", arm), flexarm.trajectories.Maneuver(final=[0.3] * 2, speed=[50.0] * 2),
                    duration=2e-3)
    compile_callees(setup, "plant")
    compile_callees(setup, "design")


def main() -> int:
    from numba.core import config

    from flexarm.simulation import _kernels as sk

    _compile_callees_first()
    runs = calls = 0
    for n in range(1, 5):
        for m in range(1, 6):
            arm = _arm(n, m)
            calls += _arm_methods(arm)
            runs += _run(arm, _controller("pd", arm))
            for ext in (1, 2, 3):
                for name in ("adrc-pd", "adrc-npd"):
                    runs += _run(arm, _controller(name, arm, eso_extended_states=ext))
    # paths the shape grid does not reach
    import flexarm

    uneven = _arm(3, [1, 3, 2])
    calls += _arm_methods(uneven)
    ctrl = _controller("adrc-npd", uneven, eso_extended_states=3)
    runs += _run(uneven, ctrl, plant=_arm(3, [2, 4, 3]), control_every=2, steps=6,
                 sensors=flexarm.Sensors(encoder_counts=1024, angle_noise=1e-4, deflection_noise=1e-5, delay=2, seed=1),
                 actuators=flexarm.Actuators(torque_limit=5.0, torque_rate_limit=1e3))
    one = _arm(1, 1)
    runs += _run(one, _controller("adrc-pd", one, eso_extended_states=3, eso_discretization="euler",
                                  eso_input="commanded"),
                 actuators=flexarm.Actuators(torque_limit=1.0))
    runs += _run(one, _controller("pd", one), plant=_arm(1, 5), sensors=flexarm.Sensors(delay=3))
    two = _arm(2, 1)
    runs += _run(two, _controller("adrc-npd", two, lqr_schedule=4), plant=_arm(2, 3))
    compiles = {name: sum(f.stats.cache_misses.values())  # the generated kernels' __name__ carries a hash
                for name, f in (("advance_k", sk.advance_k), ("design_model_k", sk.design_model_k))}
    print(json.dumps({"runs": runs, "arm_calls": calls, "boundscheck": bool(config.BOUNDSCHECK), "opt": int(config.OPT),
                      "callee_compiles": compiles}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
